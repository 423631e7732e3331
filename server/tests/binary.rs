//! The `polycbf-server` binary: starts with flags, seeds the demo map, answers over
//! Zenoh, and exits 0 on SIGTERM after finishing what it was doing.

use std::net::TcpListener;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use polycbf_proto::ConnectArgs;
use polycbf_proto::{version_attachment, Format, Keys, StatusReply};
use zenoh::bytes::Encoding;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn binary_serves_the_demo_map_and_stops_cleanly_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut child = Command::new(env!("CARGO_BIN_EXE_polycbf-server"))
        .args(["--listen", &endpoint, "--data"])
        .arg(dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();

    let session = zenoh::open(ConnectArgs::connect_to(&endpoint).to_config().unwrap())
        .await
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let status: StatusReply = loop {
        let replies = session
            .get(Keys::default().status())
            .encoding(Encoding::APPLICATION_JSON)
            .attachment(version_attachment())
            .timeout(Duration::from_secs(2))
            .await
            .unwrap();
        let reply = tokio::time::timeout(Duration::from_secs(3), replies.recv_async()).await;
        if let Ok(Ok(reply)) = reply {
            let bytes = reply.result().unwrap().payload().to_bytes().into_owned();
            break Format::Json.decode_reply(&bytes).unwrap();
        }
        assert!(Instant::now() < deadline, "the server never answered");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(status.maps.len(), 1);
    assert_eq!(status.maps[0].map, "warehouse");
    assert!(dir.path().join("warehouse.json").exists());

    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let deadline = Instant::now() + Duration::from_secs(15);
    let exit = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("the server did not stop within 15 s of SIGTERM");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(exit.success(), "exit status {exit}");
    session.close().await.unwrap();
}
