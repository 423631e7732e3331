//! One simulated robot: where it starts, what it asks for each tick, and how it moves
//! with the control it gets — the service's, or its own brake when there is none.

use polycbf_core::model::Model;
use polycbf_core::nominal::{go_to_goal, GoToGoal};
use polycbf_core::sim::step;
use polycbf_proto::{FilterOutcome, FilterReply, FilterRequest, ParamsPatch};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::live::Live;
use super::world::{World, COLLISION_TOLERANCE};
use super::LoadConfig;

/// A robot within this distance of its goal has reached it, m.
pub const GOAL_TOLERANCE: f64 = 0.3;
/// A robot that has not come this much closer to its goal ...
const PROGRESS: f64 = 0.25;
/// ... within this many seconds gives the goal up and takes another.
const PATIENCE_S: f64 = 5.0;
/// Start poses and goals keep this much free space around the robot's bounding circle, m.
const SPAWN_CLEARANCE: f64 = 0.3;
/// Integration sub-steps per tick.
const SUBSTEPS: usize = 1;

/// One simulated robot.
#[derive(Debug, Clone)]
pub struct Robot {
    /// Its name in the keys.
    pub name: String,
    /// Its state.
    pub x: Vec<f64>,
    /// Its current goal.
    pub goal: [f64; 2],
    /// Positions over time (`trace_hz` a second): `[t, x, y, theta]`.
    pub trace: Vec<[f64; 4]>,
    /// Path length so far, m.
    pub travelled: f64,
    /// Goals reached.
    pub goals_reached: u64,
    /// Goals given up for lack of progress.
    pub goals_abandoned: u64,
    /// Ticks spent in collision (independent check).
    pub collisions: u64,
    /// Smallest clearance seen by the independent check, m.
    pub min_clearance: f64,
    best: f64,
    since_best: f64,
    rng: StdRng,
}

/// What came back for one robot this tick.
#[derive(Debug)]
pub(super) enum Answer {
    /// The service's reply.
    Filtered(FilterReply),
    /// The echo's: the robot drives its own `u_nom`.
    Echoed(Vec<f64>),
    /// No control: no reply in time, an error, or an undecodable reply (already counted).
    Missing,
}

impl Robot {
    pub(super) fn spawn(k: usize, world: &World, config: &LoadConfig) -> anyhow::Result<Self> {
        let mut rng =
            StdRng::seed_from_u64(config.seed.wrapping_mul(0x9E37_79B9).wrapping_add(k as u64));
        let no_room = || {
            anyhow::anyhow!(
                "map {:?} has no free space for the robot (bounding radius {:.2} m)",
                world.map,
                world.robot.radius()
            )
        };
        let p = world
            .free_point(&mut rng, SPAWN_CLEARANCE)
            .ok_or_else(no_room)?;
        let goal = world
            .goal_from(&mut rng, p, SPAWN_CLEARANCE)
            .ok_or_else(no_room)?;
        let heading = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
        let x = match config.model {
            Model::SingleIntegrator => vec![p[0], p[1]],
            Model::KinematicUnicycle => vec![p[0], p[1], heading],
            Model::Unicycle => vec![p[0], p[1], heading, 0.0],
        };
        let best = dist(&x, goal);
        Ok(Self {
            name: format!("r{k}"),
            x,
            goal,
            trace: Vec::new(),
            travelled: 0.0,
            goals_reached: 0,
            goals_abandoned: 0,
            collisions: 0,
            min_clearance: f64::INFINITY,
            best,
            since_best: 0.0,
            rng,
        })
    }

    /// This tick's request; `margin_gain` is [`World::margin_gain`] for the run's model.
    pub(super) fn request(
        &self,
        world: &World,
        config: &LoadConfig,
        bounds: &(Vec<f64>, Vec<f64>),
        margin_gain: f64,
    ) -> FilterRequest {
        let model = config.model;
        let u_nom = go_to_goal(
            model,
            &self.x,
            self.goal,
            &GoToGoal::default(),
            &bounds.0,
            &bounds.1,
        );
        let epsilon = config.epsilon.unwrap_or_else(|| {
            // Where h settles, put the most h can fall in one tick of held input.
            let (p_rate, theta_rate) = model.pose_rate_bound(&self.x, &bounds.0, &bounds.1);
            let fall = (p_rate + world.robot.radius() * theta_rate) * config.dt();
            margin_gain * fall
        });
        FilterRequest {
            shape: world.shape_ref.clone(),
            model: model.name().to_string(),
            state: self.x.clone(),
            u_nom,
            params: (epsilon > 0.0).then(|| ParamsPatch {
                epsilon: Some(epsilon),
                ..ParamsPatch::default()
            }),
        }
    }

    /// Drives one tick on `answer` at time `t`: the filtered `u` unless the filter gave up
    /// (`infeasible`) or nothing came, in which case the robot brakes and the tick counts
    /// as a deadline miss. Returns `(missed, collided)`: whether the tick was a miss, and
    /// whether the new pose is in collision.
    pub(super) fn drive(
        &mut self,
        answer: Answer,
        world: &World,
        config: &LoadConfig,
        live: &Live,
        t: f64,
    ) -> (bool, bool) {
        let u = match answer {
            Answer::Filtered(reply) => {
                live.record_reply(&reply);
                (reply.status != FilterOutcome::Infeasible).then_some(reply.u)
            }
            Answer::Echoed(u_nom) => Some(u_nom),
            Answer::Missing => None,
        };
        let missed = u.is_none();
        let u = u.unwrap_or_else(|| brake(config.model, &self.x, config.dt()));
        let before = self.collisions;
        self.advance(&u, world, config, t);
        (missed, self.collisions > before)
    }

    /// Applies `u` for one tick, checks the new pose, moves the goal when reached or
    /// given up.
    fn advance(&mut self, u: &[f64], world: &World, config: &LoadConfig, t: f64) {
        let dt = config.dt();
        let before = [self.x[0], self.x[1]];
        self.x = step(config.model, &self.x, u, dt, SUBSTEPS);
        self.travelled += (self.x[0] - before[0]).hypot(self.x[1] - before[1]);
        let clearance = world.clearance(config.model, &self.x);
        self.min_clearance = self.min_clearance.min(clearance);
        if clearance < -COLLISION_TOLERANCE {
            self.collisions += 1;
        }
        if config.trace_hz > 0.0 {
            let every = 1.0 / config.trace_hz;
            let last = self.trace.last().map_or(f64::NEG_INFINITY, |r| r[0]);
            if t - last >= every - 1e-9 {
                let theta = config.model.pose(&self.x).theta;
                self.trace.push([t, self.x[0], self.x[1], theta]);
            }
        }
        let d = dist(&self.x, self.goal);
        if d < self.best - PROGRESS {
            self.best = d;
            self.since_best = 0.0;
        } else {
            self.since_best += dt;
        }
        let reached = d < GOAL_TOLERANCE;
        if reached || self.since_best > PATIENCE_S {
            if reached {
                self.goals_reached += 1;
            } else {
                self.goals_abandoned += 1;
            }
            let here = [self.x[0], self.x[1]];
            if let Some(g) = world.goal_from(&mut self.rng, here, SPAWN_CLEARANCE) {
                self.goal = g;
            }
            self.best = dist(&self.x, self.goal);
            self.since_best = 0.0;
        }
    }
}

fn dist(x: &[f64], goal: [f64; 2]) -> f64 {
    (goal[0] - x[0]).hypot(goal[1] - x[1])
}

/// The control of a tick without one: brake. Zero velocity for the single integrator
/// and the kinematic unicycle; for the unicycle, the hardest deceleration its default
/// bounds allow towards rest within the tick, and no turn.
pub fn brake(model: Model, x: &[f64], dt: f64) -> Vec<f64> {
    match model {
        Model::SingleIntegrator | Model::KinematicUnicycle => vec![0.0; model.input_dim()],
        Model::Unicycle => {
            let (lo, hi) = model.bound_slices();
            vec![0.0, (-x[3] / dt).clamp(lo[1], hi[1])]
        }
    }
}
