//! What the largest map write the limits accept costs the map store, without Zenoh: its
//! build, how long it holds the lock other writes wait on, whether filters wait at all,
//! the restart that loads it again, and the process's peak memory.
//!
//! `cargo run --release -p polycbf-server --example map_write -- [squares|polygons|spread]`
//!
//! - `squares` (default): 4,096 copies of the largest square, `±MAX_MAP_COORDINATE`, each
//!   part's box over the whole obstacle grid;
//! - `polygons`: 4,096 copies of the largest 64-gon (every vertex on the bound's
//!   inscribed circle): the most vertices, each box over the whole grid;
//! - `spread`: 4,096 64-gons of radius 1 km side by side over the map bound.
//!
//! While the write runs, one thread takes the store's write lock over and over (a delete
//! of a map that does not exist: the lock, a look-up, nothing on disk), so the longest it
//! waits is how long the write held the lock; another runs filters on a small map. The
//! store's own log line for the write (`stored map ... built_ms locked_ms`) goes to stderr.
//! Run one case per process: the peak memory is the process's.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use polycbf_proto::limits::{MAX_MAP_COORDINATE, MAX_OBSTACLES, MAX_VERTICES};
use polycbf_proto::{FilterRequest, Format, MapState, MapUpdate, ObstacleSpec, ShapeRef};
use polycbf_server::fleet::Fleet;
use polycbf_server::service::handle_filter;
use polycbf_server::store::{Map, MapStore};

fn squares() -> Vec<ObstacleSpec> {
    let c = MAX_MAP_COORDINATE;
    (0..MAX_OBSTACLES)
        .map(|k| ObstacleSpec {
            id: format!("sq{k}"),
            vertices: vec![[-c, -c], [c, -c], [c, c], [-c, c]].into(),
        })
        .collect()
}

/// A regular `MAX_VERTICES`-gon of radius `r` about `centre`, within the map bound.
fn polygon(id: String, centre: [f64; 2], r: f64) -> ObstacleSpec {
    let c = MAX_MAP_COORDINATE;
    let vertices = (0..MAX_VERTICES)
        .map(|j| {
            let a = std::f64::consts::TAU * j as f64 / MAX_VERTICES as f64;
            [
                (centre[0] + r * a.cos()).clamp(-c, c),
                (centre[1] + r * a.sin()).clamp(-c, c),
            ]
        })
        .collect();
    ObstacleSpec { id, vertices }
}

/// 4,096 copies of the largest 64-gon: every vertex on the bound's inscribed circle.
fn polygons() -> Vec<ObstacleSpec> {
    (0..MAX_OBSTACLES)
        .map(|k| polygon(format!("p{k}"), [0.0, 0.0], MAX_MAP_COORDINATE))
        .collect()
}

/// 64-gons of radius 1 km on a 64 × 64 lattice over the map bound, the outer ones
/// touching it.
fn spread() -> Vec<ObstacleSpec> {
    let (side, r) = (64, 1000.0);
    let step = (2.0 * (MAX_MAP_COORDINATE - r)) / (side - 1) as f64;
    let at = |i: usize| -MAX_MAP_COORDINATE + r + step * i as f64;
    (0..MAX_OBSTACLES)
        .map(|k| polygon(format!("p{k}"), [at(k % side), at(k / side)], r))
        .collect()
}

/// The process's peak resident memory, MiB (Linux's `VmHWM`).
fn peak_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new(
            "polycbf_server::store=info",
        ))
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .init();
    let case = std::env::args().nth(1).unwrap_or_else(|| "squares".into());
    let obstacles = match case.as_str() {
        "squares" => squares(),
        "polygons" => polygons(),
        "spread" => spread(),
        other => panic!("unknown case {other:?}: squares, polygons or spread"),
    };
    let update = MapUpdate {
        obstacles: Some(obstacles),
        ..MapUpdate::default()
    };
    println!("case {case}: {} obstacle parts", MAX_OBSTACLES);
    println!("  peak memory before any build: {:.0} MiB", peak_mib());

    let state = MapState {
        map: "big".into(),
        version: 1,
        obstacles: update.obstacles.clone().unwrap(),
        ..MapState::default()
    };
    let t = Instant::now();
    let map = Map::build(state).expect("the map is valid");
    println!("  Map::build: {:.1} ms", ms(t.elapsed()));
    drop(map);
    println!("  peak memory after Map::build: {:.0} MiB", peak_mib());

    let dir = tempfile::tempdir().expect("a temporary directory");
    let store = Arc::new(MapStore::open(dir.path()).expect("the store opens"));
    let hall: MapUpdate = serde_json::from_str(
        r#"{"obstacles": [{"id": "wall", "vertices": [[2, -1], [3, -1], [3, 1], [2, 1]]}]}"#,
    )
    .unwrap();
    store.apply("hall", hall).unwrap();
    let request = Format::Json.encode(&FilterRequest {
        shape: ShapeRef::Vertices(vec![[0.2, 0.0], [-0.1, 0.1], [-0.1, -0.1]].into()),
        model: "single_integrator".into(),
        state: vec![0.0, 0.0],
        u_nom: vec![1.0, 0.0],
        params: None,
        reply: None,
    });
    let stop = Arc::new(AtomicBool::new(false));
    let delete: MapUpdate = serde_json::from_str(r#"{"delete": true}"#).unwrap();
    let locker = {
        let (store, stop) = (store.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut longest = Duration::ZERO;
            while !stop.load(Ordering::Relaxed) {
                let t = Instant::now();
                let _ = store.apply("nothing", delete.clone());
                longest = longest.max(t.elapsed());
                std::thread::sleep(Duration::from_micros(200));
            }
            longest
        })
    };
    let filters = {
        let (store, stop) = (store.clone(), stop.clone());
        std::thread::spawn(move || {
            let fleet = Fleet::default();
            let (mut longest, mut answered) = (Duration::ZERO, 0u64);
            while !stop.load(Ordering::Relaxed) {
                let t = Instant::now();
                handle_filter(&store, &fleet, "hall", "r1", Format::Json, &request)
                    .expect("the filter is answered");
                longest = longest.max(t.elapsed());
                answered += 1;
                std::thread::sleep(Duration::from_micros(200));
            }
            (longest, answered)
        })
    };
    std::thread::sleep(Duration::from_millis(100));
    let t = Instant::now();
    let ack = store.apply("big", update).expect("the write is stored");
    let total = t.elapsed();
    std::thread::sleep(Duration::from_millis(100));
    stop.store(true, Ordering::Relaxed);
    let held = locker.join().unwrap();
    let (filter_longest, answered) = filters.join().unwrap();
    println!(
        "  write: {:.1} ms in all (version {}, {} parts)",
        ms(total),
        ack.version,
        ack.obstacles
    );
    println!(
        "  longest wait for the write lock meanwhile: {:.1} ms",
        ms(held)
    );
    println!(
        "  filters meanwhile: {answered} answered, the longest in {:.2} ms",
        ms(filter_longest)
    );
    drop(store);

    let t = Instant::now();
    let store = MapStore::open(dir.path()).expect("the store opens again");
    println!(
        "  restart: {:.1} ms to load {} maps",
        ms(t.elapsed()),
        store.summaries().len()
    );
    println!("  peak memory of the process: {:.0} MiB", peak_mib());
}
