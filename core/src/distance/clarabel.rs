//! The paper's optimisation route: QP (10) and LP (12) solved by Clarabel, the active set
//! read from the duals (Sec. IV-A).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolution, DefaultSolver, IPSolver,
    NonnegativeConeT, SolverStatus,
};
use nalgebra::Vector2;

use super::{Critical, SdError, Slot};
use crate::configuration_obstacle::ConfigurationObstacle;

/// A dual above this fraction of the largest dual marks its constraint active.
const ACTIVE_DUAL_REL: f64 = 1e-6;

fn settings(equilibrate: bool) -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .equilibrate_enable(equilibrate)
        .max_iter(100)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .tol_ktratio(1e-10)
        .build()
        .expect("fixed settings are valid")
}

pub(crate) fn solved(status: SolverStatus) -> bool {
    matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved)
}

/// Ended without an answer either way (iterations, progress, numerics).
fn unfinished(status: SolverStatus) -> bool {
    !solved(status)
        && !matches!(
            status,
            SolverStatus::PrimalInfeasible
                | SolverStatus::AlmostPrimalInfeasible
                | SolverStatus::DualInfeasible
                | SolverStatus::AlmostDualInfeasible
        )
}

/// `min ½ xᵀ P x + qᵀ x` s.t. `A x + s = b`, `s >= 0`, with equilibration and, if that
/// ends unfinished, without. Each way Clarabel has cycled short of even a 1e-8 gap on a
/// plain one-facet projection, never both ways on one (the saved cases of
/// `clarabel_matches_exact`).
pub(crate) fn solve(
    problem: &'static str,
    p: &CscMatrix<f64>,
    q: &[f64],
    a: &CscMatrix<f64>,
    b: &[f64],
) -> Result<DefaultSolution<f64>, SdError> {
    let cones = [NonnegativeConeT(b.len())];
    let mut last = None;
    for equilibrate in [true, false] {
        let mut solver =
            DefaultSolver::new(p, q, a, b, &cones, settings(equilibrate)).map_err(|e| {
                SdError::Solver {
                    problem,
                    status: e.to_string(),
                }
            })?;
        solver.solve();
        if !unfinished(solver.solution.status) {
            return Ok(solver.solution);
        }
        last = Some(solver.solution.status);
    }
    Err(SdError::Solver {
        problem,
        status: format!("{:?}", last.expect("tried at least once")),
    })
}

pub(crate) fn critical_point(co: &ConfigurationObstacle<'_>) -> Result<Critical, SdError> {
    let facets = co.facets();
    let n = facets.len();
    let scale = 1.0 + facets.iter().map(|f| f.b.abs()).fold(0.0, f64::max);

    // QP (10): min |z|^2 s.t. A^c z <= b^c, i.e. A z + s = b, s >= 0.
    let p = CscMatrix::from(&[[2.0, 0.0], [0.0, 2.0]]);
    let rows: Vec<[f64; 2]> = facets.iter().map(|f| [f.a.x, f.a.y]).collect();
    let a = CscMatrix::from(&rows);
    let b: Vec<f64> = facets.iter().map(|f| f.b).collect();
    // Clarabel has also cycled both ways, its gap stuck at 3e-3, on a far projection
    // (|z| = 4.5, a saved case of `clarabel_matches_exact`) that it solves once shrunk to
    // unit size: z = scale z', and the duals scale with it (2z + Aᵀλ = 0).
    let qp = match solve("QP (10)", &p, &[0.0, 0.0], &a, &b) {
        Ok(qp) => qp,
        Err(e) => {
            let unit: Vec<f64> = b.iter().map(|b| b / scale).collect();
            let mut qp = solve("QP (10)", &p, &[0.0, 0.0], &a, &unit).map_err(|_| e)?;
            qp.x.iter_mut().for_each(|x| *x *= scale);
            qp.z.iter_mut().for_each(|z| *z *= scale);
            qp
        }
    };
    if !solved(qp.status) {
        return Err(SdError::Solver {
            problem: "QP (10)",
            status: format!("{:?}", qp.status),
        });
    }
    let z = Vector2::new(qp.x[0], qp.x[1]);
    let outside = Critical::on(co, z.norm(), z, active_from_duals(&qp.z, n), false);
    // The gap tolerance bounds |Δz|² only, so a projection this short does not tell a
    // point just outside from one just inside (seen: |z| = 2.0e-7 at sd = −4.2e-7): the
    // LP, which is feasible exactly when the origin is inside, decides.
    if z.norm() > 1e-6 * scale {
        return Ok(outside);
    }

    // LP (12): max s s.t. s >= 0, s |a_k| <= b_k; here |a_k| = 1.
    let p = CscMatrix::zeros((1, 1));
    let mut col = vec![[-1.0]];
    col.extend(facets.iter().map(|f| [f.a.norm()]));
    let a = CscMatrix::from(&col);
    let mut rhs = vec![0.0];
    rhs.extend_from_slice(&b);
    let lp = match solve("LP (12)", &p, &[-1.0], &a, &rhs) {
        Ok(lp) => lp,
        // Within 1e-6 of contact the LP is degenerate too; the projection stands.
        Err(_) if z.norm() > 1e-8 * scale => return Ok(outside),
        Err(e) => return Err(e),
    };
    match lp.status {
        // Some b_k < 0 by a hair: the origin is just outside, and QP (10) said so.
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Ok(outside),
        s if solved(s) => {
            let depth = lp.x[0];
            let duals = &lp.z[1..];
            let k = (0..n)
                .max_by(|&i, &j| duals[i].total_cmp(&duals[j]))
                .unwrap_or(0);
            let f = &facets[k];
            // Eq. (13): project the origin on the active hyperplane.
            let z_star = f.a * (f.b / f.a.norm_squared());
            let sd = if depth <= 0.0 { 0.0 } else { -depth };
            Ok(Critical::on(co, sd, z_star, Slot::Facet(k), true))
        }
        s => Err(SdError::Solver {
            problem: "LP (12)",
            status: format!("{s:?}"),
        }),
    }
}

/// The active set of QP (10) from its duals: one facet, or two adjacent ones (a vertex).
fn active_from_duals(duals: &[f64], n: usize) -> Slot {
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| duals[j].total_cmp(&duals[i]));
    let (first, second) = (order[0], order[1]);
    if duals[second] <= ACTIVE_DUAL_REL * duals[first] {
        return Slot::Facet(first);
    }
    if (first + 1) % n == second {
        Slot::Vertex(first, second)
    } else if (second + 1) % n == first {
        Slot::Vertex(second, first)
    } else {
        Slot::Facet(first)
    }
}
