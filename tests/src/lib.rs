//! Helpers for the end-to-end tests: a server on a free loopback port, a client session,
//! and a `get` that treats "no reply" as the failure it is. Every await has a timeout.
#![allow(missing_docs)]

pub mod deploy;

use std::net::TcpListener;
use std::path::Path;
use std::time::Duration;

use polycbf_proto::{
    version_attachment, ConnectArgs, ErrorReply, Format, MapUpdate, ObstacleSpec, ParamsPatch,
};
use polycbf_server::{start, RunningServer, ServerConfig};
use serde::de::DeserializeOwned;
use serde::Serialize;
use zenoh::bytes::Encoding;

/// A square obstacle `id` of half-side `r` about `(cx, cy)`.
pub fn square(id: &str, cx: f64, cy: f64, r: f64) -> ObstacleSpec {
    ObstacleSpec {
        id: id.into(),
        vertices: vec![
            [cx - r, cy - r],
            [cx + r, cy - r],
            [cx + r, cy + r],
            [cx - r, cy + r],
        ]
        .into(),
    }
}

/// The tests' hall: boxes `box-a` and `box-b`, then `more`, with `γ = 2`, `d_safe = 0.05`
/// and the triangle shape `tri`.
pub fn hall_with(more: impl IntoIterator<Item = ObstacleSpec>) -> MapUpdate {
    let mut obstacles = vec![
        square("box-a", 2.0, 0.0, 0.5),
        square("box-b", -1.0, 3.0, 0.7),
    ];
    obstacles.extend(more);
    MapUpdate {
        obstacles: Some(obstacles),
        defaults: Some(ParamsPatch {
            gamma: Some(2.0),
            d_safe: Some(0.05),
            ..ParamsPatch::default()
        }),
        shapes: Some(
            [(
                "tri".to_string(),
                vec![[0.45, 0.0], [-0.3, 0.3], [-0.3, -0.3]].into(),
            )]
            .into(),
        ),
        ..MapUpdate::default()
    }
}

/// Longest any single await may take in a test.
pub const TIMEOUT: Duration = Duration::from_secs(10);

/// A free TCP port on 127.0.0.1 (bind, read, release).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A server listening on `tcp/127.0.0.1:{port}` with maps under `dir`, no demo map.
pub async fn start_server(dir: &Path, port: u16) -> RunningServer {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut config = ServerConfig::new(
        ConnectArgs::listen_on(&endpoint).to_config().unwrap(),
        dir.to_path_buf(),
    );
    config.seed_demo = false;
    tokio::time::timeout(TIMEOUT, start(config))
        .await
        .expect("server start timed out")
        .unwrap()
}

/// A peer session connected to the server, scouting off, once `status` answers.
pub async fn client(port: u16) -> zenoh::Session {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let config = ConnectArgs::connect_to(&endpoint).to_config().unwrap();
    let session = tokio::time::timeout(TIMEOUT, zenoh::open(config))
        .await
        .expect("open timed out")
        .unwrap();
    let deadline = tokio::time::Instant::now() + TIMEOUT;
    loop {
        if raw_get(
            &session,
            "polycbf/status",
            None,
            Format::Json,
            Some(version_attachment()),
        )
        .await
        .is_some()
        {
            return session;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "server never answered status"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The outcome of a get: the reply payload, or the error reply.
pub type Outcome = Result<Vec<u8>, Vec<u8>>;

/// One get; `None` when no reply came (no queryable, or the timeout).
pub async fn raw_get(
    session: &zenoh::Session,
    key: &str,
    payload: Option<Vec<u8>>,
    format: Format,
    attachment: Option<Vec<u8>>,
) -> Option<Outcome> {
    let mut get = session
        .get(key)
        .timeout(Duration::from_secs(5))
        .encoding(Encoding::from(format.encoding()));
    if let Some(p) = payload {
        get = get.payload(p);
    }
    if let Some(a) = attachment {
        get = get.attachment(a);
    }
    let replies = tokio::time::timeout(TIMEOUT, get)
        .await
        .expect("get timed out")
        .unwrap();
    let reply = tokio::time::timeout(TIMEOUT, replies.recv_async())
        .await
        .expect("reply timed out")
        .ok()?;
    Some(match reply.result() {
        Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
        Err(err) => Err(err.payload().to_bytes().into_owned()),
    })
}

/// A typed get in `format`; panics when no reply comes.
pub async fn get<Req: Serialize, Rep: DeserializeOwned>(
    session: &zenoh::Session,
    key: &str,
    request: Option<&Req>,
    format: Format,
) -> Result<Rep, ErrorReply> {
    let payload = request.map(|r| format.encode(r));
    match raw_get(session, key, payload, format, Some(version_attachment())).await {
        Some(Ok(bytes)) => Ok(format.decode_reply(&bytes).expect("a well-formed reply")),
        Some(Err(bytes)) => Err(format
            .decode_reply(&bytes)
            .expect("a well-formed error reply")),
        None => panic!("no reply to {key}"),
    }
}
