//! Robots that see each other, through a real server on loopback: closed loops of a few
//! robots filtered every tick (per robot and batched), checked by parry's contact query
//! (not polycbf's signed distance); agents; entries that expire; rejected states.

use std::time::Duration;

use parry2d_f64::math::{Pose as ParryPose, Vector};
use parry2d_f64::query;
use parry2d_f64::shape::ConvexPolygon as ParryPolygon;
use polycbf_client::Client;
use polycbf_core::model::Model;
use polycbf_core::nominal::{go_to_goal, GoToGoal};
use polycbf_core::sim::step;
use polycbf_proto::*;
use polycbf_tests::*;

/// A robot, body frame: a 0.5 × 0.4 m box.
const ROBOT: [[f64; 2]; 4] = [[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]];
/// Control period of the closed loops, s.
const DT: f64 = 0.02;

async fn serve(obstacles: Vec<ObstacleSpec>, ttl_s: f64) -> (RunningServerGuard, Client) {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = start_server(dir.path(), port).await;
    let client = Client::connect(&ConnectArgs::connect_to(&format!("tcp/127.0.0.1:{port}")))
        .await
        .unwrap();
    client.wait_ready(TIMEOUT).await.unwrap();
    let map = MapUpdate {
        obstacles: Some(obstacles),
        shapes: Some([("box".to_string(), ROBOT.to_vec().into())].into()),
        defaults: Some(ParamsPatch {
            gamma: Some(2.0),
            fleet_ttl_s: Some(ttl_s),
            ..ParamsPatch::default()
        }),
        ..MapUpdate::default()
    };
    client.put_map("hall", &map).await.unwrap();
    (RunningServerGuard(Some(server), dir), client)
}

/// The server and its data directory, kept until the test stops it.
struct RunningServerGuard(
    Option<polycbf_server::RunningServer>,
    #[allow(dead_code)] tempfile::TempDir,
);

impl RunningServerGuard {
    async fn stop(mut self) {
        if let Some(s) = self.0.take() {
            s.stop().await.unwrap();
        }
    }
}

fn parry_shape(vertices: &[[f64; 2]]) -> ParryPolygon {
    ParryPolygon::from_convex_polyline(vertices.iter().map(|v| Vector::new(v[0], v[1])).collect())
        .unwrap()
}

fn parry_pose(model: Model, x: &[f64]) -> ParryPose {
    let p = model.pose(x);
    ParryPose::new(Vector::new(p.x, p.y), p.theta)
}

/// The least distance between two of the robots, or a robot and `fixed` (world-frame
/// polygons), by parry; negative when they overlap.
fn least_gap(model: Model, states: &[Vec<f64>], fixed: &[ParryPolygon]) -> f64 {
    let robot = parry_shape(&ROBOT);
    let mut least = f64::INFINITY;
    for (i, a) in states.iter().enumerate() {
        for b in &states[i + 1..] {
            let c = query::contact(
                &parry_pose(model, a),
                &robot,
                &parry_pose(model, b),
                &robot,
                10.0,
            )
            .unwrap();
            least = least.min(c.map_or(10.0, |c| c.dist));
        }
        for o in fixed {
            let c = query::contact(
                &parry_pose(model, a),
                &robot,
                &ParryPose::identity(),
                o,
                10.0,
            )
            .unwrap();
            least = least.min(c.map_or(10.0, |c| c.dist));
        }
    }
    least
}

fn request(model: Model, x: &[f64], goal: [f64; 2]) -> FilterRequest {
    nominal_request(model, x, goal, Way::Bias)
}

/// The rule of the road a test's robots drive by.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Way {
    /// A small right-hand bias of the client's own, as fleets drive.
    Bias,
    /// Plain go-to-goal: the service's `keep_right` alone, each pair split half.
    Service,
    /// Plain go-to-goal, the service's `keep_right`, and `share: joint`.
    Joint,
}

/// A request heading for `goal` from `x`: go-to-goal, by the rule of the road `way`.
fn nominal_request(model: Model, x: &[f64], goal: [f64; 2], way: Way) -> FilterRequest {
    let bias = way == Way::Bias;
    let (lo, hi) = model.default_bounds();
    // A small right-hand bias, as fleets drive: two robots meeting head on pass left to left.
    let mut u_nom = go_to_goal(model, x, goal, &GoToGoal::default(), &lo, &hi);
    if bias && model == Model::SingleIntegrator {
        let (vx, vy) = (u_nom[0], u_nom[1]);
        u_nom = vec![vx + 0.15 * vy, vy - 0.15 * vx];
    }
    let (p_rate, theta_rate) = model.pose_rate_bound(x, &lo, &hi);
    // The sampling margin: what one held input can take h down in a tick (gamma 2).
    let epsilon = 2.0 * (p_rate + 0.33 * theta_rate) * DT;
    FilterRequest {
        shape: ShapeRef::Named("box".into()),
        model: model.name().into(),
        state: x.to_vec(),
        u_nom,
        params: Some(ParamsPatch {
            epsilon: Some(epsilon),
            share: (way == Way::Joint).then_some(Share::Joint),
            ..ParamsPatch::default()
        }),
        reply: None,
    }
}

/// Runs robots from `starts` to `goals` for `seconds`, one query per robot and tick or one
/// batch a tick; returns the least gap seen and the robots' final distances to their goals.
async fn drive(
    client: &Client,
    model: Model,
    starts: &[Vec<f64>],
    goals: &[[f64; 2]],
    seconds: f64,
    batch: bool,
    fixed: &[ParryPolygon],
) -> (f64, Vec<f64>) {
    let run = drive_with(
        client,
        model,
        (starts, goals),
        seconds,
        batch,
        fixed,
        Way::Bias,
    )
    .await;
    (run.least, run.left)
}

/// What [`drive_with`] saw.
#[derive(Debug)]
struct Run {
    /// The least gap between two robots or a robot and `fixed`, m.
    least: f64,
    /// Each robot's distance to its goal at the end, m.
    left: Vec<f64>,
    /// When every robot was within [`ARRIVED`] of its goal, s, if they were.
    arrived: Option<f64>,
}

/// A robot within this of its goal has arrived, m.
const ARRIVED: f64 = 0.15;

/// [`drive`], by the rule of the road `way`, stopping once every robot has arrived.
async fn drive_with(
    client: &Client,
    model: Model,
    (starts, goals): (&[Vec<f64>], &[[f64; 2]]),
    seconds: f64,
    batch: bool,
    fixed: &[ParryPolygon],
    way: Way,
) -> Run {
    // The last run's entries expire first (the maps' TTL is at most 0.5 s): its robots
    // are elsewhere, and a robot's state far from its live entry is refused.
    tokio::time::sleep(Duration::from_millis(600)).await;
    let id = |k: usize| format!("r{k}");
    let mut x: Vec<Vec<f64>> = starts.to_vec();
    let mut least = least_gap(model, &x, fixed);
    let ticks = (seconds / DT) as usize;
    let left = |x: &[Vec<f64>]| -> Vec<f64> {
        (x.iter().zip(goals))
            .map(|(x, g)| (x[0] - g[0]).hypot(x[1] - g[1]))
            .collect()
    };
    let mut arrived = None;
    for tick in 0..ticks {
        let requests: Vec<FilterRequest> = x
            .iter()
            .zip(goals)
            .map(|(x, g)| nominal_request(model, x, *g, way))
            .collect();
        let controls: Vec<Vec<f64>> = if batch {
            let batch = BatchRequest {
                robots: requests
                    .iter()
                    .enumerate()
                    .map(|(k, r)| BatchItem {
                        robot: id(k),
                        request: r.clone(),
                    })
                    .collect(),
                deadline_ms: None,
            };
            let reply = client.filter_batch("hall", &batch).await.unwrap();
            reply
                .results
                .iter()
                .map(|r| r.ok().expect("every robot is answered").u.clone())
                .collect()
        } else {
            let mut u = Vec::new();
            for (k, r) in requests.iter().enumerate() {
                u.push(client.filter("hall", &id(k), r).await.unwrap().u);
            }
            u
        };
        for (x, u) in x.iter_mut().zip(&controls) {
            *x = step(model, x, u, DT, 4);
        }
        least = least.min(least_gap(model, &x, fixed));
        if left(&x).iter().all(|d| *d < ARRIVED) {
            arrived = Some((tick + 1) as f64 * DT);
            break;
        }
    }
    Run {
        least,
        left: left(&x),
        arrived,
    }
}

fn state(model: Model, p: [f64; 2], heading: f64) -> Vec<f64> {
    match model {
        Model::SingleIntegrator => vec![p[0], p[1]],
        Model::KinematicUnicycle => vec![p[0], p[1], heading],
        Model::Unicycle => vec![p[0], p[1], heading, 0.0],
    }
}

/// Two robots head on, for every model, per robot and batched: they never touch.
#[tokio::test(flavor = "multi_thread")]
async fn two_robots_head_on_never_touch() {
    let (server, client) = serve(Vec::new(), 0.5).await;
    for model in Model::ALL {
        for batch in [false, true] {
            // A fresh map each time, the same for every run.
            client
                .put_map(
                    "hall",
                    &MapUpdate {
                        obstacles: Some(Vec::new()),
                        shapes: Some([("box".to_string(), ROBOT.to_vec().into())].into()),
                        defaults: Some(ParamsPatch {
                            gamma: Some(2.0),
                            ..ParamsPatch::default()
                        }),
                        ..MapUpdate::default()
                    },
                )
                .await
                .unwrap();
            let starts = [
                state(model, [-2.5, 0.02], 0.0),
                state(model, [2.5, -0.02], std::f64::consts::PI),
            ];
            let goals = [[2.5, 0.0], [-2.5, 0.0]];
            let (least, left) = drive(&client, model, &starts, &goals, 5.0, batch, &[]).await;
            assert!(least > 0.0, "{model:?} batch {batch}: least gap {least}");
            // Both moved: they did not just freeze where they started (5 m apart).
            assert!(
                left.iter().all(|d| *d < 4.9),
                "{model:?} batch {batch}: left {left:?}"
            );
        }
    }
    server.stop().await;
}

/// Eight robots swapping antipodal points around a pillar, per robot and batched: no
/// contact, robot–robot or robot–pillar.
#[tokio::test(flavor = "multi_thread")]
async fn eight_robots_swap_round_a_pillar_without_contact() {
    let pillar: Vec<[f64; 2]> = (0..8)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 8.0;
            [0.4 * a.cos(), 0.4 * a.sin()]
        })
        .collect();
    let (server, client) = serve(
        vec![ObstacleSpec {
            id: "pillar".into(),
            vertices: pillar.clone().into(),
        }],
        0.5,
    )
    .await;
    let model = Model::KinematicUnicycle;
    let at = |k: usize, r: f64| {
        let a = k as f64 * std::f64::consts::TAU / 8.0;
        [r * a.cos(), r * a.sin()]
    };
    let starts: Vec<Vec<f64>> = (0..8)
        .map(|k| {
            let p = at(k, 2.6);
            state(model, p, (-p[1]).atan2(-p[0]))
        })
        .collect();
    let goals: Vec<[f64; 2]> = (0..8).map(|k| at(k + 4, 2.6)).collect();
    for batch in [false, true] {
        let (least, _) = drive(
            &client,
            model,
            &starts,
            &goals,
            6.0,
            batch,
            &[parry_shape(&pillar)],
        )
        .await;
        assert!(least > 0.0, "batch {batch}: least gap {least}");
    }
    server.stop().await;
}

/// `n` robots of `model` swapping antipodal points of a circle of radius `radius` round a
/// 0.6 m pillar, sending plain go-to-goal inputs (no rule of the road of their own) by
/// `way`, per robot or batched (`batch`), for at most `seconds`.
async fn swap(
    client: &Client,
    (model, n, radius): (Model, usize, f64),
    batch: bool,
    way: Way,
    seconds: f64,
) -> Run {
    let at = |k: usize| {
        let a = k as f64 * std::f64::consts::TAU / n as f64;
        [radius * a.cos(), radius * a.sin()]
    };
    let heading = |k: usize| (k as f64 / n as f64 + 0.5) * std::f64::consts::TAU;
    let starts: Vec<Vec<f64>> = (0..n).map(|k| state(model, at(k), heading(k))).collect();
    let goals: Vec<[f64; 2]> = (0..n).map(|k| at(k + n / 2)).collect();
    let fixed = [parry_shape(&pillar())];
    drive_with(
        client,
        model,
        (&starts, &goals),
        seconds,
        batch,
        &fixed,
        way,
    )
    .await
}

/// The 0.6 m pillar the swaps go round, an octagon.
fn pillar() -> Vec<[f64; 2]> {
    (0..8)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 8.0;
            [0.3 * a.cos(), 0.3 * a.sin()]
        })
        .collect()
}

/// Eight single integrators swapping antipodal points of a 3 m circle round a 0.6 m
/// pillar, sending plain go-to-goal inputs (no rule of the road of their own), per robot
/// and batched: the service's `keep_right` gets every one of them to its goal, and none
/// touches another or the pillar.
#[tokio::test(flavor = "multi_thread")]
async fn eight_robots_swap_round_a_pillar_on_the_service_right_of_way() {
    let obstacle = ObstacleSpec {
        id: "pillar".into(),
        vertices: pillar().into(),
    };
    let (server, client) = serve(vec![obstacle], 0.5).await;
    for batch in [false, true] {
        let eight = (Model::SingleIntegrator, 8, 1.5);
        let run = swap(&client, eight, batch, Way::Service, 30.0).await;
        assert!(run.least > 0.0, "batch {batch}: {run:?}");
        assert!(
            run.arrived.is_some(),
            "batch {batch}: not all arrived: {run:?}"
        );
        eprintln!(
            "batch {batch}: all arrived in {:?} s, least gap {:.3} m",
            run.arrived, run.least
        );
    }
    server.stop().await;
}

/// Sixteen single integrators swapping on a 4 m circle round the pillar, batched and
/// asking `joint`: each batch's linked robots solved as one QP, every one arrives, and
/// none touches another or the pillar.
#[tokio::test(flavor = "multi_thread")]
async fn sixteen_robots_swap_jointly_round_a_pillar() {
    let obstacle = ObstacleSpec {
        id: "pillar".into(),
        vertices: pillar().into(),
    };
    let (server, client) = serve(vec![obstacle], 0.5).await;
    let sixteen = (Model::SingleIntegrator, 16, 2.0);
    let run = swap(&client, sixteen, true, Way::Joint, 30.0).await;
    assert!(run.least > 0.0, "{run:?}");
    assert!(run.arrived.is_some(), "not all arrived: {run:?}");
    eprintln!(
        "all arrived in {:?} s, least gap {:.3} m",
        run.arrived, run.least
    );
    server.stop().await;
}

/// Every swap, model and rule, printed: the figures of `docs/benchmarks.md`.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "a measurement: run with --ignored --nocapture"]
async fn swaps_measured() {
    let obstacle = ObstacleSpec {
        id: "pillar".into(),
        vertices: pillar().into(),
    };
    let (server, client) = serve(vec![obstacle], 0.5).await;
    for (n, radius) in [(8, 1.5), (16, 2.0)] {
        for model in [Model::SingleIntegrator, Model::KinematicUnicycle] {
            for (batch, way) in [
                (false, Way::Service),
                (true, Way::Service),
                (true, Way::Joint),
            ] {
                let run = swap(&client, (model, n, radius), batch, way, 40.0).await;
                let arrived = run.left.iter().filter(|d| **d < ARRIVED).count();
                eprintln!(
                    "{n} {} batch {batch} {way:?}: {arrived}/{n} arrived, all by {:?} s, \
                     least gap {:.3} m",
                    model.name(),
                    run.arrived,
                    run.least
                );
            }
        }
    }
    server.stop().await;
}

/// An agent walks across a robot's path: the robot's replies name it, and they never touch.
#[tokio::test(flavor = "multi_thread")]
async fn an_agent_crossing_is_avoided() {
    let (server, client) = serve(Vec::new(), 0.5).await;
    let model = Model::SingleIntegrator;
    let person: Vec<[f64; 2]> = vec![[0.2, 0.15], [-0.2, 0.15], [-0.2, -0.15], [0.2, -0.15]];
    let mut x = state(model, [-2.5, 0.0], 0.0);
    let goal = [2.5, 0.0];
    let mut agent = [0.0, -2.0];
    let velocity = [0.0, 0.8];
    let mut named = false;
    let mut least = f64::INFINITY;
    for _ in 0..(5.0 / DT) as usize {
        let sample = AgentSample {
            shape: person.clone(),
            pose: [agent[0], agent[1], 0.0],
            velocity,
            max_speed: Some(1.0),
            ttl_s: None,
        };
        client.put_agent("hall", "p1", &sample).await.unwrap();
        // A put and a query travel apart: give the put its moment, as a tracker's stream
        // runs ahead of the robots it guards.
        tokio::time::sleep(Duration::from_millis(2)).await;
        let reply = client
            .filter("hall", "r0", &request(model, &x, goal))
            .await
            .unwrap();
        named |= reply
            .barriers
            .iter()
            .any(|b| b.kind == BarrierKind::Agent && b.id == "p1");
        x = step(model, &x, &reply.u, DT, 4);
        agent = [agent[0] + velocity[0] * DT, agent[1] + velocity[1] * DT];
        let placed: Vec<[f64; 2]> = person
            .iter()
            .map(|v| [v[0] + agent[0], v[1] + agent[1]])
            .collect();
        least = least.min(least_gap(
            model,
            std::slice::from_ref(&x),
            &[parry_shape(&placed)],
        ));
    }
    assert!(named, "no reply named the agent");
    assert!(least > 0.0, "least gap {least}");
    server.stop().await;
}

/// Replies name a peer by its id; a peer that stops asking drops out after the TTL; a
/// robot whose state is refused is nobody's peer.
#[tokio::test(flavor = "multi_thread")]
async fn peers_are_named_expire_and_a_refused_state_poisons_nobody() {
    let (server, client) = serve(Vec::new(), 0.3).await;
    let model = Model::SingleIntegrator;
    let a = request(model, &[0.0, 0.0], [5.0, 0.0]);
    client.filter("hall", "a", &a).await.unwrap();
    let b = request(model, &[0.8, 0.0], [5.0, 0.0]);
    let reply = client.filter("hall", "b", &b).await.unwrap();
    assert!(
        reply
            .barriers
            .iter()
            .any(|x| x.kind == BarrierKind::Peer && x.id == "a"),
        "{:?}",
        reply.barriers
    );
    let mut bad = request(model, &[0.4, 0.3], [5.0, 0.0]);
    bad.state[1] = f64::NAN;
    let e = client.filter("hall", "bad", &bad).await.unwrap_err();
    assert_eq!(e.code(), Some(ErrorCode::NonFinite), "{e}");
    let table = client.fleet("hall").await.unwrap();
    let ids: Vec<&str> = table.robots.iter().map(|r| r.id.as_str()).collect();
    assert_eq!(ids, ["a", "b"]);
    // A batch with a bad robot: the good one is answered, the bad one is in no table.
    let batch = BatchRequest {
        robots: vec![
            BatchItem {
                robot: "c".into(),
                request: request(model, &[0.0, 1.0], [5.0, 1.0]),
            },
            BatchItem {
                robot: "bad2".into(),
                request: FilterRequest {
                    state: vec![0.0],
                    ..request(model, &[0.0, 1.5], [5.0, 1.5])
                },
            },
        ],
        deadline_ms: None,
    };
    let results = client.filter_batch("hall", &batch).await.unwrap().results;
    assert!(results[0].ok().is_some() && results[1].error().is_some());
    let ids: Vec<String> = client
        .fleet("hall")
        .await
        .unwrap()
        .robots
        .into_iter()
        .map(|r| r.id)
        .collect();
    assert_eq!(ids, ["a", "b", "c"]);
    // Past the map's 0.3 s TTL, `a` is gone from `b`'s replies and from the table.
    tokio::time::sleep(Duration::from_millis(400)).await;
    let reply = client.filter("hall", "b", &b).await.unwrap();
    assert!(
        reply.barriers.iter().all(|x| x.kind != BarrierKind::Peer),
        "{:?}",
        reply.barriers
    );
    let ids: Vec<String> = client
        .fleet("hall")
        .await
        .unwrap()
        .robots
        .into_iter()
        .map(|r| r.id)
        .collect();
    assert_eq!(ids, ["b"]);
    // With peers off, no peer barrier even right next to another robot.
    client.filter("hall", "a", &a).await.unwrap();
    let mut alone = b.clone();
    alone.params.as_mut().unwrap().peers = Some(false);
    let reply = client.filter("hall", "b", &alone).await.unwrap();
    assert!(reply
        .barriers
        .iter()
        .all(|x| x.kind == BarrierKind::Obstacle));
    // A malformed agent sample is counted.
    let before = client.status().await.unwrap().bad_agent_samples;
    let wrong = AgentSample {
        shape: vec![[0.0, 0.0], [1.0, 1.0]],
        pose: [0.0, 0.0, 0.0],
        velocity: [0.0, 0.0],
        max_speed: None,
        ttl_s: None,
    };
    client.put_agent("hall", "p9", &wrong).await.unwrap();
    // So is one fast enough to make every neighbour's margin overflow.
    let fast = AgentSample {
        shape: vec![[0.2, 0.15], [-0.2, 0.15], [-0.2, -0.15], [0.2, -0.15]],
        pose: [0.5, 0.0, 0.0],
        velocity: [1e300, 0.0],
        max_speed: None,
        ttl_s: None,
    };
    client.put_agent("hall", "p10", &fast).await.unwrap();
    let deadline = tokio::time::Instant::now() + TIMEOUT;
    while client.status().await.unwrap().bad_agent_samples < before + 2 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "the bad samples were not counted"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(client.fleet("hall").await.unwrap().agents.is_empty());
    // A robot whose bounds would let it move at 1e300 m/s is refused, and poisons nobody.
    let mut wild = request(model, &[0.3, 0.0], [5.0, 0.0]);
    wild.params.as_mut().unwrap().u_max = Some(vec![1e300, 1e300]);
    let e = client.filter("hall", "wild", &wild).await.unwrap_err();
    assert_eq!(e.code(), Some(ErrorCode::LimitExceeded), "{e}");
    assert!(client.filter("hall", "b", &b).await.is_ok());
    server.stop().await;
}

/// No client speaks for another robot: a state under robot `y`'s id far from where `y`
/// is, a new robot put on top of `y`, and a batch naming a robot twice are refused
/// `implausible_state`; `z`, driving at `y` from 1.2 m, keeps its barrier to `y`
/// throughout, and `status` and `fleet/{map}` report `y`'s id as contested.
#[tokio::test(flavor = "multi_thread")]
async fn no_client_speaks_for_another_robot() {
    let (server, client) = serve(Vec::new(), 2.0).await;
    let model = Model::SingleIntegrator;
    let y = request(model, &[1.2, 0.0], [1.2, 0.0]);
    let z = request(model, &[0.0, 0.0], [5.0, 0.0]);
    let guarded_by_y = |reply: &FilterReply| {
        reply
            .barriers
            .iter()
            .any(|b| b.kind == BarrierKind::Peer && b.id == "y")
    };
    client.filter("hall", "y", &y).await.unwrap();
    assert!(guarded_by_y(&client.filter("hall", "z", &z).await.unwrap()));

    // Impersonation: `y`'s id, 50 m away.
    let far = request(model, &[50.0, 0.0], [50.0, 0.0]);
    let e = client.filter("hall", "y", &far).await.unwrap_err();
    assert_eq!(e.code(), Some(ErrorCode::ImplausibleState), "{e}");
    let reply = client.filter("hall", "z", &z).await.unwrap();
    assert!(guarded_by_y(&reply), "{:?}", reply.barriers);

    // A phantom: a new id on top of `y`.
    let e = client.filter("hall", "ghost", &y).await.unwrap_err();
    assert_eq!(e.code(), Some(ErrorCode::ImplausibleState), "{e}");
    assert!(e.to_string().contains("\"y\""), "{e}");
    let reply = client.filter("hall", "y", &y).await.unwrap();
    assert!(
        reply.barriers.iter().all(|b| b.id != "ghost"),
        "{:?}",
        reply.barriers
    );

    // A batch naming a robot twice: both refused, the other robot answered.
    let item = |robot: &str, x: f64| BatchItem {
        robot: robot.into(),
        request: request(model, &[x, 3.0], [x, 3.0]),
    };
    let batch = BatchRequest {
        robots: vec![item("d", 0.0), item("e", 2.0), item("d", 4.0)],
        deadline_ms: None,
    };
    let results = client.filter_batch("hall", &batch).await.unwrap().results;
    let codes: Vec<Option<ErrorCode>> = results.iter().map(|r| r.error().map(|e| e.code)).collect();
    assert_eq!(
        codes,
        [
            Some(ErrorCode::ImplausibleState),
            None,
            Some(ErrorCode::ImplausibleState)
        ]
    );

    let status = client.status().await.unwrap();
    assert!(status.implausible_states >= 4, "{status:?}");
    let contested: Vec<&str> = status
        .contested_robots
        .iter()
        .map(|c| c.robot.as_str())
        .collect();
    assert_eq!(contested, ["d", "ghost", "y"], "{status:?}");
    let table = client.fleet("hall").await.unwrap();
    let flagged: Vec<(&str, bool)> = table
        .robots
        .iter()
        .map(|r| (r.id.as_str(), r.contested))
        .collect();
    assert_eq!(flagged, [("e", false), ("y", true), ("z", false)]);
    let y_entry = table.robots.iter().find(|r| r.id == "y").unwrap();
    assert_eq!(y_entry.state, [1.2, 0.0], "y's entry stays where y is");
    server.stop().await;
}

/// A name that is not one chunk of a key's safe characters is refused wherever it
/// appears: a batch's robot ids, obstacle ids and shape names.
#[tokio::test(flavor = "multi_thread")]
async fn names_with_wildcards_separators_controls_or_bidi_are_refused() {
    let (server, client) = serve(Vec::new(), 0.5).await;
    let model = Model::SingleIntegrator;
    let bad = ["a/b", "*", "**", "a b", "\n", "r\u{202e}7", "<script>", ""];
    let batch = BatchRequest {
        robots: bad
            .iter()
            .enumerate()
            .map(|(k, name)| BatchItem {
                robot: name.to_string(),
                request: request(model, &[3.0 * k as f64, 0.0], [0.0, 0.0]),
            })
            .collect(),
        deadline_ms: None,
    };
    let results = client.filter_batch("hall", &batch).await.unwrap().results;
    for (name, r) in bad.iter().zip(&results) {
        assert_eq!(
            r.error().map(|e| e.code),
            Some(ErrorCode::BadKey),
            "{name:?}"
        );
    }
    assert!(client.fleet("hall").await.unwrap().robots.is_empty());
    for name in bad {
        let obstacle = MapUpdate {
            obstacles: Some(vec![ObstacleSpec {
                id: name.into(),
                vertices: vec![[2.0, 0.0], [3.0, 0.0], [3.0, 1.0]].into(),
            }]),
            ..MapUpdate::default()
        };
        let shape = MapUpdate {
            obstacles: Some(Vec::new()),
            shapes: Some([(name.to_string(), ROBOT.to_vec().into())].into()),
            ..MapUpdate::default()
        };
        for update in [obstacle, shape] {
            let e = client.put_map("other", &update).await.unwrap_err();
            assert_eq!(e.code(), Some(ErrorCode::BadRequest), "{name:?}: {e}");
        }
    }
    server.stop().await;
}

/// A map's limits bound bodies and speeds: a robot larger than `max_body_radius`, one
/// whose bounds are faster than `max_robot_speed` and an agent faster than
/// `max_agent_speed` are refused, and a map may raise them.
#[tokio::test(flavor = "multi_thread")]
async fn bodies_and_speeds_over_the_map_limits_are_refused() {
    let (server, client) = serve(Vec::new(), 0.5).await;
    let model = Model::SingleIntegrator;
    let big = vec![[6.0, 1.0], [-6.0, 1.0], [-6.0, -1.0], [6.0, -1.0]];
    let mut large = request(model, &[0.0, 0.0], [1.0, 0.0]);
    large.shape = ShapeRef::Vertices(big.clone().into());
    let e = client.filter("hall", "large", &large).await.unwrap_err();
    assert_eq!(e.code(), Some(ErrorCode::LimitExceeded), "{e}");
    assert!(e.to_string().contains("max_body_radius"), "{e}");
    let mut fast = request(model, &[0.0, 0.0], [1.0, 0.0]);
    fast.params.as_mut().unwrap().u_max = Some(vec![20.0, 20.0]);
    let e = client.filter("hall", "fast", &fast).await.unwrap_err();
    assert!(e.to_string().contains("max_robot_speed"), "{e}");
    let before = client.status().await.unwrap().bad_agent_samples;
    let runner = AgentSample {
        shape: vec![[0.2, 0.15], [-0.2, 0.15], [-0.2, -0.15], [0.2, -0.15]],
        pose: [0.5, 0.0, 0.0],
        velocity: [0.0, 0.0],
        max_speed: Some(1000.0),
        ttl_s: Some(5.0),
    };
    client.put_agent("hall", "runner", &runner).await.unwrap();
    let deadline = tokio::time::Instant::now() + TIMEOUT;
    while client.status().await.unwrap().bad_agent_samples == before {
        assert!(tokio::time::Instant::now() < deadline, "not counted");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Raised by the map's owner, the large robot is served.
    let mut map = MapUpdate::from(client.get_map("hall").await.unwrap());
    map.limits = Some(MapLimits {
        max_body_radius: 10.0,
        ..MapLimits::default()
    });
    client.put_map("hall", &map).await.unwrap();
    client.filter("hall", "large", &large).await.unwrap();
    server.stop().await;
}
