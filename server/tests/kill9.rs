//! Acknowledged map writes survive SIGKILL: the real server binary is killed at random
//! moments while this test writes maps, restarted, and every map must come back at its
//! last acknowledged version and content (or, for the one write whose reply the kill
//! cut off, at that write).

use std::collections::BTreeMap;
use std::net::TcpListener;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use polycbf_proto::{version_attachment, ConnectArgs, ErrorReply, Keys, MapAck, MapState};
use polycbf_server::store::QUARANTINE_DIR;
use rand::{Rng, SeedableRng};
use zenoh::bytes::Encoding;

const CYCLES: usize = 5;
const MAPS: [&str; 3] = ["m0", "m1", "m2"];

fn spawn_server(dir: &Path, endpoint: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_polycbf-server"))
        .args([
            "--no-demo",
            "--workers",
            "2",
            "--listen",
            endpoint,
            "--data",
        ])
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// One get on `key`; `None` when no reply came within `wait`.
async fn ask(
    session: &zenoh::Session,
    key: &str,
    payload: Option<Vec<u8>>,
    wait: Duration,
) -> Option<Result<Vec<u8>, Vec<u8>>> {
    let mut get = session
        .get(key)
        .encoding(Encoding::APPLICATION_JSON)
        .attachment(version_attachment())
        .timeout(wait);
    if let Some(p) = payload {
        get = get.payload(p);
    }
    let replies = tokio::time::timeout(wait, get).await.ok()?.ok()?;
    let reply = tokio::time::timeout(wait * 2, replies.recv_async())
        .await
        .ok()?
        .ok()?;
    Some(match reply.result() {
        Ok(s) => Ok(s.payload().to_bytes().into_owned()),
        Err(e) => {
            let bytes = e.payload().to_bytes().into_owned();
            // A query whose server died under it ends in Zenoh's own error ("Timeout"),
            // not the service's JSON: that is no answer.
            serde_json::from_slice::<ErrorReply>(&bytes).ok()?;
            Err(bytes)
        }
    })
}

/// A session to the server, once it answers `status`.
async fn connect(endpoint: &str) -> zenoh::Session {
    let config = ConnectArgs::connect_to(endpoint).to_config().unwrap();
    let session = tokio::time::timeout(Duration::from_secs(10), zenoh::open(config))
        .await
        .expect("open timed out")
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while ask(
        &session,
        &Keys::default().status(),
        None,
        Duration::from_millis(500),
    )
    .await
    .is_none()
    {
        assert!(Instant::now() < deadline, "the server never answered");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    session
}

/// The write numbered `seq`: its one obstacle names it.
fn update(seq: u64) -> Vec<u8> {
    let x = seq as f64;
    format!(
        r#"{{"obstacles": [{{"id": "w{seq}", "vertices": [[{x}, 0], [{x}.5, 0], [{x}, 1]]}}]}}"#
    )
    .into_bytes()
}

/// What the test knows of one map: its last acknowledged (version, write), and the write
/// whose reply never came.
#[derive(Debug, Default)]
struct Known {
    acked: Option<(u64, u64)>,
    unknown: Option<u64>,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn acknowledged_writes_survive_kill_9() {
    let dir = tempfile::tempdir().unwrap();
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let keys = Keys::default();
    let mut rng = rand::rngs::StdRng::seed_from_u64(15);
    let mut known: BTreeMap<&str, Known> = MAPS.iter().map(|m| (*m, Known::default())).collect();
    let (mut seq, mut acked, mut checked) = (0u64, 0u64, 0usize);

    for cycle in 0..=CYCLES {
        let mut server = spawn_server(dir.path(), &endpoint);
        let session = connect(&endpoint).await;
        // Every map as the last cycle left it.
        for (map, k) in known.iter_mut() {
            let got = ask(&session, &keys.map(map), None, Duration::from_secs(5))
                .await
                .expect("a read after restart is answered");
            let state: Option<MapState> = got.ok().map(|b| serde_json::from_slice(&b).unwrap());
            let found = state.map(|s| (s.version, s.obstacles[0].id.clone()));
            let after_unknown = k.unknown.map(|w| (k.acked.map_or(1, |(v, _)| v + 1), w));
            let want = k.acked.map(|(v, w)| (v, format!("w{w}")));
            if found != want {
                let landed = after_unknown.map(|(v, w)| (v, format!("w{w}")));
                assert_eq!(
                    found, landed,
                    "map {map} after cycle {cycle}: acknowledged {want:?}"
                );
                k.acked = after_unknown;
            }
            k.unknown = None;
            checked += 1;
        }
        if cycle == CYCLES {
            let _ = server.kill();
            let _ = server.wait();
            break;
        }
        // Writes, until the kill, at a moment no write chose, cuts one off.
        let kill_after = Duration::from_millis(rng.gen_range(300..1200));
        let pid = server.id().to_string();
        let killer = std::thread::spawn(move || {
            std::thread::sleep(kill_after);
            let killed = Command::new("kill").args(["-KILL", &pid]).status();
            assert!(killed.unwrap().success());
        });
        loop {
            seq += 1;
            let map = MAPS[seq as usize % MAPS.len()];
            let k = known.get_mut(map).unwrap();
            let reply = ask(
                &session,
                &keys.map_write(map),
                Some(update(seq)),
                Duration::from_secs(1),
            )
            .await;
            match reply {
                Some(Ok(bytes)) => {
                    let ack: MapAck = serde_json::from_slice(&bytes).unwrap();
                    let expected = k.acked.map_or(1, |(v, _)| v + 1);
                    assert_eq!(ack.version, expected, "write {seq} to {map}");
                    k.acked = Some((ack.version, seq));
                    acked += 1;
                }
                Some(Err(bytes)) => {
                    let e: ErrorReply = serde_json::from_slice(&bytes).unwrap();
                    panic!("write {seq} to {map} refused: {e:?}");
                }
                None => {
                    k.unknown = Some(seq);
                    break;
                }
            }
        }
        killer.join().unwrap();
        server.wait().unwrap();
        session.close().await.unwrap();
    }

    // A kill leaves at most temporary files behind; no map file was ever damaged.
    let set_aside: Vec<String> = std::fs::read_dir(dir.path().join(QUARANTINE_DIR))
        .map(|d| {
            d.map(|e| e.unwrap().file_name().into_string().unwrap())
                .collect()
        })
        .unwrap_or_default();
    for name in &set_aside {
        assert!(
            name.starts_with('.') && name.contains(".tmp."),
            "{name} was set aside"
        );
    }
    eprintln!(
        "{CYCLES} kill -9 cycles: {seq} writes sent, {acked} acknowledged, {checked} map \
         checks after restart, {} temporary files set aside",
        set_aside.len()
    );
    assert!(acked > 0);
}
