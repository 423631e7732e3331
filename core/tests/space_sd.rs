//! The signed distance in space against the brute-force oracle (`space_oracle`), central
//! differences, Clarabel and parry3d-f64, and its answers on degenerate poses.
//!
//! Conventions compared: ours, `normal` is `−z*/|z*|` outside and the active facet's
//! normal inside, pointing from the obstacle towards the robot; the oracle's is the same
//! vector, with `z* = −sd · normal`. Every vertex list handed to the oracle or parry is in
//! the world frame, computed here from the pose.
//!
//! The normal is checked without trusting that it is unique: for any unit `n`, the gap
//! `gap(n) = min_R n·r − max_O n·o` of the bodies' shadows on `n` is at most `sd` (outside,
//! the separating axis theorem; inside, the penetration depth is the least overlap over
//! directions), with equality exactly for the normals the answer may give. So
//! `gap(normal) = sd` holds even where two CO facets tie; the vector itself is compared with
//! the oracle's only where `z*` is unique (outside, always; inside, away from ties).

#[allow(dead_code)]
mod space_oracle;

use std::cell::Cell;
use std::f64::consts::PI;

use nalgebra::{Point3, SMatrix, SVector, Unit, UnitQuaternion, Vector3, Vector6};
use polycbf_core::space::{
    signed_distance, signed_distance_posed, ConvexPolyhedron, Pose, SignedDistance,
};
use polycbf_core::{JacobianMethod, SdMethod, SdOptions};
use proptest::prelude::*;
use proptest::test_runner::{contextualize_config, RngSeed, TestRunner};
use space_oracle::{oracle_sd, OracleSd};

/// sd against the oracle and parry, as a fraction of the scene's size: both sides are
/// exact constructions on the same corners, a few dozen f64 operations each (the oracle's
/// author measured parry against it at 3e-15).
const SD_TOL: f64 = 1e-9;
/// Identities that hold to rounding of one or two operations on coordinates of the
/// scene's size (`obstacle − robot = z*`, `|z*| = |sd|`, `∂sd/∂p = normal`, `|normal| = 1`).
const ROUNDING_TOL: f64 = 1e-12;
/// Central-difference step in every tangent coordinate (metres, radians).
const STEP: f64 = 1e-6;
/// How far a forward and a backward difference may differ for their mean to be taken: at
/// a smooth point they differ by `step · sd''`, so at `STEP` this admits curvature up to
/// 100 per metre; beyond it [`central_differences`] cuts the step, or finds a kink.
const KINK: f64 = 1e-4;
/// The analytic gradient against central differences, whose error is
/// `h² |sd'''| / 6 + ε · size / h`: at `h = STEP` with `|sd''| <= 100` (`|sd'''|` of order
/// 1e4), and at `h` down to `STEP / 100` near contact (`|sd'''|` of order `1/sd²`), about
/// 1e-7 or less; 1e-5 leaves room without hiding a wrong term (those are of order one).
const GRAD_TOL: f64 = 1e-5;
/// `∂z*/∂q` and `∂n/∂q` against central differences of `z*` and `n`, relative to
/// `1 + |∂|`: `n = −z*/|z*|` has derivatives of order `1/|sd|` and a central difference's
/// error grows with them, so the bound is looser than [`GRAD_TOL`] and relative.
const JACOBIAN_TOL: f64 = 1e-4;
/// How many of the poses in a central-difference test may be kinks and skipped, turned
/// about random axes.
const MAX_SKIPPED_FRACTION: f64 = 0.1;
/// The same, every body turned about a coordinate axis: two boxes so turned keep a pair of
/// faces parallel, and two parallel faces facing each other across the gap make sd a kink
/// under the other two rotations (either way round brings a corner nearer), so about one
/// pose in five is one.
const MAX_SKIPPED_FRACTION_ABOUT_AXES: f64 = 0.3;

// ---------------------------------------------------------------------------------------
// Scenes
// ---------------------------------------------------------------------------------------

/// A robot (body frame) at a pose, and an obstacle (world frame).
#[derive(Debug, Clone)]
struct Scene {
    robot: ConvexPolyhedron,
    pose: Pose,
    obstacle: ConvexPolyhedron,
}

/// The corners of `shape` placed at `pose`, world frame.
fn world(shape: &ConvexPolyhedron, pose: &Pose) -> Vec<[f64; 3]> {
    (shape.vertices().iter())
        .map(|v| (pose.rotation * v.coords + pose.position).into())
        .collect()
}

fn corners(shape: &ConvexPolyhedron) -> Vec<[f64; 3]> {
    shape.vertices().iter().map(|v| v.coords.into()).collect()
}

/// `1 + ` the largest distance of a world corner from the origin: the scene's size, which
/// every tolerance on lengths multiplies.
fn size(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    let r = a.iter().chain(b).map(|v| Vector3::from(*v).norm());
    1.0 + r.fold(0.0, f64::max)
}

/// `min_R n·r − max_O n·o`: how far apart the bodies' shadows on `n` are (negative when
/// they overlap). `sd = max_n gap(n)`, attained at the answer's normal.
fn gap(n: &Vector3<f64>, robot: &[[f64; 3]], obstacle: &[[f64; 3]]) -> f64 {
    let dot = |v: &[f64; 3]| n.dot(&Vector3::from(*v));
    let low = robot.iter().map(dot).fold(f64::INFINITY, f64::min);
    let high = obstacle.iter().map(dot).fold(f64::NEG_INFINITY, f64::max);
    low - high
}

/// How far `x` is outside `shape` (world frame): its largest face violation.
fn outside_by(shape: &ConvexPolyhedron, x: &Point3<f64>) -> f64 {
    (shape.faces().iter())
        .map(|f| f.normal.dot(&x.coords) - f.offset)
        .fold(f64::NEG_INFINITY, f64::max)
}

impl Scene {
    fn robot_world(&self) -> Vec<[f64; 3]> {
        world(&self.robot, &self.pose)
    }

    fn obstacle_world(&self) -> Vec<[f64; 3]> {
        corners(&self.obstacle)
    }

    fn size(&self) -> f64 {
        size(&self.robot_world(), &self.obstacle_world())
    }

    fn oracle(&self) -> OracleSd {
        oracle_sd(&self.robot_world(), &self.obstacle_world())
    }

    fn sd_at(&self, pose: &Pose, options: &SdOptions) -> SignedDistance {
        signed_distance(&self.robot, pose, &self.obstacle, options)
            .unwrap_or_else(|e| panic!("{e} at {pose:?} for {self:?}"))
    }

    fn ours(&self) -> SignedDistance {
        self.sd_at(&self.pose, &SdOptions::default())
    }

    fn shifted(&self, t: Vector3<f64>) -> Self {
        let mut out = self.clone();
        out.pose.position += t;
        out
    }

    /// The robot moved so that the oracle's sd becomes `target`, as the oracle's own
    /// near-contact tests do: pushed out along the nearest facet's normal first if
    /// overlapping, then moved along the outside normal (exact for `target >= 0`, and for
    /// `target < 0` a move of `|target|` further along the same line).
    fn placed_at(&self, target: f64) -> Self {
        let o = self.oracle();
        let out = if o.sd <= 0.0 {
            self.shifted((0.5 - o.sd) * o.normal)
        } else {
            self.clone()
        };
        let o = out.oracle();
        out.shifted(-(o.sd - target) * o.normal)
    }
}

// ---------------------------------------------------------------------------------------
// Strategies
// ---------------------------------------------------------------------------------------

/// A box of half extents in [0.1, 1.5].
fn random_box() -> impl Strategy<Value = ConvexPolyhedron> {
    prop::array::uniform3(0.1..1.5f64)
        .prop_map(|h| ConvexPolyhedron::cuboid(h[0], h[1], h[2]).unwrap())
}

/// 4 to 20 points on a sphere of random radius in [0.3, 1.5] about a random centre near
/// the body origin: every point is a corner of their hull, as `ConvexPolyhedron::new`
/// requires (the rare set it refuses, nearly flat or with two points within its 1e-9
/// tolerance, is drawn again).
fn random_polytope() -> impl Strategy<Value = ConvexPolyhedron> {
    (
        (4usize..=20)
            .prop_flat_map(|n| prop::collection::vec(prop::array::uniform3(-1.0..1.0f64), n)),
        0.3..1.5f64,
        prop::array::uniform3(-0.3..0.3f64),
    )
        .prop_filter_map("a polyhedron of its corners", |(directions, r, centre)| {
            let centre = Vector3::from(centre);
            let points: Vec<[f64; 3]> = (directions.iter())
                .filter_map(|d| Unit::try_new(Vector3::from(*d), 0.1))
                .map(|u| (centre + u.into_inner() * r).into())
                .collect();
            ConvexPolyhedron::new(&points).ok()
        })
}

fn random_shape() -> impl Strategy<Value = ConvexPolyhedron> {
    prop_oneof![random_box(), random_polytope()]
}

/// Which rotations the poses of a scene take.
#[derive(Debug, Clone, Copy)]
enum Turns {
    /// About a random unit axis by a random angle: no two faces are parallel (but on a set
    /// of measure zero).
    RandomAxis,
    /// About the x, y or z axis: a robot and an obstacle turned about the same axis have
    /// parallel faces, and edges parallel to faces.
    CoordinateAxes,
    /// Either, about a random axis two cases in three.
    Both,
}

impl Turns {
    /// How many poses of a central-difference test so turned may be kinks.
    fn max_skipped(self) -> f64 {
        match self {
            Turns::RandomAxis => MAX_SKIPPED_FRACTION,
            Turns::CoordinateAxes | Turns::Both => MAX_SKIPPED_FRACTION_ABOUT_AXES,
        }
    }
}

fn rotation(turns: Turns) -> BoxedStrategy<UnitQuaternion<f64>> {
    let random_axis = (prop::array::uniform3(-1.0..1.0f64), -PI..PI).prop_filter_map(
        "a unit axis",
        |(axis, angle)| {
            Unit::try_new(Vector3::from(axis), 0.1)
                .map(|axis| UnitQuaternion::from_axis_angle(&axis, angle))
        },
    );
    let coordinate_axis = (0usize..3, -PI..PI)
        .prop_map(|(i, angle)| UnitQuaternion::from_axis_angle(&Vector3::ith_axis(i), angle));
    match turns {
        Turns::RandomAxis => random_axis.boxed(),
        Turns::CoordinateAxes => coordinate_axis.boxed(),
        Turns::Both => prop_oneof![2 => random_axis, 1 => coordinate_axis].boxed(),
    }
}

fn pose(spread: f64, turns: Turns) -> impl Strategy<Value = Pose> {
    (prop::array::uniform3(-spread..spread), rotation(turns)).prop_map(|(p, rotation)| Pose {
        position: Vector3::from(p),
        rotation,
    })
}

/// A robot within 2 of the obstacle's neighbourhood, the obstacle placed near the origin:
/// about a third of the scenes overlap.
fn scene_turned(
    robot: impl Strategy<Value = ConvexPolyhedron>,
    obstacle: impl Strategy<Value = ConvexPolyhedron>,
    turns: Turns,
) -> impl Strategy<Value = Scene> {
    (robot, pose(2.0, turns), obstacle, pose(0.5, turns)).prop_map(|(robot, pose, obstacle, at)| {
        Scene {
            robot,
            pose,
            obstacle: obstacle.transformed(&at),
        }
    })
}

/// [`scene_turned`] with rotations of both kinds.
fn scene(
    robot: impl Strategy<Value = ConvexPolyhedron>,
    obstacle: impl Strategy<Value = ConvexPolyhedron>,
) -> impl Strategy<Value = Scene> {
    scene_turned(robot, obstacle, Turns::Both)
}

/// The robot moved to an oracle sd in (−1e-3, 1e-3).
fn near_contact_turned(
    robot: impl Strategy<Value = ConvexPolyhedron>,
    obstacle: impl Strategy<Value = ConvexPolyhedron>,
    turns: Turns,
) -> impl Strategy<Value = Scene> {
    (scene_turned(robot, obstacle, turns), -1e-3..1e-3f64)
        .prop_map(|(s, target)| s.placed_at(target))
}

fn near_contact(
    robot: impl Strategy<Value = ConvexPolyhedron>,
    obstacle: impl Strategy<Value = ConvexPolyhedron>,
) -> impl Strategy<Value = Scene> {
    near_contact_turned(robot, obstacle, Turns::Both)
}

/// A runner of `cases` cases, configured as `proptest!` would (failures persisted beside
/// this file), for the tests that count what they skip across cases.
/// The seed of every case stream here: the same cases on every run, so that a failure is
/// one every run sees (`PROPTEST_RNG_SEED` overrides it).
const SEED: u64 = 0x005e_ed3d;

/// `cases` cases from [`SEED`].
fn fixed(cases: u32) -> ProptestConfig {
    ProptestConfig {
        rng_seed: RngSeed::Fixed(SEED),
        ..ProptestConfig::with_cases(cases)
    }
}

fn runner(cases: u32, name: &'static str) -> TestRunner {
    let mut config = contextualize_config(fixed(cases));
    config.source_file = Some(file!());
    config.test_name = Some(name);
    TestRunner::new(config)
}

/// Runs `test` on `cases` cases of `strategy`; `test` answers whether it skipped the case
/// as a kink, and at most the fraction [`Turns::max_skipped`] says may be.
fn run_counting_skips<S: Strategy>(
    name: &'static str,
    turns: Turns,
    cases: u32,
    strategy: S,
    test: impl Fn(S::Value) -> Result<bool, TestCaseError>,
) {
    let (ran, skipped) = (Cell::new(0u32), Cell::new(0u32));
    let outcome = runner(cases, name).run(&strategy, |value| {
        let skip = test(value)?;
        ran.set(ran.get() + 1);
        skipped.set(skipped.get() + u32::from(skip));
        Ok(())
    });
    if let Err(e) = outcome {
        panic!("{name}: {e}");
    }
    let (ran, skipped) = (ran.get(), skipped.get());
    eprintln!("{name}: {skipped} of {ran} poses skipped as kinks");
    assert!(
        f64::from(skipped) <= turns.max_skipped() * f64::from(ran),
        "{name}: {skipped} of {ran} poses skipped as kinks"
    );
}

// ---------------------------------------------------------------------------------------
// Checks
// ---------------------------------------------------------------------------------------

/// Every invariant of one answer, and its agreement with the oracle.
fn check_against_oracle(scene: &Scene) -> Result<(), TestCaseError> {
    let (robot, obstacle) = (scene.robot_world(), scene.obstacle_world());
    let size = size(&robot, &obstacle);
    let got = scene.ours();
    let want = oracle_sd(&robot, &obstacle);
    check_answer(scene, &got, &robot, &obstacle, ROUNDING_TOL)?;
    check_normal_attains_sd(&got, &robot, &obstacle)?;
    // sd: SD_TOL of the scene's size, both signs.
    prop_assert!(
        (got.sd - want.sd).abs() <= SD_TOL * size,
        "sd {} oracle {} for {scene:?}",
        got.sd,
        want.sd
    );
    // The oracle's normal is an answer too (its own invariant, checked here on the same
    // corners): gap(n) = sd to SD_TOL of the size.
    prop_assert!((gap(&want.normal, &robot, &obstacle) - want.sd).abs() <= SD_TOL * size);
    // z* and the normal are unique outside (the projection on a convex set), and there
    // compared directly; below 1e-7 of the size `−z*/|z*|` is ill-conditioned and the gap
    // check above stands for it. Inside they are unique unless two CO facets tie for the
    // least depth: where the vectors differ, both must be answers (gap(n) = sd, checked),
    // which is such a tie.
    let distinct = got.normal.dot(&want.normal) <= 1.0 - 1e-9;
    if want.sd > 1e-7 * size {
        prop_assert!(
            !distinct,
            "normal {} oracle {} for {scene:?}",
            got.normal,
            want.normal
        );
    }
    if want.sd >= 0.0 || !distinct {
        // z* to SD_TOL of the size, like sd.
        prop_assert!(
            (got.z_star - want.z_star).norm() <= SD_TOL * size,
            "z* {} oracle {} for {scene:?}",
            got.z_star,
            want.z_star
        );
    }
    Ok(())
}

/// The oracle-free invariants of an answer for the robot's and the obstacle's world
/// corners; `dp_tol` bounds `|∂sd/∂p − normal|` (ROUNDING_TOL for analytic derivatives).
fn check_answer(
    scene: &Scene,
    got: &SignedDistance,
    robot: &[[f64; 3]],
    obstacle: &[[f64; 3]],
    dp_tol: f64,
) -> Result<(), TestCaseError> {
    let size = size(robot, obstacle);
    let finite = (got.z_star.iter().chain(&got.normal).chain(&got.grad))
        .chain(&got.dz_dq)
        .chain(&got.normal_dq)
        .chain(got.witness_robot.coords.iter())
        .chain(got.witness_obstacle.coords.iter())
        .all(|x| x.is_finite());
    prop_assert!(got.sd.is_finite() && finite, "{got:?} for {scene:?}");
    // Identities to rounding (ROUNDING_TOL of the size).
    prop_assert!(
        (got.witness_obstacle - got.witness_robot - got.z_star).norm() <= ROUNDING_TOL * size,
        "witnesses {got:?}"
    );
    prop_assert!(
        (got.z_star.norm() - got.sd.abs()).abs() <= ROUNDING_TOL * size,
        "{got:?}"
    );
    prop_assert!((got.normal.norm() - 1.0).abs() <= ROUNDING_TOL, "{got:?}");
    let dp = got.grad.fixed_rows::<3>(0).into_owned();
    prop_assert!(
        (dp - got.normal).norm() <= dp_tol,
        "∂sd/∂p {dp} normal {}",
        got.normal
    );
    prop_assert!((dp.norm() - 1.0).abs() <= dp_tol, "|∂sd/∂p| {}", dp.norm());
    Ok(())
}

/// The normal is an answer: `gap(normal) = sd` to SD_TOL of the size (see the module's
/// documentation).
fn check_normal_attains_sd(
    got: &SignedDistance,
    robot: &[[f64; 3]],
    obstacle: &[[f64; 3]],
) -> Result<(), TestCaseError> {
    let g = gap(&got.normal, robot, obstacle);
    let size = size(robot, obstacle);
    prop_assert!((g - got.sd).abs() <= SD_TOL * size, "gap {g} sd {}", got.sd);
    Ok(())
}

/// Central differences of `f` (a quantity at the pose moved by the tangent vector given)
/// in the six coordinates `(δp, ω)`, with step [`STEP`]; `None` at a kink.
///
/// Where a forward and a backward difference differ by more than `kink(central)`, the
/// step is cut tenfold, twice at most: at a smooth point they differ by `step · f''`, so
/// the difference falls tenfold with the step, and the central difference at the finer
/// step is taken (near contact with the closest points on a CO edge or corner, `f''` is
/// of order `1/sd`); at a kink (an active set that changes, or ties, at this pose) they
/// differ by the jump in slope whatever the step, and the pose is a kink.
fn central_differences<const N: usize>(
    f: impl Fn(&Vector6<f64>) -> SVector<f64, N>,
    kink: impl Fn(f64) -> f64,
) -> Option<SMatrix<f64, N, 6>> {
    let f0 = f(&Vector6::zeros());
    let at = |c: usize, step: f64| {
        let mut d = Vector6::zeros();
        d[c] = step;
        let (plus, minus) = (f(&d), f(&-d));
        let central = (plus - minus) / (2.0 * step);
        let disagreement = (plus - f0 * 2.0 + minus).abs() / step;
        (central, disagreement)
    };
    let curved = |central: &SVector<f64, N>, disagreement: &SVector<f64, N>| {
        (0..N).any(|i| disagreement[i] > kink(central[i]))
    };
    let mut out = SMatrix::<f64, N, 6>::zeros();
    for c in 0..6 {
        let mut step = STEP;
        let (mut central, mut disagreement) = at(c, step);
        while curved(&central, &disagreement) {
            // Down to STEP / 100, where rounding, ε · size / step, nears 1e-7.
            if step < STEP / 50.0 {
                return None;
            }
            let (fine, fine_disagreement) = at(c, step / 10.0);
            let falls = (0..N).all(|i| {
                disagreement[i] <= kink(central[i]) || fine_disagreement[i] <= disagreement[i] / 5.0
            });
            if !falls {
                return None;
            }
            (central, disagreement, step) = (fine, fine_disagreement, step / 10.0);
        }
        out.set_column(c, &central);
    }
    Some(out)
}

/// `grad` against central differences of sd in the robot's pose; `Ok(true)` at a kink.
fn check_gradient(scene: &Scene) -> Result<bool, TestCaseError> {
    let options = SdOptions::default();
    let got = scene.ours();
    let sd = |d: &Vector6<f64>| {
        SVector::<f64, 1>::new(scene.sd_at(&scene.pose.perturbed(d), &options).sd)
    };
    let Some(fd) = central_differences(sd, |_| KINK) else {
        return Ok(true);
    };
    let mut kink = false;
    for c in 0..6 {
        if (got.grad[c] - fd[c]).abs() <= GRAD_TOL {
            continue;
        }
        // A kink smaller than KINK: the one-sided differences at the finest step disagree
        // by more than the tolerance, and sd's derivative there is either one; the
        // analytic one must be one of them.
        let h = STEP / 100.0;
        let mut d = Vector6::zeros();
        d[c] = h;
        let f0 = sd(&Vector6::zeros())[0];
        let forward = (sd(&d)[0] - f0) / h;
        let backward = (f0 - sd(&-d)[0]) / h;
        let one_sided = (got.grad[c] - forward)
            .abs()
            .min((got.grad[c] - backward).abs());
        prop_assert!(
            (forward - backward).abs() > 2.0 * GRAD_TOL && one_sided <= GRAD_TOL,
            "∂sd/∂q[{c}] {} central difference {}, one-sided {forward} and {backward} (sd {}) \
             for {scene:?}",
            got.grad[c],
            fd[c],
            got.sd
        );
        kink = true;
    }
    Ok(kink)
}

// ---------------------------------------------------------------------------------------
// sd, z*, normal and witnesses against the oracle
// ---------------------------------------------------------------------------------------

proptest! {
    #![proptest_config(fixed(128))]

    /// Boxes at random poses, both signs: sd (1e-9 of the size), z*, normal, witnesses,
    /// `∂sd/∂p = normal`.
    #[test]
    fn boxes_match_the_oracle(s in scene(random_box(), random_box())) {
        check_against_oracle(&s)?;
    }

    /// Boxes within 1e-3 of contact, both signs.
    #[test]
    fn boxes_near_contact_match_the_oracle(s in near_contact(random_box(), random_box())) {
        prop_assert!(s.oracle().sd.abs() < 1.1e-3);
        check_against_oracle(&s)?;
    }
}

proptest! {
    #![proptest_config(fixed(96))]

    /// Polytopes of 4–20 corners against polytopes and boxes at random poses, both signs.
    #[test]
    fn polytopes_match_the_oracle(s in scene(random_polytope(), random_shape())) {
        check_against_oracle(&s)?;
    }

    /// Polytopes within 1e-3 of contact, both signs.
    #[test]
    fn polytopes_near_contact_match_the_oracle(
        s in near_contact(random_polytope(), random_shape()),
    ) {
        prop_assert!(s.oracle().sd.abs() < 1.1e-3);
        check_against_oracle(&s)?;
    }
}

// ---------------------------------------------------------------------------------------
// Derivatives against central differences
// ---------------------------------------------------------------------------------------

fn gradient_cases(name: &'static str, turns: Turns) {
    run_counting_skips(
        name,
        turns,
        128,
        prop_oneof![
            scene_turned(random_shape(), random_shape(), turns),
            near_contact_turned(random_shape(), random_shape(), turns),
        ],
        |s| check_gradient(&s),
    );
}

/// `∂sd/∂q` against central differences through `Pose::perturbed`, boxes and polytopes
/// turned about random axes, at random poses and (half) within 1e-3 of contact, both signs
/// (GRAD_TOL 1e-5, kinks skipped and counted).
#[test]
fn the_gradient_matches_central_differences() {
    gradient_cases(
        "the_gradient_matches_central_differences",
        Turns::RandomAxis,
    );
}

/// The same, every body turned about the x, y or z axis: parallel faces.
#[test]
fn the_gradient_matches_central_differences_about_coordinate_axes() {
    gradient_cases(
        "the_gradient_matches_central_differences_about_coordinate_axes",
        Turns::CoordinateAxes,
    );
}

/// A cube (half side 0.5) at (0, −2, 2) turned 0.3 rad about z, beside and above the cube
/// of half side 1 at the origin: its bottom face is parallel to the obstacle's top, the
/// closest points are its corner 6 and the obstacle's top edge along x, and sd is smooth
/// there (the oracle's one-sided differences agree to 1e-7). The answer takes the top
/// face's facet with the robot's corner 0 (tied with 6 along −z), so `∂sd/∂ωx` is
/// −0.800329 for 0.200768 and `∂sd/∂ωy` +0.264035 for −0.264035, and `witness_robot` is
/// corner 0, the corner furthest from the obstacle.
#[test]
fn the_gradient_of_a_yawed_cube_above_and_beside_a_cube() {
    let s = Scene {
        robot: cube(0.5),
        pose: Pose::from_yaw([0.0, -2.0, 2.0], 0.3),
        obstacle: cube(1.0),
    };
    check_gradient(&s).unwrap();
    check_witnesses_in_bodies(&s).unwrap();
}

/// A tall box 2.4e-5 deep in a box turned about x, their x faces parallel and overlapping
/// by a sliver: a kink in the yaw of 5.5e-5 (one-sided differences 0.099944 and 0.100000),
/// below KINK; the analytic derivative is the forward one, 0.099945.
#[test]
fn a_near_contact_box_pair_about_coordinate_axes() {
    let h = 1.3365118479657077;
    let s = Scene {
        robot: ConvexPolyhedron::cuboid(0.1, 0.1, h).unwrap(),
        pose: Pose::normalized(
            [0.19994450970486632, -1.3223699546887948, 1.0379667342417729],
            [1.0, 0.0, 0.0, 0.0],
        ),
        obstacle: ConvexPolyhedron::new(&[
            [-0.1, 1.2223935732520146, 0.11784977686894549],
            [-0.1, -1.1870538245507518, -0.31470277319293216],
            [-0.1, 1.1870538245507518, 0.31470277319293216],
            [-0.1, -1.2223935732520146, -0.11784977686894549],
            [0.1, 1.2223935732520146, 0.11784977686894549],
            [0.1, -1.1870538245507518, -0.31470277319293216],
            [0.1, 1.1870538245507518, 0.31470277319293216],
            [0.1, -1.2223935732520146, -0.11784977686894549],
        ])
        .unwrap(),
    };
    check_gradient(&s).unwrap();
}

/// `∂z*/∂q` and `∂n/∂q` against central differences of `z*` and `n` at random poses
/// turned about random axes, both signs (JACOBIAN_TOL 1e-4 relative to `1 + |∂|`; a kink
/// where the one-sided differences differ by more than KINK relative to the same).
#[test]
fn the_critical_point_and_normal_jacobians_match_central_differences() {
    run_counting_skips(
        "the_critical_point_and_normal_jacobians_match_central_differences",
        Turns::RandomAxis,
        128,
        scene_turned(random_shape(), random_shape(), Turns::RandomAxis),
        |s| {
            let options = SdOptions::default();
            let got = s.ours();
            let at = |d: &Vector6<f64>| s.sd_at(&s.pose.perturbed(d), &options);
            let relative = |x: f64| KINK * (1.0 + x.abs());
            let Some(dz) = central_differences(|d| at(d).z_star, relative) else {
                return Ok(true);
            };
            let Some(dn) = central_differences(|d| at(d).normal, relative) else {
                return Ok(true);
            };
            for (name, analytic, fd) in [("∂z*/∂q", got.dz_dq, dz), ("∂n/∂q", got.normal_dq, dn)]
            {
                let tol = JACOBIAN_TOL * (1.0 + analytic.amax());
                prop_assert!(
                    (analytic - fd).amax() <= tol,
                    "{name} {analytic} central differences {fd} (sd {}) for {s:?}",
                    got.sd
                );
            }
            Ok(false)
        },
    );
}

// ---------------------------------------------------------------------------------------
// Other methods
// ---------------------------------------------------------------------------------------

proptest! {
    #![proptest_config(fixed(32))]

    /// Clarabel's QP (10) / LP (12) against the exact projection: sd to 1e-6 (the solver's
    /// tolerances are about 1e-8 relative), the gradient to 1e-4 (it is computed from the
    /// active set read off the duals, the same formulas once the set agrees).
    #[test]
    fn clarabel_agrees_with_exact(s in scene(random_shape(), random_shape())) {
        let exact = s.ours();
        let options = SdOptions { method: SdMethod::Clarabel, ..SdOptions::default() };
        let clarabel = s.sd_at(&s.pose, &options);
        prop_assert!((clarabel.sd - exact.sd).abs() <= 1e-6, "{} vs {}", clarabel.sd, exact.sd);
        prop_assert!(
            (clarabel.grad - exact.grad).amax() <= 1e-4,
            "{} vs {} (sd {})", clarabel.grad, exact.grad, exact.sd
        );
    }
}

proptest! {
    #![proptest_config(fixed(64))]

    /// Central differences of the active facets' planes (step 1e-6) against their analytic
    /// derivatives: the planes are smooth in the pose, so the difference is the central
    /// difference's error, about 1e-10 of the size, amplified by the active normals'
    /// conditioning and, in `∂n/∂q`, by `1/|sd|`; 1e-5 relative to `1 + |∂|`.
    #[test]
    fn central_difference_facets_agree_with_analytic(s in scene(random_shape(), random_shape())) {
        let analytic = s.ours();
        let options = SdOptions {
            jacobian: JacobianMethod::CentralDifference { step: 1e-6 },
            ..SdOptions::default()
        };
        let numeric = s.sd_at(&s.pose, &options);
        prop_assert_eq!(numeric.sd, analytic.sd);
        let close = |a: &[f64], b: &[f64]| {
            let scale = 1.0 + a.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-5 * scale)
        };
        prop_assert!(close(analytic.grad.as_slice(), numeric.grad.as_slice()), "{} vs {}", analytic.grad, numeric.grad);
        prop_assert!(close(analytic.dz_dq.as_slice(), numeric.dz_dq.as_slice()), "{} vs {}", analytic.dz_dq, numeric.dz_dq);
        prop_assert!(
            close(analytic.normal_dq.as_slice(), numeric.normal_dq.as_slice()),
            "{} vs {} (sd {})", analytic.normal_dq, numeric.normal_dq, analytic.sd
        );
    }
}

// ---------------------------------------------------------------------------------------
// Robot against robot
// ---------------------------------------------------------------------------------------

/// Two robots, each at its pose.
#[derive(Debug, Clone)]
struct Pair {
    robot: ConvexPolyhedron,
    pose: Pose,
    other: ConvexPolyhedron,
    other_pose: Pose,
}

fn pair(turns: Turns) -> impl Strategy<Value = Pair> {
    (
        random_shape(),
        pose(2.0, turns),
        random_shape(),
        pose(0.5, turns),
        any::<bool>(),
        -1e-3..1e-3f64,
    )
        .prop_map(|(robot, pose, other, other_pose, near, target)| {
            let pair = Pair {
                robot,
                pose,
                other,
                other_pose,
            };
            if !near {
                return pair;
            }
            // Half the pairs within 1e-3 of contact: the first robot moved as a scene's.
            let placed = Scene {
                robot: pair.robot.clone(),
                pose: pair.pose,
                obstacle: pair.other.transformed(&pair.other_pose),
            }
            .placed_at(target);
            Pair {
                pose: placed.pose,
                ..pair
            }
        })
}

/// `signed_distance_posed`: sd equals the oracle's on both world corner sets (1e-9 of the
/// size) and the call the other way round (the same), `grad_other` equals central
/// differences of sd in the other's pose (GRAD_TOL 1e-5, kinks skipped), and `grad` the
/// swapped call's `grad_other` (1e-12: the same computation). Random poses turned about
/// random axes and, half of them, within 1e-3 of contact.
#[test]
fn posed_pairs_match_the_oracle_and_central_differences() {
    posed_cases(
        "posed_pairs_match_the_oracle_and_central_differences",
        Turns::RandomAxis,
    );
}

/// The same, every body turned about the x, y or z axis: parallel faces.
#[test]
fn posed_pairs_about_coordinate_axes_match_the_oracle_and_central_differences() {
    posed_cases(
        "posed_pairs_about_coordinate_axes_match_the_oracle_and_central_differences",
        Turns::CoordinateAxes,
    );
}

fn posed_cases(name: &'static str, turns: Turns) {
    run_counting_skips(name, turns, 96, pair(turns), |p| {
        let options = SdOptions::default();
        let posed = |pose: &Pose, other_pose: &Pose| {
            signed_distance_posed(&p.robot, pose, &p.other, other_pose, &options).unwrap()
        };
        let got = posed(&p.pose, &p.other_pose);
        let (a, b) = (world(&p.robot, &p.pose), world(&p.other, &p.other_pose));
        let size = size(&a, &b);
        let want = oracle_sd(&a, &b);
        prop_assert!(
            (got.sd - want.sd).abs() <= SD_TOL * size,
            "sd {} oracle {} for {p:?}",
            got.sd,
            want.sd
        );
        let swapped =
            signed_distance_posed(&p.other, &p.other_pose, &p.robot, &p.pose, &options).unwrap();
        prop_assert!(
            (swapped.sd - got.sd).abs() <= SD_TOL * size,
            "{} vs {}",
            swapped.sd,
            got.sd
        );
        prop_assert!((swapped.grad - got.grad_other).amax() <= ROUNDING_TOL * size);
        let sd = |d: &Vector6<f64>| {
            SVector::<f64, 1>::new(posed(&p.pose, &p.other_pose.perturbed(d)).sd)
        };
        let Some(fd) = central_differences(sd, |_| KINK) else {
            return Ok(true);
        };
        for c in 0..6 {
            prop_assert!(
                (got.grad_other[c] - fd[c]).abs() <= GRAD_TOL,
                "∂sd/∂q'[{c}] {} central difference {} (sd {}) for {p:?}",
                got.grad_other[c],
                fd[c],
                got.sd
            );
        }
        Ok(false)
    });
}

// ---------------------------------------------------------------------------------------
// parry3d-f64
// ---------------------------------------------------------------------------------------

/// parry's signed distance between the hulls of two world corner sets: GJK's `distance`
/// when apart, else EPA's `contact(.., 0.0).dist`. (parry's `distance` between two
/// `Cuboid`s is wrong on some rotated poses in 0.31.1, so boxes go through their hulls.)
fn parry_sd(robot: &[[f64; 3]], obstacle: &[[f64; 3]]) -> f64 {
    use parry3d_f64::math::{Pose as ParryPose, Vector};
    use parry3d_f64::query;
    use parry3d_f64::shape::ConvexPolyhedron as Hull;
    let hull = |corners: &[[f64; 3]]| {
        let points: Vec<Vector> = corners
            .iter()
            .map(|c| Vector::new(c[0], c[1], c[2]))
            .collect();
        Hull::from_convex_hull(&points).expect("a full-dimensional hull")
    };
    let (a, b) = (hull(robot), hull(obstacle));
    let identity = ParryPose::IDENTITY;
    let d = query::distance(&identity, &a, &identity, &b)
        .unwrap()
        .distance;
    if d > 0.0 {
        return d;
    }
    query::contact(&identity, &a, &identity, &b, 0.0)
        .unwrap()
        .expect("overlapping shapes have a contact")
        .dist
}

proptest! {
    #![proptest_config(fixed(64))]

    /// Our sd against parry's, boxes and polytopes at random poses, both signs: 1e-9 of
    /// the size either way (GJK and EPA end on the exact closest features of polytopes).
    #[test]
    fn parry_agrees(s in scene(random_shape(), random_shape())) {
        let (robot, obstacle) = (s.robot_world(), s.obstacle_world());
        let size = size(&robot, &obstacle);
        let got = s.ours();
        let want = parry_sd(&robot, &obstacle);
        prop_assert!((got.sd - want).abs() <= SD_TOL * size, "sd {} parry {want} for {s:?}", got.sd);
    }
}

// ---------------------------------------------------------------------------------------
// Degenerate poses
// ---------------------------------------------------------------------------------------

fn cube(h: f64) -> ConvexPolyhedron {
    ConvexPolyhedron::cuboid(h, h, h).unwrap()
}

fn at(position: [f64; 3]) -> Pose {
    Pose::from_yaw(position, 0.0)
}

/// The configurations where features are parallel, coincide or touch: a name, the scene,
/// and its sd when exact (`None` where only rounding fixes it).
fn degenerate_scenes() -> Vec<(&'static str, Scene, Option<f64>)> {
    let unit = cube(1.0);
    let scene = |robot: ConvexPolyhedron, pose: Pose, obstacle: &ConvexPolyhedron| Scene {
        robot,
        pose,
        obstacle: obstacle.clone(),
    };
    // The robot cube's corner (1, 1, 1)/√3 turned to point along −x, towards the face x = 1.
    let corner_first = UnitQuaternion::rotation_between(
        &Vector3::new(1.0, 1.0, 1.0),
        &Vector3::new(-1.0, 0.0, 0.0),
    )
    .unwrap();
    let corner_at = |x: f64| Pose {
        position: Vector3::new(x, 0.1, -0.05),
        rotation: corner_first,
    };
    let reach = 0.5 * 3f64.sqrt();
    let turned = Pose::normalized([0.3, -0.2, 0.1], [0.9, 0.2, -0.3, 0.25]);
    let flat = ConvexPolyhedron::cuboid(0.5, 0.3, 0.2).unwrap();
    vec![
        (
            "face to face, apart",
            scene(cube(0.5), at([2.0, 0.1, 0.2]), &unit),
            Some(0.5),
        ),
        (
            "face to face, touching",
            scene(cube(0.5), at([1.5, 0.3, 0.2]), &unit),
            Some(0.0),
        ),
        (
            "face to face, overlapping",
            scene(cube(0.5), at([1.2, 0.1, 0.2]), &unit),
            Some(-0.3),
        ),
        (
            "face to face, flush",
            scene(cube(0.5), at([2.0, 0.5, 0.5]), &unit),
            Some(0.5),
        ),
        (
            "edge to edge, parallel, apart",
            scene(cube(0.5), at([1.625, 1.625, 0.3]), &unit),
            Some(0.125 * 2f64.sqrt()),
        ),
        (
            "edge to edge, parallel, touching",
            scene(cube(0.5), at([1.5, 1.5, 0.3]), &unit),
            Some(0.0),
        ),
        (
            "corner on a face",
            scene(cube(0.5), corner_at(1.0 + reach), &unit),
            None,
        ),
        (
            "corner near a face",
            scene(cube(0.5), corner_at(1.2 + reach), &unit),
            None,
        ),
        (
            "corner on a corner",
            scene(cube(0.5), at([1.5, 1.5, 1.5]), &unit),
            Some(0.0),
        ),
        (
            "centred inside",
            scene(
                ConvexPolyhedron::cuboid(0.3, 0.2, 0.1).unwrap(),
                at([0.0; 3]),
                &unit,
            ),
            Some(-1.1),
        ),
        (
            "cube centred in a cube",
            scene(cube(0.5), at([0.0; 3]), &unit),
            Some(-1.5),
        ),
        (
            "identical cubes, same pose",
            scene(cube(0.5), at([0.0; 3]), &cube(0.5)),
            Some(-1.0),
        ),
        (
            "identical boxes, same turned pose",
            scene(flat.clone(), turned, &flat.transformed(&turned)),
            None,
        ),
    ]
}

/// Every degenerate scene and its tiny rotations (1e-15 to 1e-6 rad about x, y and z,
/// both ways) answers, finite, for every Jacobian method, with the invariants of
/// `check_answer`; unturned, an exact sd to 1e-12; unturned and turned by up to 1e-9 rad,
/// the oracle's sd (1e-9 of the size) and `gap(normal) = sd`.
#[test]
fn degenerate_poses_answer() {
    let failures = degenerate_failures(&[0.0, 1e-15, 1e-12, 1e-9], &[1e-6]);
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// The same scenes turned by 1e-6 rad against the oracle. A robot face within
/// `√(2 · 1e-12)` ≈ 1.414e-6 rad of parallel to an obstacle face is taken for the same
/// plane (`SAME_PLANE_EPS` in configuration_obstacle.rs compares normals, not offsets) and
/// its facet dropped, so the CO is too large and sd too small by about the angle times
/// the face's half width: the cube of half side 0.5 touching the unit cube's edge along z
/// from (1.5, 1.5, 0.3), turned by 1e-6 rad about z, is 5.0e-7 apart (the oracle, parry),
/// and sd is −5.0e-7; at 1.42e-6 rad it is right.
#[test]
fn degenerate_poses_turned_by_1e_6_match_the_oracle() {
    let failures = degenerate_failures(&[1e-6], &[]);
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// What fails on the degenerate scenes turned by each of `checked` (0 for unturned) with
/// every check, and by each of `answering` with the oracle-free ones only.
fn degenerate_failures(checked: &[f64], answering: &[f64]) -> Vec<String> {
    // With central differences of the facets' planes, `∂sd/∂p` carries their rounding,
    // ε · size / step, about 1e-9: 1e-8.
    let methods = [
        (SdOptions::default(), ROUNDING_TOL),
        (
            SdOptions {
                jacobian: JacobianMethod::CentralDifference { step: 1e-6 },
                ..SdOptions::default()
            },
            1e-8,
        ),
    ];
    let mut failures = Vec::new();
    for (name, base, exact) in degenerate_scenes() {
        let mut variants = Vec::new();
        for (&angle, against_oracle) in
            (checked.iter().map(|a| (a, true))).chain(answering.iter().map(|a| (a, false)))
        {
            if angle == 0.0 {
                variants.push((base.clone(), exact, against_oracle));
                continue;
            }
            for axis in 0..3 {
                for sign in [1.0, -1.0] {
                    let mut omega = Vector6::zeros();
                    omega[3 + axis] = sign * angle;
                    let turned = Scene {
                        pose: base.pose.perturbed(&omega),
                        ..base.clone()
                    };
                    variants.push((turned, None, against_oracle));
                }
            }
        }
        for (s, exact, against_oracle) in variants {
            let (robot, obstacle) = (s.robot_world(), s.obstacle_world());
            let size = s.size();
            let want = s.oracle();
            let turn = s.pose.rotation * base.pose.rotation.inverse();
            let case = format!("{name}, turned by {:?}", turn.scaled_axis().as_slice());
            for (options, dp_tol) in &methods {
                let got = match signed_distance(&s.robot, &s.pose, &s.obstacle, options) {
                    Ok(got) => got,
                    Err(e) => {
                        failures.push(format!("{case} ({options:?}): {e}"));
                        continue;
                    }
                };
                if let Err(e) = check_answer(&s, &got, &robot, &obstacle, *dp_tol) {
                    let e = e.to_string();
                    failures.push(format!(
                        "{case} ({options:?}): {}",
                        &e[..e.find(" for ").unwrap_or(e.len())]
                    ));
                }
                if !against_oracle {
                    continue;
                }
                if let Err(e) = check_normal_attains_sd(&got, &robot, &obstacle) {
                    failures.push(format!("{case} ({options:?}): {e}"));
                }
                if (got.sd - want.sd).abs() > SD_TOL * size {
                    failures.push(format!("{case}: sd {:e} oracle {:e}", got.sd, want.sd));
                }
                if let Some(sd) = exact {
                    if (got.sd - sd).abs() > ROUNDING_TOL {
                        failures.push(format!("{case}: sd {} not {sd}", got.sd));
                    }
                }
            }
        }
    }
    failures
}

// ---------------------------------------------------------------------------------------
// Witnesses in their bodies
// ---------------------------------------------------------------------------------------

/// Each witness lies in its body, to SD_TOL of the size: they are the closest (or
/// deepest) points the documentation names, "the robot's point closest to the obstacle"
/// and "the obstacle's point closest to the robot".
fn check_witnesses_in_bodies(scene: &Scene) -> Result<(), TestCaseError> {
    let got = scene.ours();
    let size = scene.size();
    let placed = scene.robot.transformed(&scene.pose);
    let (r, o) = (
        outside_by(&placed, &got.witness_robot),
        outside_by(&scene.obstacle, &got.witness_obstacle),
    );
    prop_assert!(
        r <= SD_TOL * size && o <= SD_TOL * size,
        "witness_robot {r:e} outside the robot, witness_obstacle {o:e} outside the obstacle: \
         {got:?} for {scene:?}"
    );
    Ok(())
}

/// Face to face, the robot's face overhanging the obstacle's: `z*` and sd are right, but
/// `witness_obstacle` is the robot's corner 0 plus `z*`, outside the obstacle when that
/// corner is not over the obstacle's face.
#[test]
fn witnesses_of_overhanging_parallel_faces_lie_in_their_bodies() {
    let s = Scene {
        robot: cube(0.5),
        pose: at([-1.3, 2.0, 0.0]),
        obstacle: cube(1.0),
    };
    check_witnesses_in_bodies(&s).unwrap();
}

proptest! {
    #![proptest_config(fixed(128))]

    /// Random boxes and polytopes, at random poses and near contact.
    #[test]
    fn witnesses_lie_in_their_bodies(
        s in prop_oneof![
            scene(random_shape(), random_shape()),
            near_contact(random_shape(), random_shape()),
        ],
    ) {
        check_witnesses_in_bodies(&s)?;
    }
}
