//! TLS, mutual TLS, login and access control through Zenoh's own config, with the example
//! configs shipped in `config/`: certificates are made here (rcgen) for a test CA, and
//! every session talks to the server on loopback.
//!
//! The mutual-TLS deployment (`server-mtls-acl.json5`) binds identities to what they may
//! do: a robot's certificate common name is its id and it may filter only as itself; the
//! fleet manager, the operator and the tracker each have their role; anyone else nothing.
//!
//! A refused client never gets a reply: Zenoh drops a link whose handshake fails, and a
//! query that access control denies is not routed. So "refused" is "no reply within a
//! few seconds", with the allowed request on the same server as the control.

use std::time::Duration;

use polycbf_client::Client;
use polycbf_proto::*;
use polycbf_server::RunningServer;
use polycbf_tests::deploy::*;
use polycbf_tests::*;

/// A batch of one robot, `b1`.
fn batch() -> BatchRequest {
    BatchRequest {
        robots: vec![BatchItem {
            robot: "b1".into(),
            request: request([0.0, -2.0]),
        }],
        deadline_ms: None,
    }
}

/// A person standing at `at` for 30 s.
fn person(at: [f64; 2]) -> AgentSample {
    AgentSample {
        shape: vec![[0.2, 0.15], [-0.2, 0.15], [-0.2, -0.15], [0.2, -0.15]],
        pose: [at[0], at[1], 0.0],
        velocity: [0.0, 0.0],
        max_speed: None,
        ttl_s: Some(30.0),
    }
}

/// The shipped client configs of `server-mtls-acl.json5`'s roles.
const ROBOT: &str = "robot-mtls.json5";
const FLEET_MANAGER: &str = "fleet-manager-mtls.json5";
const OPERATOR: &str = "operator-mtls.json5";
const TRACKER: &str = "tracker-mtls.json5";

/// A server on the shipped `server-mtls-acl.json5` with a test CA, and sessions of the
/// shipped client configs presenting certificates of that CA.
struct Site {
    pki: Pki,
    endpoint: String,
    server: RunningServer,
    _dirs: [tempfile::TempDir; 2],
}

impl Site {
    /// The server, and a certificate for each common name in `names`.
    async fn start(names: &[&str]) -> Self {
        let certs = tempfile::tempdir().unwrap();
        let data = tempfile::tempdir().unwrap();
        let pki = Pki::new(certs.path());
        pki.leaf("server");
        for name in names {
            pki.leaf(name);
        }
        let endpoint = format!("tls/127.0.0.1:{}", free_port());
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
        Self {
            pki,
            endpoint,
            server,
            _dirs: [certs, data],
        }
    }

    /// The client config `file` pointed at this server and CA, presenting the certificate
    /// of common name `cn`, or no certificate.
    fn config(&self, file: &str, cn: Option<&str>) -> zenoh::Config {
        let mut overrides = vec![
            ("connect/endpoints", format!("[{}]", quoted(&self.endpoint))),
            (
                "transport/link/tls/root_ca_certificate",
                quoted(&self.pki.path("ca.pem")),
            ),
        ];
        match cn {
            Some(cn) => {
                overrides.push((
                    "transport/link/tls/connect_certificate",
                    quoted(&self.pki.path(&format!("{cn}.pem"))),
                ));
                overrides.push((
                    "transport/link/tls/connect_private_key",
                    quoted(&self.pki.path(&format!("{cn}-key.pem"))),
                ));
            }
            None => {
                overrides.push(("transport/link/tls/enable_mtls", "false".into()));
                overrides.push(("transport/link/tls/connect_certificate", "null".into()));
                overrides.push(("transport/link/tls/connect_private_key", "null".into()));
            }
        }
        example(file, &overrides)
    }

    /// A session of `file` as `cn`, once it is linked to the server.
    async fn session(&self, file: &str, cn: &str) -> zenoh::Session {
        let session = open(self.config(file, Some(cn)))
            .await
            .unwrap_or_else(|| panic!("{cn}'s session opens"));
        assert!(linked(&session).await, "{cn} is never linked to the server");
        session
    }

    async fn stop(self) {
        self.server.stop().await.unwrap();
    }
}

/// The fleet table of map `m` as `session` reads it, once `until` holds of it (within
/// [`TIMEOUT`]), while `meanwhile` runs before every read.
async fn fleet_until<F: std::future::Future<Output = ()>>(
    session: &zenoh::Session,
    until: impl Fn(&FleetReply) -> bool,
    meanwhile: impl Fn() -> F,
) -> FleetReply {
    let deadline = tokio::time::Instant::now() + TIMEOUT;
    loop {
        meanwhile().await;
        let table: FleetReply =
            get::<(), _>(session, &Keys::default().fleet("m"), None, Format::Json)
                .await
                .unwrap();
        if until(&table) || tokio::time::Instant::now() > deadline {
            return table;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// `names`, sorted.
fn ids<'a>(names: impl IntoIterator<Item = &'a str>) -> Vec<&'a str> {
    let mut ids: Vec<&str> = names.into_iter().collect();
    ids.sort_unstable();
    ids
}

/// Robot r7's certificate lets it filter as r7, read maps and status, and nothing else:
/// it cannot speak for r8, send a batch, write a map, read the fleet table or put an
/// agent. Each refusal has its allowed control on the same server: r8 filters as r8, the
/// fleet manager batches and reads the fleet, the operator writes, the tracker's agent
/// shows up.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_speaks_only_for_its_own_id() {
    let site = Site::start(&["r7", "r8", "fleet-manager", "operator", "tracker"]).await;
    let keys = Keys::default();

    let operator = site.session(OPERATOR, "operator").await;
    assert!(answered(&operator).await, "the operator is served");
    let ack: MapAck = match write_map(&operator, "m").await {
        Some(Ok(bytes)) => Format::Json.decode_reply(&bytes).unwrap(),
        other => panic!("the operator's write: {other:?}"),
    };
    assert_eq!(ack.version, 1);

    let r7 = site.session(ROBOT, "r7").await;
    assert!(answered(&r7).await, "r7 reads status");
    let map: MapState = get::<(), _>(&r7, &keys.map("m"), None, Format::Json)
        .await
        .unwrap();
    assert_eq!(map.version, 1, "r7 reads the map");
    let reply: FilterReply = get(
        &r7,
        &keys.filter("m", "r7"),
        Some(&request([0.0, 0.0])),
        Format::Json,
    )
    .await
    .unwrap();
    assert!(reply.u.iter().all(|u| u.is_finite()));

    // Everything else r7 tries goes unanswered; the others' sessions open meanwhile.
    Client::new(r7.clone())
        .put_agent("m", "ghost", &person([-3.0, -3.0]))
        .await
        .unwrap();
    let ((as_r8, batched, written, fleet), fleet_manager, tracker, r8) = tokio::join!(
        async {
            tokio::join!(
                ask(&r7, keys.filter("m", "r8"), Some(request([0.0, 2.0]))),
                ask(&r7, keys.batch("m"), Some(batch())),
                write_map(&r7, "m"),
                ask::<()>(&r7, keys.fleet("m"), None),
            )
        },
        site.session(FLEET_MANAGER, "fleet-manager"),
        site.session(TRACKER, "tracker"),
        site.session(ROBOT, "r8"),
    );
    assert!(as_r8.is_none(), "r7 filtered as r8");
    assert!(batched.is_none(), "r7 sent a batch");
    assert!(written.is_none(), "r7 wrote a map");
    assert!(fleet.is_none(), "r7 read the fleet table");

    // The tracker's agent shows up in the fleet table; r7's does not, and r7's request as
    // r8 left no r8 there.
    let tracker = &Client::new(tracker);
    let table = fleet_until(
        &fleet_manager,
        |t| t.agents.iter().any(|a| a.id == "p1"),
        move || async move {
            tracker
                .put_agent("m", "p1", &person([-3.0, 3.0]))
                .await
                .unwrap()
        },
    )
    .await;
    assert_eq!(ids(table.agents.iter().map(|a| a.id.as_str())), ["p1"]);
    assert_eq!(ids(table.robots.iter().map(|r| r.id.as_str())), ["r7"]);

    let batched: BatchReply = get(
        &fleet_manager,
        &keys.batch("m"),
        Some(&batch()),
        Format::Json,
    )
    .await
    .unwrap();
    assert!(batched.results[0].ok().is_some(), "{batched:?}");
    let map: MapState = get::<(), _>(&operator, &keys.map("m"), None, Format::Json)
        .await
        .unwrap();
    assert_eq!(map.version, 1, "r7's write changed nothing");
    let reply: FilterReply = get(
        &r8,
        &keys.filter("m", "r8"),
        Some(&request([0.0, 2.0])),
        Format::Json,
    )
    .await
    .unwrap();
    assert!(reply.u.iter().all(|u| u.is_finite()));
    site.stop().await;
}

/// The other identities: the operator writes maps and reads the fleet but neither filters
/// nor batches; the fleet manager batches but neither writes maps nor filters; the
/// tracker is not even answered `status`; a certificate of the site's CA whose common
/// name the server does not know gets nothing (default deny), and a client without a
/// certificate is not let in.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_other_identity_gets_its_role_only() {
    let site = Site::start(&["fleet-manager", "operator", "tracker", "visitor"]).await;
    let keys = Keys::default();

    let operator = site.session(OPERATOR, "operator").await;
    assert!(answered(&operator).await, "the operator is served");
    assert!(
        matches!(write_map(&operator, "m").await, Some(Ok(_))),
        "the operator writes"
    );
    let fleet_manager = site.session(FLEET_MANAGER, "fleet-manager").await;
    assert!(
        answered(&fleet_manager).await,
        "the fleet manager is served"
    );
    assert!(
        matches!(
            ask(&fleet_manager, keys.batch("m"), Some(batch())).await,
            Some(Ok(_))
        ),
        "the fleet manager batches"
    );
    assert!(
        matches!(
            ask::<()>(&operator, keys.fleet("m"), None).await,
            Some(Ok(_))
        ),
        "the operator reads the fleet table"
    );
    let tracker = site.session(TRACKER, "tracker").await;
    let visitor = site.session(ROBOT, "visitor").await;

    let (op_filter, op_batch, fm_write, fm_filter, tracker_status, visitor_status) = tokio::join!(
        ask(&operator, keys.filter("m", "r7"), Some(request([0.0, 0.0]))),
        ask(&operator, keys.batch("m"), Some(batch())),
        write_map(&fleet_manager, "m"),
        ask(
            &fleet_manager,
            keys.filter("m", "r7"),
            Some(request([0.0, 0.0]))
        ),
        ask::<()>(&tracker, keys.status(), None),
        ask::<()>(&visitor, keys.status(), None),
    );
    assert!(op_filter.is_none(), "the operator filtered");
    assert!(op_batch.is_none(), "the operator batched");
    assert!(fm_write.is_none(), "the fleet manager wrote a map");
    assert!(fm_filter.is_none(), "the fleet manager filtered");
    assert!(tracker_status.is_none(), "the tracker read status");
    assert!(
        visitor_status.is_none(),
        "an unknown certificate read status"
    );

    let stranger = open(site.config(ROBOT, None)).await;
    if let Some(stranger) = &stranger {
        assert!(
            !answered(stranger).await,
            "a client without a certificate was served"
        );
    }
    site.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn login_over_tls_refuses_a_wrong_password() {
    let certs = tempfile::tempdir().unwrap();
    let data = tempfile::tempdir().unwrap();
    let pki = Pki::new(certs.path());
    pki.leaf("server");
    std::fs::write(
        certs.path().join("users.txt"),
        "r7:wheels-turn\noperator:maps-change\n",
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
        matches!(write_map(&operator, "m").await, Some(Ok(_))),
        "the operator writes"
    );

    let robot = open(login("r7", "wheels-turn")).await.expect("opens");
    assert!(answered(&robot).await, "the robot logs in");
    let keys = Keys::default();
    assert!(
        matches!(
            ask(&robot, keys.filter("m", "r7"), Some(request([0.0, 0.0]))).await,
            Some(Ok(_))
        ),
        "r7 filters as r7"
    );
    let (written, as_r8) = tokio::join!(
        write_map(&robot, "m"),
        ask(&robot, keys.filter("m", "r8"), Some(request([0.0, 2.0]))),
    );
    assert!(written.is_none(), "a robot may not write maps");
    assert!(as_r8.is_none(), "r7 filtered as r8");

    let wrong = open(login("r7", "guess")).await;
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
