//! Signed distance in space with its full pose gradient, beside parry3d's `contact` query
//! on the same posed pairs: two boxes, and two 20-corner polytopes, each disjoint and
//! overlapping.
//!
//! Both sides get the same 16 seeded pairs per case, cycled under `black_box` (a power of
//! two, so cycling costs a mask), with every shape built beforehand and the pose in each
//! side's own type (ours `Pose`, parry's `Pose3`). Ours computes `sd`, `z*`, the active
//! set, the witnesses, the normal, `∂sd/∂q`, `∂z*/∂q` and `∂n/∂q`; parry's `contact`
//! (GJK, EPA when overlapping) computes the distance, the normals and the contact points,
//! no derivative. Before timing, each pair's two distances are checked to agree: to 1e-9
//! when disjoint (both exact, to rounding), to 1e-6 when overlapping (parry's EPA stops at
//! a relative tolerance; ours is exact).
//!
//! `cargo bench -p polycbf-core --bench space -- --warm-up-time 1 --measurement-time 3`

use std::f64::consts::PI;
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use parry3d_f64::math::{Pose as PPose, Rotation as PRotation, Vector as PVector};
use parry3d_f64::shape::{ConvexPolyhedron as PPolyhedron, Cuboid, Shape};
use polycbf_core::space::{signed_distance, ConvexPolyhedron, Pose};
use polycbf_core::SdOptions;

/// splitmix64: a seeded stream of uniforms in [0, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A uniform in `[lo, hi)`.
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }

    /// A uniformly random unit vector (rejection from the cube).
    fn direction(&mut self) -> [f64; 3] {
        loop {
            let v = [
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            ];
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if n > 0.1 && n <= 1.0 {
                return v.map(|c| c / n);
            }
        }
    }

    /// A random rotation as a quaternion `(w, x, y, z)` (a random axis and angle).
    fn quaternion(&mut self) -> [f64; 4] {
        let axis = self.direction();
        let half = 0.5 * self.range(0.0, 2.0 * PI);
        let s = half.sin();
        [half.cos(), s * axis[0], s * axis[1], s * axis[2]]
    }
}

/// Pairs per case.
const CASES: usize = 16;

/// The robot's box half extents; the obstacle is the box of half extent 1.
const ROBOT_BOX: [f64; 3] = [0.4, 0.3, 0.2];

/// Vertices of the random polytopes.
const POLYTOPE_VERTICES: usize = 20;

/// One posed pair, in both libraries' types.
struct Case {
    robot: ConvexPolyhedron,
    obstacle: ConvexPolyhedron,
    pose: Pose,
    parry_robot: Box<dyn Shape>,
    parry_obstacle: Box<dyn Shape>,
    parry_pose: PPose,
}

/// `n` corners on the unit sphere: a Fibonacci lattice, each point jittered by up to 0.15
/// and put back on the sphere, so every one is a corner of the hull.
fn sphere_points(rng: &mut Rng, n: usize) -> Vec<[f64; 3]> {
    let golden = PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|k| {
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let t = golden * k as f64;
            let p = [
                r * t.cos() + rng.range(-0.15, 0.15),
                r * t.sin() + rng.range(-0.15, 0.15),
                z + rng.range(-0.15, 0.15),
            ];
            let norm = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            p.map(|c| c / norm)
        })
        .collect()
}

/// The pose in parry's type.
fn to_parry(pose: &Pose) -> PPose {
    let [x, y, z, w, i, j, k] = pose.to_array();
    PPose::from_parts(PVector::new(x, y, z), PRotation::from_xyzw(i, j, k, w))
}

fn to_parry_points(points: &[[f64; 3]]) -> Vec<PVector> {
    points
        .iter()
        .map(|p| PVector::new(p[0], p[1], p[2]))
        .collect()
}

/// Robot boxes at random orientations, centred `distance` from the obstacle box's centre
/// in a random direction (disjoint), or anywhere in `[−1.1, 1.1]³` (overlapping: the robot
/// holds the ball of radius 0.2 about its origin, at most 0.1 √3 from the obstacle).
fn box_cases(disjoint: bool) -> Vec<Case> {
    let mut rng = Rng(0xb0c5 ^ u64::from(disjoint));
    let [hx, hy, hz] = ROBOT_BOX;
    (0..CASES)
        .map(|_| {
            let position = if disjoint {
                // Beyond √3 + |ROBOT_BOX| ≈ 2.27, the two bounding spheres' reach.
                let d = rng.range(2.3, 3.5);
                rng.direction().map(|c| d * c)
            } else {
                [(); 3].map(|_| rng.range(-1.1, 1.1))
            };
            let pose = Pose::normalized(position, rng.quaternion());
            Case {
                robot: ConvexPolyhedron::cuboid(hx, hy, hz).unwrap(),
                obstacle: ConvexPolyhedron::cuboid(1.0, 1.0, 1.0).unwrap(),
                parry_pose: to_parry(&pose),
                pose,
                parry_robot: Box::new(Cuboid::new(PVector::new(hx, hy, hz))),
                parry_obstacle: Box::new(Cuboid::new(PVector::new(1.0, 1.0, 1.0))),
            }
        })
        .collect()
}

/// Two fresh random polytopes in the unit ball per pair, the robot centred 2.2 to 3 from
/// the obstacle's centre (disjoint), or within 0.6 of it (overlapping: both hold a ball of
/// radius about 0.7 about their centres; checked below).
fn polytope_cases(disjoint: bool) -> Vec<Case> {
    let mut rng = Rng(0x9017 ^ u64::from(disjoint));
    (0..CASES)
        .map(|_| {
            let r = sphere_points(&mut rng, POLYTOPE_VERTICES);
            let o = sphere_points(&mut rng, POLYTOPE_VERTICES);
            let d = if disjoint {
                rng.range(2.2, 3.0)
            } else {
                rng.range(0.0, 0.6)
            };
            let position = rng.direction().map(|c| d * c);
            let pose = Pose::normalized(position, rng.quaternion());
            let hull = |p: &[[f64; 3]]| -> Box<dyn Shape> {
                Box::new(PPolyhedron::from_convex_hull(&to_parry_points(p)).expect("a hull"))
            };
            Case {
                robot: ConvexPolyhedron::new(&r).unwrap(),
                obstacle: ConvexPolyhedron::new(&o).unwrap(),
                parry_pose: to_parry(&pose),
                pose,
                parry_robot: hull(&r),
                parry_obstacle: hull(&o),
            }
        })
        .collect()
}

/// Far enough that every disjoint pair here still returns a contact.
const PREDICTION: f64 = 10.0;

/// Both libraries agree on every pair's signed distance, of the expected sign.
fn check(label: &str, cases: &[Case], disjoint: bool) {
    let tolerance = if disjoint { 1e-9 } else { 1e-6 };
    for (k, c) in cases.iter().enumerate() {
        let ours = signed_distance(&c.robot, &c.pose, &c.obstacle, &SdOptions::default())
            .unwrap()
            .sd;
        let theirs = parry3d_f64::query::contact(
            &c.parry_pose,
            c.parry_robot.as_ref(),
            &PPose::IDENTITY,
            c.parry_obstacle.as_ref(),
            PREDICTION,
        )
        .expect("a supported pair")
        .expect("within the prediction")
        .dist;
        assert_eq!(ours > 0.0, disjoint, "{label} pair {k}: sd {ours}");
        assert!(
            (ours - theirs).abs() <= tolerance,
            "{label} pair {k}: ours {ours}, parry {theirs}"
        );
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("space");
    for (shape, make) in [
        ("box", box_cases as fn(bool) -> Vec<Case>),
        ("polytope20", polytope_cases),
    ] {
        for (overlap, disjoint) in [("disjoint", true), ("overlapping", false)] {
            let label = format!("{shape}_{overlap}");
            let cases = make(disjoint);
            check(&label, &cases, disjoint);
            let options = SdOptions::default();
            let mut i = 0;
            group.bench_function(BenchmarkId::new("exact", &label), |b| {
                b.iter(|| {
                    let c = &cases[i % CASES];
                    i += 1;
                    let sd = signed_distance(
                        black_box(&c.robot),
                        black_box(&c.pose),
                        black_box(&c.obstacle),
                        &options,
                    );
                    black_box(&sd);
                })
            });
            let identity = PPose::IDENTITY;
            let mut i = 0;
            group.bench_function(BenchmarkId::new("parry_contact", &label), |b| {
                b.iter(|| {
                    let c = &cases[i % CASES];
                    i += 1;
                    let contact = parry3d_f64::query::contact(
                        black_box(&c.parry_pose),
                        black_box(c.parry_robot.as_ref()),
                        &identity,
                        black_box(c.parry_obstacle.as_ref()),
                        PREDICTION,
                    );
                    black_box(&contact);
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
