//! Where a filter's time goes on the server: a clock that marks the end of each phase of
//! a query, from Zenoh's callback to the reply sent, and the sums over every filter
//! answered, apart for those computed on Zenoh's thread and those a worker computed.
//!
//! Off unless [`ServerConfig::time_phases`](crate::ServerConfig::time_phases) is set: a
//! clock that is off reads no time, so a server that does not measure pays one branch a
//! phase. On, a query reads the time once a phase (about 30 ns each here) and adds it to
//! shared counters once it is answered.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A phase of a filter, in the order a query passes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// From Zenoh's callback to the start of the compute on its thread or a worker's:
    /// parsing the key, and for a worker the time in the queue.
    Wait,
    /// Decoding the request.
    Decode,
    /// Resolving it against its map: model, shape, parameters, the obstacles in reach.
    Resolve,
    /// Its plausibility, the fleet's neighbour search, the nearest kept, the budget.
    Neighbours,
    /// The filter itself: configuration obstacles, signed distances, barriers, the QP.
    Filter,
    /// Encoding the reply.
    Encode,
    /// Storing the robot's fleet entry.
    Store,
    /// Handing the reply and the query's end to Zenoh.
    Send,
}

impl Phase {
    /// Every phase, in order.
    pub const ALL: [Phase; 8] = [
        Phase::Wait,
        Phase::Decode,
        Phase::Resolve,
        Phase::Neighbours,
        Phase::Filter,
        Phase::Encode,
        Phase::Store,
        Phase::Send,
    ];

    /// Its name in a breakdown.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Wait => "wait",
            Phase::Decode => "decode",
            Phase::Resolve => "resolve",
            Phase::Neighbours => "neighbours",
            Phase::Filter => "filter",
            Phase::Encode => "encode",
            Phase::Store => "store",
            Phase::Send => "send",
        }
    }
}

const PHASES: usize = Phase::ALL.len();

/// One query's phases: each [`Clock::lap`] charges the time since the one before to its
/// phase.
#[derive(Debug, Clone)]
pub struct Clock {
    last: Option<Instant>,
    spent: [Duration; PHASES],
}

impl Clock {
    /// A clock that reads no time.
    pub fn off() -> Self {
        Self {
            last: None,
            spent: [Duration::ZERO; PHASES],
        }
    }

    /// A clock running since `start` if `on`, else [`Clock::off`].
    pub fn since(start: Instant, on: bool) -> Self {
        Self {
            last: on.then_some(start),
            ..Self::off()
        }
    }

    /// Charges the time since the last lap to `phase`.
    #[inline]
    pub fn lap(&mut self, phase: Phase) {
        if let Some(last) = self.last {
            let now = Instant::now();
            self.spent[phase as usize] += now - last;
            self.last = Some(now);
        }
    }

    fn is_on(&self) -> bool {
        self.last.is_some()
    }
}

/// Where a filter was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Path {
    /// On Zenoh's thread, in its callback.
    Inline,
    /// On a worker, after the queue.
    Worker,
}

/// The sums over the filters answered on one path.
#[derive(Debug, Default)]
struct Sums {
    count: AtomicU64,
    work_units: AtomicU64,
    ns: [AtomicU64; PHASES],
}

/// The phase sums of a server's filters, by path.
#[derive(Debug, Default)]
pub(crate) struct PhaseStats {
    inline: Sums,
    worker: Sums,
}

impl PhaseStats {
    /// Adds a filter answered on `path`, of `work_units` (see `service::Prepared`), timed
    /// by `clock` (nothing if it was off).
    pub(crate) fn add(&self, path: Path, work_units: usize, clock: &Clock) {
        if !clock.is_on() {
            return;
        }
        let sums = match path {
            Path::Inline => &self.inline,
            Path::Worker => &self.worker,
        };
        sums.count.fetch_add(1, Ordering::Relaxed);
        sums.work_units
            .fetch_add(work_units as u64, Ordering::Relaxed);
        for (sum, spent) in sums.ns.iter().zip(clock.spent) {
            sum.fetch_add(spent.as_nanos() as u64, Ordering::Relaxed);
        }
    }

    pub(crate) fn breakdown(&self) -> Breakdown {
        let of = |s: &Sums| {
            let count = s.count.load(Ordering::Relaxed);
            let mean = |sum: &AtomicU64| sum.load(Ordering::Relaxed) as f64 / count.max(1) as f64;
            PathBreakdown {
                count,
                work_units: mean(&s.work_units),
                us: std::array::from_fn(|k| mean(&s.ns[k]) / 1e3),
            }
        };
        Breakdown {
            inline: of(&self.inline),
            worker: of(&self.worker),
        }
    }
}

/// The mean time a filter spent in each phase, on one path.
#[derive(Debug, Clone, PartialEq)]
pub struct PathBreakdown {
    /// Filters answered (with a reply, not an error) and timed.
    pub count: u64,
    /// Their mean work, in the budget's units (see `MAX_REQUEST_WORK`).
    pub work_units: f64,
    /// Mean microseconds in each phase, in the order of [`Phase::ALL`].
    pub us: [f64; PHASES],
}

impl PathBreakdown {
    /// Mean microseconds in `phase`.
    pub fn of(&self, phase: Phase) -> f64 {
        self.us[phase as usize]
    }

    /// Mean microseconds from Zenoh's callback to the reply sent.
    pub fn total(&self) -> f64 {
        self.us.iter().sum()
    }
}

/// Where the time of a server's filters went, on each path.
#[derive(Debug, Clone, PartialEq)]
pub struct Breakdown {
    /// Those computed on Zenoh's thread.
    pub inline: PathBreakdown,
    /// Those a worker computed.
    pub worker: PathBreakdown,
}

impl std::fmt::Display for Breakdown {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:<8} {:>9} {:>7}", "path", "filters", "work")?;
        for phase in Phase::ALL {
            write!(f, " {:>10}", phase.name())?;
        }
        writeln!(f, " {:>8}", "total µs")?;
        for (name, p) in [("inline", &self.inline), ("worker", &self.worker)] {
            write!(f, "{name:<8} {:>9} {:>7.0}", p.count, p.work_units)?;
            for phase in Phase::ALL {
                write!(f, " {:>10.2}", p.of(phase))?;
            }
            writeln!(f, " {:>8.2}", p.total())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A clock that is off charges nothing and adds nothing; one that is on charges each
    /// lap to its phase, and the laps sum to the time since its start.
    #[test]
    fn laps_are_charged_to_their_phase() {
        let stats = PhaseStats::default();
        let mut off = Clock::off();
        off.lap(Phase::Decode);
        stats.add(Path::Inline, 10, &off);
        assert_eq!(stats.breakdown().inline.count, 0);

        let start = Instant::now();
        let mut on = Clock::since(start, true);
        std::thread::sleep(Duration::from_millis(2));
        on.lap(Phase::Filter);
        on.lap(Phase::Send);
        let elapsed = start.elapsed();
        assert!(on.spent[Phase::Filter as usize] >= Duration::from_millis(2));
        assert_eq!(on.spent[Phase::Decode as usize], Duration::ZERO);
        assert!(on.spent.iter().sum::<Duration>() <= elapsed);
        stats.add(Path::Worker, 10, &on);
        let b = stats.breakdown();
        assert_eq!((b.inline.count, b.worker.count), (0, 1));
        assert_eq!(b.worker.work_units, 10.0);
        // Sums in whole nanoseconds, reported in microseconds: 1 ns of rounding a phase.
        let total: f64 = on.spent.iter().map(|d| d.as_secs_f64() * 1e6).sum();
        assert!((b.worker.total() - total).abs() < 1e-2, "{b}");
    }
}
