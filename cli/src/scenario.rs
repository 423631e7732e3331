//! Scenario files: a robot, obstacles, a controller and a goal, as JSON.
//!
//! ```json
//! {"name": "...", "model": "unicycle",
//!  "robot": [[0.5, 0.0], [-0.3, 0.3], [-0.3, -0.3]],
//!  "obstacles": [{"id": "O1", "vertices": [[1, 1], [2, 1], [2, 2]]}],
//!  "x0": [0, 0, 0, 0], "goal": [10, 8],
//!  "controller": {"kind": "clf_cbf", "p": 8, "c": 5, "v_d": 2},
//!  "cbf": {"gamma": 0.8, "d_safe": 0.02, "epsilon": 1e-6, "u_min": [-5, -8], "u_max": [5, 8]},
//!  "t_max": 10}
//! ```
//!
//! `robot` is one convex polygon or a list of convex parts (body frame); an obstacle with
//! several convex parts lists each as its own entry under the same `id`. Optional:
//! `goal_tolerance` (0.1 m), `dt` (0.01 s), `substeps` (10), `stop_at_goal` (true),
//! `cbf.order` (`"first"` or `{"high": {"alpha1": .., "alpha2": ..}}`), `cbf.geometry`
//! (`"polygons"` or `"circles"`), and `expect`, the outcome the tests check
//! (`reached_goal`, `starts_unsafe`, `collision_free`, `relaxed`, and
//! `binds: {"obstacles": 2, "within": 0.12}`: exactly that many obstacles come within
//! `within` of `d_safe`, each at its own time).

use std::path::Path;

use anyhow::{bail, Context};
use polycbf_core::cbf::{CbfOrder, CbfParams, Geometry};
use polycbf_core::controller::ClfParams;
use polycbf_core::model::Model;
use polycbf_core::nominal::GoToGoal;
use polycbf_core::sim::{Control, SimConfig};
use polycbf_core::ConvexPolygon;
use serde::{Deserialize, Serialize};

/// One polygon, or a list of convex parts.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ShapeSpec {
    /// A single convex polygon.
    One(Vec<[f64; 2]>),
    /// Several convex parts.
    Parts(Vec<Vec<[f64; 2]>>),
}

impl ShapeSpec {
    /// The vertex lists of the parts.
    pub fn parts(&self) -> Vec<&[[f64; 2]]> {
        match self {
            ShapeSpec::One(v) => vec![v.as_slice()],
            ShapeSpec::Parts(p) => p.iter().map(Vec::as_slice).collect(),
        }
    }
}

/// An obstacle part.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ObstacleSpec {
    /// Name, shown in plots and traces.
    pub id: String,
    /// Vertices in the world frame, either winding.
    pub vertices: Vec<[f64; 2]>,
}

/// The controller.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ControllerSpec {
    /// The CLF-CBF-QP (18).
    ClfCbf {
        /// Slack penalty.
        p: f64,
        /// CLF rate.
        c: f64,
        /// Desired speed (unicycles).
        #[serde(default)]
        v_d: f64,
    },
    /// The safety filter over a go-to-goal nominal.
    Filter {
        /// Cruise speed of the nominal controller.
        #[serde(default = "one")]
        cruise: f64,
    },
}

fn one() -> f64 {
    1.0
}

/// First or high order.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrderSpec {
    /// The paper's first-order constraint.
    #[default]
    First,
    /// A high-order CBF.
    High {
        /// First gain.
        alpha1: f64,
        /// Second gain.
        alpha2: f64,
    },
}

/// Barrier parameters as written in a file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CbfSpec {
    /// `γ`.
    pub gamma: f64,
    /// `d_safe`.
    #[serde(default)]
    pub d_safe: f64,
    /// `ε`.
    #[serde(default)]
    pub epsilon: f64,
    /// Lower input bounds (model defaults if absent).
    #[serde(default)]
    pub u_min: Option<Vec<f64>>,
    /// Upper input bounds (model defaults if absent).
    #[serde(default)]
    pub u_max: Option<Vec<f64>>,
    /// First or high order.
    #[serde(default)]
    pub order: OrderSpec,
    /// `polygons` or `circles`.
    #[serde(default)]
    pub geometry: GeometrySpec,
}

/// Exact polygons or bounding circles.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GeometrySpec {
    /// Exact polygons.
    #[default]
    Polygons,
    /// Bounding circles.
    Circles,
}

/// What a run of this scenario is expected to show; checked by the tests.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Expect {
    /// Reaches the goal within `t_max`.
    pub reached_goal: Option<bool>,
    /// Starts with some `h < 0`.
    #[serde(default)]
    pub starts_unsafe: bool,
    /// Collision-free after the first safe time.
    pub collision_free: Option<bool>,
    /// Some tick ended `relaxed` (a CBF constraint could not be met).
    pub relaxed: Option<bool>,
    /// Which obstacles the robot comes close to.
    pub binds: Option<Binds>,
}

/// Obstacles that bind: their least `h` over the run is at most `within` metres, so the
/// robot came within `d_safe + within` of them.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Binds {
    /// How many obstacles (counted by `id`, parts together) come that close, exactly.
    pub obstacles: usize,
    /// The margin above `d_safe`, metres.
    pub within: f64,
}

/// A scenario file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Title for reports and plots.
    pub name: String,
    /// Where the shapes and numbers come from.
    #[serde(default)]
    pub note: String,
    /// `single_integrator`, `unicycle` or `kinematic_unicycle`.
    pub model: String,
    /// Robot shape, body frame.
    pub robot: ShapeSpec,
    /// Obstacles, world frame.
    pub obstacles: Vec<ObstacleSpec>,
    /// Initial state.
    pub x0: Vec<f64>,
    /// Goal position.
    pub goal: [f64; 2],
    /// Goal tolerance, metres.
    #[serde(default = "default_goal_tolerance")]
    pub goal_tolerance: f64,
    /// The controller.
    pub controller: ControllerSpec,
    /// Barrier parameters.
    pub cbf: CbfSpec,
    /// Control period, seconds.
    #[serde(default = "default_dt")]
    pub dt: f64,
    /// Length of the run, seconds.
    pub t_max: f64,
    /// RK4 sub-steps per period.
    #[serde(default = "default_substeps")]
    pub substeps: usize,
    /// Stop when the goal is reached.
    #[serde(default = "yes")]
    pub stop_at_goal: bool,
    /// The expected outcome.
    #[serde(default)]
    pub expect: Expect,
}

fn default_goal_tolerance() -> f64 {
    0.1
}
fn default_dt() -> f64 {
    0.01
}
fn default_substeps() -> usize {
    10
}
fn yes() -> bool {
    true
}

impl Scenario {
    /// Reads a scenario file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
    }

    /// The simulation it describes, every shape and parameter checked.
    pub fn to_config(&self) -> anyhow::Result<SimConfig> {
        let Some(model) = Model::from_name(&self.model) else {
            bail!(
                "unknown model {:?}: use single_integrator, unicycle or kinematic_unicycle",
                self.model
            );
        };
        let robot = self
            .robot
            .parts()
            .iter()
            .enumerate()
            .map(|(k, p)| ConvexPolygon::new(p).with_context(|| format!("robot part {k}")))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let obstacles = self
            .obstacles
            .iter()
            .map(|o| ConvexPolygon::new(&o.vertices).with_context(|| format!("obstacle {}", o.id)))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let order = match self.cbf.order {
            OrderSpec::First => CbfOrder::FirstOrder,
            OrderSpec::High { alpha1, alpha2 } => CbfOrder::HighOrder { alpha1, alpha2 },
        };
        let cbf = CbfParams {
            gamma: self.cbf.gamma,
            d_safe: self.cbf.d_safe,
            epsilon: self.cbf.epsilon,
            u_min: self.cbf.u_min.clone(),
            u_max: self.cbf.u_max.clone(),
            order,
            geometry: match self.cbf.geometry {
                GeometrySpec::Polygons => Geometry::Polygons,
                GeometrySpec::Circles => Geometry::Circles,
            },
            skip_far: true,
        };
        cbf.validate(model).context("cbf")?;
        model.check_state(&self.x0).context("x0")?;
        let control = match self.controller {
            ControllerSpec::ClfCbf { p, c, v_d } => Control::ClfCbf(ClfParams {
                goal: self.goal,
                v_d,
                p,
                c,
            }),
            ControllerSpec::Filter { cruise } => Control::Filter(GoToGoal {
                cruise,
                ..GoToGoal::default()
            }),
        };
        if !(self.dt > 0.0 && self.t_max > 0.0 && self.t_max / self.dt <= 1e7) {
            bail!(
                "dt = {} and t_max = {} must be positive with at most 1e7 ticks",
                self.dt,
                self.t_max
            );
        }
        Ok(SimConfig {
            model,
            robot,
            obstacles,
            x0: self.x0.clone(),
            goal: self.goal,
            goal_tolerance: self.goal_tolerance,
            cbf,
            control,
            dt: self.dt,
            t_max: self.t_max,
            substeps: self.substeps,
            stop_at_goal: self.stop_at_goal,
        })
    }
}
