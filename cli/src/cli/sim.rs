//! `polycbf sim`: run a scenario, print its summary, write the trace, summary and plots.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use polycbf_core::controller::FilterStatus;
use polycbf_core::sim::{simulate, SimConfig, SimResult, Summary};
use serde::Serialize;

use crate::plot::plot_run;
use crate::scenario::Scenario;

/// The summary as written to `summary.json`.
#[derive(Debug, Serialize)]
pub struct SummaryJson {
    /// Scenario name.
    pub scenario: String,
    /// Reached the goal.
    pub reached_goal: bool,
    /// When.
    pub time_to_goal: Option<f64>,
    /// Least h over obstacles and time.
    pub min_h: f64,
    /// First time all h >= 0.
    pub first_safe_time: Option<f64>,
    /// Ticks with sd < 0 after the first safe time.
    pub collisions: usize,
    /// Path length, metres.
    pub path_length: f64,
    /// Controller time per tick, microseconds.
    pub loop_time_us: LoopTimeJson,
    /// Ticks ending relaxed.
    pub relaxed: usize,
    /// Ticks ending infeasible.
    pub infeasible: usize,
    /// Ticks simulated.
    pub ticks: usize,
}

/// Loop time statistics.
#[derive(Debug, Serialize)]
pub struct LoopTimeJson {
    /// Mean.
    pub mean: f64,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
}

impl SummaryJson {
    /// From the core's summary.
    pub fn new(scenario: &str, s: &Summary) -> Self {
        Self {
            scenario: scenario.to_string(),
            reached_goal: s.reached_goal,
            time_to_goal: s.time_to_goal,
            min_h: s.min_h,
            first_safe_time: s.first_safe_time,
            collisions: s.collisions,
            path_length: s.path_length,
            loop_time_us: LoopTimeJson {
                mean: s.loop_time_us.mean,
                p50: s.loop_time_us.p50,
                p99: s.loop_time_us.p99,
            },
            relaxed: s.relaxed,
            infeasible: s.infeasible,
            ticks: s.ticks,
        }
    }
}

/// A scenario loaded and run.
#[derive(Debug)]
pub struct Run {
    /// The file's contents.
    pub scenario: Scenario,
    /// The simulation it described.
    pub config: SimConfig,
    /// The result.
    pub result: SimResult,
}

/// Loads and simulates `path`.
pub fn run_file(path: &Path) -> anyhow::Result<Run> {
    let scenario = Scenario::load(path)?;
    let config = scenario
        .to_config()
        .with_context(|| format!("scenario {}", path.display()))?;
    let result = simulate(&config).context("simulation")?;
    Ok(Run {
        scenario,
        config,
        result,
    })
}

/// The trace as CSV: `t, x_1.., u_1.., u_nom_1.., h_<id>.., status, compute_us`.
pub fn trace_csv(run: &Run) -> String {
    let n = run.config.model.state_dim();
    let m = run.config.model.input_dim();
    let mut out = String::from("t");
    for k in 0..n {
        let _ = write!(out, ",x{}", k + 1);
    }
    for k in 0..m {
        let _ = write!(out, ",u{}", k + 1);
    }
    for k in 0..m {
        let _ = write!(out, ",u_nom{}", k + 1);
    }
    for o in &run.scenario.obstacles {
        let _ = write!(out, ",h_{}", o.id);
    }
    out.push_str(",status,violation,compute_us\n");
    for r in &run.result.trace {
        let _ = write!(out, "{}", r.t);
        for v in r.x.iter().chain(&r.u).chain(&r.u_nom).chain(&r.h) {
            let _ = write!(out, ",{v}");
        }
        let violation = match r.status {
            FilterStatus::Relaxed { violation } => violation,
            _ => 0.0,
        };
        let _ = writeln!(out, ",{},{violation},{:.2}", r.status.name(), r.compute_us);
    }
    out
}

/// Human-readable summary lines.
pub fn summary_text(s: &SummaryJson) -> String {
    let opt = |v: Option<f64>| v.map_or("never".to_string(), |t| format!("{t:.2} s"));
    format!(
        "{}\n  reached goal     {} ({})\n  min h            {:.6} m\n  first safe time  {}\n  collisions       {} ticks\n  path length      {:.3} m\n  loop time        mean {:.1} µs, p50 {:.1} µs, p99 {:.1} µs\n  relaxed/infeas.  {}/{} of {} ticks\n",
        s.scenario,
        s.reached_goal,
        opt(s.time_to_goal),
        s.min_h,
        opt(s.first_safe_time),
        s.collisions,
        s.path_length,
        s.loop_time_us.mean,
        s.loop_time_us.p50,
        s.loop_time_us.p99,
        s.relaxed,
        s.infeasible,
        s.ticks
    )
}

/// `polycbf sim FILE --out DIR`.
pub fn run(path: &Path, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let run = run_file(path)?;
    let summary = SummaryJson::new(&run.scenario.name, &run.result.summary);
    // A reader that stops early (`| head`) closes the pipe: the files are still written.
    let mut stdout = Stdout::default();
    stdout.say(&summary_text(&summary))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut files = vec![out.join("trace.csv"), out.join("summary.json")];
    std::fs::write(&files[0], trace_csv(&run))?;
    std::fs::write(&files[1], serde_json::to_string_pretty(&summary)? + "\n")?;
    let names: Vec<String> = run
        .scenario
        .obstacles
        .iter()
        .map(|o| o.id.clone())
        .collect();
    files.extend(plot_run(
        &run.config,
        &names,
        &run.scenario.name,
        &run.result,
        out,
    )?);
    for f in &files {
        stdout.say(&format!("  wrote {}\n", f.display()))?;
    }
    Ok(files)
}

/// Standard output that falls silent once its reader has gone (a broken pipe), instead
/// of failing the run; other write errors are errors.
#[derive(Debug, Default)]
struct Stdout {
    closed: bool,
}

impl Stdout {
    fn say(&mut self, text: &str) -> anyhow::Result<()> {
        use std::io::Write;
        if self.closed {
            return Ok(());
        }
        let mut out = std::io::stdout().lock();
        match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                self.closed = true;
                Ok(())
            }
            other => Ok(other.context("writing to stdout")?),
        }
    }
}
