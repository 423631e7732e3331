//! How often one control step allocates: the same number of times whatever the number of
//! obstacles it evaluates, so a map's size costs no allocator calls.
//!
//! Every allocation left is per call, not per obstacle: the signed distance of a pair
//! allocates nothing when the two have at most 16 vertices in all (each obstacle here is
//! a 12-gon, the robot a triangle), which the last test checks of the small pairs a fleet
//! is made of. (Outside the CO the walk along the edge merge builds nothing, inside one
//! pass of the merge builds nothing, and the whole CO, where neither answers, is held
//! inline; larger pairs allocate its facet list then.)

use allocation_counter::measure;
use nalgebra::Vector2;
use polycbf_core::cbf::share::HALF;
use polycbf_core::cbf::{CbfOrder, CbfParams, Mover, MoverKind, Scene};
use polycbf_core::controller::{safety_filter, safety_filter_at, ControlStep, FilterStatus};
use polycbf_core::model::Model;
use polycbf_core::{
    signed_distance, signed_distance_placed, ConvexPolygon, PlacedRobot, Pose, SdOptions,
};

fn triangle() -> Vec<ConvexPolygon> {
    vec![ConvexPolygon::new(&[[0.6, 0.0], [-0.4, 0.45], [-0.4, -0.45]]).unwrap()]
}

/// Obstacle 0, a 12-gon 0.9 m ahead of the nose of the robot at the origin, then `n − 1`
/// more on a ring of radius 6 m, at least 5.1 m from the robot: none of those binds at
/// the filtered input, yet none is far enough to be skipped (the first-order skip needs
/// `γ sd > |u|max = 5 √2`; the tests assert the barrier counts). Asked to drive into
/// obstacle 0, the filter meets the same one active row with one obstacle or with many.
fn obstacles(n: usize) -> Vec<ConvexPolygon> {
    let gon = ConvexPolygon::regular(12, 0.3).unwrap();
    let mut out = vec![gon.translated([1.2 + 0.6, 0.0].into())];
    for k in 1..n {
        let phi = std::f64::consts::TAU * k as f64 / n as f64;
        out.push(gon.translated([6.0 * phi.cos(), 6.0 * phi.sin()].into()));
    }
    out
}

/// One `safety_filter` call after a warm-up call with the same inputs (so that nothing
/// lazily set up once is counted): its step and allocation count.
fn counted_step(
    model: Model,
    x: &[f64],
    u_nom: &[f64],
    n: usize,
    params: &CbfParams,
) -> (ControlStep, u64) {
    let (robot, obstacles) = (triangle(), obstacles(n));
    let run = || safety_filter(model, &robot, &obstacles, x, u_nom, None, params).unwrap();
    run();
    let mut step = None;
    let info = measure(|| step = Some(run()));
    (step.unwrap(), info.count_total)
}

/// First order, translation: no support barriers, one barrier per obstacle.
#[test]
fn a_filter_step_allocates_the_same_for_1_and_32_obstacles() {
    let params = CbfParams::default();
    let (model, x, u_nom) = (Model::SingleIntegrator, [0.0, 0.0], [5.0, 0.0]);
    let (one, a) = counted_step(model, &x, &u_nom, 1, &params);
    let (many, b) = counted_step(model, &x, &u_nom, 32, &params);
    assert_eq!((one.barriers.len(), many.barriers.len()), (1, 32));
    assert_eq!(
        (one.status, many.status),
        (FilterStatus::Optimal, FilterStatus::Optimal)
    );
    assert!(
        one.u[0] < 5.0,
        "obstacle 0 brakes the robot: u = {:?}",
        one.u
    );
    // The same one active row, so the same arithmetic: the inputs agree exactly.
    assert_eq!(one.u, many.u);
    assert_eq!(a, b, "allocations with 1 obstacle: {a}, with 32: {b}");
}

/// The unicycle's high-order rows (ψ1 and its gradient, the turn row), at 1 m/s towards
/// obstacle 0 and told to speed up: the high-order row makes it brake.
#[test]
fn a_high_order_filter_step_allocates_the_same_for_1_and_32_obstacles() {
    let params = CbfParams {
        order: CbfOrder::HighOrder {
            alpha1: 1.0,
            alpha2: 2.0,
        },
        ..CbfParams::default()
    };
    let (model, x, u_nom) = (Model::Unicycle, [0.0, 0.0, 0.0, 1.0], [0.0, 8.0]);
    let (one, a) = counted_step(model, &x, &u_nom, 1, &params);
    let (many, b) = counted_step(model, &x, &u_nom, 32, &params);
    // The robot's nose meets a vertex of obstacle 0 (a CO vertex is active, not one
    // facet), so no support barrier follows: one barrier per obstacle.
    assert_eq!((one.barriers.len(), many.barriers.len()), (1, 32));
    assert_eq!(
        (one.status, many.status),
        (FilterStatus::Optimal, FilterStatus::Optimal)
    );
    assert!(
        one.u[1] < 0.0,
        "obstacle 0 makes the robot brake: u = {:?}",
        one.u
    );
    assert_eq!(one.u, many.u);
    assert_eq!(a, b, "allocations with 1 obstacle: {a}, with 32: {b}");
}

/// A rectangular robot at the origin among `n` rectangular peers and `n` 12-gon obstacles:
/// peer 0 0.6 m ahead and obstacle 0 0.9 m to its left, the others on rings of 6 m and
/// 7 m, each within reach (the tests assert the barrier counts).
fn crowd(n: usize) -> (Vec<ConvexPolygon>, Vec<Pose>) {
    let gon = ConvexPolygon::regular(12, 0.3).unwrap();
    let mut obstacles = vec![gon.translated([0.0, 1.5].into())];
    let mut peers = vec![Pose::new(1.3, 0.0, 0.3)];
    for k in 1..n {
        let phi = std::f64::consts::TAU * k as f64 / n as f64;
        obstacles.push(gon.translated([7.0 * phi.cos(), 7.0 * phi.sin()].into()));
        peers.push(Pose::new(6.0 * phi.cos(), 6.0 * phi.sin(), phi));
    }
    (obstacles, peers)
}

/// One filter step of the rectangle among `crowd(n)`, after a warm-up: its step and
/// allocation count.
fn counted_crowd_step(
    model: Model,
    x: &[f64],
    u_nom: &[f64],
    n: usize,
    params: &CbfParams,
) -> (ControlStep, u64) {
    let robot = [ConvexPolygon::rectangle(0.6, 0.4).unwrap()];
    let peer = ConvexPolygon::rectangle(0.6, 0.4).unwrap();
    let (obstacles, poses) = crowd(n);
    let movers: Vec<Mover<'_>> = poses
        .iter()
        .map(|&pose| Mover {
            shape: &peer,
            pose,
            velocity: Vector2::zeros(),
            clearance: 0.1,
            kind: MoverKind::Peer,
            share: HALF,
        })
        .collect();
    let scene = Scene {
        obstacles: &obstacles,
        near: None,
        movers: &movers,
        known: &[],
    };
    let state = model.state(x).unwrap();
    let u_nom = model.input("u_nom", u_nom).unwrap();
    let params = params.clone().checked(model).unwrap();
    let run = || safety_filter_at(&robot, &scene, &state, &u_nom, None, &params).unwrap();
    run();
    let mut step = None;
    let info = measure(|| step = Some(run()));
    (step.unwrap(), info.count_total)
}

/// Peers are placed nowhere and no pair builds a list: a filter among 12 rectangular
/// peers and 12 obstacles allocates as often as among one of each, first and high order.
#[test]
fn a_filter_among_12_peers_and_12_obstacles_allocates_as_among_one_of_each() {
    let high = CbfParams {
        order: CbfOrder::HighOrder {
            alpha1: 1.0,
            alpha2: 2.0,
        },
        ..CbfParams::default()
    };
    let cases: [(Model, &[f64], &[f64], CbfParams); 2] = [
        (
            Model::SingleIntegrator,
            &[0.0, 0.0],
            &[5.0, 0.0],
            CbfParams::default(),
        ),
        (Model::Unicycle, &[0.0, 0.0, 0.0, 1.0], &[0.0, 8.0], high),
    ];
    for (model, x, u_nom, params) in cases {
        let (one, a) = counted_crowd_step(model, x, u_nom, 1, &params);
        let (many, b) = counted_crowd_step(model, x, u_nom, 12, &params);
        let pairs = |s: &ControlStep| s.barriers.iter().filter(|b| b.support.is_none()).count();
        assert_eq!((pairs(&one), pairs(&many)), (2, 24), "{model:?}");
        assert_eq!(
            a, b,
            "{model:?}: allocations among 1 + 1: {a}, among 12 + 12: {b}"
        );
    }
}

/// Poses of a robot about an obstacle at the origin, from overlapping to 1.5 m apart, at
/// headings between edge directions and at headings that line edges up, exactly and to
/// within rounding (where the merge pairs parallel edges, and may find a pair at both
/// ends of its facet list: then the CO is built whole).
fn poses_about() -> Vec<Pose> {
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_3, TAU};
    let mut headings = vec![0.3, 1.0, 2.9];
    for k in 0..4 {
        for step in [FRAC_PI_2, FRAC_PI_3] {
            let aligned = k as f64 * step;
            headings.extend([aligned, aligned + 1e-13, aligned - 1e-13]);
        }
    }
    let mut poses = Vec::new();
    for r in [0.0, 0.2, 0.5, 0.8, 1.1, 1.5] {
        for k in 0..16 {
            let phi = TAU * k as f64 / 16.0;
            for &theta in &headings {
                poses.push(Pose::new(r * phi.cos(), r * phi.sin(), theta));
            }
        }
    }
    poses
}

/// The signed distance of 4×4, 4×6 and 6×6 pairs (rectangles and hexagons, a fleet's
/// robots and boxes), disjoint and overlapping, allocates nothing: by `signed_distance`,
/// and by `signed_distance_placed` for a robot placed beforehand.
#[test]
fn small_pairs_allocate_nothing() {
    let rectangle = ConvexPolygon::rectangle(0.8, 0.5).unwrap();
    let square = ConvexPolygon::rectangle(0.6, 0.6).unwrap();
    let hexagon = ConvexPolygon::regular(6, 0.4).unwrap();
    let box6 = ConvexPolygon::new(&[
        [-0.5, -0.2],
        [0.0, -0.4],
        [0.5, -0.2],
        [0.5, 0.2],
        [0.0, 0.4],
        [-0.5, 0.2],
    ])
    .unwrap();
    let pairs = [
        ("4x4", &rectangle, &square),
        ("4x6", &rectangle, &hexagon),
        ("6x6", &hexagon, &box6),
    ];
    let poses = poses_about();
    let options = SdOptions::default();
    for (name, robot, obstacle) in pairs {
        let placed: Vec<PlacedRobot<'_>> =
            poses.iter().map(|&p| PlacedRobot::new(robot, p)).collect();
        let (mut apart, mut overlapping) = (0, 0);
        let info = measure(|| {
            for &pose in &poses {
                let s = signed_distance(robot, pose, obstacle, &options).unwrap();
                if s.sd > 0.0 {
                    apart += 1;
                } else {
                    overlapping += 1;
                }
            }
            for robot in &placed {
                signed_distance_placed(robot, obstacle, &options).unwrap();
            }
        });
        assert!(
            apart > 100 && overlapping > 100,
            "{name}: {apart} disjoint and {overlapping} overlapping poses"
        );
        assert_eq!(
            info.count_total, 0,
            "{name}: {} allocations",
            info.count_total
        );
    }
}
