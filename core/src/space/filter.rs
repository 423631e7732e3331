//! Safety filters in space: one barrier `h_i(x) = sd(R(x), O_i) − d_safe` (eq. 14) per
//! obstacle and per peer robot, their CBF constraints, and the QPs that impose them.
//!
//! # Barriers and rows
//!
//! `∂h/∂x = (∂sd/∂q)(∂q/∂x)` with `∂sd/∂q` from [`signed_distance`] and `∂q/∂x` from
//! [`SpaceModel::pose_jacobian`]. Every constraint is a row `lhs · u >= rhs` ([`SpaceRow`]).
//!
//! * **First order** (single integrator, multirotor velocity): `L_f h + L_g h u + γ h >= ε`,
//!   so `lhs = ∂h/∂x g`, `rhs = ε − γ h − ∂h/∂x f`.
//! * **High order** (multirotor acceleration, whose acceleration does not enter `ḣ`):
//!   `ψ1 = L_f h + α1 h = n · v + α1 h` (`n = ∂sd/∂p`, `v` the velocity states), imposed as
//!   `L_f ψ1 + L_g ψ1 u + α2 ψ1 >= ε`, with
//!   `∂ψ1/∂x = vᵀ (∂n/∂q)(∂q/∂x) + [0, 0, 0, 0, nᵀ] + α1 ∂h/∂x`; `∂n/∂q` is
//!   [`SignedDistance::normal_dq`](super::SignedDistance::normal_dq), the position rows of sd's Hessian. The yaw rate enters
//!   `ḣ` itself (`ḣ = ψ1 − α1 h + (∂sd/∂ω_z) ψ̇`), so a second row, the *yaw row*
//!   `(∂h/∂x g) u >= min(0, ε / α2 − ψ1)`, keeps `ḣ + α1 h >= min(ψ1, ε / α2)`: while
//!   `ψ1 >= 0` the yaw cannot take the set `h >= 0` away. Not turning meets it.
//! * **Peers** (first order; robot–robot): `ḣ = ∇_i h ẋ_i + ∇_j h ẋ_j`. Each robot imposes
//!   half of the pair's condition on its own filtered motion,
//!   `∇_i h (f_i + g_i u_i) + ∇_j h · t_j >= ½ (ε − γ h)`, with `t_j` the peer's twist
//!   *that its own filter does not choose* ([`SpacePeer::velocity`]: zero for a velocity-
//!   controlled peer that filters, its whole twist for a body that does not). When the
//!   peer imposes its half too, the two rows sum to `ḣ + γ h >= ε`.
//!
//! # Yaw kinks
//!
//! sd is not differentiable in the yaw where two faces are parallel: a box square on to a
//! wall or a peer brings a corner nearer whichever way it turns (`sd ≈ sd0 − (w/2)|δψ|`),
//! and the active facet's gradient says one way opens the gap. A first-order row built on
//! it lets the robot turn into the other, and the next tick's gradient says the opposite:
//! the yaw chatters and the gap closes (eight drones swapping places lost 0.16 m so). So
//! for the multirotor velocity model on polyhedra each pair's row is imposed twice, with
//! `ψ̇`'s coefficient replaced by the secant slopes of sd over one probe either way,
//! `s₊ = (sd(ψ + δ) − sd(ψ)) / δ` and `s₋ = (sd(ψ) − sd(ψ − δ)) / δ`, `δ` =
//! [`SpaceParams::yaw_probe`] (default 0.03 rad, one tick at the yaw-rate bound): turning
//! `+` the first row holds the rate, turning `−` the second, and along a concave kink a
//! secant under-estimates the gain, so the pair is kept the way it turns. Where sd is
//! smooth both slopes are its derivative to `O(δ)`. The second-order model keeps the
//! analytic gradient (its `ψ̇` coefficient is `∂ψ1/∂ψ`, not a slope of sd).
//!
//! # Far pairs
//!
//! With `skip_far`, a pair is left out of a tick when its row holds for *every* input in the
//! bounds; then it cuts nothing from the feasible set, and leaving it out changes neither
//! the QP's minimiser (unique: the cost is strictly convex) nor, when the rows conflict, the
//! least-violation input (its violation is zero over the whole box). The test, for the
//! first-order models:
//!
//! 1. sd is 1-Lipschitz in the Hausdorff distance of the robot's set: for convex bodies
//!    `sd(A, B) = max_{|d| = 1} (min_{b ∈ B} d·b − max_{a ∈ A} d·a)`, and each support
//!    function moves by at most the Hausdorff distance. A translation `δp` moves every
//!    point by `|δp|`; a rotation by angle `φ` about the body origin moves every point by
//!    at most `φ r`, `r` the radius about the origin ([`ConvexPolyhedron::radius`]: the
//!    corners sweep at `|ω| r`). So `|∂sd/∂p| <= 1` and `|∂sd/∂ω| <= r`. The computed
//!    gradient is the derivative of the active facet's piece; each piece's rate is a
//!    witness point's velocity along the unit normal (the facet's normal turns only
//!    perpendicular to `z*`), so it obeys the same bounds.
//! 2. Hence for every `u` in the box, `L_g h u >= −(s_p + r s_ω)`, with `s_p` the norm of
//!    the largest velocity `(max|v_x|, max|v_y|, max|v_z|)` and `s_ω` the largest yaw rate
//!    (these models have `f = 0`); the yaw rows' secant slopes obey `|s±| <= r` too. The row holds for every input once
//!    `γ h − (s_p + r s_ω) >= ε`, i.e. `h >= (ε + s_p + r s_ω) / γ`.
//! 3. `h` is not known without the query that the skip saves, but the bounding spheres'
//!    signed distance `lb = |c_r − c_o| − ρ_r − ρ_o` (spheres about the centroids, holding
//!    the bodies) is a lower bound of sd: distance and penetration depth are monotone
//!    under inclusion, and for balls the formula is exact on both sides. So a pair with
//!    `lb − d_safe > (ε + s_p + r s_ω) / γ` is skipped. With [`SpaceGeometry::Spheres`]
//!    `lb` *is* the barrier's sd and the sphere's rates obey the same bounds
//!    (`|∂sd/∂ω| = |a × n| <= |a| <= r`, `a` the centroid's arm).
//! 4. A peer's row also carries `∇_j h · t_j >= −(|t_p| + r_j |t_ω|)` and its rhs is halved:
//!    skipped once `lb − d_safe > (ε + 2 (s_p + r s_ω + |t_p| + r_j |t_ω|)) / γ`.
//!
//! The second-order model is never skipped: its row holds `ψ̇`'s coefficient
//! `vᵀ ∂n/∂ω_z`, and an edge–edge normal `(e_o × e_r) / |e_o × e_r|` turns at a rate that
//! grows as `1 / sin` of the edges' angle, so no bound independent of the pair exists.
//!
//! # Outcomes
//!
//! How a solve ends is a [`FilterStatus`]: `Optimal` when every row and the bounds are met;
//! else the least-violating input, `min 10⁴ Σ σ_i² + |u − u_ref|²` over `(u, σ)` s.t.
//! `lhs_i · u + σ_i >= rhs_i`, `σ >= 0`, `u` within the bounds (`u_ref` the nominal input,
//! or 0 for the CLF-CBF-QP, the CLF dropped), reported `Relaxed` with the total violation
//! `Σ max(0, rhs_i − lhs_i · u)`; `Infeasible` only if that fails too, with `u_ref` clamped.
//! A wrong length or a NaN is a [`SpaceError`].

use nalgebra::{Matrix3, Matrix3x6, Vector3, Vector6};

use super::distance::{signed_distance, signed_distance_posed};
use super::model::SpaceModel;
use super::polyhedron::ConvexPolyhedron;
use super::pose::Pose;
use crate::cbf::{Against, CbfParams, ParamError};
use crate::controller::{wrap_angle, FilterStatus};
use crate::distance::{SdError, SdOptions};
use crate::model::ModelError;
use crate::qp::{DenseQp, QpStatus};

/// The weight of the violations against the distance to the reference input in the
/// least-violation fallback.
const LEAST_VIOLATION_WEIGHT: f64 = 1e4;

/// Slack added to the far-pair threshold against rounding in the sphere bound.
const SKIP_MARGIN: f64 = 1e-9;

/// The shapes the barriers are computed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SpaceGeometry {
    /// The exact polyhedra (the paper's method).
    #[default]
    Polyhedra,
    /// Each body replaced by its bounding sphere about its centroid: the usual,
    /// conservative CBF, `sd = |c_r − c_o| − ρ_r − ρ_o`, kept for comparison.
    Spheres,
}

/// Parameters of the barriers and their constraints. Every field has a default.
#[derive(Debug, Clone, PartialEq)]
pub struct SpaceParams {
    /// Gain `γ` of the first-order constraint, `α(h) = γ h`. Default 1.
    pub gamma: f64,
    /// Safety margin `d_safe >= 0`, metres. Default 0.
    pub d_safe: f64,
    /// Right-hand side `ε >= 0` of the CBF constraint. Default 0.
    pub epsilon: f64,
    /// First class-K gain of the high-order CBF (second-order model). Default 1.
    pub alpha1: f64,
    /// Second class-K gain of the high-order CBF. Default 2.
    pub alpha2: f64,
    /// Lower input bounds; `None` takes [`SpaceModel::default_bounds`].
    pub u_min: Option<Vec<f64>>,
    /// Upper input bounds; `None` takes [`SpaceModel::default_bounds`].
    pub u_max: Option<Vec<f64>>,
    /// Exact polyhedra or bounding spheres. Default polyhedra.
    pub geometry: SpaceGeometry,
    /// Leave out pairs that provably cannot constrain this tick (see the module doc).
    /// Default true.
    pub skip_far: bool,
    /// The yaw probe `δ`, radians, of the secant rows at sd's yaw kinks (see the module
    /// doc); 0 takes the analytic gradient alone. Default 0.03.
    pub yaw_probe: f64,
}

impl Default for SpaceParams {
    fn default() -> Self {
        Self {
            gamma: 1.0,
            d_safe: 0.0,
            epsilon: 0.0,
            alpha1: 1.0,
            alpha2: 2.0,
            u_min: None,
            u_max: None,
            geometry: SpaceGeometry::Polyhedra,
            skip_far: true,
            yaw_probe: 0.03,
        }
    }
}

impl SpaceParams {
    /// `(u_min, u_max)` in force for `model`: the given ones or the model's defaults.
    pub fn bounds(&self, model: SpaceModel) -> (Vec<f64>, Vec<f64>) {
        let (lo, hi) = model.default_bounds();
        (
            self.u_min.clone().unwrap_or(lo),
            self.u_max.clone().unwrap_or(hi),
        )
    }

    /// Checks every field for `model`, naming the first bad one, and returns the bounds
    /// in force.
    pub fn validate(&self, model: SpaceModel) -> Result<(Vec<f64>, Vec<f64>), ParamError> {
        CbfParams::check_gain("gamma", self.gamma)?;
        CbfParams::check_margin("d_safe", self.d_safe)?;
        CbfParams::check_margin("epsilon", self.epsilon)?;
        CbfParams::check_gain("alpha1", self.alpha1)?;
        CbfParams::check_gain("alpha2", self.alpha2)?;
        let ok = (0.0..=std::f64::consts::FRAC_PI_4).contains(&self.yaw_probe);
        ParamError::check(
            "yaw_probe",
            self.yaw_probe,
            ok,
            "must be >= 0 and at most π/4",
        )?;
        let (lo, hi) = self.bounds(model);
        model.check_input("u_min", &lo)?;
        model.check_input("u_max", &hi)?;
        if let Some(index) = (0..lo.len()).find(|&k| lo[k] > hi[k]) {
            return Err(ParamError::EmptyBounds {
                index,
                lo: lo[index],
                hi: hi[index],
            });
        }
        Ok((lo, hi))
    }
}

/// Why a filter could not be computed (an outcome, infeasible included, is a
/// [`FilterStatus`], not an error).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpaceError {
    /// A state or input of the wrong length, or not finite.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A parameter out of range.
    #[error(transparent)]
    Params(#[from] ParamError),
    /// A signed-distance query failed.
    #[error(transparent)]
    Distance(#[from] SdError),
    /// A combination this filter does not handle.
    #[error("unsupported: {0}")]
    Unsupported(&'static str),
    /// A scenario that cannot be run.
    #[error("robot {robot}: {reason}")]
    Scenario {
        /// The robot's index.
        robot: usize,
        /// What is wrong.
        reason: String,
    },
}

/// A constraint `lhs · u >= rhs` on the input.
#[derive(Debug, Clone, PartialEq)]
pub struct SpaceRow {
    /// Coefficients, one per input.
    pub lhs: Vec<f64>,
    /// Right-hand side.
    pub rhs: f64,
}

impl SpaceRow {
    /// `max(0, rhs − lhs · u)`.
    pub fn violation(&self, u: &[f64]) -> f64 {
        let lhs: f64 = self.lhs.iter().zip(u).map(|(a, b)| a * b).sum();
        (self.rhs - lhs).max(0.0)
    }
}

/// The high-order barrier's `ψ1` and its state gradient (second-order model).
#[derive(Debug, Clone, PartialEq)]
pub struct HighOrder {
    /// `ψ1 = L_f h + α1 h`.
    pub psi1: f64,
    /// `∂ψ1/∂x`, one entry per state.
    pub grad_x: Vec<f64>,
}

/// One barrier: what it keeps the robot off, its value, gradient and rows.
#[derive(Debug, Clone, PartialEq)]
pub struct SpaceBarrier {
    /// The obstacle's or peer's index.
    pub obstacle: Against,
    /// `h = sd − d_safe` (peers: the same, on the two robots).
    pub h: f64,
    /// `∂h/∂x`, one entry per state.
    pub grad_x: Vec<f64>,
    /// `ψ1` and its gradient, for the high-order barrier.
    pub high_order: Option<HighOrder>,
    /// The constraint rows imposed: the CBF row, then (high order) the yaw row.
    pub rows: Vec<SpaceRow>,
}

/// The outcome of one control step.
#[derive(Debug, Clone, PartialEq)]
pub struct SpaceStep {
    /// The input to apply, within the bounds.
    pub u: Vec<f64>,
    /// How the QP ended.
    pub status: FilterStatus,
    /// Every barrier evaluated.
    pub barriers: Vec<SpaceBarrier>,
    /// How many pairs were left out as provably far.
    pub skipped: usize,
}

/// Another robot, seen by the one filtering.
#[derive(Debug, Clone, Copy)]
pub struct SpacePeer<'a> {
    /// Its shape, body frame.
    pub shape: &'a ConvexPolyhedron,
    /// Its pose.
    pub pose: Pose,
    /// The twist `(ṗ, ω)` (world frame) of its motion that its own filter does not choose:
    /// zero for a velocity-controlled robot that filters its half.
    pub velocity: Vector6<f64>,
}

/// A quadratic CLF for [`clf_cbf_qp`] (paper eq. 18).
///
/// `V = |e_p|² + w_ψ e_ψ²` with `e_p = p − p_goal` for the first-order models, and
/// `e_p = v + λ (p − p_goal)` for the second-order one (a CLF on the velocity that drives
/// the position home at rate `λ` once `e_p = 0`); `e_ψ` is the wrapped yaw error (not for
/// the single integrator). Imposed as `L_f V + L_g V u + c V <= δ`, with cost
/// `uᵀu + p δ²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpaceClf {
    /// Convergence rate `c > 0`. Default 1.
    pub c: f64,
    /// Penalty `p > 0` of the slack. Default 10.
    pub penalty: f64,
    /// Weight `w_ψ >= 0` of the yaw error. Default 0.1.
    pub yaw_weight: f64,
    /// Rate `λ > 0` of the second-order model's position error. Default 1.
    pub lambda: f64,
}

impl Default for SpaceClf {
    fn default() -> Self {
        Self {
            c: 1.0,
            penalty: 10.0,
            yaw_weight: 0.1,
            lambda: 1.0,
        }
    }
}

impl SpaceClf {
    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), ParamError> {
        CbfParams::check_gain("c", self.c)?;
        CbfParams::check_gain("penalty", self.penalty)?;
        CbfParams::check_margin("yaw_weight", self.yaw_weight)?;
        CbfParams::check_gain("lambda", self.lambda)?;
        Ok(())
    }
}

/// The safety filter against fixed obstacles (world frame):
/// `min |u − u_nom|²` s.t. every barrier's rows and the input bounds.
pub fn filter(
    model: SpaceModel,
    shape: &ConvexPolyhedron,
    x: &[f64],
    u_nom: &[f64],
    obstacles: &[ConvexPolyhedron],
    params: &SpaceParams,
) -> Result<SpaceStep, SpaceError> {
    filter_among(model, shape, x, u_nom, obstacles, &[], params)
}

/// [`filter`] among fixed obstacles and peer robots, each peer's constraint shared half
/// each (see the module doc). Peers are first order: the second-order model with peers is
/// [`SpaceError::Unsupported`].
pub fn filter_among(
    model: SpaceModel,
    shape: &ConvexPolyhedron,
    x: &[f64],
    u_nom: &[f64],
    obstacles: &[ConvexPolyhedron],
    peers: &[SpacePeer<'_>],
    params: &SpaceParams,
) -> Result<SpaceStep, SpaceError> {
    model.check_input("u_nom", u_nom)?;
    let bounds = params.validate(model)?;
    let (barriers, skipped) = barriers_within(model, shape, x, obstacles, peers, params, &bounds)?;
    let (lo, hi) = bounds;
    let m = model.input_dim();
    let mut qp = DenseQp::new(m);
    for j in 0..m {
        qp.p[(j, j)] = 2.0;
        qp.q[j] = -2.0 * u_nom[j];
    }
    push_rows(&mut qp, &barriers);
    qp.lo.copy_from_slice(&lo);
    qp.hi.copy_from_slice(&hi);
    let (u, status) = solve_or_relax(&qp, m, &barriers, &lo, &hi, u_nom);
    Ok(SpaceStep {
        u: within(u, &lo, &hi),
        status,
        barriers,
        skipped,
    })
}

/// The CLF-CBF-QP (paper eq. 18) towards `goal` (a state; its velocity entries are not
/// read): `min uᵀu + p δ²` over `(u, δ)` s.t. the CLF row of [`SpaceClf`], every barrier's
/// rows against `obstacles`, and the input bounds.
pub fn clf_cbf_qp(
    model: SpaceModel,
    shape: &ConvexPolyhedron,
    x: &[f64],
    goal: &[f64],
    obstacles: &[ConvexPolyhedron],
    params: &SpaceParams,
    clf: &SpaceClf,
) -> Result<SpaceStep, SpaceError> {
    clf_cbf_qp_among(model, shape, x, goal, obstacles, &[], params, clf)
}

/// [`clf_cbf_qp`] among peers too, their rows shared as in [`filter_among`].
// The arguments are `filter_among`'s and the CLF's: bundling them would hide nothing.
#[allow(clippy::too_many_arguments)]
pub fn clf_cbf_qp_among(
    model: SpaceModel,
    shape: &ConvexPolyhedron,
    x: &[f64],
    goal: &[f64],
    obstacles: &[ConvexPolyhedron],
    peers: &[SpacePeer<'_>],
    params: &SpaceParams,
    clf: &SpaceClf,
) -> Result<SpaceStep, SpaceError> {
    model.check("goal", goal, model.state_dim())?;
    clf.validate()?;
    let bounds = params.validate(model)?;
    let (barriers, skipped) = barriers_within(model, shape, x, obstacles, peers, params, &bounds)?;
    let (lo, hi) = bounds;
    let m = model.input_dim();
    let mut qp = DenseQp::new(m + 1);
    for j in 0..m {
        qp.p[(j, j)] = 2.0;
    }
    qp.p[(m, m)] = 2.0 * clf.penalty;
    let (v, lf_v, lg_v) = clf_terms(model, x, goal, clf);
    // L_f V + L_g V u + c V <= δ  ⇔  L_g V u − δ <= −L_f V − c V.
    let row = qp.rows.push_zeroed(-lf_v - clf.c * v);
    row[..m].copy_from_slice(&lg_v);
    row[m] = -1.0;
    push_rows(&mut qp, &barriers);
    qp.lo[..m].copy_from_slice(&lo);
    qp.hi[..m].copy_from_slice(&hi);
    let zero = vec![0.0; m];
    let solution = qp.solve();
    let (u, status) = if solution.status == QpStatus::Solved {
        (solution.x.as_slice()[..m].to_vec(), FilterStatus::Optimal)
    } else {
        least_violation(m, &barriers, &lo, &hi, &zero)
    };
    Ok(SpaceStep {
        u: within(u, &lo, &hi),
        status,
        barriers,
        skipped,
    })
}

/// `(V, L_f V, L_g V)` of the CLF of [`SpaceClf`] at `x`.
fn clf_terms(model: SpaceModel, x: &[f64], goal: &[f64], clf: &SpaceClf) -> (f64, f64, Vec<f64>) {
    let dp = Vector3::new(x[0] - goal[0], x[1] - goal[1], x[2] - goal[2]);
    let yaw = if model.has_yaw() {
        wrap_angle(x[3] - goal[3])
    } else {
        0.0
    };
    let w = clf.yaw_weight;
    match model {
        SpaceModel::SingleIntegrator => (dp.norm_squared(), 0.0, (2.0 * dp).as_slice().to_vec()),
        SpaceModel::MultirotorVelocity => (
            dp.norm_squared() + w * yaw * yaw,
            0.0,
            vec![2.0 * dp.x, 2.0 * dp.y, 2.0 * dp.z, 2.0 * w * yaw],
        ),
        SpaceModel::MultirotorAcceleration => {
            let vel = model.position_drift(x);
            let e = vel + clf.lambda * dp;
            // ė = a + λ v: L_f V = 2 e · λ v, L_g V = (2 e, 2 w e_ψ).
            (
                e.norm_squared() + w * yaw * yaw,
                2.0 * clf.lambda * e.dot(&vel),
                vec![2.0 * e.x, 2.0 * e.y, 2.0 * e.z, 2.0 * w * yaw],
            )
        }
    }
}

/// Adds every barrier row `lhs · u >= rhs` as `−lhs · u <= −rhs` over the first
/// `lhs.len()` variables (the input; a slack after it gets 0).
fn push_rows(qp: &mut DenseQp, barriers: &[SpaceBarrier]) {
    let count = barriers.iter().map(|b| b.rows.len()).sum::<usize>();
    qp.rows.reserve(count);
    for r in barriers.iter().flat_map(|b| &b.rows) {
        let row = qp.rows.push_zeroed(-r.rhs);
        for (c, l) in row.iter_mut().zip(&r.lhs) {
            *c = -l;
        }
    }
}

fn solve_or_relax(
    qp: &DenseQp,
    m: usize,
    barriers: &[SpaceBarrier],
    lo: &[f64],
    hi: &[f64],
    u_ref: &[f64],
) -> (Vec<f64>, FilterStatus) {
    let solution = qp.solve();
    if solution.status == QpStatus::Solved {
        return (solution.x.as_slice()[..m].to_vec(), FilterStatus::Optimal);
    }
    least_violation(m, barriers, lo, hi, u_ref)
}

/// The fallback of the module doc: `min M Σ σ_i² + |u − u_ref|²` over `(u, σ)`.
fn least_violation(
    m: usize,
    barriers: &[SpaceBarrier],
    lo: &[f64],
    hi: &[f64],
    u_ref: &[f64],
) -> (Vec<f64>, FilterStatus) {
    let rows: Vec<&SpaceRow> = barriers.iter().flat_map(|b| &b.rows).collect();
    let k = rows.len();
    let mut qp = DenseQp::new(m + k);
    for (j, r) in u_ref.iter().enumerate() {
        qp.p[(j, j)] = 2.0;
        qp.q[j] = -2.0 * r;
    }
    for (i, r) in rows.iter().enumerate() {
        qp.p[(m + i, m + i)] = 2.0 * LEAST_VIOLATION_WEIGHT;
        qp.lo[m + i] = 0.0;
        let row = qp.rows.push_zeroed(-r.rhs);
        for (c, l) in row[..m].iter_mut().zip(&r.lhs) {
            *c = -l;
        }
        row[m + i] = -1.0;
    }
    qp.lo[..m].copy_from_slice(lo);
    qp.hi[..m].copy_from_slice(hi);
    let solution = qp.solve();
    if solution.status == QpStatus::Solved {
        let u = solution.x.as_slice()[..m].to_vec();
        let violation = rows.iter().map(|r| r.violation(&u)).sum();
        (u, FilterStatus::Relaxed { violation })
    } else {
        let u = (0..m).map(|j| u_ref[j].clamp(lo[j], hi[j])).collect();
        (u, FilterStatus::Infeasible)
    }
}

/// A sphere: its centre (in whichever frame the caller says) and radius.
#[derive(Debug, Clone, Copy)]
struct Sphere {
    centre: Vector3<f64>,
    radius: f64,
}

/// The bounding sphere of `shape` about its centroid, in its own frame.
fn centroid_sphere(shape: &ConvexPolyhedron) -> Sphere {
    let c = shape.centroid();
    let radius = shape
        .vertices()
        .iter()
        .map(|v| (v - c).norm())
        .fold(0.0, f64::max);
    Sphere {
        centre: c.coords,
        radius,
    }
}

/// [`centroid_sphere`] of `shape` placed at `pose`, world frame, with the centre's arm
/// `R c` about the body origin.
fn placed_sphere(shape: &ConvexPolyhedron, pose: &Pose) -> (Sphere, Vector3<f64>) {
    let s = centroid_sphere(shape);
    let arm = pose.rotation * s.centre;
    (
        Sphere {
            centre: pose.position + arm,
            radius: s.radius,
        },
        arm,
    )
}

/// `sd`, `∂sd/∂q` and `∂n/∂q` of one robot–obstacle pair.
struct PairSd {
    sd: f64,
    grad: Vector6<f64>,
    normal_dq: Matrix3x6<f64>,
}

/// The spheres' `sd = |c_r − c_o| − ρ_r − ρ_o`: `n = (c_r − c_o)/d`,
/// `∂sd/∂q = (n, a × n)` (`δc_r = δp + ω × a`), `∂n/∂q = (I − n nᵀ)/d [I, −[a]×]`. At
/// `d = 0` the normal is taken as `+z` with no derivative.
fn spheres_sd(robot: &Sphere, arm: &Vector3<f64>, other: &Sphere) -> PairSd {
    let d = robot.centre - other.centre;
    let dist = d.norm();
    let sd = dist - robot.radius - other.radius;
    if dist == 0.0 {
        let n = Vector3::z();
        let mut grad = Vector6::zeros();
        grad.fixed_rows_mut::<3>(0).copy_from(&n);
        grad.fixed_rows_mut::<3>(3).copy_from(&arm.cross(&n));
        return PairSd {
            sd,
            grad,
            normal_dq: Matrix3x6::zeros(),
        };
    }
    let n = d / dist;
    let mut grad = Vector6::zeros();
    grad.fixed_rows_mut::<3>(0).copy_from(&n);
    grad.fixed_rows_mut::<3>(3).copy_from(&arm.cross(&n));
    let proj = (Matrix3::identity() - n * n.transpose()) / dist;
    let mut normal_dq = Matrix3x6::zeros();
    normal_dq.fixed_columns_mut::<3>(0).copy_from(&proj);
    normal_dq
        .fixed_columns_mut::<3>(3)
        .copy_from(&(-proj * arm.cross_matrix()));
    PairSd {
        sd,
        grad,
        normal_dq,
    }
}

/// The barriers of `shape` at state `x` against every obstacle and peer (those not left
/// out as far), and how many were left out. The front door for tests and for callers that
/// build their own QP.
pub fn space_barriers(
    model: SpaceModel,
    shape: &ConvexPolyhedron,
    x: &[f64],
    obstacles: &[ConvexPolyhedron],
    peers: &[SpacePeer<'_>],
    params: &SpaceParams,
) -> Result<(Vec<SpaceBarrier>, usize), SpaceError> {
    let bounds = params.validate(model)?;
    barriers_within(model, shape, x, obstacles, peers, params, &bounds)
}

/// [`space_barriers`] with `params` already validated, `(lo, hi)` the bounds in force.
fn barriers_within(
    model: SpaceModel,
    shape: &ConvexPolyhedron,
    x: &[f64],
    obstacles: &[ConvexPolyhedron],
    peers: &[SpacePeer<'_>],
    params: &SpaceParams,
    (lo, hi): &(Vec<f64>, Vec<f64>),
) -> Result<(Vec<SpaceBarrier>, usize), SpaceError> {
    model.check_state(x)?;
    let high_order = model == SpaceModel::MultirotorAcceleration;
    if high_order && !peers.is_empty() {
        return Err(SpaceError::Unsupported(
            "peers with the multirotor_acceleration model (first-order peer rows only)",
        ));
    }
    for (k, p) in peers.iter().enumerate() {
        let q = p.pose.to_array();
        if q.iter().chain(p.velocity.iter()).any(|c| !c.is_finite()) {
            return Err(SpaceError::Scenario {
                robot: k,
                reason: "a peer's pose or velocity is not finite".to_owned(),
            });
        }
    }
    let pose = model.pose(x);
    let jac = model.pose_jacobian(x);
    let f = model.f(x);
    let g = model.g(x);
    let (robot_sphere, arm) = placed_sphere(shape, &pose);
    let r = shape.radius();
    // The far test's `s_p + r s_ω` (module doc, step 2).
    let largest = |k: usize| lo[k].abs().max(hi[k].abs());
    let s_p = Vector3::new(largest(0), largest(1), largest(2)).norm();
    let s_w = if model.has_yaw() { largest(3) } else { 0.0 };
    let closing = s_p + r * s_w;
    let skip = params.skip_far && !high_order;
    let probe = model == SpaceModel::MultirotorVelocity
        && params.geometry == SpaceGeometry::Polyhedra
        && params.yaw_probe > 0.0;
    let threshold = |extra: f64| (params.epsilon + extra) / params.gamma + SKIP_MARGIN;
    let mut out = Vec::with_capacity(obstacles.len() + peers.len());
    let mut skipped = 0;
    for (k, obstacle) in obstacles.iter().enumerate() {
        let other = centroid_sphere(obstacle);
        let lb = spheres_sd(&robot_sphere, &arm, &other).sd;
        if skip && lb - params.d_safe > threshold(closing) {
            skipped += 1;
            continue;
        }
        let pair = match params.geometry {
            SpaceGeometry::Spheres => spheres_sd(&robot_sphere, &arm, &other),
            SpaceGeometry::Polyhedra => {
                let s = signed_distance(shape, &pose, obstacle, &SdOptions::default())?;
                PairSd {
                    sd: s.sd,
                    grad: s.grad,
                    normal_dq: s.normal_dq,
                }
            }
        };
        let h = pair.sd - params.d_safe;
        let grad_x = jac.tr_mul(&pair.grad);
        let lg_h = g.tr_mul(&grad_x);
        let lf_h = grad_x.dot(&f);
        let slopes = if probe {
            yaw_slopes(shape, &pose, obstacle, pair.sd, params.yaw_probe)?
        } else {
            Vec::new()
        };
        let barrier = if high_order {
            let vel = model.position_drift(x);
            let n = pair.grad.fixed_rows::<3>(0).into_owned();
            let psi1 = n.dot(&vel) + params.alpha1 * h;
            let dn_dx = pair.normal_dq * &jac;
            let mut dpsi = dn_dx.tr_mul(&vel) + params.alpha1 * &grad_x;
            for c in 0..3 {
                dpsi[4 + c] += n[c];
            }
            let lg_psi = g.tr_mul(&dpsi);
            let lf_psi = dpsi.dot(&f);
            let rows = vec![
                SpaceRow {
                    lhs: lg_psi.as_slice().to_vec(),
                    rhs: params.epsilon - params.alpha2 * psi1 - lf_psi,
                },
                SpaceRow {
                    lhs: lg_h.as_slice().to_vec(),
                    rhs: (params.epsilon / params.alpha2 - psi1).min(0.0),
                },
            ];
            SpaceBarrier {
                obstacle: Against::Obstacle(k),
                h,
                grad_x: grad_x.as_slice().to_vec(),
                high_order: Some(HighOrder {
                    psi1,
                    grad_x: dpsi.as_slice().to_vec(),
                }),
                rows,
            }
        } else {
            SpaceBarrier {
                obstacle: Against::Obstacle(k),
                h,
                grad_x: grad_x.as_slice().to_vec(),
                high_order: None,
                rows: first_order_rows(
                    lg_h.as_slice(),
                    params.epsilon - params.gamma * h - lf_h,
                    &slopes,
                ),
            }
        };
        out.push(barrier);
    }
    for (k, peer) in peers.iter().enumerate() {
        let (other, other_arm) = placed_sphere(peer.shape, &peer.pose);
        let lb = spheres_sd(&robot_sphere, &arm, &other).sd;
        let t_p = peer.velocity.fixed_rows::<3>(0).norm();
        let t_w = peer.velocity.fixed_rows::<3>(3).norm();
        let peer_closing = 2.0 * (closing + t_p + peer.shape.radius() * t_w);
        if skip && lb - params.d_safe > threshold(peer_closing) {
            skipped += 1;
            continue;
        }
        let still = peer.velocity == Vector6::zeros();
        let (sd, grad, grad_other, slopes) = match params.geometry {
            SpaceGeometry::Spheres => {
                let mine = spheres_sd(&robot_sphere, &arm, &other);
                let theirs = spheres_sd(&other, &other_arm, &robot_sphere);
                (mine.sd, mine.grad, theirs.grad, Vec::new())
            }
            SpaceGeometry::Polyhedra => {
                let world = peer.shape.transformed(&peer.pose);
                // The peer's side is needed only for its twist.
                let (sd, grad, grad_other) = if still {
                    let s = signed_distance(shape, &pose, &world, &SdOptions::default())?;
                    (s.sd, s.grad, Vector6::zeros())
                } else {
                    let s = signed_distance_posed(
                        shape,
                        &pose,
                        peer.shape,
                        &peer.pose,
                        &SdOptions::default(),
                    )?;
                    (s.sd, s.grad, s.grad_other)
                };
                let slopes = if probe {
                    yaw_slopes(shape, &pose, &world, sd, params.yaw_probe)?
                } else {
                    Vec::new()
                };
                (sd, grad, grad_other, slopes)
            }
        };
        let h = sd - params.d_safe;
        let grad_x = jac.tr_mul(&grad);
        let lg_h = g.tr_mul(&grad_x);
        let drift = grad_x.dot(&f) + grad_other.dot(&peer.velocity);
        out.push(SpaceBarrier {
            obstacle: Against::Peer(k),
            h,
            grad_x: grad_x.as_slice().to_vec(),
            high_order: None,
            rows: first_order_rows(
                lg_h.as_slice(),
                0.5 * (params.epsilon - params.gamma * h) - drift,
                &slopes,
            ),
        });
    }
    Ok((out, skipped))
}

/// The secant slopes `[s₊, s₋]` of sd in the yaw over `±probe` (module doc, yaw kinks).
fn yaw_slopes(
    shape: &ConvexPolyhedron,
    pose: &Pose,
    obstacle: &ConvexPolyhedron,
    sd: f64,
    probe: f64,
) -> Result<Vec<f64>, SdError> {
    let turned = |angle: f64| {
        let at = pose.perturbed(&Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, angle));
        signed_distance(shape, &at, obstacle, &SdOptions::default()).map(|s| s.sd)
    };
    let plus = turned(probe)?;
    let minus = turned(-probe)?;
    Ok(vec![(plus - sd) / probe, (sd - minus) / probe])
}

/// The first-order row `lhs · u >= rhs`, or with `slopes`, one copy per slope with the yaw
/// rate's coefficient (input 3 of the multirotor velocity model) replaced by it.
fn first_order_rows(lhs: &[f64], rhs: f64, slopes: &[f64]) -> Vec<SpaceRow> {
    if slopes.is_empty() {
        return vec![SpaceRow {
            lhs: lhs.to_vec(),
            rhs,
        }];
    }
    slopes
        .iter()
        .map(|&s| {
            let mut lhs = lhs.to_vec();
            lhs[3] = s;
            SpaceRow { lhs, rhs }
        })
        .collect()
}

/// `u` held to its bounds exactly: a solver meets them to its tolerance (Clarabel's is
/// about 1e-8), an actuator cannot go past them.
fn within(mut u: Vec<f64>, lo: &[f64], hi: &[f64]) -> Vec<f64> {
    for ((v, &l), &h) in u.iter_mut().zip(lo).zip(hi) {
        *v = v.clamp(l, h);
    }
    u
}
