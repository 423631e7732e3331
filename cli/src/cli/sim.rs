//! `polycbf sim`: run a scenario, print its summary, write the trace, summary and plots.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use polycbf_core::controller::FilterStatus;
use polycbf_core::sim::{simulate, SimConfig, SimResult, Summary};
use polycbf_core::space::{self, SpaceRun, SpaceScenario};
use serde::Serialize;

use crate::plot::{plot_run, SpaceFigure, SpaceTrack};
use crate::scenario::Scenario;
use crate::space_scenario::{is_space, SpaceScenarioFile};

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

/// `polycbf sim FILE --out DIR`: a scenario in the plane, or in space (`"dimension": 3`).
pub fn run(path: &Path, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    if is_space(&text) {
        return run_space(path, out);
    }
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

/// A scenario in space loaded and run.
#[derive(Debug)]
pub struct SpaceSimRun {
    /// The file's contents.
    pub file: SpaceScenarioFile,
    /// The simulation it described.
    pub scenario: SpaceScenario,
    /// The result.
    pub result: SpaceRun,
}

/// Loads and simulates a scenario in space.
pub fn run_space_file(path: &Path) -> anyhow::Result<SpaceSimRun> {
    let file = SpaceScenarioFile::load(path)?;
    let scenario = file
        .to_scenario()
        .with_context(|| format!("scenario {}", path.display()))?;
    let result = space::simulate(&scenario).context("simulation")?;
    Ok(SpaceSimRun {
        file,
        scenario,
        result,
    })
}

/// `summary.json` of a run in space.
#[derive(Debug, Serialize)]
pub struct SpaceSummary<'a> {
    /// Scenario name.
    pub scenario: &'a str,
    /// Per robot, by id: whether it reached its goal, when, and its least h.
    pub robots: Vec<SpaceRobotSummary<'a>>,
    /// The least h over every robot and tick, metres.
    pub min_h: f64,
    /// Ticks run.
    pub ticks: usize,
    /// Median control step (barriers and QP) over every robot and tick, microseconds.
    pub control_p50_us: f64,
}

/// One robot's line of [`SpaceSummary`].
#[derive(Debug, Serialize)]
pub struct SpaceRobotSummary<'a> {
    /// Its id in the file.
    pub id: &'a str,
    /// Whether it reached its goal.
    pub reached_goal: bool,
    /// When, seconds.
    pub time_to_goal: Option<f64>,
    /// Its least h, metres.
    pub min_h: f64,
}

impl SpaceSimRun {
    /// The summary of the run.
    pub fn summary(&self) -> SpaceSummary<'_> {
        let dt = self.scenario.dt;
        let robots = (self.file.robots.iter().enumerate())
            .map(|(k, r)| SpaceRobotSummary {
                id: &r.id,
                reached_goal: self.result.reached[k],
                time_to_goal: self.result.steps_to_goal[k].map(|s| (s + 1) as f64 * dt),
                min_h: (self.result.traces[k].iter())
                    .map(|s| s.least_h)
                    .fold(f64::INFINITY, f64::min),
            })
            .collect();
        SpaceSummary {
            scenario: &self.file.name,
            robots,
            min_h: self.result.least_h,
            ticks: self.result.steps,
            control_p50_us: self.result.control_p50_us,
        }
    }

    /// The trace as CSV, one row per robot and tick: `t, robot, x_1.., u_1.., least_h,
    /// status, control_us` (padded to the widest model's state and input).
    pub fn trace_csv(&self) -> String {
        let robots = &self.scenario.robots;
        let n = robots
            .iter()
            .map(|r| r.model.state_dim())
            .max()
            .unwrap_or(0);
        let m = robots
            .iter()
            .map(|r| r.model.input_dim())
            .max()
            .unwrap_or(0);
        let mut out = String::from("t,robot");
        for k in 0..n {
            let _ = write!(out, ",x{}", k + 1);
        }
        for k in 0..m {
            let _ = write!(out, ",u{}", k + 1);
        }
        out.push_str(",least_h,status,control_us\n");
        for (r, trace) in self.file.robots.iter().zip(&self.result.traces) {
            for sample in trace {
                let _ = write!(out, "{},{}", sample.t, r.id);
                for k in 0..n {
                    let _ = write!(
                        out,
                        ",{}",
                        sample.x.get(k).map_or(String::new(), f64::to_string)
                    );
                }
                for k in 0..m {
                    let _ = write!(
                        out,
                        ",{}",
                        sample.u.get(k).map_or(String::new(), f64::to_string)
                    );
                }
                let _ = writeln!(
                    out,
                    ",{},{},{:.2}",
                    sample.least_h,
                    sample.status.name(),
                    sample.control_us
                );
            }
        }
        out
    }

    /// The figure of the run.
    pub fn figure(&self) -> SpaceFigure<'_> {
        let tracks = (self.scenario.robots.iter().enumerate())
            .map(|(k, r)| {
                let trace = &self.result.traces[k];
                SpaceTrack {
                    name: self.file.robots[k].id.clone(),
                    shape: &r.shape,
                    poses: trace.iter().map(|s| (s.t, r.model.pose(&s.x))).collect(),
                    least_h: (trace.iter())
                        .filter(|s| s.least_h.is_finite())
                        .map(|s| (s.t, s.least_h))
                        .collect(),
                    goal: [r.goal[0], r.goal[1], r.goal[2]],
                }
            })
            .collect();
        SpaceFigure {
            title: format!(
                "{}: {} in space",
                self.file.name,
                plural(self.file.robots.len())
            ),
            obstacles: &self.scenario.obstacles,
            tracks,
        }
    }
}

fn plural(robots: usize) -> String {
    if robots == 1 {
        "one robot".to_string()
    } else {
        format!("{robots} robots")
    }
}

/// Human-readable summary lines of a run in space.
pub fn space_summary_text(s: &SpaceSummary<'_>) -> String {
    let mut out = format!("{}\n", s.scenario);
    for r in &s.robots {
        let when = r
            .time_to_goal
            .map_or("never".to_string(), |t| format!("{t:.2} s"));
        let _ = writeln!(
            out,
            "  {:<12} reached goal {} ({when}), min h {:.6} m",
            r.id, r.reached_goal, r.min_h
        );
    }
    let _ = writeln!(
        out,
        "  min h {:.6} m over {} ticks, control step p50 {:.1} µs",
        s.min_h, s.ticks, s.control_p50_us
    );
    out
}

/// `polycbf sim FILE --out DIR` for a scenario in space: `trace.csv`, `summary.json`,
/// `space.svg` and `space.png`.
fn run_space(path: &Path, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let run = run_space_file(path)?;
    let summary = run.summary();
    let mut stdout = Stdout::default();
    stdout.say(&space_summary_text(&summary))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut files = vec![out.join("trace.csv"), out.join("summary.json")];
    std::fs::write(&files[0], run.trace_csv())?;
    std::fs::write(&files[1], serde_json::to_string_pretty(&summary)? + "\n")?;
    files.extend(run.figure().write(out)?);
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
