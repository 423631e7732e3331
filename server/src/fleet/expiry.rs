//! An entry counts for its TTL from when it was stored; past it, a search that meets it
//! drops it, the table leaves it out, and the sweep frees it.

use std::sync::Arc;
use std::time::{Duration, Instant};

use polycbf_core::grid::Cell;

use super::entry::EntryKind;
use super::extent::Extent;
use super::table::MapFleet;

/// How often the server sweeps its fleet tables: an expired entry is freed at most this
/// long after its TTL, whether or not a search meets it, and the search radius falls
/// with it.
pub const SWEEP_PERIOD: Duration = Duration::from_millis(250);

/// Whether an entry stored `at` with `ttl` has expired by `now`.
#[inline]
pub(super) fn expired(at: Instant, ttl: Duration, now: Instant) -> bool {
    now.saturating_duration_since(at) > ttl
}

impl MapFleet {
    /// Drops `id` if it has expired by `now`.
    pub(super) fn forget(&self, id: &Arc<str>, kind: EntryKind, now: Instant) {
        let gone = match kind {
            EntryKind::Robot => self
                .robots
                .remove_if(id, |_, (e, ..)| expired(e.at, e.ttl, now))
                .map(|(_, (e, c, ..))| (c, Extent::of_robot(&e))),
            EntryKind::Agent => self
                .agents
                .remove_if(id, |_, (e, _)| expired(e.at, e.ttl, now))
                .map(|(_, (e, c))| (c, Extent::of_agent(&e))),
        };
        if let Some((c, extent)) = gone {
            // Out of the map, the entry is this call's alone to uncount.
            self.extents.replace(Some(extent), None);
            self.leave(c, id, kind);
        }
    }

    /// Frees every entry expired by `now`, and the contest records with no recent event.
    pub fn sweep(&self, now: Instant) {
        let mut gone: Vec<(Arc<str>, Cell, EntryKind, Extent)> = Vec::new();
        self.robots.retain(|id, (e, c, ..)| {
            let keep = !expired(e.at, e.ttl, now);
            if !keep {
                gone.push((id.clone(), *c, EntryKind::Robot, Extent::of_robot(e)));
            }
            keep
        });
        self.agents.retain(|id, (e, c)| {
            let keep = !expired(e.at, e.ttl, now);
            if !keep {
                gone.push((id.clone(), *c, EntryKind::Agent, Extent::of_agent(e)));
            }
            keep
        });
        for (id, cell, kind, extent) in gone {
            self.extents.replace(Some(extent), None);
            self.leave(cell, &id, kind);
        }
        self.contests.retain(|_, c| c.prune(now));
    }
}
