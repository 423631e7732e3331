//! `polycbf loadgen` and `polycbf demo`: a fleet of simulated robots against a server.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::{Args, ValueEnum};
use polycbf_core::model::Model;
use polycbf_proto::{ConnectArgs, Format, Geometry, Share, DEFAULT_ENDPOINT};

use super::progress::progress;
use crate::embedded::{Embedded, EmbeddedOptions};
use crate::loadgen::discs;
use crate::loadgen::echo::{self, Echo};
use crate::loadgen::report::LoadReport;
use crate::loadgen::world::World;
use crate::loadgen::{self, LoadConfig, RightOfWay, Robot, Sides, Target};
use crate::plot;
use polycbf_client::{Client, ClientError};

/// How long the load generator waits for a server to answer before giving up.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// The robots' model on the command line: the wire names (`single_integrator`, ...), or
/// the same with hyphens.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ModelArg {
    /// State (x, y), input velocity (vx, vy).
    #[value(name = "single_integrator", alias = "single-integrator")]
    SingleIntegrator,
    /// State (x, y, theta, v), input (omega, a).
    #[value(name = "unicycle")]
    Unicycle,
    /// State (x, y, theta), input (v, omega): a `cmd_vel` robot.
    #[value(name = "kinematic_unicycle", alias = "kinematic-unicycle")]
    KinematicUnicycle,
}

impl From<ModelArg> for Model {
    fn from(m: ModelArg) -> Self {
        match m {
            ModelArg::SingleIntegrator => Model::SingleIntegrator,
            ModelArg::Unicycle => Model::Unicycle,
            ModelArg::KinematicUnicycle => Model::KinematicUnicycle,
        }
    }
}

/// The encoding on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum FormatArg {
    /// Compact binary.
    Postcard,
    /// Text.
    Json,
}

/// What to compare against.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum Baseline {
    /// A bare echo queryable answering with the service's reply size.
    Echo,
    /// The same run with peers off: the goals a fleet reaches when its robots drive
    /// through each other.
    #[value(name = "peers-off")]
    PeersOff,
    /// The same run on every body's bounding circle (`geometry: circles`): the goals the
    /// common disc CBF reaches against the exact polygons, on the map's disc-cut copy
    /// `{map}-discs` (long parts as chains of short pieces). Not with `--geometry circles`.
    Circles,
}

/// Who gets the robots past each other, on the command line.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum RightOfWayArg {
    /// The service's rule of the road; the robots send plain go-to-goal inputs.
    Service,
    /// The load generator's own right-hand bias in the nominal input.
    Own,
    /// Neither: plain go-to-goal.
    None,
}

/// How a pair of robots splits its constraint, on the command line.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum ShareArg {
    /// Half each.
    Half,
    /// By priority: by default the lesser robot name goes first.
    Priority,
    /// In a batch, one QP over the inputs of the robots linked by pairs that both ask for
    /// it, each pair held to its whole condition rather than two shares.
    Joint,
}

impl From<ShareArg> for Share {
    fn from(s: ShareArg) -> Self {
        match s {
            ShareArg::Half => Share::Half,
            ShareArg::Priority => Share::Priority,
            ShareArg::Joint => Share::Joint,
        }
    }
}

/// The shapes the service computes the barriers on, on the command line.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum GeometryArg {
    /// The exact convex polygons (the protocol's default: nothing is sent).
    Polygons,
    /// Every robot, obstacle part (of the disc-cut map), peer and agent as its bounding
    /// circle.
    Circles,
}

impl From<GeometryArg> for Geometry {
    fn from(g: GeometryArg) -> Self {
        match g {
            GeometryArg::Polygons => Geometry::Polygons,
            GeometryArg::Circles => Geometry::Circles,
        }
    }
}

/// Whether the robots see each other, on the command line.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum PeersArg {
    /// The service keeps each robot off the other robots and the agents.
    On,
    /// Every request says `peers: false`: the robots see the map only.
    Off,
}

/// One side of a fleet split across sessions (`--side`): its Zenoh endpoints.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SideArg(pub Vec<String>);

/// `tcp/10.0.0.1:7447,tcp/10.0.0.2:7447` as a side; an empty endpoint is refused.
fn parse_side(text: &str) -> Result<SideArg, String> {
    let endpoints: Vec<String> = text.split(',').map(|e| e.trim().to_string()).collect();
    if endpoints.iter().any(String::is_empty) {
        return Err(format!(
            "{text:?} has an empty endpoint: a side is a comma-separated list of Zenoh \
             endpoints, e.g. tcp/127.0.0.1:7451,tcp/127.0.0.1:7447"
        ));
    }
    Ok(SideArg(endpoints))
}

/// The fleet's options beyond the robots themselves.
#[derive(Debug, Clone, Args)]
pub struct FleetArgs {
    /// Whether the service keeps each robot off the other robots and the agents.
    #[arg(long, value_enum, default_value_t = PeersArg::On)]
    pub peers: PeersArg,
    /// Uncontrolled agents (person-sized, on random walks) put to the service every tick.
    #[arg(long, default_value_t = 0)]
    pub agents: usize,
    /// Drive in the map laid out N × N times side by side (stored on the server as
    /// `{map}-NxN` before the run): the tiled warehouses of docs/benchmarks.md.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=8))]
    pub tiles: u16,
    /// Who gets the robots past each other.
    #[arg(long, value_enum, default_value_t = RightOfWayArg::Service)]
    pub right_of_way: RightOfWayArg,
    /// How a pair of robots splits its constraint (default: the map's). `joint` applies
    /// to `--batch` runs; a per-robot request is always half.
    #[arg(long, value_enum)]
    pub share: Option<ShareArg>,
    /// The shapes the service computes the barriers on; the load generator's own contact
    /// check keeps the true polygons either way. On circles the robots are sent to the
    /// map's disc-cut copy, stored as `{map}-discs` before the run: each obstacle part cut
    /// across its long axis into pieces no longer than it is wide, so that a long wall is
    /// a chain of small discs rather than one disc as long as the wall.
    #[arg(long, value_enum, default_value_t = GeometryArg::Polygons)]
    pub geometry: GeometryArg,
}

impl Default for FleetArgs {
    fn default() -> Self {
        Self {
            peers: PeersArg::On,
            agents: 0,
            tiles: 1,
            right_of_way: RightOfWayArg::Service,
            share: None,
            geometry: GeometryArg::Polygons,
        }
    }
}

/// Options of `polycbf loadgen`.
#[derive(Debug, Args)]
pub struct LoadgenArgs {
    /// The map to drive in.
    #[arg(long, default_value = loadgen::DEFAULT_MAP)]
    pub map: String,
    /// Robots simulated at once.
    #[arg(long, default_value_t = 100)]
    pub robots: usize,
    /// Control loop rate of every robot, Hz (0: each loop back to back).
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Duration of the run, s.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// The robots' model.
    #[arg(long, value_enum, default_value_t = ModelArg::KinematicUnicycle)]
    pub model: ModelArg,
    /// A robot shape named in the map (default: the map's first).
    #[arg(long)]
    pub shape: Option<String>,
    /// One batch request per tick for all robots.
    #[arg(long, conflicts_with = "per_robot")]
    pub batch: bool,
    /// One query per robot and tick (the default).
    #[arg(long)]
    pub per_robot: bool,
    /// Seed of the start poses and goals.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Reply deadline, ms (default: one tick).
    #[arg(long)]
    pub deadline_ms: Option<f64>,
    /// CBF margin ε sent with every request (default: the sampling margin, γ times the
    /// most h can fall in one tick).
    #[arg(long)]
    pub epsilon: Option<f64>,
    /// Encoding of the requests.
    #[arg(long, value_enum, default_value_t = FormatArg::Postcard)]
    pub format: FormatArg,
    /// Then run the same load again (same seed, map and robots) as a baseline, and report
    /// the ratio.
    #[arg(long, value_enum)]
    pub baseline: Option<Baseline>,
    /// Write the report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write an SVG of every trajectory over the map here.
    #[arg(long)]
    pub svg: Option<PathBuf>,
    /// Start an in-process server with the demo map (nothing else needs to run).
    #[arg(long)]
    pub embedded: bool,
    /// Worker threads of the embedded server (default: one per core).
    #[arg(long)]
    pub workers: Option<usize>,
    /// The most work (the budget's units) of a filter the embedded server computes on
    /// Zenoh's thread (default: the server's, 0: every filter goes to a worker; 50000 is
    /// the server's `INLINE_WORK`).
    #[arg(long, requires = "embedded")]
    pub inline_work: Option<usize>,
    /// Time the embedded server's phases of every filter and print where the time went.
    #[arg(long, requires = "embedded")]
    pub phases: bool,
    /// No progress display.
    #[arg(long)]
    pub quiet: bool,
    /// Split the robots across Zenoh sessions, one per `--side`, robot k on side
    /// k % sides: ENDPOINTS (comma-separated) are that session's connect endpoints, the
    /// rest of its settings --config's as usual; it listens nowhere and gossip scouting is
    /// off. Repeatable; per-robot requests only.
    #[arg(
        long = "side",
        value_name = "ENDPOINTS",
        value_parser = parse_side,
        conflicts_with_all = ["batch", "embedded", "connect", "listen"]
    )]
    pub sides: Vec<SideArg>,
    /// Peers and agents.
    #[command(flatten)]
    pub fleet: FleetArgs,
    /// How to reach the server (with --embedded, only --prefix applies).
    #[command(flatten)]
    pub net: ConnectArgs,
}

impl LoadgenArgs {
    /// The run's configuration.
    pub fn config(&self) -> LoadConfig {
        LoadConfig {
            map: self.map.clone(),
            robots: self.robots,
            rate_hz: self.rate,
            seconds: self.seconds,
            model: self.model.into(),
            shape: self.shape.clone(),
            batch: self.batch,
            seed: self.seed,
            deadline: self
                .deadline_ms
                .map(|ms| Duration::from_secs_f64(ms.max(0.0) / 1000.0)),
            trace_hz: if self.svg.is_some() { 10.0 } else { 0.0 },
            epsilon: self.epsilon,
            peers: self.fleet.peers == PeersArg::On,
            agents: self.fleet.agents,
            right_of_way: match self.fleet.right_of_way {
                RightOfWayArg::Service => RightOfWay::Service,
                RightOfWayArg::Own => RightOfWay::Own,
                RightOfWayArg::None => RightOfWay::None,
            },
            share: self.fleet.share.map(Share::from),
            geometry: self.fleet.geometry.into(),
        }
    }

    /// Refuses what clap's own rules cannot: `--baseline circles` on a run that is
    /// already `--geometry circles` (it would run the same load twice); and, for callers
    /// that build the arguments themselves, `--side` with what clap refuses beside it.
    pub fn validate(&self) -> Result<(), clap::Error> {
        if !self.sides.is_empty() {
            let net = &self.net;
            let beside = [
                ("--batch", self.batch),
                ("--embedded", self.embedded),
                ("--connect", !net.connect.is_empty()),
                ("--listen", !net.listen.is_empty()),
            ];
            if let Some((flag, _)) = beside.iter().find(|(_, set)| *set) {
                return Err(clap::Error::raw(
                    clap::error::ErrorKind::ArgumentConflict,
                    format!(
                        "the argument '--side <ENDPOINTS>' cannot be used with '{flag}': \
                         each side is a session of its own sending per-robot requests\n"
                    ),
                ));
            }
        }
        if self.baseline == Some(Baseline::Circles) && self.fleet.geometry == GeometryArg::Circles {
            return Err(clap::Error::raw(
                clap::error::ErrorKind::ArgumentConflict,
                "the argument '--baseline circles' cannot be used with '--geometry circles': \
                 the baseline is the same run on circles",
            ));
        }
        Ok(())
    }

    fn format(&self) -> Format {
        match self.format {
            FormatArg::Postcard => Format::Postcard,
            FormatArg::Json => Format::Json,
        }
    }
}

/// A client connected as `net` says (to [`DEFAULT_ENDPOINT`] when it says nothing), once
/// the server answers `status`.
pub async fn connect(net: &ConnectArgs) -> anyhow::Result<Client> {
    let mut net = net.clone();
    if net.is_unset() {
        net.connect.push(DEFAULT_ENDPOINT.to_string());
    }
    let client = Client::connect(&net).await?;
    ready(client, &net).await
}

/// A client for one side of the run: `net`'s settings with `endpoints` as its connect
/// endpoints, listening nowhere (several such sessions share the process) and with gossip
/// scouting off (it must not find its way to another side's server), once its server
/// answers `status`.
pub async fn connect_side(net: &ConnectArgs, endpoints: &[String]) -> anyhow::Result<Client> {
    let side = ConnectArgs {
        listen: Vec::new(),
        connect: endpoints.to_vec(),
        ..net.clone()
    };
    let mut config = side.to_config()?;
    for (key, value) in [
        ("listen/endpoints", "[]"),
        ("scouting/gossip/enabled", "false"),
    ] {
        config
            .insert_json5(key, value)
            .map_err(|e| anyhow::anyhow!("Zenoh config {key} = {value}: {e}"))?;
    }
    let session = zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("opening the session of side {}: {e}", endpoints.join(",")))?;
    ready(Client::new(session).with_prefix(&side.prefix), &side).await
}

/// `client`, once a server answers its `status` within [`CONNECT_TIMEOUT`].
async fn ready(client: Client, net: &ConnectArgs) -> anyhow::Result<Client> {
    let prefix = &net.prefix;
    match client.wait_ready(CONNECT_TIMEOUT).await {
        Ok(_) => Ok(client),
        Err(ClientError::NoReply { .. }) => anyhow::bail!(
            "no polycbf server answered {}/status within {CONNECT_TIMEOUT:?} (connect: {}); start one with `polycbf-server`, or pass --embedded",
            prefix,
            if net.connect.is_empty() { "from the Zenoh config".to_string() } else { net.connect.join(", ") }
        ),
        Err(e) => Err(e.into()),
    }
}

/// One run in `world` with its progress display.
async fn run_once(
    world: &Arc<World>,
    sides: &Sides,
    target: Target,
    config: &LoadConfig,
    quiet: bool,
) -> anyhow::Result<(loadgen::Report, Vec<Robot>)> {
    let live = loadgen::live();
    let label = match target {
        Target::Service => "service",
        Target::Echo => "echo",
    };
    let bar = progress(live.clone(), config.seconds, label, quiet);
    let result = loadgen::run_in(world.clone(), sides, target, config, live).await;
    bar.finish_and_clear();
    result
}

/// The echo baseline: an echo on its own session listening on a free loopback port, and
/// a client session connected to it, as the service's are.
async fn echo_run(
    args: &LoadgenArgs,
    world: &Arc<World>,
    config: &LoadConfig,
    reply_bytes: usize,
    service_client: &Client,
) -> anyhow::Result<loadgen::Report> {
    let endpoint = crate::loopback::free_endpoint()?;
    let host = zenoh::open(ConnectArgs::listen_on(&endpoint).to_config()?)
        .await
        .map_err(|e| anyhow::anyhow!("opening the echo session: {e}"))?;
    let keys = service_client.keys().clone();
    let echo = Echo::declare(&host, &keys).await?;
    echo.set_reply_bytes(reply_bytes);
    let client = Client::connect(&ConnectArgs {
        prefix: keys.prefix().to_string(),
        ..ConnectArgs::connect_to(&endpoint)
    })
    .await?
    .with_format(service_client.format());
    let probe = echo::key(&keys, "batch/probe");
    let deadline = tokio::time::Instant::now() + CONNECT_TIMEOUT;
    while client
        .raw(&probe, Vec::new(), Duration::from_millis(500))
        .await
        .is_err()
    {
        anyhow::ensure!(
            tokio::time::Instant::now() < deadline,
            "the echo did not answer"
        );
    }
    let sides = Sides::one(client.clone());
    let (report, _) = run_once(world, &sides, Target::Echo, config, args.quiet).await?;
    drop(echo);
    let _ = client.session().close().await;
    let _ = host.close().await;
    Ok(report)
}

/// A baseline against the service: `config` run again once the first run's fleet entries
/// have expired, without traces.
async fn rerun(
    world: &Arc<World>,
    sides: &Sides,
    config: &LoadConfig,
    quiet: bool,
) -> anyhow::Result<loadgen::Report> {
    // The same robot names start over: the first run's entries must have expired, or the
    // service would take the new starts for another sender on their ids.
    let ttl = Duration::from_secs_f64(world.fleet_ttl_s.min(60.0) + 0.2);
    tokio::time::sleep(ttl).await;
    let config = LoadConfig {
        trace_hz: 0.0,
        ..config.clone()
    };
    Ok(run_once(world, sides, Target::Service, &config, quiet)
        .await?
        .0)
}

/// What a load run produced.
#[derive(Debug)]
pub struct Outcome {
    /// The report.
    pub report: LoadReport,
    /// The robots at the end, with their traces.
    pub robots: Vec<Robot>,
    /// The map's obstacles, for plots.
    pub outlines: Vec<(String, Vec<[f64; 2]>)>,
    /// Where the embedded server's filters' time went, with `--phases`.
    pub phases: Option<String>,
}

/// Runs `polycbf loadgen`: connects (or starts the embedded server), drives the fleet,
/// runs the baseline if asked, writes the JSON and SVG if asked.
pub async fn execute(args: &LoadgenArgs) -> anyhow::Result<Outcome> {
    args.validate()?;
    let embedded = if args.embedded {
        let options = EmbeddedOptions {
            workers: args.workers,
            inline_work: args.inline_work,
            time_phases: args.phases,
        };
        Some(Embedded::start(&options, &args.net.prefix).await?)
    } else {
        None
    };
    let net = match &embedded {
        Some(e) => e.connect_args(&args.net.prefix),
        None => args.net.clone(),
    };
    let sides = if args.sides.is_empty() {
        Sides::one(connect(&net).await?.with_format(args.format()))
    } else {
        let mut clients = Vec::with_capacity(args.sides.len());
        for side in &args.sides {
            clients.push(
                connect_side(&net, &side.0)
                    .await?
                    .with_format(args.format()),
            );
        }
        Sides::new(clients).expect("at least one side")
    };
    let client = sides.first();
    let mut config = args.config();
    if args.fleet.tiles > 1 {
        for side in sides.all() {
            config.map = tile(side, &args.map, args.fleet.tiles.into()).await?;
        }
    }
    let world = Arc::new(World::read(client, &config).await?);
    if config.geometry == Geometry::Circles {
        // The world stays the map's own: the contact check holds the true polygons.
        config.map = store_disc_maps(&sides, &config.map).await?;
    }
    let (service, robots) = run_once(&world, &sides, Target::Service, &config, args.quiet).await?;
    let phases = embedded.as_ref().and_then(Embedded::phases);
    let echo = match args.baseline {
        Some(Baseline::Echo) => {
            let mut echo_config = config.clone();
            echo_config.trace_hz = 0.0;
            Some(
                echo_run(
                    args,
                    &world,
                    &echo_config,
                    service.reply_bytes.round() as usize,
                    client,
                )
                .await?,
            )
        }
        _ => None,
    };
    let peers_off = match args.baseline {
        Some(Baseline::PeersOff) => {
            let off = LoadConfig {
                peers: false,
                ..config.clone()
            };
            Some(rerun(&world, &sides, &off, args.quiet).await?)
        }
        _ => None,
    };
    let circles = match args.baseline {
        Some(Baseline::Circles) => {
            let circles = LoadConfig {
                map: store_disc_maps(&sides, &config.map).await?,
                geometry: Geometry::Circles,
                ..config.clone()
            };
            Some(rerun(&world, &sides, &circles, args.quiet).await?)
        }
        _ => None,
    };
    let report = LoadReport::new(service, echo, peers_off, circles);
    for side in sides.all() {
        let _ = side.session().close().await;
    }
    if let Some(e) = embedded {
        e.stop().await?;
    }
    let outcome = Outcome {
        report,
        robots,
        outlines: world.outlines.clone(),
        phases,
    };
    if let Some(path) = &args.json {
        write_json(path, &outcome.report)?;
    }
    if let Some(path) = &args.svg {
        write_svg(path, &outcome, &world.robot)?;
    }
    Ok(outcome)
}

/// Stores the disc-cut copy of `map` on every side's server; its name.
async fn store_disc_maps(sides: &Sides, map: &str) -> anyhow::Result<String> {
    let mut name = String::new();
    for side in sides.all() {
        name = discs::store_disc_map(side, map).await?;
    }
    Ok(name)
}

/// Stores `map` laid out `tiles × tiles` times as `{map}-{tiles}x{tiles}`; its name.
async fn tile(client: &Client, map: &str, tiles: usize) -> anyhow::Result<String> {
    let name = format!("{map}-{tiles}x{tiles}");
    let one = client
        .get_map(map)
        .await
        .with_context(|| format!("reading map {map:?} to tile it"))?;
    client
        .put_map(&name, &polycbf_proto::MapUpdate::from(one).tiled(tiles))
        .await
        .with_context(|| format!("storing the tiled map {name:?}"))?;
    Ok(name)
}

fn write_svg(
    path: &Path,
    outcome: &Outcome,
    shape: &polycbf_core::ConvexPolygon,
) -> anyhow::Result<()> {
    let r = &outcome.report.service;
    let report = &outcome.report;
    let against = match (&report.peers_off, &report.circles) {
        (Some(off), _) => format!(" ({} with peers off)", off.goals_reached),
        (None, Some(circles)) => format!(" ({} on circles)", circles.goals_reached),
        (None, None) => String::new(),
    };
    let blocked = outcome.robots.iter().filter(|r| r.blocked).count();
    let title = format!(
        "{} robots ({}{}) in {} for {:.0} s at {} Hz: {} goals{against}, {blocked} held at the end (edged), min h {}, collision ticks: {} robot, {} obstacle, {} driving into an agent",
        r.robots,
        r.model,
        if r.geometry == "circles" { ", on circles" } else { "" },
        r.map,
        r.seconds,
        r.rate_hz,
        r.goals_reached,
        r.min_h.map_or("-".into(), |h| format!("{h:.3} m")),
        r.robot_collisions,
        r.obstacle_collisions,
        r.agent_moving_towards,
    );
    let tracks: Vec<plot::Track<'_>> = outcome
        .robots
        .iter()
        .map(|robot| plot::Track {
            samples: &robot.trace,
            collided: robot.collisions > 0,
            blocked: robot.blocked,
        })
        .collect();
    plot::fleet(path, &title, &outcome.outlines, shape, &tracks)
}

fn write_json(path: &Path, report: &LoadReport) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let text = serde_json::to_string_pretty(report).expect("reports serialize");
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use clap::{CommandFactory, Parser};

    use super::*;
    use crate::cli::demo::DemoArgs;

    /// `polycbf loadgen` and `polycbf demo` as the binary parses them.
    #[derive(Debug, Parser)]
    enum Cli {
        Loadgen(Box<LoadgenArgs>),
        Demo(DemoArgs),
    }

    /// Whether the run the command line asks for is batched.
    fn batched(words: &[&str]) -> Result<bool, clap::Error> {
        Ok(
            match Cli::try_parse_from(std::iter::once("polycbf").chain(words.iter().copied()))? {
                Cli::Loadgen(args) => args.config().batch,
                Cli::Demo(args) => args.loadgen().config().batch,
            },
        )
    }

    /// Both commands take `--batch` and `--per-robot`, not both at once; `loadgen` defaults
    /// to one query per robot, `demo` to one batch.
    #[test]
    fn batch_and_per_robot_are_one_choice_on_both_commands() {
        assert!(!batched(&["loadgen"]).unwrap());
        assert!(batched(&["loadgen", "--batch"]).unwrap());
        assert!(!batched(&["loadgen", "--per-robot"]).unwrap());
        assert!(batched(&["demo"]).unwrap());
        assert!(batched(&["demo", "--batch"]).unwrap());
        assert!(!batched(&["demo", "--per-robot"]).unwrap());
        for command in ["loadgen", "demo"] {
            let e = batched(&[command, "--batch", "--per-robot"]).unwrap_err();
            assert_eq!(
                e.kind(),
                clap::error::ErrorKind::ArgumentConflict,
                "{command}: {e}"
            );
        }
    }

    /// The run `words` configure, or clap's refusal (including [`LoadgenArgs::validate`]'s).
    fn loadgen(words: &[&str]) -> Result<Box<LoadgenArgs>, clap::Error> {
        let words = ["polycbf", "loadgen"]
            .into_iter()
            .chain(words.iter().copied());
        match Cli::try_parse_from(words)? {
            Cli::Loadgen(args) => args.validate().map(|()| args),
            Cli::Demo(_) => unreachable!("parsed loadgen"),
        }
    }

    /// `--share joint` and `--geometry circles` reach the run's configuration; by default
    /// the share is the map's and the geometry the polygons.
    #[test]
    fn share_joint_and_geometry_circles_reach_the_config() {
        let default = loadgen(&[]).unwrap().config();
        assert_eq!(
            (default.share, default.geometry),
            (None, Geometry::Polygons)
        );
        let joint = loadgen(&["--batch", "--share", "joint"]).unwrap().config();
        assert_eq!(joint.share, Some(Share::Joint));
        for (word, share) in [("half", Share::Half), ("priority", Share::Priority)] {
            let config = loadgen(&["--share", word]).unwrap().config();
            assert_eq!(config.share, Some(share), "{word}");
        }
        let circles = loadgen(&["--geometry", "circles"]).unwrap().config();
        assert_eq!(circles.geometry, Geometry::Circles);
        let polygons = loadgen(&["--geometry", "polygons"]).unwrap().config();
        assert_eq!(polygons.geometry, Geometry::Polygons);
        let e = loadgen(&["--geometry", "spheres"]).unwrap_err();
        assert_eq!(e.kind(), clap::error::ErrorKind::InvalidValue, "{e}");
    }

    /// `--baseline circles` is taken on the polygons, and refused as clap refuses two
    /// conflicting arguments when the run itself is on circles.
    #[test]
    fn baseline_circles_is_refused_on_a_circles_run() {
        let args = loadgen(&["--baseline", "circles"]).unwrap();
        assert_eq!(args.baseline, Some(Baseline::Circles));
        assert_eq!(args.config().geometry, Geometry::Polygons);
        let explicit = loadgen(&["--geometry", "polygons", "--baseline", "circles"]).unwrap();
        assert_eq!(explicit.baseline, Some(Baseline::Circles));
        for words in [
            ["--geometry", "circles", "--baseline", "circles"],
            ["--baseline", "circles", "--geometry", "circles"],
        ] {
            let e = loadgen(&words).unwrap_err();
            assert_eq!(e.kind(), clap::error::ErrorKind::ArgumentConflict, "{e}");
            let message = e.to_string();
            assert!(
                message.contains("'--baseline circles'")
                    && message.contains("'--geometry circles'"),
                "{message}"
            );
        }
        // A caller of the library meets the same refusal before anything starts.
        let mut args = loadgen(&["--embedded", "--baseline", "circles"]).unwrap();
        args.fleet.geometry = GeometryArg::Circles;
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let e = runtime.block_on(execute(&args)).unwrap_err();
        assert!(e.to_string().contains("'--geometry circles'"), "{e}");
        // The other baselines are no conflict.
        for baseline in ["echo", "peers-off"] {
            let args = loadgen(&["--geometry", "circles", "--baseline", baseline]).unwrap();
            assert_eq!(args.config().geometry, Geometry::Circles, "{baseline}");
        }
    }

    /// A circles run, as the main run or as the baseline, drives on the map's disc-cut
    /// copy and is checked in the map itself; the exact run keeps the map.
    #[cfg(feature = "embedded")]
    #[test]
    fn circles_runs_are_sent_to_the_disc_cut_map() {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .unwrap();
        let short = ["--embedded", "--quiet", "--batch", "--robots", "2"];
        let run = |more: &[&str]| {
            let words: Vec<&str> = short.iter().chain(more).copied().collect();
            let args = loadgen(&[&words[..], &["--seconds", "0.3"]].concat()).unwrap();
            runtime.block_on(execute(&args)).unwrap().report
        };
        let baseline = run(&["--baseline", "circles"]);
        assert_eq!(
            (&*baseline.service.map, &*baseline.service.service_map),
            ("warehouse", "warehouse")
        );
        let circles = baseline.circles.unwrap();
        assert_eq!(
            (&*circles.map, &*circles.service_map, circles.geometry),
            ("warehouse", "warehouse-discs", "circles")
        );
        let main = run(&["--geometry", "circles"]).service;
        assert_eq!(
            (&*main.map, &*main.service_map),
            ("warehouse", "warehouse-discs")
        );
    }

    /// `--side` is repeatable, each a comma-separated list of endpoints; without it the
    /// run has no sides.
    #[test]
    fn sides_are_lists_of_endpoints() {
        assert!(loadgen(&[]).unwrap().sides.is_empty());
        let args = loadgen(&[
            "--side",
            "tcp/127.0.0.1:7451,tcp/127.0.0.1:7447",
            "--side",
            "tcp/127.0.0.1:7452",
        ])
        .unwrap();
        let sides: Vec<&[String]> = args.sides.iter().map(|s| &s.0[..]).collect();
        assert_eq!(
            sides,
            [
                &["tcp/127.0.0.1:7451", "tcp/127.0.0.1:7447"][..],
                &["tcp/127.0.0.1:7452"][..]
            ]
        );
        for bad in ["", "tcp/127.0.0.1:7451,", ",tcp/127.0.0.1:7451"] {
            let e = loadgen(&["--side", bad]).unwrap_err();
            assert_eq!(
                e.kind(),
                clap::error::ErrorKind::ValueValidation,
                "{bad:?}: {e}"
            );
            assert!(e.to_string().contains("empty endpoint"), "{e}");
        }
    }

    /// A side is a session sending per-robot requests: `--side` with `--batch`,
    /// `--embedded`, `--connect` or `--listen` is refused when the arguments are parsed,
    /// and by [`LoadgenArgs::validate`] for a caller that builds them.
    #[test]
    fn sides_are_refused_beside_batch_embedded_connect_and_listen() {
        let side = ["--side", "tcp/127.0.0.1:7451"];
        for (other, flag) in [
            (&["--batch"][..], "--batch"),
            (&["--embedded"][..], "--embedded"),
            (&["--connect", "tcp/127.0.0.1:7447"][..], "--connect"),
            (&["--listen", "tcp/127.0.0.1:0"][..], "--listen"),
        ] {
            for words in [[&side[..], other].concat(), [other, &side[..]].concat()] {
                let e = loadgen(&words).unwrap_err();
                assert_eq!(e.kind(), clap::error::ErrorKind::ArgumentConflict, "{e}");
                let message = e.to_string();
                assert!(
                    message.contains("--side") && message.contains(flag),
                    "{message}"
                );
            }
            let mut args = loadgen(other).unwrap();
            args.sides.push(SideArg(vec!["tcp/127.0.0.1:7451".into()]));
            let e = args.validate().unwrap_err();
            assert_eq!(e.kind(), clap::error::ErrorKind::ArgumentConflict, "{e}");
            assert!(e.to_string().contains(flag), "{e}");
        }
        // Per robot, said or not, is no conflict.
        assert!(loadgen(&[&side[..], &["--per-robot"]].concat()).is_ok());
    }

    /// Each command's help says which of the two is its default.
    #[test]
    fn the_help_names_each_commands_default() {
        let mut cli = Cli::command();
        let help = |cli: &mut clap::Command, sub: &str| {
            cli.find_subcommand_mut(sub)
                .unwrap()
                .render_help()
                .to_string()
        };
        let line = |help: &str, flag: &str| {
            help.lines()
                .find(|l| l.trim_start().starts_with(flag))
                .unwrap_or_else(|| panic!("no {flag} in {help}"))
                .to_string()
        };
        let loadgen = help(&mut cli, "loadgen");
        assert!(
            line(&loadgen, "--per-robot").contains("(the default)"),
            "{loadgen}"
        );
        assert!(!line(&loadgen, "--batch").contains("default"), "{loadgen}");
        let demo = help(&mut cli, "demo");
        assert!(line(&demo, "--batch").contains("(the default)"), "{demo}");
        assert!(!line(&demo, "--per-robot").contains("default"), "{demo}");
    }
}
