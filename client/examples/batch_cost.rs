//! What one fleet tick costs the server without Zenoh: a batch of N `amr` robots
//! (`kinematic_unicycle`) at random free poses in the demo warehouse, decoded, filtered
//! on every core and encoded.
//!
//! `cargo run --release -p polycbf-client --example batch_cost -- [ROBOTS] [THREADS]`
//! (defaults 1000, and the server's twice the cores)

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::time::Instant;

use polycbf_client::loadgen::world::World;
use polycbf_core::model::Model;
use polycbf_core::nominal::{go_to_goal, GoToGoal};
use polycbf_proto::{BatchItem, BatchRequest, FilterRequest, Format};
use polycbf_server::service::handle_batch;
use polycbf_server::store::MapStore;
use rand::{rngs::StdRng, Rng, SeedableRng};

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
    let world = World::new(&store.get("warehouse").expect("stored").state, Some("amr"))?;
    let model = Model::KinematicUnicycle;
    let (lo, hi) = model.default_bounds();
    let mut rng = StdRng::seed_from_u64(7);
    let batch = BatchRequest {
        robots: (0..robots)
            .map(|k| {
                let p = world.free_point(&mut rng, 0.05).expect("free space");
                let goal = world.free_point(&mut rng, 0.3).expect("free space");
                let x = vec![
                    p[0],
                    p[1],
                    rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
                ];
                BatchItem {
                    robot: format!("r{k}"),
                    request: FilterRequest {
                        shape: world.shape_ref.clone(),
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
    // Ten rounds to warm up (allocator, caches, the thread pool), then the measured ones.
    let rounds = 500;
    let mut times = Vec::with_capacity(rounds);
    let mut reply = 0;
    for round in 0..rounds + 10 {
        let start = Instant::now();
        let bytes = handle_batch(
            &store,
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
