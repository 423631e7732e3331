//! TLS, mutual TLS, login and access control through Zenoh's own config, with the example
//! configs shipped in `config/`: certificates are made here (rcgen) for a test CA, and
//! every session talks to the server on loopback.
//!
//! A refused client never gets a reply: Zenoh drops a link whose handshake fails, and a
//! query that access control denies is not routed. So "refused" is "no reply within a
//! few seconds", with the allowed request on the same server as the control.

use std::net::{IpAddr, Ipv4Addr};
use std::path::{Path, PathBuf};
use std::time::Duration;

use polycbf_proto::*;
use polycbf_server::{start, RunningServer, ServerConfig};
use polycbf_tests::*;
use rcgen::{BasicConstraints, Certificate, CertificateParams, DnType, IsCa, KeyPair, SanType};

/// A test CA and the leaf certificates signed by it, as PEM files in one directory.
struct Pki {
    dir: PathBuf,
    ca: Certificate,
    ca_key: KeyPair,
}

impl Pki {
    fn new(dir: &Path) -> Self {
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
    fn leaf(&self, name: &str) {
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

    fn path(&self, file: &str) -> String {
        self.dir.join(file).display().to_string()
    }
}

/// A shipped example config, with the settings of `overrides` (key, json5) on top.
fn example(file: &str, overrides: &[(&str, String)]) -> zenoh::Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config")
        .join(file);
    let mut config = zenoh::Config::from_file(&path).unwrap();
    for (key, value) in overrides {
        config
            .insert_json5(key, value)
            .unwrap_or_else(|e| panic!("{file}: {key} = {value}: {e}"));
    }
    check_supported(&config).unwrap();
    config
}

fn quoted(s: &str) -> String {
    serde_json::to_string(s).unwrap()
}

async fn serve(config: zenoh::Config, data: &Path) -> RunningServer {
    let mut config = ServerConfig::new(config, data.to_path_buf());
    config.seed_demo = false;
    tokio::time::timeout(TIMEOUT, start(config))
        .await
        .expect("server start timed out")
        .unwrap()
}

/// A session with `config`, or `None` if Zenoh would not open one.
async fn open(config: zenoh::Config) -> Option<zenoh::Session> {
    tokio::time::timeout(TIMEOUT, zenoh::open(config))
        .await
        .expect("open timed out")
        .ok()
}

/// Whether `session` gets a status reply within a few seconds (retrying while the link
/// comes up).
async fn answered(session: &zenoh::Session) -> bool {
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

fn hall() -> MapUpdate {
    MapUpdate {
        obstacles: Some(vec![ObstacleSpec {
            id: "box".into(),
            vertices: vec![[2.0, -0.5], [3.0, -0.5], [3.0, 0.5], [2.0, 0.5]],
        }]),
        shapes: Some(
            [(
                "tri".to_string(),
                vec![[0.45, 0.0], [-0.3, 0.3], [-0.3, -0.3]],
            )]
            .into(),
        ),
        ..MapUpdate::default()
    }
}

fn request() -> FilterRequest {
    FilterRequest {
        shape: ShapeRef::Named("tri".into()),
        model: "single_integrator".into(),
        state: vec![0.0, 0.0],
        u_nom: vec![1.0, 0.0],
        params: None,
    }
}

/// The map write on the admin key: its ack, or `None` when no reply came.
async fn write_map(session: &zenoh::Session) -> Option<Outcome> {
    raw_get(
        session,
        &Keys::default().map_write("hall"),
        Some(Format::Json.encode(&hall())),
        Format::Json,
        Some(version_attachment()),
    )
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mutual_tls_and_access_control_by_certificate() {
    let certs = tempfile::tempdir().unwrap();
    let data = tempfile::tempdir().unwrap();
    let pki = Pki::new(certs.path());
    for name in ["server", "robot-1", "operator"] {
        pki.leaf(name);
    }
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let server = serve(
        example(
            "server-mtls-acl.json5",
            &[
                ("listen/endpoints", format!("[{}]", quoted(&endpoint))),
                (
                    "transport/link/tls/root_ca_certificate",
                    quoted(&pki.path("ca.pem")),
                ),
                (
                    "transport/link/tls/listen_certificate",
                    quoted(&pki.path("server.pem")),
                ),
                (
                    "transport/link/tls/listen_private_key",
                    quoted(&pki.path("server-key.pem")),
                ),
            ],
        ),
        data.path(),
    )
    .await;
    let client = |file: &str, who: Option<&str>| {
        let mut overrides = vec![
            ("connect/endpoints", format!("[{}]", quoted(&endpoint))),
            (
                "transport/link/tls/root_ca_certificate",
                quoted(&pki.path("ca.pem")),
            ),
        ];
        match who {
            Some(who) => {
                overrides.push((
                    "transport/link/tls/connect_certificate",
                    quoted(&pki.path(&format!("{who}.pem"))),
                ));
                overrides.push((
                    "transport/link/tls/connect_private_key",
                    quoted(&pki.path(&format!("{who}-key.pem"))),
                ));
            }
            None => {
                overrides.push(("transport/link/tls/enable_mtls", "false".into()));
                overrides.push(("transport/link/tls/connect_certificate", "null".into()));
                overrides.push(("transport/link/tls/connect_private_key", "null".into()));
            }
        }
        example(file, &overrides)
    };

    // The operator writes the map, and reads it.
    let operator = open(client("operator-mtls.json5", Some("operator")))
        .await
        .expect("the operator's session opens");
    assert!(answered(&operator).await, "the operator is served");
    let ack: MapAck = match write_map(&operator).await {
        Some(Ok(bytes)) => Format::Json.decode_reply(&bytes).unwrap(),
        other => panic!("the operator's write: {other:?}"),
    };
    assert_eq!(ack.version, 1);

    // A robot filters, and its map write goes nowhere.
    let robot = open(client("robot-mtls.json5", Some("robot-1")))
        .await
        .expect("the robot's session opens");
    assert!(answered(&robot).await, "the robot is served");
    let reply: FilterReply = get(
        &robot,
        &Keys::default().filter("hall", "r1"),
        Some(&request()),
        Format::Json,
    )
    .await
    .unwrap();
    assert!(reply.u.iter().all(|u| u.is_finite()));
    assert!(
        write_map(&robot).await.is_none(),
        "a robot may not write maps"
    );
    let state: MapState = get::<(), _>(&operator, &Keys::default().map("hall"), None, Format::Json)
        .await
        .unwrap();
    assert_eq!(state.version, 1, "the robot's write changed nothing");

    // A client without a certificate is not let in.
    let stranger = open(client("robot-mtls.json5", None)).await;
    if let Some(stranger) = &stranger {
        assert!(
            !answered(stranger).await,
            "a client without a certificate was served"
        );
    }
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn login_over_tls_refuses_a_wrong_password() {
    let certs = tempfile::tempdir().unwrap();
    let data = tempfile::tempdir().unwrap();
    let pki = Pki::new(certs.path());
    pki.leaf("server");
    std::fs::write(
        certs.path().join("users.txt"),
        "robot-1:wheels-turn\noperator:maps-change\n",
    )
    .unwrap();
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let server = serve(
        example(
            "server-login.json5",
            &[
                ("listen/endpoints", format!("[{}]", quoted(&endpoint))),
                (
                    "transport/link/tls/listen_certificate",
                    quoted(&pki.path("server.pem")),
                ),
                (
                    "transport/link/tls/listen_private_key",
                    quoted(&pki.path("server-key.pem")),
                ),
                (
                    "transport/auth/usrpwd/dictionary_file",
                    quoted(&pki.path("users.txt")),
                ),
            ],
        ),
        data.path(),
    )
    .await;
    let login = |user: &str, password: &str| {
        let mut c = ConnectArgs::connect_to(&endpoint).to_config().unwrap();
        for (key, value) in [
            (
                "transport/link/tls/root_ca_certificate",
                quoted(&pki.path("ca.pem")),
            ),
            ("transport/auth/usrpwd/user", quoted(user)),
            ("transport/auth/usrpwd/password", quoted(password)),
        ] {
            c.insert_json5(key, &value).unwrap();
        }
        c
    };

    let operator = open(login("operator", "maps-change")).await.expect("opens");
    assert!(answered(&operator).await, "the operator logs in");
    assert!(
        matches!(write_map(&operator).await, Some(Ok(_))),
        "the operator writes"
    );

    let robot = open(login("robot-1", "wheels-turn")).await.expect("opens");
    assert!(answered(&robot).await, "the robot logs in");
    assert!(
        write_map(&robot).await.is_none(),
        "a robot may not write maps"
    );

    let wrong = open(login("robot-1", "guess")).await;
    if let Some(wrong) = &wrong {
        assert!(!answered(wrong).await, "a wrong password was let in");
    }
    let nobody = open(ConnectArgs::connect_to(&endpoint).to_config().unwrap()).await;
    if let Some(nobody) = &nobody {
        assert!(
            !answered(nobody).await,
            "a client that did not log in was let in"
        );
    }
    server.stop().await.unwrap();
}
