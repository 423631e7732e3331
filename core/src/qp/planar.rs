//! QPs in two variables, the shape of every safety filter (`u` is a 2-vector), solved
//! exactly by Seidel's incremental method, and the least-violation problem over `u`.
//!
//! With `P = L Lᵀ` and `v = Lᵀ x`, `½ xᵀ P x + qᵀ x` is `½ |v − c|²` plus a constant,
//! `c = −L⁻¹ q`, and each row `a · x <= b` is the half-plane `(L⁻¹ a) · v <= b`: the
//! problem is the projection of `c` onto a convex polygon. Seidel's method takes the
//! half-planes in turn and keeps the projection onto those seen so far. When the next one
//! cuts the current point off, the new projection lies on its line (the feasible set is
//! convex and the old point is outside it), so it is the old problem restricted to a line:
//! an interval of that line, clamped. An empty interval proves the rows infeasible. Each
//! step is a handful of dot products with no matrix to invert, so near-parallel rows,
//! which leave the dual active-set method with a nearly singular active set, cost nothing
//! special here: at worst the interval is very long.

use nalgebra::{DVector, Matrix2, Vector2};

use super::{DenseQp, QpStatus};

/// The relative violation at the end above which the answer is not trusted (the dual
/// method's final check, the same figure).
const FINAL_TOL: f64 = 1e-9;

/// A half-plane `a · v <= b` with `|a| = 1`: `b` is the signed distance of its line from
/// the origin. `slack` is how far past the line rounding may leave a point: `1e-12` of
/// the row's own scale, `1 + |b|` in the row's units, as [`DenseQp::violation`] measures.
#[derive(Debug, Clone, Copy)]
struct HalfPlane {
    a: Vector2<f64>,
    b: f64,
    slack: f64,
}

impl HalfPlane {
    /// How far `v` lies past the line (negative inside).
    fn past(&self, v: Vector2<f64>) -> f64 {
        self.a.dot(&v) - self.b
    }
}

/// `P = L Lᵀ` for a 2×2 symmetric `P`: `L` lower triangular, or `None` unless `P` is
/// positive definite.
fn cholesky(p: &Matrix2<f64>) -> Option<Matrix2<f64>> {
    let l11 = p[(0, 0)].sqrt();
    let l21 = p[(1, 0)] / l11;
    let l22 = (p[(1, 1)] - l21 * l21).sqrt();
    (l11 > 0.0 && l22 > 0.0 && l21.is_finite()).then(|| Matrix2::new(l11, 0.0, l21, l22))
}

/// `L⁻¹ w` by forward substitution.
fn forward(l: &Matrix2<f64>, w: Vector2<f64>) -> Vector2<f64> {
    let y0 = w.x / l[(0, 0)];
    Vector2::new(y0, (w.y - l[(1, 0)] * y0) / l[(1, 1)])
}

/// `L⁻ᵀ v` by back substitution.
fn backward(l: &Matrix2<f64>, v: Vector2<f64>) -> Vector2<f64> {
    let x1 = v.y / l[(1, 1)];
    Vector2::new((v.x - l[(1, 0)] * x1) / l[(0, 0)], x1)
}

impl DenseQp {
    /// Solves a problem in two variables exactly. `None` when it is not one, `P` is not
    /// positive definite, or rounding leaves the answer past a row by more than the dual
    /// method's final tolerance.
    pub fn solve_planar(&self) -> Option<(DVector<f64>, QpStatus)> {
        if self.dim() != 2 {
            return None;
        }
        let p = Matrix2::new(
            self.p[(0, 0)],
            self.p[(0, 1)],
            self.p[(1, 0)],
            self.p[(1, 1)],
        );
        let l = cholesky(&p)?;
        let c = -forward(&l, Vector2::new(self.q[0], self.q[1]));
        let bounds = (0..2).flat_map(|j| {
            let e = Vector2::ith(j, 1.0);
            [(-e, -self.lo[j]), (e, self.hi[j])]
        });
        let rows = self.rows.iter().map(|(a, b)| (Vector2::new(a[0], a[1]), b));
        let mut planes = Vec::with_capacity(self.rows.len() + 4);
        for (a, b) in rows.chain(bounds).filter(|(_, b)| b.is_finite()) {
            let a = forward(&l, a);
            let norm = a.norm();
            if norm > 0.0 {
                let slack = 1e-12 * (1.0 + b.abs()) / norm;
                planes.push(HalfPlane {
                    a: a / norm,
                    b: b / norm,
                    slack,
                });
            } else if b < 0.0 {
                // 0 <= b fails whatever x is.
                return Some((DVector::from_element(2, f64::NAN), QpStatus::Infeasible));
            }
        }
        let Some(v) = project(c, &planes) else {
            return Some((DVector::from_element(2, f64::NAN), QpStatus::Infeasible));
        };
        let x = backward(&l, v);
        let x = DVector::from_column_slice(x.as_slice());
        (self.violation(x.as_slice()) <= FINAL_TOL).then_some((x, QpStatus::Solved))
    }
}

/// The point of `planes`' intersection nearest `c`, or `None` when it is empty.
fn project(c: Vector2<f64>, planes: &[HalfPlane]) -> Option<Vector2<f64>> {
    // How much further than rounding's slack a point may lie past a line at the end.
    let final_tol = FINAL_TOL / 1e-12;
    let mut v = c;
    for (i, h) in planes.iter().enumerate() {
        if h.past(v) <= h.slack {
            continue;
        }
        // On h's line: v = foot + t · dir, nearest c at t = dir · c.
        let foot = h.a * h.b;
        let dir = Vector2::new(-h.a.y, h.a.x);
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for g in &planes[..i] {
            // g holds where s t <= r.
            let s = g.a.dot(&dir);
            let r = g.b - g.a.dot(&foot);
            if s > 0.0 {
                hi = hi.min(r / s);
            } else if s < 0.0 {
                lo = lo.max(r / s);
            } else if r < -g.slack {
                return None;
            }
        }
        let t = if lo <= hi {
            dir.dot(&c).clamp(lo, hi)
        } else {
            // Two bounds cross: by rounding (then the midpoint holds every row within
            // tolerance), or because no point of the line holds them all.
            let t = 0.5 * (lo + hi);
            let w = foot + dir * t;
            if planes[..i].iter().any(|g| g.past(w) > final_tol * g.slack) {
                return None;
            }
            t
        };
        v = foot + dir * t;
    }
    Some(v)
}

/// The input nearest `u_ref` among those that leave the least squared violation:
/// `min |u − u_ref|² + weight Σ_i max(0, rhs_i − lhs_i · u)²` over `lo <= u <= hi`, for
/// rows `lhs_i · u >= rhs_i` in two variables. `None` if the rows or bounds are not finite
/// or the iteration does not settle. [`least_violation_within`] keeps some rows exactly.
pub fn least_violation(
    rows: &[(Vector2<f64>, f64)],
    weight: f64,
    u_ref: Vector2<f64>,
    lo: Vector2<f64>,
    hi: Vector2<f64>,
) -> Option<Vector2<f64>> {
    least_violation_within(&[], rows, weight, u_ref, lo, hi)
}

/// [`least_violation`] of the `soft` rows over the inputs that hold every `hard` row
/// (`lhs · u >= rhs`) as well as the bounds. `None` also when no input in the box holds
/// the hard rows.
///
/// The objective is convex, piecewise quadratic and continuously differentiable. Each
/// step takes the soft rows violated at the current `u`, minimises the quadratic in which
/// exactly those count, over the box and the hard rows (a two-variable QP, solved
/// exactly), and moves towards that minimiser as far as the true objective keeps falling
/// (an exact line search: the derivative along the step is piecewise linear). The set of
/// inputs holding the hard rows is convex and both ends of a step lie in it, so every
/// iterate does. The step is a descent direction whenever `u` is not optimal, and it is
/// zero exactly when `u` satisfies the optimality conditions, which is when the iteration
/// stops. It starts from the input nearest `u_ref` that holds the hard rows.
pub fn least_violation_within(
    hard: &[(Vector2<f64>, f64)],
    soft: &[(Vector2<f64>, f64)],
    weight: f64,
    u_ref: Vector2<f64>,
    lo: Vector2<f64>,
    hi: Vector2<f64>,
) -> Option<Vector2<f64>> {
    let finite = |v: &Vector2<f64>| v.iter().all(|x| x.is_finite());
    let all_finite =
        |rows: &[(Vector2<f64>, f64)]| rows.iter().all(|(l, r)| finite(l) && r.is_finite());
    if !all_finite(hard) || !all_finite(soft) || !finite(&u_ref) {
        return None;
    }
    let shortfall = |u: Vector2<f64>, (l, r): &(Vector2<f64>, f64)| r - l.dot(&u);
    let clamp = |v: Vector2<f64>| v.zip_zip_map(&lo, &hi, |v, lo, hi| v.clamp(lo, hi));
    let mut box_qp = DenseQp::new(2);
    box_qp.lo = lo.as_slice().to_vec();
    box_qp.hi = hi.as_slice().to_vec();
    box_qp.rows.reserve(hard.len());
    for (l, r) in hard {
        box_qp.rows.push((-l, -r));
    }
    let mut u = if hard.is_empty() {
        clamp(u_ref)
    } else {
        box_qp.p = nalgebra::DMatrix::identity(2, 2) * 2.0;
        box_qp.q.copy_from(&(-2.0 * u_ref));
        match box_qp.solve_planar()? {
            (x, QpStatus::Solved) => clamp(Vector2::new(x[0], x[1])),
            _ => return None,
        }
    };
    let mut breaks = Vec::with_capacity(soft.len());
    for _ in 0..60 {
        // The quadratic model in which the soft rows violated at u count.
        let mut p = Matrix2::identity() * 2.0;
        let mut q = -2.0 * u_ref;
        for row in soft.iter().filter(|row| shortfall(u, row) > 0.0) {
            p += row.0 * row.0.transpose() * (2.0 * weight);
            q -= row.0 * (2.0 * weight * row.1);
        }
        box_qp.p.copy_from(&p);
        box_qp.q.copy_from(&q);
        let (target, QpStatus::Solved) = box_qp.solve_planar()? else {
            return None;
        };
        // Within the box exactly, not only to the solve's tolerance.
        let d = clamp(Vector2::new(target[0], target[1])) - u;
        if d.amax() <= 1e-13 * (1.0 + u.amax()) {
            return Some(u);
        }
        // φ'(t) for φ(t) = objective at u + t d, t in [0, 1].
        let slope = |t: f64| {
            let w = u + d * t;
            let rows_part: f64 = soft
                .iter()
                .map(|row| shortfall(w, row).max(0.0) * row.0.dot(&d))
                .sum();
            2.0 * (w - u_ref).dot(&d) - 2.0 * weight * rows_part
        };
        breaks.clear();
        breaks.extend(soft.iter().filter_map(|row| {
            let t = shortfall(u, row) / row.0.dot(&d);
            (t > 0.0 && t < 1.0).then_some(t)
        }));
        breaks.push(1.0);
        breaks.sort_by(f64::total_cmp);
        let (mut t0, mut s0) = (0.0, slope(0.0));
        if s0 >= 0.0 {
            // No descent left along d but rounding's.
            return Some(u);
        }
        let mut t = 1.0;
        for &t1 in &breaks {
            let s1 = slope(t1);
            if s1 >= 0.0 {
                // φ' is linear on [t0, t1] and crosses zero there.
                t = if s1 > s0 {
                    t0 + (t1 - t0) * (-s0 / (s1 - s0))
                } else {
                    t1
                };
                break;
            }
            (t0, s0) = (t1, s1);
        }
        // Between two points of the box, so in it but for rounding.
        let next = clamp(u + d * t);
        if next == u {
            // The step is below rounding: the slope along d is rounding's alone.
            return Some(u);
        }
        u = next;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_nearly_parallel_rows_meet_far_out() {
        // x1 >= 1 and x1 >= 1 + 1e-7 x0 - 1e-7: nearly the same line, crossing at x0 = 1.
        // The nearest point to (3, 0) holding both is on the second, beyond the crossing.
        let mut qp = DenseQp::new(2);
        qp.p = nalgebra::DMatrix::identity(2, 2) * 2.0;
        qp.q = DVector::from_vec(vec![-6.0, 0.0]);
        qp.rows.push((DVector::from_vec(vec![0.0, -1.0]), -1.0));
        qp.rows
            .push((DVector::from_vec(vec![1e-7, -1.0]), -1.0 + 1e-7));
        let (x, status) = qp.solve_planar().unwrap();
        assert_eq!(status, QpStatus::Solved);
        assert!(qp.violation(x.as_slice()) <= 1e-12, "{x}");
        // The projection onto the second row's line, which (3, 0) is 1 + 2e-7 below along
        // its normal (1e-7, -1): to first order (3 - 1e-7, 1 + 2e-7).
        assert!((x[0] - (3.0 - 1e-7)).abs() < 1e-12, "{x}");
        assert!((x[1] - (1.0 + 2e-7)).abs() < 1e-12, "{x}");
    }

    #[test]
    fn opposed_rows_are_infeasible() {
        let mut qp = DenseQp::new(2);
        qp.p = nalgebra::DMatrix::identity(2, 2);
        qp.rows.push((DVector::from_vec(vec![1.0, 0.0]), -1.0));
        qp.rows.push((DVector::from_vec(vec![-1.0, 0.0]), -1.0));
        assert_eq!(qp.solve_planar().unwrap().1, QpStatus::Infeasible);
    }

    #[test]
    fn least_violation_splits_two_opposed_rows() {
        // u0 >= 1 and u0 <= -1 (as -u0 >= 1), weight 1e4, u_ref 0: by symmetry u0 = 0.
        let rows = [
            (Vector2::new(1.0, 0.0), 1.0),
            (Vector2::new(-1.0, 0.0), 1.0),
        ];
        let u = least_violation(
            &rows,
            1e4,
            Vector2::new(0.0, 0.5),
            Vector2::new(-2.0, -2.0),
            Vector2::new(2.0, 2.0),
        )
        .unwrap();
        assert!(u.x.abs() < 1e-12 && (u.y - 0.5).abs() < 1e-12, "{u}");
    }
}
