//! The service end to end: a real server on a free loopback port, real Zenoh sessions.

use polycbf_core::cbf::{CbfOrder, CbfParams, Scene};
use polycbf_core::flow::filter_keeping_right;
use polycbf_core::model::Model;
use polycbf_core::ConvexPolygon;
use polycbf_proto::*;
use polycbf_tests::*;

fn replace_all() -> MapUpdate {
    hall_with([])
}

fn request() -> FilterRequest {
    FilterRequest {
        shape: ShapeRef::Named("tri".into()),
        model: "unicycle".into(),
        state: vec![0.5, 0.2, 0.1, 0.8],
        u_nom: vec![0.3, 1.0],
        params: None,
        reply: None,
    }
}

async fn put(
    session: &zenoh::Session,
    map: &str,
    update: &MapUpdate,
) -> Result<MapAck, ErrorReply> {
    get(
        session,
        &Keys::default().map_write(map),
        Some(update),
        Format::Json,
    )
    .await
}

/// Maps are written on `admin/maps/{map}` only: a payload on the read key is refused
/// naming the write key; a request of an older version is refused `version_mismatch`; a
/// reply carries the version it speaks.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn map_writes_have_their_own_key() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let s = client(port).await;
    put(&s, "hall", &replace_all()).await.unwrap();
    let write = Format::Json.encode(&MapUpdate {
        delete: true,
        ..MapUpdate::default()
    });
    let outcome = raw_get(
        &s,
        "polycbf/maps/hall",
        Some(write.clone()),
        Format::Json,
        Some(version_attachment()),
    )
    .await
    .expect("a reply");
    let err: ErrorReply = Format::Json.decode_reply(&outcome.unwrap_err()).unwrap();
    assert_eq!(err.error.code, ErrorCode::BadRequest);
    assert!(
        err.error.message.contains("polycbf/admin/maps/hall"),
        "{}",
        err.error.message
    );
    // A client of an older protocol is told to upgrade, on any key.
    for version in [2, 3] {
        let outcome = raw_get(
            &s,
            "polycbf/maps/hall",
            Some(write.clone()),
            Format::Json,
            Some(attachment_of(version)),
        )
        .await
        .expect("a reply");
        let err: ErrorReply = Format::Json.decode_reply(&outcome.unwrap_err()).unwrap();
        assert_eq!(err.error.code, ErrorCode::VersionMismatch);
    }
    // The map is still there, and a read without an update on the write key is refused.
    let state: MapState = get::<(), _>(&s, "polycbf/maps/hall", None, Format::Json)
        .await
        .unwrap();
    assert_eq!(state.version, 1);
    let err = get::<(), MapState>(&s, "polycbf/admin/maps/hall", None, Format::Json)
        .await
        .unwrap_err();
    assert_eq!(err.error.code, ErrorCode::BadRequest);

    // The reply speaks the request's version.
    for version in [PROTOCOL_VERSION] {
        let replies = s
            .get("polycbf/maps/hall")
            .attachment(attachment_of(version))
            .timeout(std::time::Duration::from_secs(5))
            .await
            .unwrap();
        let reply = tokio::time::timeout(TIMEOUT, replies.recv_async())
            .await
            .unwrap()
            .unwrap();
        let attachment = reply.result().unwrap().attachment().unwrap().to_bytes();
        assert_eq!(attachment.as_ref(), attachment_of(version).as_slice());
    }
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn maps_put_get_and_versioning() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let s = client(port).await;
    let keys = Keys::default();

    let ack = put(&s, "hall", &replace_all()).await.unwrap();
    assert_eq!((ack.version, ack.obstacles), (1, 2));
    let state: MapState = get::<(), _>(&s, &keys.map("hall"), None, Format::Json)
        .await
        .unwrap();
    assert_eq!(state.version, 1);
    assert_eq!(state.obstacles, replace_all().obstacles.unwrap());
    assert_eq!(state.defaults.gamma, Some(2.0));

    let upsert = MapUpdate {
        upsert: Some(vec![
            square("box-a", 2.5, 0.0, 0.5),
            square("box-c", 0.0, -3.0, 0.4),
        ]),
        ..MapUpdate::default()
    };
    let ack = put(&s, "hall", &upsert).await.unwrap();
    assert_eq!((ack.version, ack.obstacles), (2, 3));
    let remove = MapUpdate {
        remove: Some(vec!["box-b".into()]),
        ..MapUpdate::default()
    };
    assert_eq!(put(&s, "hall", &remove).await.unwrap().version, 3);
    let state: MapState = get::<(), _>(&s, &keys.map("hall"), None, Format::Postcard)
        .await
        .unwrap();
    let ids: Vec<&str> = state.obstacles.iter().map(|o| o.id.as_str()).collect();
    assert_eq!(ids, ["box-a", "box-c"]);
    assert_eq!(state.obstacles[0].vertices.plane().unwrap()[0], [2.0, -0.5]);

    // A bad write is refused whole and changes nothing.
    let bad = MapUpdate {
        upsert: Some(vec![ObstacleSpec {
            id: "dart".into(),
            vertices: vec![[0.0, 0.0], [2.0, 0.0], [1.0, 0.5], [2.0, 2.0], [0.0, 2.0]].into(),
        }]),
        ..MapUpdate::default()
    };
    let err = put(&s, "hall", &bad).await.unwrap_err();
    assert_eq!(err.error.code, ErrorCode::BadPolygon);
    assert!(
        err.error.message.contains("dart") && err.error.message.contains("vertex 2"),
        "{}",
        err.error.message
    );
    let state: MapState = get::<(), _>(&s, &keys.map("hall"), None, Format::Json)
        .await
        .unwrap();
    assert_eq!(state.version, 3);

    let delete = MapUpdate {
        delete: true,
        ..MapUpdate::default()
    };
    assert_eq!(put(&s, "hall", &delete).await.unwrap().version, 0);
    let err = get::<(), MapState>(&s, &keys.map("hall"), None, Format::Json)
        .await
        .unwrap_err();
    assert_eq!(err.error.code, ErrorCode::UnknownMap);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn filter_equals_the_core_and_both_encodings_agree() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let s = client(port).await;
    put(&s, "hall", &replace_all()).await.unwrap();
    let key = Keys::default().filter("hall", "r1");
    // The unicycle's default is the high-order CBF; "order": "first" asks for the paper's.
    let first = FilterRequest {
        params: Some(ParamsPatch {
            order: Some(Order::First),
            ..ParamsPatch::default()
        }),
        ..request()
    };
    let shape = ConvexPolygon::new(&[[0.45, 0.0], [-0.3, 0.3], [-0.3, -0.3]]).unwrap();
    let obstacles: Vec<ConvexPolygon> = replace_all()
        .obstacles
        .unwrap()
        .iter()
        .map(|o| ConvexPolygon::new(o.vertices.plane().unwrap()).unwrap())
        .collect();
    for (r, order) in [
        (request(), CbfOrder::safe_default(Model::Unicycle)),
        (first, CbfOrder::FirstOrder),
    ] {
        let json: FilterReply = get(&s, &key, Some(&r), Format::Json).await.unwrap();
        let post: FilterReply = get(&s, &key, Some(&r), Format::Postcard).await.unwrap();

        // The core, by hand, with the map's defaults: the filter, and the rule of the road
        // (`keep_right`, on by default) for a robot it leaves held by an obstacle ahead.
        let params = CbfParams {
            gamma: 2.0,
            d_safe: 0.05,
            order,
            ..CbfParams::default()
        };
        let scene = Scene::obstacles(&obstacles);
        let want = filter_keeping_right(
            std::slice::from_ref(&shape),
            &scene,
            &Model::Unicycle.state(&r.state).unwrap(),
            &Model::Unicycle.input("u_nom", &r.u_nom).unwrap(),
            None,
            &params.checked(Model::Unicycle).unwrap(),
        )
        .unwrap()
        .step;

        for got in [&json, &post] {
            assert_eq!(got.status, polycbf_proto::FilterOutcome::Optimal);
            assert_eq!(got.map_version, 1);
            // Same computation on the same inputs; 1e-9 allows for JSON's shortest round
            // trip.
            for k in 0..2 {
                assert!(
                    (got.u[k] - want.u[k]).abs() < 1e-9,
                    "{order:?}: {:?} vs {:?}",
                    got.u,
                    want.u
                );
            }
            // The reply lists the pairs' own barriers, not the support barriers.
            let pairs: Vec<_> = want
                .barriers
                .iter()
                .filter(|b| b.support.is_none())
                .collect();
            assert_eq!(got.barriers.len(), pairs.len());
            for (g, w) in got.barriers.iter().zip(pairs) {
                assert!((g.h - w.h).abs() < 1e-9);
                for (a, b) in g.grad.iter().zip(w.grad.iter()) {
                    assert!((a - b).abs() < 1e-9);
                }
            }
        }
        assert_eq!(json.u, post.u);
        assert_eq!(json.barriers, post.barriers);
    }
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_robot_fails_alone_in_a_batch() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let s = client(port).await;
    put(&s, "hall", &replace_all()).await.unwrap();
    let bad = FilterRequest {
        model: "hovercraft".into(),
        ..request()
    };
    // Every barrier asked for, to compare the two good robots' lists.
    let full = || request().with_reply(ReplyParts::FULL);
    let batch = BatchRequest {
        robots: vec![
            BatchItem {
                robot: "r1".into(),
                request: full(),
            },
            BatchItem {
                robot: "r2".into(),
                request: bad,
            },
            BatchItem {
                robot: "r3".into(),
                request: full(),
            },
        ],
        deadline_ms: None,
    };
    for format in [Format::Json, Format::Postcard] {
        let reply: BatchReply = get(&s, &Keys::default().batch("hall"), Some(&batch), format)
            .await
            .unwrap();
        let robots: Vec<&str> = reply.results.iter().map(|r| r.robot.as_str()).collect();
        assert_eq!(robots, ["r1", "r2", "r3"]);
        assert!(reply.results[0].ok().is_some() && reply.results[2].ok().is_some());
        assert_eq!(
            reply.results[1].error().unwrap().code,
            ErrorCode::UnknownModel
        );
        let (a, b) = (
            reply.results[0].ok().unwrap(),
            reply.results[2].ok().unwrap(),
        );
        // The two good robots stand at one pose: each sees the other as its peer. Their
        // obstacle barriers are the same; their pair is evaluated once for both, so they
        // see it with the same sd and opposite normals (overlapping exactly, any facet of
        // least depth is a normal, and two evaluations could pick the same one for both,
        // pushing both robots one way).
        fn peers(r: &FilterReply) -> Vec<&str> {
            let peer = |b: &&BarrierReply| b.kind == BarrierKind::Peer;
            r.barriers
                .iter()
                .filter(peer)
                .map(|b| b.id.as_str())
                .collect()
        }
        assert_eq!((peers(a), peers(b)), (vec!["r3"], vec!["r1"]));
        let of = |r: &FilterReply, kind: BarrierKind| {
            let mut barriers: Vec<BarrierReply> = r
                .barriers
                .iter()
                .filter(|b| b.kind == kind)
                .cloned()
                .collect();
            barriers.iter_mut().for_each(|b| b.id.clear());
            barriers
        };
        assert_eq!(of(a, BarrierKind::Obstacle), of(b, BarrierKind::Obstacle));
        let (pa, pb) = (&of(a, BarrierKind::Peer)[0], &of(b, BarrierKind::Peer)[0]);
        assert_eq!((pa.h, pa.sd), (pb.h, pb.sd));
        // Unit normals, negated exactly.
        assert_eq!((pa.grad[0], pa.grad[1]), (-pb.grad[0], -pb.grad[1]));
    }
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bad_input_gets_its_code_and_the_server_keeps_serving() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let s = client(port).await;
    put(&s, "hall", &replace_all()).await.unwrap();
    let keys = Keys::default();
    let key = keys.filter("hall", "r1");
    let code_of = |o: Option<Outcome>, f: Format| -> ErrorCode {
        let bytes = o.expect("a reply").expect_err("an error reply");
        f.decode_reply::<ErrorReply>(&bytes).unwrap().error.code
    };
    let att = Some(version_attachment());

    let cases: Vec<(&str, Vec<u8>, ErrorCode)> = vec![
        ("bad JSON", b"{\"shape\": ".to_vec(), ErrorCode::BadRequest),
        (
            "unknown field",
            br#"{"shape": "tri", "model": "unicycle", "state": [0,0,0,0], "u_nom": [0,0], "speed": 1}"#.to_vec(),
            ErrorCode::BadRequest,
        ),
        (
            "unknown model",
            br#"{"shape": "tri", "model": "boat", "state": [0,0,0,0], "u_nom": [0,0]}"#.to_vec(),
            ErrorCode::UnknownModel,
        ),
        (
            "unknown shape",
            br#"{"shape": "truck", "model": "unicycle", "state": [0,0,0,0], "u_nom": [0,0]}"#.to_vec(),
            ErrorCode::UnknownShape,
        ),
        (
            "short state",
            br#"{"shape": "tri", "model": "unicycle", "state": [0,0,0], "u_nom": [0,0]}"#.to_vec(),
            ErrorCode::BadDimension,
        ),
        (
            "long input",
            br#"{"shape": "tri", "model": "unicycle", "state": [0,0,0,0], "u_nom": [0,0,0]}"#.to_vec(),
            ErrorCode::BadDimension,
        ),
        (
            "non-convex shape",
            br#"{"shape": [[0,0],[2,0],[1,0.5],[2,2],[0,2]], "model": "unicycle", "state": [0,0,0,0], "u_nom": [0,0]}"#.to_vec(),
            ErrorCode::BadPolygon,
        ),
        (
            "degenerate shape",
            br#"{"shape": [[0,0],[1,1],[2,2]], "model": "unicycle", "state": [0,0,0,0], "u_nom": [0,0]}"#.to_vec(),
            ErrorCode::BadPolygon,
        ),
        (
            "bad gamma",
            br#"{"shape": "tri", "model": "unicycle", "state": [0,0,0,0], "u_nom": [0,0], "params": {"gamma": -1}}"#.to_vec(),
            ErrorCode::BadParams,
        ),
        (
            "bad high-order gain",
            br#"{"shape": "tri", "model": "unicycle", "state": [0,0,0,0], "u_nom": [0,0], "params": {"order": {"high": {"alpha1": 0, "alpha2": 2}}}}"#.to_vec(),
            ErrorCode::BadParams,
        ),
        (
            "unknown order",
            br#"{"shape": "tri", "model": "unicycle", "state": [0,0,0,0], "u_nom": [0,0], "params": {"order": "third"}}"#.to_vec(),
            ErrorCode::BadRequest,
        ),
    ];
    for (what, payload, code) in cases {
        let o = raw_get(&s, &key, Some(payload), Format::Json, att.clone()).await;
        assert_eq!(code_of(o, Format::Json), code, "{what}");
    }
    // Over a limit: 100 vertices.
    let mut big = request();
    big.shape = ShapeRef::Vertices(
        (0..100)
            .map(|k| {
                let t = k as f64 * std::f64::consts::TAU / 100.0;
                [t.cos(), t.sin()]
            })
            .collect(),
    );
    let o = raw_get(
        &s,
        &key,
        Some(Format::Json.encode(&big)),
        Format::Json,
        att.clone(),
    )
    .await;
    assert_eq!(code_of(o, Format::Json), ErrorCode::LimitExceeded);
    // NaN cannot be written in JSON; postcard carries it.
    let nan = FilterRequest {
        state: vec![0.0, f64::NAN, 0.0, 0.0],
        ..request()
    };
    let o = raw_get(
        &s,
        &key,
        Some(Format::Postcard.encode(&nan)),
        Format::Postcard,
        att.clone(),
    )
    .await;
    assert_eq!(code_of(o, Format::Postcard), ErrorCode::NonFinite);
    // Unknown map, wrong protocol version, garbage postcard.
    let o = raw_get(
        &s,
        &keys.filter("nowhere", "r1"),
        Some(Format::Json.encode(&request())),
        Format::Json,
        att.clone(),
    )
    .await;
    assert_eq!(code_of(o, Format::Json), ErrorCode::UnknownMap);
    let o = raw_get(
        &s,
        &key,
        Some(Format::Json.encode(&request())),
        Format::Json,
        Some(b"polycbf/0".to_vec()),
    )
    .await;
    assert_eq!(code_of(o, Format::Json), ErrorCode::VersionMismatch);
    let o = raw_get(
        &s,
        &key,
        Some(vec![0xff, 0xff, 0xff]),
        Format::Postcard,
        att.clone(),
    )
    .await;
    assert_eq!(code_of(o, Format::Postcard), ErrorCode::BadRequest);

    // Still serving, the map intact, the errors counted.
    let ok: FilterReply = get(&s, &key, Some(&request()), Format::Json).await.unwrap();
    assert_eq!(ok.status, polycbf_proto::FilterOutcome::Optimal);
    let status: StatusReply = get::<(), _>(&s, &keys.status(), None, Format::Json)
        .await
        .unwrap();
    // The robots of the requests above may be held; how many is for other tests.
    let blocked = status
        .maps
        .first()
        .map(|m| (m.blocked_robots, m.longest_blocked_s));
    assert_eq!(
        status.maps,
        vec![MapSummary {
            map: "hall".into(),
            version: 1,
            obstacles: 2,
            blocked_robots: blocked.unwrap_or_default().0,
            longest_blocked_s: blocked.unwrap_or_default().1,
        }]
    );
    assert!(status.errors >= 13, "{status:?}");
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restart_keeps_every_map_and_version() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let s = client(port).await;
    put(&s, "hall", &replace_all()).await.unwrap();
    put(&s, "yard", &replace_all()).await.unwrap();
    let upsert = MapUpdate {
        upsert: Some(vec![square("box-z", 9.0, 9.0, 1.0)]),
        ..MapUpdate::default()
    };
    assert_eq!(put(&s, "yard", &upsert).await.unwrap().version, 2);
    s.close().await.unwrap();
    server.stop().await.unwrap();

    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let s = client(port).await;
    let status: StatusReply = get::<(), _>(&s, &Keys::default().status(), None, Format::Json)
        .await
        .unwrap();
    let versions: Vec<(String, u64, usize)> = status
        .maps
        .iter()
        .map(|m| (m.map.clone(), m.version, m.obstacles))
        .collect();
    assert_eq!(
        versions,
        [("hall".to_string(), 1, 2), ("yard".to_string(), 2, 3)]
    );
    let state: MapState = get::<(), _>(&s, &Keys::default().map("yard"), None, Format::Json)
        .await
        .unwrap();
    assert_eq!(state.obstacles.last().unwrap().id, "box-z");
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_get_on_a_key_nobody_serves_gets_no_reply() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let s = client(port).await;
    let none = raw_get(&s, "elsewhere/status", None, Format::Json, None).await;
    assert!(none.is_none());
    server.stop().await.unwrap();
}

/// Two servers on one prefix see each other's liveliness token: each lists the other in
/// `status.replicas` while it lives, and the survivor forgets it once it stops.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_server_on_the_prefix_is_listed_as_a_replica() {
    let (dir_a, dir_b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let port = free_port();
    let a = start_server(dir_a.path(), port).await;
    let mut config = polycbf_server::ServerConfig::new(
        ConnectArgs::connect_to(&format!("tcp/127.0.0.1:{port}"))
            .to_config()
            .unwrap(),
        dir_b.path().to_path_buf(),
    );
    config.seed_demo = false;
    let b = polycbf_server::start(config).await.unwrap();
    let s = client(port).await;
    let others = |status: &StatusReply| status.replicas.clone();
    let deadline = tokio::time::Instant::now() + TIMEOUT;
    loop {
        let status: StatusReply = get::<(), _>(&s, "polycbf/status", None, Format::Json)
            .await
            .unwrap();
        if others(&status).len() == 1 {
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "no server reported the other: {status:?}"
        );
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    b.stop().await.unwrap();
    let deadline = tokio::time::Instant::now() + TIMEOUT;
    loop {
        let status: StatusReply = get::<(), _>(&s, "polycbf/status", None, Format::Json)
            .await
            .unwrap();
        if others(&status).is_empty() {
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "the stopped server is still listed: {status:?}"
        );
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    a.stop().await.unwrap();
}

/// The heavy batches a hostile client once used to block the server for 26 s: 384 robots
/// each, on a map of 1,024 obstacles of 60 vertices, with a γ so small that every obstacle
/// is within every robot's reach. They are refused `limit_exceeded` with the number, and a
/// status probe sent beside them every 20 ms is answered within 100 ms every time.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heavy_batches_are_refused_and_status_stays_answered() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let s = client(port).await;
    let gon = |cx: f64, cy: f64| -> Vec<[f64; 2]> {
        (0..60)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / 60.0;
                [cx + 0.2 * t.cos(), cy + 0.2 * t.sin()]
            })
            .collect()
    };
    let obstacles = (0..1024)
        .map(|k| ObstacleSpec {
            id: format!("o{k}"),
            vertices: gon((k % 32) as f64, (k / 32) as f64).into(),
        })
        .collect();
    let mut update = replace_all();
    update.obstacles = Some(obstacles);
    put(&s, "dense", &update).await.unwrap();
    let heavy = BatchRequest {
        robots: (0..384)
            .map(|k| BatchItem {
                robot: format!("r{k}"),
                request: FilterRequest {
                    shape: ShapeRef::Named("tri".into()),
                    model: "single_integrator".into(),
                    state: vec![15.5 + 0.01 * k as f64, 15.5],
                    u_nom: vec![1.0, 0.0],
                    params: Some(ParamsPatch {
                        gamma: Some(0.01),
                        ..ParamsPatch::default()
                    }),
                    reply: None,
                },
            })
            .collect(),
        deadline_ms: None,
    };
    let batch = |s: zenoh::Session, heavy: BatchRequest| async move {
        get::<_, BatchReply>(
            &s,
            &Keys::default().batch("dense"),
            Some(&heavy),
            Format::Postcard,
        )
        .await
    };
    let first = tokio::spawn(batch(s.clone(), heavy.clone()));
    let second = tokio::spawn(batch(s.clone(), heavy));
    let mut slowest = std::time::Duration::ZERO;
    let mut probes = 0;
    while !(first.is_finished() && second.is_finished()) || probes < 10 {
        let sent = std::time::Instant::now();
        let status: StatusReply = get::<(), _>(&s, "polycbf/status", None, Format::Json)
            .await
            .unwrap();
        assert!(status.uptime_s > 0.0);
        slowest = slowest.max(sent.elapsed());
        probes += 1;
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    for outcome in [first.await.unwrap(), second.await.unwrap()] {
        let err = outcome.unwrap_err();
        assert_eq!(err.error.code, ErrorCode::LimitExceeded);
        assert!(
            err.error.message.contains("work units"),
            "{}",
            err.error.message
        );
    }
    assert!(
        slowest < std::time::Duration::from_millis(100),
        "the slowest of {probes} status probes took {slowest:?}"
    );
    server.stop().await.unwrap();
}

/// The probe that once took 1.2–7.4 s of CPU and answered 61.8 MB: a batch of 120 robots
/// with bodies as large as a map allows (100 m, `limits.max_body_radius`) on a map of
/// 4,096 obstacle parts, every part within every robot's reach. It is refused
/// `limit_exceeded` before any robot is filtered: the refusal names the work it asked for,
/// over the limit, and no robot of it has a fleet entry.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_batch_of_huge_bodies_is_refused_before_it_is_filtered() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let s = client(port).await;
    let mut update = replace_all();
    update.obstacles = Some(
        (0..4096)
            .map(|k| square(&format!("o{k}"), (k % 64) as f64, (k / 64) as f64, 0.2))
            .collect(),
    );
    // A 99 m body turning at its default rate sweeps its outline at up to 200 m/s.
    update.limits = Some(MapLimits {
        max_body_radius: MAX_BODY_RADIUS,
        max_robot_speed: limits::MAX_SPEED,
        ..MapLimits::default()
    });
    put(&s, "huge", &update).await.unwrap();
    let body: Vec<[f64; 2]> = (0..8)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / 8.0;
            [99.0 * t.cos(), 99.0 * t.sin()]
        })
        .collect();
    let batch = BatchRequest {
        robots: (0..120)
            .map(|k| BatchItem {
                robot: format!("r{k}"),
                request: FilterRequest {
                    shape: ShapeRef::Vertices(body.clone().into()),
                    model: "kinematic_unicycle".into(),
                    state: vec![32.0 + 0.1 * k as f64, 32.0, 0.0],
                    u_nom: vec![0.5, 0.0],
                    params: None,
                    reply: None,
                },
            })
            .collect(),
        deadline_ms: None,
    };
    let err = get::<_, BatchReply>(
        &s,
        &Keys::default().batch("huge"),
        Some(&batch),
        Format::Postcard,
    )
    .await
    .unwrap_err()
    .error;
    assert_eq!(err.code, ErrorCode::LimitExceeded, "{}", err.message);
    // "the batch asks for N work units (...), over the limit of M": N over M.
    let asked: usize = err
        .message
        .strip_prefix("the batch asks for ")
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no work figure in {:?}", err.message));
    assert!(asked > limits::MAX_REQUEST_WORK, "{}", err.message);
    assert!(err
        .message
        .contains(&format!("over the limit of {}", limits::MAX_REQUEST_WORK)));
    let fleet: FleetReply = get::<(), _>(&s, &Keys::default().fleet("huge"), None, Format::Json)
        .await
        .unwrap();
    assert!(fleet.robots.is_empty(), "{:?}", fleet.robots);
    server.stop().await.unwrap();
}

/// A payload a little over `MAX_PAYLOAD_BYTES` reaches the server and is refused
/// `limit_exceeded`; one over `MAX_MESSAGE_BYTES` is dropped by the server's Zenoh before
/// it is reassembled, so no reply comes (the get ends at its timeout with Zenoh's own
/// error), and the link stays up: the next request is answered.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_message_over_the_limit_is_dropped_unanswered() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let s = client(port).await;
    let keys = Keys::default();
    let o = raw_get(
        &s,
        &keys.map_write("hall"),
        Some(vec![b' '; limits::MAX_PAYLOAD_BYTES + 1]),
        Format::Json,
        Some(version_attachment()),
    )
    .await
    .expect("a reply");
    let e: ErrorReply = Format::Json.decode_reply(&o.unwrap_err()).unwrap();
    assert_eq!(
        e.error.code,
        ErrorCode::LimitExceeded,
        "{}",
        e.error.message
    );
    let replies = s
        .get(keys.map_write("hall"))
        .payload(vec![b' '; limits::MAX_MESSAGE_BYTES + 1])
        .attachment(version_attachment())
        .timeout(std::time::Duration::from_secs(1))
        .await
        .unwrap();
    let reply = tokio::time::timeout(TIMEOUT, replies.recv_async())
        .await
        .expect("the get ends at its timeout")
        .expect("Zenoh's timeout reply");
    let err = reply.result().expect_err("no answer from the server");
    assert_eq!(err.payload().to_bytes().as_ref(), b"Timeout");
    let status: StatusReply = get::<(), _>(&s, &keys.status(), None, Format::Json)
        .await
        .unwrap();
    assert!(status.uptime_s > 0.0);
    server.stop().await.unwrap();
}
