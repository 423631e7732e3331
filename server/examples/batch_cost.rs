//! What one fleet tick costs the server without Zenoh: a batch of N `amr` robots
//! (`kinematic_unicycle`) at random free poses in the demo warehouse, decoded, filtered
//! on every core and encoded.
//!
//! `cargo run --release -p polycbf-server --example batch_cost -- [ROBOTS] [THREADS] [peers|no-peers|no-keep-right] [TILES] [flood]`
//! (defaults 150 robots a tile, the server's twice the cores, peers on (`no-keep-right`:
//! peers on, the rule of the road off), 1: the demo warehouse; TILES
//! = 2 or 4 lays out TILES × TILES copies of it side by side, with TILES² times the
//! robots at the same density). `flood` measures the batch and one robot's request
//! before, during and after 10,000 agents far off and one agent at the map's top speed
//! with a TTL of 5 s (and shows that one at 1,000 m/s is refused).
//!
//! `ROUNDS=N` in the environment measures N rounds (after ten to warm up) instead of
//! about 500,000 robots' worth: a few rounds under `valgrind --tool=callgrind` count a
//! tick's instructions, which vary far less than its time.
//!
//! The robots ask for a batch item's default reply, the lean one (`u`, `status` and the
//! least barrier); without `flood` the example also prints the reply bytes a robot of
//! that batch and of the same batch asking for every barrier (`reply: ["least",
//! "barriers"]`), in both encodings.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::collections::HashMap;
use std::time::Instant;

use polycbf_core::model::Model;
use polycbf_core::nominal::{go_to_goal, GoToGoal};
use polycbf_core::{signed_distance, Pose, SdOptions};
use polycbf_proto::AgentSample;
use polycbf_proto::{
    BatchItem, BatchRequest, FilterRequest, Format, MapUpdate, ParamsPatch, ReplyParts, ShapeRef,
};
use polycbf_server::agents::take;
use polycbf_server::service::{filter, handle_batch};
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
    let (peers, keep_right) = match arg(3).as_deref() {
        None | Some("peers") => (true, true),
        Some("no-peers") => (false, true),
        Some("no-keep-right") => (true, false),
        Some(other) => {
            anyhow::bail!("the third argument is peers, no-peers or no-keep-right, not {other:?}")
        }
    };
    let tiles: usize = arg(4).map_or(Ok(1), |a| a.parse())?;
    let flood = match arg(5).as_deref() {
        None => false,
        Some("flood") => true,
        Some(other) => anyhow::bail!("the fifth argument is flood or nothing, not {other:?}"),
    };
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
    let params = (!peers || !keep_right).then(|| ParamsPatch {
        peers: (!peers).then_some(false),
        keep_right: (!keep_right).then_some(false),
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
                        reply: None,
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
    let rounds = match std::env::var("ROUNDS") {
        Ok(r) => r.parse::<usize>()?.max(1),
        Err(_) => (500_000 / robots).clamp(20, 500),
    };
    let tick = |label: &str| -> anyhow::Result<f64> {
        // Ten rounds to warm up (allocator, caches, the thread pool), then the measured ones.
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
            "{label}{robots} robots ({tiles}x{tiles} tiles, peers {}) on {threads} threads: request {} B, reply {reply} B; per batch p50 {:.2} ms, p90 {:.2} ms, p95 {:.2} ms, p99 {:.2} ms, max {:.2} ms; per robot p50 {:.2} µs",
            if peers { "on" } else { "off" },
            payload.len(),
            at(0.5),
            at(0.9),
            at(0.95),
            at(0.99),
            times[rounds - 1],
            at(0.5) * 1e3 / robots as f64
        );
        Ok(at(0.5))
    };
    if !flood {
        tick("")?;
        let full = BatchRequest {
            robots: (batch.robots.iter())
                .map(|item| BatchItem {
                    robot: item.robot.clone(),
                    request: item.request.clone().with_reply(ReplyParts::FULL),
                })
                .collect(),
            deadline_ms: None,
        };
        let per_robot = |format: Format, batch: &BatchRequest| -> anyhow::Result<f64> {
            let payload = format.encode(batch);
            let reply = handle_batch(
                &store,
                &fleet,
                &pool,
                "warehouse",
                format,
                &payload,
                Instant::now(),
            )
            .map_err(|e| anyhow::anyhow!("{}", e.message))?;
            Ok(reply.len() as f64 / robots as f64)
        };
        for format in [Format::Postcard, Format::Json] {
            println!(
                "{format:?} reply bytes a robot: lean (least) {:.1} B, full (least and barriers) {:.1} B",
                per_robot(format, &batch)?,
                per_robot(format, &full)?
            );
        }
        return Ok(());
    }
    // The probe's flood: a per-robot request and the batch, before, while 10,000 agents
    // stand far off and one fast agent counts, and after it has expired.
    let one = &batch.robots[0];
    let table = fleet.map("warehouse");
    let single = |label: &str| -> anyhow::Result<f64> {
        let mut times = Vec::with_capacity(2000);
        for _ in 0..2000 {
            let start = Instant::now();
            filter(&map, &table, &one.robot, &one.request)
                .map_err(|e| anyhow::anyhow!("{}", e.message))?;
            times.push(start.elapsed().as_secs_f64() * 1e6);
        }
        times.sort_by(f64::total_cmp);
        println!("{label}one robot's request: p50 {:.1} µs", times[1000]);
        Ok(times[1000])
    };
    let keys = polycbf_proto::Keys::default();
    let put = |id: &str, sample: &AgentSample| {
        let key = keys.agent("warehouse", id);
        take(
            &store,
            &fleet,
            &keys,
            &key,
            Format::Json,
            &Format::Json.encode(sample),
        )
    };
    let outline = vec![[0.2, 0.15], [-0.2, 0.15], [-0.2, -0.15], [0.2, -0.15]];
    let base = (tick("before: ")?, single("before: ")?);
    for k in 0..10_000 {
        let far = AgentSample {
            shape: outline.clone(),
            pose: [-500.0 - (k % 100) as f64, -500.0 - (k / 100) as f64, 0.0],
            velocity: [0.0, 0.0],
            max_speed: None,
            ttl_s: Some(60.0),
        };
        put(&format!("far{k}"), &far).map_err(|e| anyhow::anyhow!("{}", e.message))?;
    }
    let fast = |max_speed: f64| AgentSample {
        shape: outline.clone(),
        pose: [0.0, 0.0, 0.0],
        velocity: [0.0, 0.0],
        max_speed: Some(max_speed),
        ttl_s: Some(5.0),
    };
    let refused = put("fast", &fast(1000.0)).map_or_else(|e| e.message, |()| "taken".into());
    println!("an agent of max_speed 1000: {refused}");
    let top = map.state.limits.max_agent_speed;
    put("fast", &fast(top)).map_err(|e| anyhow::anyhow!("{}", e.message))?;
    let during = (tick("during: ")?, single("during: ")?);
    std::thread::sleep(std::time::Duration::from_secs_f64(5.1));
    fleet.sweep(Instant::now());
    let after = (tick("after: ")?, single("after: ")?);
    println!(
        "batch during/before {:.2}, after/before {:.2}; request during/before {:.2}, after/before {:.2}",
        during.0 / base.0,
        after.0 / base.0,
        during.1 / base.1,
        after.1 / base.1
    );
    Ok(())
}
