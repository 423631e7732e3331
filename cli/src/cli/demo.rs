//! `polycbf demo`: the load generator against an embedded server with the warehouse map.

use std::path::PathBuf;

use clap::Args;
use polycbf_proto::ConnectArgs;

use super::loadgen::{Baseline, FleetArgs, FormatArg, LoadgenArgs, ModelArg};
use crate::loadgen;

/// Options of `polycbf demo`: a fleet against an embedded server with the warehouse map.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Robots.
    #[arg(long, default_value_t = 300)]
    pub robots: usize,
    /// The warehouse laid out N × N times side by side: 300 robots in one warehouse
    /// fill its aisles and jam.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..=8))]
    pub tiles: u16,
    /// Duration, s.
    #[arg(long, default_value_t = 15.0)]
    pub seconds: f64,
    /// Control loop rate, Hz.
    #[arg(long, default_value_t = 50.0)]
    pub rate: f64,
    /// One batch request per tick for all robots (the default).
    #[arg(long, conflicts_with = "per_robot")]
    pub batch: bool,
    /// One query per robot and tick.
    #[arg(long)]
    pub per_robot: bool,
    /// Where to write trajectories.svg and report.json.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
}

impl DemoArgs {
    /// The load run the demo is: embedded, batched unless `--per-robot`, then the same
    /// run with peers off for the goals a fleet reaches when its robots drive through
    /// each other; the report as JSON and the trajectories as SVG in `out`.
    pub fn loadgen(&self) -> LoadgenArgs {
        LoadgenArgs {
            map: loadgen::DEFAULT_MAP.to_string(),
            robots: self.robots,
            rate: self.rate,
            seconds: self.seconds,
            model: ModelArg::KinematicUnicycle,
            shape: None,
            batch: !self.per_robot,
            per_robot: self.per_robot,
            seed: 1,
            deadline_ms: None,
            epsilon: None,
            format: FormatArg::Postcard,
            baseline: Some(Baseline::PeersOff),
            json: Some(self.out.join("report.json")),
            svg: Some(self.out.join("trajectories.svg")),
            embedded: true,
            workers: None,
            inline_work: None,
            phases: false,
            quiet: false,
            sides: Vec::new(),
            fleet: FleetArgs {
                tiles: self.tiles,
                ..FleetArgs::default()
            },
            net: ConnectArgs::default(),
        }
    }
}
