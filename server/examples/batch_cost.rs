//! What one fleet tick costs the server without Zenoh: a batch of N `amr` robots
//! (`kinematic_unicycle`) at random free poses in the demo warehouse, decoded, filtered
//! on every core and encoded.
//!
//! `cargo run --release -p polycbf-server --example batch_cost -- [ROBOTS] [THREADS] [peers|no-peers] [TILES]`
//! (defaults 150 robots a tile, the server's twice the cores, peers on, 1: the demo warehouse; TILES
//! = 2 or 4 lays out TILES × TILES copies of it side by side, with TILES² times the
//! robots at the same density)

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::collections::HashMap;
use std::time::Instant;

use polycbf_core::model::Model;
use polycbf_core::nominal::{go_to_goal, GoToGoal};
use polycbf_core::{signed_distance, Pose, SdOptions};
use polycbf_proto::{
    BatchItem, BatchRequest, FilterRequest, Format, MapUpdate, ParamsPatch, ShapeRef,
};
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
    let arg = |k: usize| std::env::args().nth(k);
    let per_tile: usize = arg(1).map_or(Ok(150), |a| a.parse())?;
    let defaults = polycbf_server::ServerConfig::new(Default::default(), Default::default());
    let threads: usize = arg(2).map_or(Ok(defaults.batch_threads), |a| a.parse())?;
    let peers = match arg(3).as_deref() {
        None | Some("peers") => true,
        Some("no-peers") => false,
        Some(other) => anyhow::bail!("the third argument is peers or no-peers, not {other:?}"),
    };
    let tiles: usize = arg(4).map_or(Ok(1), |a| a.parse())?;
    anyhow::ensure!((1..=8).contains(&tiles), "TILES is 1 to 8");
    let robots = per_tile * tiles * tiles;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let dir = tempfile::tempdir()?;
    let store = MapStore::open(dir.path())?;
    store
        .apply(
            "warehouse",
            serde_json::from_str::<MapUpdate>(polycbf_server::DEMO_MAP)?.tiled(tiles),
        )
        .map_err(|e| anyhow::anyhow!("{}", e.message))?;
    let map = store.get("warehouse").expect("the map is stored");
    let model = Model::KinematicUnicycle;
    let (lo, hi) = model.default_bounds();
    let mut rng = StdRng::seed_from_u64(7);
    // Start poses apart from each other, as a fleet's are: a grid of cells of one robot
    // diameter plus a margin holds the ones placed so far.
    let spacing = 2.0 * map.shapes["amr"].radius() + 0.1;
    let mut placed: HashMap<(i64, i64), Vec<[f64; 2]>> = HashMap::new();
    let cell = |p: [f64; 2]| {
        (
            (p[0] / spacing).floor() as i64,
            (p[1] / spacing).floor() as i64,
        )
    };
    let mut start = |rng: &mut StdRng| -> anyhow::Result<[f64; 2]> {
        for _ in 0..100_000 {
            let p = free_point(&map, "amr", 0.05, rng);
            let (cx, cy) = cell(p);
            let clear = (cx - 1..=cx + 1).all(|x| {
                (cy - 1..=cy + 1).all(|y| {
                    placed.get(&(x, y)).is_none_or(|ps| {
                        ps.iter()
                            .all(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > spacing)
                    })
                })
            });
            if clear {
                placed.entry((cx, cy)).or_default().push(p);
                return Ok(p);
            }
        }
        anyhow::bail!("no room for another robot apart from the others: use fewer robots a tile")
    };
    let params = (!peers).then(|| ParamsPatch {
        peers: Some(false),
        ..ParamsPatch::default()
    });
    let batch = BatchRequest {
        robots: (0..robots)
            .map(|k| {
                let p = start(&mut rng)?;
                let goal = free_point(&map, "amr", 0.3, &mut rng);
                let x = vec![
                    p[0],
                    p[1],
                    rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
                ];
                Ok(BatchItem {
                    robot: format!("r{k}"),
                    request: FilterRequest {
                        shape: ShapeRef::Named("amr".into()),
                        model: model.name().into(),
                        u_nom: go_to_goal(model, &x, goal, &GoToGoal::default(), &lo, &hi),
                        state: x,
                        params: params.clone(),
                    },
                })
            })
            .collect::<anyhow::Result<_>>()?,
        deadline_ms: None,
    };
    let payload = Format::Postcard.encode(&batch);
    // The batch's robots see each other (peers on, the default); the fleet table holds
    // their entries between rounds, as a server's does between ticks.
    let fleet = polycbf_server::fleet::Fleet::default();
    // Ten rounds to warm up (allocator, caches, the thread pool), then the measured ones.
    let rounds = (500_000 / robots).clamp(20, 500);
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
        "{robots} robots ({tiles}x{tiles} tiles, peers {}) on {threads} threads: request {} B, reply {reply} B; per batch p50 {:.2} ms, p90 {:.2} ms, p95 {:.2} ms, p99 {:.2} ms, max {:.2} ms; per robot p50 {:.2} µs",
        if peers { "on" } else { "off" },
        payload.len(),
        at(0.5),
        at(0.9),
        at(0.95),
        at(0.99),
        times[rounds - 1],
        at(0.5) * 1e3 / robots as f64
    );
    Ok(())
}
