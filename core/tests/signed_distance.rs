//! Signed distance against the brute-force oracle, Exact against Clarabel, and the
//! documented answers on degenerate configurations.

mod common;

use common::*;
use nalgebra::Vector2;
use polycbf_core::{
    signed_distance, ActiveSet, ConvexPolygon, JacobianMethod, Pose, SdMethod, SdOptions,
};
use proptest::prelude::*;

/// Oracle and merge agree to 1e-9 of the pair's size: both are a handful of f64
/// operations on coordinates of that size (the hull needs no tolerance of its own).
const ORACLE_TOL: f64 = 1e-9;

fn check_against_oracle(
    robot: &ConvexPolygon,
    pose: Pose,
    obstacle: &ConvexPolygon,
) -> Result<(), TestCaseError> {
    let got = signed_distance(robot, pose, obstacle, &SdOptions::default()).unwrap();
    let want = oracle_sd(robot, pose, obstacle);
    let tol = ORACLE_TOL * scale(robot, pose, obstacle);
    prop_assert!(
        (got.sd - want).abs() <= tol,
        "sd {} oracle {} tol {}",
        got.sd,
        want,
        tol
    );
    prop_assert!((got.z_star.norm() - got.sd.abs()).abs() <= tol);
    prop_assert!(((got.witness_obstacle - got.witness_robot) - got.z_star).norm() <= tol);
    prop_assert!((got.normal.norm() - 1.0).abs() < 1e-12);
    prop_assert!(got.grad.iter().all(|g| g.is_finite()));
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 6000, ..ProptestConfig::default() })]

    /// Random convex pairs at random poses: both signs of sd.
    #[test]
    fn exact_matches_oracle_on_random_pairs(
        robot in convex_polygon(10), obstacle in convex_polygon(10), pose in pose_near(),
    ) {
        check_against_oracle(&robot, pose, &obstacle)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Pairs with up to 40 vertices each: the outside case is answered by the local walk,
    /// the inside case by the whole CO.
    #[test]
    fn exact_matches_oracle_on_large_pairs(
        robot in convex_polygon(40), obstacle in convex_polygon(40), pose in pose_near(),
    ) {
        check_against_oracle(&robot, pose, &obstacle)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2500, ..ProptestConfig::default() })]

    /// Within 1e-6 of contact, from either side.
    #[test]
    fn exact_matches_oracle_near_contact(
        robot in convex_polygon(8), obstacle in convex_polygon(8), pose in pose_near(),
        target in prop_oneof![Just(1e-6), Just(-1e-6), Just(0.0), -1e-3..1e-3f64],
    ) {
        let pose = near_contact(&robot, pose, &obstacle, target);
        check_against_oracle(&robot, pose, &obstacle)?;
    }

    /// Boxes and regular polygons at headings that make edges parallel.
    #[test]
    fn exact_matches_oracle_with_shared_edge_directions(
        robot in aligned_polygon(), obstacle in aligned_polygon(),
        x in -4.0..4.0f64, y in -4.0..4.0f64, theta in aligned_heading(),
    ) {
        check_against_oracle(&robot, Pose::new(x, y, theta), &obstacle)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1500, ..ProptestConfig::default() })]

    /// The paper's QP/LP route agrees with the closed form to 1e-7 on sd, and on z* to
    /// 1e-6 (1 + |sd|): Clarabel stops at a duality gap of 1e-12, relative to |z|², and
    /// for the strongly convex |z|² the gap bounds |Δz|² only, so z* off by 2.3e-7 at
    /// |z| = 3.4 is a solved QP (the saved case). Along the boundary an error moves |z|
    /// only to second order, which is why sd agrees closer; but within 1e-5 of contact
    /// the absolute gap of 1e-12 is all there is, and bounds sd's error by 1e-6 (a saved
    /// case had sd 8.4e-7 solved as 1.0e-6).
    #[test]
    fn clarabel_matches_exact(
        robot in convex_polygon(8), obstacle in convex_polygon(8), pose in pose_near(),
    ) {
        let exact = signed_distance(&robot, pose, &obstacle, &SdOptions::default()).unwrap();
        let options = SdOptions { method: SdMethod::Clarabel, ..SdOptions::default() };
        let qp = signed_distance(&robot, pose, &obstacle, &options).unwrap();
        let sd_tol = if exact.sd.abs() < 1e-5 { 1e-6 } else { 1e-7 };
        prop_assert!((exact.sd - qp.sd).abs() < sd_tol, "sd exact {} clarabel {}", exact.sd, qp.sd);
        let z_tol = 1e-6 * (1.0 + exact.sd.abs());
        prop_assert!((exact.z_star - qp.z_star).norm() < z_tol, "z* exact {} clarabel {}", exact.z_star, qp.z_star);
    }
}

/// A small pair (4 to 6 vertices each) against the oracle: sd, `z*` as the oracle CO's
/// point nearest the origin when outside and a point of its boundary when inside (to
/// [`ORACLE_TOL`] of the pair's size), and the pose gradient against finite differences
/// where `pose` is away from a kink (to [`FD_TOL`]).
fn check_small_pair(
    robot: &ConvexPolygon,
    pose: Pose,
    obstacle: &ConvexPolygon,
    gradient: bool,
) -> Result<(), TestCaseError> {
    check_against_oracle(robot, pose, obstacle)?;
    let got = sd(robot, pose, obstacle);
    let hull = oracle_co(robot, pose, obstacle);
    let tol = ORACLE_TOL * scale(robot, pose, obstacle);
    let want = if got.sd > 0.0 {
        nearest_on_boundary(&hull, &Vector2::zeros())
    } else {
        nearest_on_boundary(&hull, &got.z_star)
    };
    prop_assert!(
        (got.z_star - want).norm() <= tol,
        "z* {} oracle {} (sd {})",
        got.z_star,
        want,
        got.sd
    );
    if gradient {
        check_gradient(robot, pose, obstacle)?;
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1500, ..ProptestConfig::default() })]

    /// Small pairs, the fleet's robot–robot and robot–box pairs, at random poses: both
    /// signs of sd.
    #[test]
    fn small_pairs_match_oracle(
        robot in small_polygon(), obstacle in small_polygon(), pose in pose_near(),
    ) {
        check_small_pair(&robot, pose, &obstacle, true)?;
    }

    /// Small pairs moved to a chosen sd of either sign, 0.01 to 0.5 from contact.
    #[test]
    fn small_pairs_match_oracle_on_both_sides(
        robot in small_polygon(), obstacle in small_polygon(), pose in pose_near(),
        target in prop_oneof![-0.5..-0.01f64, 0.01..0.5f64],
    ) {
        let pose = near_contact(&robot, pose, &obstacle, target);
        check_small_pair(&robot, pose, &obstacle, true)?;
    }

    /// Small pairs within 1e-6 of contact, from either side (sd and z* only: there a
    /// vertex contact's sd curves too fast for finite differences).
    #[test]
    fn small_pairs_match_oracle_near_contact(
        robot in small_polygon(), obstacle in small_polygon(), pose in pose_near(),
        target in prop_oneof![Just(1e-6), Just(-1e-6), Just(0.0), -1e-3..1e-3f64],
    ) {
        let pose = near_contact(&robot, pose, &obstacle, target);
        check_small_pair(&robot, pose, &obstacle, false)?;
    }

    /// Rectangles of a fleet side by side at headings that line their edges up.
    #[test]
    fn rectangle_pairs_match_oracle_with_shared_edge_directions(
        robot in (0.1..3.0f64, 0.1..3.0f64), obstacle in (0.1..3.0f64, 0.1..3.0f64),
        x in -4.0..4.0f64, y in -4.0..4.0f64, theta in aligned_heading(),
    ) {
        let robot = ConvexPolygon::rectangle(robot.0, robot.1).unwrap();
        let obstacle = ConvexPolygon::rectangle(obstacle.0, obstacle.1).unwrap();
        check_small_pair(&robot, Pose::new(x, y, theta), &obstacle, false)?;
    }
}

fn square(side: f64) -> ConvexPolygon {
    ConvexPolygon::rectangle(side, side).unwrap()
}

fn sd(robot: &ConvexPolygon, pose: Pose, obstacle: &ConvexPolygon) -> polycbf_core::SignedDistance {
    signed_distance(robot, pose, obstacle, &SdOptions::default()).unwrap()
}

/// Touching edge to edge: sd is exactly 0 and the normal separates them. The edges are
/// parallel, a kink in theta: turning either way brings a corner 0.5 closer, and the
/// gradient reports one of the two one-sided derivatives (-0.5 or +0.5).
#[test]
fn touching_edges() {
    let s = sd(&square(1.0), Pose::new(1.5, 0.0, 0.0), &square(2.0));
    assert_eq!(s.sd, 0.0);
    assert!((s.normal - Vector2::new(1.0, 0.0)).norm() < 1e-15);
    assert!((s.grad.xy() - Vector2::new(1.0, 0.0)).norm() < 1e-12);
    assert!((s.grad.z.abs() - 0.5).abs() < 1e-12, "{}", s.grad.z);
}

/// Origin exactly on a CO vertex (corner to corner): sd 0, a facet of the vertex active.
#[test]
fn origin_on_a_co_vertex() {
    let s = sd(&square(1.0), Pose::new(1.5, 1.5, 0.0), &square(2.0));
    assert_eq!(s.sd, 0.0);
    assert!(matches!(s.active, ActiveSet::Facet(_)));
    assert!(s.grad.iter().all(|g| g.is_finite()));
}

/// Corner to corner just outside: the vertex case, normal along the diagonal.
#[test]
fn corner_to_corner_outside() {
    let s = sd(&square(1.0), Pose::new(2.5, 2.5, 0.0), &square(2.0));
    assert!((s.sd - 2f64.sqrt()).abs() < 1e-12);
    assert!(matches!(s.active, ActiveSet::Vertex(..)));
    let d = Vector2::new(1.0, 1.0).normalize();
    assert!((s.normal - d).norm() < 1e-12);
    assert!((s.grad.xy() - d).norm() < 1e-12);
}

/// Identical polygons on top of each other: depth of the CO = the robot's own width.
#[test]
fn identical_polygons() {
    let p = square(2.0);
    let s = sd(&p, Pose::new(0.0, 0.0, 0.0), &p);
    assert!((s.sd + 2.0).abs() < 1e-12);
    assert!(s.grad.iter().all(|g| g.is_finite()));
}

/// 1e6 away: still the exact distance, to 1e-9 relative.
#[test]
fn far_away() {
    let s = sd(&square(1.0), Pose::new(1e6, 0.0, 0.3), &square(2.0));
    let want = oracle_sd(&square(1.0), Pose::new(1e6, 0.0, 0.3), &square(2.0));
    assert!((s.sd - want).abs() < 1e-9 * 1e6);
    assert!((s.normal - Vector2::new(1.0, 0.0)).norm() < 1e-6);
}

/// 1e-4 shapes: distances scale, no tolerance is absolute.
#[test]
fn tiny_shapes() {
    let r = square(1e-4);
    let o = square(2e-4);
    let s = sd(&r, Pose::new(3e-4, 0.0, 0.0), &o);
    assert!((s.sd - 1.5e-4).abs() < 1e-16);
    let s = sd(&r, Pose::new(1e-4, 0.0, 0.0), &o);
    assert!((s.sd + 0.5e-4).abs() < 1e-16);
}

/// A 1000:1 sliver of a robot next to a 1000:1 wall.
#[test]
fn thin_shapes() {
    let sliver = ConvexPolygon::rectangle(1.0, 1e-3).unwrap();
    let wall = ConvexPolygon::rectangle(1e-3, 1.0).unwrap();
    for theta in [0.0, 0.1, std::f64::consts::FRAC_PI_2, 2.0] {
        let pose = Pose::new(0.6, 0.05, theta);
        let s = sd(&sliver, pose, &wall);
        let want = oracle_sd(&sliver, pose, &wall);
        assert!(
            (s.sd - want).abs() < 1e-12,
            "theta {theta}: {} vs {want}",
            s.sd
        );
    }
}

/// A NaN pose is an error, not a NaN answer.
#[test]
fn non_finite_pose_is_an_error() {
    let err = signed_distance(
        &square(1.0),
        Pose::new(f64::NAN, 0.0, 0.0),
        &square(1.0),
        &SdOptions::default(),
    );
    assert!(err.is_err());
}

/// The central-difference option reproduces the analytic facet derivatives.
#[test]
fn numerical_facet_derivatives_agree_with_analytic() {
    let robot = ConvexPolygon::new(&[[0.6, 0.0], [-0.4, 0.35], [-0.4, -0.35]]).unwrap();
    let obstacle = ConvexPolygon::regular(5, 1.0).unwrap();
    for pose in [Pose::new(2.0, 0.3, 0.7), Pose::new(0.5, 0.2, -1.1)] {
        let a = sd(&robot, pose, &obstacle);
        let options = SdOptions {
            jacobian: JacobianMethod::CentralDifference { step: 1e-6 },
            ..SdOptions::default()
        };
        let n = signed_distance(&robot, pose, &obstacle, &options).unwrap();
        // O(h^2) truncation plus 1e-16/h rounding: 1e-8 is comfortable.
        assert!((a.grad - n.grad).norm() < 1e-8, "{} vs {}", a.grad, n.grad);
    }
}
