//! The live table as `fleet/{map}` sends it.

use std::time::Instant;

use polycbf_proto::{FleetAgent, FleetReply, FleetRobot};

use super::expiry::expired;
use super::table::MapFleet;

impl MapFleet {
    /// The live table, for `fleet/{map}`: every entry that has not expired, by name.
    pub fn table(&self, map: &str, now: Instant) -> FleetReply {
        let age = |at: Instant| now.saturating_duration_since(at).as_secs_f64();
        let mut robots: Vec<FleetRobot> = self
            .robots
            .iter()
            .filter(|e| !expired(e.0.at, e.0.ttl, now))
            .map(|e| FleetRobot {
                id: e.key().to_string(),
                model: e.0.model.name().to_string(),
                state: e.0.state.clone(),
                u: e.0.u.clone(),
                age_s: age(e.0.at),
                contested: self.is_contested(e.key(), now),
            })
            .collect();
        let mut agents: Vec<FleetAgent> = self
            .agents
            .iter()
            .filter(|e| !expired(e.0.at, e.0.ttl, now))
            .map(|e| FleetAgent {
                id: e.key().to_string(),
                pose: [e.0.pose.x, e.0.pose.y, e.0.pose.theta],
                velocity: [e.0.velocity.x, e.0.velocity.y],
                age_s: age(e.0.at),
            })
            .collect();
        robots.sort_by(|a, b| a.id.cmp(&b.id));
        agents.sort_by(|a, b| a.id.cmp(&b.id));
        FleetReply {
            map: map.to_string(),
            robots,
            agents,
        }
    }
}
