//! What one fleet tick costs the server without Zenoh: a batch of N `amr` robots
//! (`kinematic_unicycle`) at random free poses in the demo warehouse, decoded, filtered
//! on every core and encoded.
//!
//! `cargo run --release -p polycbf-server --example batch_cost -- [ROBOTS] [THREADS]`
//! (defaults 1000, and the server's twice the cores)

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::time::Instant;

use polycbf_core::model::Model;
use polycbf_core::nominal::{go_to_goal, GoToGoal};
use polycbf_core::{signed_distance, Pose, SdOptions};
use polycbf_proto::{BatchItem, BatchRequest, FilterRequest, Format, ShapeRef};
use polycbf_server::service::handle_batch;
use polycbf_server::store::{Map, MapStore};
use rand::{rngs::StdRng, Rng, SeedableRng};

/// A uniformly random point of the map's bounding box where `shape`, at any heading, is
/// at least `clearance` from every obstacle (its bounding circle about the body origin
/// clears them).
fn free_point(map: &Map, shape: &str, clearance: f64, rng: &mut StdRng) -> [f64; 2] {
    let robot = &map.shapes[shape];
    let disc = polycbf_core::ConvexPolygon::regular(
        16,
        robot.radius() / (std::f64::consts::PI / 16.0).cos(),
    )
    .expect("a disc");
    let (lo, hi) = map.obstacles.iter().flat_map(|o| o.vertices()).fold(
        ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
        |(lo, hi), v| {
            (
                [lo[0].min(v.x), lo[1].min(v.y)],
                [hi[0].max(v.x), hi[1].max(v.y)],
            )
        },
    );
    loop {
        let p = [rng.gen_range(lo[0]..hi[0]), rng.gen_range(lo[1]..hi[1])];
        let clear = map.obstacles.iter().all(|o| {
            signed_distance(&disc, Pose::new(p[0], p[1], 0.0), o, &SdOptions::default())
                .is_ok_and(|s| s.sd > clearance)
        });
        if clear {
            return p;
        }
    }
}

fn main() -> anyhow::Result<()> {
    let robots: usize = std::env::args().nth(1).map_or(Ok(1000), |a| a.parse())?;
    let defaults = polycbf_server::ServerConfig::new(Default::default(), Default::default());
    let threads: usize = std::env::args()
        .nth(2)
        .map_or(Ok(defaults.batch_threads), |a| a.parse())?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let dir = tempfile::tempdir()?;
    let store = MapStore::open(dir.path())?;
    polycbf_server::seed_demo(&store)?;
    let map = store.get("warehouse").expect("the demo map is stored");
    let model = Model::KinematicUnicycle;
    let (lo, hi) = model.default_bounds();
    let mut rng = StdRng::seed_from_u64(7);
    let batch = BatchRequest {
        robots: (0..robots)
            .map(|k| {
                let p = free_point(&map, "amr", 0.05, &mut rng);
                let goal = free_point(&map, "amr", 0.3, &mut rng);
                let x = vec![
                    p[0],
                    p[1],
                    rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
                ];
                BatchItem {
                    robot: format!("r{k}"),
                    request: FilterRequest {
                        shape: ShapeRef::Named("amr".into()),
                        model: model.name().into(),
                        u_nom: go_to_goal(model, &x, goal, &GoToGoal::default(), &lo, &hi),
                        state: x,
                        params: None,
                    },
                }
            })
            .collect(),
        deadline_ms: None,
    };
    let payload = Format::Postcard.encode(&batch);
    // The batch's robots see each other (peers on, the default); the fleet table holds
    // their entries between rounds, as a server's does between ticks.
    let fleet = polycbf_server::fleet::Fleet::default();
    // Ten rounds to warm up (allocator, caches, the thread pool), then the measured ones.
    let rounds = 500;
    let mut times = Vec::with_capacity(rounds);
    let mut reply = 0;
    for round in 0..rounds + 10 {
        let start = Instant::now();
        let bytes = handle_batch(
            &store,
            &fleet,
            &pool,
            "warehouse",
            Format::Postcard,
            &payload,
            start,
        )
        .map_err(|e| anyhow::anyhow!("{}", e.message))?;
        if round >= 10 {
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
        reply = bytes.len();
    }
    times.sort_by(f64::total_cmp);
    let at = |q: f64| times[((rounds as f64 * q) as usize).min(rounds - 1)];
    println!(
        "{robots} robots on {threads} threads: request {} B, reply {reply} B; per batch p50 {:.2} ms, p90 {:.2} ms, p95 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        payload.len(),
        at(0.5),
        at(0.9),
        at(0.95),
        at(0.99),
        times[rounds - 1]
    );
    Ok(())
}
