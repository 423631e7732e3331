use std::fs::File;
use std::io::{self, BufReader};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand, ValueEnum};
use polycbf_client::cli;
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
    match run(Args::parse()) {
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
    }
}
