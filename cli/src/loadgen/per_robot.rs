//! The per-robot loop: every robot its own task, one filter query a tick, ticks of
//! different robots spread evenly over the period; the agents walk in a task of their
//! own at the same rate.
//!
//! The tasks share the grid of every body's latest pose ([`BodyGrid`]). A robot that has
//! moved puts its pose there and copies out its neighbours under the lock, then checks
//! itself against them outside it: the lock is held for a few hundred nanoseconds a tick.

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use polycbf_proto::FilterReply;
use tokio::time::Instant;

use super::agents::{Agents, Publishers};
use super::clock::Clock;
use super::config::{LoadConfig, Target};
use super::contacts::Grid;
use super::contacts::{Bodies, Pairs};
use super::link::Link;
use super::live::Live;
use super::robot::{Answer, Robot};
use super::world::World;
use polycbf_client::ClientError;

/// The bodies' shapes and the grid of their latest poses, which the tasks of a run share.
#[derive(Debug)]
pub(super) struct BodyGrid {
    bodies: Bodies,
    grid: Mutex<Grid>,
}

impl BodyGrid {
    /// Shares `grid`, which holds every body's start.
    pub(super) fn new(bodies: Bodies, grid: Grid) -> Self {
        Self {
            bodies,
            grid: Mutex::new(grid),
        }
    }
}

/// Drives robot `k` for the run; `offset` (0..1) is where in the period its ticks fall.
pub(super) async fn robot_loop(
    link: Link,
    world: Arc<World>,
    config: LoadConfig,
    (k, mut robot): (usize, Robot),
    offset: f64,
    shared: Arc<BodyGrid>,
    live: Arc<Live>,
) -> Robot {
    let model = config.model;
    let mut near = Vec::new();
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(config.seconds);
    let deadline = config.tick_deadline();
    let bounds = config.model.default_bounds();
    let margin_gain = world.margin_gain(config.model);
    let format = link.client.format();
    let key = link.filter_key(&config.map, &robot.name);
    let mut clock = Clock::new(&config, start, offset);
    let mut ticks = 0u64;
    loop {
        let skipped = clock.tick().await;
        live.skipped.fetch_add(skipped, Ordering::Relaxed);
        if Instant::now() >= end {
            break;
        }
        let work = Instant::now();
        let request = robot.request(&world, &config, &bounds, margin_gain);
        let payload = format.encode(&request);
        let bytes = payload.len();
        let (outcome, latency) = link.ask(&key, payload, deadline, &live).await;
        let answered = Instant::now();
        let answer = match outcome {
            Ok(reply) if latency <= deadline => match link.target {
                Target::Echo => {
                    live.record_ok(latency, bytes, reply.len());
                    Answer::Echoed(request.u_nom)
                }
                Target::Service => match format.decode_reply::<FilterReply>(&reply) {
                    Ok(r) => {
                        live.record_ok(latency, bytes, reply.len());
                        Answer::Filtered(r)
                    }
                    Err(e) => {
                        live.record_failure(&ClientError::Decode {
                            key: key.clone(),
                            message: e.message,
                        });
                        Answer::Missing
                    }
                },
            },
            Ok(_) => {
                live.timeouts.fetch_add(1, Ordering::Relaxed);
                Answer::Missing
            }
            Err(e) => {
                live.record_failure(&e);
                Answer::Missing
            }
        };
        let arrived = answer.answered().then(|| answered - start);
        robot.gaps.record((answered - latency) - start, arrived);
        ticks += 1;
        let missed = robot.drive(answer, &world, &config, &live, ticks as f64 * config.dt());
        if missed {
            live.record_miss(1);
        }
        let pose = robot.pose(model);
        {
            let mut grid = shared.grid.lock().expect("grid lock");
            grid.place(k, pose);
            shared.bodies.neighbours(&grid, k, pose, &mut near);
        }
        let met = shared
            .bodies
            .check(k, pose, robot.travel(model), &near, Pairs::All, |_, _| {});
        live.record_contacts(&robot.end_tick(&met));
        live.record_own_work((answered - work).saturating_sub(latency) + answered.elapsed());
        if config.rate_hz <= 0.0 {
            tokio::task::yield_now().await;
        }
    }
    robot.gaps.close(end - start);
    robot
}

/// Walks `agents` for the run at the robots' rate (100 Hz when they run back to back),
/// putting their poses in the shared grid and their samples to the service every tick.
pub(super) async fn agents_loop(
    world: Arc<World>,
    config: LoadConfig,
    mut agents: Agents,
    publishers: Publishers,
    shared: Arc<BodyGrid>,
    live: Arc<Live>,
) {
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(config.seconds);
    let mut paced = config;
    if paced.rate_hz <= 0.0 {
        paced.rate_hz = 100.0;
    }
    let mut clock = Clock::new(&paced, start, 0.0);
    let first = shared.bodies.robots();
    loop {
        clock.tick().await;
        if Instant::now() >= end {
            break;
        }
        agents.step(&world, paced.dt());
        {
            let mut grid = shared.grid.lock().expect("grid lock");
            for (k, a) in agents.list.iter().enumerate() {
                grid.place(first + k, a.pose);
            }
        }
        let sent = publishers.publish(&agents).await;
        live.agent_samples.fetch_add(sent, Ordering::Relaxed);
    }
}
