//! One simulated robot: where it starts, what it asks for each tick, and how it moves
//! with the control it gets — the service's, or its own brake when there is none.

use polycbf_core::controller::wrap_angle;
use polycbf_core::model::Model;
use polycbf_core::sim::step;
use polycbf_proto::{FilterOutcome, FilterReply, FilterRequest, Geometry, ParamsPatch, ReplyParts};
use rand::rngs::StdRng;

use super::config::{LoadConfig, RightOfWay};
use super::contacts::{Encounter, ROBOT_PREDICTION};
use super::gaps::Gaps;
use super::keep_right;
use super::live::{Contacts, Live};
use super::world::{World, COLLISION_TOLERANCE, SPAWN_CLEARANCE};

/// A robot within this distance of its goal has reached it, m.
pub const GOAL_TOLERANCE: f64 = 0.3;
/// A robot that has not come this much closer to its goal ...
const PROGRESS: f64 = 0.25;
/// ... within this many seconds gives the goal up and takes another.
const PATIENCE_S: f64 = 5.0;
/// Below this speed, m/s (and turn rate, rad/s), with a control that holds it there, a
/// robot is at rest: an agent that walks into it is at fault.
const AT_REST: f64 = 1e-3;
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
    /// Ticks in contact with anything (independent check).
    pub collisions: u64,
    /// Ticks in contact with an obstacle.
    pub obstacle_collisions: u64,
    /// Ticks in contact with another robot.
    pub robot_collisions: u64,
    /// Ticks in contact with an agent.
    pub agent_collisions: u64,
    /// Of those, ticks the robot was at rest: the agent walked into it.
    pub agent_caused: u64,
    /// Of those, ticks the robot was moving, but away from the agent.
    pub agent_moving_away: u64,
    /// Of those, ticks the robot was moving towards the agent.
    pub agent_moving_towards: u64,
    /// Seconds its replies said it was held (`blocked_by` not empty).
    pub blocked_s: f64,
    /// Whether its last reply said it was held.
    pub blocked: bool,
    /// Smallest clearance to an obstacle seen by the independent check, m.
    pub min_clearance: f64,
    /// Smallest clearance to another robot seen by the independent check, m (capped at
    /// the look-ahead, [`ROBOT_PREDICTION`]).
    pub min_robot_clearance: f64,
    /// How long it went between answered replies ([`super::gaps`]).
    pub gaps: Gaps,
    /// The gap to the closest robot ahead when last checked, for the keep-right rule.
    pub(super) ahead: Option<f64>,
    /// Whether this tick's pose touches an obstacle.
    on_obstacle: bool,
    /// Whether the robot was at rest over this tick.
    at_rest: bool,
    /// Its mean velocity over this tick, m/s, and turn rate, rad/s.
    velocity: [f64; 2],
    turn_rate: f64,
    best: f64,
    since_best: f64,
    rng: StdRng,
}

/// What came back for one robot this tick.
#[derive(Debug)]
pub(super) enum Answer {
    /// The service's reply: its input, status and least barrier.
    Filtered(FilterReply),
    /// The echo's: the robot drives its own `u_nom`.
    Echoed(Vec<f64>),
    /// No control: no reply in time, an error, or an undecodable reply (already counted).
    Missing,
}

impl Answer {
    /// Whether a usable reply came: the end of a gap ([`super::gaps`]).
    pub(super) fn answered(&self) -> bool {
        !matches!(self, Answer::Missing)
    }
}

impl Robot {
    /// Robot `k` at state `x` heading for `goal`, drawing later goals from `rng`.
    pub(super) fn new(k: usize, x: Vec<f64>, goal: [f64; 2], rng: StdRng) -> Self {
        let best = dist(&x, goal);
        Self {
            name: format!("r{k}"),
            x,
            goal,
            trace: Vec::new(),
            travelled: 0.0,
            goals_reached: 0,
            goals_abandoned: 0,
            collisions: 0,
            obstacle_collisions: 0,
            robot_collisions: 0,
            agent_collisions: 0,
            agent_caused: 0,
            agent_moving_away: 0,
            agent_moving_towards: 0,
            blocked_s: 0.0,
            blocked: false,
            velocity: [0.0; 2],
            turn_rate: 0.0,
            min_clearance: f64::INFINITY,
            min_robot_clearance: ROBOT_PREDICTION,
            gaps: Gaps::default(),
            ahead: None,
            on_obstacle: false,
            at_rest: false,
            best,
            since_best: 0.0,
            rng,
        }
    }

    /// The unit vector along which it travels (see [`keep_right::travel`]).
    pub(super) fn travel(&self, model: Model) -> [f64; 2] {
        keep_right::travel(model, &self.x, self.goal)
    }

    /// Its pose `[x, y, θ]`.
    pub(super) fn pose(&self, model: Model) -> [f64; 3] {
        let p = model.pose(&self.x);
        [p.x, p.y, p.theta]
    }

    /// This tick's request, asking for the lean reply (the least barrier, no list);
    /// `margin_gain` is [`World::margin_gain`] for the run's model.
    pub(super) fn request(
        &self,
        world: &World,
        config: &LoadConfig,
        bounds: &(Vec<f64>, Vec<f64>),
        margin_gain: f64,
    ) -> FilterRequest {
        let model = config.model;
        let ahead = match config.right_of_way {
            RightOfWay::Own => self.ahead,
            RightOfWay::Service | RightOfWay::None => None,
        };
        let u_nom = keep_right::nominal(model, &self.x, self.goal, ahead, &bounds.0, &bounds.1);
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
            params: params(epsilon, config),
            reply: Some(ReplyParts::LEAST.names()),
        }
    }

    /// Drives one tick on `answer` at time `t`: the filtered `u` unless the filter gave up
    /// (`infeasible`) or nothing came, in which case the robot brakes and the tick counts
    /// as a deadline miss. Returns whether the tick was a miss; what the new pose touches
    /// is known once the other bodies have moved too ([`Robot::end_tick`]).
    pub(super) fn drive(
        &mut self,
        answer: Answer,
        world: &World,
        config: &LoadConfig,
        live: &Live,
        t: f64,
    ) -> bool {
        let u = match answer {
            Answer::Filtered(reply) => {
                live.record_reply(&reply);
                self.blocked = reply.is_blocked();
                if self.blocked {
                    self.blocked_s += config.dt();
                }
                (reply.status != FilterOutcome::Infeasible).then_some(reply.u)
            }
            Answer::Echoed(u_nom) => Some(u_nom),
            Answer::Missing => None,
        };
        let missed = u.is_none();
        let u = u.unwrap_or_else(|| brake(config.model, &self.x, config.dt()));
        self.advance(&u, world, config, t);
        self.at_rest = at_rest(config.model, &self.x, &u, config.dt());
        missed
    }

    /// Closes the tick with what the independent check found among the other bodies
    /// (`met`), and returns what this robot touched.
    pub(super) fn end_tick(&mut self, met: &Encounter) -> Contacts {
        self.ahead = met.ahead;
        self.min_robot_clearance = self.min_robot_clearance.min(met.robot_sd);
        let agent = met.agent_sd < -COLLISION_TOLERANCE;
        // At rest, or else its point of the deepest contact moving towards the agent
        // (along the contact normal) or away.
        let [px, py] = met.agent_point;
        let point = [
            self.velocity[0] - self.turn_rate * py,
            self.velocity[1] + self.turn_rate * px,
        ];
        let [nx, ny] = met.agent_normal;
        let approach = point[0] * nx + point[1] * ny;
        let towards = agent && !self.at_rest && approach > AT_REST;
        let touched = Contacts {
            any: 0,
            obstacle: u64::from(self.on_obstacle),
            robot: u64::from(met.robot_sd < -COLLISION_TOLERANCE),
            agent: u64::from(agent),
            agent_caused: u64::from(agent && self.at_rest),
        };
        let touched = Contacts {
            any: u64::from(touched.obstacle + touched.robot + touched.agent > 0),
            ..touched
        };
        self.collisions += touched.any;
        self.obstacle_collisions += touched.obstacle;
        self.robot_collisions += touched.robot;
        self.agent_collisions += touched.agent;
        self.agent_caused += touched.agent_caused;
        self.agent_moving_towards += u64::from(towards);
        self.agent_moving_away += u64::from(agent && !self.at_rest && !towards);
        touched
    }

    /// Applies `u` for one tick, checks the new pose, moves the goal when reached or
    /// given up.
    fn advance(&mut self, u: &[f64], world: &World, config: &LoadConfig, t: f64) {
        let dt = config.dt();
        let before = [self.x[0], self.x[1]];
        let heading = config.model.pose(&self.x).theta;
        self.x = step(config.model, &self.x, u, dt, SUBSTEPS);
        self.velocity = [(self.x[0] - before[0]) / dt, (self.x[1] - before[1]) / dt];
        self.turn_rate = wrap_angle(config.model.pose(&self.x).theta - heading) / dt;
        self.travelled += (self.x[0] - before[0]).hypot(self.x[1] - before[1]);
        let clearance = world.clearance(config.model, &self.x);
        self.min_clearance = self.min_clearance.min(clearance);
        self.on_obstacle = clearance < -COLLISION_TOLERANCE;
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

/// The parameters a robot's request carries: the margin `epsilon` when positive, `peers:
/// false` when peers are off, the run's share, `keep_right: false` unless the service
/// gives the right of way, and `geometry: circles` when the run asks for circles (the
/// polygons are the protocol's default, so a default run sends what it did before
/// version 7); `None` when that is nothing.
fn params(epsilon: f64, config: &LoadConfig) -> Option<ParamsPatch> {
    let patch = ParamsPatch {
        epsilon: (epsilon > 0.0).then_some(epsilon),
        peers: (!config.peers).then_some(false),
        share: config.share,
        keep_right: (config.right_of_way != RightOfWay::Service).then_some(false),
        geometry: (config.geometry != Geometry::Polygons).then_some(config.geometry),
        ..ParamsPatch::default()
    };
    (patch != ParamsPatch::default()).then_some(patch)
}

/// Whether a robot that ends a tick at state `x` under control `u` is at rest: it
/// neither moves nor turns faster than [`AT_REST`], and `u` holds it so (the unicycle:
/// no turn, and no acceleration that would take it past the bound within a tick).
fn at_rest(model: Model, x: &[f64], u: &[f64], dt: f64) -> bool {
    match model {
        Model::SingleIntegrator => u[0].hypot(u[1]) < AT_REST,
        Model::KinematicUnicycle => u[0].abs() < AT_REST && u[1].abs() < AT_REST,
        Model::Unicycle => {
            x[3].abs() < AT_REST && u[0].abs() < AT_REST && (x[3] + u[1] * dt).abs() < AT_REST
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

#[cfg(test)]
mod tests {
    use super::*;
    use polycbf_proto::Share;

    /// The request's parameters: the margin, `peers: false` when asked, the run's share,
    /// `keep_right: false` unless the service gives the right of way, and `geometry` only
    /// for circles; nothing when all are the map's.
    #[test]
    fn params_carry_the_margin_peers_off_the_right_of_way_and_the_geometry() {
        let run = |peers: bool, right_of_way: RightOfWay, share: Option<Share>| LoadConfig {
            peers,
            right_of_way,
            share,
            ..LoadConfig::default()
        };
        let service = run(true, RightOfWay::Service, None);
        assert_eq!(service.geometry, Geometry::Polygons);
        assert_eq!(params(0.0, &service), None);
        let patch = |epsilon, peers, share, keep_right| {
            Some(ParamsPatch {
                epsilon,
                peers,
                share,
                keep_right,
                ..ParamsPatch::default()
            })
        };
        assert_eq!(params(0.02, &service), patch(Some(0.02), None, None, None));
        let off = run(false, RightOfWay::Service, None);
        assert_eq!(
            params(0.02, &off),
            patch(Some(0.02), Some(false), None, None)
        );
        assert_eq!(params(0.0, &off), patch(None, Some(false), None, None));
        for way in [RightOfWay::Own, RightOfWay::None] {
            let own = run(true, way, Some(Share::Priority));
            let want = patch(None, None, Some(Share::Priority), Some(false));
            assert_eq!(params(0.0, &own), want, "{way:?}");
        }
        let joint = run(true, RightOfWay::Service, Some(Share::Joint));
        assert_eq!(
            params(0.0, &joint),
            patch(None, None, Some(Share::Joint), None)
        );
        // Circles travel beside the other parameters, or alone.
        let circles = |config: &LoadConfig| LoadConfig {
            geometry: Geometry::Circles,
            ..config.clone()
        };
        let with_circles = |patch: Option<ParamsPatch>| {
            Some(ParamsPatch {
                geometry: Some(Geometry::Circles),
                ..patch.unwrap_or_default()
            })
        };
        assert_eq!(
            params(0.02, &circles(&off)),
            with_circles(patch(Some(0.02), Some(false), None, None))
        );
        assert_eq!(params(0.0, &circles(&service)), with_circles(None));
    }

    #[test]
    fn at_rest_is_still_and_held_still() {
        let dt = 0.01;
        assert!(at_rest(
            Model::SingleIntegrator,
            &[1.0, 1.0],
            &[0.0, 0.0],
            dt
        ));
        assert!(!at_rest(
            Model::SingleIntegrator,
            &[1.0, 1.0],
            &[0.01, 0.0],
            dt
        ));
        assert!(at_rest(
            Model::KinematicUnicycle,
            &[0.0, 0.0, 1.0],
            &[0.0, 0.0],
            dt
        ));
        assert!(!at_rest(
            Model::KinematicUnicycle,
            &[0.0, 0.0, 1.0],
            &[0.0, 0.5],
            dt
        ));
        assert!(at_rest(
            Model::Unicycle,
            &[0.0, 0.0, 1.0, 0.0],
            &[0.0, 0.0],
            dt
        ));
        assert!(!at_rest(
            Model::Unicycle,
            &[0.0, 0.0, 1.0, 0.0],
            &[0.0, 1.0],
            dt
        ));
        assert!(!at_rest(
            Model::Unicycle,
            &[0.0, 0.0, 1.0, 0.2],
            &[0.0, 0.0],
            dt
        ));
    }
}
