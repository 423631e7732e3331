//! What the service tells of the fleet and of itself: agents' samples, the live table of
//! robots and agents, and `status`.

use serde::{Deserialize, Serialize};

/// A moving body's latest sample, put on `agents/{map}/{agent}` by whoever tracks it: a
/// person, a manual forklift, another vendor's robot. The service keeps its robots off it
/// for `ttl_s` (default the map's `fleet_ttl_s`), predicting it forward at `velocity`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentSample {
    /// Its outline, a convex polygon in its own frame.
    pub shape: Vec<[f64; 2]>,
    /// Where its frame is: `[x, y, θ]`, world.
    pub pose: [f64; 3],
    /// Its velocity `[vx, vy]`, world, m/s.
    pub velocity: [f64; 2],
    /// The most it can move, m/s: how far it may stray from the prediction while its
    /// sample ages (default: `|velocity|`).
    #[serde(default)]
    pub max_speed: Option<f64>,
    /// How long the sample counts, seconds (default the map's `fleet_ttl_s`).
    #[serde(default)]
    pub ttl_s: Option<f64>,
}

/// A robot in the fleet table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetRobot {
    /// Its name.
    pub id: String,
    /// Its model.
    pub model: String,
    /// Its state when it last asked.
    pub state: Vec<f64>,
    /// The control it was given.
    pub u: Vec<f64>,
    /// Seconds since.
    pub age_s: f64,
    /// Whether its id looks shared: recent states of it were refused as implausible, or
    /// its entry jumped back and forth (two senders on one id).
    pub contested: bool,
    /// How long it has been held, without a break, as of its entry, seconds: 0 when its
    /// last reply's `blocked_by` was empty (since version 6).
    #[serde(default)]
    pub blocked_s: f64,
}

/// An agent in the fleet table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetAgent {
    /// Its name.
    pub id: String,
    /// Its pose when sampled.
    pub pose: [f64; 3],
    /// Its velocity when sampled.
    pub velocity: [f64; 2],
    /// Seconds since.
    pub age_s: f64,
}

/// The reply to `fleet/{map}`: every robot and agent the service currently takes into
/// account on the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetReply {
    /// Map name.
    pub map: String,
    /// Robots, by name.
    pub robots: Vec<FleetRobot>,
    /// Agents, by name.
    pub agents: Vec<FleetAgent>,
}

/// One map in the status.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapSummary {
    /// Name.
    pub map: String,
    /// Version.
    pub version: u64,
    /// Obstacle count.
    pub obstacles: usize,
    /// Live robots on it whose last reply said they were held (since version 6).
    #[serde(default)]
    pub blocked_robots: u64,
    /// The longest any of them has been held without a break, seconds (since version 6).
    #[serde(default)]
    pub longest_blocked_s: f64,
}

/// Latency of served requests, microseconds, since start.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Requests measured.
    pub count: u64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

/// `status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusReply {
    /// Protocol version the server speaks.
    pub protocol: u16,
    /// Seconds since start.
    pub uptime_s: f64,
    /// Maps held.
    pub maps: Vec<MapSummary>,
    /// Requests answered (successes and errors).
    pub requests: u64,
    /// Requests answered with an error.
    pub errors: u64,
    /// Requests refused because the queue was full or their deadline passed.
    pub refused: u64,
    /// Agent samples that were put but refused (malformed, unknown map, bad numbers): a
    /// put has no reply, so they are counted here and logged.
    pub bad_agent_samples: u64,
    /// Latency from arrival to reply.
    pub latency_us: LatencySummary,
    /// The Zenoh id of the server that answered (since version 8).
    pub replica: String,
    /// The map names it serves, as key-expression chunks: `["*"]` for every map, or
    /// its `--maps` (since version 8).
    pub serves: Vec<String>,
    /// Zenoh ids of the other servers alive on the same prefix, replicas and shards
    /// alike (since version 8; `other_servers` before).
    pub replicas: Vec<String>,
    /// Files the map store set aside into its quarantine folder at start-up (since version
    /// 3): copies under another name, bad checksums, leftovers; the log says which.
    pub quarantined_files: u64,
    /// Robot states refused as `implausible_state` since start (since version 4).
    pub implausible_states: u64,
    /// Robots whose ids look shared right now (since version 4): see
    /// [`ContestedRobot`].
    pub contested_robots: Vec<ContestedRobot>,
    /// What this server exchanged with the other replicas since start (since version 8).
    pub replication: ReplicationCounts,
}

/// What a server exchanged with the other replicas on its prefix.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReplicationCounts {
    /// Fleet entries it published.
    pub entries_sent: u64,
    /// Bytes of the fleet messages it published.
    pub entry_bytes_sent: u64,
    /// Fleet entries of other replicas it took into its table.
    pub entries_taken: u64,
    /// Map states and deletions it published.
    pub maps_sent: u64,
    /// Map states and deletions of other replicas it applied (newer than its own).
    pub maps_taken: u64,
    /// Map records of other replicas it refused: older than its own, or not a valid map.
    pub maps_refused: u64,
}

/// A robot whose id two senders seem to use: some of its recent states were refused as
/// implausible, or its entry jumped back and forth between two places.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContestedRobot {
    /// The map.
    pub map: String,
    /// The robot's id.
    pub robot: String,
    /// States of it refused as implausible in the last
    /// [`CONTESTED_WINDOW_S`](crate::limits::CONTESTED_WINDOW_S) seconds.
    pub refused: u64,
    /// Times its entry jumped back towards where it was before in that window.
    pub flips: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{MapLimits, MapState, ParamsPatch};

    /// The fields version 4 added, pinned in both encodings: a map's `limits` after its
    /// shapes (three little-endian f64), `contested` last on a fleet robot (a bool byte),
    /// and a contested robot as two strings and two varints.
    #[test]
    fn the_version_4_fields_travel_as_documented() {
        let map = MapState {
            map: "m".into(),
            version: 1,
            ..MapState::default()
        };
        let mut want = vec![1, b'm', 1, 0];
        want.extend([0; 13]); // ParamsPatch: thirteen absent options
        want.push(0); // no shapes
        for v in [5.0f64, 10.0, 15.0] {
            want.extend(v.to_le_bytes());
        }
        want.push(2); // dimension, last since version 9
        assert_eq!(postcard::to_stdvec(&map).unwrap(), want);
        assert_eq!(map.defaults, ParamsPatch::default());
        assert_eq!(
            serde_json::to_string(&MapLimits::default()).unwrap(),
            r#"{"max_body_radius":5.0,"max_robot_speed":10.0,"max_agent_speed":15.0}"#
        );
        let partial: MapLimits = serde_json::from_str(r#"{"max_body_radius":2.0}"#).unwrap();
        assert_eq!(
            (partial.max_body_radius, partial.max_agent_speed),
            (2.0, 15.0)
        );

        let robot = FleetRobot {
            id: "r".into(),
            model: "u".into(),
            state: vec![],
            u: vec![],
            age_s: 0.0,
            contested: true,
            blocked_s: 2.0,
        };
        let mut want = vec![1, b'r', 1, b'u', 0, 0];
        want.extend(0.0f64.to_le_bytes());
        want.push(1);
        want.extend(2.0f64.to_le_bytes());
        assert_eq!(postcard::to_stdvec(&robot).unwrap(), want);

        // A map of the status: its blocked robots and longest hold after the obstacles
        // (since version 6).
        let summary = MapSummary {
            map: "m".into(),
            version: 3,
            obstacles: 2,
            blocked_robots: 1,
            longest_blocked_s: 0.5,
        };
        let mut want = vec![1, b'm', 3, 2, 1];
        want.extend(0.5f64.to_le_bytes());
        assert_eq!(postcard::to_stdvec(&summary).unwrap(), want);

        let contested = ContestedRobot {
            map: "m".into(),
            robot: "r".into(),
            refused: 2,
            flips: 0,
        };
        assert_eq!(
            postcard::to_stdvec(&contested).unwrap(),
            [1, b'm', 1, b'r', 2, 0]
        );
        assert_eq!(
            serde_json::to_string(&contested).unwrap(),
            r#"{"map":"m","robot":"r","refused":2,"flips":0}"#
        );
    }
}
