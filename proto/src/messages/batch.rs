//! A batch: many robots filtered at one snapshot, one result per robot, each either a
//! reply or an error.

use std::fmt::Debug;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::filter::{FilterReply, FilterRequest};
use super::storage::{Owned, Storage};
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

/// One robot's outcome in a batch: its reply or its error, never both, never neither; the
/// reply held as `S` says (see [`FilterReply`]), the robot's name an `N` (a `&str` to
/// encode a result borrowed).
///
/// On the wire, `{"robot", "ok": reply or null, "error": error or null}` (postcard: the
/// same three fields in order, `ok` and `error` as options); a message with both or
/// neither is refused on decode.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchResult<S: Storage = Owned, N = String> {
    /// Robot name.
    pub robot: N,
    /// Its reply, or why it has none.
    pub outcome: Result<FilterReply<S>, ErrorBody>,
}

impl<S: Storage, N> BatchResult<S, N> {
    /// The reply, when the robot succeeded.
    pub fn ok(&self) -> Option<&FilterReply<S>> {
        self.outcome.as_ref().ok()
    }

    /// The error, when the robot failed.
    pub fn error(&self) -> Option<&ErrorBody> {
        self.outcome.as_ref().err()
    }
}

/// A [`BatchResult`] as it travels: encoded from references, decoded into values.
#[derive(Serialize, Deserialize)]
struct OnTheWire<N, R, E> {
    robot: N,
    ok: Option<R>,
    error: Option<E>,
}

impl<S: Storage, N: Serialize> Serialize for BatchResult<S, N>
where
    FilterReply<S>: Serialize,
{
    fn serialize<Ser: Serializer>(&self, s: Ser) -> Result<Ser::Ok, Ser::Error> {
        OnTheWire {
            robot: &self.robot,
            ok: self.ok(),
            error: self.error(),
        }
        .serialize(s)
    }
}

impl<'de, S: Storage, N: Deserialize<'de> + Debug> Deserialize<'de> for BatchResult<S, N>
where
    FilterReply<S>: Deserialize<'de>,
{
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let r = OnTheWire::<N, FilterReply<S>, ErrorBody>::deserialize(d)?;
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

/// The reply to a batch: one result per robot, in request order, held as `S` says (see
/// [`FilterReply`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(bound(
    serialize = "BatchResult<S>: Serialize",
    deserialize = "BatchResult<S>: Deserialize<'de>"
))]
pub struct BatchReply<S: Storage = Owned> {
    /// Version of the map used.
    pub map_version: u64,
    /// Results.
    pub results: Vec<BatchResult<S>>,
}
