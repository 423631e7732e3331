//! Every map's table of entries, and how an entry is stored: by name, and listed in the
//! cell of where it was stored.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

use dashmap::mapref::entry::Entry;
use dashmap::DashMap;
use nalgebra::Vector2;
use polycbf_core::grid::{Cell, Lattice, FLEET_CELL};
use polycbf_proto::ContestedRobot;
use rustc_hash::FxBuildHasher;

use super::contest::{is_flip, position, Contest, Event};
use super::entry::{AgentEntry, EntryKind, RobotEntry};
use super::expiry::expired;
use super::extent::{Extent, Extents};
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

/// A robot as the table holds it: its entry, the cell and tag it is listed with, the
/// position of the entry before it (for [`is_flip`]), and its place in the order the
/// table stored entries ([`MapFleet::stored`]).
pub(super) type StoredRobot = (RobotEntry, Cell, Tag, Option<Vector2<f64>>, u64);

/// One map's robots and agents.
/// Keys are hashed with FxHash: names and cells come from the service's own checks, and
/// SipHash over a neighbour search's cells was a tenth of a request's time.
#[derive(Debug, Default)]
pub struct MapFleet {
    pub(super) robots: DashMap<Arc<str>, StoredRobot, FxBuildHasher>,
    pub(super) agents: DashMap<Arc<str>, (AgentEntry, Cell), FxBuildHasher>,
    pub(super) cells: DashMap<Cell, Vec<Member>, FxBuildHasher>,
    /// How far the live entries reach and how fast they move.
    pub(super) extents: Extents,
    /// Robot ids' recent signs of a second sender.
    pub(super) contests: DashMap<Arc<str>, Contest, FxBuildHasher>,
    /// States refused as implausible, counted with every map's ([`Fleet`]'s).
    pub(super) implausible: Arc<AtomicU64>,
    /// Robot entries stored so far: each takes the next number while its shard is held.
    pub(super) stored: AtomicU64,
}

impl MapFleet {
    /// How far from its cell's point any live entry's body may reach while it counts,
    /// metres.
    pub(super) fn reach(&self) -> f64 {
        self.extents.reach()
    }

    /// The largest speed of any live entry, m/s.
    pub fn max_speed(&self) -> f64 {
        self.extents.speed()
    }

    /// Whether the table holds no agent, and no robot but those `skip(name, tag)` names:
    /// then a search that skips them finds nothing. Reads every robot's entry once.
    pub fn holds_only(&self, skip: impl Fn(&str, Tag) -> bool) -> bool {
        self.agents.is_empty() && self.robots.iter().all(|e| skip(e.key(), e.2))
    }

    /// Stores robot `id`'s latest entry, from the batch tagged `tag` or from a request of
    /// its own ([`NO_TAG`]). An entry held since now, after one held that still counted,
    /// is held since that one's start.
    pub fn put_robot(&self, id: &str, mut entry: RobotEntry, tag: Tag) {
        let pose = entry.model.pose(&entry.state);
        let (centre, _) = pose.bounding_circle_of(&entry.shape);
        let cell = lattice().cell_of(&centre);
        let extent = Extent::of_robot(&entry);
        let (at, here) = (entry.at, pose.position());
        let id: Arc<str> = Arc::from(id);
        // The extents change while the entry's shard is held: each entry counted once.
        let (from, flip) = match self.robots.entry(id.clone()) {
            Entry::Occupied(mut o) => {
                let (last, c, was, before, _) = o.get();
                let flip = is_flip(last, *before, here, at);
                // A hold goes on from the last entry while that entry still counted.
                if let (Some(since), Some(then)) = (&mut entry.held_since, last.held_since) {
                    if !expired(last.at, last.ttl, at) {
                        *since = then;
                    }
                }
                self.extents
                    .replace(Some(Extent::of_robot(last)), Some(extent));
                let (from, earlier) = ((*c, *was), position(last));
                let seq = self.stored.fetch_add(1, Ordering::SeqCst) + 1;
                o.insert((entry, cell, tag, Some(earlier), seq));
                (Some(from), flip)
            }
            Entry::Vacant(v) => {
                self.extents.replace(None, Some(extent));
                let seq = self.stored.fetch_add(1, Ordering::SeqCst) + 1;
                v.insert((entry, cell, tag, None, seq));
                (None, false)
            }
        };
        if flip {
            self.record(&id, at, Event::Flip);
        }
        self.move_member(&id, EntryKind::Robot, tag, from, cell);
    }

    /// Stores robot `id`'s entry as another replica made it, unless the table holds a
    /// later one of it (made here or there): a robot that moved to this replica is not
    /// set back by its old one's last entries.
    pub fn put_remote(&self, id: &str, entry: RobotEntry) -> bool {
        if (self.robots.get(id)).is_some_and(|held| held.0.at >= entry.at) {
            return false;
        }
        self.put_robot(id, entry, NO_TAG);
        true
    }

    /// How many robot entries the table has stored: the number of the latest. An entry
    /// takes its number while its shard is held, so a scan that starts after this reads
    /// every entry numbered up to it.
    pub fn stored(&self) -> u64 {
        self.stored.load(Ordering::SeqCst)
    }

    /// The robots' entries this server made, stored after number `after` and up to
    /// `upto` ([`MapFleet::stored`]), that count at `now`: what a replica publishes. By
    /// the store's order, not the entries' times, since a request's entry is stamped when
    /// it arrives and stored once it is answered.
    pub fn made_between(
        &self,
        (after, upto): (u64, u64),
        now: Instant,
    ) -> Vec<(Arc<str>, RobotEntry)> {
        (self.robots.iter())
            .filter(|e| !e.0.remote && e.4 > after && e.4 <= upto)
            .filter(|e| !expired(e.0.at, e.0.ttl, now))
            .map(|e| (e.key().clone(), e.0.clone()))
            .collect()
    }

    /// The robots' entries this server made after `since` and that count at `now`.
    pub fn made_since(&self, since: Instant, now: Instant) -> Vec<(Arc<str>, RobotEntry)> {
        (self.robots.iter())
            .filter(|e| !e.0.remote && e.0.at > since && !expired(e.0.at, e.0.ttl, now))
            .map(|e| (e.key().clone(), e.0.clone()))
            .collect()
    }

    /// Stores agent `id`'s latest sample.
    pub fn put_agent(&self, id: &str, entry: AgentEntry) {
        let (centre, _) = entry.pose.bounding_circle_of(&entry.shape);
        let cell = lattice().cell_of(&centre);
        let extent = Extent::of_agent(&entry);
        let id: Arc<str> = Arc::from(id);
        let from = match self.agents.entry(id.clone()) {
            Entry::Occupied(mut o) => {
                let (last, c) = o.get();
                self.extents
                    .replace(Some(Extent::of_agent(last)), Some(extent));
                let c = *c;
                o.insert((entry, cell));
                Some((c, NO_TAG))
            }
            Entry::Vacant(v) => {
                self.extents.replace(None, Some(extent));
                v.insert((entry, cell));
                None
            }
        };
        self.move_member(&id, EntryKind::Agent, NO_TAG, from, cell);
    }
}

/// The most contested robots `status` lists: a sender inventing ids cannot make the
/// status reply grow with them.
pub const MAX_CONTESTED_LISTED: usize = 64;

/// Every map's fleet.
#[derive(Debug, Default)]
pub struct Fleet {
    maps: DashMap<String, Arc<MapFleet>, FxBuildHasher>,
    /// The keys of [`Fleet::batch_tag`], drawn at start.
    pub(super) tag_keys: TagKeys,
    /// Agent samples refused (a put has no reply).
    pub bad_agent_samples: AtomicU64,
    /// Robot states refused as implausible, on every map.
    pub implausible_states: Arc<AtomicU64>,
}

impl Fleet {
    /// Map `map`'s fleet, created on first use.
    pub fn map(&self, map: &str) -> Arc<MapFleet> {
        if let Some(m) = self.maps.get(map) {
            return m.clone();
        }
        let counter = &self.implausible_states;
        self.maps
            .entry(map.to_string())
            .or_insert_with(|| {
                Arc::new(MapFleet {
                    implausible: counter.clone(),
                    ..MapFleet::default()
                })
            })
            .clone()
    }

    /// The [`Tag`] of a batch of robots `names`, in order: a keyed hash under the
    /// fleet's secret keys, never [`NO_TAG`].
    pub fn batch_tag<'a>(&self, names: impl Iterator<Item = &'a str> + Clone) -> Tag {
        self.tag_keys.tag(names)
    }

    /// The robots, on every map, whose ids look shared at `now`: at most
    /// [`MAX_CONTESTED_LISTED`], those with the most refusals and flips first, then by map
    /// and id.
    pub fn contested(&self, now: Instant) -> Vec<ContestedRobot> {
        let mut out: Vec<ContestedRobot> = (self.maps.iter())
            .flat_map(|m| m.contested(m.key(), now))
            .collect();
        let events = |c: &ContestedRobot| std::cmp::Reverse(c.refused + c.flips);
        out.sort_by(|a, b| (events(a), &a.map, &a.robot).cmp(&(events(b), &b.map, &b.robot)));
        out.truncate(MAX_CONTESTED_LISTED);
        out
    }

    /// Frees every map's expired entries and stale contest records.
    pub fn sweep(&self, now: Instant) {
        let maps: Vec<Arc<MapFleet>> = self.maps.iter().map(|m| m.value().clone()).collect();
        for m in maps {
            m.sweep(now);
        }
    }

    /// Every map's fleet, with its name.
    pub fn maps(&self) -> Vec<(String, Arc<MapFleet>)> {
        (self.maps.iter())
            .map(|m| (m.key().clone(), m.value().clone()))
            .collect()
    }

    /// Forgets a map's fleet (the map was deleted).
    pub fn drop_map(&self, map: &str) {
        self.maps.remove(map);
    }
}
