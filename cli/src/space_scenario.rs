//! Scenario files in space: drones, polyhedral obstacles and the barriers' settings, as
//! JSON. `"dimension": 3` tells them from the plane's scenario files.
//!
//! ```json
//! {"name": "window", "dimension": 3,
//!  "obstacles": [{"id": "left", "vertices": [[-0.05, -2, 0], [0.05, -2, 0], ...]}],
//!  "robots": [{"id": "drone", "model": "multirotor_velocity",
//!              "shape": [[-0.35, -0.35, -0.06], ...],
//!              "start": [-2, 0, 1.5, 0], "goal": [2, 0, 1.5, 0],
//!              "controller": {"kind": "proportional", "gain": 1, "swirl": 0}}],
//!  "cbf": {"gamma": 2, "d_safe": 0, "geometry": "polyhedra"},
//!  "t_max": 30,
//!  "expect": {"reached": 1, "collision_free": true}}
//! ```
//!
//! `model` is `single_integrator_3d`, `multirotor_velocity` or `multirotor_acceleration`;
//! `shape` and obstacle `vertices` are the corners of a convex polyhedron (body frame for a
//! shape, world frame for an obstacle). `controller` is `proportional` (`gain` 1/s,
//! `swirl` a right-hand circulation, default 0) or `clf_cbf` (`c`, `penalty`,
//! `yaw_weight`, `lambda`, each with its default). Optional: `cbf` (`gamma` 1, `d_safe` 0,
//! `epsilon` 0, `alpha1` 1, `alpha2` 2, `u_min`/`u_max` the model's bounds, `geometry`
//! `polyhedra` or `spheres`), `dt` (0.02 s), `t_max` (30 s), `goal_tolerance` (0.05 m),
//! and `expect`, what the tests check: how many robots reach their goals, and whether
//! no robot ever overlaps an obstacle or another robot.

use std::path::Path;

use anyhow::{bail, Context};
use polycbf_core::space::{
    ConvexPolyhedron, SpaceClf, SpaceController, SpaceGeometry, SpaceModel, SpaceParams,
    SpaceRobot, SpaceScenario, DEFAULT_DT,
};
use serde::{Deserialize, Serialize};

/// An obstacle: one convex polyhedron, world frame.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolidSpec {
    /// Name, shown in plots and traces.
    pub id: String,
    /// Corners `[x, y, z]`.
    pub vertices: Vec<[f64; 3]>,
}

/// How a robot picks its input.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SpaceControllerSpec {
    /// A proportional nominal towards the goal, then the safety filter.
    Proportional {
        /// Gain, 1/s.
        #[serde(default = "one")]
        gain: f64,
        /// Right-hand circulation about the vertical (0: straight at the goal).
        #[serde(default)]
        swirl: f64,
    },
    /// The CLF-CBF-QP (paper eq. 18).
    ClfCbf {
        /// CLF rate.
        #[serde(default = "clf_c")]
        c: f64,
        /// Slack penalty.
        #[serde(default = "clf_penalty")]
        penalty: f64,
        /// Weight of the yaw error in the CLF.
        #[serde(default = "clf_yaw_weight")]
        yaw_weight: f64,
        /// Velocity-error gain of the second-order model's CLF.
        #[serde(default = "clf_lambda")]
        lambda: f64,
    },
}

fn one() -> f64 {
    1.0
}

fn clf_c() -> f64 {
    SpaceClf::default().c
}

fn clf_penalty() -> f64 {
    SpaceClf::default().penalty
}

fn clf_yaw_weight() -> f64 {
    SpaceClf::default().yaw_weight
}

fn clf_lambda() -> f64 {
    SpaceClf::default().lambda
}

/// One drone.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpaceRobotSpec {
    /// Name, shown in plots and traces.
    pub id: String,
    /// Its model, by name.
    pub model: String,
    /// Its shape's corners, body frame.
    pub shape: Vec<[f64; 3]>,
    /// Initial state.
    pub start: Vec<f64>,
    /// Goal state (velocities not read).
    pub goal: Vec<f64>,
    /// Its controller.
    pub controller: SpaceControllerSpec,
}

/// Exact polyhedra or bounding spheres.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolidGeometrySpec {
    /// The exact polyhedra (the paper's method).
    #[default]
    Polyhedra,
    /// Every body's bounding sphere about its centroid.
    Spheres,
}

/// Barrier parameters as written in a file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpaceCbfSpec {
    /// `γ`.
    pub gamma: f64,
    /// `d_safe`, metres.
    pub d_safe: f64,
    /// `ε`.
    pub epsilon: f64,
    /// First gain of the high-order CBF (the acceleration model).
    pub alpha1: f64,
    /// Second gain.
    pub alpha2: f64,
    /// Lower input bounds (the model's if absent).
    pub u_min: Option<Vec<f64>>,
    /// Upper input bounds.
    pub u_max: Option<Vec<f64>>,
    /// `polyhedra` or `spheres`.
    pub geometry: SolidGeometrySpec,
}

impl Default for SpaceCbfSpec {
    fn default() -> Self {
        let p = SpaceParams::default();
        Self {
            gamma: p.gamma,
            d_safe: p.d_safe,
            epsilon: p.epsilon,
            alpha1: p.alpha1,
            alpha2: p.alpha2,
            u_min: None,
            u_max: None,
            geometry: SolidGeometrySpec::Polyhedra,
        }
    }
}

/// The outcome the tests hold a scenario file to.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpaceExpect {
    /// How many robots reach their goals.
    pub reached: Option<usize>,
    /// No robot ever overlaps an obstacle or another robot.
    pub collision_free: bool,
}

/// A scenario file in space.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpaceScenarioFile {
    /// Name, shown in titles.
    pub name: String,
    /// Always 3.
    pub dimension: u8,
    /// The obstacles.
    #[serde(default)]
    pub obstacles: Vec<SolidSpec>,
    /// The drones.
    pub robots: Vec<SpaceRobotSpec>,
    /// The barriers' settings, the same for every drone.
    #[serde(default)]
    pub cbf: SpaceCbfSpec,
    /// Time step, seconds.
    #[serde(default = "default_dt")]
    pub dt: f64,
    /// Longest run, seconds.
    #[serde(default = "default_t_max")]
    pub t_max: f64,
    /// A drone within this distance of its goal has reached it, metres.
    #[serde(default = "default_goal_tolerance")]
    pub goal_tolerance: f64,
    /// What the tests check.
    #[serde(default)]
    pub expect: SpaceExpect,
}

fn default_dt() -> f64 {
    DEFAULT_DT
}

fn default_t_max() -> f64 {
    30.0
}

fn default_goal_tolerance() -> f64 {
    0.05
}

/// True when the JSON text is a scenario in space (`"dimension": 3`).
pub fn is_space(text: &str) -> bool {
    serde_json::from_str::<serde_json::Value>(text)
        .ok()
        .and_then(|v| v.get("dimension").and_then(serde_json::Value::as_u64))
        == Some(3)
}

impl SpaceScenarioFile {
    /// Reads and parses a file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("scenario {}", path.display()))
    }

    /// Parses JSON text.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let file: Self = serde_json::from_str(text)?;
        if file.dimension != 3 {
            bail!(
                "a scenario in space has \"dimension\": 3, not {}",
                file.dimension
            );
        }
        Ok(file)
    }

    /// The core's scenario, every shape, model and setting checked, errors naming the
    /// field.
    pub fn to_scenario(&self) -> anyhow::Result<SpaceScenario> {
        let obstacles = (self.obstacles.iter().enumerate())
            .map(|(k, o)| {
                ConvexPolyhedron::new(&o.vertices)
                    .with_context(|| format!("obstacles[{k}] ({})", o.id))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let robots = (self.robots.iter().enumerate())
            .map(|(k, r)| self.robot(k, r))
            .collect::<anyhow::Result<Vec<_>>>()?;
        if !(self.dt > 0.0 && self.dt.is_finite()) {
            bail!("dt = {} must be > 0", self.dt);
        }
        if !(self.t_max > 0.0 && self.t_max <= 3600.0) {
            bail!("t_max = {} must be > 0 and at most an hour", self.t_max);
        }
        let c = &self.cbf;
        let params = SpaceParams {
            gamma: c.gamma,
            d_safe: c.d_safe,
            epsilon: c.epsilon,
            alpha1: c.alpha1,
            alpha2: c.alpha2,
            u_min: c.u_min.clone(),
            u_max: c.u_max.clone(),
            geometry: match c.geometry {
                SolidGeometrySpec::Polyhedra => SpaceGeometry::Polyhedra,
                SolidGeometrySpec::Spheres => SpaceGeometry::Spheres,
            },
            ..SpaceParams::default()
        };
        for (k, r) in robots.iter().enumerate() {
            params
                .validate(r.model)
                .with_context(|| format!("cbf, for robots[{k}]'s model"))?;
        }
        Ok(SpaceScenario {
            name: self.name.clone(),
            robots,
            obstacles,
            params,
            dt: self.dt,
            max_steps: (self.t_max / self.dt).ceil() as usize,
            goal_tolerance: self.goal_tolerance,
        })
    }

    fn robot(&self, k: usize, r: &SpaceRobotSpec) -> anyhow::Result<SpaceRobot> {
        let what = || format!("robots[{k}] ({})", r.id);
        let model = SpaceModel::from_name(&r.model).with_context(|| {
            let names: Vec<&str> = SpaceModel::ALL.iter().map(|m| m.name()).collect();
            format!(
                "{}: model {:?} is not one of {}",
                what(),
                r.model,
                names.join(", ")
            )
        })?;
        let shape = ConvexPolyhedron::new(&r.shape).with_context(|| format!("{}.shape", what()))?;
        model
            .check_state(&r.start)
            .with_context(|| format!("{}.start", what()))?;
        model
            .check_state(&r.goal)
            .with_context(|| format!("{}.goal", what()))?;
        let controller = match r.controller {
            SpaceControllerSpec::Proportional { gain, swirl } => {
                SpaceController::Proportional { gain, swirl }
            }
            SpaceControllerSpec::ClfCbf {
                c,
                penalty,
                yaw_weight,
                lambda,
            } => {
                let clf = SpaceClf {
                    c,
                    penalty,
                    yaw_weight,
                    lambda,
                };
                clf.validate()
                    .with_context(|| format!("{}.controller", what()))?;
                SpaceController::ClfCbf(clf)
            }
        };
        Ok(SpaceRobot {
            model,
            shape,
            start: r.start.clone(),
            goal: r.goal.clone(),
            controller,
        })
    }

    /// The file of a scenario (the inverse of [`SpaceScenarioFile::to_scenario`]), named
    /// robots `drone-k` and obstacles `block-k`, numbers rounded to the micrometre.
    pub fn of(scenario: &SpaceScenario, expect: SpaceExpect) -> Self {
        let round = |v: f64| (v * 1e6).round() / 1e6;
        let corners = |p: &ConvexPolyhedron| -> Vec<[f64; 3]> {
            p.vertices()
                .iter()
                .map(|v| [round(v.x), round(v.y), round(v.z)])
                .collect()
        };
        let p = &scenario.params;
        Self {
            name: scenario.name.clone(),
            dimension: 3,
            obstacles: (scenario.obstacles.iter().enumerate())
                .map(|(k, o)| SolidSpec {
                    id: format!("block-{k}"),
                    vertices: corners(o),
                })
                .collect(),
            robots: (scenario.robots.iter().enumerate())
                .map(|(k, r)| SpaceRobotSpec {
                    id: format!("drone-{k}"),
                    model: r.model.name().to_string(),
                    shape: corners(&r.shape),
                    start: r.start.iter().map(|&v| round(v)).collect(),
                    goal: r.goal.iter().map(|&v| round(v)).collect(),
                    controller: match r.controller {
                        SpaceController::Proportional { gain, swirl } => {
                            SpaceControllerSpec::Proportional { gain, swirl }
                        }
                        SpaceController::ClfCbf(c) => SpaceControllerSpec::ClfCbf {
                            c: c.c,
                            penalty: c.penalty,
                            yaw_weight: c.yaw_weight,
                            lambda: c.lambda,
                        },
                    },
                })
                .collect(),
            cbf: SpaceCbfSpec {
                gamma: p.gamma,
                d_safe: p.d_safe,
                epsilon: p.epsilon,
                alpha1: p.alpha1,
                alpha2: p.alpha2,
                u_min: p.u_min.clone(),
                u_max: p.u_max.clone(),
                geometry: match p.geometry {
                    SpaceGeometry::Polyhedra => SolidGeometrySpec::Polyhedra,
                    SpaceGeometry::Spheres => SolidGeometrySpec::Spheres,
                },
            },
            dt: scenario.dt,
            t_max: scenario.dt * scenario.max_steps as f64,
            goal_tolerance: scenario.goal_tolerance,
            expect,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_file_names_what_is_wrong() {
        let good = SpaceScenarioFile::of(&polycbf_core::space::recovery(), SpaceExpect::default());
        let text = serde_json::to_string(&good).unwrap();
        assert!(is_space(&text));
        assert!(SpaceScenarioFile::parse(&text)
            .unwrap()
            .to_scenario()
            .is_ok());
        let mut flat = good.clone();
        flat.obstacles[0].vertices = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
        ];
        let e = format!("{:#}", flat.to_scenario().unwrap_err());
        assert!(
            e.contains("obstacles[0] (block-0)") && e.contains("flat"),
            "{e}"
        );
        let mut model = good.clone();
        model.robots[0].model = "helicopter".into();
        let e = format!("{:#}", model.to_scenario().unwrap_err());
        assert!(e.contains("multirotor_velocity"), "{e}");
        let mut start = good.clone();
        start.robots[0].start = vec![0.0, f64::NAN, 0.0, 0.0];
        let e = format!("{:#}", start.to_scenario().unwrap_err());
        assert!(e.contains("robots[0] (drone-0).start"), "{e}");
        let e = SpaceScenarioFile::parse(&text.replace("\"dimension\":3", "\"dimension\":2"))
            .unwrap_err();
        assert!(e.to_string().contains("dimension"), "{e}");
    }
}
