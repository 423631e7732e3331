//! The batched loop: the whole fleet in one `batch` request a tick, answered robot by
//! robot in order.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use polycbf_proto::{BatchItem, BatchReply, BatchRequest, FilterRequest};
use tokio::time::Instant;

use super::clock::Clock;
use super::live::Live;
use super::robot::{Answer, Robot};
use super::world::World;
use super::{Link, LoadConfig, Target};
use crate::client::ClientError;

/// Drives `robots` for the run, one batch a tick.
pub(super) async fn batch_loop(
    link: Link,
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
        let outcome = link.client.raw(&key, payload, deadline).await;
        let latency = sent.elapsed();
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
        ticks += 1;
        let t = ticks as f64 * config.dt();
        let (mut missed, mut collided) = (0, 0);
        for (robot, answer) in robots.iter_mut().zip(answers) {
            let (miss, hit) = robot.drive(answer, &world, &config, &live, t);
            missed += miss as u64;
            collided += hit as u64;
        }
        if missed > 0 {
            live.record_miss(missed);
        }
        live.collisions.fetch_add(collided, Ordering::Relaxed);
        live.record_own_work((sent - work) + answered.elapsed());
        if config.rate_hz <= 0.0 {
            tokio::task::yield_now().await;
        }
    }
    robots
}
