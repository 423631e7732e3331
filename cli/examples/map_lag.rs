//! How long a map write acknowledged by one replica takes to be served by the other: map
//! `M` is written on one session (replica a's side) and every server's `status` is read
//! on another (replica b's side) until each replica but the one that acknowledged the
//! write reports `M` at the acknowledged version or later.
//!
//! `cargo run --release -p polycbf-cli --example map_lag -- [--writes 100 | --seconds S]
//! [--interval-ms 50] [--map lag] [--a ENDPOINTS] [--b ENDPOINTS] [--mode client|peer]
//! [--json]`
//!
//! Each write is a small `upsert` on `admin/maps/{M}` (the first creates the map); the
//! replica that acknowledged it is the one the writing session's `status` reaches just
//! before (`Reply::replier_id` is unstable in Zenoh 1.10), which every poll checks: it
//! must already show the write (`writer_behind` counts the polls where it did not). While a write is pending, `status`
//! goes to every server (`QueryTarget::All`, no consolidation) every `--poll-ms`; a write's
//! lag runs from its ack's arrival to the arrival of the status reply that shows it
//! served by the other replica (resolution: one status round trip, about 0.3 ms here).
//! A write acknowledged or pending while no other replica answered `status` (one was
//! down) is counted apart as an outage write. At the end the example waits up to
//! `--settle-s` for pending writes and reports whether every replica holds the same final
//! version, and the last acknowledged one or later: no acknowledged write lost.
//!
//! It also counts the writes each replica applied itself (its `maps_sent`): with a
//! session attached to a replica that is a Zenoh router, a `BestMatching` get reaches one
//! complete queryable in each of that router's regions (Zenoh 1.10's routing), so both
//! replicas would apply the write and the lag measured would not be replication's.
//!
//! The sessions listen nowhere, scouting (multicast and gossip) is off; the endpoints
//! default to the site router of the two-replica deployment (`config/router.json5`).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Parser, ValueEnum};
use polycbf_proto::{
    version_attachment, Format, Keys, MapAck, MapUpdate, ObstacleSpec, StatusReply, DEFAULT_PREFIX,
};
use serde::Serialize;
use tokio::sync::Notify;
use zenoh::bytes::Encoding;
use zenoh::query::{ConsolidationMode, QueryTarget};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Mode {
    /// A client of the first endpoint that answers (`config/robot-client.json5`).
    Client,
    /// A peer connected to every endpoint.
    Peer,
}

/// Map write replication lag between two replicas.
#[derive(Debug, Parser)]
struct Args {
    /// The map written (created by the first write).
    #[arg(long, default_value = "lag")]
    map: String,
    /// Writes to make.
    #[arg(long, default_value_t = 100)]
    writes: usize,
    /// Write for this long instead of a count, s.
    #[arg(long)]
    seconds: Option<f64>,
    /// From one write's start to the next's, ms.
    #[arg(long, default_value_t = 50.0)]
    interval_ms: f64,
    /// From one status poll's start to the next's while a write is pending, ms.
    #[arg(long, default_value_t = 1.0)]
    poll_ms: f64,
    /// How long to wait for pending writes after the last, s.
    #[arg(long, default_value_t = 10.0)]
    settle_s: f64,
    /// The writing session's connect endpoints (comma-separated): replica a's side.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    a: String,
    /// The polling session's connect endpoints: replica b's side.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    b: String,
    /// The sessions' Zenoh mode.
    #[arg(long, value_enum, default_value_t = Mode::Client)]
    mode: Mode,
    /// Key expression prefix of the service.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    prefix: String,
    /// Print the result as one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// A session connecting to `endpoints` (comma-separated), listening nowhere, scouting off.
async fn open(endpoints: &str, mode: Mode) -> anyhow::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    let list: Vec<&str> = endpoints.split(',').filter(|e| !e.is_empty()).collect();
    let mode = match mode {
        Mode::Client => "\"client\"",
        Mode::Peer => "\"peer\"",
    };
    for (key, value) in [
        ("mode", mode.to_string()),
        ("connect/endpoints", serde_json::to_string(&list)?),
        ("listen/endpoints", "[]".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("scouting/gossip/enabled", "false".to_string()),
    ] {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow::anyhow!("Zenoh config {key} = {value}: {e}"))?;
    }
    zenoh::open(c)
        .await
        .map_err(|e| anyhow::anyhow!("opening a session to {endpoints}: {e}"))
}

/// One write of the run, acknowledged.
#[derive(Debug, Clone)]
struct Write {
    version: u64,
    /// The replica that acknowledged it.
    writer: String,
    acked: Instant,
    /// Whether a poll found no other replica while it was pending.
    outage: bool,
}

/// What the writer hands the poller, and what the poller found.
#[derive(Debug, Default)]
struct Shared {
    pending: Vec<Write>,
    /// Lags of the writes served by the other replica, ms, with their outage flag.
    lags: Vec<(f64, bool)>,
    polls: u64,
    /// Polls in which the replica taken for a write's writer did not show it: the write
    /// went elsewhere than the writer's `status`.
    writer_behind: u64,
    done: bool,
}

/// Every server's `status`, each reply with its arrival: a query to every queryable,
/// no consolidation, bounded by `timeout`.
async fn statuses(
    session: &zenoh::Session,
    keys: &Keys,
    timeout: Duration,
) -> Vec<(StatusReply, Instant)> {
    let Ok(replies) = session
        .get(keys.status())
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .encoding(Encoding::from(Format::Postcard.encoding()))
        .attachment(version_attachment())
        .timeout(timeout)
        .await
    else {
        return Vec::new();
    };
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        let at = Instant::now();
        if let Ok(sample) = reply.result() {
            if let Ok(s) =
                Format::Postcard.decode_reply::<StatusReply>(&sample.payload().to_bytes())
            {
                out.push((s, at));
            }
        }
    }
    out
}

/// Each server's count of map records it published: one per write it applied itself.
fn maps_sent(all: &[(StatusReply, Instant)]) -> BTreeMap<String, u64> {
    (all.iter())
        .map(|(r, _)| (r.replica.clone(), r.replication.maps_sent))
        .collect()
}

fn version_of(status: &StatusReply, map: &str) -> Option<u64> {
    (status.maps.iter())
        .find(|m| m.map == map)
        .map(|m| m.version)
}

/// Polls every server while a write is pending, and resolves the pending writes.
async fn poll(
    session: zenoh::Session,
    keys: Keys,
    map: String,
    period: Duration,
    shared: Arc<Mutex<Shared>>,
    wake: Arc<Notify>,
) {
    loop {
        let (empty, done) = {
            let s = shared.lock().unwrap();
            (s.pending.is_empty(), s.done)
        };
        if empty {
            if done {
                return;
            }
            // The writer notifies after each ack; the timeout bounds a missed wake-up.
            let _ = tokio::time::timeout(Duration::from_millis(50), wake.notified()).await;
            continue;
        }
        let started = tokio::time::Instant::now();
        let replies = statuses(&session, &keys, Duration::from_millis(500)).await;
        resolve(&mut shared.lock().unwrap(), &replies, &map);
        tokio::time::sleep_until(started + period).await;
    }
}

/// Resolves the pending writes of `s` that `replies` show served by every other replica.
fn resolve(s: &mut Shared, replies: &[(StatusReply, Instant)], map: &str) {
    s.polls += 1;
    let pending = std::mem::take(&mut s.pending);
    for mut w in pending {
        // The writer acknowledged after applying: it must show the write.
        let by_writer = replies.iter().find(|(r, _)| r.replica == w.writer);
        if by_writer.is_some_and(|(r, _)| version_of(r, map) < Some(w.version)) {
            s.writer_behind += 1;
        }
        let others: Vec<&(StatusReply, Instant)> = replies
            .iter()
            .filter(|(r, _)| r.replica != w.writer)
            .collect();
        if others.is_empty() {
            w.outage = true;
            s.pending.push(w);
            continue;
        }
        let served = (others.iter()).all(|(r, _)| version_of(r, map) >= Some(w.version));
        if served {
            let at = others.iter().map(|(_, at)| *at).max().expect("others");
            let lag = at.saturating_duration_since(w.acked).as_secs_f64() * 1e3;
            s.lags.push((lag, w.outage));
        } else {
            s.pending.push(w);
        }
    }
}

/// The `q` quantile of sorted `v`, ms (NaN for none).
fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() as f64 * q) as usize).min(v.len() - 1)]
}

#[derive(Debug, Serialize)]
struct Lags {
    count: usize,
    p50_ms: f64,
    p90_ms: f64,
    p99_ms: f64,
    max_ms: f64,
}

impl Lags {
    fn of(mut v: Vec<f64>) -> Self {
        v.sort_by(f64::total_cmp);
        Lags {
            count: v.len(),
            p50_ms: quantile(&v, 0.5),
            p90_ms: quantile(&v, 0.9),
            p99_ms: quantile(&v, 0.99),
            max_ms: v.last().copied().unwrap_or(f64::NAN),
        }
    }
}

#[derive(Debug, Serialize)]
struct Outcome {
    map: String,
    writes_sent: usize,
    writes_acked: usize,
    write_errors: usize,
    /// Replicas that acknowledged writes, with how many.
    writers: BTreeMap<String, usize>,
    /// Map writes each replica applied itself during the run (its `maps_sent`), any map.
    applied: BTreeMap<String, u64>,
    /// Writes applied, over writes sent: 1 when each write lands on one replica; more
    /// when a query reaches several (Zenoh routes a `BestMatching` query to one complete
    /// queryable in each of a router's regions).
    applied_per_write: f64,
    ack: Lags,
    /// Every write served by the other replica.
    lag: Lags,
    /// The writes with both replicas up throughout.
    lag_both_up: Lags,
    /// The writes acknowledged or pending while the other replica was down.
    lag_outage: Lags,
    /// Writes never served by the other replica within the settle time.
    unserved: usize,
    polls: u64,
    /// Polls in which the replica taken for a write's writer did not yet show the write
    /// (0 when the writer is identified right).
    writer_behind: u64,
    last_acked_version: u64,
    /// Each replica's final version of the map.
    final_versions: BTreeMap<String, Option<u64>>,
    /// Two replicas or more answered, all at one version of the map.
    same_final_version: bool,
    /// Every replica that answered holds the last acknowledged version or a later one
    /// (later: a write whose ack was lost landed).
    no_acked_write_lost: bool,
    first_error: Option<String>,
}

/// The replica a query of `session` reaches (`BestMatching`, as a write's): the one that
/// answers its `status`.
async fn nearest(session: &zenoh::Session, keys: &Keys) -> anyhow::Result<String> {
    let replies = session
        .get(keys.status())
        .encoding(Encoding::from(Format::Postcard.encoding()))
        .attachment(version_attachment())
        .timeout(Duration::from_secs(2))
        .await
        .map_err(|e| anyhow::anyhow!("status: {e}"))?;
    let reply = replies
        .recv_async()
        .await
        .map_err(|_| anyhow::anyhow!("status: no reply"))?;
    let sample = reply.result().map_err(|e| {
        anyhow::anyhow!(
            "status: {}",
            String::from_utf8_lossy(&e.payload().to_bytes())
        )
    })?;
    let status: StatusReply = Format::Postcard
        .decode_reply(&sample.payload().to_bytes())
        .map_err(|e| anyhow::anyhow!("status: {}", e.message))?;
    Ok(status.replica)
}

/// One write: `update` on `admin/maps/{map}`, and its ack.
async fn write(
    session: &zenoh::Session,
    keys: &Keys,
    map: &str,
    update: &MapUpdate,
) -> anyhow::Result<MapAck> {
    let key = keys.map_write(map);
    let replies = session
        .get(&key)
        .payload(Format::Postcard.encode(update))
        .encoding(Encoding::from(Format::Postcard.encoding()))
        .attachment(version_attachment())
        .timeout(Duration::from_secs(5))
        .await
        .map_err(|e| anyhow::anyhow!("{key}: {e}"))?;
    let reply = replies
        .recv_async()
        .await
        .map_err(|_| anyhow::anyhow!("{key}: no reply"))?;
    match reply.result() {
        Ok(sample) => Format::Postcard
            .decode_reply(&sample.payload().to_bytes())
            .map_err(|e| anyhow::anyhow!("{key}: {}", e.message)),
        Err(e) => anyhow::bail!(
            "{key}: {}",
            String::from_utf8_lossy(&e.payload().to_bytes())
        ),
    }
}

/// The `i`th write's obstacle: a 0.1 m square somewhere new on a 1 × 1 m patch.
fn square(i: usize) -> ObstacleSpec {
    let (x, y) = ((i % 10) as f64 * 0.1, ((i / 10) % 10) as f64 * 0.1);
    ObstacleSpec {
        id: "lag".into(),
        vertices: vec![[x, y], [x + 0.1, y], [x + 0.1, y + 0.1], [x, y + 0.1]].into(),
    }
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let keys = Keys::new(&args.prefix);
    let a = open(&args.a, args.mode).await?;
    let b = open(&args.b, args.mode).await?;
    // Both sides answer before the first write.
    let ready = Instant::now();
    let sent_before = loop {
        let all = statuses(&b, &keys, Duration::from_millis(500)).await;
        if all.len() >= 2 {
            break maps_sent(&all);
        }
        anyhow::ensure!(
            ready.elapsed() < Duration::from_secs(10),
            "two servers did not answer status within 10 s"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let shared = Arc::new(Mutex::new(Shared::default()));
    let wake = Arc::new(Notify::new());
    let poller = tokio::spawn(poll(
        b.clone(),
        keys.clone(),
        args.map.clone(),
        Duration::from_secs_f64(args.poll_ms.max(0.0) / 1e3),
        shared.clone(),
        wake.clone(),
    ));

    let interval = Duration::from_secs_f64(args.interval_ms.max(0.0) / 1e3);
    let until = args
        .seconds
        .map(|s| Instant::now() + Duration::from_secs_f64(s));
    let (mut sent, mut errors, mut acks, mut last_version) = (0, 0, Vec::new(), 0);
    let mut writers: BTreeMap<String, usize> = BTreeMap::new();
    let mut first_error = None;
    let start = tokio::time::Instant::now();
    loop {
        let more = match until {
            Some(t) => Instant::now() < t,
            None => sent < args.writes,
        };
        if !more {
            break;
        }
        let update = if sent == 0 {
            MapUpdate {
                obstacles: Some(vec![square(0)]),
                ..MapUpdate::default()
            }
        } else {
            MapUpdate {
                upsert: Some(vec![square(sent)]),
                ..MapUpdate::default()
            }
        };
        // Zenoh 1.10's `Reply::replier_id` is unstable: the writer is the replica the
        // same session's `status` reaches just before, checked by each poll after.
        let writer = nearest(&a, &keys).await;
        let t = Instant::now();
        let written = write(&a, &keys, &args.map, &update).await;
        match writer.and_then(|w| written.map(|ack| (ack, w))) {
            Ok((ack, writer)) => {
                let acked = Instant::now();
                acks.push(acked.duration_since(t).as_secs_f64() * 1e3);
                last_version = last_version.max(ack.version);
                *writers.entry(writer.clone()).or_default() += 1;
                shared.lock().unwrap().pending.push(Write {
                    version: ack.version,
                    writer,
                    acked,
                    outage: false,
                });
                wake.notify_one();
            }
            Err(e) => {
                errors += 1;
                first_error.get_or_insert_with(|| e.to_string());
            }
        }
        sent += 1;
        tokio::time::sleep_until(start + interval * sent as u32).await;
    }

    let settle = Instant::now() + Duration::from_secs_f64(args.settle_s.max(0.0));
    while !shared.lock().unwrap().pending.is_empty() && Instant::now() < settle {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    shared.lock().unwrap().done = true;
    let unserved = std::mem::take(&mut shared.lock().unwrap().pending).len();
    wake.notify_one();
    poller.await.context("the poller")?;

    let last = statuses(&b, &keys, Duration::from_secs(2)).await;
    let finals: BTreeMap<String, Option<u64>> = (last.iter())
        .map(|(r, _)| (r.replica.clone(), version_of(r, &args.map)))
        .collect();
    // Each replica's own writes meanwhile (a replica that restarted: since its start).
    let applied: BTreeMap<String, u64> = (maps_sent(&last).into_iter())
        .map(|(zid, n)| {
            let before = sent_before.get(&zid).copied().unwrap_or(0);
            (zid, n.saturating_sub(before))
        })
        .collect();
    let s = shared.lock().unwrap();
    let lags = |pick: fn(bool) -> bool| {
        Lags::of(
            (s.lags.iter())
                .filter(|(_, o)| pick(*o))
                .map(|(l, _)| *l)
                .collect(),
        )
    };
    let first = finals.values().next().copied().flatten();
    let outcome = Outcome {
        map: args.map.clone(),
        writes_sent: sent,
        writes_acked: acks.len(),
        write_errors: errors,
        writers,
        applied_per_write: applied.values().sum::<u64>() as f64 / sent.max(1) as f64,
        applied,
        ack: Lags::of(acks),
        lag: lags(|_| true),
        lag_both_up: lags(|o| !o),
        lag_outage: lags(|o| o),
        unserved,
        polls: s.polls,
        writer_behind: s.writer_behind,
        last_acked_version: last_version,
        same_final_version: finals.len() >= 2
            && first.is_some()
            && finals.values().all(|v| *v == first),
        no_acked_write_lost: !finals.is_empty()
            && finals.values().all(|v| *v >= Some(last_version)),
        final_versions: finals,
        first_error,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&outcome)?);
        return Ok(());
    }
    let line = |label: &str, l: &Lags| {
        println!(
            "{label}: {} writes, p50 {:.2} ms, p90 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            l.count, l.p50_ms, l.p90_ms, l.p99_ms, l.max_ms
        )
    };
    println!(
        "map {:?}: {} writes sent, {} acknowledged ({} errors{}), by {:?}",
        outcome.map,
        outcome.writes_sent,
        outcome.writes_acked,
        outcome.write_errors,
        outcome
            .first_error
            .as_ref()
            .map_or(String::new(), |e| format!(", first: {e}")),
        outcome.writers
    );
    println!(
        "applied by {:?}: {:.2} applications a write{}",
        outcome.applied,
        outcome.applied_per_write,
        if outcome.applied_per_write > 1.05 {
            " (writes reach more than one replica: the lag is not replication's)"
        } else {
            ""
        }
    );
    line("ack", &outcome.ack);
    line("lag, written on one, served by the other", &outcome.lag);
    line("  both replicas up", &outcome.lag_both_up);
    line("  the other replica down meanwhile", &outcome.lag_outage);
    println!(
        "{} writes unserved by the other after {} s; {} status polls ({} with the writer behind)",
        outcome.unserved, args.settle_s, outcome.polls, outcome.writer_behind
    );
    println!(
        "final versions {:?}, last acknowledged {}: {}, {}",
        outcome.final_versions,
        outcome.last_acked_version,
        if outcome.same_final_version {
            "the same on every replica"
        } else {
            "NOT the same on every replica"
        },
        if outcome.no_acked_write_lost {
            "no acknowledged write lost"
        } else {
            "an ACKNOWLEDGED WRITE IS MISSING"
        }
    );
    Ok(())
}
