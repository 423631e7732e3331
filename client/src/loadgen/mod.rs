//! The many-robot load generator.
//!
//! Each simulated robot runs its own closed loop at a fixed rate: a go-to-goal controller
//! proposes `u_nom`, the service returns the filtered `u` (one query per robot, or one
//! batch per tick for the whole fleet), and the robot integrates its dynamics with it. A
//! robot whose reply misses the tick deadline applies the fallback — it brakes: zero
//! velocity for the single integrator and the kinematic unicycle, the hardest
//! deceleration its bounds allow and no turning for the unicycle — and the tick counts
//! as a deadline miss. Every pose is checked against the map by the load generator
//! itself ([`world::World::clearance`], parry's contact query).

pub mod echo;
pub mod report;
pub mod world;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use hdrhistogram::Histogram;
use polycbf_core::model::Model;
use polycbf_core::nominal::{go_to_goal, GoToGoal};
use polycbf_core::sim::step;
use polycbf_proto::{
    BatchItem, BatchReply, BatchRequest, FilterReply, FilterRequest, Format, ParamsPatch,
};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use tokio::time::Instant;

use crate::client::{Client, ClientError};
pub use report::{Report, Timeline};
use world::{World, COLLISION_TOLERANCE};

/// A robot within this distance of its goal has reached it, m.
pub const GOAL_TOLERANCE: f64 = 0.3;
/// A robot that has not come this much closer to its goal ...
const PROGRESS: f64 = 0.25;
/// ... within this many seconds gives the goal up and takes another.
const PATIENCE_S: f64 = 5.0;
/// Start poses and goals keep this much free space around the robot's bounding circle, m.
const SPAWN_CLEARANCE: f64 = 0.3;
/// Integration sub-steps per tick.
const SUBSTEPS: usize = 1;

/// What the load generator asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// The safety service.
    Service,
    /// A bare echo queryable answering with the service's reply size (the baseline).
    Echo,
}

/// How a load run goes.
#[derive(Debug, Clone)]
pub struct LoadConfig {
    /// The map to drive in.
    pub map: String,
    /// How many robots.
    pub robots: usize,
    /// Ticks per second of every robot's loop; 0 runs each loop back to back.
    pub rate_hz: f64,
    /// How long, s.
    pub seconds: f64,
    /// The robots' model.
    pub model: Model,
    /// A shape named in the map (`None`: the map's first).
    pub shape: Option<String>,
    /// One batch request per tick for all robots instead of one query per robot.
    pub batch: bool,
    /// Seed of start poses and goals.
    pub seed: u64,
    /// How long a reply may take before the robot falls back (default: one tick, or 1 s
    /// back to back).
    pub deadline: Option<Duration>,
    /// Trajectory samples kept per second and robot, for plots (0: none).
    pub trace_hz: f64,
    /// The CBF margin ε sent with every request. `None`: the sampling margin, γ times
    /// the most the robot's pose can move h in one tick at the input bounds, so that h
    /// settles where one held input cannot take it below zero.
    pub epsilon: Option<f64>,
}

impl Default for LoadConfig {
    fn default() -> Self {
        Self {
            map: polycbf_server::DEMO_MAP_NAME.to_string(),
            robots: 100,
            rate_hz: 100.0,
            seconds: 10.0,
            model: Model::KinematicUnicycle,
            shape: None,
            batch: false,
            seed: 1,
            deadline: None,
            trace_hz: 0.0,
            epsilon: None,
        }
    }
}

impl LoadConfig {
    /// The simulated time step of one tick, s.
    pub fn dt(&self) -> f64 {
        if self.rate_hz > 0.0 {
            1.0 / self.rate_hz
        } else {
            0.01
        }
    }

    /// The reply deadline of one tick.
    pub fn tick_deadline(&self) -> Duration {
        self.deadline.unwrap_or_else(|| {
            if self.rate_hz > 0.0 {
                Duration::from_secs_f64(1.0 / self.rate_hz)
            } else {
                Duration::from_secs(1)
            }
        })
    }

    fn check(&self) -> anyhow::Result<()> {
        anyhow::ensure!(self.robots >= 1, "--robots must be at least 1");
        anyhow::ensure!(
            self.rate_hz.is_finite() && self.rate_hz >= 0.0,
            "--rate must be 0 (back to back) or a positive number of Hz"
        );
        anyhow::ensure!(
            self.seconds.is_finite() && self.seconds > 0.0,
            "--seconds must be positive"
        );
        Ok(())
    }
}

/// One simulated robot.
#[derive(Debug, Clone)]
pub struct Robot {
    /// Its name in the keys.
    pub name: String,
    /// Its state.
    pub x: Vec<f64>,
    /// Its current goal.
    pub goal: [f64; 2],
    /// Positions over time (`trace_hz` a second): `[t, x, y, theta]`.
    pub trace: Vec<[f64; 4]>,
    /// Path length so far, m.
    pub travelled: f64,
    /// Goals reached.
    pub goals_reached: u64,
    /// Goals given up for lack of progress.
    pub goals_abandoned: u64,
    /// Ticks spent in collision (independent check).
    pub collisions: u64,
    /// Smallest clearance seen by the independent check, m.
    pub min_clearance: f64,
    best: f64,
    since_best: f64,
    rng: StdRng,
}

impl Robot {
    fn spawn(k: usize, world: &World, config: &LoadConfig) -> anyhow::Result<Self> {
        let mut rng =
            StdRng::seed_from_u64(config.seed.wrapping_mul(0x9E37_79B9).wrapping_add(k as u64));
        let no_room = || {
            anyhow::anyhow!(
                "map {:?} has no free space for the robot (bounding radius {:.2} m)",
                world.map,
                world.robot.radius()
            )
        };
        let p = world
            .free_point(&mut rng, SPAWN_CLEARANCE)
            .ok_or_else(no_room)?;
        let goal = world
            .goal_from(&mut rng, p, SPAWN_CLEARANCE)
            .ok_or_else(no_room)?;
        let heading = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
        let x = match config.model {
            Model::SingleIntegrator => vec![p[0], p[1]],
            Model::KinematicUnicycle => vec![p[0], p[1], heading],
            Model::Unicycle => vec![p[0], p[1], heading, 0.0],
        };
        let best = dist(&x, goal);
        Ok(Self {
            name: format!("r{k}"),
            x,
            goal,
            trace: Vec::new(),
            travelled: 0.0,
            goals_reached: 0,
            goals_abandoned: 0,
            collisions: 0,
            min_clearance: f64::INFINITY,
            best,
            since_best: 0.0,
            rng,
        })
    }

    /// This tick's request; `margin_gain` is [`World::margin_gain`] for the run's model.
    fn request(
        &self,
        world: &World,
        config: &LoadConfig,
        bounds: &(Vec<f64>, Vec<f64>),
        margin_gain: f64,
    ) -> FilterRequest {
        let model = config.model;
        let u_nom = go_to_goal(
            model,
            &self.x,
            self.goal,
            &GoToGoal::default(),
            &bounds.0,
            &bounds.1,
        );
        let epsilon = config.epsilon.unwrap_or_else(|| {
            // Where h settles, put the most h can fall in one tick of held input.
            let (p_rate, theta_rate) = model.pose_rate_bound(&self.x, &bounds.0, &bounds.1);
            let fall = (p_rate + world.robot.radius() * theta_rate) * config.dt();
            margin_gain * fall
        });
        FilterRequest {
            shape: world.shape_ref.clone(),
            model: model.name().to_string(),
            state: self.x.clone(),
            u_nom,
            params: (epsilon > 0.0).then(|| ParamsPatch {
                epsilon: Some(epsilon),
                ..ParamsPatch::default()
            }),
        }
    }

    /// Applies `u` for one tick, checks the new pose, moves the goal when reached or
    /// given up.
    fn advance(&mut self, u: &[f64], world: &World, config: &LoadConfig, t: f64) {
        let dt = config.dt();
        let before = [self.x[0], self.x[1]];
        self.x = step(config.model, &self.x, u, dt, SUBSTEPS);
        self.travelled += (self.x[0] - before[0]).hypot(self.x[1] - before[1]);
        let clearance = world.clearance(config.model, &self.x);
        self.min_clearance = self.min_clearance.min(clearance);
        if clearance < -COLLISION_TOLERANCE {
            self.collisions += 1;
        }
        if config.trace_hz > 0.0 {
            let every = 1.0 / config.trace_hz;
            let last = self.trace.last().map_or(f64::NEG_INFINITY, |r| r[0]);
            if t - last >= every - 1e-9 {
                let theta = config.model.pose(&self.x).theta;
                self.trace.push([t, self.x[0], self.x[1], theta]);
            }
        }
        let d = dist(&self.x, self.goal);
        if d < self.best - PROGRESS {
            self.best = d;
            self.since_best = 0.0;
        } else {
            self.since_best += dt;
        }
        let reached = d < GOAL_TOLERANCE;
        if reached || self.since_best > PATIENCE_S {
            if reached {
                self.goals_reached += 1;
            } else {
                self.goals_abandoned += 1;
            }
            let here = [self.x[0], self.x[1]];
            if let Some(g) = world.goal_from(&mut self.rng, here, SPAWN_CLEARANCE) {
                self.goal = g;
            }
            self.best = dist(&self.x, self.goal);
            self.since_best = 0.0;
        }
    }
}

fn dist(x: &[f64], goal: [f64; 2]) -> f64 {
    (goal[0] - x[0]).hypot(goal[1] - x[1])
}

/// The fallback of a tick without a control: brake.
pub fn fallback(model: Model, x: &[f64], dt: f64, bounds: &(Vec<f64>, Vec<f64>)) -> Vec<f64> {
    match model {
        Model::SingleIntegrator | Model::KinematicUnicycle => vec![0.0; model.input_dim()],
        Model::Unicycle => vec![0.0, (-x[3] / dt).clamp(bounds.0[1], bounds.1[1])],
    }
}

/// Counters the robots update as they go; the progress line and the report read them.
#[derive(Debug)]
pub struct Live {
    started: Instant,
    /// Queries sent.
    pub sent: AtomicU64,
    /// Replies that arrived in time and decoded.
    pub ok: AtomicU64,
    /// Error replies.
    pub errors: AtomicU64,
    /// Queries without a reply by the deadline.
    pub timeouts: AtomicU64,
    /// Robot ticks without a control by the deadline (no reply, error, or late).
    pub deadline_misses: AtomicU64,
    /// Robot ticks in collision.
    pub collisions: AtomicU64,
    /// Robot ticks skipped because the loop itself fell behind its rate.
    pub skipped: AtomicU64,
    /// Filter statuses: optimal, relaxed, infeasible.
    pub statuses: [AtomicU64; 3],
    /// Bytes of requests and replies.
    pub request_bytes: AtomicU64,
    /// Reply bytes.
    pub reply_bytes: AtomicU64,
    min_h: Mutex<f64>,
    latency_us: Mutex<Histogram<u64>>,
    timeline: Mutex<Timeline>,
    first_error: Mutex<Option<String>>,
}

impl Live {
    fn new() -> Self {
        Self {
            started: Instant::now(),
            sent: AtomicU64::new(0),
            ok: AtomicU64::new(0),
            errors: AtomicU64::new(0),
            timeouts: AtomicU64::new(0),
            deadline_misses: AtomicU64::new(0),
            collisions: AtomicU64::new(0),
            skipped: AtomicU64::new(0),
            statuses: Default::default(),
            request_bytes: AtomicU64::new(0),
            reply_bytes: AtomicU64::new(0),
            min_h: Mutex::new(f64::INFINITY),
            latency_us: Mutex::new(report::histogram()),
            timeline: Mutex::new(Timeline::default()),
            first_error: Mutex::new(None),
        }
    }

    /// Seconds since the run started.
    pub fn elapsed(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// The smallest h among the replies so far.
    pub fn min_h(&self) -> f64 {
        *self.min_h.lock().expect("live lock")
    }

    /// A latency percentile so far, ms.
    pub fn latency_ms(&self, quantile: f64) -> f64 {
        self.latency_us
            .lock()
            .expect("live lock")
            .value_at_quantile(quantile) as f64
            / 1000.0
    }

    fn second(&self) -> usize {
        self.elapsed() as usize
    }

    fn record_ok(&self, latency: Duration, request: usize, reply: usize) {
        self.ok.fetch_add(1, Ordering::Relaxed);
        self.request_bytes
            .fetch_add(request as u64, Ordering::Relaxed);
        self.reply_bytes.fetch_add(reply as u64, Ordering::Relaxed);
        let us = (latency.as_micros() as u64).clamp(1, report::MAX_LATENCY_US);
        let _ = self.latency_us.lock().expect("live lock").record(us);
        self.timeline
            .lock()
            .expect("live lock")
            .add_ok(self.second());
    }

    fn record_miss(&self, robots: u64) {
        self.deadline_misses.fetch_add(robots, Ordering::Relaxed);
        self.timeline
            .lock()
            .expect("live lock")
            .add_misses(self.second(), robots);
    }

    fn record_failure(&self, e: &ClientError) {
        match e {
            ClientError::NoReply { .. } => self.timeouts.fetch_add(1, Ordering::Relaxed),
            _ => self.errors.fetch_add(1, Ordering::Relaxed),
        };
        if !matches!(e, ClientError::NoReply { .. }) {
            self.note_error(e.to_string());
        }
    }

    /// Keeps the first error of the run, to say in the report what went wrong.
    fn note_error(&self, message: String) {
        self.first_error
            .lock()
            .expect("live lock")
            .get_or_insert(message);
    }

    fn record_reply(&self, reply: &FilterReply) {
        let k = match reply.status.as_str() {
            "optimal" => 0,
            "relaxed" => 1,
            _ => 2,
        };
        self.statuses[k].fetch_add(1, Ordering::Relaxed);
        if let Some(h) = reply.barriers.iter().map(|b| b.h).reduce(f64::min) {
            let mut min = self.min_h.lock().expect("live lock");
            *min = min.min(h);
        }
    }
}

/// Where the queries go.
#[derive(Debug, Clone)]
struct Route {
    client: Client,
    target: Target,
}

impl Route {
    fn filter_key(&self, map: &str, robot: &str) -> String {
        match self.target {
            Target::Service => self.client.keys().filter(map, robot),
            Target::Echo => echo::key(self.client.keys(), &format!("filter/{map}/{robot}")),
        }
    }

    fn batch_key(&self, map: &str) -> String {
        match self.target {
            Target::Service => self.client.keys().batch(map),
            Target::Echo => echo::key(self.client.keys(), &format!("batch/{map}")),
        }
    }
}

/// Reads `config.map` from the server and runs a load against `client`; `live` is
/// updated as it goes (share it with a progress display). `target` says whether replies
/// are filter replies or echoes.
pub async fn run(
    client: &Client,
    target: Target,
    config: &LoadConfig,
    live: Arc<Live>,
) -> anyhow::Result<(Report, Vec<Robot>)> {
    let world = Arc::new(World::read(client, config).await?);
    run_in(world, client, target, config, live).await
}

/// [`run`] in a world already read (the echo baseline drives the service's world).
pub async fn run_in(
    world: Arc<World>,
    client: &Client,
    target: Target,
    config: &LoadConfig,
    live: Arc<Live>,
) -> anyhow::Result<(Report, Vec<Robot>)> {
    config.check()?;
    let robots = (0..config.robots)
        .map(|k| Robot::spawn(k, &world, config))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let route = Route {
        client: client.clone(),
        target,
    };
    let started = Instant::now();
    let robots = if config.batch {
        batch_loop(route, world.clone(), config.clone(), robots, live.clone()).await
    } else {
        let mut tasks = Vec::with_capacity(robots.len());
        let n = robots.len();
        for (k, robot) in robots.into_iter().enumerate() {
            let offset = k as f64 / n as f64;
            tasks.push(tokio::spawn(robot_loop(
                route.clone(),
                world.clone(),
                config.clone(),
                robot,
                offset,
                live.clone(),
            )));
        }
        let mut out = Vec::with_capacity(n);
        for t in tasks {
            out.push(t.await?);
        }
        out
    };
    let seconds = started.elapsed().as_secs_f64();
    let report = Report::new(config, target, &world, &robots, &live, seconds);
    Ok((report, robots))
}

/// Fresh counters for a run.
pub fn live() -> Arc<Live> {
    Arc::new(Live::new())
}

/// A loop's tick clock at the configured rate (or none, back to back).
struct Clock {
    period: Option<Duration>,
    next: Instant,
}

impl Clock {
    /// First tick at `start` plus `offset` periods.
    fn new(config: &LoadConfig, start: Instant, offset: f64) -> Self {
        let period = (config.rate_hz > 0.0).then(|| Duration::from_secs_f64(1.0 / config.rate_hz));
        Self {
            period,
            next: start + period.map_or(Duration::ZERO, |p| p.mul_f64(offset)),
        }
    }

    /// Waits for the next tick and returns how many ticks were skipped: a loop that
    /// fell behind skips the ticks it missed rather than bursting.
    async fn tick(&mut self) -> u64 {
        let Some(p) = self.period else {
            return 0;
        };
        tokio::time::sleep_until(self.next).await;
        self.next += p;
        let now = Instant::now();
        let mut skipped = 0;
        while self.next + p < now {
            self.next += p;
            skipped += 1;
        }
        skipped
    }
}

async fn robot_loop(
    route: Route,
    world: Arc<World>,
    config: LoadConfig,
    mut robot: Robot,
    offset: f64,
    live: Arc<Live>,
) -> Robot {
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(config.seconds);
    let deadline = config.tick_deadline();
    let bounds = config.model.default_bounds();
    let margin_gain = world.margin_gain(config.model);
    let format = route.client.format();
    let key = route.filter_key(&config.map, &robot.name);
    // Ticks of different robots are spread evenly over the period.
    let mut clock = Clock::new(&config, start, offset);
    let mut ticks = 0u64;
    loop {
        let skipped = clock.tick().await;
        live.skipped.fetch_add(skipped, Ordering::Relaxed);
        if Instant::now() >= end {
            break;
        }
        let request = robot.request(&world, &config, &bounds, margin_gain);
        let payload = format.encode(&request);
        let bytes = payload.len();
        live.sent.fetch_add(1, Ordering::Relaxed);
        let sent = Instant::now();
        let outcome = route.client.raw(&key, payload, deadline).await;
        let latency = sent.elapsed();
        let u = match outcome {
            Ok(reply) if latency <= deadline => match route.target {
                Target::Echo => {
                    live.record_ok(latency, bytes, reply.len());
                    Some(request.u_nom)
                }
                Target::Service => match format.decode_reply::<FilterReply>(&reply) {
                    Ok(r) => {
                        live.record_ok(latency, bytes, reply.len());
                        live.record_reply(&r);
                        (r.status != "infeasible").then_some(r.u)
                    }
                    Err(e) => {
                        live.record_failure(&ClientError::Decode {
                            key: key.clone(),
                            message: e.message,
                        });
                        None
                    }
                },
            },
            Ok(_) => {
                live.timeouts.fetch_add(1, Ordering::Relaxed);
                None
            }
            Err(e) => {
                live.record_failure(&e);
                None
            }
        };
        let u = u.unwrap_or_else(|| {
            live.record_miss(1);
            fallback(config.model, &robot.x, config.dt(), &bounds)
        });
        ticks += 1;
        let before = robot.collisions;
        robot.advance(&u, &world, &config, ticks as f64 * config.dt());
        live.collisions
            .fetch_add(robot.collisions - before, Ordering::Relaxed);
        if config.rate_hz <= 0.0 {
            tokio::task::yield_now().await;
        }
    }
    robot
}

async fn batch_loop(
    route: Route,
    world: Arc<World>,
    config: LoadConfig,
    mut robots: Vec<Robot>,
    live: Arc<Live>,
) -> Vec<Robot> {
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(config.seconds);
    let deadline = config.tick_deadline();
    let bounds = config.model.default_bounds();
    let margin_gain = world.margin_gain(config.model);
    let format: Format = route.client.format();
    let key = route.batch_key(&config.map);
    let mut clock = Clock::new(&config, start, 0.0);
    let mut ticks = 0u64;
    let n = robots.len() as u64;
    loop {
        let skipped = clock.tick().await;
        live.skipped.fetch_add(skipped * n, Ordering::Relaxed);
        if Instant::now() >= end {
            break;
        }
        let requests: Vec<FilterRequest> = robots
            .iter()
            .map(|r| r.request(&world, &config, &bounds, margin_gain))
            .collect();
        let batch = BatchRequest {
            robots: robots
                .iter()
                .zip(&requests)
                .map(|(r, q)| BatchItem {
                    robot: r.name.clone(),
                    request: q.clone(),
                })
                .collect(),
            deadline_ms: Some(deadline.as_secs_f64() * 1000.0),
        };
        let payload = format.encode(&batch);
        let bytes = payload.len();
        live.sent.fetch_add(1, Ordering::Relaxed);
        let sent = Instant::now();
        let outcome = route.client.raw(&key, payload, deadline).await;
        let latency = sent.elapsed();
        let controls: Vec<Option<Vec<f64>>> = match outcome {
            Ok(reply) if latency <= deadline => match route.target {
                Target::Echo => {
                    live.record_ok(latency, bytes, reply.len());
                    requests.into_iter().map(|q| Some(q.u_nom)).collect()
                }
                Target::Service => match format.decode_reply::<BatchReply>(&reply) {
                    Ok(r) if r.results.len() == robots.len() => {
                        live.record_ok(latency, bytes, reply.len());
                        r.results
                            .into_iter()
                            .map(|item| match (item.ok, item.error) {
                                (Some(reply), _) => {
                                    live.record_reply(&reply);
                                    (reply.status != "infeasible").then_some(reply.u)
                                }
                                (None, error) => {
                                    live.errors.fetch_add(1, Ordering::Relaxed);
                                    if let Some(e) = error {
                                        live.note_error(format!("{}: {e}", item.robot));
                                    }
                                    None
                                }
                            })
                            .collect()
                    }
                    Ok(r) => {
                        live.record_failure(&ClientError::Decode {
                            key: key.clone(),
                            message: format!(
                                "{} results for {} robots",
                                r.results.len(),
                                robots.len()
                            ),
                        });
                        vec![None; robots.len()]
                    }
                    Err(e) => {
                        live.record_failure(&ClientError::Decode {
                            key: key.clone(),
                            message: e.message,
                        });
                        vec![None; robots.len()]
                    }
                },
            },
            Ok(_) => {
                live.timeouts.fetch_add(1, Ordering::Relaxed);
                vec![None; robots.len()]
            }
            Err(e) => {
                live.record_failure(&e);
                vec![None; robots.len()]
            }
        };
        ticks += 1;
        let t = ticks as f64 * config.dt();
        let mut missed = 0;
        let mut collided = 0;
        for (robot, u) in robots.iter_mut().zip(controls) {
            let u = u.unwrap_or_else(|| {
                missed += 1;
                fallback(config.model, &robot.x, config.dt(), &bounds)
            });
            let before = robot.collisions;
            robot.advance(&u, &world, &config, t);
            collided += robot.collisions - before;
        }
        if missed > 0 {
            live.record_miss(missed);
        }
        live.collisions.fetch_add(collided, Ordering::Relaxed);
        debug_assert!(missed <= n);
        if config.rate_hz <= 0.0 {
            tokio::task::yield_now().await;
        }
    }
    robots
}
