//! One evaluation of a robot–robot pair for both robots: the terms read off for the other
//! side ([`PairSd::swapped`]) against a second evaluation from that side and against
//! finite differences, and the barriers built from them against the barriers each robot
//! builds alone, for every model and both CBF orders, both signs, near contact.

mod common;

use common::*;
use nalgebra::{Vector2, Vector3};
use polycbf_core::cbf::share::HALF;
use polycbf_core::cbf::{
    barriers_among, Barrier, CbfOrder, CbfParams, Geometry, Mover, MoverKind, MoverSkip, PairSd,
    Scene,
};
use polycbf_core::model::Model;
use polycbf_core::{signed_distance_posed, ConvexPolygon, Feature, PlacedRobot, Pose, SdOptions};
use proptest::prelude::*;

/// Two evaluations of one pair from its two sides: two walks on mirrored COs, each a
/// handful of f64 operations on coordinates of the pair's size, as in `posed.rs`.
const SIDES_TOL: f64 = 1e-9;

/// Below this |sd| the pair touches to rounding, and its normal is any of a cone.
const TOUCHING: f64 = 1e-9;

/// The finite-difference step and tolerance of `posed.rs` (Richardson-extrapolated central
/// differences).
const H: f64 = 1e-6;
const FD_TOL: f64 = 1e-6;

/// `body` placed at `pose` as an obstacle polygon in the world.
fn world(body: &ConvexPolygon, pose: Pose) -> ConvexPolygon {
    body.transformed(pose.position(), pose.theta)
}

/// The pair of `a` at `qa` and `b` at `qb`, evaluated from `a`'s side.
fn from(a: &ConvexPolygon, qa: Pose, b: &ConvexPolygon, qb: Pose) -> PairSd {
    PairSd::at(&PlacedRobot::new(a, qa), &world(b, qb), Geometry::Polygons).unwrap()
}

/// A scale for tolerances: both sizes plus how far apart the poses are.
fn pair_scale(a: &ConvexPolygon, qa: Pose, b: &ConvexPolygon, qb: Pose) -> f64 {
    let gap = (qa.position() - qb.position()).norm();
    a.radius() + b.radius() + gap.max(1.0)
}

/// Moves `qa` along the normal so that sd becomes (about) `target`.
fn near(a: &ConvexPolygon, qa: Pose, b: &ConvexPolygon, qb: Pose, target: f64) -> Pose {
    let mut p = qa;
    for _ in 0..3 {
        let s = from(a, p, b, qb);
        let step = (target - s.sd) * s.grad_q.xy();
        p = Pose::new(p.x + step.x, p.y + step.y, p.theta);
    }
    p
}

/// Inside or out, and the features of the active set.
fn signature(a: &ConvexPolygon, qa: Pose, b: &ConvexPolygon, qb: Pose) -> (bool, Vec<Feature>) {
    let s = signed_distance_posed(a, qa, b, qb, &SdOptions::default()).unwrap();
    (s.sd > 0.0, s.active.features().collect())
}

/// True when sd's features stay put for `H`-sized moves of `b`'s pose: the finite
/// differences then measure the derivatives, not a kink.
fn smooth_at(a: &ConvexPolygon, qa: Pose, b: &ConvexPolygon, qb: Pose) -> bool {
    let here = signature(a, qa, b, qb);
    (0..3).all(|c| {
        [-2.0 * H, 2.0 * H].iter().all(|&h| {
            let mut q = qb.to_vector();
            q[c] += h;
            signature(a, qa, b, Pose::from_vector(&q)) == here
        })
    })
}

/// `sd` with `b`'s pose coordinate `c` moved by `h`.
fn sd_moved(a: &ConvexPolygon, qa: Pose, b: &ConvexPolygon, qb: Pose, c: usize, h: f64) -> f64 {
    let mut q = qb.to_vector();
    q[c] += h;
    from(a, qa, b, Pose::from_vector(&q)).sd
}

/// Richardson-extrapolated central difference of sd in `b`'s coordinate `c`.
fn fd(a: &ConvexPolygon, qa: Pose, b: &ConvexPolygon, qb: Pose, c: usize) -> f64 {
    let central =
        |h: f64| (sd_moved(a, qa, b, qb, c, h) - sd_moved(a, qa, b, qb, c, -h)) / (2.0 * h);
    (4.0 * central(H / 2.0) - central(H)) / 3.0
}

/// The read-off terms of `b` against a second evaluation from `b`'s side.
fn check_sides(
    a: &ConvexPolygon,
    qa: Pose,
    b: &ConvexPolygon,
    qb: Pose,
) -> Result<(), TestCaseError> {
    let read = from(a, qa, b, qb).swapped(qa, qb);
    let second = from(b, qb, a, qa);
    let tol = SIDES_TOL * pair_scale(a, qa, b, qb);
    prop_assert!(
        (read.sd - second.sd).abs() <= tol,
        "sd {} vs {}",
        read.sd,
        second.sd
    );
    prop_assert!((read.z_star - second.z_star).norm() <= tol);
    if second.sd.abs() < TOUCHING {
        // Touching: every normal of the cone at the contact is a gradient, and each side
        // may pick another.
        return Ok(());
    }
    prop_assert!(
        (read.grad_q - second.grad_q).norm() <= tol,
        "∂sd/∂q_b read off {:?}, evaluated {:?} (sd {:e})",
        read.grad_q,
        second.grad_q,
        second.sd
    );
    // ∂n/∂q grows as 1 / sd at a CO vertex outside: relative to its size.
    let size = second.normal_dq.norm().max(1.0);
    prop_assert!(
        (read.normal_dq - second.normal_dq).norm() <= tol * size,
        "∂n/∂q_b read off {:?}, evaluated {:?}",
        read.normal_dq,
        second.normal_dq
    );
    prop_assert_eq!(read.facet, second.facet);
    Ok(())
}

/// The read-off gradient of `b` against finite differences of sd in `b`'s pose.
fn check_fd(a: &ConvexPolygon, qa: Pose, b: &ConvexPolygon, qb: Pose) -> Result<(), TestCaseError> {
    if !smooth_at(a, qa, b, qb) {
        return Ok(());
    }
    let read = from(a, qa, b, qb).swapped(qa, qb);
    let want = Vector3::from_fn(|c, _| fd(a, qa, b, qb, c));
    prop_assert!(
        (read.grad_q - want).norm() <= FD_TOL * pair_scale(a, qa, b, qb),
        "∂sd/∂q_b read off {:?}, finite differences {:?}",
        read.grad_q,
        want
    );
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1500, ..ProptestConfig::default() })]

    /// Random pairs at random poses: both signs.
    #[test]
    fn the_other_side_read_off_equals_its_own_evaluation(
        a in convex_polygon(8), b in convex_polygon(8), qa in pose_near(), qb in pose_near(),
    ) {
        check_sides(&a, qa, &b, qb)?;
        check_fd(&a, qa, &b, qb)?;
    }

    /// Within a millimetre of contact, on either side of it, and touching. Finite
    /// differences only from 0.2 mm, as in `posed.rs`: closer, sd at a CO vertex curves
    /// like `lever² / sd`, past what the step resolves.
    #[test]
    fn the_other_side_read_off_equals_its_own_evaluation_near_contact(
        a in convex_polygon(8), b in convex_polygon(8), qa in pose_near(), qb in pose_near(),
        target in prop_oneof![Just(0.0), Just(1e-6), Just(-1e-6), -1e-3..1e-3f64],
    ) {
        let qa = near(&a, qa, &b, qb, target);
        check_sides(&a, qa, &b, qb)?;
        if from(&a, qa, &b, qb).sd.abs() >= 2e-4 {
            check_fd(&a, qa, &b, qb)?;
        }
    }
}

/// A state of `model` at pose `q`, moving at 0.4 m/s where the model has a speed.
fn state(model: Model, q: Pose) -> Vec<f64> {
    match model {
        Model::SingleIntegrator => vec![q.x, q.y],
        Model::KinematicUnicycle => vec![q.x, q.y, q.theta],
        Model::Unicycle => vec![q.x, q.y, q.theta, 0.4],
    }
}

/// Peer `b` at `qb` as a robot of `model` meets it, 0.1 m its clearance.
fn peer(model: Model, (b, qb): (&ConvexPolygon, Pose), share: f64) -> Mover<'_> {
    Mover {
        shape: b,
        pose: qb,
        velocity: model.position_drift(&model.state(&state(model, qb)).unwrap()),
        clearance: 0.1,
        kind: MoverKind::Peer,
        share,
    }
}

/// Robot `a`'s barriers against peer `b`, the pair given as `known` or evaluated inside.
fn barriers_with(
    model: Model,
    params: &CbfParams,
    (a, qa): (&ConvexPolygon, Pose),
    (b, qb): (&ConvexPolygon, Pose),
    (known, share): (Option<PairSd>, f64),
) -> Vec<Barrier> {
    let mover = peer(model, (b, qb), share);
    let known = [known];
    let scene = Scene {
        movers: std::slice::from_ref(&mover),
        known: if known[0].is_some() { &known } else { &[] },
        ..Scene::default()
    };
    let robot = std::slice::from_ref(a);
    barriers_among(model, robot, &scene, &state(model, qa), params).unwrap()
}

/// Two barrier lists equal to `tol` (relative to each number's size) in every term.
fn check_barriers(got: &[Barrier], want: &[Barrier], tol: f64) -> Result<(), TestCaseError> {
    prop_assert_eq!(got.len(), want.len());
    let close = |x: f64, y: f64| (x - y).abs() <= tol * x.abs().max(y.abs()).max(1.0);
    for (g, w) in got.iter().zip(want) {
        prop_assert_eq!((g.against, g.support), (w.against, w.support));
        prop_assert!(close(g.h, w.h), "h {} vs {}", g.h, w.h);
        prop_assert!(close(g.rhs, w.rhs), "rhs {} vs {}", g.rhs, w.rhs);
        prop_assert!(close(g.lf_h, w.lf_h), "L_f h {} vs {}", g.lf_h, w.lf_h);
        for (x, y) in g
            .lhs
            .iter()
            .zip(w.lhs.iter())
            .chain(g.lg_h.iter().zip(w.lg_h.iter()))
        {
            prop_assert!(close(*x, *y), "lhs {:?} vs {:?}", g.lhs, w.lhs);
        }
        for (x, y) in g.grad.iter().zip(w.grad.iter()) {
            prop_assert!(close(*x, *y), "∂h/∂x {:?} vs {:?}", g.grad, w.grad);
        }
        prop_assert_eq!(g.turn.is_some(), w.turn.is_some());
        if let (Some((gl, gr)), Some((wl, wr))) = (g.turn, w.turn) {
            prop_assert!(close(gr, wr) && close(gl.x, wl.x) && close(gl.y, wl.y));
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 600, ..ProptestConfig::default() })]

    /// One evaluation of the pair, from `a`'s side, gives both robots the barriers each
    /// builds alone: every model, both orders, both signs, near contact.
    #[test]
    fn one_evaluation_gives_both_robots_their_barriers(
        a in convex_polygon(6), b in convex_polygon(6), qa in pose_near(), qb in pose_near(),
        target in prop_oneof![Just(None), (-0.05..0.3f64).prop_map(Some)],
        model in prop_oneof![
            Just(Model::SingleIntegrator), Just(Model::KinematicUnicycle), Just(Model::Unicycle)
        ],
        high in any::<bool>(),
    ) {
        // A single integrator does not turn: both headings are 0.
        let flat = |q: Pose| if model == Model::SingleIntegrator { Pose::new(q.x, q.y, 0.0) } else { q };
        let (qa, qb) = (flat(qa), flat(qb));
        let qa = target.map_or(qa, |t| near(&a, qa, &b, qb, t));
        let params = CbfParams {
            order: if high {
                CbfOrder::HighOrder { alpha1: 1.0, alpha2: 2.0 }
            } else {
                CbfOrder::FirstOrder
            },
            ..CbfParams::default()
        };
        let once = from(&a, qa, &b, qb);
        // The rows multiply the pair's terms by the drift, the gains and ∂n/∂q (which grows
        // as 1 / sd): a hundred times the sides' tolerance, relative to each number.
        let tol = SIDES_TOL * pair_scale(&a, qa, &b, qb) * 100.0;
        for (robot, other, known) in [
            ((&a, qa), (&b, qb), once),
            ((&b, qb), (&a, qa), once.swapped(qa, qb)),
        ] {
            let shared = barriers_with(model, &params, robot, other, (Some(known), HALF));
            let alone = barriers_with(model, &params, robot, other, (None, HALF));
            check_barriers(&shared, &alone, tol)?;
        }
    }
}

/// Known pairs must be one a mover.
#[test]
fn known_pairs_are_one_a_mover() {
    let square = ConvexPolygon::rectangle(1.0, 1.0).unwrap();
    let (qa, qb) = (Pose::new(0.0, 0.0, 0.0), Pose::new(3.0, 0.0, 0.0));
    let pair = from(&square, qa, &square, qb);
    let mover = Mover {
        shape: &square,
        pose: qb,
        velocity: Vector2::zeros(),
        clearance: 0.0,
        kind: MoverKind::Peer,
        share: HALF,
    };
    let known = [Some(pair), None];
    let scene = Scene {
        movers: std::slice::from_ref(&mover),
        known: &known,
        ..Scene::default()
    };
    let robot = std::slice::from_ref(&square);
    let params = CbfParams::default();
    let err = barriers_among(Model::SingleIntegrator, robot, &scene, &[0.0, 0.0], &params);
    assert!(err.is_err(), "{err:?}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 600, ..ProptestConfig::default() })]

    /// [`MoverSkip`], the test a batch applies before it evaluates a pair ahead, leaves out
    /// exactly the pairs the filter leaves out, whatever the robot's share of the pair; and a pair it leaves out holds for every
    /// input in the bounds, checked on the barriers built without the skip at the box's
    /// corners (the rows are linear in the input).
    #[test]
    fn the_skip_leaves_out_what_the_filter_does_and_only_what_holds(
        a in convex_polygon(6), b in convex_polygon(6), qa in pose_near(), qb in pose_near(),
        gap in 0.0..30.0f64,
        model in prop_oneof![
            Just(Model::SingleIntegrator), Just(Model::KinematicUnicycle), Just(Model::Unicycle)
        ],
        share in prop_oneof![Just(HALF), Just(0.0), Just(1.0), 0.0..=1.0f64],
    ) {
        let flat = |q: Pose| if model == Model::SingleIntegrator { Pose::new(q.x, q.y, 0.0) } else { q };
        let (qa, qb) = (flat(qa), flat(qb));
        let qa = near(&a, qa, &b, qb, gap);
        let params = CbfParams::default();
        let checked = params.clone().checked(model).unwrap();
        let x = state(model, qa);
        let placed = PlacedRobot::new(&a, qa);
        let skip = MoverSkip::new(&x, &checked, placed.bounding_circle(), a.radius());
        let filtered = barriers_with(model, &params, (&a, qa), (&b, qb), (None, share));
        if !skip.leaves_out(&peer(model, (&b, qb), share)) {
            prop_assert!(!filtered.is_empty(), "a pair not left out has its barrier");
            return Ok(());
        }
        prop_assert!(filtered.is_empty(), "the filter kept a pair the skip leaves out");
        let all = CbfParams { skip_far: false, ..params.clone() };
        let (lo, hi) = params.bounds(model);
        for barrier in barriers_with(model, &all, (&a, qa), (&b, qb), (None, share)) {
            let rows = std::iter::once((barrier.lhs, barrier.rhs)).chain(barrier.turn);
            for (lhs, rhs) in rows {
                let least: f64 = (0..2).map(|k| (lhs[k] * lo[k]).min(lhs[k] * hi[k])).sum();
                prop_assert!(least >= rhs - 1e-9, "{least} < {rhs} at sd {}", barrier.sd);
            }
        }
    }
}
