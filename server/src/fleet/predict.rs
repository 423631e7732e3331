//! An entry predicted to the moment it is read: a robot from its state under the control
//! it was given, an agent at its constant velocity, each with the margin of how far the
//! real one may be from the prediction. A stored pose too far from the search is left
//! unpredicted.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::Vector2;
use polycbf_core::sim::step;
use polycbf_core::{ConvexPolygon, Pose};

use super::entry::{AgentEntry, EntryKind, Neighbour, RobotEntry};
use super::expiry::expired;

/// What reading an entry at a moment finds.
#[derive(Debug, Clone)]
pub(crate) enum Reading {
    /// Its TTL has passed: the entry is to be dropped.
    Expired,
    /// Its stored pose is too far from the search for its prediction to reach it.
    OutOfReach,
    /// It counts, predicted to the moment.
    Live(Neighbour),
}

/// A search from `centre` that takes a neighbour of speed `speed` within `radius(speed)`.
pub(super) struct Query<'a, F> {
    pub(super) centre: &'a Vector2<f64>,
    pub(super) radius: &'a F,
}

impl<F: Fn(f64) -> f64> Query<'_, F> {
    /// Whether a body stored at `origin` (its body frame's origin, world), predicted
    /// within `spread` of there, may come within reach. Its predicted bounding circle
    /// (centre `c`, radius `r`) lies within `|c_b| + r` of its predicted origin (`c_b` the
    /// circle's centre in the body frame: a bound about the origin, not the centre), so
    /// the exact test of [`Query::reaches`], with its margin, can pass only if this one
    /// does when `spread` covers the prediction's travel and margin.
    fn may_reach(
        &self,
        origin: Vector2<f64>,
        shape: &ConvexPolygon,
        spread: f64,
        speed: f64,
    ) -> bool {
        let (cb, r) = shape.bounding_circle();
        (origin - self.centre).norm() - cb.coords.norm() - r - spread <= (self.radius)(speed)
    }

    /// Whether predicted neighbour `n`'s body, less its margin, is within reach.
    pub(super) fn reaches(&self, n: &Neighbour) -> bool {
        let (c, r) = n.circle;
        (c - self.centre).norm() - r - n.margin <= (self.radius)(n.speed)
    }

    /// Robot entry `e` read at `now`: its origin moves at most `rate · dt` and its margin
    /// is `2 rate · dt`, hence the spread of `3 rate · dt`.
    pub(super) fn robot(&self, id: &Arc<str>, e: &RobotEntry, now: Instant) -> Reading {
        let dt = now.saturating_duration_since(e.at).as_secs_f64();
        let origin = e.model.pose(&e.state).position();
        if dt > e.ttl.as_secs_f64() || self.may_reach(origin, &e.shape, 3.0 * e.rate * dt, e.rate) {
            predict_robot(id, e, now)
        } else {
            Reading::OutOfReach
        }
    }

    /// Agent entry `e` read at `now`: its origin moves `|v| dt` and its margin is
    /// `(max_speed + |v|) dt`.
    pub(super) fn agent(&self, id: &Arc<str>, e: &AgentEntry, now: Instant) -> Reading {
        let dt = now.saturating_duration_since(e.at).as_secs_f64();
        let spread = (e.max_speed + 2.0 * e.velocity.norm()) * dt;
        if dt > e.ttl.as_secs_f64()
            || self.may_reach(e.pose.position(), &e.shape, spread, e.max_speed)
        {
            predict_agent(id, e, now)
        } else {
            Reading::OutOfReach
        }
    }
}

/// Robot entry `e` predicted to `now`, margin `2 (|p'|max + r |θ'|max) age` (both the
/// real and the predicted pose move at most that fast from the same start).
pub(super) fn predict_robot(id: &Arc<str>, e: &RobotEntry, now: Instant) -> Reading {
    let age = now.saturating_duration_since(e.at);
    if expired(e.at, e.ttl, now) {
        return Reading::Expired;
    }
    let dt = age.as_secs_f64();
    // One RK4 step over the age: its position moves at most `rate · dt` from the entry's
    // (every stage's velocity is within the rate), which is all the margin relies on.
    let state = if dt > 0.0 {
        step(e.model, &e.state, &e.u, dt, 1)
    } else {
        e.state.clone()
    };
    let pose = e.model.pose(&state);
    Reading::Live(Neighbour {
        id: id.clone(),
        kind: EntryKind::Robot,
        shape: e.shape.clone(),
        pose,
        circle: pose.bounding_circle_of(&e.shape),
        world: None,
        velocity: e.model.position_drift(&state),
        margin: 2.0 * e.rate * dt,
        speed: e.rate,
        batch_index: None,
        priority: e.priority,
    })
}

/// Agent entry `e` predicted to `now` at its constant velocity, margin
/// `(max_speed + |v|) age`.
pub(super) fn predict_agent(id: &Arc<str>, e: &AgentEntry, now: Instant) -> Reading {
    let age = now.saturating_duration_since(e.at);
    if expired(e.at, e.ttl, now) {
        return Reading::Expired;
    }
    let dt = age.as_secs_f64();
    let p = e.pose.position() + e.velocity * dt;
    let pose = Pose::new(p.x, p.y, e.pose.theta);
    Reading::Live(Neighbour {
        id: id.clone(),
        kind: EntryKind::Agent,
        shape: e.shape.clone(),
        pose,
        circle: pose.bounding_circle_of(&e.shape),
        world: None,
        velocity: e.velocity,
        margin: (e.max_speed + e.velocity.norm()) * dt,
        speed: e.max_speed,
        batch_index: None,
        priority: None,
    })
}
