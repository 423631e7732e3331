//! What a filter's pairs and QP rows cost, to calibrate the request budget
//! (`MAX_REQUEST_WORK` and `MAX_BARRIERS_PER_ROBOT` in `proto/src/limits.rs`, the costs in
//! `server/src/service/budget.rs`).
//!
//! `cargo run --release -p polycbf-server --example work_cost -- [pairs|rows]` (both when
//! no argument is given):
//!
//! - `pairs`: one robot of M vertices among N obstacle parts of V vertices, every pair
//!   evaluated (`skip_far` off), the robot either clear of every part or overlapping all of
//!   them (a body as large as the map, whose rows then conflict and go to the fallback),
//!   for each model with its default CBF order; the whole filter step per pair, the QP
//!   per row, and what the dense fallback (`least_violation_problem`) would take on the
//!   same rows.
//! - `rows`: the two-variable QP on R rows in an order that makes Seidel's method
//!   recompute at every row (its worst case), and the least-violation iteration on R rows
//!   in every direction (no input holds them all).
//! - `budget`: for kinds of batch that meet the budget in different ways, the largest
//!   one the service accepts (by bisection on its robots), its time on one thread
//!   (`handle_batch` on a pool of one: decode, filter, encode) and its reply, every robot
//!   asking for every barrier (the dearest reply). With
//!   `RUST_LOG=polycbf_server=debug` the service logs each batch's work and reply bound on
//!   stderr; `KIND=prefix` times only the kinds whose name starts so.
//!
//! Each figure is the least of five timings of as many repetitions as fill 50 ms.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::hint::black_box;
use std::time::Instant;

use nalgebra::{DVector, Vector2};
use polycbf_core::cbf::{CbfOrder, CbfParams};
use polycbf_core::controller::{least_violation_problem, safety_filter, ControlStep};
use polycbf_core::model::Model;
use polycbf_core::qp::{planar, DenseQp};
use polycbf_core::ConvexPolygon;
use polycbf_proto::{
    BatchItem, BatchRequest, FilterRequest, Format, MapLimits, MapUpdate, ObstacleSpec,
    ParamsPatch, ReplyParts, ShapeRef,
};
use polycbf_server::service::handle_batch;
use polycbf_server::store::MapStore;

/// Seconds per call of `f`: the least of five runs of as many calls as fill 50 ms.
fn time<R>(mut f: impl FnMut() -> R) -> f64 {
    let start = Instant::now();
    black_box(f());
    let once = start.elapsed().as_secs_f64().max(1e-7);
    let reps = ((0.05 / once) as usize).clamp(1, 1_000_000);
    (0..5)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..reps {
                black_box(f());
            }
            start.elapsed().as_secs_f64() / reps as f64
        })
        .fold(f64::INFINITY, f64::min)
}

/// `n` regular `vertices`-gons of radius 0.3 on a square grid of spacing 1, from the
/// origin: the map a robot meets the parts of.
fn parts(n: usize, vertices: usize) -> Vec<ConvexPolygon> {
    let side = (n as f64).sqrt().ceil() as usize;
    (0..n)
        .map(|k| {
            let (i, j) = ((k % side) as f64, (k / side) as f64);
            ConvexPolygon::regular(vertices, 0.3)
                .expect("a regular polygon")
                .translated(Vector2::new(i, j))
        })
        .collect()
}

fn state(model: Model, x: f64, y: f64) -> Vec<f64> {
    match model {
        Model::SingleIntegrator => vec![x, y],
        Model::KinematicUnicycle => vec![x, y, 0.3],
        Model::Unicycle => vec![x, y, 0.3, 1.0],
    }
}

fn rows_of(step: &ControlStep) -> usize {
    step.barriers.iter().map(|b| b.rows().count()).sum()
}

fn pairs() {
    println!(
        "model               placement    M   V     N  barriers  rows  status      \
         step µs  ns/pair  qp ns/row  dense fallback µs"
    );
    for model in Model::ALL {
        let params = CbfParams {
            order: CbfOrder::safe_default(model),
            skip_far: false,
            d_safe: 0.05,
            ..CbfParams::default()
        };
        let (lo, hi) = model.default_bounds();
        let u_nom = vec![0.5 * hi[0], 0.5 * hi[1]];
        for (m, v) in [(4, 4), (8, 8), (64, 64)] {
            for n in [16, 64, 256, 1024, 4096] {
                if m == 64 && n > 1024 {
                    continue;
                }
                let obstacles = parts(n, v);
                let side = (n as f64).sqrt().ceil();
                // The middle of a gap between four parts, or a body over all of them.
                let centre = (side / 2.0).floor() + 0.5;
                for (placement, radius) in [("clear", 0.2), ("overlapping", side)] {
                    let robot = ConvexPolygon::regular(m, radius).expect("a robot");
                    let robot = std::slice::from_ref(&robot);
                    let x = state(model, centre, centre);
                    let run = || safety_filter(model, robot, &obstacles, &x, &u_nom, None, &params);
                    let step = run().expect("the filter runs");
                    let rows = rows_of(&step);
                    let seconds = time(run);
                    let qp = time(|| {
                        let mut qp = DenseQp::new(2);
                        qp.p[(0, 0)] = 2.0;
                        qp.p[(1, 1)] = 2.0;
                        qp.q[0] = -2.0 * u_nom[0];
                        qp.q[1] = -2.0 * u_nom[1];
                        for (lhs, rhs) in step.barriers.iter().flat_map(|b| b.rows()) {
                            qp.rows
                                .push((DVector::from_vec(vec![-lhs.x, -lhs.y]), -rhs));
                        }
                        qp.lo.copy_from_slice(&lo);
                        qp.hi.copy_from_slice(&hi);
                        qp.solve()
                    });
                    // The dense problem has a variable per row: at 256 rows it takes
                    // seconds, so it is timed only up to 128.
                    let dense = if rows <= 128 {
                        let t = time(|| {
                            least_violation_problem(2, &step.barriers, &lo, &hi, &u_nom).solve()
                        });
                        format!("{:.1}", t * 1e6)
                    } else {
                        "-".into()
                    };
                    println!(
                        "{:<19} {:<11} {:>3} {:>3} {:>5} {:>9} {:>5}  {:<10} {:>8.1} {:>8.0} {:>10.1}  {}",
                        model.name(),
                        placement,
                        m,
                        v,
                        n,
                        step.barriers.len(),
                        rows,
                        step.status.name(),
                        seconds * 1e6,
                        seconds * 1e9 / n as f64,
                        qp * 1e9 / rows.max(1) as f64,
                        dense,
                    );
                }
            }
        }
    }
}

fn rows() {
    println!("rows  seidel worst µs  ns/row  least violation µs  ns/row  dense fallback µs");
    for r in [16, 64, 256, 1024, 4096] {
        // u_y >= 1 + k 1e-3, as -u_y <= -(1 + k 1e-3): each row cuts the last projection
        // off, so Seidel's method goes back over every row before it.
        let mut qp = DenseQp::new(2);
        qp.p[(0, 0)] = 2.0;
        qp.p[(1, 1)] = 2.0;
        for k in 0..r {
            let t = 1e-3 * k as f64 / r as f64;
            qp.rows
                .push((DVector::from_vec(vec![t, -1.0]), -(1.0 + 1e-3 * k as f64)));
        }
        let seidel = time(|| qp.solve());
        // Rows pointing every way out of the origin, each `lhs · u >= 1`: no input holds
        // them all.
        let conflicting: Vec<(Vector2<f64>, f64)> = (0..r)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / r as f64;
                (Vector2::new(t.cos(), t.sin()), 1.0)
            })
            .collect();
        let (lo, hi) = (Vector2::new(-2.0, -2.0), Vector2::new(2.0, 2.0));
        let relaxed =
            time(|| planar::least_violation(&conflicting, 1e4, Vector2::new(0.5, 0.25), lo, hi));
        // The dense least-violation problem on the same rows, a variable per row: once,
        // and only up to 256 rows (it takes seconds there).
        let dense = if r <= 256 {
            let mut qp = DenseQp::new(2 + r);
            qp.p[(0, 0)] = 2.0;
            qp.p[(1, 1)] = 2.0;
            for (k, (lhs, rhs)) in conflicting.iter().enumerate() {
                qp.p[(2 + k, 2 + k)] = 2e4;
                qp.lo[2 + k] = 0.0;
                let row = qp.rows.push_zeroed(-rhs);
                row[0] = -lhs.x;
                row[1] = -lhs.y;
                row[2 + k] = -1.0;
            }
            let start = Instant::now();
            black_box(qp.solve());
            format!("{:.0}", start.elapsed().as_secs_f64() * 1e6)
        } else {
            "-".into()
        };
        println!(
            "{r:>4} {:>16.1} {:>7.1} {:>19.1} {:>7.1}  {dense}",
            seidel * 1e6,
            seidel * 1e9 / r as f64,
            relaxed * 1e6,
            relaxed * 1e9 / r as f64,
        );
    }
}

/// `n` vertices of a regular polygon of radius `r` about `(x, y)`.
fn gon(n: usize, r: f64, (x, y): (f64, f64)) -> Vec<[f64; 2]> {
    (0..n)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / n as f64;
            [x + r * t.cos(), y + r * t.sin()]
        })
        .collect()
}

/// A kind of batch: its map, and its robot `k` of `n`.
struct Kind {
    name: &'static str,
    map: MapUpdate,
    robot: fn(usize, usize) -> FilterRequest,
}

fn kinds() -> anyhow::Result<Vec<Kind>> {
    let warehouse: MapUpdate = serde_json::from_str(polycbf_server::DEMO_MAP)?;
    let warehouse_shapes = warehouse.shapes.clone();
    // 4,096 parts of 64 vertices, 1 m apart: a 64 m square.
    let dense = MapUpdate {
        obstacles: Some(
            (0..4096)
                .map(|k| ObstacleSpec {
                    id: format!("part-{k}"),
                    vertices: gon(64, 0.3, ((k % 64) as f64, (k / 64) as f64)).into(),
                })
                .collect(),
        ),
        limits: Some(MapLimits::default()),
        ..MapUpdate::default()
    };
    // Robots of a kind spread over the dense map's 64 m square.
    fn spread(k: usize, n: usize) -> (f64, f64) {
        let side = (n as f64).sqrt().ceil() as usize;
        let step = 60.0 / side as f64;
        (
            2.0 + step * (k % side) as f64,
            2.0 + step * (k / side) as f64,
        )
    }
    Ok(vec![
        Kind {
            name: "warehouse, 8 x 8 tiles: amr robots in the aisles, peers",
            map: warehouse.tiled(8),
            robot: |k, _| {
                let tile = k / 64;
                let (tx, ty) = ((tile % 8) as f64 * 25.0, (tile / 8) as f64 * 17.0);
                let j = k % 64;
                let y = [1.6, 5.5, 9.5, 13.6][j % 4];
                FilterRequest {
                    shape: ShapeRef::Named("amr".into()),
                    model: "kinematic_unicycle".into(),
                    state: vec![tx + 1.5 + 1.3 * (j / 4) as f64, ty + y, 0.3 * j as f64],
                    u_nom: vec![0.8, 0.3],
                    params: None,
                    reply: Some(ReplyParts::FULL.names()),
                }
            },
        },
        Kind {
            name: "unicycles of 64 vertices, 1 m across, at rest among parts of 64, peers",
            map: dense.clone(),
            robot: |k, n| {
                let (x, y) = spread(k, n);
                FilterRequest {
                    shape: ShapeRef::Vertices(gon(64, 0.5, (0.0, 0.0)).into()),
                    model: "unicycle".into(),
                    state: vec![x + 0.5, y + 0.5, 0.1 * k as f64, 0.0],
                    u_nom: vec![0.5, 1.0],
                    params: None,
                    reply: Some(ReplyParts::FULL.names()),
                }
            },
        },
        Kind {
            name: "kinematic unicycles of 64 vertices, 3 m across, over parts of 64, no peers",
            map: dense.clone(),
            robot: |k, n| {
                let (x, y) = spread(k, n);
                FilterRequest {
                    shape: ShapeRef::Vertices(gon(64, 1.5, (0.0, 0.0)).into()),
                    model: "kinematic_unicycle".into(),
                    state: vec![x, y, 0.1 * k as f64],
                    u_nom: vec![0.8, 0.3],
                    params: Some(ParamsPatch {
                        peers: Some(false),
                        ..ParamsPatch::default()
                    }),
                    reply: Some(ReplyParts::FULL.names()),
                }
            },
        },
        Kind {
            name: "single integrators of 4 vertices among parts of 64, gamma 1.4, no peers",
            map: dense,
            robot: |k, n| {
                let (x, y) = spread(k, n);
                FilterRequest {
                    shape: ShapeRef::Vertices(gon(4, 0.2, (0.0, 0.0)).into()),
                    model: "single_integrator".into(),
                    state: vec![x + 0.5, y + 0.5],
                    u_nom: vec![1.0, 0.5],
                    params: Some(ParamsPatch {
                        gamma: Some(1.4),
                        peers: Some(false),
                        ..ParamsPatch::default()
                    }),
                    reply: Some(ReplyParts::FULL.names()),
                }
            },
        },
        Kind {
            name: "amr robots stacked 0.3 m apart on an empty map, peers",
            map: MapUpdate {
                obstacles: Some(Vec::new()),
                shapes: warehouse_shapes,
                ..MapUpdate::default()
            },
            robot: |k, _| FilterRequest {
                shape: ShapeRef::Named("amr".into()),
                model: "kinematic_unicycle".into(),
                state: vec![0.3 * (k % 64) as f64, 0.3 * (k / 64) as f64, 0.1 * k as f64],
                u_nom: vec![0.8, 0.3],
                params: None,
                reply: Some(ReplyParts::FULL.names()),
            },
        },
    ])
}

fn budget() -> anyhow::Result<()> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let only = std::env::var("KIND").ok();
    for kind in kinds()? {
        if only.as_deref().is_some_and(|o| !kind.name.starts_with(o)) {
            continue;
        }
        let dir = tempfile::tempdir()?;
        let store = MapStore::open(dir.path())?;
        store
            .apply("m", kind.map)
            .map_err(|e| anyhow::anyhow!("{}", e.message))?;
        for format in [Format::Json, Format::Postcard] {
            let payload = |n: usize| {
                format.encode(&BatchRequest {
                    robots: (0..n)
                        .map(|k| BatchItem {
                            robot: format!("r{k}"),
                            request: (kind.robot)(k, n),
                        })
                        .collect(),
                    deadline_ms: None,
                })
            };
            let fleet = polycbf_server::fleet::Fleet::default();
            let fresh = std::env::var("FRESH").is_ok();
            let run = |n: usize| {
                let new = polycbf_server::fleet::Fleet::default();
                let fleet = if fresh { &new } else { &fleet };
                handle_batch(
                    &store,
                    fleet,
                    &pool,
                    "m",
                    format,
                    &payload(n),
                    Instant::now(),
                )
            };
            // The largest accepted, by bisection over 1..=4096 robots.
            let (mut lo, mut hi) = (0, 4097);
            while hi - lo > 1 {
                let mid = (lo + hi) / 2;
                if run(mid).is_ok() {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let refusal = if hi <= 4096 {
                run(hi).err().map_or_else(String::new, |e| e.message)
            } else {
                "none up to 4,096 robots".into()
            };
            if lo == 0 {
                println!("{}, {format:?}: none accepted ({refusal})", kind.name);
                continue;
            }
            let bytes = run(lo).map(|r| r.len()).unwrap_or_default();
            let seconds = (0..3)
                .map(|_| {
                    let start = Instant::now();
                    black_box(run(lo).ok());
                    start.elapsed().as_secs_f64()
                })
                .fold(f64::INFINITY, f64::min);
            println!(
                "{}, {format:?}: {lo} robots ({} KiB request) accepted, {:.1} ms on one \
                 thread, reply {bytes} B; {hi}: {refusal}",
                kind.name,
                payload(lo).len() / 1024,
                seconds * 1e3,
            );
        }
    }
    Ok(())
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    match std::env::args().nth(1).as_deref() {
        None => {
            pairs();
            rows();
            budget()?;
        }
        Some("pairs") => pairs(),
        Some("rows") => rows(),
        Some("budget") => budget()?,
        Some(other) => anyhow::bail!("the argument is pairs, rows or budget, not {other:?}"),
    }
    Ok(())
}
