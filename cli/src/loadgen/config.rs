//! How a load run goes: the fleet, its rate and length, and what it asks.

use std::time::Duration;

use polycbf_core::model::Model;
use polycbf_proto::{Geometry, Share};

/// The map the load generator drives in when none is named: the demo warehouse.
pub const DEFAULT_MAP: &str = "warehouse";

/// What the load generator asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// The safety service.
    Service,
    /// A bare echo queryable answering with the service's reply size (the baseline).
    Echo,
}

/// Who gets the robots past each other.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RightOfWay {
    /// The service's rule of the road (`keep_right`); the robots send plain go-to-goal
    /// nominal inputs, as most clients do.
    #[default]
    Service,
    /// The load generator's own bias in the nominal input ([`keep_right`]), the
    /// service's rule off: for comparison.
    ///
    /// [`keep_right`]: super::keep_right
    Own,
    /// Neither: plain go-to-goal, the service's rule off.
    None,
}

/// How a load run goes.
#[derive(Debug, Clone)]
pub struct LoadConfig {
    /// The map to drive in.
    pub map: String,
    /// How many robots.
    pub robots: usize,
    /// Ticks per second of every robot's loop; 0 runs each loop back to back.
    pub rate_hz: f64,
    /// How long, s.
    pub seconds: f64,
    /// The robots' model.
    pub model: Model,
    /// A shape named in the map (`None`: the map's first).
    pub shape: Option<String>,
    /// One batch request per tick for all robots instead of one query per robot.
    pub batch: bool,
    /// Seed of start poses and goals.
    pub seed: u64,
    /// How long a reply may take before the robot falls back (default: one tick, or 1 s
    /// back to back).
    pub deadline: Option<Duration>,
    /// Trajectory samples kept per second and robot, for plots (0: none).
    pub trace_hz: f64,
    /// The CBF margin ε sent with every request. `None`: the sampling margin, γ times
    /// the most the robot's pose can move h in one tick at the input bounds, so that h
    /// settles where one held input cannot take it below zero.
    pub epsilon: Option<f64>,
    /// Whether the service keeps each robot off the other robots and the agents (the
    /// request's `peers`; false sends `peers: false` with every request).
    pub peers: bool,
    /// Agents walking through the map, put to the service every tick.
    pub agents: usize,
    /// Who gets the robots past each other.
    pub right_of_way: RightOfWay,
    /// How the robots split their pairs' constraints (the request's `share`; `None`
    /// leaves it to the map).
    pub share: Option<Share>,
    /// The shapes the service computes the barriers on (the request's `geometry`;
    /// [`Geometry::Polygons`], the protocol's default, sends nothing). The load
    /// generator's own contact check keeps the true polygons whatever this is.
    pub geometry: Geometry,
}

impl Default for LoadConfig {
    fn default() -> Self {
        Self {
            map: DEFAULT_MAP.to_string(),
            robots: 100,
            rate_hz: 100.0,
            seconds: 10.0,
            model: Model::KinematicUnicycle,
            shape: None,
            batch: false,
            seed: 1,
            deadline: None,
            trace_hz: 0.0,
            epsilon: None,
            peers: true,
            agents: 0,
            right_of_way: RightOfWay::Service,
            share: None,
            geometry: Geometry::Polygons,
        }
    }
}

impl LoadConfig {
    /// The simulated time step of one tick, s.
    pub fn dt(&self) -> f64 {
        if self.rate_hz > 0.0 {
            1.0 / self.rate_hz
        } else {
            0.01
        }
    }

    /// The reply deadline of one tick.
    pub fn tick_deadline(&self) -> Duration {
        self.deadline.unwrap_or_else(|| {
            if self.rate_hz > 0.0 {
                Duration::from_secs_f64(1.0 / self.rate_hz)
            } else {
                Duration::from_secs(1)
            }
        })
    }

    pub(super) fn check(&self) -> anyhow::Result<()> {
        anyhow::ensure!(self.robots >= 1, "--robots must be at least 1");
        anyhow::ensure!(
            self.rate_hz.is_finite() && self.rate_hz >= 0.0,
            "--rate must be 0 (back to back) or a positive number of Hz"
        );
        anyhow::ensure!(
            self.seconds.is_finite() && self.seconds > 0.0,
            "--seconds must be positive"
        );
        Ok(())
    }
}
