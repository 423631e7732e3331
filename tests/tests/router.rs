//! A deployment behind a Zenoh router, opened by `polycbf router`'s own code with the
//! configs shipped in `config/`: robots connect to it as clients, servers as peers
//! (`replica-a.json5`) or, over mutual TLS, as clients too (`replica-mtls.json5`).
//!
//! Over mutual TLS (`router-mtls-acl.json5`) the router holds the access control, since a
//! server behind it sees only the router's link. Refused is "no reply" or "nothing
//! arrives" within a few seconds, each beside its allowed control through the same router.

use std::time::Duration;

use polycbf_cli::cli::router;
use polycbf_proto::*;
use polycbf_tests::deploy::*;
use polycbf_tests::*;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::Wait;

/// `endpoint` as a json5 list of one.
fn list(endpoint: &str) -> String {
    format!("[{}]", quoted(endpoint))
}

/// A router of `config` (a shipped one with its overrides), and the endpoint to reach it.
async fn start_router(config: zenoh::Config) -> (router::Router, String) {
    let router = tokio::time::timeout(TIMEOUT, router::open(config))
        .await
        .expect("router start timed out")
        .unwrap();
    let endpoint = router.listening()[0].to_string();
    assert!(router.banner().contains(&endpoint), "{}", router.banner());
    (router, endpoint)
}

/// The plain deployment: `polycbf router --config config/router.json5 --listen
/// tcp/127.0.0.1:0`, a server of `replica-a.json5` connecting to it, and a client of
/// `robot-client.json5` served through it: status, a map write, a filter.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_is_served_through_the_router() {
    let data = tempfile::tempdir().unwrap();
    let args = ConnectArgs {
        config: Some(shipped("router.json5")),
        listen: vec!["tcp/127.0.0.1:0".into()],
        ..ConnectArgs::default()
    };
    let (router, endpoint) = start_router(router::config(&args).unwrap()).await;
    let server = serve(
        example(
            "replica-a.json5",
            &[
                ("connect/endpoints", list(&endpoint)),
                ("listen/endpoints", list("tcp/127.0.0.1:0")),
            ],
        ),
        data.path(),
    )
    .await;
    let robot = open(example(
        "robot-client.json5",
        &[("connect/endpoints", list(&endpoint))],
    ))
    .await
    .expect("the client connects to the router");

    assert!(answered(&robot).await, "status through the router");
    assert!(
        matches!(write_map(&robot, "m").await, Some(Ok(_))),
        "a map write through the router"
    );
    let reply: FilterReply = get(
        &robot,
        &Keys::default().filter("m", "r7"),
        Some(&request([0.0, 0.0])),
        Format::Json,
    )
    .await
    .unwrap();
    assert!(reply.u.iter().all(|u| u.is_finite()), "{reply:?}");
    let served = server.filters_served();
    assert_eq!(
        served.inline + served.by_workers,
        1,
        "the server answered it"
    );

    server.stop().await.unwrap();
    router.close().await.unwrap();
}

/// The keys of every sample `subscriber` receives within `window`.
async fn received(
    subscriber: &zenoh::pubsub::Subscriber<
        zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>,
    >,
    window: Duration,
) -> Vec<String> {
    let deadline = tokio::time::Instant::now() + window;
    let mut keys = Vec::new();
    while let Ok(Ok(sample)) = tokio::time::timeout_at(deadline, subscriber.recv_async()).await {
        keys.push(sample.key_expr().to_string());
    }
    keys
}

/// The payloads of every reply to a get of `key` sent to all queryables.
async fn from_all(session: &zenoh::Session, key: &str) -> Vec<String> {
    let replies = session
        .get(key)
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(Duration::from_secs(3))
        .await
        .unwrap();
    let mut payloads = Vec::new();
    while let Ok(Ok(reply)) = tokio::time::timeout(TIMEOUT, replies.recv_async()).await {
        if let Ok(sample) = reply.result() {
            payloads.push(sample.payload().try_to_string().unwrap().into_owned());
        }
    }
    payloads
}

/// Over mutual TLS with the access control at the router: a server connected as
/// `replica` answers robot r7 (a client, told apart by its certificate's common name) for
/// its own filter, while r7 cannot write a map nor reach the servers' own keys
/// (`polycbf/replica/**`): its put there arrives nowhere, its query is not answered, its
/// queryable there is not asked. A second `replica` session is the control for each.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_router_keeps_robots_off_the_replicas_keys() {
    let certs = tempfile::tempdir().unwrap();
    let data = tempfile::tempdir().unwrap();
    let pki = Pki::new(certs.path());
    for name in ["router", "replica", "operator", "r7"] {
        pki.leaf(name);
    }
    let ca = (
        "transport/link/tls/root_ca_certificate",
        quoted(&pki.path("ca.pem")),
    );
    let (router, endpoint) = start_router(example(
        "router-mtls-acl.json5",
        &[
            ("listen/endpoints", list("tls/127.0.0.1:0")),
            ca.clone(),
            (
                "transport/link/tls/listen_certificate",
                quoted(&pki.path("router.pem")),
            ),
            (
                "transport/link/tls/listen_private_key",
                quoted(&pki.path("router-key.pem")),
            ),
        ],
    ))
    .await;
    // The shipped client config `file` to the router, as `cn`, with `more` on top.
    let as_cn = |file: &str, cn: &str, more: &[(&str, String)]| {
        let mut overrides = vec![
            ("connect/endpoints", list(&endpoint)),
            ca.clone(),
            (
                "transport/link/tls/connect_certificate",
                quoted(&pki.path(&format!("{cn}.pem"))),
            ),
            (
                "transport/link/tls/connect_private_key",
                quoted(&pki.path(&format!("{cn}-key.pem"))),
            ),
        ];
        overrides.extend_from_slice(more);
        example(file, &overrides)
    };
    let server = serve(as_cn("replica-mtls.json5", "replica", &[]), data.path()).await;
    let other = open(as_cn("replica-mtls.json5", "replica", &[]))
        .await
        .expect("a second replica opens");
    assert!(linked(&other).await, "the second replica is linked");

    let client = [("mode", quoted("client"))];
    let operator = open(as_cn("operator-mtls.json5", "operator", &client))
        .await
        .expect("the operator opens");
    assert!(answered(&operator).await, "the operator is served");
    assert!(
        matches!(write_map(&operator, "m").await, Some(Ok(_))),
        "the operator writes a map"
    );
    let robot = open(as_cn("robot-mtls.json5", "r7", &client))
        .await
        .expect("r7 connects to the router as a client");
    assert!(answered(&robot).await, "r7 reads status");
    let reply: FilterReply = get(
        &robot,
        &Keys::default().filter("m", "r7"),
        Some(&request([0.0, 0.0])),
        Format::Json,
    )
    .await
    .unwrap();
    assert!(reply.u.iter().all(|u| u.is_finite()), "{reply:?}");

    // The server side of polycbf/replica/**: a subscriber, and a catch-up queryable.
    let heard = server
        .session()
        .declare_subscriber("polycbf/replica/**")
        .await
        .unwrap();
    let _catch_up = server
        .session()
        .declare_queryable("polycbf/replica/maps/*")
        .callback(|q| {
            let _ = q.reply(q.key_expr().clone(), "server").wait();
        })
        .await
        .unwrap();
    // Let the declarations reach the router (a control below fails if they have not).
    tokio::time::sleep(Duration::from_millis(200)).await;

    robot.put("polycbf/replica/maps/x", "robot").await.unwrap();
    other
        .put("polycbf/replica/maps/y", "replica")
        .await
        .unwrap();
    let (written, asked, arrived) = tokio::join!(
        write_map(&robot, "m"),
        ask::<()>(&robot, "polycbf/replica/maps/x".into(), None),
        received(&heard, Duration::from_secs(1)),
    );
    assert!(written.is_none(), "r7 wrote a map: {written:?}");
    assert!(asked.is_none(), "r7 was answered on the replicas' key");
    // The servers themselves put on these keys too: look for the two puts above only.
    assert!(
        arrived.iter().any(|k| k == "polycbf/replica/maps/y"),
        "the replica's put arrived: {arrived:?}"
    );
    assert!(
        !arrived.iter().any(|k| k == "polycbf/replica/maps/x"),
        "r7's put reached the server"
    );

    // A queryable of r7's on the replicas' keys is not asked (r7's own gets would be
    // answered by it in its session, hence after the get above).
    let _impostor = robot
        .declare_queryable("polycbf/replica/maps/*")
        .callback(|q| {
            let _ = q.reply(q.key_expr().clone(), "robot").wait();
        })
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let catch_up = from_all(&other, "polycbf/replica/maps/z").await;
    assert!(
        catch_up.iter().any(|p| p == "server"),
        "the replicas' catch-up: {catch_up:?}"
    );
    assert!(
        !catch_up.iter().any(|p| p == "robot"),
        "the replicas' catch-up reached r7's queryable"
    );

    let map: MapState = get::<(), _>(&operator, &Keys::default().map("m"), None, Format::Json)
        .await
        .unwrap();
    assert_eq!(map.version, 1, "r7's write changed nothing");
    server.stop().await.unwrap();
    router.close().await.unwrap();
}
