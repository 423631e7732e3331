//! How long a robot went without a control: the gap between two answered replies.
//!
//! A robot that misses a tick brakes and asks again at the next one, so the deadline
//! misses count the ticks lost but not how long the longest outage was; with a server
//! that dies, or a side whose server is gone, that is the figure a failover must keep
//! short. A gap runs from the send time of a robot's last answered request to the arrival
//! of its next answered reply: in a run without a miss, one period plus a latency. Before
//! the first answer it runs from the first request's send time; a gap still open at the
//! run's end is closed there. An answered reply is one the robot could drive on: in time
//! and decoded (an infeasible status counts; the service answered, and the robot brakes
//! on it by the service's word). Times are offsets from the start of the robot's loop.

use std::time::Duration;

/// A robot whose worst gap is longer than this had an outage, not a late reply: the
/// report counts such robots.
pub const GAP_LIMIT: Duration = Duration::from_millis(100);

/// One robot's gaps so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Gaps {
    /// Send time of the last answered request, or of the first request before any answer
    /// (`None` before the first request, and once closed).
    since: Option<Duration>,
    /// The longest gap closed so far.
    worst: Duration,
}

impl Gaps {
    /// A request sent at `sent`, its usable reply arrived at `arrived` (`None`: no reply,
    /// an error, a late or undecodable one).
    pub fn record(&mut self, sent: Duration, arrived: Option<Duration>) {
        let since = *self.since.get_or_insert(sent);
        if let Some(arrived) = arrived {
            self.worst = self.worst.max(arrived.saturating_sub(since));
            self.since = Some(sent);
        }
    }

    /// Ends the run at `end`: a gap still open is closed there.
    pub fn close(&mut self, end: Duration) {
        if let Some(since) = self.since.take() {
            self.worst = self.worst.max(end.saturating_sub(since));
        }
    }

    /// The longest gap closed so far (all of them, once [`Gaps::close`]d).
    pub fn worst(&self) -> Duration {
        self.worst
    }
}

/// The worst gap of a robot that sent `requests` (send time, arrival of a usable reply)
/// in order, in a run that ended at `end`.
pub fn worst_gap(requests: &[(Duration, Option<Duration>)], end: Duration) -> Duration {
    let mut gaps = Gaps::default();
    for &(sent, arrived) in requests {
        gaps.record(sent, arrived);
    }
    gaps.close(end);
    gaps.worst()
}

/// The `q`-quantile of `values` by the nearest rank (the smallest value with at least `q`
/// of them at or below it); zero for none.
pub fn quantile(mut values: Vec<Duration>, q: f64) -> Duration {
    if values.is_empty() {
        return Duration::ZERO;
    }
    values.sort_unstable();
    // Less a hair, so that a product that rounds just above a whole rank keeps it.
    let rank = (q.clamp(0.0, 1.0) * values.len() as f64 - 1e-9).ceil() as usize;
    values[rank.clamp(1, values.len()) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    /// Every tick answered at 50 Hz: the worst gap is one period plus the slowest
    /// following reply, and the run's end closes the last one within a period.
    #[test]
    fn a_run_without_a_miss_has_gaps_of_a_period_and_a_latency() {
        let requests = [
            (ms(0), Some(ms(1))),
            (ms(20), Some(ms(22))),
            (ms(40), Some(ms(47))),
            (ms(60), Some(ms(61))),
        ];
        // 47 - 20: the period and the 7 ms reply; the end at 75 closes 75 - 60.
        assert_eq!(worst_gap(&requests, ms(75)), ms(27));
        assert_eq!(worst_gap(&requests[..1], ms(5)), ms(5));
    }

    /// Three missed ticks: the gap runs from the send time of the last answered request
    /// to the arrival of the next answered reply, not from the first miss.
    #[test]
    fn misses_stretch_the_gap_from_the_last_answered_request() {
        let requests = [
            (ms(0), Some(ms(1))),
            (ms(20), Some(ms(21))),
            (ms(40), None),
            (ms(60), None),
            (ms(80), None),
            (ms(100), Some(ms(103))),
            (ms(120), Some(ms(121))),
        ];
        assert_eq!(worst_gap(&requests, ms(130)), ms(83));
    }

    /// A robot whose server died keeps its gap open to the run's end; one never answered
    /// has a gap from its first request to the end.
    #[test]
    fn a_gap_still_open_at_the_end_runs_to_the_end() {
        let died = [(ms(10), Some(ms(11))), (ms(30), None), (ms(50), None)];
        assert_eq!(worst_gap(&died, ms(1000)), ms(990));
        let never = [(ms(7), None), (ms(27), None)];
        assert_eq!(worst_gap(&never, ms(1000)), ms(993));
        assert_eq!(worst_gap(&[], ms(1000)), Duration::ZERO);
        // Closing twice adds nothing.
        let mut gaps = Gaps::default();
        gaps.record(ms(7), None);
        gaps.close(ms(100));
        gaps.close(ms(500));
        assert_eq!(gaps.worst(), ms(93));
    }

    #[test]
    fn quantile_is_the_nearest_rank() {
        let values: Vec<Duration> = (1..=200).map(ms).collect();
        assert_eq!(quantile(values.clone(), 0.99), ms(198));
        assert_eq!(quantile(values.clone(), 0.5), ms(100));
        assert_eq!(quantile(values, 1.0), ms(200));
        assert_eq!(quantile(vec![ms(3), ms(1), ms(2)], 0.99), ms(3));
        assert_eq!(quantile(vec![ms(4)], 0.0), ms(4));
        assert_eq!(quantile(Vec::new(), 0.99), Duration::ZERO);
    }
}
