//! Small dense quadratic programs: the problem, and which method solves it. Two
//! variables go to Seidel's method ([`planar`]), more to the dual active-set method
//! ([`dual`]), and what neither settles to Clarabel ([`clarabel`]).

mod clarabel;
mod dual;
pub mod planar;

use std::time::Instant;

use nalgebra::{DMatrix, DVector, DVectorView, Dim, RawStorage, Vector};

/// `min ½ xᵀ P x + qᵀ x` subject to `a_k · x <= b_k` for every row `(a_k, b_k)` of
/// `rows` and `lo <= x <= hi` (infinite bounds are left out).
#[derive(Debug, Clone, PartialEq)]
pub struct DenseQp {
    /// Symmetric positive semidefinite cost matrix.
    pub p: DMatrix<f64>,
    /// Linear cost.
    pub q: DVector<f64>,
    /// Inequalities `a · x <= b`.
    pub rows: Rows,
    /// Lower bounds on `x`.
    pub lo: Vec<f64>,
    /// Upper bounds on `x`.
    pub hi: Vec<f64>,
}

/// The inequalities `a_k · x <= b_k` of a problem in `n` variables, in one flat buffer
/// (row `k`'s coefficients are entries `k n .. (k + 1) n`), so that adding a row allocates
/// nothing once the capacity is there and [`clear`](Self::clear) keeps it for reuse.
#[derive(Debug, Clone, PartialEq)]
pub struct Rows {
    n: usize,
    coeffs: Vec<f64>,
    rhs: Vec<f64>,
}

impl Rows {
    /// No rows, over `n` variables.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            coeffs: Vec::new(),
            rhs: Vec::new(),
        }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rhs.len()
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.rhs.is_empty()
    }

    /// Makes room for `additional` more rows.
    pub fn reserve(&mut self, additional: usize) {
        self.coeffs.reserve(additional * self.n);
        self.rhs.reserve(additional);
    }

    /// Drops every row, keeping the capacity.
    pub fn clear(&mut self) {
        self.coeffs.clear();
        self.rhs.clear();
    }

    /// Adds the row `a · x <= b`.
    ///
    /// # Panics
    /// If `a` does not have one entry per variable.
    pub fn push<R: Dim, S: RawStorage<f64, R>>(&mut self, (a, b): (Vector<f64, R, S>, f64)) {
        assert_eq!(a.len(), self.n, "a row of a QP in {} variables", self.n);
        self.coeffs.extend(a.iter());
        self.rhs.push(b);
    }

    /// Adds the row `a · x <= b` with `a = 0` and returns `a` to be filled in.
    pub fn push_zeroed(&mut self, b: f64) -> &mut [f64] {
        let start = self.coeffs.len();
        self.coeffs.resize(start + self.n, 0.0);
        self.rhs.push(b);
        &mut self.coeffs[start..]
    }

    /// Row `k`: `(a_k, b_k)`.
    pub fn get(&self, k: usize) -> (DVectorView<'_, f64>, f64) {
        let a = &self.coeffs[k * self.n..(k + 1) * self.n];
        (DVectorView::from_slice(a, self.n), self.rhs[k])
    }

    /// Every row `(a_k, b_k)`, in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = (DVectorView<'_, f64>, f64)> + '_ {
        (0..self.len()).map(|k| self.get(k))
    }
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
    /// Wall time of the solve, microseconds.
    pub solve_us: f64,
}

/// The relative violation above which a point Clarabel calls solved is not taken as one.
const FEASIBILITY_TOL: f64 = 1e-6;

impl DenseQp {
    /// A problem in `n` variables with no constraints and zero cost.
    pub fn new(n: usize) -> Self {
        Self {
            p: DMatrix::zeros(n, n),
            q: DVector::zeros(n),
            rows: Rows::new(n),
            lo: vec![f64::NEG_INFINITY; n],
            hi: vec![f64::INFINITY; n],
        }
    }

    /// Number of variables.
    pub fn dim(&self) -> usize {
        self.q.len()
    }

    /// The largest violation at `x` of a row or bound, each relative to `1 + |rhs|`
    /// (0 when `x` is feasible).
    pub fn violation(&self, x: &[f64]) -> f64 {
        let dot = |a: DVectorView<'_, f64>| a.iter().zip(x).map(|(a, x)| a * x).sum::<f64>();
        let rows = self
            .rows
            .iter()
            .map(|(a, b)| (dot(a) - b) / (1.0 + b.abs()));
        let lo = (self.lo.iter().zip(x).filter(|(l, _)| l.is_finite()))
            .map(|(l, x)| (l - x) / (1.0 + l.abs()));
        let hi = (self.hi.iter().zip(x).filter(|(h, _)| h.is_finite()))
            .map(|(h, x)| (x - h) / (1.0 + h.abs()));
        rows.chain(lo).chain(hi).fold(0.0, f64::max)
    }

    /// Solves exactly when `P` is positive definite: by Seidel's method in two variables
    /// ([`solve_planar`](Self::solve_planar)), by the dual active-set method of Goldfarb
    /// and Idnani in more ([`solve_dual_active_set`](Self::solve_dual_active_set)); with
    /// Clarabel otherwise, or when the exact method does not settle.
    ///
    /// The control QPs have 2–3 variables and a few dozen rows. Both exact methods start
    /// at the unconstrained minimum and take the rows it violates one at a time, so they
    /// have no tolerance of their own and take a microsecond or so, where an
    /// interior-point solve takes tens (see `cargo bench -p polycbf-core --bench control`).
    pub fn solve(&self) -> QpSolution {
        let start = Instant::now();
        let exact = if self.dim() == 2 {
            self.solve_planar()
        } else {
            self.solve_dual_active_set()
        };
        match exact {
            Some((x, status)) => QpSolution {
                x,
                status,
                solve_us: start.elapsed().as_secs_f64() * 1e6,
            },
            None => self.solve_clarabel(),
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
        assert_eq!(qp.solve_clarabel().status, QpStatus::Infeasible);
    }

    /// Two nearly opposed rows through the origin leave a thin wedge that runs off to
    /// infinity, and x0 <= -3 with x0 >= 1 admits no point. Clarabel ends "solved" at a
    /// point with x0 = -1, 2 past a row: that is a failure, not a solution.
    #[test]
    fn an_infeasible_clarabel_point_is_a_failure() {
        let mut qp = DenseQp::new(3);
        qp.p = DMatrix::from_diagonal(&DVector::from_vec(vec![0.05, 0.05, 5.598482513169351]));
        let row = |a: [f64; 3], b| (DVector::from_row_slice(&a), b);
        for r in [
            row([0.0, -0.8874661774089055, 0.19424435200141427], 0.0),
            row([0.0, 0.9837739488921379, -0.21532109596337926], 0.0),
            row([1.0, 0.0, 0.0], -3.0),
            row([-1.0, 0.0, 0.0], -1.0),
        ] {
            qp.rows.push(r);
        }
        let reference = qp.solve_clarabel();
        assert_ne!(reference.status, QpStatus::Solved, "x = {}", reference.x);
        assert_eq!(qp.solve().status, QpStatus::Infeasible);
    }

    #[test]
    fn violation_is_relative_and_skips_infinite_bounds() {
        let mut qp = DenseQp::new(2);
        qp.rows.push((DVector::from_vec(vec![1.0, 0.0]), 1.0)); // x0 <= 1
        qp.hi = vec![f64::INFINITY, 2.0];
        assert_eq!(qp.violation(&[0.5, 1.0]), 0.0);
        assert_eq!(qp.violation(&[3.0, 1.0]), 1.0); // 2 past, over 1 + 1
        assert_eq!(qp.violation(&[0.0, 5.0]), 1.0); // 3 past, over 1 + 2
    }
}
