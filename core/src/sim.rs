//! Closed-loop simulation: the controller at a fixed rate with zero-order hold, the
//! dynamics integrated by RK4 with sub-steps.
//!
//! Integration error: RK4 has local error O(h^5); with the default 10 sub-steps per 10 ms
//! tick (h = 1 ms) and the unicycle's speeds of a few m/s, the position error per tick is
//! below 1e-12 m (a test compares against 1000 sub-steps).

use crate::cbf::{BarrierError, CbfParams};
use crate::controller::{clf_cbf_qp, safety_filter, ClfParams, FilterStatus};
use crate::distance::{signed_distance, SdOptions};
use crate::model::Model;
use crate::nominal::{go_to_goal, GoToGoal};
use crate::polygon::ConvexPolygon;

/// Which controller closes the loop.
#[derive(Debug, Clone, PartialEq)]
pub enum Control {
    /// The paper's CLF-CBF-QP (18).
    ClfCbf(ClfParams),
    /// The safety filter applied to a go-to-goal nominal input.
    Filter(GoToGoal),
}

/// Everything a run needs.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Robot model.
    pub model: Model,
    /// Robot shape: convex parts in the body frame.
    pub robot: Vec<ConvexPolygon>,
    /// Obstacles: convex parts in the world.
    pub obstacles: Vec<ConvexPolygon>,
    /// Initial state.
    pub x0: Vec<f64>,
    /// Goal position.
    pub goal: [f64; 2],
    /// The goal counts as reached within this distance, metres.
    pub goal_tolerance: f64,
    /// Barrier parameters.
    pub cbf: CbfParams,
    /// The controller.
    pub control: Control,
    /// Control period, seconds (0.01: the paper's 100 Hz).
    pub dt: f64,
    /// Length of the run, seconds.
    pub t_max: f64,
    /// RK4 sub-steps per control period.
    pub substeps: usize,
    /// End the run when the goal is reached.
    pub stop_at_goal: bool,
}

/// One control tick.
#[derive(Debug, Clone, PartialEq)]
pub struct TraceRow {
    /// Time at the start of the tick, seconds.
    pub t: f64,
    /// State at the start of the tick.
    pub x: Vec<f64>,
    /// Input applied over the tick.
    pub u: Vec<f64>,
    /// Nominal input (zero for the CLF-CBF-QP, whose cost pulls `u` to zero).
    pub u_nom: Vec<f64>,
    /// `h_i = min over robot parts of sd − d_safe`, per obstacle, computed independently
    /// of the controller.
    pub h: Vec<f64>,
    /// How the QP ended.
    pub status: FilterStatus,
    /// Controller time for the tick, microseconds.
    pub compute_us: f64,
}

/// Mean and percentiles of the controller's time per tick, microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct LoopTime {
    /// Mean.
    pub mean: f64,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// What a run achieved.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Summary {
    /// Whether the robot came within `goal_tolerance` of the goal.
    pub reached_goal: bool,
    /// When it did.
    pub time_to_goal: Option<f64>,
    /// Least `h` over obstacles and time.
    pub min_h: f64,
    /// First time every `h_i >= 0` (0 if the run starts safe; `None` if never).
    pub first_safe_time: Option<f64>,
    /// Ticks with any `sd < 0` after `first_safe_time` (every such tick if never safe).
    pub collisions: usize,
    /// Distance travelled by the body origin, metres.
    pub path_length: f64,
    /// Controller time per tick.
    pub loop_time_us: LoopTime,
    /// Ticks that ended `relaxed`.
    pub relaxed: usize,
    /// Ticks that ended `infeasible`.
    pub infeasible: usize,
    /// Ticks simulated.
    pub ticks: usize,
}

/// A finished run.
#[derive(Debug, Clone, PartialEq)]
pub struct SimResult {
    /// One row per tick.
    pub trace: Vec<TraceRow>,
    /// The summary.
    pub summary: Summary,
}

/// One RK4 step of length `h` with `u` held, on `x` itself, with its stages on the stack.
fn rk4_in_place(model: Model, x: &mut [f64], u: &[f64], h: f64) {
    let n = x.len();
    debug_assert!(n <= Model::MAX_STATE_DIM && n == model.state_dim());
    let mut k = [[0.0; Model::MAX_STATE_DIM]; 4];
    let mut at = [0.0; Model::MAX_STATE_DIM];
    // Stage i is evaluated at x + c_i h k_{i-1}, with c = (0, 1/2, 1/2, 1).
    for (i, c) in [0.0, 0.5, 0.5, 1.0].into_iter().enumerate() {
        for j in 0..n {
            at[j] = x[j] + if i == 0 { 0.0 } else { c * h * k[i - 1][j] };
        }
        model.dynamics_into(&at[..n], u, &mut k[i][..n]);
    }
    for j in 0..n {
        x[j] += h / 6.0 * (k[0][j] + 2.0 * k[1][j] + 2.0 * k[2][j] + k[3][j]);
    }
}

/// Advances `x` by one control period `dt` in `substeps` RK4 steps.
pub fn step(model: Model, x: &[f64], u: &[f64], dt: f64, substeps: usize) -> Vec<f64> {
    let n = substeps.max(1);
    let mut x = x.to_vec();
    for _ in 0..n {
        rk4_in_place(model, &mut x, u, dt / n as f64);
    }
    x
}

/// Least signed distance between any robot part at `x` and `obstacle`, exact method.
pub fn least_sd(model: Model, robot: &[ConvexPolygon], obstacle: &ConvexPolygon, x: &[f64]) -> f64 {
    robot
        .iter()
        .map(|part| {
            signed_distance(part, model.pose(x), obstacle, &SdOptions::default())
                .map_or(f64::NAN, |s| s.sd)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Runs the closed loop.
pub fn simulate(config: &SimConfig) -> Result<SimResult, BarrierError> {
    let model = config.model;
    model.check_state(&config.x0)?;
    config.cbf.validate(model)?;
    let (u_min, u_max) = config.cbf.bounds(model);
    let ticks = (config.t_max / config.dt).round() as usize;
    let mut x = config.x0.clone();
    let mut trace = Vec::with_capacity(ticks);
    let mut time_to_goal = None;
    for k in 0..ticks {
        let t = k as f64 * config.dt;
        let h: Vec<f64> = config
            .obstacles
            .iter()
            .map(|o| least_sd(model, &config.robot, o, &x) - config.cbf.d_safe)
            .collect();
        let dist = (x[0] - config.goal[0]).hypot(x[1] - config.goal[1]);
        if dist <= config.goal_tolerance && time_to_goal.is_none() {
            time_to_goal = Some(t);
            if config.stop_at_goal {
                break;
            }
        }
        let (u_nom, control) = match &config.control {
            Control::ClfCbf(clf) => (
                vec![0.0; model.input_dim()],
                clf_cbf_qp(
                    model,
                    &config.robot,
                    &config.obstacles,
                    &x,
                    clf,
                    &config.cbf,
                )?,
            ),
            Control::Filter(gains) => {
                let u_nom = go_to_goal(model, &x, config.goal, gains, u_min, u_max);
                let c = safety_filter(
                    model,
                    &config.robot,
                    &config.obstacles,
                    &x,
                    &u_nom,
                    None,
                    &config.cbf,
                )?;
                (u_nom, c)
            }
        };
        let next = step(model, &x, &control.u, config.dt, config.substeps);
        trace.push(TraceRow {
            t,
            x: std::mem::replace(&mut x, next),
            u: control.u,
            u_nom,
            h,
            status: control.status,
            compute_us: control.total_us,
        });
    }
    let summary = summarise(&trace, time_to_goal, config.cbf.d_safe);
    Ok(SimResult { trace, summary })
}

fn summarise(trace: &[TraceRow], time_to_goal: Option<f64>, d_safe: f64) -> Summary {
    let min_h = trace
        .iter()
        .flat_map(|r| r.h.iter().copied())
        .fold(f64::INFINITY, f64::min);
    let safe = |r: &TraceRow| r.h.iter().all(|&h| h >= 0.0);
    let first_safe = trace.iter().position(safe);
    let collides = |r: &TraceRow| r.h.iter().any(|&h| h + d_safe < 0.0);
    let collisions = trace[first_safe.unwrap_or(0)..]
        .iter()
        .filter(|r| collides(r))
        .count();
    let path_length = trace
        .windows(2)
        .map(|w| (w[1].x[0] - w[0].x[0]).hypot(w[1].x[1] - w[0].x[1]))
        .sum();
    let mut times: Vec<f64> = trace.iter().map(|r| r.compute_us).collect();
    times.sort_by(f64::total_cmp);
    let pct = |p: f64| {
        if times.is_empty() {
            0.0
        } else {
            times[((times.len() - 1) as f64 * p).round() as usize]
        }
    };
    let loop_time_us = LoopTime {
        mean: times.iter().sum::<f64>() / times.len().max(1) as f64,
        p50: pct(0.5),
        p99: pct(0.99),
    };
    Summary {
        reached_goal: time_to_goal.is_some(),
        time_to_goal,
        min_h,
        first_safe_time: first_safe.map(|k| trace[k].t),
        collisions,
        path_length,
        loop_time_us,
        relaxed: trace
            .iter()
            .filter(|r| matches!(r.status, FilterStatus::Relaxed { .. }))
            .count(),
        infeasible: trace
            .iter()
            .filter(|r| r.status == FilterStatus::Infeasible)
            .count(),
        ticks: trace.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// RK4 with 10 sub-steps per 10 ms against 1000 sub-steps on a turning unicycle.
    #[test]
    fn rk4_substeps_are_accurate() {
        let x = [0.0, 0.0, 0.3, 2.0];
        let u = [5.0, 8.0];
        let coarse = step(Model::Unicycle, &x, &u, 0.01, 10);
        let fine = step(Model::Unicycle, &x, &u, 0.01, 1000);
        let err: f64 = coarse
            .iter()
            .zip(&fine)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-12, "error {err}");
    }

    /// A kinematic unicycle at constant `(v, ω)` drives an arc of radius `v / ω`: one RK4
    /// step of 10 ms lands on it to within its local error, O(h⁵).
    #[test]
    fn rk4_follows_the_exact_arc() {
        let (v, w, theta, h) = (1.5, 2.0, 0.4, 0.01);
        let x = step(Model::KinematicUnicycle, &[1.0, -2.0, theta], &[v, w], h, 1);
        let r = v / w;
        let exact = [
            1.0 + r * ((theta + w * h).sin() - theta.sin()),
            -2.0 - r * ((theta + w * h).cos() - theta.cos()),
            theta + w * h,
        ];
        for (a, b) in x.iter().zip(exact) {
            assert!((a - b).abs() < 1e-11, "{x:?} against {exact:?}");
        }
    }
}
