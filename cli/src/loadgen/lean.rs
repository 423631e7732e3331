//! What the load generator reads of a reply: each robot's `u`, its status and its least
//! `h`. A batch reply of 1,000 robots carries some 13,000 barriers, and decoding each into
//! a [`BarrierReply`](polycbf_proto::BarrierReply) (a string and two vectors) took a
//! millisecond of every tick; these types read the same bytes, in either encoding, and
//! keep only that.
//!
//! Each type mirrors its wire message field by field, in order (postcard has no names),
//! and skips what it does not keep without allocating.

use std::fmt;

use polycbf_proto::{BarrierKind, ErrorBody, FilterOutcome, FilterReply};
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;

/// One robot's reply, as much of it as the load generator uses.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Summary {
    /// Input to apply.
    pub u: Vec<f64>,
    /// How the filter's QP ended.
    pub status: FilterOutcome,
    /// The least `h` of its barriers, if it had any.
    pub min_h: Option<f64>,
}

impl From<&FilterReply> for Summary {
    fn from(reply: &FilterReply) -> Self {
        Self {
            u: reply.u.clone(),
            status: reply.status,
            min_h: reply.barriers.iter().map(|b| b.h).reduce(f64::min),
        }
    }
}

/// A [`polycbf_proto::BatchReply`], summarised.
#[derive(Debug, Deserialize)]
pub(super) struct LeanBatchReply {
    /// Version of the map used (read to stay in step with the layout).
    #[allow(dead_code)]
    pub map_version: u64,
    /// One per robot, in request order.
    pub results: Vec<LeanResult>,
}

/// A [`polycbf_proto::BatchResult`]: exactly one of `ok` and `error`, as there.
#[derive(Debug, Deserialize)]
pub(super) struct LeanResult {
    /// Robot name.
    pub robot: String,
    /// Its reply.
    pub ok: Option<LeanReply>,
    /// Or why it has none.
    pub error: Option<ErrorBody>,
}

impl LeanResult {
    /// The summary, or the error; a result with both or neither is an error naming the
    /// robot.
    pub(super) fn outcome(self) -> Result<Summary, String> {
        match (self.ok, self.error) {
            (Some(ok), None) => Ok(ok.into()),
            (None, Some(e)) => Err(e.to_string()),
            (ok, _) => Err(format!(
                "batch result of {:?} has {} of ok and error, not exactly one",
                self.robot,
                if ok.is_some() { "both" } else { "neither" }
            )),
        }
    }
}

/// A [`FilterReply`].
#[derive(Debug, Deserialize)]
pub(super) struct LeanReply {
    u: Vec<f64>,
    status: FilterOutcome,
    #[allow(dead_code)]
    violation: f64,
    #[allow(dead_code)]
    map_version: u64,
    barriers: Vec<LeanBarrier>,
    #[allow(dead_code)]
    compute_us: f64,
}

impl From<LeanReply> for Summary {
    fn from(reply: LeanReply) -> Self {
        Self {
            u: reply.u,
            status: reply.status,
            min_h: reply.barriers.iter().map(|b| b.h).reduce(f64::min),
        }
    }
}

/// A [`polycbf_proto::BarrierReply`]: its `h`, the rest read and dropped.
#[derive(Debug, Deserialize)]
struct LeanBarrier {
    #[allow(dead_code)]
    kind: BarrierKind,
    #[allow(dead_code)]
    id: SkipStr,
    h: f64,
    #[allow(dead_code)]
    sd: f64,
    #[allow(dead_code)]
    grad: SkipNumbers,
    #[allow(dead_code)]
    lf_h: f64,
    #[allow(dead_code)]
    lg_h: SkipNumbers,
    #[allow(dead_code)]
    z: [f64; 2],
}

/// A string, read and dropped.
#[derive(Debug)]
struct SkipStr;

impl<'de> Deserialize<'de> for SkipStr {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = SkipStr;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a string")
            }
            fn visit_str<E: de::Error>(self, _: &str) -> Result<SkipStr, E> {
                Ok(SkipStr)
            }
        }
        d.deserialize_str(V)
    }
}

/// A sequence of numbers, read and dropped.
#[derive(Debug)]
struct SkipNumbers;

impl<'de> Deserialize<'de> for SkipNumbers {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = SkipNumbers;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a sequence of numbers")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<SkipNumbers, A::Error> {
                while seq.next_element::<f64>()?.is_some() {}
                Ok(SkipNumbers)
            }
        }
        d.deserialize_seq(V)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polycbf_proto::{BarrierReply, BatchReply, BatchResult, ErrorCode, Format};

    fn barrier(kind: BarrierKind, id: &str, h: f64) -> BarrierReply {
        BarrierReply {
            kind,
            id: id.into(),
            h,
            sd: h + 0.05,
            grad: vec![0.5, -0.25, 0.125],
            lf_h: 0.0,
            lg_h: vec![1.0, -2.0],
            z: [0.1, 0.2],
        }
    }

    /// A batch reply read lean gives each robot's `u`, status and least `h` as the full
    /// decode does, in both encodings, errors and barrier-free replies included; a
    /// result with both or neither of `ok` and `error` is refused as there.
    #[test]
    fn the_lean_read_agrees_with_the_full_one() {
        let reply = |k: usize| FilterReply {
            u: vec![0.25 * k as f64, -1.0],
            status: FilterOutcome::ALL[k % 3],
            violation: 0.0,
            map_version: 7,
            barriers: (0..k % 4)
                .map(|j| {
                    let kind =
                        [BarrierKind::Obstacle, BarrierKind::Peer, BarrierKind::Agent][j % 3];
                    barrier(
                        kind,
                        &format!("id \"{j}\" é"),
                        1.0 - 0.3 * j as f64 + k as f64,
                    )
                })
                .collect(),
            compute_us: 3.5,
        };
        let results: Vec<BatchResult> = (0..9)
            .map(|k| BatchResult {
                robot: format!("r{k}"),
                outcome: if k == 4 {
                    Err(ErrorBody::new(ErrorCode::BadDimension, "state: 2 numbers"))
                } else {
                    Ok(reply(k))
                },
            })
            .collect();
        let whole = BatchReply {
            map_version: 7,
            results: results.clone(),
        };
        for format in [Format::Json, Format::Postcard] {
            let lean: LeanBatchReply = format.decode_reply(&format.encode(&whole)).unwrap();
            assert_eq!(lean.results.len(), results.len());
            for (got, want) in lean.results.into_iter().zip(&results) {
                match (&want.outcome, got.outcome()) {
                    (Ok(w), Ok(g)) => assert_eq!(g, Summary::from(w)),
                    (Err(w), Err(g)) => assert!(g.contains(&w.message), "{g}"),
                    (w, g) => panic!("{format:?}: {w:?} read as {g:?}"),
                }
            }
        }
        let both = br#"{"map_version": 1, "results": [{"robot": "c", "ok": null, "error": null}]}"#;
        let lean: LeanBatchReply = Format::Json.decode_reply(both).unwrap();
        let e = lean
            .results
            .into_iter()
            .next()
            .unwrap()
            .outcome()
            .unwrap_err();
        assert!(e.contains("neither"), "{e}");
    }
}
