//! The paper's optimisation route in space: QP (10) and LP (12) over the CO's facets,
//! solved by Clarabel, the active set read from the duals (Sec. IV-A).

use clarabel::algebra::CscMatrix;
use clarabel::solver::SolverStatus;
use nalgebra::Vector3;

use super::configuration_obstacle::Facet;
use super::distance::Critical;
use crate::distance::clarabel::{solve, solved};
use crate::distance::SdError;

/// A dual above this fraction of the largest dual marks its constraint active.
const ACTIVE_DUAL_REL: f64 = 1e-6;

pub(crate) fn critical_point(facets: &[Facet]) -> Result<Critical, SdError> {
    let scale = 1.0 + facets.iter().map(|f| f.b.abs()).fold(0.0, f64::max);
    // QP (10): min ½ |z|² s.t. A^c z <= b^c.
    let p = CscMatrix::from(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    let rows: Vec<[f64; 3]> = facets.iter().map(|f| [f.a.x, f.a.y, f.a.z]).collect();
    let a = CscMatrix::from(&rows);
    let b: Vec<f64> = facets.iter().map(|f| f.b).collect();
    let qp = solve("QP (10)", &p, &[0.0; 3], &a, &b)?;
    if !solved(qp.status) {
        return Err(SdError::Solver {
            problem: "QP (10)",
            status: format!("{:?}", qp.status),
        });
    }
    let z = Vector3::new(qp.x[0], qp.x[1], qp.x[2]);
    if z.norm() > 1e-6 * scale {
        let (active, len) = independent_actives(facets, &qp.z);
        // z + Aᵀ λ = 0 on the active rows: λ by least squares, so that the multipliers the
        // KKT derivative uses are those of the active set kept.
        let lambda = multipliers(facets, &active[..len], &z);
        return Ok(Critical {
            z,
            active,
            lambda,
            len,
            inside: false,
        });
    }
    // LP (12): max s s.t. s >= 0, s <= b_k.
    let p = CscMatrix::zeros((1, 1));
    let mut col = vec![[-1.0]];
    col.extend(facets.iter().map(|_| [1.0]));
    let a = CscMatrix::from(&col);
    let mut rhs = vec![0.0];
    rhs.extend_from_slice(&b);
    let lp = solve("LP (12)", &p, &[-1.0], &a, &rhs)?;
    match lp.status {
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            // Just outside by a hair: the projection stands, on its strongest facet.
            let (active, len) = independent_actives(facets, &qp.z);
            let lambda = multipliers(facets, &active[..len], &z);
            Ok(Critical {
                z,
                active,
                lambda,
                len,
                inside: false,
            })
        }
        s if solved(s) => {
            let duals = &lp.z[1..];
            let k = (0..facets.len())
                .max_by(|&i, &j| duals[i].total_cmp(&duals[j]))
                .unwrap_or(0);
            Ok(Critical::depth(facets, k))
        }
        s => Err(SdError::Solver {
            problem: "LP (12)",
            status: format!("{s:?}"),
        }),
    }
}

/// Up to three facets with the largest duals whose normals are independent.
fn independent_actives(facets: &[Facet], duals: &[f64]) -> ([usize; 3], usize) {
    let mut order: Vec<usize> = (0..facets.len()).collect();
    order.sort_by(|&i, &j| duals[j].total_cmp(&duals[i]));
    let top = duals[order[0]];
    let mut active = [order[0], 0, 0];
    let mut len = 1;
    for &k in &order[1..] {
        if len == 3 || duals[k] <= ACTIVE_DUAL_REL * top {
            break;
        }
        let a = facets[k].a;
        let independent = match len {
            1 => a.cross(&facets[active[0]].a).norm() > 1e-9,
            _ => {
                a.dot(&facets[active[0]].a.cross(&facets[active[1]].a))
                    .abs()
                    > 1e-9
            }
        };
        if independent {
            active[len] = k;
            len += 1;
        }
    }
    (active, len)
}

/// `λ` with `z + Σ λ_k a_k = 0` over the given facets, by least squares.
fn multipliers(facets: &[Facet], active: &[usize], z: &Vector3<f64>) -> [f64; 3] {
    let k = active.len();
    let a = nalgebra::DMatrix::from_fn(3, k, |r, c| facets[active[c]].a[r]);
    let rhs = nalgebra::DVector::from_column_slice((-z).as_slice());
    let mut out = [0.0; 3];
    if let Ok(x) = a.svd(true, true).solve(&rhs, 1e-14) {
        out[..k].copy_from_slice(x.as_slice());
    }
    out
}
