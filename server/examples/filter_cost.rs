//! What one filter request costs on the server, without Zenoh: decode, filter, encode,
//! for a kinematic unicycle (`amr`) at poses in the demo warehouse's free space.
//!
//! `cargo run --release -p polycbf-server --example filter_cost -- [ROBOTS]`: with
//! ROBOTS > 1 (default 1) the poses are asked for by that many robot names in turn, so
//! that each request meets the others' fleet entries as peers.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::time::Instant;

use polycbf_proto::{FilterRequest, Format, ShapeRef};
use polycbf_server::service::handle_filter;
use polycbf_server::store::MapStore;

fn main() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let store = MapStore::open(dir.path())?;
    polycbf_server::seed_demo(&store)?;
    let payloads: Vec<Vec<u8>> = (0..512)
        .map(|k| {
            let t = k as f64 * 0.37;
            // The aisles: y in {1.6, 5.5, 9.5, 13.6}, x along them.
            let y = [1.6, 5.5, 9.5, 13.6][k % 4] + 0.3 * (t * 1.7).sin();
            let x = 1.5 + (t * 7.1) % 21.0;
            Format::Postcard.encode(&FilterRequest {
                shape: ShapeRef::Named("amr".into()),
                model: "kinematic_unicycle".into(),
                state: vec![x, y, t % std::f64::consts::TAU],
                u_nom: vec![0.8, 0.3],
                params: None,
                reply: None,
            })
        })
        .collect();
    // One robot name: its own entry is skipped, so it meets no peers.
    let robots: usize = std::env::args().nth(1).map_or(Ok(1), |a| a.parse())?;
    let names: Vec<String> = (0..robots.max(1)).map(|k| format!("r{k}")).collect();
    let fleet = polycbf_server::fleet::Fleet::default();
    let rounds = 200;
    let mut failed = 0;
    let start = Instant::now();
    for _ in 0..rounds {
        for (k, p) in payloads.iter().enumerate() {
            let name = &names[k % names.len()];
            if handle_filter(&store, &fleet, "warehouse", name, Format::Postcard, p).is_err() {
                failed += 1;
            }
        }
    }
    let per = start.elapsed().as_secs_f64() * 1e6 / (rounds * payloads.len()) as f64;
    println!("{per:.2} µs per request (decode, filter, encode); {failed} refused");
    Ok(())
}
