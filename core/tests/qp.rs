//! The dual active-set QP solver against Clarabel on random small problems.

use nalgebra::{DMatrix, DVector};
use polycbf_core::qp::{DenseQp, QpStatus};
use proptest::prelude::*;

fn objective(qp: &DenseQp, x: &DVector<f64>) -> f64 {
    0.5 * (x.transpose() * &qp.p * x)[0] + qp.q.dot(x)
}

fn max_violation(qp: &DenseQp, x: &DVector<f64>) -> f64 {
    let rows = qp.rows.iter().map(|(a, b)| a.dot(x) - b);
    let bounds = (0..qp.dim()).flat_map(|j| [qp.lo[j] - x[j], x[j] - qp.hi[j]]);
    rows.chain(bounds).fold(0.0, f64::max)
}

/// How much lower the objective can be at `x` than anywhere feasible, to first order, for
/// lying as far past a row or bound as `x` does: `|∇f(x)|` times that distance.
fn infeasibility_allowance(qp: &DenseQp, x: &DVector<f64>) -> f64 {
    let rows =
        (qp.rows.iter().filter(|(a, _)| a.norm() > 0.0)).map(|(a, b)| (a.dot(x) - b) / a.norm());
    let bounds = (0..qp.dim()).flat_map(|j| [qp.lo[j] - x[j], x[j] - qp.hi[j]]);
    let past = rows.chain(bounds).fold(0.0, f64::max);
    (&qp.p * x + &qp.q).norm() * past
}

/// A random problem of the control QPs' shape: diagonal positive cost, rows with a random
/// point of the box on their side (feasible) or, with `infeasible`, two opposed rows that
/// cannot both hold; and whether it is infeasible.
fn problem() -> impl Strategy<Value = (DenseQp, bool)> {
    (2usize..=4)
        .prop_flat_map(|n| {
            (
                prop::collection::vec(0.05..20.0f64, n),
                prop::collection::vec(-5.0..5.0f64, n),
                prop::collection::vec((prop::collection::vec(-1.0..1.0f64, n), 0.0..3.0f64), 0..14),
                prop::collection::vec(-1.0..1.0f64, n),
                any::<bool>(),
                any::<bool>(),
            )
        })
        .prop_map(|(diag, q, rows, x0, infeasible, boxed)| {
            let n = diag.len();
            let mut qp = DenseQp::new(n);
            qp.p = DMatrix::from_diagonal(&DVector::from_vec(diag));
            qp.q = DVector::from_vec(q);
            let x0 = DVector::from_vec(x0);
            for (a, slack) in rows {
                let a = DVector::from_vec(a);
                let b = a.dot(&x0) + slack;
                qp.rows.push((a, b));
            }
            if boxed {
                qp.lo = vec![-2.0; n];
                qp.hi = vec![2.0; n];
            }
            if infeasible {
                let mut a = DVector::zeros(n);
                a[0] = 1.0;
                qp.rows.push((a.clone(), -3.0)); // x0 <= -3
                qp.rows.push((-a, -1.0)); // x0 >= 1
            }
            (qp, infeasible)
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// The status the problem was built with; when solved, feasible and, where Clarabel
    /// solved it too, the same optimal value and no worse. Clarabel stops at its 1e-8 gap tolerance, so
    /// values agree to 1e-6 (relative to the objective's size). Clarabel is not the judge
    /// of feasibility: on nearly opposed rows it has called an infeasible problem solved.
    #[test]
    fn dual_active_set_matches_clarabel((qp, infeasible) in problem()) {
        let (x, status) = qp.solve_dual_active_set().expect("positive definite");
        let truth = if infeasible { QpStatus::Infeasible } else { QpStatus::Solved };
        prop_assert_eq!(status, truth);
        if status == QpStatus::Solved {
            prop_assert!(max_violation(&qp, &x) < 1e-9, "violation {}", max_violation(&qp, &x));
            let reference = qp.solve_clarabel();
            prop_assume!(reference.status == QpStatus::Solved);
            let (f, g) = (objective(&qp, &x), objective(&qp, &reference.x));
            prop_assert!((f - g).abs() < 1e-6 * (1.0 + g.abs()), "dual {f} clarabel {g}");
            // Clarabel's point may lie past a row by its tolerance, and be that much lower.
            let allowance = 1e-9 * (1.0 + g.abs()) + infeasibility_allowance(&qp, &reference.x);
            prop_assert!(f <= g + allowance, "dual {f} worse than clarabel {g} by more than {allowance}");
        }
    }
}

/// The case that made Clarabel stop at its iteration limit: a box and eight loose rows,
/// some nearly parallel, whose optimum is the unconstrained minimum.
#[test]
fn loose_nearly_parallel_rows() {
    let rows = [
        ([0.309, 0.951], 7.93),
        ([0.774, 0.633], 14.9),
        ([0.877, -0.481], 102.1),
        ([0.905, -0.425], 115.5),
        ([0.925, -0.380], 129.2),
        ([0.939, -0.343], 143.2),
        ([0.950, -0.312], 157.4),
        ([0.958, -0.286], 171.7),
    ];
    let mut qp = DenseQp::new(2);
    qp.p = DMatrix::identity(2, 2) * 2.0;
    for (a, b) in rows {
        qp.rows.push((DVector::from_row_slice(&a), b));
    }
    qp.lo = vec![-5.0; 2];
    qp.hi = vec![5.0; 2];
    let s = qp.solve();
    assert_eq!(s.status, QpStatus::Solved);
    assert_eq!(s.x, DVector::zeros(2));
}
