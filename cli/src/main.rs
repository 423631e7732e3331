/// The embedded server allocates per request on every worker: mimalloc keeps it cheap.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::fs::File;
use std::io::{self, BufReader};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{CommandFactory, Parser, Subcommand, ValueEnum};
use polycbf_cli::cli;
use polycbf_cli::cli::demo::DemoArgs;
use polycbf_cli::cli::loadgen::{LoadgenArgs, Outcome};
use polycbf_cli::cli::router::RouterArgs;
use polycbf_core::SdMethod;

/// Safe navigation for polygonal robots: exact signed-distance control barrier functions.
#[derive(Debug, Parser)]
#[command(name = "polycbf", version)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Signed distance and pose gradient, one JSON case per line.
    ///
    /// Input: {"robot": [[x,y],...], "pose": [x,y,theta], "obstacle": [[x,y],...]}
    /// (robot in its body frame, obstacle in the world). Output: one JSON line per case,
    /// or {"line": N, "error": "..."}; the exit status is 1 if any line failed.
    Sdf {
        /// Read cases from this file instead of stdin.
        #[arg(long)]
        input: Option<PathBuf>,
        /// How the signed distance is computed.
        #[arg(long, value_enum, default_value_t = Method::Exact)]
        method: Method,
    },
    /// Run a scenario file: print the summary, write trace.csv, summary.json and SVG plots.
    Sim {
        /// The scenario (JSON), e.g. scenarios/paper/case1.json.
        file: PathBuf,
        /// Where to write the outputs.
        #[arg(long, default_value = "out")]
        out: PathBuf,
    },
    /// Simulate a fleet of robots against a safety server and report what it measured.
    ///
    /// Every robot runs its own closed loop at --rate: go-to-goal u_nom, the server's
    /// filtered u, its dynamics integrated here. A reply that misses the tick deadline
    /// makes the robot brake (a deadline miss). Every pose is checked against the map by
    /// an independent collision check. Exit status 1 if it found a collision.
    Loadgen(Box<LoadgenArgs>),
    /// The one-command demo: an embedded server with the warehouse map (laid out 2 × 2),
    /// a few hundred robots for 15 s, the report, and an SVG of every trajectory.
    Demo(DemoArgs),
    /// A Zenoh router for servers and robots to meet at, until Ctrl-C or SIGTERM.
    ///
    /// Robots and servers connect as clients (config/robot-client.json5,
    /// config/replica-a.json5, replica-b.json5); behind config/router-mtls-acl.json5 the
    /// router enforces access control. Listens on tcp/127.0.0.1:7447 unless --listen or --config says otherwise,
    /// and prints its Zenoh id and endpoints to stderr. --prefix is not used: a router
    /// routes every key.
    Router(RouterArgs),
    /// The status of every live server on the prefix, replicas and shards: its Zenoh id,
    /// the maps it serves and holds (with their versions), the other servers it sees, and
    /// what it exchanged with them. Exit status 1 if no server answered.
    Status(cli::status::StatusArgs),
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Method {
    /// Closed-form projection on the configuration obstacle.
    Exact,
    /// The paper's QP (10) / LP (12), solved with Clarabel.
    Clarabel,
}

impl From<Method> for SdMethod {
    fn from(m: Method) -> Self {
        match m {
            Method::Exact => SdMethod::Exact,
            Method::Clarabel => SdMethod::Clarabel,
        }
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Command::Loadgen(loadgen) = &args.command {
        if let Err(e) = loadgen.validate() {
            let mut command = Args::command();
            command.build();
            let sub = command.find_subcommand_mut("loadgen");
            e.format(sub.expect("loadgen is a subcommand")).exit();
        }
    }
    match run(args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("polycbf: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        Command::Sdf { input, method } => {
            let stdout = io::stdout().lock();
            let failed = match input {
                Some(path) => {
                    let file =
                        File::open(&path).with_context(|| format!("opening {}", path.display()))?;
                    cli::sdf::run(BufReader::new(file), stdout, method.into())?
                }
                None => cli::sdf::run(io::stdin().lock(), stdout, method.into())?,
            };
            Ok(if failed == 0 {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Command::Sim { file, out } => {
            cli::sim::run(&file, &out)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Loadgen(args) => {
            let outcome = runtime()?.block_on(cli::loadgen::execute(&args))?;
            print!("{}", outcome.report.table());
            if let Some(phases) = &outcome.phases {
                print!("where the service's filters spent their time, mean µs:\n{phases}");
            }
            Ok(verdict(&outcome))
        }
        Command::Demo(demo) => {
            let args = demo.loadgen();
            let DemoArgs {
                robots,
                tiles,
                seconds,
                rate,
                ref out,
                ..
            } = demo;
            println!(
                "polycbf demo: an embedded safety server with the warehouse map laid out \
                 {tiles} × {tiles}; {robots} robots drive to random goals for {seconds} s, \
                 and {rate} times a second each gets from the server a control that keeps \
                 it off the shelves and the other robots."
            );
            let outcome = runtime()?.block_on(cli::loadgen::execute(&args))?;
            print!("{}", outcome.report.table());
            println!(
                "wrote {} and {}",
                out.join("trajectories.svg").display(),
                out.join("report.json").display()
            );
            Ok(verdict(&outcome))
        }
        Command::Status(status) => runtime()?.block_on(cli::status::run(&status)),
        Command::Router(router) => {
            runtime()?.block_on(cli::router::run(
                &router.net,
                cli::router::shutdown_signal(),
            ))?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")
}

/// Failure when the independent check found a collision or nothing was answered.
fn verdict(outcome: &Outcome) -> ExitCode {
    let r = &outcome.report.service;
    if r.collided() {
        let others = if r.peers {
            format!(
                ", {} with other robots, {} driving into agents ({} more in contact with an agent while at rest or moving away)",
                r.robot_collisions,
                r.agent_moving_towards,
                r.agent_caused + r.agent_moving_away,
            )
        } else {
            String::new()
        };
        eprintln!(
            "polycbf: the independent check found robot ticks in collision: {} with obstacles{others}",
            r.obstacle_collisions,
        );
        ExitCode::FAILURE
    } else if r.queries.ok == 0 {
        eprintln!("polycbf: no query was answered");
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
