//! `polycbf sim`: run a scenario, print its summary, write the trace, summary and plots.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use polycbf_core::controller::FilterStatus;
use polycbf_core::sim::{simulate, SimConfig, SimResult, Summary};
use serde::Serialize;

use crate::plot::plot_run;
use crate::scenario::Scenario;

/// `summary.json`: the scenario's name, then the core's [`Summary`] of the run, field by
/// field.
#[derive(Debug, Serialize)]
pub struct SummaryFile<'a> {
    /// Scenario name.
    pub scenario: &'a str,
    /// What the run achieved.
    #[serde(flatten)]
    pub summary: &'a Summary,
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
pub fn summary_text(scenario: &str, s: &Summary) -> String {
    let opt = |v: Option<f64>| v.map_or("never".to_string(), |t| format!("{t:.2} s"));
    format!(
        "{}\n  reached goal     {} ({})\n  min h            {:.6} m\n  first safe time  {}\n  collisions       {} ticks\n  path length      {:.3} m\n  loop time        mean {:.1} µs, p50 {:.1} µs, p99 {:.1} µs\n  relaxed/infeas.  {}/{} of {} ticks\n",
        scenario,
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
    let summary = SummaryFile {
        scenario: &run.scenario.name,
        summary: &run.result.summary,
    };
    // A reader that stops early (`| head`) closes the pipe: the files are still written.
    let mut stdout = Stdout::default();
    stdout.say(&summary_text(summary.scenario, summary.summary))?;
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

#[cfg(test)]
mod tests {
    use polycbf_core::sim::LoopTime;

    use super::*;

    /// `summary.json`'s field names, order and number formats, which readers of the file
    /// depend on.
    #[test]
    fn the_summary_file_keeps_its_fields() {
        let summary = Summary {
            reached_goal: true,
            time_to_goal: Some(4.25),
            min_h: -0.5,
            first_safe_time: None,
            collisions: 3,
            path_length: 7.0,
            loop_time_us: LoopTime {
                mean: 12.5,
                p50: 10.0,
                p99: 40.75,
            },
            relaxed: 2,
            infeasible: 1,
            ticks: 500,
        };
        let file = SummaryFile {
            scenario: "case1",
            summary: &summary,
        };
        let expected = r#"{
  "scenario": "case1",
  "reached_goal": true,
  "time_to_goal": 4.25,
  "min_h": -0.5,
  "first_safe_time": null,
  "collisions": 3,
  "path_length": 7.0,
  "loop_time_us": {
    "mean": 12.5,
    "p50": 10.0,
    "p99": 40.75
  },
  "relaxed": 2,
  "infeasible": 1,
  "ticks": 500
}"#;
        assert_eq!(serde_json::to_string_pretty(&file).unwrap(), expected);
    }
}
