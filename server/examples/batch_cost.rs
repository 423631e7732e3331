//! What one fleet tick costs the server without Zenoh: a batch of N `amr` robots
//! (`kinematic_unicycle`) at random free poses in the demo warehouse, decoded, filtered
//! on every core and encoded.
//!
//! `cargo run --release -p polycbf-server --example batch_cost -- [ROBOTS] [THREADS] [peers|no-peers|no-keep-right] [TILES] [flood|remote|split]`
//! (defaults 150 robots a tile, the server's twice the cores, peers on (`no-keep-right`:
//! peers on, the rule of the road off), 1: the demo warehouse; TILES
//! = 2 or 4 lays out TILES × TILES copies of it side by side, with TILES² times the
//! robots at the same density). `flood` measures the batch and one robot's request
//! before, during and after 10,000 agents far off and one agent at the map's top speed
//! with a TTL of 5 s (and shows that one at 1,000 m/s is refused).
//!
//! `remote` splits the same robots between two replicas as `polycbf loadgen --side` does
//! (robot k on replica k % 2): the batch measured is replica A's, its even robots, and
//! the odd ones are replica B's, their entries in A's table as B's flush brings them
//! ([`replica::fleet_messages`] on B, [`replica::take_message`] on A: decoded, checked and
//! stored through `MapFleet::put_remote`, [`REMOTE_AGE`] old, `REMOTE_AGE_MS` to
//! change it). Every round takes B's
//! message again, then runs A's batch; the per-robot figures divide by A's robots. The
//! mode then times the replica's own work per entry: the flush (`made_since` and the
//! encoding) of A's entries, the take of B's, and the bytes an entry costs on the wire
//! (not under `ROUNDS`, whose counts they would only slow down).
//!
//! `split` is `remote` with the other half served by this same server: B's robots are a
//! second batch (their own tag), so A's batch meets them as local entries, as it would a
//! second fleet manager's. Every round runs B's batch, then A's, the one measured. B's
//! batch runs on a thread and a pool of its own (the same size as A's), so that its
//! instructions are counted apart (`valgrind --tool=callgrind --separate-threads=yes`:
//! they are the second pool's thread(s) and the thread that starts with
//! `second_batch_thread`). Its entries are then stamped as the take stamps B's message
//! in `remote` (the last made `age` before A's batch's snapshot, the others as much
//! earlier as they were made; at age 0 a second ahead), so that A reads them exactly as
//! old as it reads the remote ones; that stamp is B's work too.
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
use std::sync::mpsc;
use std::time::{Duration, Instant};

use polycbf_core::model::Model;
use polycbf_core::nominal::{go_to_goal, GoToGoal};
use polycbf_core::{signed_distance, Pose, SdOptions};
use polycbf_proto::AgentSample;
use polycbf_proto::{
    BatchItem, BatchRequest, FilterRequest, Format, MapUpdate, ParamsPatch, ReplyParts, ShapeRef,
};
use polycbf_server::agents::take;
use polycbf_server::replica;
use polycbf_server::service::{filter, handle_batch};
use polycbf_server::store::{Map, MapStore};
use rand::{rngs::StdRng, Rng, SeedableRng};

/// How old another replica's entries are when this replica's batch reads them, in
/// `remote` mode: on average half a robot's 10 ms tick (the two replicas' robots tick
/// independently), half the 5 ms flush period and a loopback hop, about 8 ms.
const REMOTE_AGE: Duration = Duration::from_millis(8);

/// [`REMOTE_AGE`], or `REMOTE_AGE_MS` from the environment.
///
/// The table ages entries by the clock, and callgrind slows a round thirtyfold and
/// unevenly, so an age of milliseconds is not met exactly under it; `REMOTE_AGE_MS=0`
/// reads them at age 0 whatever the clock does (stamped a second ahead), for counts that
/// repeat.
fn remote_age() -> anyhow::Result<Duration> {
    match std::env::var("REMOTE_AGE_MS") {
        Ok(ms) => Ok(Duration::from_secs_f64(ms.parse::<f64>()?.max(0.0) / 1e3)),
        Err(_) => Ok(REMOTE_AGE),
    }
}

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
    // `split`: the halves of `remote`, both on this server (`local`).
    let (flood, remote, local) = match arg(5).as_deref() {
        None => (false, false, false),
        Some("flood") => (true, false, false),
        Some("remote") => (false, true, false),
        Some("split") => (false, false, true),
        Some(other) => {
            anyhow::bail!("the fifth argument is flood, remote, split or nothing, not {other:?}")
        }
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
    // The batch's robots see each other (peers on, the default); the fleet table holds
    // their entries between rounds, as a server's does between ticks.
    let fleet = polycbf_server::fleet::Fleet::default();
    // `remote`: this replica's robots, and the other replica's fleet message.
    let age = remote_age()?;
    // `split`: this replica's robots, and the other half as a second batch here.
    let (batch, other, theirs) = if remote {
        let (mine, theirs) = split(&batch);
        let message = other_replica(&store, &fleet, &pool, (&mine, &theirs), age)?;
        (mine, Some(message), None)
    } else if local {
        let (mine, theirs) = split(&batch);
        (mine, None, Some(theirs))
    } else {
        (batch, None, None)
    };
    let payload = Format::Postcard.encode(&batch);
    let served = batch.robots.len();
    let rounds = match std::env::var("ROUNDS") {
        Ok(r) => r.parse::<usize>()?.max(1),
        Err(_) => (500_000 / robots).clamp(20, 500),
    };
    // How long the batch's decoding takes, before its snapshot's instant.
    let decode = {
        let mut ns: Vec<Duration> = (0..5)
            .map(|_| {
                let t = Instant::now();
                let batch: BatchRequest = Format::Postcard.decode(&payload).expect("it decodes");
                std::hint::black_box(batch);
                t.elapsed()
            })
            .collect();
        ns.sort();
        ns[2]
    };
    // `second`: the `split` mode's second batch, run before this one every round.
    let tick = |label: &str, second: Option<&SecondBatch>| -> anyhow::Result<f64> {
        // Ten rounds to warm up (allocator, caches, the thread pool), then the measured ones.
        let mut times = Vec::with_capacity(rounds);
        let mut reply = 0;
        // The other replica's entries are `age` old at the batch's snapshot however slow
        // the take and the decoding run: they are taken as of when the snapshot will be,
        // the last round's take and the decoding ahead (age 0: a second ahead).
        let (mut lead, mut taken_at) = (Duration::ZERO, None);
        for round in 0..rounds + 10 {
            let mut start = Instant::now();
            if let Some(message) = &other {
                if age.is_zero() {
                    lead = Duration::from_secs(1);
                }
                replica::take_message(&fleet, "warehouse", message, start + lead)
                    .map_err(|e| anyhow::anyhow!("{}", e.message))?;
                taken_at = Some(start + lead);
                lead = start.elapsed() + decode;
            }
            if let Some(second) = second {
                // Its last entry's stamp, `age` before this batch's snapshot.
                taken_at = Some(second.round()? + age);
                // The batch timed is this one alone (`remote`'s includes the take).
                start = Instant::now();
            }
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
        let split = if remote {
            format!(", this replica's {served} of them, the other's as remote entries")
        } else if second.is_some() {
            format!(", this batch's {served} of them, the others a second batch's local entries")
        } else {
            String::new()
        };
        println!(
            "{label}{robots} robots ({tiles}x{tiles} tiles, peers {}{split}) on {threads} threads: request {} B, reply {reply} B; per batch p50 {:.2} ms, p90 {:.2} ms, p95 {:.2} ms, p99 {:.2} ms, max {:.2} ms; per robot p50 {:.2} µs",
            if peers { "on" } else { "off" },
            payload.len(),
            at(0.5),
            at(0.9),
            at(0.95),
            at(0.99),
            times[rounds - 1],
            at(0.5) * 1e3 / served as f64
        );
        if let Some(taken_at) = taken_at {
            // The last round's snapshot: when its robots' entries were made (the other
            // half's, stamped at most `taken_at - age`, are not among them).
            let table = fleet.map("warehouse");
            let snapshot = (table.made_since(taken_at - age, taken_at - age).iter())
                .map(|(_, e)| e.at)
                .max()
                .unwrap_or(taken_at);
            let read = snapshot.saturating_duration_since(taken_at - age);
            println!(
                "  the other replica's entries at the last batch's snapshot: {:.2} ms old",
                read.as_secs_f64() * 1e3
            );
        }
        Ok(at(0.5))
    };
    if let Some(theirs) = &theirs {
        let threads = pool.current_num_threads();
        return std::thread::scope(|s| {
            let second = SecondBatch::spawn(s, (&store, &fleet), theirs, threads, (age, decode))?;
            tick("split: ", Some(&second)).map(|_| ())
        });
    }
    if let Some(message) = &other {
        tick("remote: ", None)?;
        if std::env::var_os("ROUNDS").is_some() {
            return Ok(());
        }
        return replica_costs(&store, &fleet, &pool, (&payload, message));
    }
    if !flood {
        tick("", None)?;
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
            Ok(reply.len() as f64 / served as f64)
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
    let base = (tick("before: ", None)?, single("before: ")?);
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
    let during = (tick("during: ", None)?, single("during: ")?);
    std::thread::sleep(std::time::Duration::from_secs_f64(5.1));
    fleet.sweep(Instant::now());
    let after = (tick("after: ", None)?, single("after: ")?);
    println!(
        "batch during/before {:.2}, after/before {:.2}; request during/before {:.2}, after/before {:.2}",
        during.0 / base.0,
        after.0 / base.0,
        during.1 / base.1,
        after.1 / base.1
    );
    Ok(())
}

/// The `split` mode's second batch: the other half's robots served by this same server,
/// on a thread and a pool of their own so that a profile counts their work apart.
struct SecondBatch {
    go: mpsc::Sender<()>,
    done: mpsc::Receiver<anyhow::Result<Instant>>,
}

impl SecondBatch {
    /// The thread serving batch `theirs` of the map's `fleet` in `store` on a pool of
    /// `threads`, each time [`SecondBatch::round`] asks; its entries are stamped `age`
    /// before the next batch's snapshot, `decode` (the next batch's decoding) after the
    /// stamp (age 0: a second ahead, as the take in `remote` stamps them).
    fn spawn<'scope>(
        s: &'scope std::thread::Scope<'scope, '_>,
        (store, fleet): (&'scope MapStore, &'scope polycbf_server::fleet::Fleet),
        theirs: &BatchRequest,
        threads: usize,
        (age, decode): (Duration, Duration),
    ) -> anyhow::Result<Self> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?;
        let payload = Format::Postcard.encode(theirs);
        let names: Vec<String> = theirs.robots.iter().map(|i| i.robot.clone()).collect();
        let (go, rounds) = mpsc::channel::<()>();
        let (report, done) = mpsc::channel();
        s.spawn(move || {
            second_batch_thread(
                store,
                fleet,
                &pool,
                (&payload, &names),
                (age, decode),
                rounds,
                report,
            )
        });
        Ok(Self { go, done })
    }

    /// One round's second batch; returns its last entry's stamp.
    fn round(&self) -> anyhow::Result<Instant> {
        self.go.send(())?;
        self.done.recv()?
    }
}

/// [`SecondBatch`]'s thread: for each round, batch `payload` (robots `names`),
/// then its entries stamped (see [`SecondBatch::spawn`]) and stored again with the
/// batch's tag. Not inlined: a profile's thread that starts here is the second batch's.
#[inline(never)]
fn second_batch_thread(
    store: &MapStore,
    fleet: &polycbf_server::fleet::Fleet,
    pool: &rayon::ThreadPool,
    (payload, names): (&[u8], &[String]),
    (age, decode): (Duration, Duration),
    rounds: mpsc::Receiver<()>,
    report: mpsc::Sender<anyhow::Result<Instant>>,
) {
    let table = fleet.map("warehouse");
    let tag = fleet.batch_tag(names.iter().map(String::as_str));
    for () in rounds {
        let round = || -> anyhow::Result<Instant> {
            let received = Instant::now();
            handle_batch(
                store,
                fleet,
                pool,
                "warehouse",
                Format::Postcard,
                payload,
                received,
            )
            .map_err(|e| anyhow::anyhow!("{}", e.message))?;
            // Only this batch stored entries since it was received (live then: however
            // slow the batch, e.g. under callgrind, none has expired).
            let made = table.made_since(received, received);
            anyhow::ensure!(
                made.len() == names.len(),
                "the second batch stored {} of its {} robots' entries",
                made.len(),
                names.len()
            );
            let last = made.iter().map(|(_, e)| e.at).max().expect("entries");
            // After the stamp, the other batch has only its decoding to do before its
            // snapshot (age 0: a second ahead, whatever the clock does).
            let stamp = if age.is_zero() {
                Instant::now() + Duration::from_secs(1)
            } else {
                Instant::now() + decode - age
            };
            for (id, mut entry) in made {
                entry.at = stamp - (last - entry.at);
                entry.held_since = entry.held_since.map(|since| stamp - (last - since));
                table.put_robot(&id, entry, tag);
            }
            Ok(stamp)
        };
        if report.send(round()).is_err() {
            return;
        }
    }
}

/// `batch` split as two replicas serve it: robot k on replica k % 2 (`polycbf loadgen
/// --side`), this replica's first.
fn split(batch: &BatchRequest) -> (BatchRequest, BatchRequest) {
    let (mine, theirs): (Vec<_>, Vec<_>) =
        (batch.robots.iter().cloned().enumerate()).partition(|(k, _)| k % 2 == 0);
    let of = |items: Vec<(usize, BatchItem)>| BatchRequest {
        robots: items.into_iter().map(|(_, item)| item).collect(),
        deadline_ms: None,
    };
    (of(mine), of(theirs))
}

/// The other replica's fleet message, `age` old, after one tick of both: this
/// replica's `mine` filtered into `fleet` and its entries taken by the other, whose
/// `theirs` are filtered among them.
fn other_replica(
    store: &MapStore,
    fleet: &polycbf_server::fleet::Fleet,
    pool: &rayon::ThreadPool,
    (mine, theirs): (&BatchRequest, &BatchRequest),
    age: Duration,
) -> anyhow::Result<Vec<u8>> {
    let err = |e: polycbf_proto::ErrorBody| anyhow::anyhow!("{}", e.message);
    let other = polycbf_server::fleet::Fleet::default();
    let run = |fleet: &polycbf_server::fleet::Fleet, batch: &BatchRequest| {
        let payload = Format::Postcard.encode(batch);
        let now = Instant::now();
        handle_batch(
            store,
            fleet,
            pool,
            "warehouse",
            Format::Postcard,
            &payload,
            now,
        )
        .map(|_| now)
        .map_err(err)
    };
    // A flush `age` after the entries made since `since`, however long their batch took.
    let flush = |fleet: &polycbf_server::fleet::Fleet, since: Instant, age: Duration| {
        let table = fleet.map("warehouse");
        let made = (table.made_since(since, since).iter())
            .map(|(_, e)| e.at)
            .max()
            .unwrap_or(since);
        let now = made + age;
        replica::fleet_messages("warehouse", &table.made_since(since, now), now)
    };
    let since = run(fleet, mine)?;
    for (_, bytes) in flush(fleet, since, Duration::ZERO) {
        replica::take_message(&other, "warehouse", &bytes, Instant::now()).map_err(err)?;
    }
    let since = run(&other, theirs)?;
    let messages = flush(&other, since, age);
    anyhow::ensure!(
        messages.len() == 1 && messages[0].0 == theirs.robots.len(),
        "the other replica's {} robots fit one fleet message",
        theirs.robots.len()
    );
    Ok(messages.into_iter().next().expect("one message").1)
}

/// What this replica's own part of replication costs per entry, timed (median of 200
/// repetitions each): the flush of the entries its batch `payload` made (`made_since`
/// and the encoding, [`replica::fleet_messages`]), the take of the other's `message`
/// ([`replica::take_message`]), and the bytes an entry costs in a fleet message of 200.
fn replica_costs(
    store: &MapStore,
    fleet: &polycbf_server::fleet::Fleet,
    pool: &rayon::ThreadPool,
    (payload, message): (&[u8], &[u8]),
) -> anyhow::Result<()> {
    let err = |e: polycbf_proto::ErrorBody| anyhow::anyhow!("{}", e.message);
    // This replica's batch, received at `start`.
    let batch = |start: Instant| {
        handle_batch(
            store,
            fleet,
            pool,
            "warehouse",
            Format::Postcard,
            payload,
            start,
        )
        .map(drop)
        .map_err(err)
    };
    let table = fleet.map("warehouse");
    let median = |mut ns: Vec<f64>| {
        ns.sort_by(f64::total_cmp);
        ns[ns.len() / 2]
    };
    let (mut flush, mut take) = (Vec::new(), Vec::new());
    let mut made = 0;
    for _ in 0..200 {
        let start = Instant::now();
        batch(start)?;
        let since = start - Duration::from_micros(1);
        let t = Instant::now();
        let now = Instant::now();
        let messages = replica::fleet_messages("warehouse", &table.made_since(since, now), now);
        let elapsed = t.elapsed().as_secs_f64() * 1e9;
        made = messages.iter().map(|(n, _)| n).sum::<usize>();
        flush.push(elapsed / made.max(1) as f64);
        std::hint::black_box(messages);
        let t = Instant::now();
        let taken =
            replica::take_message(fleet, "warehouse", message, Instant::now()).map_err(err)?;
        take.push(t.elapsed().as_secs_f64() * 1e9 / taken.max(1) as f64);
    }
    let taken = polycbf_proto::Format::Postcard
        .decode::<polycbf_proto::FleetEntries>(message)
        .map_err(err)?
        .entries
        .len();
    println!(
        "flush (made_since + encoding) of this replica's {made} entries: {:.0} ns an entry; take (decode, check, put_remote) of the other's {taken}: {:.0} ns an entry",
        median(flush),
        median(take)
    );
    // An entry's bytes on the wire: a fleet message of 200 of this replica's entries.
    let since = Instant::now();
    batch(Instant::now())?;
    let mut entries = polycbf_proto::Format::Postcard
        .decode::<polycbf_proto::FleetEntries>(
            &replica::fleet_messages(
                "warehouse",
                &table.made_since(since - Duration::from_micros(1), Instant::now()),
                Instant::now(),
            )[0]
            .1,
        )
        .map_err(err)?;
    entries.entries.truncate(200);
    let n = entries.entries.len();
    anyhow::ensure!(n > 0, "entries to encode");
    let bytes = polycbf_proto::Format::Postcard.encode(&entries).len();
    println!(
        "a fleet message of {n} entries ({} model, {}-vertex shape): {bytes} B, {:.1} B an entry",
        entries.entries[0].model,
        entries.entries[0].shape.len(),
        bytes as f64 / n as f64
    );
    Ok(())
}
