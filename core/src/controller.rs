//! The two CBF controllers: a minimum-deviation safety filter and the paper's
//! CLF-CBF-QP (eq. 18). Both are QPs in the input, solved exactly ([`DenseQp::solve`]:
//! Seidel's method for the filter's two variables, the dual active-set method with the
//! CLF slacks), with Clarabel as the fallback.
//!
//! How a solve ends is a [`FilterStatus`], never an error: `Optimal` when every CBF
//! constraint and the input bounds can be met. Otherwise, where some row takes an agent's
//! predicted motion, the same QP is solved once more without those rows, every other row
//! kept, the agents' held-still rows among them (see [`crate::cbf::mover`]): a robot
//! that cannot get away from a person stops rather than closing in or fleeing through
//! other barriers. Where that too conflicts, or no agent's row is there, the fallback
//! minimises the CBF violations (their sum of squares, weighted far above the distance to
//! the nominal input) subject to the input bounds (the CLF is dropped), keeping the
//! obstacles' and peers' rows exact when only agents' rows conflict, then the obstacles'
//! alone, then none ([`planar::least_violation_within`] over `u` alone,
//! [`least_violation_problem`] if that does not settle); an input so found that breaks
//! an agent's held-still rows (it would drive into the person) is replaced by stopping,
//! which meets them. Both report `Relaxed` with the
//! total violation `Σ max(0, rhs_i − lhs_i · u)`; `Infeasible` only if the fallback
//! itself fails, with `u` the nominal input clamped to the bounds. A NaN state or a wrong
//! dimension is a [`BarrierError`].

use std::time::Instant;

use nalgebra::{DVector, Vector2};

use crate::cbf::mover::stopping_input;
use crate::cbf::{
    barriers, barriers_at, Against, Barrier, BarrierError, CbfParams, CheckedParams, Scene,
};
use crate::model::{Input, Model, State};
use crate::polygon::ConvexPolygon;
use crate::qp::{planar, DenseQp, QpSolution, QpStatus, Rows};

/// How far, summed over its rows, the least-violation input may miss an agent's
/// held-still rows before the filter stops the robot instead: rounding, not motion.
const HELD_STILL_TOLERANCE: f64 = 1e-9;

/// How a control step ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FilterStatus {
    /// Every constraint met.
    Optimal,
    /// The CBF constraints conflict with the bounds (or each other); `u` meets every row
    /// but the agents' predicted ones, or else minimises their total violation.
    Relaxed {
        /// `Σ max(0, rhs_i − lhs_i · u)` at the returned `u`.
        violation: f64,
    },
    /// No answer from the solver; `u` is the nominal input clamped to the bounds.
    Infeasible,
}

impl FilterStatus {
    /// `optimal`, `relaxed`, or `infeasible`.
    pub fn name(&self) -> &'static str {
        match self {
            FilterStatus::Optimal => "optimal",
            FilterStatus::Relaxed { .. } => "relaxed",
            FilterStatus::Infeasible => "infeasible",
        }
    }
}

/// The outcome of one control step.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlStep {
    /// The input to apply, within the bounds.
    pub u: Vec<f64>,
    /// How the QP ended.
    pub status: FilterStatus,
    /// Every barrier that was evaluated (see [`barriers`] for which are skipped).
    pub barriers: Vec<Barrier>,
    /// Time spent in the QP solver (the fallback's solve included), microseconds.
    pub qp_us: f64,
    /// Time of the whole step (CO, sd, gradients, QP), microseconds.
    pub total_us: f64,
}

/// A control Lyapunov function's value and Lie derivatives at a state.
#[derive(Debug, Clone, PartialEq)]
pub struct Clf {
    /// `V(x)`.
    pub v: f64,
    /// `L_f V`.
    pub lf_v: f64,
    /// `L_g V`.
    pub lg_v: Vector2<f64>,
}

/// Parameters of the CLF-CBF-QP (18).
#[derive(Debug, Clone, PartialEq)]
pub struct ClfParams {
    /// Goal position `x_d`.
    pub goal: [f64; 2],
    /// Desired speed `v_d` (unicycle models).
    pub v_d: f64,
    /// Slack penalty `p`.
    pub p: f64,
    /// CLF rate `c`.
    pub c: f64,
}

/// The CLFs the paper uses: Case I `V = |x − x_d|^2`; Case II `V1 = (θ − atan2(y_d − y,
/// x_d − x))^2` (wrapped to (−π, π]) and `V2 = (v − v_d)^2`. The kinematic unicycle takes
/// `V1` and `V2 = |p − x_d|^2`.
pub fn goal_clfs(model: Model, x: &[f64], params: &ClfParams) -> Vec<Clf> {
    let (dx, dy) = (params.goal[0] - x[0], params.goal[1] - x[1]);
    let r2 = (dx * dx + dy * dy).max(1e-12);
    let heading = |theta: f64| {
        let e = wrap_angle(theta - dy.atan2(dx));
        // d atan2(dy, dx)/dx = dy / r^2, d/dy = -dx / r^2.
        (e, [-2.0 * e * dy / r2, 2.0 * e * dx / r2, 2.0 * e])
    };
    match model {
        Model::SingleIntegrator => vec![Clf {
            v: dx * dx + dy * dy,
            lf_v: 0.0,
            lg_v: Vector2::new(-2.0 * dx, -2.0 * dy),
        }],
        Model::Unicycle => {
            let (theta, v) = (x[2], x[3]);
            let (e, g) = heading(theta);
            let (s, c) = theta.sin_cos();
            vec![
                Clf {
                    v: e * e,
                    lf_v: g[0] * v * c + g[1] * v * s,
                    lg_v: Vector2::new(g[2], 0.0),
                },
                Clf {
                    v: (v - params.v_d).powi(2),
                    lf_v: 0.0,
                    lg_v: Vector2::new(0.0, 2.0 * (v - params.v_d)),
                },
            ]
        }
        Model::KinematicUnicycle => {
            let theta = x[2];
            let (e, g) = heading(theta);
            let (s, c) = theta.sin_cos();
            vec![
                Clf {
                    v: e * e,
                    lf_v: 0.0,
                    lg_v: Vector2::new(g[0] * c + g[1] * s, g[2]),
                },
                Clf {
                    v: dx * dx + dy * dy,
                    lf_v: 0.0,
                    lg_v: Vector2::new(-2.0 * (dx * c + dy * s), 0.0),
                },
            ]
        }
    }
}

/// An angle wrapped to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let t = a.rem_euclid(std::f64::consts::TAU);
    if t > std::f64::consts::PI {
        t - std::f64::consts::TAU
    } else {
        t
    }
}

/// The minimum-deviation safety filter:
/// `min (u − u_nom)ᵀ W (u − u_nom)` s.t. every CBF constraint and `u_min <= u <= u_max`.
/// `weights` is the diagonal of `W` (all ones when `None`).
pub fn safety_filter(
    model: Model,
    robot: &[ConvexPolygon],
    obstacles: &[ConvexPolygon],
    x: &[f64],
    u_nom: &[f64],
    weights: Option<&[f64]>,
    params: &CbfParams,
) -> Result<ControlStep, BarrierError> {
    let scene = Scene::obstacles(obstacles);
    safety_filter_among(model, robot, &scene, x, u_nom, weights, params)
}

/// [`safety_filter`] against a whole [`Scene`]: the obstacles it names and its movers,
/// peers with their half of each shared constraint and agents with the whole (see
/// [`crate::cbf::mover`]). With every robot of a fleet filtered each tick against the
/// others as peers, each pair's whole constraint holds while both QPs are `Optimal`.
pub fn safety_filter_among(
    model: Model,
    robot: &[ConvexPolygon],
    scene: &Scene<'_>,
    x: &[f64],
    u_nom: &[f64],
    weights: Option<&[f64]>,
    params: &CbfParams,
) -> Result<ControlStep, BarrierError> {
    let u_nom = model.input("u_nom", u_nom)?;
    let weights = weights.map(|w| model.input("weights", w)).transpose()?;
    let state = model.state(x)?;
    let params = params.clone().checked(model)?;
    safety_filter_at(robot, scene, &state, &u_nom, weights.as_ref(), &params)
}

/// [`safety_filter_among`] at a state, nominal input, weights and parameters parsed
/// already (for one model): only the scene is checked.
pub fn safety_filter_at(
    robot: &[ConvexPolygon],
    scene: &Scene<'_>,
    state: &State,
    u_nom: &Input,
    weights: Option<&Input>,
    params: &CheckedParams,
) -> Result<ControlStep, BarrierError> {
    let start = Instant::now();
    let barriers = barriers_at(robot, scene, state, params)?;
    Ok(filter_among_barriers(
        state.model(),
        state.as_slice(),
        barriers,
        u_nom,
        weights,
        params,
        start,
    ))
}

/// The minimum-deviation QP of [`safety_filter_at`] over barriers evaluated already:
/// another nominal input costs one more QP, not the barriers again. `start` is when the
/// step began, for [`ControlStep::total_us`].
pub(crate) fn filter_among_barriers(
    model: Model,
    x: &[f64],
    barriers: Vec<Barrier>,
    u_nom: &Input,
    weights: Option<&Input>,
    params: &CheckedParams,
    start: Instant,
) -> ControlStep {
    let m = model.input_dim();
    let w = weights.map_or(&[1.0; Model::INPUT_DIM][..], |w| w);
    let mut qp = DenseQp::new(m);
    for k in 0..m {
        qp.p[(k, k)] = 2.0 * w[k].max(1e-9);
        qp.q[k] = -2.0 * w[k].max(1e-9) * u_nom[k];
    }
    add_cbf_rows(model, &mut qp, &barriers, params);
    solve_with_fallback((model, x), qp, barriers, u_nom, params, start)
}

/// The CLF-CBF-QP (18): `min uᵀu + p Σ δ_j^2` s.t. every CBF constraint,
/// `L_f V_j + L_g V_j u + c V_j <= δ_j` for each CLF, and `u_min <= u <= u_max`.
pub fn clf_cbf_qp(
    model: Model,
    robot: &[ConvexPolygon],
    obstacles: &[ConvexPolygon],
    x: &[f64],
    clf: &ClfParams,
    params: &CbfParams,
) -> Result<ControlStep, BarrierError> {
    let start = Instant::now();
    let (qp, barriers) = clf_cbf_problem(model, robot, obstacles, x, clf, params)?;
    let u_ref = [0.0; Model::INPUT_DIM];
    Ok(solve_with_fallback(
        (model, x),
        qp,
        barriers,
        &u_ref,
        params,
        start,
    ))
}

/// The QP (18) that [`clf_cbf_qp`] solves, variables `[u; δ]`, with its barriers.
pub fn clf_cbf_problem(
    model: Model,
    robot: &[ConvexPolygon],
    obstacles: &[ConvexPolygon],
    x: &[f64],
    clf: &ClfParams,
    params: &CbfParams,
) -> Result<(DenseQp, Vec<Barrier>), BarrierError> {
    let barriers = barriers(model, robot, obstacles, x, params)?;
    let clfs = goal_clfs(model, x, clf);
    let m = model.input_dim();
    let n = m + clfs.len();
    let mut qp = DenseQp::new(n);
    for k in 0..m {
        qp.p[(k, k)] = 2.0;
    }
    qp.rows.reserve(clfs.len() + cbf_row_count(&barriers));
    for (j, v) in clfs.iter().enumerate() {
        qp.p[(m + j, m + j)] = 2.0 * clf.p;
        let row = qp.rows.push_zeroed(-v.lf_v - clf.c * v.v);
        row[..m].copy_from_slice(v.lg_v.as_slice());
        row[m + j] = -1.0;
    }
    add_cbf_rows(model, &mut qp, &barriers, params);
    Ok((qp, barriers))
}

/// Number of constraint rows of `barriers` (a barrier's own and its turn row).
fn cbf_row_count(barriers: &[Barrier]) -> usize {
    barriers
        .iter()
        .map(|b| 1 + usize::from(b.turn.is_some()))
        .sum()
}

/// Adds the barriers' rows (each `lhs · u >= rhs` as `−lhs · u <= −rhs`) and the input
/// bounds to `qp`, whose first variables are `u`, with one reservation for all rows.
fn add_cbf_rows(model: Model, qp: &mut DenseQp, barriers: &[Barrier], params: &CbfParams) {
    let m = model.input_dim();
    let (u_min, u_max) = params.bounds(model);
    qp.rows.reserve(cbf_row_count(barriers));
    push_rows(m, qp, barriers.iter());
    qp.lo[..m].copy_from_slice(u_min);
    qp.hi[..m].copy_from_slice(u_max);
}

/// Adds the rows of `barriers` to `qp`, whose first `m` variables are `u`.
fn push_rows<'b>(m: usize, qp: &mut DenseQp, barriers: impl Iterator<Item = &'b Barrier>) {
    for (lhs, rhs) in barriers.flat_map(Barrier::rows) {
        let row = qp.rows.push_zeroed(-rhs);
        for (r, l) in row[..m].iter_mut().zip(lhs.iter()) {
            *r = -l;
        }
    }
}

/// `qp` (whose last rows are those of `barriers`) without the rows that take an agent's
/// predicted motion ([`Barrier::predicts_agent`]): every other row, the agents'
/// held-still rows among them, kept.
fn without_agent_predictions(m: usize, qp: &DenseQp, barriers: &[Barrier]) -> DenseQp {
    let own = qp.rows.len() - cbf_row_count(barriers);
    let mut out = DenseQp {
        p: qp.p.clone(),
        q: qp.q.clone(),
        rows: Rows::new(qp.dim()),
        lo: qp.lo.clone(),
        hi: qp.hi.clone(),
    };
    out.rows.reserve(qp.rows.len());
    (0..own).for_each(|k| out.rows.push(qp.rows.get(k)));
    push_rows(m, &mut out, barriers.iter().filter(|b| !b.predicts_agent()));
    out
}

/// Solves `qp` (CBF rows and bounds included) and, when it is infeasible or the solver
/// fails, solves it again without the agents' predicted rows where there are any, and
/// where that fails too, the least-violation problem instead.
fn solve_with_fallback(
    (model, x): (Model, &[f64]),
    qp: DenseQp,
    barriers: Vec<Barrier>,
    u_ref: &[f64],
    params: &CbfParams,
    start: Instant,
) -> ControlStep {
    let m = model.input_dim();
    let (u_min, u_max) = params.bounds(model);
    let clamp = |u: &[f64]| -> Vec<f64> {
        u.iter()
            .zip(u_min.iter().zip(u_max))
            .map(|(&v, (&lo, &hi))| v.clamp(lo, hi))
            .collect()
    };

    // A solution with a NaN or infinity in `u` (a nominal input near `f64::MAX` overflows
    // the objective) is no answer.
    let answered = |sol: &QpSolution| {
        sol.status == QpStatus::Solved && sol.x.iter().take(m).all(|v| v.is_finite())
    };
    let first = qp.solve();
    let mut qp_us = first.solve_us;
    // People first: an agent's prediction that conflicts gives way to its held-still rows.
    let mut second = None;
    if !answered(&first) && barriers.iter().any(Barrier::predicts_agent) {
        let held = without_agent_predictions(m, &qp, &barriers).solve();
        qp_us += held.solve_us;
        second = Some(held);
    }
    let (u, status) = match &second {
        None if answered(&first) => (clamp(&first.x.as_slice()[..m]), FilterStatus::Optimal),
        Some(held) if answered(held) => {
            let u = clamp(&held.x.as_slice()[..m]);
            let violation = barriers.iter().map(|b| b.violation(&u)).sum();
            (u, FilterStatus::Relaxed { violation })
        }
        _ => {
            let relaxed = Instant::now();
            let planar = relaxed_planar(&barriers, u_ref, u_min, u_max);
            let sol = match planar {
                Some(u) => QpSolution {
                    x: DVector::from_column_slice(u.as_slice()),
                    status: QpStatus::Solved,
                    solve_us: relaxed.elapsed().as_secs_f64() * 1e6,
                },
                None => least_violation_problem(m, &barriers, u_min, u_max, u_ref).solve(),
            };
            qp_us += sol.solve_us;
            if answered(&sol) {
                let mut u = clamp(&sol.x.as_slice()[..m]);
                // People first, last: an input that would drive into an agent (break its
                // held-still rows) gives way to stopping, which meets them.
                let into_agent = |u: &[f64]| {
                    (barriers.iter())
                        .filter(|b| b.agent_held_still())
                        .any(|b| b.violation(u) > HELD_STILL_TOLERANCE)
                };
                if into_agent(&u) {
                    let stop = stopping_input(model, x, (u_min, u_max));
                    u = stop.as_slice().to_vec();
                }
                let violation = barriers.iter().map(|b| b.violation(&u)).sum();
                (u, FilterStatus::Relaxed { violation })
            } else {
                (clamp(u_ref), FilterStatus::Infeasible)
            }
        }
    };
    ControlStep {
        u,
        status,
        barriers,
        qp_us,
        total_us: start.elapsed().as_secs_f64() * 1e6,
    }
}

/// The relaxed input over `u` alone, keeping as many kinds of barrier exact as can be
/// kept: the obstacles and peers with only the agents' rows relaxed, then the obstacles
/// with the movers' rows relaxed, then every row relaxed ([`planar::least_violation`]).
///
/// A shelf does not move and a peer yields its own half, while an agent is driven by
/// someone else and may close faster than the robot can get away: when an agent makes
/// the constraints conflict, the robot gives way to it as far as the shelves and its
/// peers allow, rather than trading a contact with the agent for one with them. With
/// every `h >= 0` and standstill in the bounds, `u = 0` holds every obstacle row of a
/// first-order filter and the robot's half of every peer row, so the first tier is
/// feasible unless an age margin or a high-order row takes standstill away. Where agents
/// are met, this is reached only where their held-still rows conflict with the others.
fn relaxed_planar(
    barriers: &[Barrier],
    u_ref: &[f64],
    u_min: &[f64],
    u_max: &[f64],
) -> Option<Vector2<f64>> {
    let kept_first: [fn(Against) -> bool; 2] = [
        |a| !matches!(a, Against::Agent(_)),
        |a| matches!(a, Against::Obstacle(_)),
    ];
    let (u_ref, lo, hi) = (
        Vector2::from_column_slice(u_ref),
        Vector2::from_column_slice(u_min),
        Vector2::from_column_slice(u_max),
    );
    // Each tier relaxes a superset of the one before: one as large relaxes the same rows.
    let mut tried_soft = usize::MAX;
    for keep in kept_first {
        let (hard, soft): (Vec<_>, Vec<_>) = barriers.iter().partition(|b| keep(b.against));
        if soft.is_empty() || hard.is_empty() || soft.len() == tried_soft {
            continue;
        }
        tried_soft = soft.len();
        let rows = |bs: &[&Barrier]| -> Vec<_> { bs.iter().flat_map(|b| b.rows()).collect() };
        let u = planar::least_violation_within(
            &rows(&hard),
            &rows(&soft),
            LEAST_VIOLATION_WEIGHT,
            u_ref,
            lo,
            hi,
        );
        if u.is_some() {
            return u;
        }
    }
    let rows: Vec<_> = barriers.iter().flat_map(Barrier::rows).collect();
    planar::least_violation(&rows, LEAST_VIOLATION_WEIGHT, u_ref, lo, hi)
}

/// The weight `M` of the squared violations in the least-violation problem.
const LEAST_VIOLATION_WEIGHT: f64 = 1e4;

/// `min M Σ σ_i² + |u − u_ref|²` s.t. `lhs_i · u + σ_i >= rhs_i`, `σ >= 0`, bounds, with
/// `M` = [`LEAST_VIOLATION_WEIGHT`]: the violations are driven as low as the bounds allow
/// (in the least-squares sense), and among those inputs the one nearest `u_ref` is taken.
/// [`planar::least_violation`] solves the same problem over `u` alone, with `σ`
/// eliminated; this form, one variable per row, is for when that does not settle.
pub fn least_violation_problem(
    m: usize,
    barriers: &[Barrier],
    u_min: &[f64],
    u_max: &[f64],
    u_ref: &[f64],
) -> DenseQp {
    const M: f64 = LEAST_VIOLATION_WEIGHT;
    let k = cbf_row_count(barriers);
    let n = m + k;
    let mut qp = DenseQp::new(n);
    for (j, r) in u_ref.iter().enumerate() {
        qp.p[(j, j)] = 2.0;
        qp.q[j] = -2.0 * r;
    }
    qp.rows.reserve(k);
    for (i, (lhs, rhs)) in barriers.iter().flat_map(Barrier::rows).enumerate() {
        qp.p[(m + i, m + i)] = 2.0 * M;
        qp.lo[m + i] = 0.0;
        let row = qp.rows.push_zeroed(-rhs);
        for (r, l) in row[..m].iter_mut().zip(lhs.iter()) {
            *r = -l;
        }
        row[m + i] = -1.0;
    }
    qp.lo[..m].copy_from_slice(u_min);
    qp.hi[..m].copy_from_slice(u_max);
    qp
}
