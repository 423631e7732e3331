//! Queries per second and latency of the filter service against a bare echo queryable
//! with the same request and reply sizes and the same key shape, in the same run, over
//! tcp loopback.
//!
//! `cargo run --release -p polycbf-server --example throughput -- [IN_FLIGHT] [SECONDS] [MODEL]`
//! (defaults 256, 5, `unicycle`; or `kinematic_unicycle`). The requests are a triangle
//! robot at 512 poses in the demo warehouse's free space. The server (two workers) and
//! the echo share one Zenoh session in this process; the load comes from a second
//! session connected over loopback. SECONDS is each target's total, taken in four rounds
//! that alternate between the two (filter, echo, echo, filter, ...).

/// Many small allocations per request on every worker: mimalloc keeps them cheap.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use polycbf_core::{signed_distance, ConvexPolygon, Pose, SdOptions};
use polycbf_proto::ConnectArgs;
use polycbf_proto::{version_attachment, FilterRequest, Format, Keys, ShapeRef};
use polycbf_server::{start, ServerConfig};
use zenoh::bytes::Encoding;
use zenoh::Wait;

struct Outcome {
    ok: u64,
    failed: u64,
    latency: Histogram<u64>,
    seconds: f64,
}

async fn load(
    session: &zenoh::Session,
    key: &str,
    payloads: Arc<Vec<Vec<u8>>>,
    in_flight: usize,
    seconds: f64,
) -> Outcome {
    let stop = Instant::now() + Duration::from_secs_f64(seconds);
    let failed = Arc::new(AtomicU64::new(0));
    let start = Instant::now();
    let mut tasks = Vec::new();
    for t in 0..in_flight {
        let session = session.clone();
        let key = key.to_string();
        let payloads = Arc::clone(&payloads);
        let failed = Arc::clone(&failed);
        tasks.push(tokio::spawn(async move {
            let mut h = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).unwrap();
            let mut ok = 0u64;
            let mut i = t;
            while Instant::now() < stop {
                let sent = Instant::now();
                let replies = session
                    .get(&key)
                    .payload(payloads[i % payloads.len()].clone())
                    .encoding(Encoding::from(Format::Postcard.encoding()))
                    .attachment(version_attachment())
                    .timeout(Duration::from_secs(5))
                    .await
                    .unwrap();
                match replies.recv_async().await {
                    Ok(r) if r.result().is_ok() => {
                        ok += 1;
                        let _ = h.record(sent.elapsed().as_micros().max(1) as u64);
                    }
                    _ => {
                        failed.fetch_add(1, Ordering::Relaxed);
                    }
                }
                i += in_flight;
            }
            (ok, h)
        }));
    }
    let mut latency = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).unwrap();
    let mut ok = 0;
    for t in tasks {
        let (n, h) = t.await.unwrap();
        ok += n;
        latency.add(h).unwrap();
    }
    Outcome {
        ok,
        failed: failed.load(Ordering::Relaxed),
        latency,
        seconds: start.elapsed().as_secs_f64(),
    }
}

impl Outcome {
    fn empty() -> Self {
        Self {
            ok: 0,
            failed: 0,
            latency: Histogram::new_with_bounds(1, 60_000_000, 3).unwrap(),
            seconds: 0.0,
        }
    }

    fn add(&mut self, other: Outcome) {
        self.ok += other.ok;
        self.failed += other.failed;
        self.latency.add(other.latency).unwrap();
        self.seconds += other.seconds;
    }
}

/// Rounds per target: the load alternates between them.
const ROUNDS: usize = 4;

fn row(name: &str, o: &Outcome) -> String {
    let ms = |q: f64| o.latency.value_at_quantile(q) as f64 / 1000.0;
    format!(
        "| {name} | {:.0} | {:.2} | {:.2} | {:.2} | {:.1} | {} |",
        o.ok as f64 / o.seconds,
        ms(0.5),
        ms(0.9),
        ms(0.99),
        o.latency.max() as f64 / 1000.0,
        o.failed
    )
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let in_flight: usize = args.next().map_or(Ok(256), |a| a.parse())?;
    let seconds: f64 = args.next().map_or(Ok(5.0), |a| a.parse())?;
    let model = args.next().unwrap_or_else(|| "unicycle".into());
    anyhow::ensure!(
        model == "unicycle" || model == "kinematic_unicycle",
        "MODEL is unicycle or kinematic_unicycle"
    );
    let dir = std::env::temp_dir().join(format!("polycbf-throughput-{}", std::process::id()));
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let server = start(ServerConfig::new(
        ConnectArgs::listen_on(&endpoint).to_config()?,
        dir.clone(),
    ))
    .await?;

    // Requests: a triangle robot at spread-out poses in the demo warehouse's free space
    // (at least 0.3 m from every obstacle, as a fleet in service would be).
    let map: polycbf_proto::MapUpdate = serde_json::from_str(polycbf_server::DEMO_MAP)?;
    let obstacles: Vec<ConvexPolygon> = map
        .obstacles
        .iter()
        .flatten()
        .map(|o| ConvexPolygon::new(o.vertices.plane().unwrap_or_default()))
        .collect::<Result<_, _>>()?;
    let shapes = map.shapes.unwrap_or_default();
    let tri = ConvexPolygon::new(shapes["tri"].plane().unwrap_or_default())?;
    let free = |x: f64, y: f64, theta: f64| {
        obstacles.iter().all(|o| {
            signed_distance(&tri, Pose::new(x, y, theta), o, &SdOptions::default())
                .is_ok_and(|s| s.sd > 0.3)
        })
    };
    let payloads: Vec<Vec<u8>> = (0..)
        .map(|k| k as f64 * 0.37)
        .map(|t| {
            (
                1.0 + (t * 7.1) % 22.0,
                1.0 + (t * 3.3) % 14.0,
                t % std::f64::consts::TAU,
            )
        })
        .filter(|&(x, y, theta)| free(x, y, theta))
        .take(512)
        .map(|(x, y, theta)| {
            let request = FilterRequest {
                shape: ShapeRef::Named("tri".into()),
                model: model.clone(),
                state: if model == "unicycle" {
                    vec![x, y, theta, 0.8]
                } else {
                    vec![x, y, theta]
                },
                u_nom: if model == "unicycle" {
                    vec![0.2, 0.5]
                } else {
                    vec![0.8, 0.2]
                },
                params: None,
                reply: None,
            };
            Format::Postcard.encode(&request)
        })
        .collect();
    let payloads = Arc::new(payloads);

    let client = zenoh::open(ConnectArgs::connect_to(&endpoint).to_config()?)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let keys = Keys::default();
    let filter_key = keys.filter("warehouse", "bench");

    // The echo answers with a payload as large as a typical filter reply, on a key of the
    // filter's shape (`{prefix}/echo/{map}/{robot}` under a `*/*` queryable), so that both
    // pay Zenoh the same key matching: a wildcard match costs the echo about a fifth of
    // its queries/s against an exact key here.
    let sample = client
        .get(&filter_key)
        .payload(payloads[0].clone())
        .encoding(Encoding::from(Format::Postcard.encoding()))
        .attachment(version_attachment())
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .recv_async()
        .await
        .map_err(|e| anyhow::anyhow!("no reply from the filter: {e}"))?;
    let reply_size = sample
        .result()
        .map_err(|e| anyhow::anyhow!("filter failed: {:?}", e.payload().try_to_string()))?
        .payload()
        .len();
    // It attaches the protocol version to its replies, as the filter does.
    let echo_key = format!("{}/echo/warehouse/bench", keys.prefix());
    let echo_reply = vec![0u8; reply_size];
    let version = zenoh::bytes::ZBytes::from(version_attachment());
    let _echo = server
        .session()
        .declare_queryable(format!("{}/echo/*/*", keys.prefix()))
        .complete(true)
        .callback(move |q| {
            let _ = q
                .reply(q.key_expr().clone(), echo_reply.clone())
                .attachment(version.clone())
                .wait();
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;

    println!(
        "{in_flight} requests in flight, {seconds} s each, request {} B, reply {reply_size} B",
        payloads[0].len()
    );
    // Rounds alternate filter, echo, echo, filter, ... so that drift in the machine's
    // speed over the run falls on both alike.
    let mut filter = Outcome::empty();
    let mut echo = Outcome::empty();
    for round in 0..ROUNDS {
        for target in [round % 2, 1 - round % 2] {
            let (key, total) = if target == 0 {
                (&filter_key, &mut filter)
            } else {
                (&echo_key, &mut echo)
            };
            let o = load(
                &client,
                key,
                Arc::clone(&payloads),
                in_flight,
                seconds / ROUNDS as f64,
            )
            .await;
            total.add(o);
        }
    }
    if std::env::var_os("POLYCBF_STATUS").is_some() {
        let st = load(
            &client,
            &keys.status(),
            Arc::new(vec![Vec::new()]),
            in_flight,
            seconds,
        )
        .await;
        println!("{}", row("status", &st));
    }
    println!("| target | queries/s | p50 ms | p90 ms | p99 ms | max ms | failed |");
    println!("|---|---|---|---|---|---|---|");
    println!("{}", row("filter", &filter));
    println!("{}", row("echo", &echo));
    println!(
        "filter / echo = {:.2}",
        (filter.ok as f64 / filter.seconds) / (echo.ok as f64 / echo.seconds)
    );
    client.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    server.stop().await?;
    let _ = std::fs::remove_dir_all(dir);
    Ok(())
}
