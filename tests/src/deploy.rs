//! What the deployment tests share: a test CA and its leaf certificates (rcgen), the
//! example configs shipped in `config/` with overrides, servers and sessions on them, and
//! the requests whose refusal is "no reply within a few seconds".

use std::net::{IpAddr, Ipv4Addr};
use std::path::{Path, PathBuf};
use std::time::Duration;

use polycbf_proto::*;
use polycbf_server::{start, RunningServer, ServerConfig};
use rcgen::{BasicConstraints, Certificate, CertificateParams, DnType, IsCa, KeyPair, SanType};

use crate::{raw_get, Outcome, TIMEOUT};

/// A test CA and the leaf certificates signed by it, as PEM files in one directory.
pub struct Pki {
    dir: PathBuf,
    ca: Certificate,
    ca_key: KeyPair,
}

impl std::fmt::Debug for Pki {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pki")
            .field("dir", &self.dir)
            .finish_non_exhaustive()
    }
}

impl Pki {
    /// A fresh CA, written to `dir` as `ca.pem`.
    pub fn new(dir: &Path) -> Self {
        let ca_key = KeyPair::generate().unwrap();
        let mut params = CertificateParams::new(Vec::<String>::new()).unwrap();
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params
            .distinguished_name
            .push(DnType::CommonName, "polycbf test CA");
        let ca = params.self_signed(&ca_key).unwrap();
        std::fs::write(dir.join("ca.pem"), ca.pem()).unwrap();
        Self {
            dir: dir.to_path_buf(),
            ca,
            ca_key,
        }
    }

    /// `{name}.pem` and `{name}-key.pem`, common name `name`, valid for 127.0.0.1 and
    /// localhost.
    pub fn leaf(&self, name: &str) {
        let key = KeyPair::generate().unwrap();
        let mut params = CertificateParams::new(vec!["localhost".to_string()]).unwrap();
        params
            .subject_alt_names
            .push(SanType::IpAddress(IpAddr::V4(Ipv4Addr::LOCALHOST)));
        params.distinguished_name.push(DnType::CommonName, name);
        let cert = params.signed_by(&key, &self.ca, &self.ca_key).unwrap();
        std::fs::write(self.dir.join(format!("{name}.pem")), cert.pem()).unwrap();
        std::fs::write(
            self.dir.join(format!("{name}-key.pem")),
            key.serialize_pem(),
        )
        .unwrap();
    }

    /// The path of `file` in the certificates' directory.
    pub fn path(&self, file: &str) -> String {
        self.dir.join(file).display().to_string()
    }
}

/// The path of the shipped example config `file`, in `config/`.
pub fn shipped(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config")
        .join(file)
}

/// A shipped example config, with the settings of `overrides` (key, json5) on top.
pub fn example(file: &str, overrides: &[(&str, String)]) -> zenoh::Config {
    let mut config = zenoh::Config::from_file(shipped(file)).unwrap();
    for (key, value) in overrides {
        config
            .insert_json5(key, value)
            .unwrap_or_else(|e| panic!("{file}: {key} = {value}: {e}"));
    }
    check_supported(&config).unwrap();
    config
}

/// `s` as a json5 string.
pub fn quoted(s: &str) -> String {
    serde_json::to_string(s).unwrap()
}

/// A server on `config` with its maps under `data`, no demo map.
pub async fn serve(config: zenoh::Config, data: &Path) -> RunningServer {
    let mut config = ServerConfig::new(config, data.to_path_buf());
    config.seed_demo = false;
    tokio::time::timeout(TIMEOUT, start(config))
        .await
        .expect("server start timed out")
        .unwrap()
}

/// A session with `config`, or `None` if Zenoh would not open one.
pub async fn open(config: zenoh::Config) -> Option<zenoh::Session> {
    tokio::time::timeout(TIMEOUT, zenoh::open(config))
        .await
        .expect("open timed out")
        .ok()
}

/// Whether `session` gets a status reply within a few seconds (retrying while the link
/// comes up).
pub async fn answered(session: &zenoh::Session) -> bool {
    for _ in 0..20 {
        let outcome = raw_get(
            session,
            "polycbf/status",
            None,
            Format::Json,
            Some(version_attachment()),
        )
        .await;
        if outcome.is_some() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    false
}

/// Whether `session` is linked to a peer or a router (the server, or the router in front
/// of it) within [`TIMEOUT`]: for an identity that may not even ask `status`, so that its
/// refusals are access control's and not a link still coming up.
pub async fn linked(session: &zenoh::Session) -> bool {
    let deadline = tokio::time::Instant::now() + TIMEOUT;
    while tokio::time::Instant::now() < deadline {
        let info = session.info();
        if info.peers_zid().await.next().is_some() || info.routers_zid().await.next().is_some() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    false
}

/// A map with one box, the shape `tri`, and entries in the fleet table kept for a minute,
/// longer than any test here.
fn hall() -> MapUpdate {
    MapUpdate {
        obstacles: Some(vec![ObstacleSpec {
            id: "box".into(),
            vertices: vec![[2.0, -0.5], [3.0, -0.5], [3.0, 0.5], [2.0, 0.5]].into(),
        }]),
        shapes: Some(
            [(
                "tri".to_string(),
                vec![[0.45, 0.0], [-0.3, 0.3], [-0.3, -0.3]].into(),
            )]
            .into(),
        ),
        defaults: Some(ParamsPatch {
            fleet_ttl_s: Some(60.0),
            ..ParamsPatch::default()
        }),
        ..MapUpdate::default()
    }
}

/// A robot of shape `tri` at `at`, heading for +x.
pub fn request(at: [f64; 2]) -> FilterRequest {
    FilterRequest {
        shape: ShapeRef::Named("tri".into()),
        model: "single_integrator".into(),
        state: at.to_vec(),
        u_nom: vec![1.0, 0.0],
        params: None,
        reply: None,
    }
}

/// The map write of `map` on its admin key: its ack, or `None` when no reply came.
pub async fn write_map(session: &zenoh::Session, map: &str) -> Option<Outcome> {
    raw_get(
        session,
        &Keys::default().map_write(map),
        Some(Format::Json.encode(&hall())),
        Format::Json,
        Some(version_attachment()),
    )
    .await
}

/// One JSON get of `key` with `request`: its outcome, or `None` when no reply came. Takes
/// its arguments by value, so that several can run in one `tokio::join!`.
pub async fn ask<Req: serde::Serialize>(
    session: &zenoh::Session,
    key: String,
    request: Option<Req>,
) -> Option<Outcome> {
    raw_get(
        session,
        &key,
        request.map(|r| Format::Json.encode(&r)),
        Format::Json,
        Some(version_attachment()),
    )
    .await
}
