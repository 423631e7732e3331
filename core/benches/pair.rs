//! A robot–robot pair for both robots: one side's terms ([`PairSd::at`]), both sides by
//! one evaluation read off for the other ([`PairSd::swapped`]), and both sides by two
//! evaluations, on the same 64 seeded pairs per size, cycled under `black_box`.
//!
//! Each robot's polygon is placed in the world once beforehand, as a batch does.

use std::f64::consts::TAU;
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use polycbf_core::cbf::{Geometry, PairSd};
use polycbf_core::{ConvexPolygon, PlacedRobot, Pose};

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

/// A robot of `n` corners on a random ellipse about its body origin.
fn polygon(rng: &mut Rng, n: usize) -> ConvexPolygon {
    let (rx, ry) = (0.3 + 0.4 * rng.next(), 0.3 + 0.4 * rng.next());
    let v: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            let t = TAU * (k as f64 + 0.4 * rng.next()) / n as f64;
            [rx * t.cos(), ry * t.sin()]
        })
        .collect();
    ConvexPolygon::new(&v).unwrap()
}

/// Two robots, each with its pose and its polygon placed in the world.
struct Pair {
    a: ConvexPolygon,
    b: ConvexPolygon,
    qa: Pose,
    qb: Pose,
    world_a: ConvexPolygon,
    world_b: ConvexPolygon,
}

fn pairs(n: usize, count: usize) -> Vec<Pair> {
    let mut rng = Rng(0x9a1c ^ n as u64);
    (0..count)
        .map(|_| {
            let (a, b) = (polygon(&mut rng, n), polygon(&mut rng, n));
            // Centres 0.5 to 2.5 apart: a robot's neighbours, some overlapping.
            let (d, phi) = (0.5 + 2.0 * rng.next(), TAU * rng.next());
            let qa = Pose::new(0.0, 0.0, TAU * rng.next());
            let qb = Pose::new(d * phi.cos(), d * phi.sin(), TAU * rng.next());
            Pair {
                world_a: a.transformed(qa.position(), qa.theta),
                world_b: b.transformed(qb.position(), qb.theta),
                a,
                b,
                qa,
                qb,
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("pair");
    for n in [4usize, 6, 8] {
        let cases = pairs(n, 64);
        let label = format!("{n}x{n}");
        // Each robot placed once, as a filter places it once for all its pairs.
        let placed: Vec<_> = (cases.iter())
            .map(|p| (PlacedRobot::new(&p.a, p.qa), PlacedRobot::new(&p.b, p.qb)))
            .collect();
        let side = |k: usize, of_b: bool| {
            let (p, (a, b)) = (&cases[k], &placed[k]);
            let (robot, other) = if of_b {
                (b, &p.world_a)
            } else {
                (a, &p.world_b)
            };
            PairSd::at(black_box(robot), black_box(other), Geometry::Polygons).unwrap()
        };
        let mut i = 0;
        group.bench_function(BenchmarkId::new("one_side", &label), |bench| {
            bench.iter(|| {
                i += 1;
                black_box(side(i % cases.len(), false))
            })
        });
        let mut i = 0;
        group.bench_function(BenchmarkId::new("both_read_off", &label), |bench| {
            bench.iter(|| {
                i += 1;
                let k = i % cases.len();
                let a = side(k, false);
                black_box((a, a.swapped(cases[k].qa, cases[k].qb)))
            })
        });
        let mut i = 0;
        group.bench_function(BenchmarkId::new("both_evaluated", &label), |bench| {
            bench.iter(|| {
                i += 1;
                let k = i % cases.len();
                black_box((side(k, false), side(k, true)))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
