//! A reply read for what a load generator keeps of it: each robot's `u`, its status and
//! its least `h`. A batch reply of 1,000 robots carries some 13,000 barriers, and decoding
//! each into a [`BarrierReply`] (a string and two vectors) takes a millisecond of every
//! tick; a [`ReplySummary`] reads the same bytes, in either encoding, through the same
//! definition ([`FilterReply`] with [`Summarised`] storage), and allocates nothing per
//! barrier.

use std::fmt;

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;

use super::batch::BatchReply;
use super::filter::{BarrierReply, FilterReply};
use super::storage::{Storage, Summarised};

/// A [`FilterReply`] read for its input, status and least `h` ([`ReplySummary::min_h`]).
pub type ReplySummary = FilterReply<Summarised>;

/// A [`BatchReply`] whose replies are [`ReplySummary`]s.
pub type BatchReplySummary = BatchReply<Summarised>;

impl ReplySummary {
    /// The least `h` of its barriers, if it had any.
    pub fn min_h(&self) -> Option<f64> {
        self.barriers.0
    }
}

impl From<&FilterReply> for ReplySummary {
    fn from(reply: &FilterReply) -> Self {
        FilterReply {
            u: reply.u.clone(),
            status: reply.status,
            violation: reply.violation,
            map_version: reply.map_version,
            barriers: LeastH(reply.min_h()),
            compute_us: reply.compute_us,
        }
    }
}

/// A reply's barriers, folded on decode into their least `h` (`None` without barriers).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LeastH(pub Option<f64>);

impl<'de> Deserialize<'de> for LeastH {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Fold;
        impl<'de> Visitor<'de> for Fold {
            type Value = LeastH;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a sequence of barriers")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<LeastH, A::Error> {
                let mut least: Option<f64> = None;
                while let Some(b) = seq.next_element::<BarrierReply<Summarised>>()? {
                    least = Some(least.map_or(b.h, |h| h.min(b.h)));
                }
                Ok(LeastH(least))
            }
        }
        d.deserialize_seq(Fold)
    }
}

/// A string, read and dropped (postcard cannot skip what it is not told the type of).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SkippedStr;

impl<'de> Deserialize<'de> for SkippedStr {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Skip;
        impl Visitor<'_> for Skip {
            type Value = SkippedStr;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a string")
            }
            fn visit_str<E: de::Error>(self, _: &str) -> Result<SkippedStr, E> {
                Ok(SkippedStr)
            }
        }
        d.deserialize_str(Skip)
    }
}

/// A sequence of numbers, read and dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SkippedNumbers;

impl<'de> Deserialize<'de> for SkippedNumbers {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Skip;
        impl<'de> Visitor<'de> for Skip {
            type Value = SkippedNumbers;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a sequence of numbers")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<SkippedNumbers, A::Error> {
                while seq.next_element::<f64>()?.is_some() {}
                Ok(SkippedNumbers)
            }
        }
        d.deserialize_seq(Skip)
    }
}

impl Storage for Summarised {
    type Id = SkippedStr;
    type Input = Vec<f64>;
    type Row = SkippedNumbers;
    type Barriers = LeastH;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{BarrierKind, BatchResult, FilterOutcome};
    use crate::{ErrorBody, ErrorCode, Format};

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

    /// A batch reply read as summaries gives each robot's `u`, status and least `h` as the
    /// full decode does, in both encodings, errors and barrier-free replies included; a
    /// result with both or neither of `ok` and `error` is refused as there.
    #[test]
    fn the_summary_agrees_with_the_full_read() {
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
            let summary: BatchReplySummary = format.decode_reply(&format.encode(&whole)).unwrap();
            assert_eq!(summary.map_version, whole.map_version);
            assert_eq!(summary.results.len(), results.len());
            for (got, want) in summary.results.into_iter().zip(&results) {
                assert_eq!(got.robot, want.robot);
                match (&want.outcome, got.outcome) {
                    (Ok(w), Ok(g)) => {
                        assert_eq!(g, ReplySummary::from(w));
                        assert_eq!(g.min_h(), w.min_h());
                    }
                    (Err(w), Err(g)) => assert_eq!(&g, w),
                    (w, g) => panic!("{format:?}: {w:?} read as {g:?}"),
                }
            }
            let single: ReplySummary = format.decode_reply(&format.encode(&reply(3))).unwrap();
            assert_eq!(single, ReplySummary::from(&reply(3)));
        }
        let neither =
            br#"{"map_version": 1, "results": [{"robot": "c", "ok": null, "error": null}]}"#;
        let e = Format::Json
            .decode_reply::<BatchReplySummary>(neither)
            .unwrap_err();
        assert!(e.message.contains("neither"), "{}", e.message);
    }
}
