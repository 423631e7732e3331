//! Small dense quadratic programs, solved with Clarabel.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use nalgebra::{DMatrix, DVector};

/// `min ½ xᵀ P x + qᵀ x` subject to `rows[k].0 · x <= rows[k].1` and `lo <= x <= hi`
/// (infinite bounds are left out).
#[derive(Debug, Clone, PartialEq)]
pub struct DenseQp {
    /// Symmetric positive semidefinite cost matrix.
    pub p: DMatrix<f64>,
    /// Linear cost.
    pub q: DVector<f64>,
    /// Inequalities `a · x <= b`.
    pub rows: Vec<(DVector<f64>, f64)>,
    /// Lower bounds on `x`.
    pub lo: Vec<f64>,
    /// Upper bounds on `x`.
    pub hi: Vec<f64>,
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpStatus {
    /// Solved to tolerance (or to reduced tolerance).
    Solved,
    /// The constraints admit no point.
    Infeasible,
    /// The solver gave up (iterations, numerics).
    Failed,
}

/// The outcome of [`DenseQp::solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct QpSolution {
    /// The minimiser (meaningful when `status` is `Solved`).
    pub x: DVector<f64>,
    /// How it ended.
    pub status: QpStatus,
    /// Wall time of Clarabel's setup and solve, microseconds.
    pub solve_us: f64,
}

impl DenseQp {
    /// A problem in `n` variables with no constraints and zero cost.
    pub fn new(n: usize) -> Self {
        Self {
            p: DMatrix::zeros(n, n),
            q: DVector::zeros(n),
            rows: Vec::new(),
            lo: vec![f64::NEG_INFINITY; n],
            hi: vec![f64::INFINITY; n],
        }
    }

    /// Number of variables.
    pub fn dim(&self) -> usize {
        self.q.len()
    }

    /// Solves with Clarabel (a fresh solver per call; these problems are tiny).
    pub fn solve(&self) -> QpSolution {
        let start = Instant::now();
        let n = self.dim();
        let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
        for j in 0..n {
            for i in 0..=j {
                if self.p[(i, j)] != 0.0 {
                    pi.push(i);
                    pj.push(j);
                    pv.push(self.p[(i, j)]);
                }
            }
        }
        let p = CscMatrix::new_from_triplets(n, n, pi, pj, pv);
        let (mut ai, mut aj, mut av, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut push_row =
            |coeffs: &mut dyn Iterator<Item = (usize, f64)>, rhs: f64, b: &mut Vec<f64>| {
                let r = b.len();
                for (j, v) in coeffs {
                    if v != 0.0 {
                        ai.push(r);
                        aj.push(j);
                        av.push(v);
                    }
                }
                b.push(rhs);
            };
        for (a, rhs) in &self.rows {
            push_row(&mut a.iter().copied().enumerate(), *rhs, &mut b);
        }
        for j in 0..n {
            if self.hi[j].is_finite() {
                push_row(&mut std::iter::once((j, 1.0)), self.hi[j], &mut b);
            }
            if self.lo[j].is_finite() {
                push_row(&mut std::iter::once((j, -1.0)), -self.lo[j], &mut b);
            }
        }
        let m = b.len();
        let a = CscMatrix::new_from_triplets(m, n, ai, aj, av);
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .max_iter(60)
            .build()
            .expect("fixed settings are valid");
        let cones = [NonnegativeConeT(m)];
        let status;
        let x;
        match DefaultSolver::new(&p, self.q.as_slice(), &a, &b, &cones, settings) {
            Ok(mut solver) => {
                solver.solve();
                x = DVector::from_vec(solver.solution.x.clone());
                status = match solver.solution.status {
                    SolverStatus::Solved | SolverStatus::AlmostSolved => QpStatus::Solved,
                    SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                        QpStatus::Infeasible
                    }
                    _ => QpStatus::Failed,
                };
            }
            Err(_) => {
                x = DVector::zeros(n);
                status = QpStatus::Failed;
            }
        }
        QpSolution {
            x,
            status,
            solve_us: start.elapsed().as_secs_f64() * 1e6,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_constrained_projection() {
        // min |x - (3, -3)|^2 over [-1, 1]^2 -> (1, -1).
        let mut qp = DenseQp::new(2);
        qp.p = DMatrix::identity(2, 2) * 2.0;
        qp.q = DVector::from_vec(vec![-6.0, 6.0]);
        qp.lo = vec![-1.0; 2];
        qp.hi = vec![1.0; 2];
        let s = qp.solve();
        assert_eq!(s.status, QpStatus::Solved);
        // Interior-point accuracy: Clarabel's default tolerances are 1e-8.
        assert!(
            (s.x[0] - 1.0).abs() < 1e-6 && (s.x[1] + 1.0).abs() < 1e-6,
            "{}",
            s.x
        );
    }

    #[test]
    fn conflicting_rows_are_infeasible() {
        let mut qp = DenseQp::new(1);
        qp.p = DMatrix::identity(1, 1);
        qp.rows.push((DVector::from_vec(vec![1.0]), -1.0)); // x <= -1
        qp.rows.push((DVector::from_vec(vec![-1.0]), -1.0)); // x >= 1
        assert_eq!(qp.solve().status, QpStatus::Infeasible);
    }
}
