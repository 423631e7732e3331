//! The typed client and the load generator against a real server on loopback.

use std::time::{Duration, Instant};

use polycbf_cli::cli::loadgen::{connect, execute, FleetArgs, FormatArg, LoadgenArgs, ModelArg};
use polycbf_cli::loadgen::{self, LoadConfig, Target};
use polycbf_client::{Client, ClientError};
use polycbf_core::model::Model;
use polycbf_proto::ConnectArgs;
use polycbf_proto::*;
use polycbf_tests::*;

fn demo_map() -> MapUpdate {
    serde_json::from_str(polycbf_server::DEMO_MAP).unwrap()
}

async fn typed_client(port: u16) -> Client {
    let client = Client::connect(&ConnectArgs::connect_to(&format!("tcp/127.0.0.1:{port}")))
        .await
        .unwrap()
        .with_timeout(Duration::from_secs(3));
    client.wait_ready(TIMEOUT).await.unwrap();
    client
}

fn args(robots: usize, rate: f64, seconds: f64) -> LoadgenArgs {
    LoadgenArgs {
        map: "warehouse".into(),
        robots,
        rate,
        seconds,
        model: ModelArg::KinematicUnicycle,
        shape: None,
        batch: false,
        per_robot: false,
        seed: 7,
        // Generous: these tests check behaviour, not latency, on a shared CI machine.
        deadline_ms: Some(1000.0),
        epsilon: None,
        format: FormatArg::Postcard,
        baseline: None,
        json: None,
        svg: None,
        embedded: true,
        workers: None,
        inline_work: None,
        phases: false,
        quiet: true,
        sides: Vec::new(),
        fleet: FleetArgs::default(),
        net: ConnectArgs::default(),
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn typed_calls_and_typed_errors() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let client = typed_client(port).await;

    let ack = client.put_map("warehouse", &demo_map()).await.unwrap();
    assert_eq!(ack.version, 1);
    let map = client.get_map("warehouse").await.unwrap();
    assert_eq!((map.version, map.obstacles.len()), (1, ack.obstacles));

    let request = FilterRequest {
        shape: ShapeRef::Named("tri".into()),
        model: "single_integrator".into(),
        state: vec![2.0, 2.0],
        u_nom: vec![0.5, 0.0],
        params: None,
        reply: None,
    };
    let reply = client.filter("warehouse", "r1", &request).await.unwrap();
    assert_eq!(reply.u.len(), 2);
    assert_eq!(reply.map_version, 1);

    // The same over JSON.
    let json = client.clone().with_format(Format::Json);
    let again = json.filter("warehouse", "r1", &request).await.unwrap();
    assert_eq!(again.u, reply.u);

    let mut bad = request.clone();
    bad.state = vec![1.0];
    // The batch speaks for `r1` (where it is) and a new robot `c` on the same spot: a
    // batch's own robots may stand anywhere among themselves.
    let batch = BatchRequest {
        robots: vec![
            BatchItem {
                robot: "r1".into(),
                request: request.clone(),
            },
            BatchItem {
                robot: "b".into(),
                request: bad.clone(),
            },
            BatchItem {
                robot: "c".into(),
                request: request.clone(),
            },
        ],
        deadline_ms: None,
    };
    let results = client
        .filter_batch("warehouse", &batch)
        .await
        .unwrap()
        .results;
    assert!(results[0].ok().is_some() && results[2].ok().is_some());
    assert_eq!(
        results[1].error().map(|e| e.code),
        Some(ErrorCode::BadDimension)
    );

    // A batch past its own deadline is refused robot by robot, not computed.
    let mut late = batch.clone();
    late.deadline_ms = Some(1e-6);
    let results = client
        .filter_batch("warehouse", &late)
        .await
        .unwrap()
        .results;
    assert_eq!(results.len(), 3);
    for r in &results {
        assert_eq!(
            r.error().map(|e| e.code),
            Some(ErrorCode::DeadlineExceeded),
            "{r:?}"
        );
    }
    late.deadline_ms = Some(-1.0);
    let e = client.filter_batch("warehouse", &late).await.unwrap_err();
    assert_eq!(e.code(), Some(ErrorCode::BadParams), "{e}");
    assert!(e.to_string().contains("deadline_ms"), "{e}");

    let e = client.get_map("nowhere").await.unwrap_err();
    assert_eq!(e.code(), Some(ErrorCode::UnknownMap), "{e}");
    let e = client.filter("warehouse", "r1", &bad).await.unwrap_err();
    assert_eq!(e.code(), Some(ErrorCode::BadDimension), "{e}");
    assert!(e.to_string().contains("state"), "{e}");
    let e = client
        .filter("warehouse", "no/slash", &request)
        .await
        .unwrap_err();
    assert!(matches!(e, ClientError::BadName(_)), "{e}");

    // A prefix nobody serves is "no reply", an error, never an empty success.
    let elsewhere = client
        .clone()
        .with_prefix("nobody")
        .with_timeout(Duration::from_millis(300));
    let e = elsewhere.status().await.unwrap_err();
    assert!(matches!(e, ClientError::NoReply { .. }), "{e}");

    let status = client.status().await.unwrap();
    assert!(status.requests >= 6);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn no_server_is_a_clear_error_within_the_timeout() {
    let port = free_port();
    let net = ConnectArgs::connect_to(&format!("tcp/127.0.0.1:{port}"));
    let started = Instant::now();
    let e = tokio::time::timeout(Duration::from_secs(20), connect(&net))
        .await
        .expect("connect returns by itself")
        .unwrap_err();
    let waited = started.elapsed();
    let message = format!("{e:#}");
    assert!(message.contains("no polycbf server answered"), "{message}");
    assert!(message.contains(&port.to_string()), "{message}");
    // Bounded by the documented 5 s connect timeout (plus slack for a loaded machine).
    assert!(waited < Duration::from_secs(12), "took {waited:?}");
}

#[tokio::test(flavor = "multi_thread")]
async fn short_run_moves_every_robot_without_collision() {
    let outcome = tokio::time::timeout(Duration::from_secs(60), execute(&args(20, 20.0, 3.0)))
        .await
        .expect("the run ends")
        .unwrap();
    let r = &outcome.report.service;
    assert_eq!(r.robots, 20);
    assert!(r.queries.ok > 20 * 20, "{r:?}");
    assert_eq!(r.queries.error, 0, "{:?}", r.first_error);
    assert_eq!(r.collisions, 0);
    let clearance = r.min_clearance;
    assert!(clearance >= 0.0, "{clearance}");
    let min_h = r.min_h.expect("replies carry barriers");
    assert!(min_h >= -1e-6, "min h {min_h}");
    assert_eq!(r.robots_moved, 20, "min travelled {}", r.min_travelled);
    assert_eq!(r.statuses.infeasible, 0);
}

#[tokio::test(flavor = "multi_thread")]
async fn batched_run_with_json_report_and_plot() {
    let out = tempfile::tempdir().unwrap();
    let mut a = args(30, 20.0, 2.0);
    a.batch = true;
    a.model = ModelArg::SingleIntegrator;
    a.json = Some(out.path().join("report.json"));
    a.svg = Some(out.path().join("fleet.svg"));
    let outcome = tokio::time::timeout(Duration::from_secs(60), execute(&a))
        .await
        .expect("the run ends")
        .unwrap();
    let r = &outcome.report.service;
    assert_eq!(r.mode, "batch");
    assert!(r.queries.ok >= 20, "{r:?}");
    assert_eq!(r.queries.error, 0, "{:?}", r.first_error);
    assert_eq!(r.collisions, 0);
    assert!(r.min_h.unwrap() >= -1e-6);
    assert_eq!(r.robots_moved, 30);
    assert!((r.robot_ticks_per_s / r.queries_per_s - 30.0).abs() < 1e-9);

    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.path().join("report.json")).unwrap()).unwrap();
    assert_eq!(json["service"]["robots"], 30);
    assert_eq!(json["service"]["collisions"], 0);
    let svg = std::fs::read_to_string(out.path().join("fleet.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.matches("<polyline").count() >= 30);
}

#[tokio::test(flavor = "multi_thread")]
async fn echo_baseline_reports_a_ratio() {
    let mut a = args(8, 0.0, 1.0);
    a.baseline = Some(polycbf_cli::cli::loadgen::Baseline::Echo);
    let outcome = tokio::time::timeout(Duration::from_secs(60), execute(&a))
        .await
        .expect("the run ends")
        .unwrap();
    let report = &outcome.report;
    let echo = report.echo.as_ref().expect("an echo run");
    assert_eq!(echo.target, "echo");
    // The echo's robots are checked as the service's are (the same client work); they
    // drive u_nom unfiltered, so collisions there are no failure.
    assert!(echo.min_clearance.is_finite());
    assert!(echo.queries.ok > 0 && report.service.queries.ok > 0);
    // The echo answers with the service's mean reply size.
    assert!((echo.reply_bytes - report.service.reply_bytes).abs() <= 1.0);
    let ratio = report.ratio.unwrap();
    assert!(ratio.is_finite() && ratio > 0.0, "{ratio}");
    assert!(report.table().contains("service / echo queries/s"));
}

#[tokio::test(flavor = "multi_thread")]
async fn a_server_restart_mid_run_is_survived() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let client = typed_client(port).await;
    client.put_map("warehouse", &demo_map()).await.unwrap();

    let config = LoadConfig {
        robots: 10,
        rate_hz: 20.0,
        // Zenoh retries the lost link with a growing period: leave it time to come back.
        seconds: 11.0,
        model: Model::KinematicUnicycle,
        deadline: Some(Duration::from_millis(250)),
        ..LoadConfig::default()
    };
    let live = loadgen::live();
    let run = {
        let client = client.clone();
        let live = live.clone();
        tokio::spawn(async move { loadgen::run(&client, Target::Service, &config, live).await })
    };
    tokio::time::sleep(Duration::from_secs(2)).await;
    server.stop().await.unwrap();
    tokio::time::sleep(Duration::from_millis(1500)).await;
    // The same port and data directory: the map comes back from disk.
    let server = start_server(dir.path(), port).await;
    let (report, _) = tokio::time::timeout(Duration::from_secs(60), run)
        .await
        .expect("the run ends")
        .unwrap()
        .unwrap();
    server.stop().await.unwrap();

    assert!(report.deadline_misses > 0, "the outage went unnoticed");
    assert!(report.queries.timeout + report.queries.error > 0);
    let ok = &report.timeline.ok;
    assert!(ok.len() >= 8, "{ok:?}");
    assert!(ok[0] > 0, "served before the restart: {ok:?}");
    assert!(
        ok[ok.len() - 2] > 0,
        "service resumed after the restart: {ok:?}"
    );
    assert_eq!(report.collisions, 0);
    assert!(report.min_h.unwrap() >= -1e-6);
}
