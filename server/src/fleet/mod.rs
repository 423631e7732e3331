//! The service's view of the fleet, per map: the latest entry of every robot it filtered
//! and of every agent published to it, each counted for its TTL, and the neighbours of a
//! robot found through core's grid of cells, so that a request meets only what is near
//! it.
//!
//! Workers share the table without a global lock: the maps, the entries and the cells
//! are sharded hash maps (`dashmap`), so a robot's update locks one shard of each. No
//! reference into a shard is held across another operation on the same map.
//!
//! An entry is predicted to the moment it is read: a robot from its state under the
//! control it was given, an agent at its constant velocity. How far the real one may be
//! from the prediction is the entry's margin, added to the pair's clearance:
//! `2 (|p'|max + r |θ'|max) age` for a robot (both the real and the predicted pose move at
//! most that fast from the same start), `(max_speed + |v|) age` for an agent.
//!
//! A search widens by the largest reach and speed among the entries that are live now
//! (`extent`), never by a high-water mark, and the server sweeps expired entries every
//! [`SWEEP_PERIOD`]. A robot's new state is held to its own live entry, and an id that
//! two senders seem to share is reported (`contest`).
//!
//! One job a file: the entries (`entry`), the table and how entries are stored
//! (`table`), the cells and the neighbour search (`cells`), prediction (`predict`),
//! expiry and the sweep (`expiry`), the search's extents (`extent`), plausibility and
//! contested ids (`contest`), the wire projection for `fleet/{map}` (`wire`) and batch
//! tags (`tag`).

mod cells;
mod contest;
mod entry;
mod expiry;
mod extent;
mod predict;
mod table;
mod tag;
mod wire;

pub use entry::{AgentEntry, EntryKind, Neighbour, RobotEntry};
pub use expiry::SWEEP_PERIOD;
pub use table::{Fleet, MapFleet, MAX_CONTESTED_LISTED};
pub use tag::{Tag, NO_TAG};

#[cfg(test)]
mod tests;
