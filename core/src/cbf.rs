//! Control barrier functions `h_i(x) = sd(R(x), O_i) − d_safe` (paper eq. 14) and their
//! constraints `L_f h + L_g h u + γ h >= ε` (eq. 3, 18), one per (robot part, obstacle
//! part) pair (Remarks 1–2).

use nalgebra::{DVector, Matrix2, Matrix2x3, Vector2, Vector3};

use crate::configuration_obstacle::{Feature, FeatureKind};
use crate::distance::{signed_distance_placed, ActiveSet, SdError, SdOptions};
use crate::model::{Model, ModelError};
use crate::polygon::ConvexPolygon;
use crate::pose::{perp, PlacedRobot};

/// Which safety constraint is imposed for each barrier.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum CbfOrder {
    /// The paper's constraint `L_f h + L_g h u + γ h >= ε`.
    #[default]
    FirstOrder,
    /// A high-order CBF (Xiao & Belta): `ψ1 = L_f h + α1 h`, imposed as
    /// `L_f ψ1 + L_g ψ1 u + α2 ψ1 >= ε`. For the paper's unicycle `ψ1` depends on the
    /// speed `v`, so the acceleration `a` enters the constraint and the robot can brake.
    /// `∂ψ1/∂x` is analytic: it needs the `(x, y)` rows of the Hessian of `sd`, which
    /// are the pose Jacobian of its normal ([`crate::SignedDistance::normal_dq`]).
    HighOrder {
        /// Gain of the first class-K function.
        alpha1: f64,
        /// Gain of the second class-K function.
        alpha2: f64,
    },
}

impl CbfOrder {
    /// The order under which `model` is kept safe: first order when the input moves the
    /// pose directly (single integrator, kinematic unicycle); high order (`α1 = 1`,
    /// `α2 = 2`) for the unicycle, whose acceleration does not enter the first-order
    /// constraint, so that it can brake.
    pub fn safe_default(model: Model) -> CbfOrder {
        match model {
            Model::SingleIntegrator | Model::KinematicUnicycle => CbfOrder::FirstOrder,
            Model::Unicycle => CbfOrder::HighOrder {
                alpha1: 1.0,
                alpha2: 2.0,
            },
        }
    }
}

/// The shapes the barriers are computed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Geometry {
    /// The exact polygons (the paper's method).
    #[default]
    Polygons,
    /// Each polygon replaced by its bounding circle about its centroid: the usual,
    /// conservative CBF, kept for comparison.
    Circles,
}

/// Parameters of the barriers and their constraints. Every field has a default.
#[derive(Debug, Clone, PartialEq)]
pub struct CbfParams {
    /// Gain `γ` of the linear class-K function, `α(h) = γ h`. Default 1.
    pub gamma: f64,
    /// Safety margin `d_safe >= 0`, metres. Default 0.
    pub d_safe: f64,
    /// Right-hand side `ε >= 0` of the CBF constraint. Default 0.
    pub epsilon: f64,
    /// Lower input bounds; `None` takes the model's defaults.
    pub u_min: Option<Vec<f64>>,
    /// Upper input bounds; `None` takes the model's defaults.
    pub u_max: Option<Vec<f64>>,
    /// First- or high-order constraint. Default first order.
    pub order: CbfOrder,
    /// Exact polygons or bounding circles. Default polygons.
    pub geometry: Geometry,
    /// Skip pairs that provably cannot constrain this tick (see [`barriers`]). Default true.
    pub skip_far: bool,
}

impl Default for CbfParams {
    fn default() -> Self {
        Self {
            gamma: 1.0,
            d_safe: 0.0,
            epsilon: 0.0,
            u_min: None,
            u_max: None,
            order: CbfOrder::FirstOrder,
            geometry: Geometry::Polygons,
            skip_far: true,
        }
    }
}

/// A parameter out of its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// A scalar parameter outside its range.
    #[error("{field} = {value} is out of range: {rule}")]
    OutOfRange {
        /// The parameter's name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must satisfy.
        rule: &'static str,
    },
    /// A bound vector of the wrong size or with a NaN.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// `u_min[k] > u_max[k]`.
    #[error("u_min[{index}] = {lo} is above u_max[{index}] = {hi}")]
    EmptyBounds {
        /// The input.
        index: usize,
        /// Its lower bound.
        lo: f64,
        /// Its upper bound.
        hi: f64,
    },
}

impl CbfParams {
    /// Checks every field, naming the first bad one.
    pub fn validate(&self, model: Model) -> Result<(), ParamError> {
        let check = |field, value: f64, ok: bool, rule| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(ParamError::OutOfRange { field, value, rule })
            }
        };
        check("gamma", self.gamma, self.gamma > 0.0, "must be > 0")?;
        check("d_safe", self.d_safe, self.d_safe >= 0.0, "must be >= 0")?;
        check("epsilon", self.epsilon, self.epsilon >= 0.0, "must be >= 0")?;
        if let CbfOrder::HighOrder { alpha1, alpha2 } = self.order {
            check("alpha1", alpha1, alpha1 > 0.0, "must be > 0")?;
            check("alpha2", alpha2, alpha2 > 0.0, "must be > 0")?;
        }
        let (lo, hi) = self.bounds(model);
        model.check("u_min", lo, model.input_dim())?;
        model.check("u_max", hi, model.input_dim())?;
        for (index, (&lo, &hi)) in lo.iter().zip(hi).enumerate() {
            if lo > hi {
                return Err(ParamError::EmptyBounds { index, lo, hi });
            }
        }
        Ok(())
    }

    /// The input bounds in force: the given ones, or the model's defaults.
    pub fn bounds(&self, model: Model) -> (&[f64], &[f64]) {
        let (lo, hi) = model.bound_slices();
        (
            self.u_min.as_deref().unwrap_or(lo),
            self.u_max.as_deref().unwrap_or(hi),
        )
    }
}

/// One barrier `h = sd − d_safe` and its safety constraint `lhs · u >= rhs`.
#[derive(Debug, Clone, PartialEq)]
pub struct Barrier {
    /// Index of the obstacle part.
    pub obstacle: usize,
    /// Index of the robot part.
    pub robot_part: usize,
    /// Signed distance of the pair.
    pub sd: f64,
    /// `h = sd − d_safe`.
    pub h: f64,
    /// `∂h/∂x`, one entry per state.
    pub grad: DVector<f64>,
    /// `L_f h = ∂h/∂x · f(x)`.
    pub lf_h: f64,
    /// `L_g h = ∂h/∂x · g(x)`, one entry per input.
    pub lg_h: DVector<f64>,
    /// Critical point `z*` in M_D-space.
    pub z_star: Vector2<f64>,
    /// Coefficients of `u` in the constraint.
    pub lhs: DVector<f64>,
    /// Right-hand side of the constraint.
    pub rhs: f64,
    /// `None` for the pair's own barrier. Where the pair's closest features are an edge
    /// and a vertex, sd is the least gap between the edge's line and the other polygon's
    /// vertices; as the robot turns another vertex can take over, and sd has a kink
    /// there that one gradient cannot see. `Some(k)` is the barrier of the gap to such
    /// a neighbouring vertex `k` (the robot's for an obstacle edge, the obstacle's for a
    /// robot edge), imposed too unless it holds for every input in the bounds.
    pub support: Option<usize>,
    /// High order only, when some input acts on h directly (the unicycle's turn rate
    /// swings the robot's shape): the row `L_g h u >= min(0, ε / α2 − ψ1)`.
    /// `ψ1 = L_f h + α1 h` leaves that term out, so `ψ1 >= 0` alone would let a robot at
    /// rest turn its corner into a shelf. Where the drift leaves room (`ψ1 >= ε / α2`,
    /// where the high-order row keeps ψ1), the row is `ḣ + α1 h >= ε / α2`; where it
    /// does not, the turn may not make it worse while the high-order row brakes. Either
    /// way, not turning satisfies it.
    pub turn: Option<(DVector<f64>, f64)>,
}

impl Barrier {
    /// How much `u` violates this barrier's constraint (0 when satisfied).
    pub fn violation(&self, u: &[f64]) -> f64 {
        self.rows()
            .map(|(lhs, rhs)| (rhs - lhs.iter().zip(u).map(|(a, b)| a * b).sum::<f64>()).max(0.0))
            .sum()
    }

    /// The constraint rows `lhs · u >= rhs`: the barrier's, then [`turn`](Self::turn)'s.
    pub fn rows(&self) -> impl Iterator<Item = (&DVector<f64>, f64)> {
        std::iter::once((&self.lhs, self.rhs)).chain(self.turn.as_ref().map(|(l, r)| (l, *r)))
    }
}

/// `sd` of one pair, its gradient `∂sd/∂q`, the critical point, and `∂n/∂q` of the unit
/// normal `n = ∂sd/∂(x, y)`.
/// sd, `∂sd/∂q`, `z*`, `∂n/∂q`, and the active facet when the foot of the origin lies on
/// one facet outside the CO.
type PairSd = (
    f64,
    Vector3<f64>,
    Vector2<f64>,
    Matrix2x3<f64>,
    Option<Feature>,
);

fn pair_sd(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
    geometry: Geometry,
) -> Result<PairSd, SdError> {
    match geometry {
        Geometry::Polygons => {
            let s = signed_distance_placed(robot, obstacle, &SdOptions::default())?;
            let facet = match s.active {
                ActiveSet::Facet(f) if s.sd > 0.0 => Some(f),
                _ => None,
            };
            Ok((s.sd, s.grad, s.z_star, s.normal_dq, facet))
        }
        Geometry::Circles => {
            let (cb, rr) = robot.shape.bounding_circle();
            let (co, ro) = obstacle.bounding_circle();
            let (s, c) = robot.pose.theta.sin_cos();
            let arm = Vector2::new(c * cb.x - s * cb.y, s * cb.x + c * cb.y);
            let d = robot.pose.position() + arm - co.coords;
            let dist = d.norm();
            let u = if dist > 0.0 { d / dist } else { Vector2::x() };
            let sd = dist - rr - ro;
            // u = d / |d| with ∂d/∂q = [I | J arm]: ∂u/∂q = (I − u uᵀ) ∂d/∂q / |d|.
            let dd = Matrix2x3::new(1.0, 0.0, -arm.y, 0.0, 1.0, arm.x);
            let du = if dist > 0.0 {
                (Matrix2::identity() - u * u.transpose()) * dd / dist
            } else {
                Matrix2x3::zeros()
            };
            Ok((
                sd,
                Vector3::new(u.x, u.y, u.dot(&perp(&arm))),
                -u * sd,
                du,
                None,
            ))
        }
    }
}

/// Why barriers could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BarrierError {
    /// The state does not fit the model.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A parameter is out of range.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// The signed distance failed.
    #[error(transparent)]
    Sd(#[from] SdError),
}

/// `sd`, `∂sd/∂x`, `z*` and `∂n/∂q` of one pair at a state.
struct Evaluation {
    sd: f64,
    grad: DVector<f64>,
    z_star: Vector2<f64>,
    normal_dq: Matrix2x3<f64>,
}

/// `(∂q/∂x)ᵀ ∂sd/∂q`: the pose is the first entries of the state (x, y, and θ when the
/// model has it), so the product is a copy.
fn state_gradient(model: Model, grad_q: &Vector3<f64>) -> DVector<f64> {
    let mut grad = DVector::zeros(model.state_dim());
    grad[0] = grad_q.x;
    grad[1] = grad_q.y;
    if model != Model::SingleIntegrator {
        grad[2] = grad_q.z;
    }
    grad
}

fn evaluate_placed(
    model: Model,
    placed: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
    geometry: Geometry,
) -> Result<(Evaluation, Option<Feature>), SdError> {
    let (sd, grad_q, z_star, normal_dq, facet) = pair_sd(placed, obstacle, geometry)?;
    let e = Evaluation {
        sd,
        grad: state_gradient(model, &grad_q),
        z_star,
        normal_dq,
    };
    Ok((e, facet))
}

/// The gaps between the line of `facet`'s edge and the other polygon's vertices next to
/// the one that supports it, with their derivatives: `(vertex, gap, |∂gap/∂θ|)`.
///
/// Obstacle edge `e` (outward normal `n`, offset `b`) against robot vertex `w_k = p + R v_k`:
/// the gap `n · w_k − b` has `∂/∂p = n`, `∂/∂θ = n · J R v_k`, and a fixed normal. Robot
/// edge `j` (world normal `m = R m_j`) against obstacle vertex `o_i`: the gap
/// `m · (o_i − w_j)` has `∂/∂p = −m`, `∂/∂θ = J m · (o_i − p)`, and its normal `−m` turns
/// with the robot, `∂(−m)/∂θ = −J m`. Parallel edges merged into one facet have both
/// robot vertices of their robot edge as candidates.
///
/// A gap to an edge's line is what sd becomes if that vertex takes over with its foot
/// on the edge; where the foot would fall beyond the edge's end the gap is stricter
/// than sd, and holds the robot back more than needed (a robot edge's line runs on past
/// a shelf's far corner), which the far-pair test and the box check mostly drop.
fn neighbouring_supports<'a>(
    model: Model,
    placed: &'a PlacedRobot<'_>,
    obstacle: &'a ConvexPolygon,
    facet: Feature,
) -> impl Iterator<Item = (usize, Evaluation, f64)> + 'a {
    let m = placed.shape.len();
    let n_o = obstacle.len();
    let candidates = match facet.kind {
        FeatureKind::ObstacleEdge => [(facet.robot + m - 1) % m, (facet.robot + 1) % m],
        FeatureKind::ParallelEdges => [facet.robot, (facet.robot + 1) % m],
        FeatureKind::RobotEdge => [(facet.obstacle + n_o - 1) % n_o, (facet.obstacle + 1) % n_o],
    };
    candidates.into_iter().map(move |k| {
        let (gap, grad_q, z_star, normal_dq) = match facet.kind {
            FeatureKind::ObstacleEdge | FeatureKind::ParallelEdges => {
                let w = placed.vertices()[k];
                let e = facet.obstacle;
                let n = obstacle.normals()[e];
                let gap = n.dot(&w.coords) - obstacle.offsets()[e];
                let grad_q = Vector3::new(n.x, n.y, n.dot(&perp(&placed.arm(k))));
                (gap, grad_q, -n * gap, Matrix2x3::zeros())
            }
            FeatureKind::RobotEdge => {
                let o = obstacle.vertices()[k];
                let j = facet.robot;
                let mj = placed.normal(j);
                let gap = mj.dot(&(o - placed.vertices()[j]));
                let turn = perp(&mj);
                let grad_q =
                    Vector3::new(-mj.x, -mj.y, turn.dot(&(o.coords - placed.pose.position())));
                let mut normal_dq = Matrix2x3::zeros();
                normal_dq.set_column(2, &-turn);
                (gap, grad_q, mj * gap, normal_dq)
            }
        };
        let lever = grad_q.z.abs();
        let e = Evaluation {
            sd: gap,
            grad: state_gradient(model, &grad_q),
            z_star,
            normal_dq,
        };
        (k, e, lever)
    })
}

/// `∂ψ₁/∂x` of `ψ₁ = L_f h + α₁ h`, from the pair's derivatives:
///
/// `∂ψ₁/∂x = (∂f/∂x)ᵀ ∇h + (∂∇h/∂x)ᵀ f + α₁ ∇h`.
///
/// Of the Hessian `∂∇h/∂x` only the rows that meet a nonzero drift enter. Every model's
/// drift leaves `θ` alone (`θ'` is an input, or the model has no `θ`), so those are the
/// `(x, y)` rows, `∂n/∂x`, which the signed distance provides.
fn psi1_gradient(
    model: Model,
    x: &[f64],
    f: &DVector<f64>,
    e: &Evaluation,
    alpha1: f64,
) -> DVector<f64> {
    let mut d = model.f_jacobian(x).tr_mul(&e.grad) + &e.grad * alpha1;
    let pose_dims = if model == Model::SingleIntegrator {
        2
    } else {
        3
    };
    for j in 0..pose_dims {
        d[j] += f[0] * e.normal_dq[(0, j)] + f[1] * e.normal_dq[(1, j)];
    }
    debug_assert!(
        pose_dims == 2 || f[2] == 0.0,
        "a drift that turns θ needs the θ row of the Hessian"
    );
    d
}

/// The test, for one robot part at state `x`, of whether a pair whose sd is at least `lb`
/// can be skipped: its constraint holds for every input in the bounds.
///
/// First order: once `γ (lb − d_safe)` exceeds `horizon · γ = |p'|max + r |θ'|max + ε` (see
/// [`barriers`]). High order, the unicycle only (other models are never skipped): with `v`
/// the speed, `a`, `ω` the input bounds' largest magnitudes and `r` the robot part's radius
/// about its body origin, `ψ1 = v n·e + α1 h >= α1 h − |v|`, and
/// `ψ1' = a n·e + v (ṅ·e + n·ė) + α1 ḣ` with `|ḣ| <= |v| + r ω` and
/// `|ṅ| <= |v| / sd + max(1, r / sd) ω`: outside the CO the normal turns only at a CO vertex
/// (`∂n/∂p = (I − n nᵀ) / sd`, `|∂n/∂θ| <= r / sd`) or with a robot edge (`|∂n/∂θ| = 1`).
/// So `ψ1' + α2 ψ1 >= ε` for every input once
/// `α2 (α1 (lb − d_safe) − |v|) − a − |v| (|v| / lb + max(1, r / lb) ω + ω) − α1 (|v| + r ω) >= ε`.
fn far_pair_test(
    model: Model,
    x: &[f64],
    (u_min, u_max): (&[f64], &[f64]),
    r: f64,
    horizon: f64,
    params: &CbfParams,
) -> impl Fn(f64) -> bool {
    let largest = |k: usize| u_min[k].abs().max(u_max[k].abs());
    let (omega, accel, v) = if model == Model::Unicycle {
        (largest(0), largest(1), x[3].abs())
    } else {
        (0.0, 0.0, 0.0)
    };
    let (order, d_safe, epsilon) = (params.order, params.d_safe, params.epsilon);
    move |lb: f64| match order {
        CbfOrder::FirstOrder => lb - d_safe > horizon,
        CbfOrder::HighOrder { alpha1, alpha2 } => {
            if model != Model::Unicycle || lb <= 0.0 {
                return false;
            }
            let turn = v / lb + (r / lb).max(1.0) * omega;
            let worst = alpha2 * (alpha1 * (lb - d_safe) - v)
                - accel
                - v * (turn + omega)
                - alpha1 * (v + r * omega);
            // The turn row holds for every input once `ψ1 − r ω >= ε / α2`, and
            // `ψ1 >= α1 h − |v|`.
            let worst_turn = alpha1 * (lb - d_safe) - v - r * omega;
            worst >= epsilon && worst_turn >= epsilon / alpha2
        }
    }
}

/// A lower bound of sd between a robot part inside the circle (`centre`, `radius`) and
/// `obstacle`: the larger of the bounding circles' distance and how far the circle lies
/// beyond an obstacle edge's line (the obstacle is inside every one), which is the
/// tighter for long obstacles.
fn sd_lower_bound(centre: &Vector2<f64>, radius: f64, obstacle: &ConvexPolygon) -> f64 {
    let (co, ro) = obstacle.bounding_circle();
    let beyond = obstacle
        .normals()
        .iter()
        .zip(obstacle.offsets())
        .map(|(n, b)| n.dot(centre) - b)
        .fold(f64::NEG_INFINITY, f64::max);
    ((centre - co.coords).norm() - ro).max(beyond) - radius
}

/// `skip(sd_lower_bound(..))`, trying the bounding circles' part of the bound alone first:
/// it is a lower bound of sd by itself and costs one norm where the edge lines cost one dot
/// product an edge, and `skip` only grows with the bound, so the answer is the same.
fn provably_far(
    skip: &impl Fn(f64) -> bool,
    centre: &Vector2<f64>,
    radius: f64,
    obstacle: &ConvexPolygon,
) -> bool {
    let (co, ro) = obstacle.bounding_circle();
    skip((centre - co.coords).norm() - ro - radius)
        || skip(sd_lower_bound(centre, radius, obstacle))
}

/// Whether `b`'s constraint holds for every input in the box `[u_min, u_max]`.
fn holds_in_box(b: &Barrier, u_min: &[f64], u_max: &[f64]) -> bool {
    b.rows().all(|(lhs, rhs)| {
        let least: f64 = lhs
            .iter()
            .zip(u_min.iter().zip(u_max))
            .map(|(&c, (&lo, &hi))| (c * lo).min(c * hi))
            .sum();
        least >= rhs
    })
}

/// The barriers of every (robot part, obstacle) pair at state `x`, with constraints.
///
/// `robot` is the robot's shape as a union of convex parts in its body frame;
/// `obstacles` are convex parts in the world. With `params.skip_far`, a pair is skipped
/// when it is provably so far apart that the constraint holds for *every* input in the
/// bounds: the first-order constraint is implied once
/// `γ (sd_lb − d_safe) > |p'|max + r |θ'|max + ε`, where `sd_lb` is a lower bound of sd
/// (`sd_lower_bound`), `r` the robot part's radius about its body origin
/// (which bounds `|∂sd/∂θ|`; `|∂sd/∂p| = 1`), and the rates come from
/// [`Model::pose_rate_bound`]. The unicycle's high-order constraint is skipped on a like
/// bound of `ψ1' + α2 ψ1` over the input box, which also bounds how fast the sd normal
/// turns (by `1 / sd`), and of the turn row. Where the closest features are an edge and
/// a vertex, the gaps to the neighbouring vertices follow as support barriers (see
/// [`Barrier::support`]), unless the pair passes that test on its exact sd. Skipping
/// therefore never changes the filtered input: what it leaves out holds for every input.
pub fn barriers(
    model: Model,
    robot: &[ConvexPolygon],
    obstacles: &[ConvexPolygon],
    x: &[f64],
    params: &CbfParams,
) -> Result<Vec<Barrier>, BarrierError> {
    model.check_state(x)?;
    params.validate(model)?;
    let (u_min, u_max) = params.bounds(model);
    let (p_rate, theta_rate) = model.pose_rate_bound(x, u_min, u_max);
    let f = model.f(x);
    let g = model.g(x);
    let mut out = Vec::new();
    for (part, shape) in robot.iter().enumerate() {
        let placed = PlacedRobot::new(shape, model.pose(x));
        let horizon = (p_rate + shape.radius() * theta_rate + params.epsilon) / params.gamma;
        // The robot part's bounding circle in the world, once for all obstacles.
        let (cb, rr) = shape.bounding_circle();
        let (s, c) = placed.pose.theta.sin_cos();
        let centre =
            placed.pose.position() + Vector2::new(c * cb.x - s * cb.y, s * cb.x + c * cb.y);
        let skip = far_pair_test(model, x, (u_min, u_max), shape.radius(), horizon, params);
        for (index, obstacle) in obstacles.iter().enumerate() {
            if params.skip_far && provably_far(&skip, &centre, rr, obstacle) {
                continue;
            }
            let (e, facet) = evaluate_placed(model, &placed, obstacle, params.geometry)?;
            let sd = e.sd;
            let barrier = |support: Option<usize>, e: Evaluation| {
                let h = e.sd - params.d_safe;
                let lf_h = e.grad.dot(&f);
                let lg_h = g.tr_mul(&e.grad);
                let (lhs, rhs, turn) = match params.order {
                    CbfOrder::FirstOrder => {
                        (lg_h.clone(), params.epsilon - lf_h - params.gamma * h, None)
                    }
                    CbfOrder::HighOrder { alpha1, alpha2 } => {
                        let psi = lf_h + alpha1 * h;
                        let dpsi = psi1_gradient(model, x, &f, &e, alpha1);
                        let lf_psi = dpsi.dot(&f);
                        let lg_psi = g.tr_mul(&dpsi);
                        let turn = lg_h
                            .iter()
                            .any(|&c| c != 0.0)
                            .then(|| (lg_h.clone(), (params.epsilon / alpha2 - psi).min(0.0)));
                        (lg_psi, params.epsilon - lf_psi - alpha2 * psi, turn)
                    }
                };
                Barrier {
                    obstacle: index,
                    robot_part: part,
                    sd: e.sd,
                    h,
                    grad: e.grad,
                    lf_h,
                    lg_h,
                    z_star: e.z_star,
                    lhs,
                    rhs,
                    support,
                    turn,
                }
            };
            out.push(barrier(None, e));
            // Translation alone never hands the support to another vertex: only models
            // that turn meet the kink. A pair that passes the far-pair test on its exact
            // sd holds for every input, kink or not (the test bounds sd's own rates), so
            // it needs no support barriers: they would hold the robot to a gap stricter
            // than sd, and drop out whenever the pair is skipped on a lower bound.
            let facet = facet.filter(|_| model != Model::SingleIntegrator && !skip(sd));
            if let Some(facet) = facet {
                for (k, e, lever) in neighbouring_supports(model, &placed, obstacle, facet) {
                    // The far-pair test holds for a gap as for sd, with its `|∂gap/∂θ|`
                    // in place of the radius; what passes it is checked exactly.
                    let horizon = (p_rate + lever * theta_rate + params.epsilon) / params.gamma;
                    if far_pair_test(model, x, (u_min, u_max), lever, horizon, params)(e.sd) {
                        continue;
                    }
                    let b = barrier(Some(k), e);
                    if !holds_in_box(&b, u_min, u_max) {
                        out.push(b);
                    }
                }
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose;
    use crate::sim::least_sd;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

        /// `provably_far` may try the circles' bound alone first only because the skip
        /// test grows with its bound: where it skips at `lb` it skips at every larger one.
        #[test]
        fn the_skip_test_grows_with_its_bound(
            v in -2.0..2.0f64, theta in -4.0..4.0f64, alpha1 in 0.2..4.0f64,
            alpha2 in 0.2..4.0f64, first in any::<bool>(), lb in 0.0..6.0f64, more in 0.0..3.0f64,
        ) {
            let (model, x) = if first {
                (Model::KinematicUnicycle, vec![0.0, 0.0, theta])
            } else {
                (Model::Unicycle, vec![0.0, 0.0, theta, v])
            };
            let params = CbfParams {
                order: if first { CbfOrder::FirstOrder } else { CbfOrder::HighOrder { alpha1, alpha2 } },
                epsilon: 0.05,
                ..CbfParams::default()
            };
            let (u_min, u_max) = params.bounds(model);
            let skip = far_pair_test(model, &x, (u_min, u_max), 0.5, 0.8, &params);
            prop_assert!(!skip(lb) || skip(lb + more), "skips at {lb} but not at {}", lb + more);
        }

        /// The far-pair skip's bound never exceeds sd (to 1e-12), for a triangle at any
        /// pose about a long wall and a pentagon.
        #[test]
        fn sd_lower_bound_is_below_sd(x in -6.0..6.0f64, y in -6.0..6.0f64, theta in -4.0..4.0f64) {
            let robot = ConvexPolygon::new(&[[0.45, 0.0], [-0.3, 0.3], [-0.3, -0.3]]).unwrap();
            let obstacles = [
                ConvexPolygon::rectangle(8.0, 0.6).unwrap(),
                ConvexPolygon::regular(5, 1.5).unwrap().translated([2.0, 3.0].into()),
            ];
            let placed = PlacedRobot::new(&robot, Pose::new(x, y, theta));
            let (cb, rr) = robot.bounding_circle();
            let (s, c) = theta.sin_cos();
            let centre = placed.pose.position() + Vector2::new(c * cb.x - s * cb.y, s * cb.x + c * cb.y);
            for o in &obstacles {
                let sd = least_sd(Model::KinematicUnicycle, std::slice::from_ref(&robot), o, &[x, y, theta]);
                let lb = sd_lower_bound(&centre, rr, o);
                prop_assert!(lb <= sd + 1e-12, "bound {lb} over sd {sd}");
            }
        }
    }
}
