//! The per-robot loop: every robot its own task, one filter query a tick, ticks of
//! different robots spread evenly over the period.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use polycbf_proto::FilterReply;
use tokio::time::Instant;

use super::clock::Clock;
use super::live::Live;
use super::robot::{Answer, Robot};
use super::world::World;
use super::{Link, LoadConfig, Target};
use crate::client::ClientError;

/// Drives `robot` for the run; `offset` (0..1) is where in the period its ticks fall.
pub(super) async fn robot_loop(
    link: Link,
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
        live.sent.fetch_add(1, Ordering::Relaxed);
        let sent = Instant::now();
        let outcome = link.client.raw(&key, payload, deadline).await;
        let latency = sent.elapsed();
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
        ticks += 1;
        let (missed, collided) =
            robot.drive(answer, &world, &config, &live, ticks as f64 * config.dt());
        if missed {
            live.record_miss(1);
        }
        live.collisions
            .fetch_add(collided as u64, Ordering::Relaxed);
        live.record_own_work((sent - work) + answered.elapsed());
        if config.rate_hz <= 0.0 {
            tokio::task::yield_now().await;
        }
    }
    robot
}
