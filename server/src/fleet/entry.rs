//! What the table keeps of a robot and of an agent, and a neighbour as a filter sees it.

use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Vector2;
use polycbf_core::model::Model;
use polycbf_core::{ConvexPolygon, Pose};

/// Whether an entry is a robot or an agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EntryKind {
    /// A robot the service filters.
    Robot,
    /// A moving body published to the service.
    Agent,
}

/// A robot's latest filtered request.
#[derive(Debug, Clone)]
pub struct RobotEntry {
    /// Its shape, body frame.
    pub shape: Arc<ConvexPolygon>,
    /// Its model.
    pub model: Model,
    /// Its state then.
    pub state: Vec<f64>,
    /// The control it was given.
    pub u: Vec<f64>,
    /// `|p'|max + r |θ'|max` under its input bounds at that state.
    pub rate: f64,
    /// When.
    pub at: Instant,
    /// How long the entry counts.
    pub ttl: Duration,
    /// Its priority, when it splits its pairs by priority; `None` when half each.
    pub priority: Option<i32>,
    /// Since when it has been held without a break, if its reply said it was held. The
    /// table keeps the first of a run of held entries (see [`MapFleet::put_robot`]).
    ///
    /// [`MapFleet::put_robot`]: super::MapFleet::put_robot
    pub held_since: Option<Instant>,
    /// Whether another replica made it ([`MapFleet::put_remote`]): this server does not
    /// publish it again.
    ///
    /// [`MapFleet::put_remote`]: super::MapFleet::put_remote
    pub remote: bool,
}

/// An agent's latest sample.
#[derive(Debug, Clone)]
pub struct AgentEntry {
    /// Its outline, own frame.
    pub shape: Arc<ConvexPolygon>,
    /// Its pose then.
    pub pose: Pose,
    /// Its velocity, world.
    pub velocity: Vector2<f64>,
    /// The most any point of it moves, m/s.
    pub max_speed: f64,
    /// When.
    pub at: Instant,
    /// How long the sample counts.
    pub ttl: Duration,
}

/// A neighbour as a filter sees it now.
#[derive(Debug, Clone)]
pub struct Neighbour {
    /// Its name.
    pub id: Arc<str>,
    /// Robot or agent.
    pub kind: EntryKind,
    /// Its shape, own frame.
    pub shape: Arc<ConvexPolygon>,
    /// Its predicted pose.
    pub pose: Pose,
    /// Its bounding circle at `pose`, world: centre and radius.
    pub circle: (Vector2<f64>, f64),
    /// Its shape placed at `pose`, when made once for the many robots that meet it (a
    /// batch's own robots); `None` leaves it to the filter.
    pub world: Option<Arc<ConvexPolygon>>,
    /// The rate of its position under its drift (a robot's model drift, an agent's
    /// velocity).
    pub velocity: Vector2<f64>,
    /// How far it may be from `pose`, metres.
    pub margin: f64,
    /// The most its position and turning move points of it, m/s (for search radii).
    pub speed: f64,
    /// Its place in the batch being filtered, for one of the batch's own robots: the
    /// batch evaluates a pair of its robots once for both.
    pub batch_index: Option<usize>,
    /// A robot's priority, when it splits its pairs by priority.
    pub priority: Option<i32>,
}
