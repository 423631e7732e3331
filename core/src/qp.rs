//! Small dense quadratic programs: the dual active-set method, Clarabel where it does
//! not apply.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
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

    /// Solves by the dual active-set method of Goldfarb and Idnani when `P` is positive
    /// definite, else with Clarabel.
    ///
    /// The control QPs have 2–4 variables and a few dozen rows: the dual method starts at
    /// the unconstrained minimum and adds violated rows one at a time, so it is exact (no
    /// tolerance of its own) and takes a few microseconds, where an interior-point solve
    /// takes tens (see `cargo bench -p polycbf-core --bench control`).
    pub fn solve(&self) -> QpSolution {
        let start = Instant::now();
        match self.solve_dual_active_set() {
            Some((x, status)) => QpSolution {
                x,
                status,
                solve_us: start.elapsed().as_secs_f64() * 1e6,
            },
            None => self.solve_clarabel(),
        }
    }

    /// Goldfarb–Idnani. `None` when `P` is not positive definite or the method stalls.
    pub fn solve_dual_active_set(&self) -> Option<(DVector<f64>, QpStatus)> {
        let n = self.dim();
        let g_inv = self.p.clone().cholesky()?.inverse();
        // Every constraint as c_k · x >= d_k, c_k the k-th column of c.
        let bounds = |b: &[f64]| b.iter().filter(|v| v.is_finite()).count();
        let m = self.rows.len() + bounds(&self.lo) + bounds(&self.hi);
        let mut c = DMatrix::zeros(n, m);
        let mut d: Vec<f64> = Vec::with_capacity(m);
        for (k, (a, b)) in self.rows.iter().enumerate() {
            let mut column = c.column_mut(k);
            column.copy_from(&a);
            column.neg_mut();
            d.push(-b);
        }
        for j in 0..n {
            if self.lo[j].is_finite() {
                c[(j, d.len())] = 1.0;
                d.push(self.lo[j]);
            }
            if self.hi[j].is_finite() {
                c[(j, d.len())] = -1.0;
                d.push(-self.hi[j]);
            }
        }
        let scale = 1.0 + d.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let feas_tol = 1e-12 * scale;
        let mut x = -(&g_inv * &self.q);
        let mut active: Vec<usize> = Vec::new();
        let mut u: Vec<f64> = Vec::new();
        let max_steps = 10 * (m + n) + 10;
        let mut steps = 0;
        loop {
            // Most violated constraint.
            let Some((p, s_p)) = (0..m)
                .filter(|k| !active.contains(k))
                .map(|k| (k, c.column(k).dot(&x) - d[k]))
                .filter(|&(_, s)| s < -feas_tol)
                .min_by(|a, b| a.1.total_cmp(&b.1))
            else {
                // Every row holds, the active ones included (rounding aside).
                let worst = (0..m)
                    .map(|k| d[k] - c.column(k).dot(&x))
                    .fold(0.0, f64::max);
                return (worst <= 1e-9 * scale).then_some((x, QpStatus::Solved));
            };
            let mut s_p = s_p;
            let mut u_p = 0.0;
            loop {
                steps += 1;
                if steps > max_steps {
                    return None;
                }
                // z = H n+, r = N* n+ with N the active normals.
                let c_p = c.column(p);
                let (z, r) = directions(&g_inv, &c, &active, p)?;
                let t1 = active
                    .iter()
                    .enumerate()
                    .filter(|&(i, _)| r[i] > 0.0)
                    .map(|(i, _)| (u[i] / r[i], i))
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                // z = 0 when c_p lies in the span of the active normals, as it does once
                // n of them are active (they are independent); else measured relative to
                // the full step c_pᵀ G⁻¹ c_p so that rounding never counts as a direction.
                // A rounding "direction" against n active rows sent x 4,000 off.
                let zn = z.dot(&c_p);
                let full = c_p.dot(&(&g_inv * c_p));
                let t2 = if active.len() < n && zn > 1e-10 * full {
                    Some(-s_p / zn)
                } else {
                    None
                };
                match (t1, t2) {
                    (None, None) => return Some((x, QpStatus::Infeasible)),
                    (Some((t, k)), None) => {
                        // Dual step only, then drop constraint k.
                        for (i, ui) in u.iter_mut().enumerate() {
                            *ui -= t * r[i];
                        }
                        u_p += t;
                        active.remove(k);
                        u.remove(k);
                    }
                    (t1, Some(t2)) => {
                        let (t, drop) = match t1 {
                            Some((t1, k)) if t1 < t2 => (t1, Some(k)),
                            _ => (t2, None),
                        };
                        x += &z * t;
                        for (i, ui) in u.iter_mut().enumerate() {
                            *ui -= t * r[i];
                        }
                        u_p += t;
                        s_p = c_p.dot(&x) - d[p];
                        match drop {
                            Some(k) => {
                                active.remove(k);
                                u.remove(k);
                            }
                            None => {
                                active.push(p);
                                u.push(u_p);
                                break;
                            }
                        }
                    }
                }
            }
        }
    }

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

/// The Goldfarb–Idnani step directions for adding constraint `p` (column `p` of `c`)
/// to the active set: primal `z = H c_p` and dual `r = N* c_p`, with `N` the active
/// columns, `N* = (Nᵀ G⁻¹ N)⁻¹ Nᵀ G⁻¹` and `H = G⁻¹ (I − N N*)`.
fn directions(
    g_inv: &DMatrix<f64>,
    c: &DMatrix<f64>,
    active: &[usize],
    p: usize,
) -> Option<(DVector<f64>, DVector<f64>)> {
    let np = c.column(p);
    let gn = g_inv * np;
    if active.is_empty() {
        return Some((gn, DVector::zeros(0)));
    }
    let big_n = c.select_columns(active);
    let gin = g_inv * &big_n;
    let m = big_n.tr_mul(&gin);
    let m_inv = m.try_inverse()?;
    let r = &m_inv * gin.tr_mul(&np);
    let z = gn - gin * &r;
    Some((z, r))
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
