//! Right of way in closed loop: robots with plain go-to-goal nominal inputs (no rule of
//! the road of their own) filtered with [`filter_keeping_right`] every 10 ms tick, each
//! against the others as peers at their current states. Every contact is looked for with
//! the brute-force oracle of `common`, not with the code under test.

mod common;

use common::least_gap;
use polycbf_core::cbf::share::HALF;
use polycbf_core::cbf::{Against, CbfParams, Mover, MoverKind, Scene};
use polycbf_core::controller::safety_filter_among;
use polycbf_core::flow::{filter_keeping_right, held};
use polycbf_core::model::Model;
use polycbf_core::nominal::{go_to_goal, GoToGoal};
use polycbf_core::sim::step;
use polycbf_core::{ConvexPolygon, Pose};

const DT: f64 = 0.01;
const CLEARANCE: f64 = 0.05;
/// A robot within this of its goal has arrived.
const ARRIVED: f64 = 0.1;

fn params() -> CbfParams {
    CbfParams {
        gamma: 2.0,
        epsilon: 0.01,
        d_safe: CLEARANCE,
        ..CbfParams::default()
    }
}

fn square() -> ConvexPolygon {
    ConvexPolygon::rectangle(0.4, 0.4).unwrap()
}

fn at_rest(model: Model, x: f64, y: f64, theta: f64) -> Vec<f64> {
    match model {
        Model::SingleIntegrator => vec![x, y],
        Model::KinematicUnicycle => vec![x, y, theta],
        Model::Unicycle => vec![x, y, theta, 0.0],
    }
}

/// What a run found.
#[derive(Debug)]
struct Outcome {
    /// The least oracle sd between two robots or a robot and an obstacle, over every tick.
    least_sd: f64,
    /// When the last robot arrived, seconds; `None` if one never did.
    all_in: Option<f64>,
    /// Each robot's distance to its goal at the end, for the failure messages.
    #[expect(dead_code, reason = "read through Debug only")]
    left: Vec<f64>,
    /// Ticks at which some robot was turned right.
    turned: usize,
}

/// Every robot from `starts` to its goal, for at most `seconds`.
fn run(
    model: Model,
    starts: &[Vec<f64>],
    goals: &[[f64; 2]],
    obstacles: &[ConvexPolygon],
    seconds: f64,
) -> Outcome {
    let shape = square();
    let params = params();
    let checked = params.clone().checked(model).unwrap();
    let (lo, hi) = params.bounds(model);
    let mut xs = starts.to_vec();
    let (mut least_sd, mut turned) = (f64::INFINITY, 0);
    let gap = |x: &[f64], g: [f64; 2]| (x[0] - g[0]).hypot(x[1] - g[1]);
    let mut all_in = None;
    for tick in 0..(seconds / DT).round() as usize {
        let mut us = Vec::with_capacity(xs.len());
        let mut any_turned = false;
        for (k, x) in xs.iter().enumerate() {
            let movers: Vec<Mover<'_>> = (xs.iter().enumerate())
                .filter(|&(j, _)| j != k)
                .map(|(_, xj)| Mover {
                    shape: &shape,
                    pose: model.pose(xj),
                    velocity: model.position_drift(xj),
                    clearance: CLEARANCE,
                    kind: MoverKind::Peer,
                    share: HALF,
                })
                .collect();
            let scene = Scene {
                obstacles,
                movers: &movers,
                ..Scene::default()
            };
            let u_nom = go_to_goal(model, x, goals[k], &GoToGoal::default(), lo, hi);
            let out = filter_keeping_right(
                std::slice::from_ref(&shape),
                &scene,
                &model.state(x).unwrap(),
                &model.input("u_nom", &u_nom).unwrap(),
                None,
                &checked,
            )
            .unwrap();
            any_turned |= out.turned;
            us.push(out.step.u);
        }
        turned += usize::from(any_turned);
        for (x, u) in xs.iter_mut().zip(&us) {
            *x = step(model, x, u, DT, 4);
        }
        let poses: Vec<Pose> = xs.iter().map(|x| model.pose(x)).collect();
        least_sd = least_sd.min(least_gap(&shape, &poses, obstacles));
        if xs.iter().zip(goals).all(|(x, &g)| gap(x, g) < ARRIVED) {
            all_in = Some((tick + 1) as f64 * DT);
            break;
        }
    }
    Outcome {
        least_sd,
        all_in,
        left: xs.iter().zip(goals).map(|(x, &g)| gap(x, g)).collect(),
        turned,
    }
}

/// `n` robots on a circle of radius `radius` about a pillar, each facing the centre, each
/// with its goal at the antipodal point.
fn swap(model: Model, n: usize, radius: f64) -> (Vec<Vec<f64>>, Vec<[f64; 2]>) {
    (0..n)
        .map(|k| {
            let phi = std::f64::consts::TAU * k as f64 / n as f64;
            let (s, c) = phi.sin_cos();
            let start = at_rest(model, radius * c, radius * s, phi + std::f64::consts::PI);
            (start, [-radius * c, -radius * s])
        })
        .unzip()
}

/// `n` 0.4 m squares of `model` on a circle of radius `radius` swap antipodal points
/// round a 0.6 m pillar, each aiming straight at its goal: all arrive, and none touches
/// another or the pillar.
fn swap_round_a_pillar(model: Model, n: usize, radius: f64) -> Outcome {
    let pillar = [ConvexPolygon::regular(8, 0.3).unwrap()];
    let (starts, goals) = swap(model, n, radius);
    let out = run(model, &starts, &goals, &pillar, 60.0);
    eprintln!("{n} {}: {out:?}", model.name());
    assert!(out.least_sd > 0.0, "contact: {out:?}");
    assert!(out.all_in.is_some(), "not all arrived: {out:?}");
    out
}

/// Eight on a 3 m circle, single integrators and kinematic unicycles; they meet at the
/// pillar, so some are held and turned.
#[test]
fn eight_robots_swap_round_a_pillar_and_all_arrive() {
    for model in [Model::SingleIntegrator, Model::KinematicUnicycle] {
        let out = swap_round_a_pillar(model, 8, 1.5);
        assert!(out.turned > 0, "no robot was ever held: {out:?}");
    }
}

/// Sixteen on a 4 m circle (single integrators: kinematic unicycles still stall here).
#[test]
fn sixteen_robots_swap_round_a_pillar_and_all_arrive() {
    swap_round_a_pillar(Model::SingleIntegrator, 16, 2.0);
}

/// Two single integrators face to face in an aisle 2.5 robot widths wide: both get
/// through. (Two kinematic unicycles there still stall: each turn that frees one is
/// undone by its go-to-goal steering on the tick after.)
#[test]
fn two_robots_head_on_in_an_aisle_both_get_through() {
    let width = 2.5 * 0.4;
    let walls = [
        ConvexPolygon::new(&[
            [-4.0, width / 2.0],
            [4.0, width / 2.0],
            [4.0, 1.5],
            [-4.0, 1.5],
        ])
        .unwrap(),
        ConvexPolygon::new(&[
            [-4.0, -1.5],
            [4.0, -1.5],
            [4.0, -width / 2.0],
            [-4.0, -width / 2.0],
        ])
        .unwrap(),
    ];
    let model = Model::SingleIntegrator;
    let starts = [
        at_rest(model, -3.0, 0.0, 0.0),
        at_rest(model, 3.0, 0.0, 0.0),
    ];
    let goals = [[3.0, 0.0], [-3.0, 0.0]];
    let out = run(model, &starts, &goals, &walls, 60.0);
    eprintln!("aisle: {out:?}");
    assert!(out.least_sd > 0.0, "contact: {out:?}");
    assert!(out.all_in.is_some(), "not through: {out:?}");
}

/// In a head-on stall the peer that holds a robot is named, and a free robot is held by
/// nothing; turning right changes the nominal input only, never the barriers.
#[test]
fn a_stalled_robot_is_held_by_its_peer_and_the_turn_keeps_the_barriers() {
    let model = Model::SingleIntegrator;
    let params = params();
    let checked = params.clone().checked(model).unwrap();
    let shape = square();
    let other = Mover {
        shape: &shape,
        pose: Pose::new(0.52, 0.0, 0.0),
        velocity: Default::default(),
        clearance: CLEARANCE,
        kind: MoverKind::Peer,
        share: HALF,
    };
    let robot = std::slice::from_ref(&shape);
    let scene = Scene {
        movers: std::slice::from_ref(&other),
        ..Scene::default()
    };
    let x = [0.0, 0.0];
    let towards = [1.0, 0.0];
    let step = safety_filter_among(model, robot, &scene, &x, &towards, None, &params).unwrap();
    let stall = held(model, &x, &towards, &step).expect("held");
    assert_eq!(stall.by.len(), 1);
    assert_eq!(step.barriers[stall.by[0]].against, Against::Peer(0));
    assert!(stall.ahead && stall.progress < 0.5, "{stall:?}");

    let away = [-1.0, 0.0];
    let free = safety_filter_among(model, robot, &scene, &x, &away, None, &params).unwrap();
    assert_eq!(held(model, &x, &away, &free), None);

    let state = model.state(&x).unwrap();
    let keeping_right = |u_nom: &[f64]| {
        let u_nom = model.input("u_nom", u_nom).unwrap();
        filter_keeping_right(robot, &scene, &state, &u_nom, None, &checked).unwrap()
    };
    let turned = keeping_right(&towards);
    assert!(turned.turned);
    assert_eq!(turned.step.barriers, step.barriers);
    assert_ne!(turned.step.u, step.u);
    let kept = keeping_right(&away);
    assert!(!kept.turned);
    assert_eq!((kept.step.u, kept.step.barriers), (free.u, free.barriers));
}
