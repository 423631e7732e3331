//! An entry counts for its TTL from when it was stored; past it, a search that meets it
//! drops it, and the table leaves it out.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::entry::EntryKind;
use super::table::MapFleet;

/// Whether an entry stored `at` with `ttl` has expired by `now`.
#[inline]
pub(super) fn expired(at: Instant, ttl: Duration, now: Instant) -> bool {
    now.saturating_duration_since(at) > ttl
}

impl MapFleet {
    /// Drops `id` if it has expired by `now`.
    pub(super) fn forget(&self, id: &Arc<str>, kind: EntryKind, now: Instant) {
        let cell = match kind {
            EntryKind::Robot => self
                .robots
                .remove_if(id, |_, (e, _, _)| expired(e.at, e.ttl, now))
                .map(|(_, (_, c, _))| c),
            EntryKind::Agent => self
                .agents
                .remove_if(id, |_, (e, _)| expired(e.at, e.ttl, now))
                .map(|(_, (_, c))| c),
        };
        if let Some(c) = cell {
            self.leave(c, id, kind);
        }
    }
}
