//! Clarabel's interior-point method: the fallback for what the exact methods do not solve.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use nalgebra::DVector;

use super::{DenseQp, QpSolution, QpStatus, FEASIBILITY_TOL};

impl DenseQp {
    /// Solves with Clarabel (a fresh solver per call).
    pub fn solve_clarabel(&self) -> QpSolution {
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
        for (a, rhs) in self.rows.iter() {
            push_row(&mut a.iter().copied().enumerate(), rhs, &mut b);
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
                    // A reduced-accuracy "solution" of a nearly degenerate problem can be
                    // far outside the constraints (seen: 2 off on an infeasible problem).
                    SolverStatus::Solved | SolverStatus::AlmostSolved
                        if self.violation(x.as_slice()) > FEASIBILITY_TOL =>
                    {
                        QpStatus::Failed
                    }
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
