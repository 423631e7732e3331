//! The many-robot load generator.
//!
//! Each simulated robot runs its own closed loop at a fixed rate: a go-to-goal controller
//! proposes `u_nom`, the service returns the filtered `u` (one query per robot,
//! [`per_robot`], or one batch per tick for the whole fleet, [`batch`]), and the robot
//! integrates its dynamics with it ([`robot`]). A robot whose reply misses the tick
//! deadline brakes ([`robot::brake`]) and the tick counts as a deadline miss. Robots start
//! apart ([`spawn`]) and steer right of a robot close ahead ([`keep_right`]); agents walk
//! through the map and are put to the service every tick ([`agents`]). Every pose is
//! checked by the load generator itself, with parry's contact query: against the map
//! ([`world::World::clearance`]) and against the other robots and the agents
//! ([`contacts`], over a grid of the latest poses). A circles run drives on the map's
//! disc-cut copy ([`discs`]), and is checked against the map itself.

pub mod agents;
pub mod batch;
mod clock;
pub mod config;
pub mod contacts;
pub mod discs;
pub mod echo;
pub mod keep_right;
mod link;
pub mod live;
pub mod per_robot;
pub mod report;
pub mod robot;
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
    let start = spawn::start(&world, config)?;
    let publishers = agents::Publishers::declare(client, &config.map, &start.agents).await?;
    let link = Link {
        client: client.clone(),
        target,
    };
    let started = Instant::now();
    let robots = if config.batch {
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
                tokio::spawn(per_robot::robot_loop(
                    link.clone(),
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
    let report = Report::new(config, target, &world, &robots, &live, seconds);
    Ok((report, robots))
}
