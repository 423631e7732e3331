//! The batched loop: the whole fleet in one `batch` request a tick, answered robot by
//! robot in order.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use polycbf_proto::{BatchItem, BatchReply, BatchRequest, FilterRequest};
use rayon::prelude::*;
use tokio::time::Instant;

use super::agents::Publishers;
use super::clock::Clock;
use super::config::{LoadConfig, Target};
use super::link::Link;
use super::live::{Contacts, Live};
use super::robot::{Answer, Robot};
use super::spawn::Start;
use super::world::World;
use polycbf_client::ClientError;

/// Drives the robots from `start` for the run, one batch a tick; walks the agents and
/// puts their samples after every tick.
pub(super) async fn batch_loop(
    link: Link,
    world: Arc<World>,
    config: LoadConfig,
    start: Start,
    publishers: Publishers,
    live: Arc<Live>,
) -> Vec<Robot> {
    let Start {
        mut robots,
        mut agents,
        bodies,
        mut grid,
    } = start;
    let model = config.model;
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(config.seconds);
    let deadline = config.tick_deadline();
    let bounds = config.model.default_bounds();
    let margin_gain = world.margin_gain(config.model);
    let format = link.client.format();
    let key = link.batch_key(&config.map);
    let mut clock = Clock::new(&config, start, 0.0);
    let mut ticks = 0u64;
    let n = robots.len();
    loop {
        let skipped = clock.tick().await;
        live.skipped
            .fetch_add(skipped * n as u64, Ordering::Relaxed);
        if Instant::now() >= end {
            break;
        }
        let work = Instant::now();
        // The per-robot work of a tick (nominal controls, driving with the obstacle check,
        // the check between bodies) is spread over rayon's pool.
        let requests: Vec<FilterRequest> = robots
            .par_iter()
            .map(|r| r.request(&world, &config, &bounds, margin_gain))
            .collect();
        let batch = BatchRequest {
            robots: robots
                .iter()
                .zip(&requests)
                .map(|(r, q)| BatchItem {
                    robot: r.name.clone(),
                    // A batch item's reply is the lean one unless it names another.
                    request: FilterRequest {
                        reply: None,
                        ..q.clone()
                    },
                })
                .collect(),
            deadline_ms: Some(deadline.as_secs_f64() * 1000.0),
        };
        let payload = format.encode(&batch);
        let bytes = payload.len();
        let (outcome, latency) = link.ask(&key, payload, deadline, &live).await;
        let answered = Instant::now();
        let missing = || (0..n).map(|_| Answer::Missing).collect();
        let answers: Vec<Answer> = match outcome {
            Ok(reply) if latency <= deadline => match link.target {
                Target::Echo => {
                    live.record_ok(latency, bytes, reply.len());
                    requests
                        .into_iter()
                        .map(|q| Answer::Echoed(q.u_nom))
                        .collect()
                }
                Target::Service => match format.decode_reply::<BatchReply>(&reply) {
                    Ok(r) if r.results.len() == n => {
                        live.record_ok(latency, bytes, reply.len());
                        r.results
                            .into_iter()
                            .map(|item| match item.outcome {
                                Ok(reply) => Answer::Filtered(reply),
                                Err(e) => {
                                    live.errors.fetch_add(1, Ordering::Relaxed);
                                    live.note_error(format!("{}: {e}", item.robot));
                                    Answer::Missing
                                }
                            })
                            .collect()
                    }
                    Ok(r) => {
                        live.record_failure(&ClientError::Decode {
                            key: key.clone(),
                            message: format!("{} results for {n} robots", r.results.len()),
                        });
                        missing()
                    }
                    Err(e) => {
                        live.record_failure(&ClientError::Decode {
                            key: key.clone(),
                            message: e.message,
                        });
                        missing()
                    }
                },
            },
            Ok(_) => {
                live.timeouts.fetch_add(1, Ordering::Relaxed);
                missing()
            }
            Err(e) => {
                live.record_failure(&e);
                missing()
            }
        };
        let sent = (answered - latency) - start;
        for (robot, answer) in robots.iter_mut().zip(&answers) {
            let arrived = answer.answered().then(|| answered - start);
            robot.gaps.record(sent, arrived);
        }
        ticks += 1;
        let t = ticks as f64 * config.dt();
        let missed: u64 = robots
            .par_iter_mut()
            .zip(answers)
            .map(|(robot, answer)| u64::from(robot.drive(answer, &world, &config, &live, t)))
            .sum();
        if missed > 0 {
            live.record_miss(missed);
        }
        if !agents.is_empty() {
            agents.step(&world, config.dt());
            let sent = publishers.publish(&agents).await;
            live.agent_samples.fetch_add(sent, Ordering::Relaxed);
        }
        for (k, robot) in robots.iter().enumerate() {
            grid.place(k, robot.pose(model));
        }
        for (k, agent) in agents.list.iter().enumerate() {
            grid.place(n + k, agent.pose);
        }
        let travel: Vec<[f64; 2]> = robots.iter().map(|r| r.travel(model)).collect();
        let met = bodies.check_all(&grid, &travel);
        let mut contacts = Contacts::default();
        for (robot, met) in robots.iter_mut().zip(&met) {
            contacts += robot.end_tick(met);
        }
        live.record_contacts(&contacts);
        live.record_own_work((answered - work).saturating_sub(latency) + answered.elapsed());
        if config.rate_hz <= 0.0 {
            tokio::task::yield_now().await;
        }
    }
    for robot in &mut robots {
        robot.gaps.close(end - start);
    }
    robots
}
