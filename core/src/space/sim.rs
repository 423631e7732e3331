//! Closed-loop simulation in space: several robots, each with its own model, shape and
//! controller, among fixed obstacles and one another, at a fixed time step.
//!
//! Every tick, each robot's controller sees the obstacles and every other robot at its
//! pose at the start of the tick (a synchronous update), the peers' constraints shared
//! half each ([`filter_among`]); then every state is stepped exactly over `dt` at the
//! chosen input ([`SpaceModel::step`]). The run stops when every robot has reached its
//! goal or at the step cap.

use std::time::Instant;

use super::filter::{clf_cbf_qp_among, filter_among, SpaceClf, SpaceError, SpaceParams, SpacePeer};
use super::model::SpaceModel;
use super::polyhedron::ConvexPolyhedron;
use crate::controller::{wrap_angle, FilterStatus};
use nalgebra::Vector6;

/// How a robot picks its input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SpaceController {
    /// A proportional nominal towards the goal, scaled into the model's bounds, then the
    /// safety filter. First-order models: `u = k (goal − x)` (yaw error wrapped), the
    /// velocity scaled down as a whole to fit the bounds (its direction kept); second-order:
    /// `a = k² (p_goal − p) − 2 k v` (critically damped), `ψ̇ = k e_ψ`. With `swirl = β`,
    /// the position error `e` is first turned by `β ẑ × e` (`e + β ẑ × e`): a right-hand
    /// circulation about the vertical, the usual tie-breaker of reciprocal filters (two
    /// robots head on both sidestep to their right instead of stopping face to face);
    /// the goal stays the only equilibrium, reached along a spiral.
    Proportional {
        /// The gain `k`, 1/s.
        gain: f64,
        /// The circulation `β >= 0`; 0 for a straight approach.
        swirl: f64,
    },
    /// The CLF-CBF-QP (paper eq. 18).
    ClfCbf(SpaceClf),
}

/// One robot of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct SpaceRobot {
    /// Its model.
    pub model: SpaceModel,
    /// Its shape, body frame.
    pub shape: ConvexPolyhedron,
    /// Initial state.
    pub start: Vec<f64>,
    /// Goal, a state (velocity entries are not read).
    pub goal: Vec<f64>,
    /// Its controller.
    pub controller: SpaceController,
}

/// A scenario: robots, fixed obstacles (world frame) and the run's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SpaceScenario {
    /// A name for listings.
    pub name: String,
    /// The robots.
    pub robots: Vec<SpaceRobot>,
    /// The obstacles, world frame.
    pub obstacles: Vec<ConvexPolyhedron>,
    /// The barriers' parameters, the same for every robot (bounds `None`: each model's).
    pub params: SpaceParams,
    /// Time step, seconds. Default 0.02.
    pub dt: f64,
    /// Step cap.
    pub max_steps: usize,
    /// A robot has reached its goal once its position is within this distance, metres.
    pub goal_tolerance: f64,
}

/// The default time step, seconds.
pub const DEFAULT_DT: f64 = 0.02;

/// One robot's record of one tick.
#[derive(Debug, Clone, PartialEq)]
pub struct SpaceSample {
    /// Time at the start of the tick, seconds.
    pub t: f64,
    /// State at the start of the tick.
    pub x: Vec<f64>,
    /// The input applied over the tick.
    pub u: Vec<f64>,
    /// The least `h` over the barriers evaluated (`+∞` if every pair was far).
    pub least_h: f64,
    /// How the filter's QP ended.
    pub status: FilterStatus,
    /// Wall time of the control step (nominal, barriers and QP), microseconds.
    pub control_us: f64,
}

/// The outcome of [`simulate`].
#[derive(Debug, Clone, PartialEq)]
pub struct SpaceRun {
    /// Per robot, one sample per tick.
    pub traces: Vec<Vec<SpaceSample>>,
    /// Per robot, whether it reached its goal.
    pub reached: Vec<bool>,
    /// Per robot, the tick at the end of which it first was within the goal tolerance.
    pub steps_to_goal: Vec<Option<usize>>,
    /// The final states.
    pub final_states: Vec<Vec<f64>>,
    /// The least `h` over every robot and tick.
    pub least_h: f64,
    /// Ticks run.
    pub steps: usize,
    /// Median control-step wall time over every robot and tick, microseconds.
    pub control_p50_us: f64,
}

/// Runs `scenario`.
pub fn simulate(scenario: &SpaceScenario) -> Result<SpaceRun, SpaceError> {
    let dt = scenario.dt;
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(SpaceError::Scenario {
            robot: 0,
            reason: format!("dt = {dt} must be > 0 and finite"),
        });
    }
    for (i, r) in scenario.robots.iter().enumerate() {
        let named = |e: SpaceError| SpaceError::Scenario {
            robot: i,
            reason: e.to_string(),
        };
        r.model.check_state(&r.start).map_err(|e| named(e.into()))?;
        r.model
            .check("goal", &r.goal, r.model.state_dim())
            .map_err(|e| named(e.into()))?;
        scenario
            .params
            .validate(r.model)
            .map_err(|e| named(e.into()))?;
    }
    let n = scenario.robots.len();
    let mut states: Vec<Vec<f64>> = scenario.robots.iter().map(|r| r.start.clone()).collect();
    let mut traces: Vec<Vec<SpaceSample>> = vec![Vec::new(); n];
    let mut steps_to_goal = vec![None; n];
    let mut steps = 0;
    while steps < scenario.max_steps && steps_to_goal.iter().any(Option::is_none) {
        let poses: Vec<_> = (0..n)
            .map(|i| scenario.robots[i].model.pose(&states[i]))
            .collect();
        let mut inputs = Vec::with_capacity(n);
        for (i, robot) in scenario.robots.iter().enumerate() {
            let peers: Vec<SpacePeer<'_>> = (0..n)
                .filter(|&j| j != i)
                .map(|j| SpacePeer {
                    shape: &scenario.robots[j].shape,
                    pose: poses[j],
                    velocity: Vector6::zeros(),
                })
                .collect();
            let x = &states[i];
            let start = Instant::now();
            let step = match robot.controller {
                SpaceController::Proportional { gain, swirl } => {
                    let u_nom =
                        proportional(robot.model, x, &robot.goal, gain, swirl, &scenario.params);
                    filter_among(
                        robot.model,
                        &robot.shape,
                        x,
                        &u_nom,
                        &scenario.obstacles,
                        &peers,
                        &scenario.params,
                    )?
                }
                SpaceController::ClfCbf(clf) => clf_cbf_qp_among(
                    robot.model,
                    &robot.shape,
                    x,
                    &robot.goal,
                    &scenario.obstacles,
                    &peers,
                    &scenario.params,
                    &clf,
                )?,
            };
            let control_us = start.elapsed().as_secs_f64() * 1e6;
            let least_h = step
                .barriers
                .iter()
                .map(|b| b.h)
                .fold(f64::INFINITY, f64::min);
            traces[i].push(SpaceSample {
                t: steps as f64 * dt,
                x: x.clone(),
                u: step.u.clone(),
                least_h,
                status: step.status,
                control_us,
            });
            inputs.push(step.u);
        }
        for (i, robot) in scenario.robots.iter().enumerate() {
            states[i] = robot.model.step(&states[i], &inputs[i], dt);
            let miss = (0..3)
                .map(|k| (states[i][k] - robot.goal[k]).powi(2))
                .sum::<f64>()
                .sqrt();
            if steps_to_goal[i].is_none() && miss <= scenario.goal_tolerance {
                steps_to_goal[i] = Some(steps + 1);
            }
        }
        steps += 1;
    }
    let mut times: Vec<f64> = traces.iter().flatten().map(|s| s.control_us).collect();
    times.sort_by(f64::total_cmp);
    let control_p50_us = times.get(times.len() / 2).copied().unwrap_or(0.0);
    let least_h = traces
        .iter()
        .flatten()
        .map(|s| s.least_h)
        .fold(f64::INFINITY, f64::min);
    Ok(SpaceRun {
        traces,
        reached: steps_to_goal.iter().map(Option::is_some).collect(),
        steps_to_goal,
        final_states: states,
        least_h,
        steps,
        control_p50_us,
    })
}

/// The proportional nominal of [`SpaceController::Proportional`], within the bounds in
/// force.
pub fn proportional(
    model: SpaceModel,
    x: &[f64],
    goal: &[f64],
    gain: f64,
    swirl: f64,
    params: &SpaceParams,
) -> Vec<f64> {
    let (lo, hi) = params.bounds(model);
    let mut u = vec![0.0; model.input_dim()];
    let e = [
        goal[0] - x[0] - swirl * (goal[1] - x[1]),
        goal[1] - x[1] + swirl * (goal[0] - x[0]),
        goal[2] - x[2],
    ];
    for k in 0..3 {
        u[k] = match model {
            SpaceModel::MultirotorAcceleration => gain * gain * e[k] - 2.0 * gain * x[4 + k],
            _ => gain * e[k],
        };
    }
    // Scale the translation as a whole into the box, keeping its direction.
    let scale = (0..3)
        .map(|k| {
            let limit = if u[k] >= 0.0 { hi[k] } else { lo[k] };
            if u[k] == 0.0 || (limit / u[k]) >= 1.0 {
                1.0
            } else {
                (limit / u[k]).max(0.0)
            }
        })
        .fold(1.0, f64::min);
    for v in &mut u[..3] {
        *v *= scale;
    }
    if model.has_yaw() {
        u[3] = (gain * wrap_angle(goal[3] - x[3])).clamp(lo[3], hi[3]);
    }
    u
}
