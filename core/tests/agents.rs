//! People first: an agent (a person-sized octagon) walks straight at a robot faster than
//! the robot can get away, and the robot, filtered against it every 10 ms tick, does not
//! drive into it: touching it, a first-order robot is at rest or moves away, and a
//! unicycle, whose speed is a state, has braked or brakes at full (see
//! `polycbf_core::cbf::mover`, "People first"). Every distance and rate is the
//! brute-force oracle's of `common`, not the code under test's.
//!
//! *Driving into* is measured at the start of every tick that begins in contact (oracle
//! sd < 0), with the input the filter returned: the robot's approach speed is
//! `−d/dτ sd(q + τ q̇)` at `τ = 0+`, the agent held where it is and the robot moving at
//! its own pose rate `q̇` (position and heading). That is the speed of the robot's
//! closest point (in contact, its deepest) along the unit vector towards the agent's.

mod common;

use common::{convex_polygon, oracle_sd_posed, pose_near};
use nalgebra::Vector2;
use polycbf_core::cbf::share::HALF;
use polycbf_core::cbf::{
    barriers_among, Against, Barrier, CbfOrder, CbfParams, Mover, MoverKind, MoverSkip, Scene,
};
use polycbf_core::controller::{safety_filter_among, FilterStatus};
use polycbf_core::model::Model;
use polycbf_core::nominal::{go_to_goal, GoToGoal};
use polycbf_core::sim::step;
use polycbf_core::{ConvexPolygon, PlacedRobot, Pose};
use proptest::prelude::*;

/// The control period.
const DT: f64 = 0.01;

/// The agent's clearance, metres (the walls' `d_safe` too).
const CLEARANCE: f64 = 0.05;

/// The robot's speed bound, m/s (single integrator: each component).
const SPEED: f64 = 0.5;

/// The unicycle's acceleration bound, m/s²: from 0.5 m/s it stops in 0.5 s.
const ACCEL: f64 = 1.0;

/// The step of the one-sided differences of [`own_rate`], seconds.
const TAU: f64 = 1e-5;

/// First-order models: a robot touching an agent does not close in, `ḣ_own >= 0` to the
/// QP's rounding; [`own_rate`] measures that to 1e-10 (the oracle's rounding, 1e-16 m,
/// over `TAU / 2`, and the extrapolated curvature term, `O(TAU²)`): 1e-9.
const FIRST_ORDER_TOL: f64 = 1e-9;

/// The unicycle, whose speed is a state: once at rest it stays within one tick of full
/// braking of rest (the module doc), so its approach speed is at most `ACCEL · DT`, and
/// the measurement's 1e-9 on top.
const AT_REST_TOL: f64 = ACCEL * DT + 1e-9;

fn robot_shape() -> ConvexPolygon {
    ConvexPolygon::rectangle(0.4, 0.4).unwrap()
}

/// A person: a regular octagon of 0.25 m radius.
fn person() -> ConvexPolygon {
    ConvexPolygon::regular(8, 0.25).unwrap()
}

/// Speed at most [`SPEED`] (the unicycle's acceleration [`ACCEL`]), turn rate 2 rad/s,
/// `γ = 2`, `ε = 0.01`, and each model's safe CBF order.
fn params(model: Model) -> CbfParams {
    let (lo, hi) = match model {
        Model::SingleIntegrator => ([-SPEED, -SPEED], [SPEED, SPEED]),
        Model::KinematicUnicycle => ([-SPEED, -2.0], [SPEED, 2.0]),
        Model::Unicycle => ([-2.0, -ACCEL], [2.0, ACCEL]),
    };
    CbfParams {
        gamma: 2.0,
        epsilon: 0.01,
        d_safe: CLEARANCE,
        u_min: Some(lo.to_vec()),
        u_max: Some(hi.to_vec()),
        order: CbfOrder::safe_default(model),
        ..CbfParams::default()
    }
}

/// Where the agent comes from, seen from the robot, which heads along +x.
#[derive(Debug, Clone, Copy, PartialEq)]
enum From {
    Front,
    Side,
    Behind,
}

const EVERY_SIDE: [From; 3] = [From::Front, From::Side, From::Behind];

/// An agent walking straight at the robot's start from 1.5 m off (1.05 m between the
/// two), its line 3 cm off the robot's centre so that no tick meets an exact tie of two
/// ways out of the overlap.
#[derive(Debug, Clone, Copy)]
struct Agent {
    start: Vector2<f64>,
    velocity: Vector2<f64>,
}

impl Agent {
    fn new(from: From, speed: f64) -> Self {
        let (start, towards) = match from {
            From::Front => (Vector2::new(1.5, 0.03), Vector2::new(-1.0, 0.0)),
            From::Side => (Vector2::new(0.03, 1.5), Vector2::new(0.0, -1.0)),
            From::Behind => (Vector2::new(-1.5, 0.03), Vector2::new(1.0, 0.0)),
        };
        Self {
            start,
            velocity: towards * speed,
        }
    }

    fn pose(&self, t: f64) -> Pose {
        let p = self.start + self.velocity * t;
        Pose::new(p.x, p.y, 0.0)
    }

    fn mover<'a>(&self, shape: &'a ConvexPolygon, t: f64) -> Mover<'a> {
        Mover {
            shape,
            pose: self.pose(t),
            velocity: self.velocity,
            clearance: CLEARANCE,
            kind: MoverKind::Agent,
            share: HALF,
        }
    }
}

/// The rate of the oracle's sd between the robot, moving from state `x` at the pose rate
/// `q̇` that input `u` gives (only its turn, `turn_only`), and `other` held at `at`:
/// `d/dτ sd(q + τ q̇)` at `τ = 0+`. A one-sided difference, Richardson-extrapolated over
/// `TAU` and `TAU / 2`: where sd has a kink it is the rate past it, and sd's curvature
/// along a turn leaves `O(TAU²)`.
fn own_rate(
    (model, x, u): (Model, &[f64], &[f64]),
    other: &ConvexPolygon,
    at: Pose,
    turn_only: bool,
) -> f64 {
    let mut dx = vec![0.0; model.state_dim()];
    model.dynamics_into(x, u, &mut dx);
    let turn = if model == Model::SingleIntegrator {
        0.0
    } else {
        dx[2]
    };
    let (vx, vy) = if turn_only {
        (0.0, 0.0)
    } else {
        (dx[0], dx[1])
    };
    let (q, shape) = (model.pose(x), robot_shape());
    let sd = |t: f64| {
        let moved = Pose::new(q.x + t * vx, q.y + t * vy, q.theta + t * turn);
        oracle_sd_posed(&shape, moved, other, at)
    };
    let here = sd(0.0);
    let forward = |t: f64| (sd(t) - here) / t;
    2.0 * forward(TAU / 2.0) - forward(TAU)
}

/// The unicycle's full braking against its speed `v` (as the filter's stopping input).
fn full_braking(v: f64) -> f64 {
    if v > 0.0 {
        -ACCEL
    } else if v < 0.0 {
        ACCEL
    } else {
        0.0
    }
}

/// What a run found.
#[derive(Debug, Default)]
struct Outcome {
    /// The least oracle sd between robot and agent at a tick.
    least_sd: f64,
    /// Ticks that began in contact with the agent (oracle sd < 0).
    contact: usize,
    /// The fastest the robot drove into the agent at a contact tick, m/s.
    worst_approach: f64,
    /// The same over the contact ticks at which the unicycle was not braking at full with
    /// its turn not closing in.
    worst_unbraked: f64,
    /// The fastest its turn alone drove into the agent at a contact tick, m/s.
    worst_turn: f64,
    /// The least oracle sd between the robot and a wall.
    least_wall_sd: f64,
    /// Steps that did not end `Optimal`.
    not_optimal: usize,
}

/// Where the robot is sent in every run but the pinned one: through the agent's line.
const GOAL: [f64; 2] = [5.0, 0.0];

/// A robot of `model` at the origin heading +x (the unicycle at speed `v0`), its nominal
/// input driving it at 0.5 m/s to `goal`, filtered every tick against `agent` and
/// `walls`, for `seconds`.
fn run(
    (model, v0, goal): (Model, f64, [f64; 2]),
    agent: Agent,
    walls: &[ConvexPolygon],
    seconds: f64,
) -> Outcome {
    let params = params(model);
    let (lo, hi) = params.bounds(model);
    let gains = GoToGoal {
        cruise: SPEED,
        ..GoToGoal::default()
    };
    let (shape, body) = (robot_shape(), person());
    let robot = std::slice::from_ref(&shape);
    let mut x = match model {
        Model::SingleIntegrator => vec![0.0, 0.0],
        Model::KinematicUnicycle => vec![0.0, 0.0, 0.0],
        Model::Unicycle => vec![0.0, 0.0, 0.0, v0],
    };
    let mut out = Outcome {
        least_sd: f64::INFINITY,
        least_wall_sd: f64::INFINITY,
        ..Outcome::default()
    };
    for tick in 0..(seconds / DT).round() as usize {
        let t = tick as f64 * DT;
        let movers = [agent.mover(&body, t)];
        let scene = Scene {
            obstacles: walls,
            movers: &movers,
            ..Scene::default()
        };
        let u_nom = go_to_goal(model, &x, goal, &gains, lo, hi);
        let filtered = safety_filter_among(model, robot, &scene, &x, &u_nom, None, &params);
        let filtered = filtered.unwrap();
        let u = filtered.u;
        out.not_optimal += usize::from(filtered.status != FilterStatus::Optimal);
        let at = agent.pose(t);
        let sd = oracle_sd_posed(&shape, model.pose(&x), &body, at);
        out.least_sd = out.least_sd.min(sd);
        if sd < 0.0 {
            out.contact += 1;
            let approach = -own_rate((model, &x, &u), &body, at, false);
            let turn = -own_rate((model, &x, &u), &body, at, true);
            out.worst_approach = out.worst_approach.max(approach);
            out.worst_turn = out.worst_turn.max(turn);
            let braking = model == Model::Unicycle
                && (u[1] - full_braking(x[3])).abs() <= 1e-12
                && turn <= FIRST_ORDER_TOL;
            if !braking {
                out.worst_unbraked = out.worst_unbraked.max(approach);
            }
        }
        for w in walls {
            let gap = oracle_sd_posed(&shape, model.pose(&x), w, Pose::default());
            out.least_wall_sd = out.least_wall_sd.min(gap);
        }
        x = step(model, &x, &u, DT, 4);
    }
    out
}

/// The agent walks at 1.5 m/s against the robot's 0.5 m/s, from each side in turn: it
/// reaches the robot (so the test can fail), and at every tick in contact the robot is at
/// rest or moves away, to [`FIRST_ORDER_TOL`].
fn first_order_robot_is_never_driven_into(model: Model) {
    for from in EVERY_SIDE {
        let out = run((model, 0.0, GOAL), Agent::new(from, 1.5), &[], 3.0);
        eprintln!("{model:?}, agent from the {from:?}: {out:?}");
        assert!(out.contact > 0, "{model:?} {from:?}: no contact, {out:?}");
        assert!(
            out.worst_approach <= FIRST_ORDER_TOL,
            "{model:?} {from:?}: drove into the agent, {out:?}"
        );
    }
}

#[test]
fn a_single_integrator_never_drives_into_an_agent_it_cannot_flee() {
    first_order_robot_is_never_driven_into(Model::SingleIntegrator);
}

#[test]
fn a_kinematic_unicycle_never_drives_into_an_agent_it_cannot_flee() {
    first_order_robot_is_never_driven_into(Model::KinematicUnicycle);
}

/// The unicycle (state [x, y, θ, v], input [ω, a]) under its high-order CBF, the agent at
/// 1.5 m/s. From the front and the side it starts cruising at 0.5 m/s, which full braking
/// takes 0.5 s to shed; the agent reaches it after 0.54 s or later, and at every tick in
/// contact it is within [`AT_REST_TOL`] of not closing in. From behind it starts at rest
/// (cruising, it gets away) and sets off; the agent walks through it and, past its
/// centre, is ahead of it, so that the robot's speed carries it in: then it brakes at
/// full, its turn not closing in, which is what the high-order rows guarantee of a speed
/// it already has (the module doc). Every contact tick is one or the other.
#[test]
fn a_unicycle_has_braked_when_an_agent_it_cannot_flee_reaches_it() {
    for from in EVERY_SIDE {
        let v0 = if from == From::Behind { 0.0 } else { SPEED };
        let out = run((Model::Unicycle, v0, GOAL), Agent::new(from, 1.5), &[], 3.0);
        eprintln!("Unicycle, agent from the {from:?}: {out:?}");
        assert!(out.contact > 0, "{from:?}: no contact, {out:?}");
        assert!(
            out.worst_unbraked <= AT_REST_TOL,
            "{from:?}: drove into the agent without braking at full, {out:?}"
        );
        if from != From::Behind {
            assert!(
                out.worst_approach <= AT_REST_TOL,
                "{from:?}: had not braked, {out:?}"
            );
        }
    }
}

/// At 0.2 m/s the agent is slower than the robot can back away: every model keeps clear of
/// it from every side, and the prediction is met at every tick (no second solve).
#[test]
fn a_robot_keeps_clear_of_an_agent_it_can_flee() {
    for model in Model::ALL {
        for from in EVERY_SIDE {
            let out = run((model, SPEED, GOAL), Agent::new(from, 0.2), &[], 8.0);
            eprintln!("{model:?}, slow agent from the {from:?}: {out:?}");
            assert!(out.least_sd >= 0.0, "{model:?} {from:?}: contact, {out:?}");
            assert_eq!(out.not_optimal, 0, "{model:?} {from:?}: {out:?}");
        }
    }
}

/// A robot 0.1 m in front of a wall, sent through it (its nominal input backs it into
/// the wall, whose row holds it), and the agent walking at it from the front at 1.5 m/s:
/// the prediction asks the robot to back off through the wall, and it stops instead. It
/// never touches the wall (oracle sd >= −1e-9: the wall's row is kept exact) and does not
/// drive into the agent, which walks into it.
#[test]
fn a_robot_pinned_between_a_wall_and_an_agent_stops() {
    let wall = ConvexPolygon::new(&[[-0.6, -2.0], [-0.3, -2.0], [-0.3, 2.0], [-0.6, 2.0]]);
    let walls = [wall.unwrap()];
    for model in [Model::SingleIntegrator, Model::KinematicUnicycle] {
        let out = run(
            (model, 0.0, [-5.0, 0.0]),
            Agent::new(From::Front, 1.5),
            &walls,
            3.0,
        );
        eprintln!("{model:?} against a wall: {out:?}");
        assert!(out.contact > 0, "{model:?}: no contact, {out:?}");
        assert!(out.not_optimal > 0, "{model:?}: the rows never conflicted");
        assert!(
            out.least_wall_sd >= -1e-9,
            "{model:?}: into the wall, {out:?}"
        );
        assert!(
            out.worst_approach <= FIRST_ORDER_TOL,
            "{model:?}: drove into the agent, {out:?}"
        );
    }
}

/// A robot that starts 2 cm into a wall, with an agent touching it on the side it would
/// back out to: the wall's row asks it to move towards the agent, the agent's held-still
/// row forbids that, and no input meets both. It does not push into the person (the
/// oracle's sd to the agent does not fall under its input, status `relaxed`): the single
/// integrator stops, the unicycle at most turns where it stands. Without the agent, it
/// backs out of the wall.
#[test]
fn a_robot_that_must_leave_a_wall_towards_an_agent_stops() {
    let wall = ConvexPolygon::new(&[[-0.6, -2.0], [-0.18, -2.0], [-0.18, 2.0], [-0.6, 2.0]]);
    let walls = [wall.unwrap()];
    let (shape, body) = (robot_shape(), person());
    let robot = std::slice::from_ref(&shape);
    // The agent's octagon 1 cm into the robot's right face, walking at it.
    let agent = Mover {
        shape: &body,
        pose: Pose::new(
            0.2 + 0.25 * (std::f64::consts::PI / 8.0).cos() - 0.01,
            0.0,
            0.0,
        ),
        velocity: Vector2::new(-1.0, 0.0),
        clearance: CLEARANCE,
        kind: MoverKind::Agent,
        share: HALF,
    };
    for model in [Model::SingleIntegrator, Model::KinematicUnicycle] {
        let params = params(model);
        let x = state(model, Pose::new(0.0, 0.0, 0.0));
        let u_nom = vec![0.0; 2];
        let filter = |movers: &[Mover<'_>]| {
            let scene = Scene {
                obstacles: &walls,
                movers,
                ..Scene::default()
            };
            safety_filter_among(model, robot, &scene, &x, &u_nom, None, &params).unwrap()
        };
        let alone = filter(&[]);
        assert!(
            alone.u[0] > 0.01,
            "{model:?}: without the agent it backs out: {alone:?}"
        );
        let step = filter(std::slice::from_ref(&agent));
        assert!(
            matches!(step.status, FilterStatus::Relaxed { .. }),
            "{model:?}: the rows conflict: {:?}",
            step.status
        );
        let approach = -own_rate((model, &x, &step.u), &body, agent.pose, false);
        assert!(
            approach <= FIRST_ORDER_TOL,
            "{model:?}: into the agent at {approach}: {step:?}"
        );
        assert!(
            step.u[0].abs() <= 1e-12,
            "{model:?}: it stays where it is: {:?}",
            step.u
        );
    }
}

/// One agent is one barrier a reply lists (`support` none, `Against::Agent`), and its
/// held-still barrier is the QP's own; a scene of peers has none.
#[test]
fn an_agent_is_listed_once() {
    let (shape, body) = (robot_shape(), person());
    let agent = Agent::new(From::Front, 1.5).mover(&body, 0.5);
    let peer = Mover {
        kind: MoverKind::Peer,
        ..agent
    };
    let listed = |m: Mover<'_>| {
        let scene = Scene {
            movers: &[m],
            ..Scene::default()
        };
        let (model, robot) = (Model::SingleIntegrator, std::slice::from_ref(&shape));
        let all = barriers_among(model, robot, &scene, &[0.0, 0.0], &params(model)).unwrap();
        let held: Vec<&Barrier> = all.iter().filter(|b| b.agent_held_still()).collect();
        let listed: Vec<&Barrier> = all.iter().filter(|b| b.support.is_none()).collect();
        (listed.len(), listed[0].against, held.len())
    };
    assert_eq!(listed(agent), (1, Against::Agent(0), 1));
    assert_eq!(listed(peer), (1, Against::Peer(0), 0));
}

/// A state of `model` at pose `q`, moving at 0.4 m/s where the model has a speed.
fn state(model: Model, q: Pose) -> Vec<f64> {
    match model {
        Model::SingleIntegrator => vec![q.x, q.y],
        Model::KinematicUnicycle => vec![q.x, q.y, q.theta],
        Model::Unicycle => vec![q.x, q.y, q.theta, 0.4],
    }
}

/// [`MoverSkip`] leaves out the pair of robot `a` at `qa` and an agent `b` at `qb` moving
/// at `v` exactly where the filter does, and where it does, every row of the pair built
/// without the skip, the held-still ones among them, holds at every corner of the input
/// box (the rows are linear in the input), to 1e-9.
fn far_agent_skip_holds(
    model: Model,
    (a, qa): (&ConvexPolygon, Pose),
    (b, qb): (&ConvexPolygon, Pose),
    v: Vector2<f64>,
) -> Result<(), TestCaseError> {
    let agent = Mover {
        shape: b,
        pose: qb,
        velocity: v,
        clearance: 0.1,
        kind: MoverKind::Agent,
        share: HALF,
    };
    let scene = Scene {
        movers: std::slice::from_ref(&agent),
        ..Scene::default()
    };
    let (robot, x) = (std::slice::from_ref(a), state(model, qa));
    let params = CbfParams::default();
    let checked = params.clone().checked(model).unwrap();
    let circle = PlacedRobot::new(a, qa).bounding_circle();
    let skip = MoverSkip::new(&x, &checked, circle, a.radius());
    let filtered = barriers_among(model, robot, &scene, &x, &params).unwrap();
    prop_assert_eq!(skip.leaves_out(&agent), filtered.is_empty());
    if !filtered.is_empty() {
        return Ok(());
    }
    let all = CbfParams {
        skip_far: false,
        ..params.clone()
    };
    let (lo, hi) = params.bounds(model);
    for barrier in barriers_among(model, robot, &scene, &x, &all).unwrap() {
        for (lhs, rhs) in barrier.rows() {
            let least: f64 = (0..2).map(|k| (lhs[k] * lo[k]).min(lhs[k] * hi[k])).sum();
            prop_assert!(least >= rhs - 1e-9, "{least} < {rhs} at sd {}", barrier.sd);
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// Random shapes, poses from overlapping to some 40 m apart, agent velocities up to 1.5 m/s
    /// a component, every model (first order): see [`far_agent_skip_holds`].
    #[test]
    fn the_far_agent_skip_holds_for_the_held_still_rows(
        a in convex_polygon(6), b in convex_polygon(6), qa in pose_near(), qb in pose_near(),
        scale in 1.0..6.0f64, (vx, vy) in (-1.5..1.5f64, -1.5..1.5f64),
        model in prop_oneof![
            Just(Model::SingleIntegrator), Just(Model::KinematicUnicycle), Just(Model::Unicycle)
        ],
    ) {
        // A single integrator does not turn.
        let flat = |q: Pose| {
            if model == Model::SingleIntegrator { Pose::new(q.x, q.y, 0.0) } else { q }
        };
        let qb = Pose::new(qb.x * scale, qb.y * scale, qb.theta);
        far_agent_skip_holds(model, (&a, flat(qa)), (&b, flat(qb)), Vector2::new(vx, vy))?;
    }
}
