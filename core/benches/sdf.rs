//! Signed distance with full pose gradient, `Exact` and `Clarabel`, beside parry's
//! `contact` query on the same posed pairs.
//!
//! Both sides get the same 64 seeded pairs per size (robot × obstacle vertices), cycled
//! under `black_box`, with every shape built beforehand and the pose in each side's own type (ours `Pose`, parry's
//! `Pose2`). Ours computes `sd`, `z*`, the active set, the witnesses, the normal, `∂sd/∂q`,
//! `∂z*/∂q` and `∂n/∂q`; parry's `contact` computes the distance, the normals and the
//! contact points, no derivative. Each answer is passed to `black_box` by reference, so
//! that all of it is made and none of it copied by the loop.

use std::f64::consts::TAU;
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use parry2d_f64::math::{Pose as PPose, Vector as PVector};
use polycbf_core::{signed_distance, ConvexPolygon, Pose, SdMethod, SdOptions};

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
}

/// `n` vertices on a random ellipse at jittered, evenly spread angles: exactly `n` corners.
fn polygon(rng: &mut Rng, n: usize) -> Vec<[f64; 2]> {
    let (rx, ry, rot) = (0.5 + rng.next(), 0.5 + rng.next(), TAU * rng.next());
    let (s, c) = rot.sin_cos();
    (0..n)
        .map(|k| {
            let t = TAU * (k as f64 + 0.4 * rng.next()) / n as f64;
            let (x, y) = (rx * t.cos(), ry * t.sin());
            [c * x - s * y, s * x + c * y]
        })
        .collect()
}

struct Case {
    robot: ConvexPolygon,
    obstacle: ConvexPolygon,
    pose: Pose,
    parry_pose: PPose,
    parry_robot: parry2d_f64::shape::ConvexPolygon,
    parry_obstacle: parry2d_f64::shape::ConvexPolygon,
}

/// Pairs per size; a power of two, so that cycling through them costs a mask, not a
/// division, on either side.
const CASES: usize = 64;

/// `CASES` pairs of a robot with `n` vertices and an obstacle with `m`.
fn cases(n: usize, m: usize) -> Vec<Case> {
    let mut rng = Rng(0x5eed ^ n as u64 ^ ((n ^ m) as u64) << 8);
    let to_parry = |v: &[[f64; 2]]| {
        let pts = v.iter().map(|p| PVector::new(p[0], p[1])).collect();
        parry2d_f64::shape::ConvexPolygon::from_convex_polyline(pts).expect("convex")
    };
    (0..CASES)
        .map(|_| {
            let r = polygon(&mut rng, n);
            let o = polygon(&mut rng, m);
            // Centres 0.5 to 4 apart: about a third of the pairs overlap.
            let (d, phi, theta) = (0.5 + 3.5 * rng.next(), TAU * rng.next(), TAU * rng.next());
            let pose = Pose::new(d * phi.cos(), d * phi.sin(), theta);
            Case {
                robot: ConvexPolygon::new(&r).unwrap(),
                obstacle: ConvexPolygon::new(&o).unwrap(),
                pose,
                parry_pose: PPose::new(PVector::new(pose.x, pose.y), pose.theta),
                parry_robot: to_parry(&r),
                parry_obstacle: to_parry(&o),
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("sdf");
    for (n, m) in [(4, 4), (4, 6), (6, 6), (8, 8), (16, 16), (32, 32)] {
        let cases = cases(n, m);
        for c in &cases {
            assert_eq!((c.robot.len(), c.obstacle.len()), (n, m));
        }
        let label = format!("{n}x{m}");
        for (name, method) in [("exact", SdMethod::Exact), ("clarabel", SdMethod::Clarabel)] {
            let options = SdOptions {
                method,
                ..SdOptions::default()
            };
            let mut i = 0;
            group.bench_function(BenchmarkId::new(name, &label), |b| {
                b.iter(|| {
                    let c = &cases[i % CASES];
                    i += 1;
                    let sd = signed_distance(
                        black_box(&c.robot),
                        black_box(c.pose),
                        black_box(&c.obstacle),
                        &options,
                    );
                    black_box(&sd);
                })
            });
        }
        let identity = PPose::identity();
        let mut i = 0;
        group.bench_function(BenchmarkId::new("parry_contact", &label), |b| {
            b.iter(|| {
                let c = &cases[i % CASES];
                i += 1;
                let contact = parry2d_f64::query::contact(
                    black_box(&c.parry_pose),
                    black_box(&c.parry_robot),
                    &identity,
                    black_box(&c.parry_obstacle),
                    1e9,
                );
                black_box(&contact);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
