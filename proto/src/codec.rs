//! The two encodings and the protocol version.

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::error::{ErrorBody, ErrorCode};
use crate::limits::MAX_PAYLOAD_BYTES;
use crate::messages::Limits;

/// The protocol version. It travels as the attachment `polycbf/9` on every request and
/// reply; a request without an attachment is taken to speak this version.
///
/// Version 2 added robots that see each other: barriers say what they guard against
/// (`kind` and `id` instead of `obstacle`), parameters `robot_d_safe`, `peers` and
/// `fleet_ttl_s`, the `fleet/{map}` key and agent samples. Version 3 moved map writes from
/// `maps/{map}` to `admin/maps/{map}`, so that access control can tell them from reads.
/// Version 4 added a map's `limits` (so a map's postcard layout changed), the error
/// `implausible_state`, and what `status` and `fleet/{map}` report of robots whose
/// entries are contested. Version 5 lets a request choose the parts of its reply
/// (`reply`: `least`, `barriers`) and added `least` to a reply, so that the postcard
/// layouts of a filter's request and reply changed. Version 6 added right of way: the
/// parameters `share`, `priority` and `keep_right`, a reply's `blocked_by`, and the
/// blocked robots `status` and `fleet/{map}` report, so that the postcard layouts of
/// parameters (a request's and a map's) and of a reply changed. Version 7 added the
/// share `joint` and the parameter `geometry`, so that the postcard layout of
/// parameters changed. Version 8 added replicas and shards: `status` names the server
/// that answered (`replica`), the maps it serves (`serves`), the other live servers
/// (`replicas`, for `other_servers`) and what it exchanged with them (`replication`).
/// Version 9 added maps in 3D: a map's `dimension` (2 or 3, last in a map's state and
/// update), obstacles and shapes of `[x, y, z]` vertices (in postcard every vertex list
/// of a map or a request shape is tagged plane or space), and a barrier's `z` as a list
/// of 2 or 3 numbers, so that the postcard layouts of maps, requests and replies
/// changed.
///
/// Only this version is answered. Any other request is refused with `version_mismatch`,
/// whose message names the version this server speaks; a map write on the old key
/// `maps/{map}` is refused with `bad_request`, whose message names the new key, whatever
/// the version.
pub const PROTOCOL_VERSION: u16 = 9;

/// The oldest version still answered (see [`PROTOCOL_VERSION`]).
pub const OLDEST_PROTOCOL_VERSION: u16 = 9;

/// The attachment that carries [`PROTOCOL_VERSION`].
pub fn version_attachment() -> Vec<u8> {
    attachment_of(PROTOCOL_VERSION)
}

/// The attachment that carries `version`: `polycbf/{version}`.
pub fn attachment_of(version: u16) -> Vec<u8> {
    format!("polycbf/{version}").into_bytes()
}

/// Checks a request's attachment: the version it speaks, which its reply speaks too.
pub fn check_version(attachment: Option<&[u8]>) -> Result<u16, ErrorBody> {
    let Some(bytes) = attachment else {
        return Ok(PROTOCOL_VERSION);
    };
    let spoken = std::str::from_utf8(bytes)
        .ok()
        .and_then(|s| s.strip_prefix("polycbf/"))
        .and_then(|v| v.parse::<u16>().ok());
    match spoken {
        Some(v) if (OLDEST_PROTOCOL_VERSION..=PROTOCOL_VERSION).contains(&v) => Ok(v),
        _ => Err(ErrorBody::new(
            ErrorCode::VersionMismatch,
            format!(
                "the request speaks {:?}, this server speaks polycbf/{PROTOCOL_VERSION} \
                 (version 9 adds maps in 3D and changes the postcard layouts of maps, requests and \
                 replies; upgrade the client)",
                String::from_utf8_lossy(bytes)
            ),
        )),
    }
}

/// A wire encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// `application/json`.
    Json,
    /// `application/postcard`: compact, the default for Rust clients.
    Postcard,
}

impl Format {
    /// The Zenoh encoding string.
    pub fn encoding(self) -> &'static str {
        match self {
            Format::Json => "application/json",
            Format::Postcard => "application/postcard",
        }
    }

    /// The format of a request from its encoding: postcard only when it says
    /// `application/postcard`; JSON otherwise, unlabelled requests included (`zenoh/bytes`,
    /// `text/plain`, none at all), so that a quick `z_get` or script is answered in text.
    pub fn of(encoding: &str) -> Format {
        if encoding.starts_with("application/postcard") {
            Format::Postcard
        } else {
            Format::Json
        }
    }

    /// Encodes a message.
    pub fn encode<T: Serialize>(self, message: &T) -> Vec<u8> {
        match self {
            Format::Json => serde_json::to_vec(message).expect("messages serialize"),
            Format::Postcard => {
                // Sized once: growing from empty costs several copies per reply.
                let size =
                    postcard::experimental::serialized_size(message).expect("messages serialize");
                postcard::to_extend(message, Vec::with_capacity(size)).expect("messages serialize")
            }
        }
    }

    /// Appends `results` to `out` (empty, or holding earlier results of the same run) as
    /// one run of a [`BatchReply`](crate::BatchReply)'s results, for
    /// [`Format::batch_reply`] to join: a batch's results can be encoded apart, on the
    /// threads that computed them.
    /// `results` are [`BatchResult`](crate::BatchResult)s, owned or
    /// [`Borrowed`](crate::Borrowed).
    pub fn encode_results<T: Serialize>(self, out: &mut Vec<u8>, results: &[T]) {
        for result in results {
            match self {
                Format::Json => {
                    if !out.is_empty() {
                        out.push(b',');
                    }
                    serde_json::to_writer(&mut *out, result).expect("messages serialize");
                }
                Format::Postcard => {
                    let taken = std::mem::take(out);
                    *out = postcard::to_extend(result, taken).expect("messages serialize");
                }
            }
        }
    }

    /// The [`BatchReply`](crate::BatchReply) of `count` results given as runs from
    /// [`Format::encode_results`], in order, empty runs allowed: the same bytes as
    /// encoding the whole reply at once.
    ///
    /// The frame (the fields before `results`, and the sequence around them) is written
    /// here rather than derived from [`BatchReply`](crate::BatchReply)'s serde definition,
    /// because serde has no way to hand an encoder bytes already encoded: postcard would
    /// write a run as a length-prefixed byte string, and serde_json takes raw text only
    /// through `RawValue`, which parses what it is given (a second parse of the whole
    /// reply) and needs each result apart, where a run joins many. The test
    /// `a_batch_reply_joined_from_runs_is_the_whole_reply` holds the frame to the derived
    /// bytes in both encodings.
    pub fn batch_reply(self, map_version: u64, count: usize, runs: &[Vec<u8>]) -> Vec<u8> {
        let body: usize = runs.iter().map(Vec::len).sum();
        let mut out = Vec::with_capacity(body + runs.len() + 64);
        match self {
            Format::Json => {
                out.extend_from_slice(
                    format!("{{\"map_version\":{map_version},\"results\":[").as_bytes(),
                );
                let mut first = true;
                for run in runs.iter().filter(|r| !r.is_empty()) {
                    if !first {
                        out.push(b',');
                    }
                    first = false;
                    out.extend_from_slice(run);
                }
                out.extend_from_slice(b"]}");
            }
            Format::Postcard => {
                // A struct is its fields in order; a sequence its varint length, then
                // its items.
                out = postcard::to_extend(&map_version, out).expect("messages serialize");
                out = postcard::to_extend(&(count as u64), out).expect("messages serialize");
                runs.iter().for_each(|run| out.extend_from_slice(run));
            }
        }
        out
    }

    /// Decodes a message and checks its limits; the error names what is wrong.
    pub fn decode<T: DeserializeOwned + Limits>(self, payload: &[u8]) -> Result<T, ErrorBody> {
        if payload.len() > MAX_PAYLOAD_BYTES {
            return Err(ErrorBody::new(
                ErrorCode::LimitExceeded,
                format!(
                    "payload: {} bytes is over the limit of {MAX_PAYLOAD_BYTES}",
                    payload.len()
                ),
            ));
        }
        let message: T = match self {
            Format::Json => serde_json::from_slice(payload)
                .map_err(|e| ErrorBody::new(ErrorCode::BadRequest, format!("invalid JSON: {e}")))?,
            Format::Postcard => {
                let (message, rest) = postcard::take_from_bytes(payload).map_err(|e| {
                    ErrorBody::new(ErrorCode::BadRequest, format!("invalid postcard: {e}"))
                })?;
                if !rest.is_empty() {
                    return Err(ErrorBody::new(
                        ErrorCode::BadRequest,
                        format!("invalid postcard: {} byte(s) after the message", rest.len()),
                    ));
                }
                message
            }
        };
        message.check_limits()?;
        Ok(message)
    }

    /// Decodes a reply (no limits: replies come from a server).
    pub fn decode_reply<T: DeserializeOwned>(self, payload: &[u8]) -> Result<T, ErrorBody> {
        match self {
            Format::Json => serde_json::from_slice(payload).map_err(|e| {
                ErrorBody::new(ErrorCode::BadRequest, format!("invalid JSON reply: {e}"))
            }),
            Format::Postcard => postcard::from_bytes(payload).map_err(|e| {
                ErrorBody::new(
                    ErrorCode::BadRequest,
                    format!("invalid postcard reply: {e}"),
                )
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::*;

    fn request() -> FilterRequest {
        FilterRequest {
            shape: ShapeRef::Vertices(vec![[0.5, 0.0], [-0.3, 0.3], [-0.3, -0.3]].into()),
            model: "unicycle".into(),
            state: vec![0.0, 1.0, 0.5, 0.2],
            u_nom: vec![0.1, 0.0],
            params: Some(ParamsPatch {
                gamma: Some(0.8),
                ..ParamsPatch::default()
            }),
            reply: None,
        }
    }

    #[test]
    fn both_formats_round_trip() {
        let named = FilterRequest {
            shape: ShapeRef::Named("amr".into()),
            params: None,
            ..request()
        };
        for r in [request(), named] {
            for f in [Format::Json, Format::Postcard] {
                let back: FilterRequest = f.decode(&f.encode(&r)).unwrap();
                assert_eq!(back, r, "{f:?}");
            }
        }
    }

    #[test]
    fn json_shape_is_a_list_or_a_name() {
        let r: FilterRequest = Format::Json
            .decode(br#"{"shape": "amr", "model": "unicycle", "state": [0,0,0,0], "u_nom": [0,0]}"#)
            .unwrap();
        assert_eq!(r.shape, ShapeRef::Named("amr".into()));
        let json = String::from_utf8(Format::Json.encode(&request())).unwrap();
        assert!(json.starts_with(r#"{"shape":[[0.5,0.0],"#), "{json}");
    }

    #[test]
    fn the_replace_all_update_reads_as_documented() {
        let u: MapUpdate = Format::Json
            .decode(br#"{"obstacles": [{"id": "shelf-1", "vertices": [[0,0],[1,0],[1,1]]}]}"#)
            .unwrap();
        assert_eq!(u.obstacles.unwrap()[0].id, "shelf-1");
        assert!(!u.delete);
    }

    #[test]
    fn postcard_only_when_the_request_says_so() {
        assert_eq!(Format::of("application/json"), Format::Json);
        assert_eq!(Format::of("application/postcard"), Format::Postcard);
        assert_eq!(Format::of("zenoh/bytes"), Format::Json);
        assert_eq!(Format::of(""), Format::Json);
    }

    #[test]
    fn a_tiled_map_repeats_every_obstacle_side_by_side() {
        let one = MapUpdate {
            obstacles: Some(vec![ObstacleSpec {
                id: "s".into(),
                vertices: vec![[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]].into(),
            }]),
            ..MapUpdate::default()
        };
        let four = one.tiled(2).obstacles.unwrap();
        let ids: Vec<&str> = four.iter().map(|o| o.id.as_str()).collect();
        assert_eq!(ids, ["s@0.0", "s@1.0", "s@0.1", "s@1.1"]);
        assert_eq!(four[3].vertices.plane().unwrap()[1], [5.0, 2.0]);
    }

    /// A 3D map tiles in x and y; z, the dimension and the shapes are kept.
    #[test]
    fn a_tiled_3d_map_keeps_z() {
        let one = MapUpdate {
            obstacles: Some(vec![ObstacleSpec {
                id: "s".into(),
                vertices: vec![
                    [0.0, 0.0, 1.0],
                    [2.0, 0.0, 1.0],
                    [0.0, 1.0, 1.0],
                    [0.0, 0.0, 4.0],
                ]
                .into(),
            }]),
            dimension: Some(3),
            ..MapUpdate::default()
        };
        let four = one.tiled(2);
        assert_eq!(four.dimension, Some(3));
        let four = four.obstacles.unwrap();
        assert_eq!(four.len(), 4);
        let v = four[3].vertices.space().unwrap();
        assert_eq!((v[1], v[3]), ([5.0, 2.0, 1.0], [3.0, 2.0, 4.0]));
    }

    /// Version 9's 3D obstacle and map pinned in both encodings: in postcard a vertex list
    /// is its variant (0 plane, 1 space), its varint length and eight little-endian bytes
    /// a number; a map's `dimension` is its last byte. In JSON vertices are plain lists and
    /// `dimension` a number, 2 when a map written before version 9 leaves it out.
    #[test]
    fn the_version_9_fields_travel_as_documented() {
        let obstacle = ObstacleSpec {
            id: "w".into(),
            vertices: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ]
            .into(),
        };
        let mut want = vec![1, b'w', 1, 4]; // "w", Space, four vertices
        for v in [
            [0.0f64, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ] {
            v.iter().for_each(|c| want.extend(c.to_le_bytes()));
        }
        assert_eq!(postcard::to_stdvec(&obstacle).unwrap(), want);
        let json =
            r#"{"id":"w","vertices":[[0.0,0.0,0.0],[1.0,0.0,0.0],[0.0,1.0,0.0],[0.0,0.0,1.0]]}"#;
        assert_eq!(serde_json::to_string(&obstacle).unwrap(), json);
        let map = MapState {
            map: "m".into(),
            version: 1,
            obstacles: vec![obstacle.clone()],
            dimension: 3,
            ..MapState::default()
        };
        let mut map_bytes = vec![1, b'm', 1, 1]; // "m", version 1, one obstacle
        map_bytes.extend(&want);
        map_bytes.extend([0; 13]); // defaults: thirteen absent options
        map_bytes.push(0); // no shapes
        for v in [5.0f64, 10.0, 15.0] {
            map_bytes.extend(v.to_le_bytes()); // limits
        }
        map_bytes.push(3); // dimension
        assert_eq!(postcard::to_stdvec(&map).unwrap(), map_bytes);
        let json = String::from_utf8(Format::Json.encode(&map)).unwrap();
        assert!(json.ends_with(r#","dimension":3}"#), "{json}");
        for format in [Format::Json, Format::Postcard] {
            assert_eq!(
                format.decode::<MapState>(&format.encode(&map)),
                Ok(map.clone())
            );
        }
        let before: MapState = Format::Json
            .decode(br#"{"map": "m", "version": 1, "obstacles": [], "defaults": {}, "shapes": {}}"#)
            .unwrap();
        assert_eq!(before.dimension, 2);
        // A 2D obstacle: variant 0.
        let flat = ObstacleSpec {
            id: "w".into(),
            vertices: vec![[1.0, 2.0]].into(),
        };
        let mut want = vec![1, b'w', 0, 1];
        [1.0f64, 2.0]
            .iter()
            .for_each(|c| want.extend(c.to_le_bytes()));
        assert_eq!(postcard::to_stdvec(&flat).unwrap(), want);
        // An update's dimension is its last field, an option.
        let update = MapUpdate {
            dimension: Some(3),
            ..MapUpdate::default()
        };
        assert_eq!(
            postcard::to_stdvec(&update).unwrap(),
            [0, 0, 0, 0, 0, 0, 0, 1, 3]
        );
        let update: MapUpdate = Format::Json
            .decode(br#"{"obstacles": [{"id": "w", "vertices": [[0,0,0],[1,0,0],[0,1,0],[0,0,1]]}], "dimension": 3}"#)
            .unwrap();
        assert_eq!(
            (
                update.dimension,
                update.obstacles.unwrap()[0].vertices.dimension()
            ),
            (Some(3), 3)
        );
        // A request's shape in space: ShapeRef variant 0, then the vertex list's tag.
        let r = FilterRequest {
            shape: ShapeRef::Vertices(vec![[0.0, 0.0, 1.0]].into()),
            ..request()
        };
        let bytes = postcard::to_stdvec(&r).unwrap();
        assert_eq!(bytes[..3], [0, 1, 1]);
        for format in [Format::Json, Format::Postcard] {
            assert_eq!(
                format.decode::<FilterRequest>(&format.encode(&r)),
                Ok(r.clone())
            );
        }
        let e = Format::Json
            .decode::<FilterRequest>(br#"{"shape": [[0, 0], [1, 0, 0]], "model": "unicycle", "state": [0,0,0,0], "u_nom": [0,0]}"#)
            .unwrap_err();
        assert!(
            e.message.contains("a list of [x, y] or [x, y, z] vertices"),
            "{e}"
        );
        // A barrier's z is a list: its varint length, then its numbers.
        let barrier: BarrierReply = BarrierReply {
            kind: BarrierKind::Obstacle,
            id: "w".to_string(),
            h: 0.0,
            sd: 0.0,
            grad: vec![],
            lf_h: 0.0,
            lg_h: vec![],
            z: vec![1.0, 2.0, 3.0],
        };
        let bytes = postcard::to_stdvec(&barrier).unwrap();
        let mut tail = vec![3];
        [1.0f64, 2.0, 3.0]
            .iter()
            .for_each(|c| tail.extend(c.to_le_bytes()));
        assert!(bytes.ends_with(&tail), "{bytes:?}");
        let json = serde_json::to_string(&barrier).unwrap();
        assert!(json.ends_with(r#""z":[1.0,2.0,3.0]}"#), "{json}");
    }

    /// A valid postcard message followed by anything more is not that message.
    #[test]
    fn trailing_bytes_after_postcard_are_refused() {
        let mut bytes = Format::Postcard.encode(&request());
        assert!(Format::Postcard.decode::<FilterRequest>(&bytes).is_ok());
        bytes.push(0);
        let e = Format::Postcard
            .decode::<FilterRequest>(&bytes)
            .unwrap_err();
        assert_eq!(e.code, ErrorCode::BadRequest);
        assert!(e.message.contains("1 byte"), "{}", e.message);
    }

    #[test]
    fn bad_payloads_name_the_problem() {
        let e = Format::Json
            .decode::<FilterRequest>(b"{not json")
            .unwrap_err();
        assert_eq!(e.code, ErrorCode::BadRequest);
        let e = Format::Json
            .decode::<FilterRequest>(br#"{"shape": "a", "model": "unicycle", "state": [0,0,0,0], "u_nom": [0,0], "colour": 1}"#)
            .unwrap_err();
        assert!(e.message.contains("colour"), "{e}");
        let big = vec![b' '; MAX_PAYLOAD_BYTES + 1];
        assert_eq!(
            Format::Json.decode::<FilterRequest>(&big).unwrap_err().code,
            ErrorCode::LimitExceeded
        );
        let many = FilterRequest {
            state: vec![0.0; 100],
            ..request()
        };
        let e = Format::Postcard
            .decode::<FilterRequest>(&Format::Postcard.encode(&many))
            .unwrap_err();
        assert_eq!(e.code, ErrorCode::LimitExceeded);
        assert!(e.message.contains("state"));
    }

    fn reply() -> FilterReply {
        FilterReply {
            u: vec![0.5, -0.25],
            status: FilterOutcome::Relaxed,
            violation: 0.125,
            map_version: 3,
            least: None,
            barriers: Vec::new(),
            blocked_by: Vec::new(),
            compute_us: 4.5,
        }
    }

    /// The status is the same string in both encodings, and a wrong one is refused.
    #[test]
    fn the_status_travels_as_its_name() {
        for status in FilterOutcome::ALL {
            let r = FilterReply { status, ..reply() };
            let json = String::from_utf8(Format::Json.encode(&r)).unwrap();
            assert!(json.contains(&format!("\"status\":\"{status}\"")), "{json}");
            let post = Format::Postcard.encode(&r);
            assert!(post
                .windows(status.as_str().len())
                .any(|w| w == status.as_str().as_bytes()));
            for (format, bytes) in [(Format::Json, json.into_bytes()), (Format::Postcard, post)] {
                assert_eq!(format.decode_reply::<FilterReply>(&bytes).unwrap(), r);
            }
        }
        let bad = String::from_utf8(Format::Json.encode(&reply()))
            .unwrap()
            .replace("relaxed", "fine");
        let e = Format::Json
            .decode_reply::<FilterReply>(bad.as_bytes())
            .unwrap_err();
        assert!(
            e.message.contains("\"fine\" is not one of"),
            "{}",
            e.message
        );
    }

    /// A batch reply joined from runs encoded apart is byte for byte the reply encoded
    /// whole, empty runs and an empty batch included.
    #[test]
    fn a_batch_reply_joined_from_runs_is_the_whole_reply() {
        let result = |k: usize| BatchResult {
            robot: format!("r{k}"),
            outcome: if k % 3 == 2 {
                Err(ErrorBody::new(ErrorCode::BadDimension, "state"))
            } else {
                Ok(FilterReply {
                    violation: k as f64,
                    ..reply()
                })
            },
        };
        for n in [0, 1, 5, 200] {
            let results: Vec<BatchResult> = (0..n).map(result).collect();
            let whole = BatchReply {
                map_version: 300,
                results: results.clone(),
            };
            for format in [Format::Json, Format::Postcard] {
                for chunk in [1, 3, 16] {
                    let mut runs: Vec<Vec<u8>> = results
                        .chunks(chunk)
                        .map(|c| {
                            let mut run = Vec::new();
                            format.encode_results(&mut run, c);
                            run
                        })
                        .collect();
                    runs.insert(0, Vec::new());
                    runs.push(Vec::new());
                    assert_eq!(
                        format.batch_reply(300, n, &runs),
                        format.encode(&whole),
                        "{format:?}, {n} results in runs of {chunk}"
                    );
                }
            }
        }
    }

    /// A reply and a batch result encoded from their borrowed views are byte for byte
    /// the owned ones, in both encodings.
    #[test]
    fn views_encode_as_the_owned_messages() {
        let grad = [0.5, -0.25, 0.125];
        let lg_h = [1.0, -2.0];
        let z = [0.1, -0.2];
        let barriers: Vec<BarrierReply<Borrowed<'_>>> = [
            ("wall \"é\"", BarrierKind::Obstacle),
            ("r7", BarrierKind::Peer),
        ]
        .iter()
        .map(|&(id, kind)| BarrierReply {
            kind,
            id,
            h: 0.25,
            sd: 0.3,
            grad: &grad[..],
            lf_h: -0.5,
            lg_h: &lg_h[..],
            z: &z[..],
        })
        .collect();
        let u = [0.5, -0.25];
        let view: FilterReply<Borrowed<'_>> = FilterReply {
            u: &u[..],
            status: FilterOutcome::Relaxed,
            violation: 0.125,
            map_version: 3,
            least: Some(LeastBarrier {
                kind: BarrierKind::Peer,
                id: "r7",
                h: 0.25,
            }),
            barriers,
            blocked_by: Vec::new(),
            compute_us: 4.5,
        };
        let owned = FilterReply::from(&view);
        assert_eq!(owned.barriers[0].id, "wall \"é\"");
        let error = ErrorBody::new(ErrorCode::BadDimension, "state");
        for format in [Format::Json, Format::Postcard] {
            assert_eq!(format.encode(&view), format.encode(&owned), "{format:?}");
            for ok in [true, false] {
                let result = BatchResult {
                    robot: "r1".to_string(),
                    outcome: if ok {
                        Ok(owned.clone())
                    } else {
                        Err(error.clone())
                    },
                };
                let borrowed = BatchResult {
                    robot: "r1",
                    outcome: if ok {
                        Ok(view.clone())
                    } else {
                        Err(error.clone())
                    },
                };
                let (mut a, mut b) = (Vec::new(), Vec::new());
                format.encode_results(&mut a, &[borrowed]);
                format.encode_results(&mut b, &[result]);
                assert_eq!(a, b, "{format:?}");
            }
        }
    }

    /// A batch result is `{"robot", "ok", "error"}` on the wire with exactly one of the two.
    #[test]
    fn a_batch_result_has_exactly_one_of_ok_and_error() {
        let results = vec![
            BatchResult {
                robot: "a".into(),
                outcome: Ok(reply()),
            },
            BatchResult {
                robot: "b".into(),
                outcome: Err(ErrorBody::new(ErrorCode::BadDimension, "state")),
            },
        ];
        let batch = BatchReply {
            map_version: 2,
            results,
        };
        for format in [Format::Json, Format::Postcard] {
            let back: BatchReply = format.decode_reply(&format.encode(&batch)).unwrap();
            assert_eq!(back, batch);
        }
        let json = String::from_utf8(Format::Json.encode(&batch)).unwrap();
        assert!(
            json.contains(r#""robot":"b","ok":null,"error":{"code":"bad_dimension""#),
            "{json}"
        );
        for wrong in [
            r#"{"robot": "c", "ok": null, "error": null}"#,
            r#"{"robot": "c", "ok": {"u": [0, 0], "status": "optimal", "violation": 0, "map_version": 1, "least": null, "barriers": [], "compute_us": 1}, "error": {"code": "storage", "message": "x"}}"#,
        ] {
            let e = Format::Json
                .decode_reply::<BatchResult>(wrong.as_bytes())
                .unwrap_err();
            assert!(e.message.contains("not exactly one"), "{}", e.message);
        }
    }

    #[test]
    fn version_is_checked() {
        assert_eq!(check_version(None), Ok(PROTOCOL_VERSION));
        assert_eq!(check_version(Some(&version_attachment())), Ok(9));
        for old in [
            &b"polycbf/1"[..],
            b"polycbf/2",
            b"polycbf/3",
            b"polycbf/4",
            b"polycbf/5",
            b"polycbf/6",
            b"polycbf/7",
            b"polycbf/8",
            b"polycbf/10",
            b"polycbf/0",
            b"polycbf/",
            b"x",
            b"\xff",
        ] {
            let e = check_version(Some(old)).unwrap_err();
            assert_eq!(e.code, ErrorCode::VersionMismatch);
            assert!(
                e.message.contains("this server speaks polycbf/9 "),
                "{}",
                e.message
            );
        }
    }
}
