//! What replicas tell each other: map records (`replica/maps/{map}`) and the fleet entries
//! each makes (`replica/fleet/{map}`). Server to server, postcard only.

use serde::{Deserialize, Serialize};

use super::MapState;

/// A map as one replica holds it: published after every acknowledged write, and answered
/// to a replica that catches up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum MapRecord {
    /// The map's whole state after a write.
    Written(Box<MapState>),
    /// The map was deleted; `version` is one past its last state's.
    Deleted {
        /// Map name.
        map: String,
        /// One past the deleted state's version.
        version: u64,
    },
}

impl MapRecord {
    /// The map's name.
    pub fn map(&self) -> &str {
        match self {
            MapRecord::Written(s) => &s.map,
            MapRecord::Deleted { map, .. } => map,
        }
    }

    /// Its version.
    pub fn version(&self) -> u64 {
        match self {
            MapRecord::Written(s) => s.version,
            MapRecord::Deleted { version, .. } => *version,
        }
    }
}

/// A robot's fleet entry as the replica that filtered it publishes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetEntry {
    /// The robot's id.
    pub id: String,
    /// Its model, as on the wire (`single_integrator`, ...).
    pub model: String,
    /// Its shape, body frame.
    pub shape: Vec<[f64; 2]>,
    /// Its state when it asked.
    pub state: Vec<f64>,
    /// The control it was given.
    pub u: Vec<f64>,
    /// `|p'|max + r |θ'|max` under its input bounds, m/s.
    pub rate: f64,
    /// How old the entry was when published, microseconds.
    pub age_us: u32,
    /// How long it counts from when it was made, milliseconds.
    pub ttl_ms: u32,
    /// Its priority, when it splits its pairs by priority.
    pub priority: Option<i32>,
    /// How long it had been held when the entry was made, microseconds.
    pub held_us: Option<u32>,
}

/// The fleet entries one replica made on one map since its previous message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetEntries {
    /// Map name.
    pub map: String,
    /// The entries.
    pub entries: Vec<FleetEntry>,
}
