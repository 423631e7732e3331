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
                blocked_s: e.0.held_since.map_or(0.0, |since| {
                    e.0.at.saturating_duration_since(since).as_secs_f64()
                }),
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

    /// How many live robots are held, and the longest any of them has been held without
    /// a break (to its latest entry), seconds. Reads every robot's entry once.
    pub fn blocked(&self, now: Instant) -> (u64, f64) {
        (self.robots.iter())
            .filter(|e| !expired(e.0.at, e.0.ttl, now))
            .filter_map(|e| Some(e.0.at.saturating_duration_since(e.0.held_since?)))
            .fold((0, 0.0), |(count, longest), held| {
                (count + 1, f64::max(longest, held.as_secs_f64()))
            })
    }
}
