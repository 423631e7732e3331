//! What a run counts as it goes: latency histograms and the replies and misses of each
//! second, shared by the live counters and the report.

use hdrhistogram::Histogram;
use serde::Serialize;

/// Latencies are recorded up to a minute, µs.
pub const MAX_LATENCY_US: u64 = 60_000_000;

/// A latency histogram: 1 µs to a minute, three significant digits.
pub fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, MAX_LATENCY_US, 3).expect("valid bounds")
}

/// Replies and misses per second of the run.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Timeline {
    /// Replies received in time, per second.
    pub ok: Vec<u64>,
    /// Robot ticks without a control, per second.
    pub misses: Vec<u64>,
}

impl Timeline {
    fn grow(&mut self, second: usize) {
        if self.ok.len() <= second {
            self.ok.resize(second + 1, 0);
            self.misses.resize(second + 1, 0);
        }
    }

    pub(super) fn add_ok(&mut self, second: usize) {
        self.grow(second);
        self.ok[second] += 1;
    }

    pub(super) fn add_misses(&mut self, second: usize, n: u64) {
        self.grow(second);
        self.misses[second] += n;
    }
}
