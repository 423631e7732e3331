//! What one filter request costs on the server, without Zenoh: decode, filter, encode,
//! for a kinematic unicycle (`amr`) at poses in the demo warehouse's free space.
//!
//! `cargo run --release -p polycbf-server --example filter_cost -- [ROBOTS]`: with
//! ROBOTS = 1 (the default) 512 robots at as many poses, each seeing the map only
//! (`peers: false`); with ROBOTS > 1 that many robots, each at a pose of its own (so that
//! its state stays plausible round after round), meeting the others' fleet entries as
//! peers. Refused requests are counted and printed: a figure is a filter's only if none
//! is.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::time::Instant;

use polycbf_proto::{FilterRequest, Format, ParamsPatch, ShapeRef};
use polycbf_server::service::handle_filter;
use polycbf_server::store::MapStore;

fn main() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let store = MapStore::open(dir.path())?;
    polycbf_server::seed_demo(&store)?;
    let robots: usize = std::env::args().nth(1).map_or(Ok(1), |a| a.parse())?;
    let peers = robots > 1;
    let count = if peers { robots.min(512) } else { 512 };
    let payloads: Vec<Vec<u8>> = (0..count)
        .map(|k| {
            let t = k as f64 * 0.37;
            // The aisles: y in {1.6, 5.5, 9.5, 13.6}, x along them.
            let y = [1.6, 5.5, 9.5, 13.6][k % 4] + 0.3 * (t * 1.7).sin();
            // Many robots stand evenly along the aisles, apart; one robot's poses wander.
            let x = if peers {
                1.5 + (k / 4) as f64 * 21.0 / count.div_ceil(4) as f64
            } else {
                1.5 + (t * 7.1) % 21.0
            };
            Format::Postcard.encode(&FilterRequest {
                shape: ShapeRef::Named("amr".into()),
                model: "kinematic_unicycle".into(),
                state: vec![x, y, t % std::f64::consts::TAU],
                u_nom: vec![0.8, 0.3],
                params: (!peers).then(|| ParamsPatch {
                    peers: Some(false),
                    ..ParamsPatch::default()
                }),
                reply: None,
            })
        })
        .collect();
    let names: Vec<String> = (0..count).map(|k| format!("r{k}")).collect();
    let fleet = polycbf_server::fleet::Fleet::default();
    let rounds = 200;
    let mut failed = 0;
    let start = Instant::now();
    for _ in 0..rounds {
        for (name, p) in names.iter().zip(&payloads) {
            if handle_filter(&store, &fleet, "warehouse", name, Format::Postcard, p).is_err() {
                failed += 1;
            }
        }
    }
    let per = start.elapsed().as_secs_f64() * 1e6 / (rounds * payloads.len()) as f64;
    println!("{per:.2} µs per request (decode, filter, encode); {failed} refused");
    Ok(())
}
