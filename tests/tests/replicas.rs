//! Replicas and shards end to end: a Zenoh router on loopback, servers connected to it,
//! robots on either side. A replica that is killed is a child process (this test binary
//! run again as [`child_replica`]) killed with SIGKILL, as `kill -9` does.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use parry2d_f64::math::{Pose as ParryPose, Vector};
use parry2d_f64::shape::ConvexPolygon as ParryPolygon;
use polycbf_proto::*;
use polycbf_server::shard::Serves;
use polycbf_server::{start, RunningServer, ServerConfig};
use polycbf_tests::*;
use zenoh::sample::Locality;

/// A Zenoh router listening on a free port: the session, and its endpoint.
async fn router() -> (zenoh::Session, String) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut config = ConnectArgs::listen_on(&endpoint).to_config().unwrap();
    config.insert_json5("mode", "\"router\"").unwrap();
    no_gossip(&mut config);
    let session = tokio::time::timeout(TIMEOUT, zenoh::open(config))
        .await
        .expect("router open timed out")
        .unwrap();
    (session, endpoint)
}

fn no_gossip(config: &mut zenoh::Config) {
    config
        .insert_json5("scouting/gossip/enabled", "false")
        .unwrap();
}

/// A server's config: a Zenoh client of the site's router, as `config/replica-a.json5`
/// has it (the router sends each query to one of the servers south of it).
fn replica_config(dir: &Path, router: &str, maps: &[&str]) -> ServerConfig {
    let mut zenoh = ConnectArgs::connect_to(router).to_config().unwrap();
    zenoh.insert_json5("mode", "\"client\"").unwrap();
    no_gossip(&mut zenoh);
    let mut config = ServerConfig::new(zenoh, dir.to_path_buf());
    config.seed_demo = false;
    config.serves = Serves::new(maps).unwrap();
    config
}

async fn replica(dir: &Path, router: &str, maps: &[&str]) -> RunningServer {
    tokio::time::timeout(TIMEOUT, start(replica_config(dir, router, maps)))
        .await
        .expect("server start timed out")
        .unwrap()
}

/// A session in client mode on the router, gossip off: a robot's.
async fn robot_session(router: &str) -> zenoh::Session {
    let mut config = ConnectArgs::connect_to(router).to_config().unwrap();
    config.insert_json5("mode", "\"client\"").unwrap();
    no_gossip(&mut config);
    tokio::time::timeout(TIMEOUT, zenoh::open(config))
        .await
        .expect("open timed out")
        .unwrap()
}

/// Where a test's queries go: through a robot's session wherever Zenoh routes them, or
/// through a server's own session to that server alone (`SessionLocal`), so that Zenoh's
/// choice of replica cannot make a test of two replicas a test of one.
#[derive(Clone)]
struct Via {
    session: zenoh::Session,
    to: Locality,
}

impl Via {
    fn robot(session: &zenoh::Session) -> Self {
        Self {
            session: session.clone(),
            to: Locality::Any,
        }
    }

    fn only(server: &RunningServer) -> Self {
        Self {
            session: server.session().clone(),
            to: Locality::SessionLocal,
        }
    }

    /// One get: the reply, `Err` holding an error reply's payload, `None` for no reply.
    async fn ask(&self, key: &str, payload: Option<Vec<u8>>, format: Format) -> Option<Outcome> {
        let mut get = self
            .session
            .get(key)
            .encoding(format.encoding())
            .attachment(version_attachment())
            .allowed_destination(self.to)
            .timeout(Duration::from_secs(2));
        if let Some(p) = payload {
            get = get.payload(p);
        }
        let replies = tokio::time::timeout(TIMEOUT, get).await.unwrap().unwrap();
        let reply = tokio::time::timeout(TIMEOUT, replies.recv_async())
            .await
            .unwrap()
            .ok()?;
        Some(match reply.result() {
            Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
            Err(err) => Err(err.payload().to_bytes().into_owned()),
        })
    }
}

/// Retries `probe` every 50 ms until it gives `Some`, for at most `within`.
async fn until<T, F: std::future::Future<Output = Option<T>>>(
    within: Duration,
    what: &str,
    mut probe: impl FnMut() -> F,
) -> T {
    let deadline = Instant::now() + within;
    loop {
        if let Some(t) = probe().await {
            return t;
        }
        assert!(Instant::now() < deadline, "{what}: not within {within:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn write(via: &Via, map: &str, update: MapUpdate) -> Option<MapAck> {
    let key = Keys::default().map_write(map);
    match via
        .ask(&key, Some(Format::Json.encode(&update)), Format::Json)
        .await?
    {
        Ok(bytes) => Some(Format::Json.decode_reply(&bytes).unwrap()),
        Err(bytes) => panic!("write refused: {}", String::from_utf8_lossy(&bytes)),
    }
}

/// A read of `key`: its reply, `None` for no reply or an error reply.
async fn read<T: serde::de::DeserializeOwned>(via: &Via, key: &str) -> Option<T> {
    let reply = via.ask(key, None, Format::Json).await?;
    Some(Format::Json.decode_reply(&reply.ok()?).unwrap())
}

async fn version(via: &Via, map: &str) -> Option<MapState> {
    read(via, &Keys::default().map(map)).await
}

async fn status(via: &Via) -> Option<StatusReply> {
    read(via, &Keys::default().status()).await
}

/// Every server's `status` (a get to all of them).
async fn statuses(session: &zenoh::Session) -> Vec<StatusReply> {
    let replies = session
        .get(Keys::default().status())
        .target(zenoh::query::QueryTarget::All)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .attachment(version_attachment())
        .timeout(Duration::from_secs(2))
        .await
        .unwrap();
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            out.push(
                Format::Json
                    .decode_reply(&sample.payload().to_bytes())
                    .unwrap(),
            );
        }
    }
    out
}

const SQUARE: [[f64; 2]; 4] = [[-0.2, -0.2], [0.2, -0.2], [0.2, 0.2], [-0.2, 0.2]];

fn open_floor() -> MapUpdate {
    MapUpdate {
        obstacles: Some(vec![square("far", 50.0, 50.0, 0.5)]),
        defaults: Some(ParamsPatch {
            gamma: Some(2.0),
            d_safe: Some(0.05),
            ..ParamsPatch::default()
        }),
        ..MapUpdate::default()
    }
}

fn robot_at(x: f64, u_nom: f64) -> FilterRequest {
    FilterRequest {
        shape: ShapeRef::Vertices(SQUARE.to_vec().into()),
        model: "single_integrator".into(),
        state: vec![x, 0.0],
        u_nom: vec![u_nom, 0.0],
        params: None,
        reply: None,
    }
}

async fn filter(via: &Via, robot: &str, req: FilterRequest) -> Option<Vec<f64>> {
    let key = Keys::default().filter("floor", robot);
    match via
        .ask(&key, Some(Format::Postcard.encode(&req)), Format::Postcard)
        .await?
    {
        Ok(bytes) => Some(
            Format::Postcard
                .decode_reply::<FilterReply>(&bytes)
                .unwrap()
                .u,
        ),
        Err(bytes) => panic!("filter refused: {}", String::from_utf8_lossy(&bytes)),
    }
}

/// The distance between two squares at `a` and `b` on the x axis, by parry (negative
/// when they overlap).
fn gap(a: f64, b: f64) -> f64 {
    let square = ParryPolygon::from_convex_polyline(
        SQUARE.iter().map(|p| Vector::new(p[0], p[1])).collect(),
    )
    .unwrap();
    let at = |x: f64| ParryPose::new(Vector::new(x, 0.0), 0.0);
    let contact = parry2d_f64::query::contact(&at(a), &square, &at(b), &square, 10.0).unwrap();
    contact.map_or(10.0, |c| c.dist)
}

/// Two replicas behind a router: a map written on one is served by the other, and two
/// robots driving head-on, one on each replica, stop short of each other: each sees the
/// other through the fleet entries the replicas exchange. Each robot asks through its
/// replica's own session, limited to it, so that Zenoh's routing cannot send both to one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robots_on_two_replicas_see_each_other() {
    let (_router, at) = router().await;
    let (da, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let a = replica(da.path(), &at, &[]).await;
    let b = replica(db.path(), &at, &[]).await;
    let (on_a, on_b) = (Via::only(&a), Via::only(&b));
    let ack = until(TIMEOUT, "a write on a", || {
        write(&on_a, "floor", open_floor())
    })
    .await;
    let on_b_version = until(TIMEOUT, "the map on b", || async {
        version(&on_b, "floor")
            .await
            .filter(|s| s.version == ack.version)
    })
    .await;
    assert_eq!(on_b_version.obstacles.len(), 1);
    // Each server lists the other as a live replica.
    for s in [&on_a, &on_b] {
        until(TIMEOUT, "the other replica listed", || async {
            status(s).await.filter(|st| st.replicas.len() == 1)
        })
        .await;
    }
    // Head on at 1 m/s each, 2 m apart, 50 ms ticks; the barrier's d_safe is 0.05 m.
    let (mut xa, mut xb) = (-1.0, 1.0);
    let dt = 0.05;
    let mut least = f64::INFINITY;
    for _ in 0..60 {
        let (ua, ub) = tokio::join!(
            filter(&on_a, "ra", robot_at(xa, 1.0)),
            filter(&on_b, "rb", robot_at(xb, -1.0)),
        );
        let (ua, ub) = (ua.expect("a answered"), ub.expect("b answered"));
        xa += ua[0] * dt;
        xb += ub[0] * dt;
        least = least.min(gap(xa, xb));
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(least > 0.0, "the robots touched: least gap {least}");
    assert!(gap(xa, xb) < 0.5, "they did not close in: {}", gap(xa, xb));
    let counts = status(&on_a).await.unwrap().replication;
    assert!(
        counts.entries_sent > 0 && counts.entries_taken > 0,
        "{counts:?}"
    );
    a.stop().await.unwrap();
    b.stop().await.unwrap();
}

/// Both replicas write version 2 of one map at once: both end with the same state.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_writes_end_the_same_on_both_replicas() {
    let (_router, at) = router().await;
    let (da, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let a = replica(da.path(), &at, &[]).await;
    let b = replica(db.path(), &at, &[]).await;
    let (on_a, on_b) = (Via::only(&a), Via::only(&b));
    let first = until(TIMEOUT, "a write", || write(&on_a, "floor", open_floor())).await;
    until(TIMEOUT, "version 1 on b", || async {
        version(&on_b, "floor")
            .await
            .filter(|s| s.version == first.version)
    })
    .await;
    for round in 0..5 {
        let moved = |dx: f64| MapUpdate {
            upsert: Some(vec![square("far", 50.0 + dx, 50.0, 0.5)]),
            ..MapUpdate::default()
        };
        let (wa, wb) = tokio::join!(
            write(&on_a, "floor", moved(1.0 + round as f64)),
            write(&on_b, "floor", moved(-1.0 - round as f64)),
        );
        assert!(wa.is_some() && wb.is_some());
        let same = until(TIMEOUT, "both the same", || async {
            let (sa, sb) = (
                version(&on_a, "floor").await?,
                version(&on_b, "floor").await?,
            );
            (sa == sb).then_some(sa)
        })
        .await;
        assert!(same.version >= wa.unwrap().version.max(wb.unwrap().version));
    }
    a.stop().await.unwrap();
    b.stop().await.unwrap();
}

/// Shards: two servers with disjoint `--maps` behind one router. Each map is served by
/// the one whose maps match it, a map neither serves gets no reply, and every server's
/// `status` says which maps it serves.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shards_serve_their_own_maps() {
    let (_router, at) = router().await;
    let (da, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let a = replica(da.path(), &at, &["site-a-$*"]).await;
    let b = replica(db.path(), &at, &["site-b-$*", "dock"]).await;
    let robot_link = robot_session(&at).await;
    let robot = Via::robot(&robot_link);
    for map in ["site-a-1", "site-b-1", "dock"] {
        until(TIMEOUT, "a write", || write(&robot, map, open_floor())).await;
    }
    let all = until(TIMEOUT, "both statuses", || async {
        let s = statuses(&robot_link).await;
        (s.len() == 2).then_some(s)
    })
    .await;
    let serving = |expr: &str| {
        all.iter()
            .find(|s| s.serves.contains(&expr.to_string()))
            .unwrap()
    };
    let (sa, sb) = (serving("site-a-$*"), serving("site-b-$*"));
    assert_ne!(sa.replica, sb.replica);
    let names = |s: &StatusReply| s.maps.iter().map(|m| m.map.clone()).collect::<Vec<_>>();
    assert_eq!(names(sa), ["site-a-1"]);
    assert_eq!(names(sb), ["dock", "site-b-1"]);
    assert_eq!(sb.serves, ["site-b-$*", "dock"]);
    assert!(
        write(&robot, "elsewhere", open_floor()).await.is_none(),
        "nobody serves it"
    );
    a.stop().await.unwrap();
    b.stop().await.unwrap();
}

/// Set by the parent for [`child_replica`].
const CHILD_ENV: &str = "POLYCBF_CHILD_REPLICA";

/// Not a test: a replica in a process of its own, for the parent to kill. Runs only when
/// [`CHILD_ENV`] says `data-dir router`, prints `READY {zid}`, and serves for at
/// most a minute.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a child process of the failover tests"]
async fn child_replica() {
    let Ok(spec) = std::env::var(CHILD_ENV) else {
        return;
    };
    let [dir, router]: [&str; 2] = spec.split(' ').collect::<Vec<_>>().try_into().unwrap();
    let server = start(replica_config(Path::new(dir), router, &[]))
        .await
        .unwrap();
    println!("READY {}", server.session().zid());
    tokio::time::sleep(Duration::from_secs(60)).await;
}

/// A replica in a child process, and its Zenoh id once it serves.
fn spawn_replica(dir: &Path, router: &str) -> (Child, String) {
    use std::io::BufRead;
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "child_replica",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, format!("{} {router}", dir.display()))
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    for line in stdout.lines() {
        let line = line.unwrap();
        // The harness prints the test's name on the same line.
        if let Some((_, zid)) = line.split_once("READY ") {
            return (child, zid.trim().to_string());
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("the child replica never said READY");
}

/// Two replicas in child processes behind a router, a robot in client mode on the
/// router. The replica that answers it is killed with SIGKILL: the robot's queries go on
/// to the other, a map written there meanwhile reaches the killed one when it is
/// restarted, and both end on the same version.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_replica_fails_over_and_catches_up() {
    let (_router, at) = router().await;
    let (da, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (mut one, zid_one) = spawn_replica(da.path(), &at);
    let (mut two, zid_two) = spawn_replica(db.path(), &at);
    let robot_link = robot_session(&at).await;
    let robot = Via::robot(&robot_link);
    let first = until(TIMEOUT, "a write", || write(&robot, "floor", open_floor())).await;
    let serving = until(TIMEOUT, "both replicas listed", || async {
        status(&robot).await.filter(|s| s.replicas.len() == 1)
    })
    .await
    .replica;
    // Both hold the map before one is killed.
    until(TIMEOUT, "the map on both", || async {
        let all = statuses(&robot_link).await;
        let both = all.len() == 2
            && all
                .iter()
                .all(|s| s.maps.iter().any(|m| m.version == first.version));
        both.then_some(())
    })
    .await;
    let (victim, victim_dir) = if serving == zid_one {
        (&mut one, da.path())
    } else {
        assert_eq!(serving, zid_two);
        (&mut two, db.path())
    };
    assert!(filter(&robot, "r1", robot_at(0.0, 0.5)).await.is_some());
    victim.kill().unwrap();
    victim.wait().unwrap();
    let killed = Instant::now();
    until(
        Duration::from_secs(5),
        "an answer from the survivor",
        || filter(&robot, "r1", robot_at(0.0, 0.5)),
    )
    .await;
    let gap = killed.elapsed();
    let survivor = status(&robot).await.unwrap();
    assert_ne!(survivor.replica, serving);
    assert!(gap < Duration::from_secs(2), "failover took {gap:?}");
    // A write while the victim is down; then it comes back and catches up.
    let moved = MapUpdate {
        upsert: Some(vec![square("moved", 40.0, 40.0, 0.5)]),
        ..MapUpdate::default()
    };
    let second = until(TIMEOUT, "a write on the survivor", || {
        write(&robot, "floor", moved.clone())
    })
    .await;
    assert!(second.version > first.version);
    let (mut back, _) = spawn_replica(victim_dir, &at);
    until(TIMEOUT, "the same version on both", || async {
        let all = statuses(&robot_link).await;
        let both = all.len() == 2
            && all.iter().all(|s| {
                s.maps
                    .iter()
                    .any(|m| m.map == "floor" && m.version == second.version)
            });
        both.then_some(())
    })
    .await;
    back.kill().unwrap();
    for mut c in [one, two] {
        let _ = c.kill();
        let _ = c.wait();
    }
    let _ = back.wait();
    eprintln!("failover: first answer {gap:?} after the kill");
}
