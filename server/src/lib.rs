//! The polycbf safety service over Zenoh.
//!
//! A server holds obstacle maps and answers, per robot, the safety-filtered control,
//! the barrier values and their gradients. Queryables (see [`polycbf_proto::keys`]):
//! `{prefix}/maps/*`, `{prefix}/filter/*/*`, `{prefix}/batch/*`, `{prefix}/status`.
//!
//! Zenoh's callbacks parse the key and enqueue the query; a pool of worker threads, one
//! per core, decodes, computes and replies. The queue is bounded
//! ([`ServerConfig::queue_capacity`]): a query that finds it full is refused at once with
//! `overloaded`, and one that waited longer than [`ServerConfig::deadline`] is refused with
//! `deadline_exceeded` instead of being computed late. `status` is answered on Zenoh's
//! thread. With [`ServerConfig::inline_work`] above 0 (it is 0 by default), so is a filter
//! of one robot while the queue is empty, if its payload is at most
//! [`INLINE_PAYLOAD_BYTES`] and its work, counted once it is decoded, resolved and its
//! neighbours found, at most that allowance (e.g. [`INLINE_WORK`]): it saves the two
//! thread switches to a worker and back, but the queries of one client session arrive on
//! one link, and computed there they run one at a time on its receiving thread; handed to
//! the workers they run on every core. Back to back from one session the workers served
//! 1.5–1.9 times as many filters (`docs/benchmarks.md`, "Where a filter's time goes"), so
//! the hand-off is the default. Over the allowance, the filter goes to a worker as
//! prepared; batches, map writes and reads and fleet reads always do, so a large or slow
//! request never holds Zenoh's threads. [`phases`] times where a filter's time goes.
#![warn(missing_docs)]

pub mod agents;
mod dispatch;
pub mod fleet;
pub mod hedge;
pub mod phases;
pub mod presence;
pub mod refusal;
pub mod replica;
pub mod service;
pub mod shard;
pub mod store;

use std::future::Future;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Context;
use crossbeam_channel::{bounded, Sender};
use hdrhistogram::Histogram;
use polycbf_proto::limits::MAX_MESSAGE_BYTES;
use polycbf_proto::{
    attachment_of, ErrorBody, ErrorReply, Format, Keys, LatencySummary, MapUpdate, Route,
    OLDEST_PROTOCOL_VERSION, PROTOCOL_VERSION,
};
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};
use zenoh::Wait;

use crate::dispatch::{enqueue, worker};
use crate::store::MapStore;

/// The demo map, seeded into an empty data directory.
pub const DEMO_MAP: &str = include_str!("../../scenarios/maps/warehouse.json");
/// Its name.
pub const DEMO_MAP_NAME: &str = "warehouse";

/// How a server runs.
#[derive(Debug)]
pub struct ServerConfig {
    /// The Zenoh session's config (see [`polycbf_proto::ConnectArgs`]).
    pub zenoh: zenoh::Config,
    /// Where maps are stored.
    pub data_dir: PathBuf,
    /// Key prefix.
    pub prefix: String,
    /// Store the demo map when the data directory holds none.
    pub seed_demo: bool,
    /// Worker threads (default: one per core).
    pub workers: usize,
    /// Queries waiting for a worker before new ones are refused (default 4096).
    pub queue_capacity: usize,
    /// Longest a query may wait in the queue (default 1 s).
    pub deadline: Duration,
    /// Threads a batch is split across (default twice the cores), in chunks handed out
    /// one at a time and hedged ([`hedge::map_chunks`]). A thread that wakes late leaves
    /// its share to the others: with one per core, about one batch in fifty here took as
    /// long as on one core. The p99 of a 1,000-robot batch was 3.2–4.6 ms on 2 threads
    /// and 2.8–3.6 ms (once 4.5) on 4, in eight runs each of `polycbf-client`'s
    /// `--example batch_cost`, before the hedging.
    pub batch_threads: usize,
    /// The most work, in the budget's units, of a filter computed on Zenoh's own thread
    /// rather than a worker's (default 0: every filter goes to a worker; see the crate
    /// docs for why, and [`INLINE_WORK`] for an allowance that keeps inline work small).
    pub inline_work: usize,
    /// Time every filter's phases ([`phases`]), read with [`RunningServer::phases`]
    /// (default off).
    pub time_phases: bool,
    /// The maps served (default every map; see [`shard`]).
    pub serves: shard::Serves,
}

/// An allowance for [`ServerConfig::inline_work`], in the budget's units (about a
/// nanosecond of one core each): 1/2,000 of
/// [`MAX_REQUEST_WORK`](polycbf_proto::limits::MAX_REQUEST_WORK), so 50 µs of one core at
/// the worst the units were calibrated at (`service/budget.rs`). A robot among a crowd of
/// 256 in the demo warehouse counts 31,000 on average, and such a request took 29–36 µs
/// decode to encode on the idle machine (`docs/benchmarks.md`, `filter_cost -- 64`): a
/// crowd is inline, a robot among dozens of obstacle parts in reach is not.
pub const INLINE_WORK: usize = 50_000;

/// The largest filter payload Zenoh's thread decodes itself, bytes: a request with an
/// inline shape of 64 vertices in JSON is about 3 kB. A larger one goes to a worker
/// undecoded.
pub const INLINE_PAYLOAD_BYTES: usize = 8 << 10;

impl ServerConfig {
    /// Defaults around a Zenoh config.
    pub fn new(zenoh: zenoh::Config, data_dir: PathBuf) -> Self {
        Self {
            zenoh,
            data_dir,
            prefix: polycbf_proto::DEFAULT_PREFIX.to_string(),
            seed_demo: true,
            workers: cores(),
            queue_capacity: 4096,
            deadline: Duration::from_secs(1),
            batch_threads: 2 * cores(),
            inline_work: 0,
            time_phases: false,
            serves: shard::Serves::default(),
        }
    }
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(2, |n| n.get())
}

#[derive(Debug)]
struct Stats {
    started: Instant,
    requests: AtomicU64,
    errors: AtomicU64,
    refused: AtomicU64,
    /// Filters answered on Zenoh's thread, and by a worker.
    inline_filters: AtomicU64,
    worker_filters: AtomicU64,
    latency_us: Mutex<Histogram<u64>>,
    phases: phases::PhaseStats,
}

impl Stats {
    fn new() -> Self {
        Self {
            started: Instant::now(),
            requests: AtomicU64::new(0),
            errors: AtomicU64::new(0),
            refused: AtomicU64::new(0),
            inline_filters: AtomicU64::new(0),
            worker_filters: AtomicU64::new(0),
            latency_us: Mutex::new(
                Histogram::new_with_bounds(1, 60_000_000, 3).expect("valid bounds"),
            ),
            phases: phases::PhaseStats::default(),
        }
    }

    fn record(&self, received: Instant, ok: bool) {
        self.requests.fetch_add(1, Ordering::Relaxed);
        if !ok {
            self.errors.fetch_add(1, Ordering::Relaxed);
        }
        let us = received.elapsed().as_micros().clamp(1, 60_000_000) as u64;
        let _ = self.latency_us.lock().expect("stats lock").record(us);
    }

    fn summary(&self) -> LatencySummary {
        let h = self.latency_us.lock().expect("stats lock");
        LatencySummary {
            count: h.len(),
            p50: h.value_at_quantile(0.5) as f64,
            p90: h.value_at_quantile(0.9) as f64,
            p99: h.value_at_quantile(0.99) as f64,
            max: h.max() as f64,
        }
    }
}

/// A query waiting in the queue for a worker, with what was read of it on arrival.
struct QueuedQuery {
    query: Query,
    route: Route,
    received: Instant,
    /// Its phases so far.
    clock: phases::Clock,
    /// A filter whose first phase ran on Zenoh's thread, over the inline allowance.
    prepared: Option<dispatch::Started>,
}

/// What every worker and callback of a running server shares: the maps, the fleet, the
/// statistics and the reply settings built once.
struct ServerState {
    store: MapStore,
    fleet: fleet::Fleet,
    stats: Stats,
    deadline: Duration,
    /// [`ServerConfig::inline_work`] and [`ServerConfig::time_phases`].
    inline_work: usize,
    time_phases: bool,
    /// The protocol-version attachments of replies, built once: index 0 for
    /// [`OLDEST_PROTOCOL_VERSION`], on to [`PROTOCOL_VERSION`].
    versions: Vec<ZBytes>,
    /// Reply encodings, built once.
    json: Encoding,
    postcard: Encoding,
    /// Where batches are computed.
    batch_pool: rayon::ThreadPool,
    /// Other servers seen on the prefix.
    presence: Arc<presence::Presence>,
    /// What replicas exchange ([`replica`]).
    replication: replica::Replication,
    /// The maps served.
    serves: shard::Serves,
    /// The keys, and the session that publishes to the other replicas.
    keys: Keys,
    session: zenoh::Session,
    /// Set once the server caught up with the others and answers.
    serving: std::sync::atomic::AtomicBool,
}

impl ServerState {
    fn encoding(&self, format: Format) -> Encoding {
        match format {
            Format::Json => self.json.clone(),
            Format::Postcard => self.postcard.clone(),
        }
    }

    /// The format of `query`: its encoding, compared with the two this server sends
    /// before any string is made (see [`Format::of`]).
    fn format_of(&self, query: &Query) -> Format {
        match query.encoding() {
            Some(e) if *e == self.postcard => Format::Postcard,
            Some(e) if *e == self.json => Format::Json,
            e => Format::of(&e.map(|e| e.to_string()).unwrap_or_default()),
        }
    }

    fn reply_error(&self, query: &Query, format: Format, error: ErrorBody) {
        let bytes = format.encode(&ErrorReply { error });
        if let Err(e) = query
            .reply_err(bytes)
            .encoding(self.encoding(format))
            .wait()
        {
            tracing::debug!("error reply not sent: {e}");
        }
    }
}

/// How many `filter/{map}/{robot}` queries a server answered (a reply or an error) where.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FiltersServed {
    /// On Zenoh's thread, in its callback.
    pub inline: u64,
    /// On a worker thread, after the queue.
    pub by_workers: u64,
}

/// A running server; [`RunningServer::stop`] shuts it down gracefully.
pub struct RunningServer {
    session: zenoh::Session,
    queryables: Vec<Queryable<()>>,
    agents: Vec<Subscriber<()>>,
    links: Option<replica::Links>,
    announcement: Option<presence::Announcement>,
    sender: Option<Sender<QueuedQuery>>,
    workers: Vec<JoinHandle<()>>,
    shared: Arc<ServerState>,
}

impl std::fmt::Debug for RunningServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunningServer")
            .field("workers", &self.workers.len())
            .finish()
    }
}

impl RunningServer {
    /// The Zenoh session (for its locators, or to talk from the same process).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// The filters answered so far: on Zenoh's thread, and by a worker.
    pub fn filters_served(&self) -> FiltersServed {
        let s = &self.shared.stats;
        FiltersServed {
            inline: s.inline_filters.load(Ordering::Relaxed),
            by_workers: s.worker_filters.load(Ordering::Relaxed),
        }
    }

    /// Where the filters' time went so far, if [`ServerConfig::time_phases`] is set.
    pub fn phases(&self) -> Option<phases::Breakdown> {
        self.shared
            .time_phases
            .then(|| self.shared.stats.phases.breakdown())
    }

    /// Stops accepting, lets the workers finish every queued query, closes the session.
    pub async fn stop(mut self) -> anyhow::Result<()> {
        for q in self.queryables.drain(..) {
            q.undeclare().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        for s in self.agents.drain(..) {
            s.undeclare().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        if let Some(links) = self.links.take() {
            for s in links.subscribers {
                s.undeclare().await.map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            links
                .sync
                .undeclare()
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        if let Some(a) = self.announcement.take() {
            a.token
                .undeclare()
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            a.watch
                .undeclare()
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        drop(self.sender.take());
        let workers = std::mem::take(&mut self.workers);
        tokio::task::spawn_blocking(move || {
            for w in workers {
                let _ = w.join();
            }
        })
        .await?;
        let s = &self.shared.stats;
        tracing::info!(
            requests = s.requests.load(Ordering::Relaxed),
            errors = s.errors.load(Ordering::Relaxed),
            refused = s.refused.load(Ordering::Relaxed),
            "server stopped"
        );
        self.session
            .close()
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    }
}

/// Stores the demo map as [`DEMO_MAP_NAME`] in `store`.
pub fn seed_demo(store: &MapStore) -> anyhow::Result<()> {
    let update: MapUpdate = serde_json::from_str(DEMO_MAP).context("the demo map")?;
    store
        .apply(DEMO_MAP_NAME, update)
        .map_err(|e| anyhow::anyhow!("seeding the demo map: {e}"))?;
    Ok(())
}

/// Where a Zenoh config sets the largest message its session reassembles.
const MAX_MESSAGE_KEY: &str = "transport/link/rx/max_message_size";

/// Zenoh's own default there (1 GiB).
const ZENOH_MAX_MESSAGE_BYTES: usize = 1 << 30;

/// Has the server's session drop a message over [`MAX_MESSAGE_BYTES`] as its fragments
/// arrive, rather than reassemble up to Zenoh's default of 1 GiB for the decoder to
/// refuse: a 128 MiB request otherwise took 1.2 s and 200 MB of memory to refuse. The
/// sender gets no reply (its get ends at its timeout) and its link stays up. A `--config`
/// that sets its own value (anything but Zenoh's default) keeps it: a lower one refuses
/// more at the link, a higher one only lets larger messages reach the decoder, which
/// still refuses a payload over [`MAX_PAYLOAD_BYTES`](polycbf_proto::limits::MAX_PAYLOAD_BYTES).
pub fn bound_messages(config: &mut zenoh::Config) -> anyhow::Result<()> {
    let set = config
        .get_json(MAX_MESSAGE_KEY)
        .ok()
        .and_then(|json| serde_json::from_str::<usize>(&json).ok());
    match set {
        Some(bytes) if bytes != ZENOH_MAX_MESSAGE_BYTES => {
            if bytes > MAX_MESSAGE_BYTES {
                tracing::warn!(
                    "the Zenoh config's {MAX_MESSAGE_KEY} of {bytes} is over the server's \
                     {MAX_MESSAGE_BYTES}: larger requests are reassembled before they are refused"
                );
            }
            Ok(())
        }
        _ => config
            .insert_json5(MAX_MESSAGE_KEY, &MAX_MESSAGE_BYTES.to_string())
            .map_err(|e| anyhow::anyhow!("setting {MAX_MESSAGE_KEY}: {e}")),
    }
}

/// Opens the session (its messages bounded by [`bound_messages`]), loads the maps, links
/// to the other replicas on the prefix and catches up with them ([`replica`]), then
/// declares the queryables of the maps it serves ([`shard`]).
pub async fn start(mut config: ServerConfig) -> anyhow::Result<RunningServer> {
    let store = MapStore::open(&config.data_dir)
        .with_context(|| format!("opening data directory {}", config.data_dir.display()))?;
    if config.seed_demo && store.is_empty() && config.serves.accepts(DEMO_MAP_NAME) {
        seed_demo(&store)?;
    }
    bound_messages(&mut config.zenoh)?;
    let session = zenoh::open(config.zenoh)
        .await
        .map_err(|e| anyhow::anyhow!("opening Zenoh: {e}"))?;
    let keys = Keys::new(&config.prefix);
    let shared = Arc::new(ServerState {
        presence: presence::Presence::new(session.zid().to_string()),
        replication: replica::Replication::default(),
        serves: config.serves,
        keys: keys.clone(),
        session: session.clone(),
        serving: std::sync::atomic::AtomicBool::new(false),
        store,
        fleet: fleet::Fleet::default(),
        stats: Stats::new(),
        deadline: config.deadline,
        inline_work: config.inline_work,
        time_phases: config.time_phases,
        versions: (OLDEST_PROTOCOL_VERSION..=PROTOCOL_VERSION)
            .map(|v| ZBytes::from(attachment_of(v)))
            .collect(),
        json: Encoding::from(Format::Json.encoding()),
        postcard: Encoding::from(Format::Postcard.encoding()),
        batch_pool: rayon::ThreadPoolBuilder::new()
            .num_threads(config.batch_threads.max(1))
            .thread_name(|k| format!("polycbf-batch-{k}"))
            .build()
            .context("starting the batch threads")?,
    });
    let links = replica::link(&session, &shared).await?;
    let announcement = {
        let (weak, runtime) = (Arc::downgrade(&shared), tokio::runtime::Handle::current());
        shared
            .presence
            .announce(&session, &keys, move |zid| {
                // Before it serves, the server catches up with every replica itself.
                let Some(shared) = weak.upgrade().filter(|s| s.serving.load(Ordering::Acquire))
                else {
                    return;
                };
                let zid = zid.to_string();
                runtime.spawn(async move {
                    let session = shared.session.clone();
                    replica::catch_up(&session, &shared, &zid).await;
                });
            })
            .await?
    };
    let caught_up = replica::catch_up_all(&session, &shared).await;
    shared.serving.store(true, Ordering::Release);
    // A replica whose token appeared while this one caught up, and was not read then.
    for zid in shared.presence.others() {
        if !caught_up.contains(&zid) {
            let shared = Arc::clone(&shared);
            tokio::spawn(async move {
                let session = shared.session.clone();
                replica::catch_up(&session, &shared, &zid).await;
            });
        }
    }
    replica::flush_fleet(session.clone(), Arc::downgrade(&shared));
    sweep_fleet(Arc::downgrade(&shared));
    let (sender, receiver) = bounded::<QueuedQuery>(config.queue_capacity.max(1));
    let workers = (0..config.workers.max(1))
        .map(|k| {
            let receiver = receiver.clone();
            let shared = Arc::clone(&shared);
            let keys = keys.clone();
            std::thread::Builder::new()
                .name(format!("polycbf-worker-{k}"))
                .spawn(move || worker(&receiver, &shared, &keys))
                .expect("spawning a worker")
        })
        .collect();
    let served = shared.serves.exprs().iter();
    let mut queryables = Vec::new();
    for key in (served.clone().flat_map(|e| keys.queryables_for(e))).chain([keys.status()]) {
        let sender = sender.clone();
        let shared = Arc::clone(&shared);
        let keys = keys.clone();
        let q = session
            .declare_queryable(key.as_str())
            .complete(true)
            .callback(move |query| enqueue(query, &sender, &shared, &keys))
            .await
            .map_err(|e| anyhow::anyhow!("declaring {key}: {e}"))?;
        queryables.push(q);
    }
    let mut agents = Vec::new();
    for key in served.map(|e| keys.agents_for(e)) {
        let shared = Arc::clone(&shared);
        let keys = keys.clone();
        let subscriber = session
            .declare_subscriber(key.as_str())
            .callback(move |sample| {
                let payload = sample.payload().to_bytes();
                let format = Format::of(&sample.encoding().to_string());
                agents::take_or_count(
                    &shared.store,
                    &shared.fleet,
                    &keys,
                    sample.key_expr().as_str(),
                    format,
                    &payload,
                );
            })
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to {key}: {e}"))?;
        agents.push(subscriber);
    }
    tracing::info!(
        zid = %session.zid(),
        prefix = keys.prefix(),
        serves = ?shared.serves.exprs(),
        maps = shared.store.summaries().len(),
        replicas = caught_up.len(),
        quarantined = shared.store.quarantined().len(),
        "serving"
    );
    Ok(RunningServer {
        session,
        queryables,
        agents,
        links: Some(links),
        announcement: Some(announcement),
        sender: Some(sender),
        workers,
        shared,
    })
}

/// Frees the fleet's expired entries every [`fleet::SWEEP_PERIOD`], on a thread of its
/// own, until the server is gone.
fn sweep_fleet(shared: std::sync::Weak<ServerState>) {
    let sweep = move || {
        while let Some(shared) = shared.upgrade() {
            shared.fleet.sweep(std::time::Instant::now());
            drop(shared);
            std::thread::sleep(fleet::SWEEP_PERIOD);
        }
    };
    std::thread::Builder::new()
        .name("polycbf-sweep".into())
        .spawn(sweep)
        .expect("spawning the fleet's sweep");
}

/// Resolves on Ctrl-C or, on Unix, SIGTERM: what the binaries stop on.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
}

/// Runs until `shutdown` resolves, then stops gracefully.
pub async fn run(config: ServerConfig, shutdown: impl Future<Output = ()>) -> anyhow::Result<()> {
    let server = start(config).await?;
    shutdown.await;
    tracing::info!("shutting down");
    server.stop().await
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_message(c: &zenoh::Config) -> usize {
        serde_json::from_str(&c.get_json(MAX_MESSAGE_KEY).unwrap()).unwrap()
    }

    /// Zenoh's default is lowered to the server's limit; a value the config sets itself,
    /// lower or higher, is kept.
    #[test]
    fn the_message_limit_is_set_unless_the_config_sets_one() {
        let mut c = zenoh::Config::default();
        assert_eq!(max_message(&c), ZENOH_MAX_MESSAGE_BYTES);
        bound_messages(&mut c).unwrap();
        assert_eq!(max_message(&c), MAX_MESSAGE_BYTES);
        for own in [1 << 20, 64 << 20] {
            let mut c = zenoh::Config::default();
            c.insert_json5(MAX_MESSAGE_KEY, &own.to_string()).unwrap();
            bound_messages(&mut c).unwrap();
            assert_eq!(max_message(&c), own);
        }
    }
}
