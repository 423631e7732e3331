//! The dual active-set method of Goldfarb and Idnani, for any number of variables.

use nalgebra::{DMatrix, DVector};

use super::{DenseQp, QpStatus};

impl DenseQp {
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
