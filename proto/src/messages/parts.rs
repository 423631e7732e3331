//! Which parts of a reply a request asks for. Every reply carries `u`, `status`,
//! `violation`, `map_version` and `compute_us`; `least` (the barrier of least `h`) and
//! `barriers` (every barrier with its gradient) only when asked. A robot at 100 Hz reads
//! `u`, and at most the least `h`: in a batch of 600 robots with peers, every barrier
//! makes 870 bytes a robot in postcard, the least barrier alone 73 (`docs/benchmarks.md`).
//!
//! On the wire a request's `reply` is a list of part names (`["least"]`), the same
//! strings in JSON and postcard, checked with the request's limits: an unknown or
//! repeated name is refused `bad_request` naming `reply[k]` in either encoding (postcard
//! drops the message of an error met while decoding, so names are read as strings and
//! checked after). Without `reply`, a per-robot request gets [`FilterRequest::DEFAULT_REPLY`]
//! and a batch item [`BatchItem::DEFAULT_REPLY`].

use super::batch::BatchItem;
use super::filter::FilterRequest;
use crate::error::{ErrorBody, ErrorCode};

/// A part of a reply that a request may ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ReplyPart {
    /// `least`: the barrier of least `h`, its kind and id ([`LeastBarrier`](super::LeastBarrier)).
    Least,
    /// `barriers`: every barrier, with its gradient and Lie derivatives.
    Barriers,
}

impl ReplyPart {
    /// Every part.
    pub const ALL: [ReplyPart; 2] = [ReplyPart::Least, ReplyPart::Barriers];

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            ReplyPart::Least => "least",
            ReplyPart::Barriers => "barriers",
        }
    }
}

/// The parts a reply carries besides `u`, `status` and the scalars.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ReplyParts {
    /// `least`.
    pub least: bool,
    /// `barriers`.
    pub barriers: bool,
}

impl ReplyParts {
    /// Every part: `["least", "barriers"]`.
    pub const FULL: ReplyParts = ReplyParts {
        least: true,
        barriers: true,
    };
    /// The least barrier only: `["least"]`.
    pub const LEAST: ReplyParts = ReplyParts {
        least: true,
        barriers: false,
    };
    /// `u` and `status` only: `[]`.
    pub const NONE: ReplyParts = ReplyParts {
        least: false,
        barriers: false,
    };

    /// Whether `part` is among them.
    pub fn has(self, part: ReplyPart) -> bool {
        match part {
            ReplyPart::Least => self.least,
            ReplyPart::Barriers => self.barriers,
        }
    }

    /// Their wire names, in [`ReplyPart::ALL`]'s order.
    pub fn names(self) -> Vec<String> {
        (ReplyPart::ALL.into_iter())
            .filter(|&p| self.has(p))
            .map(|p| p.as_str().to_string())
            .collect()
    }

    /// The parts `names` name; `bad_request` naming `reply[k]` for an unknown or a
    /// repeated name.
    pub fn parse(names: &[String]) -> Result<ReplyParts, ErrorBody> {
        let mut parts = ReplyParts::NONE;
        for (k, name) in names.iter().enumerate() {
            let Some(part) = ReplyPart::ALL.into_iter().find(|p| p.as_str() == name) else {
                let all: Vec<&str> = ReplyPart::ALL.iter().map(|p| p.as_str()).collect();
                return Err(ErrorBody::new(
                    ErrorCode::BadRequest,
                    format!(
                        "reply[{k}]: {:?} is not a reply part, which are {}",
                        name.chars().take(64).collect::<String>(),
                        all.join(", ")
                    ),
                ));
            };
            if parts.has(part) {
                return Err(ErrorBody::new(
                    ErrorCode::BadRequest,
                    format!("reply[{k}]: {name:?} is named twice"),
                ));
            }
            match part {
                ReplyPart::Least => parts.least = true,
                ReplyPart::Barriers => parts.barriers = true,
            }
        }
        Ok(parts)
    }
}

impl FilterRequest {
    /// What a request on `filter/{map}/{robot}` without `reply` gets: every part.
    pub const DEFAULT_REPLY: ReplyParts = ReplyParts::FULL;

    /// The same request asking for `parts` of its reply.
    pub fn with_reply(mut self, parts: ReplyParts) -> Self {
        self.reply = Some(parts.names());
        self
    }

    /// The parts it asks for, `default` when it names none.
    pub fn reply_parts(&self, default: ReplyParts) -> Result<ReplyParts, ErrorBody> {
        self.reply.as_deref().map_or(Ok(default), ReplyParts::parse)
    }
}

impl BatchItem {
    /// What a batch item without `reply` gets: the least barrier, no list (what a robot
    /// at 100 Hz reads).
    pub const DEFAULT_REPLY: ReplyParts = ReplyParts::LEAST;

    /// The parts its reply carries.
    pub fn reply_parts(&self) -> Result<ReplyParts, ErrorBody> {
        self.request.reply_parts(Self::DEFAULT_REPLY)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::Limits;
    use crate::messages::{
        BarrierKind, BatchRequest, FilterOutcome, FilterReply, Holder, LeastBarrier, ShapeRef,
    };
    use crate::Format;

    fn request(reply: Option<&[&str]>) -> FilterRequest {
        FilterRequest {
            shape: ShapeRef::Named("a".into()),
            model: "single_integrator".into(),
            state: vec![0.0, 0.0],
            u_nom: vec![0.0, 0.0],
            params: None,
            reply: reply.map(|r| r.iter().map(|s| s.to_string()).collect()),
        }
    }

    /// The fields version 5 added, pinned in both encodings: `reply` last on a request,
    /// in postcard an option of a list of strings, in JSON a list of names or absent; a
    /// reply's `least` after `map_version`, an option of its kind's name, its id and a
    /// little-endian f64.
    #[test]
    fn the_version_5_fields_travel_as_documented() {
        let mut want = vec![1, 1, b'a']; // ShapeRef::Named("a")
        want.push(17);
        want.extend(b"single_integrator");
        want.extend([2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        want.extend([2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        want.push(0); // no params
        let mut none = want.clone();
        none.push(0);
        assert_eq!(Format::Postcard.encode(&request(None)), none);
        want.extend([1, 2, 5]);
        want.extend(b"least");
        want.push(8);
        want.extend(b"barriers");
        let full = request(None).with_reply(ReplyParts::FULL);
        assert_eq!(Format::Postcard.encode(&full), want);
        let json = String::from_utf8(Format::Json.encode(&full)).unwrap();
        assert!(
            json.ends_with(r#""params":null,"reply":["least","barriers"]}"#),
            "{json}"
        );
        let absent =
            br#"{"shape": "a", "model": "single_integrator", "state": [0, 0], "u_nom": [0, 0]}"#;
        assert_eq!(
            Format::Json.decode::<FilterRequest>(absent),
            Ok(request(None))
        );
        let lean = br#"{"shape": "a", "model": "single_integrator", "state": [0, 0], "u_nom": [0, 0], "reply": ["least"]}"#;
        let lean: FilterRequest = Format::Json.decode(lean).unwrap();
        assert_eq!(lean.reply_parts(ReplyParts::FULL), Ok(ReplyParts::LEAST));

        let reply = FilterReply {
            u: vec![1.0],
            status: FilterOutcome::Optimal,
            violation: 0.0,
            map_version: 2,
            least: Some(LeastBarrier {
                kind: BarrierKind::Obstacle,
                id: "w".into(),
                h: 0.5,
            }),
            blocked_by: vec![Holder {
                kind: BarrierKind::Peer,
                id: "r2".into(),
            }],
            barriers: Vec::new(),
            compute_us: 0.0,
        };
        let mut want = vec![1];
        want.extend(1.0f64.to_le_bytes());
        want.push(7);
        want.extend(b"optimal");
        want.extend(0.0f64.to_le_bytes());
        want.extend([2, 1, 8]);
        want.extend(b"obstacle");
        want.extend([1, b'w']);
        want.extend(0.5f64.to_le_bytes());
        want.extend([1, 4]); // one holder (since version 6)
        want.extend(b"peer");
        want.extend([2, b'r', b'2']);
        want.push(0); // no barriers
        want.extend(0.0f64.to_le_bytes());
        assert_eq!(Format::Postcard.encode(&reply), want);
        assert_eq!(
            String::from_utf8(Format::Json.encode(&reply)).unwrap(),
            r#"{"u":[1.0],"status":"optimal","violation":0.0,"map_version":2,"least":{"kind":"obstacle","id":"w","h":0.5},"blocked_by":[{"kind":"peer","id":"r2"}],"barriers":[],"compute_us":0.0}"#
        );
        for format in [Format::Json, Format::Postcard] {
            let back: FilterReply = format.decode_reply(&format.encode(&reply)).unwrap();
            assert_eq!(back, reply, "{format:?}");
        }
    }

    #[test]
    fn the_defaults_are_full_alone_and_least_in_a_batch() {
        assert_eq!(
            request(None).reply_parts(FilterRequest::DEFAULT_REPLY),
            Ok(ReplyParts::FULL)
        );
        let item = |reply| BatchItem {
            robot: "r".into(),
            request: request(reply),
        };
        assert_eq!(item(None).reply_parts(), Ok(ReplyParts::LEAST));
        assert_eq!(item(Some(&[])).reply_parts(), Ok(ReplyParts::NONE));
        let both: &[&str] = &["barriers", "least"];
        assert_eq!(item(Some(both)).reply_parts(), Ok(ReplyParts::FULL));
        for parts in [ReplyParts::NONE, ReplyParts::LEAST, ReplyParts::FULL] {
            assert_eq!(ReplyParts::parse(&parts.names()), Ok(parts));
        }
    }

    /// An unknown or repeated part is `bad_request` naming `reply[k]`, in both encodings,
    /// alone or in a batch item (where it is that robot's own error, as its other
    /// limits are); a `reply` that is not a list of strings does not decode.
    #[test]
    fn a_malformed_selection_is_refused_naming_the_field() {
        let cases: [(&[&str], &str); 3] = [
            (
                &["least", "colour"],
                "reply[1]: \"colour\" is not a reply part",
            ),
            (&["least", "least"], "reply[1]: \"least\" is named twice"),
            (&["Barriers"], "reply[0]: \"Barriers\" is not"),
        ];
        for (names, message) in cases {
            for format in [Format::Json, Format::Postcard] {
                let bytes = format.encode(&request(Some(names)));
                let e = format.decode::<FilterRequest>(&bytes).unwrap_err();
                assert_eq!(e.code, ErrorCode::BadRequest, "{format:?} {names:?}: {e}");
                assert!(e.message.starts_with(message), "{format:?}: {e}");
                let batch = BatchRequest {
                    robots: vec![BatchItem {
                        robot: "r".into(),
                        request: request(Some(names)),
                    }],
                    deadline_ms: None,
                };
                let batch: BatchRequest = format.decode(&format.encode(&batch)).unwrap();
                let e = batch.robots[0].check_limits().unwrap_err();
                assert!(e.message.starts_with(message), "{format:?}: {e}");
            }
        }
        for wrong in [r#""least""#, "3", r#"[1]"#, r#"{"least": true}"#] {
            let json = format!(
                r#"{{"shape": "a", "model": "single_integrator", "state": [0, 0], "u_nom": [0, 0], "reply": {wrong}}}"#
            );
            let e = Format::Json
                .decode::<FilterRequest>(json.as_bytes())
                .unwrap_err();
            assert_eq!(e.code, ErrorCode::BadRequest, "{wrong}: {e}");
        }
    }
}
