//! Two posed polygons: sd against the brute-force oracle, both pose gradients and both
//! normal Jacobians against finite differences, and the rigid-motion identities.

mod common;

use common::*;
use nalgebra::Vector2;
use polycbf_core::{
    signed_distance_posed, ConvexPolygon, Feature, Pose, PosedSignedDistance, SdMethod, SdOptions,
};
use proptest::prelude::*;

/// Oracle and merge agree to 1e-9 of the pair's size, as in `signed_distance.rs`: both are
/// a handful of f64 operations on coordinates of that size. Placing the other polygon
/// adds one rotation, a few more roundings of the same size.
const ORACLE_TOL: f64 = 1e-9;

/// Finite-difference step and tolerance of `gradient.rs`, for the same reasons: the
/// central difference is Richardson-extrapolated from steps `H` and `H / 2`, so it errs by
/// O(H^4 |sd^(5)|) plus O(eps |sd| / H), under 1e-6 on these sizes even near a
/// vertex-vertex contact where sd curves like `lever^2 / sd`.
const H: f64 = 1e-6;
const TOL: f64 = 1e-6;

fn sd(
    robot: &ConvexPolygon,
    pose: Pose,
    other: &ConvexPolygon,
    other_pose: Pose,
) -> PosedSignedDistance {
    signed_distance_posed(robot, pose, other, other_pose, &SdOptions::default()).unwrap()
}

/// A scale for tolerances: both sizes plus how far apart the poses are.
fn pair_scale(robot: &ConvexPolygon, pose: Pose, other: &ConvexPolygon, other_pose: Pose) -> f64 {
    let gap = (pose.position() - other_pose.position()).norm();
    robot.radius() + other.radius() + gap.max(1.0)
}

fn check_against_oracle(
    robot: &ConvexPolygon,
    pose: Pose,
    other: &ConvexPolygon,
    other_pose: Pose,
) -> Result<(), TestCaseError> {
    let got = sd(robot, pose, other, other_pose);
    let want = oracle_sd_posed(robot, pose, other, other_pose);
    let tol = ORACLE_TOL * pair_scale(robot, pose, other, other_pose);
    prop_assert!(
        (got.sd - want).abs() <= tol,
        "sd {} oracle {} tol {}",
        got.sd,
        want,
        tol
    );
    prop_assert!((got.z_star.norm() - got.sd.abs()).abs() <= tol);
    prop_assert!(((got.witness_other - got.witness_robot) - got.z_star).norm() <= tol);
    prop_assert!((got.normal.norm() - 1.0).abs() < 1e-12);
    Ok(())
}

/// Moves `pose` along the normal so that sd becomes (about) `target`.
fn near_contact_posed(
    robot: &ConvexPolygon,
    pose: Pose,
    other: &ConvexPolygon,
    other_pose: Pose,
    target: f64,
) -> Pose {
    let mut p = pose;
    for _ in 0..3 {
        let s = sd(robot, p, other, other_pose);
        let step = (target - s.sd) * s.normal;
        p = Pose::new(p.x + step.x, p.y + step.y, p.theta);
    }
    p
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 5000, ..ProptestConfig::default() })]

    /// Random pairs at random poses, both turned: both signs of sd.
    #[test]
    fn posed_sd_matches_oracle(
        robot in convex_polygon(10), other in convex_polygon(10),
        pose in pose_near(), other_pose in pose_near(),
    ) {
        check_against_oracle(&robot, pose, &other, other_pose)?;
    }

    /// Within 1e-6 of contact, from either side.
    #[test]
    fn posed_sd_matches_oracle_near_contact(
        robot in convex_polygon(8), other in convex_polygon(8),
        pose in pose_near(), other_pose in pose_near(),
        target in prop_oneof![Just(1e-6), Just(-1e-6), Just(0.0), -1e-3..1e-3f64],
    ) {
        let pose = near_contact_posed(&robot, pose, &other, other_pose, target);
        check_against_oracle(&robot, pose, &other, other_pose)?;
    }

    /// The Clarabel route gives the same answer to the tolerances of `signed_distance.rs`
    /// (1e-7 on sd, 1e-6 within 1e-5 of contact, where Clarabel's absolute duality gap of
    /// 1e-12 is all there is), on both sides.
    #[test]
    fn posed_sd_by_clarabel_matches_exact(
        robot in convex_polygon(8), other in convex_polygon(8),
        pose in pose_near(), other_pose in pose_near(),
    ) {
        let exact = sd(&robot, pose, &other, other_pose);
        let options = SdOptions { method: SdMethod::Clarabel, ..SdOptions::default() };
        let qp = signed_distance_posed(&robot, pose, &other, other_pose, &options).unwrap();
        let tol = if exact.sd.abs() < 1e-5 { 1e-6 } else { 1e-7 };
        prop_assert!((qp.sd - exact.sd).abs() < tol, "clarabel {} exact {}", qp.sd, exact.sd);
    }
}

/// Both signs occur often in the random cases above, and near contact is on both sides.
#[test]
fn random_posed_cases_cover_both_signs() {
    use proptest::strategy::ValueTree;
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let strategy = (
        convex_polygon(10),
        convex_polygon(10),
        pose_near(),
        pose_near(),
    );
    let (mut inside, mut outside) = (0, 0);
    for _ in 0..1000 {
        let (r, o, p, q) = strategy.new_tree(&mut runner).unwrap().current();
        if sd(&r, p, &o, q).sd < 0.0 {
            inside += 1;
        } else {
            outside += 1;
        }
    }
    assert!(
        inside > 100 && outside > 100,
        "{inside} inside, {outside} outside"
    );
}

/// The active features and side: sd is smooth in both poses while these stay the same.
fn signature(s: &PosedSignedDistance) -> (bool, Vec<Feature>) {
    (s.sd < 0.0, s.active.features().collect())
}

/// The pose of `side` (0 robot, 1 other) moved by `h` along coordinate `c`.
fn moved(poses: [Pose; 2], side: usize, c: usize, h: f64) -> [Pose; 2] {
    let mut q = poses[side].to_vector();
    q[c] += h;
    let mut out = poses;
    out[side] = Pose::from_vector(&q);
    out
}

/// Richardson-extrapolated central differences of sd over `(q_i, q_j)`, six entries;
/// `None` within `H` of a kink (the active features change).
fn finite_difference(
    robot: &ConvexPolygon,
    other: &ConvexPolygon,
    poses: [Pose; 2],
) -> Option<[f64; 6]> {
    let sig = signature(&sd(robot, poses[0], other, poses[1]));
    let central = |side: usize, c: usize, h: f64| -> Option<f64> {
        let mut values = [0.0; 2];
        for (k, sign) in [1.0, -1.0].into_iter().enumerate() {
            let [p, q] = moved(poses, side, c, sign * h);
            let s = sd(robot, p, other, q);
            if signature(&s) != sig {
                return None;
            }
            values[k] = s.sd;
        }
        Some((values[0] - values[1]) / (2.0 * h))
    };
    let mut fd = [0.0; 6];
    for (k, slot) in fd.iter_mut().enumerate() {
        let (side, c) = (k / 3, k % 3);
        let (coarse, fine) = (central(side, c, H)?, central(side, c, H / 2.0)?);
        *slot = (4.0 * fine - coarse) / 3.0;
    }
    Some(fd)
}

fn check_gradients(
    robot: &ConvexPolygon,
    other: &ConvexPolygon,
    poses: [Pose; 2],
) -> Result<bool, TestCaseError> {
    let Some(fd) = finite_difference(robot, other, poses) else {
        return Ok(false);
    };
    let s = sd(robot, poses[0], other, poses[1]);
    for k in 0..6 {
        let got = if k < 3 {
            s.grad[k]
        } else {
            s.grad_other[k - 3]
        };
        prop_assert!(
            (got - fd[k]).abs() < TOL,
            "d sd/d q{}{}: analytic {} fd {} (sd {})",
            if k < 3 { "i" } else { "j" },
            k % 3,
            got,
            fd[k],
            s.sd
        );
    }
    // Translation invariance: the two computations (of the pair and of the swapped pair)
    // agree on ∂sd/∂p_j = −∂sd/∂p_i to rounding, 1e-12 on unit vectors.
    prop_assert!(
        (s.grad_other.xy() + s.grad.xy()).norm() < 1e-12,
        "{} {}",
        s.grad,
        s.grad_other
    );
    // Rotation of the whole scene about p_j: ∂sd/∂θ_i + ∂sd/∂θ_j + n · J (p_i − p_j) = 0,
    // to rounding of lever-sized products (1e-9 of the pair's scale).
    let d = poses[0].position() - poses[1].position();
    let turn = s.grad.z + s.grad_other.z + s.normal.dot(&Vector2::new(-d.y, d.x));
    prop_assert!(
        turn.abs() < 1e-9 * pair_scale(robot, poses[0], other, poses[1]),
        "rotation {}",
        turn
    );
    Ok(true)
}

/// `∂n/∂q_i`, `∂n/∂q_j` against central differences of the normal, on the smooth pieces.
/// As in `gradient.rs`: at a CO vertex `n` turns at a rate `1/sd` and its central
/// difference errs by O(h² / sd³), so pairs closer than 0.05 are left out and the
/// tolerance is 1e-5.
fn check_normals(
    robot: &ConvexPolygon,
    other: &ConvexPolygon,
    poses: [Pose; 2],
) -> Result<bool, TestCaseError> {
    let here = sd(robot, poses[0], other, poses[1]);
    if here.sd.abs() < 0.05 {
        return Ok(false);
    }
    let sig = signature(&here);
    for k in 0..6 {
        let (side, c) = (k / 3, k % 3);
        let mut normals = Vec::new();
        for sign in [1.0, -1.0] {
            let [p, q] = moved(poses, side, c, sign * H);
            let s = sd(robot, p, other, q);
            if signature(&s) != sig {
                return Ok(false);
            }
            normals.push(s.normal);
        }
        let fd = (normals[0] - normals[1]) / (2.0 * H);
        let got = if side == 0 {
            here.normal_dq.column(c)
        } else {
            here.normal_dq_other.column(c)
        };
        prop_assert!(
            (got - fd).norm() < 1e-5,
            "d n/d q{}{}: analytic {} fd {} (sd {})",
            if side == 0 { "i" } else { "j" },
            c,
            got,
            fd,
            here.sd
        );
    }
    // ∂n/∂p_j = −∂n/∂p_i (translation invariance), to rounding of 1/sd-sized entries.
    let sum = here.normal_dq.fixed_columns::<2>(0) + here.normal_dq_other.fixed_columns::<2>(0);
    prop_assert!(sum.norm() < 1e-9 * (1.0 + 1.0 / here.sd.abs()), "{sum}");
    Ok(true)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    /// Random pairs, both signs, both poses turned, away from kinks.
    #[test]
    fn both_gradients_match_finite_differences(
        robot in convex_polygon(9), other in convex_polygon(9),
        pose in pose_near(), other_pose in pose_near(),
    ) {
        check_gradients(&robot, &other, [pose, other_pose])?;
    }

    /// Between 2e-4 and 1e-3 of contact, from either side, where the gradient matters to a
    /// barrier. Not closer: at a CO vertex sd's fifth derivative along θ grows like
    /// `lever^5 / sd^4`, and the extrapolated difference's O(H^4) error reaches the
    /// tolerance near sd = 3e-5 (it did, at 1.3e-6); at 2e-4 it is 2e-8.
    #[test]
    fn both_gradients_match_finite_differences_near_contact(
        robot in convex_polygon(8), other in convex_polygon(8),
        pose in pose_near(), other_pose in pose_near(),
        gap in 2e-4..1e-3f64, inside in any::<bool>(),
    ) {
        let target = if inside { -gap } else { gap };
        let pose = near_contact_posed(&robot, pose, &other, other_pose, target);
        check_gradients(&robot, &other, [pose, other_pose])?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Both pose Jacobians of the normal (the Hessian rows the high-order CBF uses).
    #[test]
    fn both_normal_jacobians_match_finite_differences(
        robot in convex_polygon(12), other in convex_polygon(12),
        pose in pose_near(), other_pose in pose_near(),
    ) {
        check_normals(&robot, &other, [pose, other_pose])?;
    }
}

/// Enough random cases are smooth for the gradient properties to mean something.
#[test]
fn most_random_posed_cases_are_away_from_kinks() {
    use proptest::strategy::ValueTree;
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let strategy = (
        convex_polygon(9),
        convex_polygon(9),
        pose_near(),
        pose_near(),
    );
    let (mut smooth, mut normals) = (0, 0);
    for _ in 0..500 {
        let (r, o, p, q) = strategy.new_tree(&mut runner).unwrap().current();
        smooth += usize::from(finite_difference(&r, &o, [p, q]).is_some());
        normals += usize::from(check_normals(&r, &o, [p, q]).unwrap_or(false));
    }
    assert!(smooth > 400, "only {smooth} of 500 cases were smooth");
    assert!(
        normals > 350,
        "only {normals} of 500 cases had their normals checked"
    );
}
