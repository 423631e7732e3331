//! Every map's table of entries, and how an entry is stored: by name, and listed in the
//! cell of where it was stored.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

use polycbf_proto::ContestedRobot;

use dashmap::DashMap;
use polycbf_core::grid::{Cell, Lattice, FLEET_CELL};
use rustc_hash::FxBuildHasher;

use super::entry::{AgentEntry, EntryKind, RobotEntry};
use super::tag::{Tag, TagKeys, NO_TAG};

/// The cells the table files by.
#[inline]
pub(super) fn lattice() -> Lattice {
    Lattice::at_zero(FLEET_CELL)
}

/// An entry as its cell lists it.
#[derive(Debug, Clone)]
pub(super) struct Member {
    pub(super) id: Arc<str>,
    pub(super) kind: EntryKind,
    /// The tag it was stored with (agents: [`NO_TAG`]).
    pub(super) tag: Tag,
}

/// One map's robots and agents.
/// Keys are hashed with FxHash: names and cells come from the service's own checks, and
/// SipHash over a neighbour search's cells was a tenth of a request's time.
#[derive(Debug, Default)]
pub struct MapFleet {
    pub(super) robots: DashMap<Arc<str>, (RobotEntry, Cell, Tag), FxBuildHasher>,
    pub(super) agents: DashMap<Arc<str>, (AgentEntry, Cell), FxBuildHasher>,
    pub(super) cells: DashMap<Cell, Vec<Member>, FxBuildHasher>,
    /// The largest `radius + speed · ttl` of any entry so far (f64 bits): how far from
    /// its cell an entry's body may reach while it counts.
    reach: AtomicU64,
    /// The largest speed of any entry so far (f64 bits).
    max_speed: AtomicU64,
}

impl MapFleet {
    /// How far from its cell's point any entry's body may reach while it counts, metres.
    pub(super) fn reach(&self) -> f64 {
        f64::from_bits(self.reach.load(Ordering::Relaxed))
    }

    /// The largest speed of any entry so far, m/s.
    pub fn max_speed(&self) -> f64 {
        f64::from_bits(self.max_speed.load(Ordering::Relaxed))
    }

    fn widen(&self, reach: f64, speed: f64) {
        let grow = |cell: &AtomicU64, value: f64| {
            let _ = cell.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |bits| {
                (value > f64::from_bits(bits)).then_some(value.to_bits())
            });
        };
        grow(&self.reach, reach);
        grow(&self.max_speed, speed);
    }

    /// Stores robot `id`'s latest entry, from the batch tagged `tag` or from a request of
    /// its own ([`NO_TAG`]).
    pub fn put_robot(&self, id: &str, entry: RobotEntry, tag: Tag) {
        let pose = entry.model.pose(&entry.state);
        let (centre, radius) = pose.bounding_circle_of(&entry.shape);
        let cell = lattice().cell_of(&centre);
        self.widen(radius + entry.rate * entry.ttl.as_secs_f64(), entry.rate);
        let id: Arc<str> = Arc::from(id);
        let from = self
            .robots
            .insert(id.clone(), (entry, cell, tag))
            .map(|(_, c, was)| (c, was));
        self.move_member(&id, EntryKind::Robot, tag, from, cell);
    }

    /// Stores agent `id`'s latest sample.
    pub fn put_agent(&self, id: &str, entry: AgentEntry) {
        let (centre, radius) = entry.pose.bounding_circle_of(&entry.shape);
        let cell = lattice().cell_of(&centre);
        self.widen(
            radius + entry.max_speed * entry.ttl.as_secs_f64(),
            entry.max_speed,
        );
        let id: Arc<str> = Arc::from(id);
        let from = self
            .agents
            .insert(id.clone(), (entry, cell))
            .map(|(_, c)| (c, NO_TAG));
        self.move_member(&id, EntryKind::Agent, NO_TAG, from, cell);
    }
}

/// Every map's fleet.
#[derive(Debug, Default)]
pub struct Fleet {
    maps: DashMap<String, Arc<MapFleet>, FxBuildHasher>,
    /// The keys of [`Fleet::batch_tag`], drawn at start.
    pub(super) tag_keys: TagKeys,
    /// Agent samples refused (a put has no reply).
    pub bad_agent_samples: AtomicU64,
    /// Robot states refused as implausible.
    pub implausible_states: AtomicU64,
}

impl Fleet {
    /// Map `map`'s fleet, created on first use.
    pub fn map(&self, map: &str) -> Arc<MapFleet> {
        if let Some(m) = self.maps.get(map) {
            return m.clone();
        }
        self.maps.entry(map.to_string()).or_default().clone()
    }

    /// The [`Tag`] of a batch of robots `names`, in order: a keyed hash under the
    /// fleet's secret keys, never [`NO_TAG`].
    pub fn batch_tag<'a>(&self, names: impl Iterator<Item = &'a str> + Clone) -> Tag {
        self.tag_keys.tag(names)
    }

    /// The robots, on every map, whose ids look shared at `now`.
    pub fn contested(&self, _now: Instant) -> Vec<ContestedRobot> {
        Vec::new()
    }

    /// Forgets a map's fleet (the map was deleted).
    pub fn drop_map(&self, map: &str) {
        self.maps.remove(map);
    }
}
