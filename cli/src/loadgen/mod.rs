//! The many-robot load generator.
//!
//! Each simulated robot runs its own closed loop at a fixed rate: a go-to-goal controller
//! proposes `u_nom`, the service returns the filtered `u` (one query per robot,
//! [`per_robot`], or one batch per tick for the whole fleet, [`batch`]), and the robot
//! integrates its dynamics with it ([`robot`]). A robot whose reply misses the tick
//! deadline brakes ([`robot::brake`]) and the tick counts as a deadline miss; so does a
//! query that ends without any reply, as Zenoh ends one when no queryable matches or the
//! server dies mid-query. Robots start apart ([`spawn`]) and steer right of a robot close
//! ahead ([`keep_right`]); agents walk through the map and are put to the service every
//! tick ([`agents`]). Every pose is checked by the load generator itself, with parry's
//! contact query: against the map ([`world::World::clearance`]) and against the other
//! robots and the agents ([`contacts`], over a grid of the latest poses). A circles run
//! drives on the map's disc-cut copy ([`discs`]), and is checked against the map itself.
//! A per-robot run may split its robots across several Zenoh sessions ([`sides`]), one
//! per server, and the report says how long each robot went without a reply ([`gaps`]).

pub mod agents;
pub mod batch;
mod clock;
pub mod config;
pub mod contacts;
pub mod discs;
pub mod echo;
pub mod gaps;
pub mod keep_right;
mod link;
pub mod live;
pub mod per_robot;
pub mod report;
pub mod robot;
pub mod sides;
pub mod spawn;
pub mod timeline;
pub mod world;

use std::sync::Arc;

use tokio::time::Instant;

pub use config::{LoadConfig, RightOfWay, Target, DEFAULT_MAP};
use link::Link;
pub use live::{live, Live};
use polycbf_client::Client;
pub use report::Report;
pub use robot::{Robot, GOAL_TOLERANCE};
pub use sides::Sides;
pub use timeline::Timeline;
use world::World;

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
    run_in(world, &Sides::one(client.clone()), target, config, live).await
}

/// [`run`] in a world already read (the echo baseline drives the service's world), its
/// robots split across `sides` (robot k asks through side k % sides; per robot only).
pub async fn run_in(
    world: Arc<World>,
    sides: &Sides,
    target: Target,
    config: &LoadConfig,
    live: Arc<Live>,
) -> anyhow::Result<(Report, Vec<Robot>)> {
    config.check()?;
    anyhow::ensure!(
        !(config.batch && sides.count() > 1),
        "a batch goes through one session: several sides need per-robot requests"
    );
    let start = spawn::start(&world, config)?;
    let publishers = agents::Publishers::declare(sides, &config.map, &start.agents).await?;
    let started = Instant::now();
    let robots = if config.batch {
        let link = Link {
            client: sides.first().clone(),
            target,
        };
        batch::batch_loop(
            link,
            world.clone(),
            config.clone(),
            start,
            publishers,
            live.clone(),
        )
        .await
    } else {
        let spawn::Start {
            robots,
            agents,
            bodies,
            grid,
        } = start;
        let n = robots.len();
        let shared = Arc::new(per_robot::BodyGrid::new(bodies, grid));
        let walk = (!agents.is_empty()).then(|| {
            tokio::spawn(per_robot::agents_loop(
                world.clone(),
                config.clone(),
                agents,
                publishers,
                shared.clone(),
                live.clone(),
            ))
        });
        let tasks: Vec<_> = robots
            .into_iter()
            .enumerate()
            .map(|(k, robot)| {
                let link = Link {
                    client: sides.of_robot(k).clone(),
                    target,
                };
                tokio::spawn(per_robot::robot_loop(
                    link,
                    world.clone(),
                    config.clone(),
                    (k, robot),
                    k as f64 / n as f64,
                    shared.clone(),
                    live.clone(),
                ))
            })
            .collect();
        let mut out = Vec::with_capacity(n);
        for t in tasks {
            out.push(t.await?);
        }
        if let Some(walk) = walk {
            walk.await?;
        }
        out
    };
    let seconds = started.elapsed().as_secs_f64();
    let per_side = sides.robots_per_side(robots.len());
    let report = Report::new(config, target, &world, &robots, &live, seconds, per_side);
    Ok((report, robots))
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use polycbf_proto::ConnectArgs;
    use tokio::time::timeout;

    use super::*;
    use crate::loadgen::echo::{self, Echo};
    use crate::loadgen::gaps::GAP_LIMIT;
    use crate::loadgen::world::warehouse;

    /// Two sides, the second's session reaching nothing: its gets end with zero replies
    /// (Zenoh's answer when no queryable matches, as when a server has died), which count
    /// as missed ticks on which its robots brake, and the run goes on to its end; the
    /// first side's robots drive on the echo's replies.
    #[test]
    fn a_side_without_a_server_misses_its_ticks_and_its_robots_brake() {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .unwrap();
        let within = Duration::from_secs(10);
        let (report, robots) = runtime.block_on(async {
            let endpoint = crate::loopback::free_endpoint().unwrap();
            let host = zenoh::open(ConnectArgs::listen_on(&endpoint).to_config().unwrap());
            let host = timeout(within, host).await.unwrap().unwrap();
            let to_host = ConnectArgs::connect_to(&endpoint);
            let answering = timeout(within, Client::connect(&to_host)).await;
            let answering = answering.unwrap().unwrap();
            let _echo = Echo::declare(&host, answering.keys()).await.unwrap();
            let probe = echo::key(answering.keys(), "filter/warehouse/probe");
            let ready = async {
                while answering
                    .raw(&probe, Vec::new(), Duration::from_millis(500))
                    .await
                    .is_err()
                {}
            };
            timeout(within, ready).await.expect("the echo answers");
            let nowhere = ConnectArgs::listen_on("tcp/127.0.0.1:0");
            let alone = timeout(within, Client::connect(&nowhere)).await;
            let alone = alone.unwrap().unwrap();
            let sides = Sides::new(vec![answering, alone]).unwrap();
            let config = LoadConfig {
                robots: 4,
                rate_hz: 50.0,
                seconds: 1.0,
                ..LoadConfig::default()
            };
            let world = Arc::new(warehouse());
            let run = run_in(world, &sides, Target::Echo, &config, live());
            timeout(Duration::from_secs(30), run)
                .await
                .expect("the run ends")
                .unwrap()
        });
        assert_eq!(report.sides, [2, 2]);
        assert!(report.queries.ok > 0, "{:?}", report.queries);
        // No reply at all is a query without a reply, not an error.
        assert!(report.queries.timeout > 0, "{:?}", report.queries);
        assert_eq!(report.queries.error, 0, "{:?}", report.first_error);
        assert!(report.deadline_misses >= report.queries.timeout);
        for robot in robots.iter().skip(1).step_by(2) {
            // The kinematic unicycle brakes to zero velocity: it never moved.
            assert_eq!(robot.travelled, 0.0, "{}", robot.name);
            // Never answered: its gap runs from its first request, within a period of
            // the start, to the end a second later.
            assert!(robot.gaps.worst() > GAP_LIMIT, "{}", robot.name);
        }
        for robot in robots.iter().step_by(2) {
            assert!(robot.travelled > 0.0, "{} drove on the echo", robot.name);
        }
        assert!(report.robots_gap_over_100ms >= 2);
        assert!(report.worst_gap_ms > 100.0, "{}", report.worst_gap_ms);
    }
}
