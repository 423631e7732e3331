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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Format, ReplicationCounts};

    /// The replicas' messages travel as `docs/protocol.md` writes them: an enum's variant
    /// index first, fields in order, integers as varints, `f64` as 8 bytes.
    #[test]
    fn replica_messages_travel_as_documented() {
        let deleted = MapRecord::Deleted {
            map: "m".into(),
            version: 300,
        };
        // Variant 1, "m", 300 as a varint (0xac 0x02).
        let bytes = Format::Postcard.encode(&deleted);
        assert_eq!(bytes, [1, 1, b'm', 0xac, 0x02]);
        assert_eq!(
            Format::Postcard.decode::<MapRecord>(&bytes).unwrap(),
            deleted
        );
        let entries = FleetEntries {
            map: "m".into(),
            entries: vec![FleetEntry {
                id: "r".into(),
                model: "si".into(),
                shape: vec![],
                state: vec![],
                u: vec![],
                rate: 0.0,
                age_us: 5,
                ttl_ms: 500,
                priority: Some(-3),
                held_us: None,
            }],
        };
        let mut want = vec![1, b'm', 1, 1, b'r', 2, b's', b'i', 0, 0, 0];
        want.extend(0f64.to_le_bytes());
        want.extend([5, 0xf4, 0x03, 1, 5, 0]); // age, ttl 500, Some(-3) zigzag, None
        assert_eq!(Format::Postcard.encode(&entries), want);
        // At most MAX_FLEET_ENTRIES a message.
        let many = FleetEntries {
            map: "m".into(),
            entries: vec![entries.entries[0].clone(); crate::limits::MAX_FLEET_ENTRIES + 1],
        };
        let e = Format::Postcard
            .decode::<FleetEntries>(&Format::Postcard.encode(&many))
            .unwrap_err();
        assert!(e.message.contains("entries"), "{e}");
        // Status's last field since version 8: six varints.
        let counts = ReplicationCounts {
            entries_sent: 1,
            entry_bytes_sent: 2,
            entries_taken: 3,
            maps_sent: 4,
            maps_taken: 5,
            maps_refused: 6,
        };
        assert_eq!(Format::Postcard.encode(&counts), [1, 2, 3, 4, 5, 6]);
    }
}
