//! A batch: many robots filtered at one snapshot, one result per robot, each either a
//! reply or an error.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::filter::{FilterReply, FilterRequest};
use crate::error::ErrorBody;

/// One robot of a batch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchItem {
    /// Robot name.
    pub robot: String,
    /// Its request.
    pub request: FilterRequest,
}

/// Many robots against one map: `batch/{map}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchRequest {
    /// The robots, answered in this order.
    pub robots: Vec<BatchItem>,
    /// How long the sender will wait, ms. Robots the server has not reached this long
    /// after receiving the batch are answered `deadline_exceeded` instead of computed, so a
    /// batch its sender has given up on does not hold up the next one. Optional in JSON.
    #[serde(default)]
    pub deadline_ms: Option<f64>,
}

/// One robot's outcome in a batch: its reply or its error, never both, never neither.
///
/// On the wire, `{"robot", "ok": reply or null, "error": error or null}` (postcard: the
/// same three fields in order, `ok` and `error` as options); a message with both or
/// neither is refused on decode.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchResult {
    /// Robot name.
    pub robot: String,
    /// Its reply, or why it has none.
    pub outcome: Result<FilterReply, ErrorBody>,
}

impl BatchResult {
    /// The reply, when the robot succeeded.
    pub fn ok(&self) -> Option<&FilterReply> {
        self.outcome.as_ref().ok()
    }

    /// The error, when the robot failed.
    pub fn error(&self) -> Option<&ErrorBody> {
        self.outcome.as_ref().err()
    }
}

/// A [`BatchResult`] borrowed: the same bytes on the wire, the reply a [`FilterReply`] or a
/// [`FilterReplyView`](super::FilterReplyView).
#[derive(Debug, Serialize)]
pub struct BatchResultView<'a, R> {
    /// Robot name.
    pub robot: &'a str,
    /// Its reply.
    pub ok: Option<&'a R>,
    /// Or why it has none.
    pub error: Option<&'a ErrorBody>,
}

#[derive(Deserialize)]
struct BatchResultIn {
    robot: String,
    ok: Option<FilterReply>,
    error: Option<ErrorBody>,
}

impl Serialize for BatchResult {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        BatchResultView {
            robot: &self.robot,
            ok: self.ok(),
            error: self.error(),
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for BatchResult {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let r = BatchResultIn::deserialize(d)?;
        let outcome = match (r.ok, r.error) {
            (Some(ok), None) => Ok(ok),
            (None, Some(e)) => Err(e),
            (ok, _) => {
                return Err(serde::de::Error::custom(format!(
                    "batch result of {:?} has {} of ok and error, not exactly one",
                    r.robot,
                    if ok.is_some() { "both" } else { "neither" }
                )))
            }
        };
        Ok(BatchResult {
            robot: r.robot,
            outcome,
        })
    }
}

/// The reply to a batch: one result per robot, in request order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BatchReply {
    /// Version of the map used.
    pub map_version: u64,
    /// Results.
    pub results: Vec<BatchResult>,
}
