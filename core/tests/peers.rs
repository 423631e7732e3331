//! Closed loop with peers and agents: robots filtered every 10 ms tick against each other
//! as peers (both states current) and against agents at constant velocity, integrated
//! with `sim::step`; every contact is looked for with the brute-force oracle of
//! `common`, not with the code under test.

mod common;

use common::{least_gap, oracle_sd_posed};
use nalgebra::Vector2;
use polycbf_core::cbf::share::HALF;
use polycbf_core::cbf::{CbfOrder, CbfParams, Mover, MoverKind, Scene};
use polycbf_core::controller::{safety_filter_among, FilterStatus};
use polycbf_core::model::Model;
use polycbf_core::nominal::{go_to_goal, GoToGoal};
use polycbf_core::sim::step;
use polycbf_core::{ConvexPolygon, Pose};

/// The control period.
const DT: f64 = 0.01;

/// How far to the right of its goal each robot aims, radians. Two robots head-on are a
/// symmetric pair: each filter leaves only the sideways part of a nominal input that
/// points straight at the other, and a nominal with no sideways part stalls them face to
/// face. Aiming a little right of the goal makes them pass each other on the right; the
/// bias is small enough that, unfiltered, they still run into each other (each test
/// checks that they do).
const RIGHT_BIAS: f64 = 0.05;

fn robot_shape() -> ConvexPolygon {
    ConvexPolygon::new(&[[0.3, 0.0], [-0.2, 0.2], [-0.2, -0.2]]).unwrap()
}

/// The go-to-goal input of `model` at `x`, aimed `bias` radians right of `goal`.
fn nominal(model: Model, x: &[f64], goal: [f64; 2], params: &CbfParams, bias: f64) -> Vec<f64> {
    let (lo, hi) = params.bounds(model);
    let gains = GoToGoal::default();
    match model {
        Model::SingleIntegrator => {
            let u = go_to_goal(model, x, goal, &gains, lo, hi);
            let (s, c) = (-bias).sin_cos();
            vec![c * u[0] - s * u[1], s * u[0] + c * u[1]]
        }
        // Believing itself turned further left, the robot steers right of the goal.
        Model::KinematicUnicycle | Model::Unicycle => {
            let mut turned = x.to_vec();
            turned[2] += bias;
            go_to_goal(model, &turned, goal, &gains, lo, hi)
        }
    }
}

/// What a run found.
#[derive(Debug)]
struct Outcome {
    /// The least oracle sd between any two robots, and between a robot and an obstacle or
    /// agent, over every tick.
    least_sd: f64,
    /// Each robot's distance to its goal at the end.
    left: Vec<f64>,
    /// Control steps that did not end `Optimal`.
    not_optimal: usize,
}

/// An agent: a shape moving at constant velocity from `start`, never turning.
struct Agent {
    shape: ConvexPolygon,
    start: Pose,
    velocity: Vector2<f64>,
    clearance: f64,
}

impl Agent {
    fn pose(&self, t: f64) -> Pose {
        let p = self.start.position() + self.velocity * t;
        Pose::new(p.x, p.y, self.start.theta)
    }
}

/// Every robot (one shape, of `model`) from `starts` through its `routes` for `seconds`
/// (the nominal aims at a route's next point, the next once within 0.6 m, the last one
/// the goal), each filtered each tick against the obstacles, the agents, and every other
/// robot as a peer at its current state; all inputs applied together. Unless `filtered`
/// is false: then every robot applies its nominal input, the control experiment.
#[allow(clippy::too_many_arguments)]
fn run(
    (filtered, bias): (bool, f64),
    model: Model,
    params: &CbfParams,
    starts: &[Vec<f64>],
    routes: &[Vec<[f64; 2]>],
    obstacles: &[ConvexPolygon],
    agents: &[Agent],
    seconds: f64,
) -> Outcome {
    let shape = robot_shape();
    let clearance = 0.05;
    let mut xs: Vec<Vec<f64>> = starts.to_vec();
    let mut legs = vec![0; xs.len()];
    let (mut least_sd, mut not_optimal) = (f64::INFINITY, 0);
    let ticks = (seconds / DT).round() as usize;
    for tick in 0..ticks {
        let t = tick as f64 * DT;
        let mut us = Vec::with_capacity(xs.len());
        for (k, x) in xs.iter().enumerate() {
            let peers = xs
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != k)
                .map(|(_, xj)| Mover {
                    shape: &shape,
                    pose: model.pose(xj),
                    velocity: model.position_drift(xj),
                    clearance,
                    kind: MoverKind::Peer,
                    share: HALF,
                });
            let others = agents.iter().map(|a| Mover {
                shape: &a.shape,
                pose: a.pose(t),
                velocity: a.velocity,
                clearance: a.clearance,
                kind: MoverKind::Agent,
                share: HALF,
            });
            let movers: Vec<Mover<'_>> = peers.chain(others).collect();
            let scene = Scene {
                obstacles,
                near: None,
                movers: &movers,
                known: &[],
            };
            let route = &routes[k];
            let near = |p: [f64; 2]| (x[0] - p[0]).hypot(x[1] - p[1]) < 0.6;
            if legs[k] + 1 < route.len() && near(route[legs[k]]) {
                legs[k] += 1;
            }
            let u_nom = nominal(model, x, route[legs[k]], params, bias);
            if !filtered {
                us.push(u_nom);
                continue;
            }
            let out = safety_filter_among(
                model,
                std::slice::from_ref(&shape),
                &scene,
                x,
                &u_nom,
                None,
                params,
            )
            .unwrap();
            not_optimal += usize::from(out.status != FilterStatus::Optimal);
            us.push(out.u);
        }
        for (x, u) in xs.iter_mut().zip(&us) {
            *x = step(model, x, u, DT, 4);
        }
        let t = t + DT;
        let poses: Vec<Pose> = xs.iter().map(|x| model.pose(x)).collect();
        least_sd = least_sd.min(least_gap(&shape, &poses, obstacles));
        for (p, a) in poses
            .iter()
            .flat_map(|p| agents.iter().map(move |a| (p, a)))
        {
            least_sd = least_sd.min(oracle_sd_posed(&shape, *p, &a.shape, a.pose(t)));
        }
    }
    let left = xs
        .iter()
        .zip(routes)
        .map(|(x, r)| {
            let g = r[r.len() - 1];
            (x[0] - g[0]).hypot(x[1] - g[1])
        })
        .collect();
    Outcome {
        least_sd,
        left,
        not_optimal,
    }
}

/// A state of `model` at `(x, y)` heading `theta`, at rest.
fn at_rest(model: Model, x: f64, y: f64, theta: f64) -> Vec<f64> {
    match model {
        Model::SingleIntegrator => vec![x, y],
        Model::KinematicUnicycle => vec![x, y, theta],
        Model::Unicycle => vec![x, y, theta, 0.0],
    }
}

/// Two robots 6 m apart, each with its goal at the other's start: they never touch, and
/// both end within `left` of their goals.
fn head_on(model: Model, order: CbfOrder, left: f64) -> Outcome {
    let bias = RIGHT_BIAS;
    let params = CbfParams {
        order,
        gamma: 2.0,
        epsilon: 0.01,
        ..CbfParams::default()
    };
    let starts = [
        at_rest(model, -3.0, 0.0, 0.0),
        at_rest(model, 3.0, 0.0, std::f64::consts::PI),
    ];
    let goals = [vec![[3.0, 0.0]], vec![[-3.0, 0.0]]];
    let unfiltered = run(
        (false, bias),
        model,
        &params,
        &starts,
        &goals,
        &[],
        &[],
        20.0,
    );
    assert!(
        unfiltered.least_sd < 0.0,
        "{model:?} unfiltered: {unfiltered:?}"
    );
    let out = run(
        (true, bias),
        model,
        &params,
        &starts,
        &goals,
        &[],
        &[],
        20.0,
    );
    eprintln!(
        "head-on {model:?}: {out:?}; unfiltered least sd {}",
        unfiltered.least_sd
    );
    assert!(out.least_sd > 0.0, "{model:?}: contact, {out:?}");
    // Every QP met every constraint: the safety argument holds at each tick.
    assert_eq!(out.not_optimal, 0, "{model:?}: {out:?}");
    assert!(
        out.left.iter().all(|&d| d < left),
        "{model:?}: stalled, {out:?}"
    );
    out
}

#[test]
fn head_on_single_integrators_pass_without_contact() {
    head_on(Model::SingleIntegrator, CbfOrder::FirstOrder, 0.3);
}

/// The two stall nose to nose, each 3.04 m from its goal after 20 s (at the midpoint),
/// never touching: a unicycle cannot step sideways, its heading points partly into the
/// other, and the filter stops what does. Neither this bias nor a larger one (0.08 rad),
/// nor first aiming 0.15 m right of the midpoint, gets them past; the test holds them to
/// no contact and to 2.8 m of progress each.
#[test]
fn head_on_kinematic_unicycles_meet_without_contact() {
    head_on(Model::KinematicUnicycle, CbfOrder::FirstOrder, 3.2);
}

#[test]
fn head_on_unicycles_pass_without_contact_at_high_order() {
    let order = CbfOrder::safe_default(Model::Unicycle);
    head_on(Model::Unicycle, order, 0.3);
}

/// Eight kinematic unicycles on a circle of radius 4 m swap antipodal points round a
/// pillar at the centre: no robot touches another or the pillar. Each nominal first aims
/// at a point 0.8 m from the centre a quarter turn to its right (a roundabout close
/// enough that, unfiltered, they hit the pillar and each other), then at its goal. They
/// jam round the pillar, each 4.31 m from its goal after 40 s, a unicycle's deadlock as
/// in the head-on case: the test holds them to no contact and to 3 m of progress each.
#[test]
fn eight_robots_swap_round_a_pillar_without_contact() {
    let (model, bias) = (Model::KinematicUnicycle, RIGHT_BIAS);
    let params = CbfParams {
        gamma: 2.0,
        epsilon: 0.01,
        d_safe: 0.05,
        ..CbfParams::default()
    };
    let pillar = [ConvexPolygon::regular(8, 0.6).unwrap()];
    let (mut starts, mut goals) = (Vec::new(), Vec::new());
    for k in 0..8 {
        let phi = std::f64::consts::TAU * k as f64 / 8.0;
        let (s, c) = phi.sin_cos();
        starts.push(at_rest(model, 4.0 * c, 4.0 * s, phi + std::f64::consts::PI));
        goals.push(vec![[-0.8 * s, 0.8 * c], [-4.0 * c, -4.0 * s]]);
    }
    let unfiltered = run(
        (false, bias),
        model,
        &params,
        &starts,
        &goals,
        &pillar,
        &[],
        40.0,
    );
    assert!(unfiltered.least_sd < 0.0, "unfiltered: {unfiltered:?}");
    let out = run(
        (true, bias),
        model,
        &params,
        &starts,
        &goals,
        &pillar,
        &[],
        40.0,
    );
    eprintln!(
        "eight robots: {out:?}; unfiltered least sd {}",
        unfiltered.least_sd
    );
    assert!(out.least_sd > 0.0, "contact: {out:?}");
    assert!(out.left.iter().all(|&d| d < 5.0), "stalled: {out:?}");
    assert_eq!(out.not_optimal, 0, "{out:?}");
}

/// An agent (a 0.6 m box at 0.8 m/s) crosses a robot's path at right angles, timed to
/// meet it: the robot, filtered against it as an agent, never touches it and still
/// reaches its goal.
fn crossing(model: Model) -> Outcome {
    let bias = RIGHT_BIAS;
    let params = CbfParams {
        gamma: 2.0,
        epsilon: 0.01,
        ..CbfParams::default()
    };
    let agent = Agent {
        shape: ConvexPolygon::rectangle(0.6, 0.6).unwrap(),
        start: Pose::new(0.0, -3.0, 0.0),
        velocity: Vector2::new(0.0, 0.8),
        clearance: 0.1,
    };
    let starts = [at_rest(model, -3.0, 0.0, 0.0)];
    let route = [vec![[3.0, 0.0]]];
    let agents = [agent];
    let unfiltered = run(
        (false, bias),
        model,
        &params,
        &starts,
        &route,
        &[],
        &agents,
        15.0,
    );
    assert!(
        unfiltered.least_sd < 0.0,
        "{model:?} unfiltered: {unfiltered:?}"
    );
    let out = run(
        (true, bias),
        model,
        &params,
        &starts,
        &route,
        &[],
        &agents,
        15.0,
    );
    eprintln!(
        "crossing {model:?}: {out:?}; unfiltered least sd {}",
        unfiltered.least_sd
    );
    assert!(out.least_sd > 0.0, "{model:?}: contact, {out:?}");
    // Every QP met every constraint: the safety argument holds at each tick.
    assert_eq!(out.not_optimal, 0, "{model:?}: {out:?}");
    assert!(out.left[0] < 0.3, "{model:?}: stalled, {out:?}");
    out
}

#[test]
fn an_agent_crossing_a_single_integrator_is_avoided() {
    crossing(Model::SingleIntegrator);
}

#[test]
fn an_agent_crossing_a_kinematic_unicycle_is_avoided() {
    crossing(Model::KinematicUnicycle);
}

/// An agent walks head on at a kinematic unicycle that has a wall 0.3 m behind it. The
/// robot backs away until the wall stops it, and from then on the agent's row and the
/// wall's conflict: the relaxed filter keeps the wall's row exactly and lets the agent's
/// go, so the robot never touches the wall (oracle sd >= -1e-6, the zero-order hold's
/// error), though the agent, which does not avoid anyone, walks into it.
#[test]
fn an_agent_pressing_a_robot_against_a_wall_gives_way_to_the_wall() {
    let model = Model::KinematicUnicycle;
    let params = CbfParams {
        gamma: 2.0,
        ..CbfParams::default()
    };
    let shape = robot_shape();
    let wall = ConvexPolygon::new(&[[-0.8, -2.0], [-0.5, -2.0], [-0.5, 2.0], [-0.8, 2.0]]).unwrap();
    let obstacles = [wall];
    let agent = Agent {
        shape: ConvexPolygon::rectangle(0.6, 0.6).unwrap(),
        start: Pose::new(3.0, 0.0, 0.0),
        velocity: Vector2::new(-1.0, 0.0),
        clearance: 0.1,
    };
    let mut x = at_rest(model, 0.0, 0.0, 0.0);
    let (mut wall_sd, mut agent_sd, mut relaxed) = (f64::INFINITY, f64::INFINITY, 0);
    for tick in 0..300 {
        let t = tick as f64 * DT;
        let movers = [Mover {
            shape: &agent.shape,
            pose: agent.pose(t),
            velocity: agent.velocity,
            clearance: agent.clearance,
            kind: MoverKind::Agent,
            share: HALF,
        }];
        let scene = Scene {
            obstacles: &obstacles,
            near: None,
            movers: &movers,
            known: &[],
        };
        let u_nom = [0.0, 0.0];
        let out = safety_filter_among(
            model,
            std::slice::from_ref(&shape),
            &scene,
            &x,
            &u_nom,
            None,
            &params,
        )
        .unwrap();
        relaxed += usize::from(matches!(out.status, FilterStatus::Relaxed { .. }));
        x = step(model, &x, &out.u, DT, 4);
        let p = model.pose(&x);
        wall_sd = wall_sd.min(oracle_sd_posed(&shape, p, &obstacles[0], Pose::default()));
        agent_sd = agent_sd.min(oracle_sd_posed(&shape, p, &agent.shape, agent.pose(t + DT)));
    }
    eprintln!("wall sd {wall_sd}, agent sd {agent_sd}, {relaxed} relaxed ticks");
    assert!(relaxed > 0, "the rows never conflicted");
    assert!(
        agent_sd < 0.0,
        "the agent never reached the robot: {agent_sd}"
    );
    assert!(wall_sd >= -1e-6, "pushed into the wall: {wall_sd}");
}
