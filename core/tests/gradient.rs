//! The pose gradient from eq. (16)–(17) against central finite differences of sd.

mod common;

use common::*;
use polycbf_core::{
    signed_distance, ConfigurationObstacle, ConvexPolygon, PlacedRobot, Pose, SdOptions,
};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    /// Random pairs, both signs, away from kinks.
    #[test]
    fn gradient_matches_finite_differences(
        robot in convex_polygon(9), obstacle in convex_polygon(9), pose in pose_near(),
    ) {
        check_gradient(&robot, pose, &obstacle)?;
    }

    /// Up to 40 vertices each, so that the outside case takes the local walk.
    #[test]
    fn gradient_matches_finite_differences_on_large_pairs(
        robot in convex_polygon(40), obstacle in convex_polygon(40), pose in pose_near(),
    ) {
        check_gradient(&robot, pose, &obstacle)?;
    }

    /// Across contact: with the origin 1e-5 outside and 1e-5 inside the middle of the
    /// same CO facet, the two gradients agree, and both match finite differences.
    #[test]
    fn gradient_is_continuous_across_contact(
        robot in convex_polygon(8), obstacle in convex_polygon(8), pose in pose_near(), facet in 0usize..64,
    ) {
        let placed = PlacedRobot::new(&robot, pose);
        let co = ConfigurationObstacle::new(&placed, &obstacle);
        let k = facet % co.len();
        let mid = (co.vertices()[k].point.coords + co.vertices()[(k + 1) % co.len()].point.coords) / 2.0;
        let a = co.facets()[k].a;
        // Translating the robot by t moves the CO by -t: put the facet's middle at -s a.
        let at = |s: f64| {
            let t = mid + a * s;
            Pose::new(pose.x + t.x, pose.y + t.y, pose.theta)
        };
        let (out_pose, in_pose) = (at(1e-5), at(-1e-5));
        let out = signed_distance(&robot, out_pose, &obstacle, &SdOptions::default()).unwrap();
        let inn = signed_distance(&robot, in_pose, &obstacle, &SdOptions::default()).unwrap();
        prop_assert!((out.sd - 1e-5).abs() < 1e-9 && (inn.sd + 1e-5).abs() < 1e-9, "{} {}", out.sd, inn.sd);
        let (so, si) = (signature(&out), signature(&inn));
        // A facet shorter than 2e-5 may hand the inside case to a neighbour.
        prop_assume!(so.1 == si.1);
        // The two poses are 2e-5 apart and sd is smooth through contact on one facet:
        // the gradients differ by O(2e-5 |Hessian|).
        prop_assert!((out.grad - inn.grad).norm() < 1e-4, "outside {} inside {}", out.grad, inn.grad);
        check_gradient(&robot, out_pose, &obstacle)?;
        check_gradient(&robot, in_pose, &obstacle)?;
    }
}

/// Enough random cases are smooth for the property above to mean something.
#[test]
fn most_random_cases_are_away_from_kinks() {
    use proptest::strategy::ValueTree;
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let strategy = (convex_polygon(9), convex_polygon(9), pose_near());
    let mut smooth = 0;
    for _ in 0..500 {
        let (r, o, p) = strategy.new_tree(&mut runner).unwrap().current();
        if finite_difference(&r, p, &o).is_some() {
            smooth += 1;
        }
    }
    assert!(smooth > 450, "only {smooth} of 500 cases were smooth");
}

/// `∂n/∂q` against central differences of the normal, on the same smooth pieces.
/// At a CO vertex `n` turns at a rate `1/sd`, and its central difference errs by
/// O(h² / sd³): pairs closer than 0.05 are left out and the tolerance is 1e-5.
fn check_normal(
    robot: &ConvexPolygon,
    pose: Pose,
    obstacle: &ConvexPolygon,
) -> Result<bool, TestCaseError> {
    let here = signed_distance(robot, pose, obstacle, &SdOptions::default()).unwrap();
    if here.sd.abs() < 0.05 {
        return Ok(false);
    }
    let sig = signature(&here);
    for c in 0..3 {
        let mut normals = Vec::new();
        for sign in [1.0, -1.0] {
            let mut q = pose.to_vector();
            q[c] += sign * FD_STEP;
            let s = signed_distance(
                robot,
                Pose::from_vector(&q),
                obstacle,
                &SdOptions::default(),
            )
            .unwrap();
            if signature(&s) != sig {
                return Ok(false);
            }
            normals.push(s.normal);
        }
        let fd = (normals[0] - normals[1]) / (2.0 * FD_STEP);
        prop_assert!(
            (here.normal_dq.column(c) - fd).norm() < 1e-5,
            "d n/d q{}: analytic {} fd {} (sd {})",
            c,
            here.normal_dq.column(c),
            fd,
            here.sd
        );
    }
    Ok(true)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// The normal's pose Jacobian (the Hessian rows the high-order CBF uses).
    #[test]
    fn normal_jacobian_matches_finite_differences(
        robot in convex_polygon(12), obstacle in convex_polygon(12), pose in pose_near(),
    ) {
        check_normal(&robot, pose, &obstacle)?;
    }
}

/// Pure translation: the paper's closed form d_p b^c = -A^c gives grad_xy = normal.
#[test]
fn translation_gradient_is_the_normal() {
    let robot = ConvexPolygon::new(&[[0.5, 0.0], [-0.3, 0.3], [-0.3, -0.3]]).unwrap();
    let obstacle = ConvexPolygon::regular(6, 1.0).unwrap();
    for pose in [Pose::new(2.0, 0.5, 0.2), Pose::new(0.3, 0.1, 1.0)] {
        let s = signed_distance(&robot, pose, &obstacle, &SdOptions::default()).unwrap();
        assert!((s.grad.xy() - s.normal).norm() < 1e-12);
    }
}
