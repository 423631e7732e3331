//! How far the live entries' bodies may reach from their cells, and how fast they move:
//! the two terms a neighbour search widens by. Each is the largest over the entries in
//! the table now, kept as a counted set of every entry's value, so that it falls again
//! when the entry that set it is replaced, expires or is swept: one fast or large sample
//! widens the searches only while it counts.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, PoisonError};

use super::entry::{AgentEntry, RobotEntry};

/// Values are rounded up to this many parts of a metre (or m/s), so that a robot whose
/// bounds barely change from tick to tick keeps the same extent and its puts leave the
/// counted sets alone.
const STEPS_PER_UNIT: f64 = 16.0;

/// One entry's share of the search: its reach (`radius + speed · ttl`, metres) and its
/// speed (m/s), each rounded up to a [`STEPS_PER_UNIT`] step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Extent {
    reach: f64,
    speed: f64,
}

impl Extent {
    fn new(reach: f64, speed: f64) -> Self {
        // A NaN would sort anywhere; inputs are checked finite, so this is a backstop.
        let up = |x: f64| {
            if x.is_nan() {
                f64::MAX
            } else {
                (x.max(0.0) * STEPS_PER_UNIT).ceil() / STEPS_PER_UNIT
            }
        };
        Self {
            reach: up(reach),
            speed: up(speed),
        }
    }

    /// A robot entry's: its bounding circle's radius plus what its bounds let it cover in
    /// its TTL.
    pub(super) fn of_robot(e: &RobotEntry) -> Self {
        let (_, radius) = e.shape.bounding_circle();
        Self::new(radius + e.rate * e.ttl.as_secs_f64(), e.rate)
    }

    /// An agent entry's, at its `max_speed`.
    pub(super) fn of_agent(e: &AgentEntry) -> Self {
        let (_, radius) = e.shape.bounding_circle();
        Self::new(radius + e.max_speed * e.ttl.as_secs_f64(), e.max_speed)
    }
}

/// Counted sets of the live entries' reaches and speeds, and their maxima for readers.
#[derive(Debug, Default)]
pub(super) struct Extents {
    counts: Mutex<Counts>,
    /// The largest reach in `counts` (f64 bits), read without the lock.
    reach: AtomicU64,
    /// The largest speed in `counts` (f64 bits).
    speed: AtomicU64,
}

#[derive(Debug, Default)]
struct Counts {
    /// Keyed by the value's bits: for non-negative floats they sort as the values do.
    reach: BTreeMap<u64, usize>,
    speed: BTreeMap<u64, usize>,
}

fn add(set: &mut BTreeMap<u64, usize>, value: f64) {
    *set.entry(value.to_bits()).or_default() += 1;
}

fn remove(set: &mut BTreeMap<u64, usize>, value: f64) {
    if let Some(n) = set.get_mut(&value.to_bits()) {
        *n -= 1;
        if *n == 0 {
            set.remove(&value.to_bits());
        }
    }
}

fn largest(set: &BTreeMap<u64, usize>) -> u64 {
    set.keys().next_back().copied().unwrap_or(0)
}

impl Extents {
    /// The largest reach of a live entry, metres (0 with none).
    pub(super) fn reach(&self) -> f64 {
        f64::from_bits(self.reach.load(Ordering::Relaxed))
    }

    /// The largest speed of a live entry, m/s (0 with none).
    pub(super) fn speed(&self) -> f64 {
        f64::from_bits(self.speed.load(Ordering::Relaxed))
    }

    /// An entry of extent `old` (none: a new entry) now has extent `new` (none: it is
    /// gone). The caller holds the entry's shard, so that each entry's extent is counted
    /// exactly once.
    pub(super) fn replace(&self, old: Option<Extent>, new: Option<Extent>) {
        if old == new {
            return;
        }
        let mut counts = self.counts.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(e) = old {
            remove(&mut counts.reach, e.reach);
            remove(&mut counts.speed, e.speed);
        }
        if let Some(e) = new {
            add(&mut counts.reach, e.reach);
            add(&mut counts.speed, e.speed);
        }
        self.reach.store(largest(&counts.reach), Ordering::Relaxed);
        self.speed.store(largest(&counts.speed), Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_maxima_follow_the_entries_that_are_left() {
        let x = Extents::default();
        let (small, big) = (Extent::new(1.0, 1.0), Extent::new(500.0, 1000.0));
        x.replace(None, Some(small));
        x.replace(None, Some(small));
        x.replace(None, Some(big));
        assert_eq!((x.reach(), x.speed()), (500.0, 1000.0));
        x.replace(Some(big), None);
        assert_eq!((x.reach(), x.speed()), (1.0, 1.0));
        x.replace(Some(small), Some(Extent::new(0.5, 0.5)));
        assert_eq!(
            (x.reach(), x.speed()),
            (1.0, 1.0),
            "one small entry is left"
        );
        x.replace(Some(small), None);
        assert_eq!((x.reach(), x.speed()), (0.5, 0.5));
    }

    #[test]
    fn values_round_up_to_a_step() {
        let e = Extent::new(1.01, 0.0);
        assert_eq!(e.reach, 1.0625);
        assert!(e.reach >= 1.01);
        assert_eq!(Extent::new(f64::NAN, 1.0).reach, f64::MAX);
    }
}
