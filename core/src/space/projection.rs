//! QP (10) in three variables: the projection of the origin on `{ z : a_k · z <= b_k }`,
//! `min ½ |z|² s.t. A z <= b`, by the dual active-set method of Goldfarb and Idnani with
//! the Hessian the identity. It starts from the unconstrained minimum `z = 0` and adds the
//! most violated constraint at a time, dropping one whose multiplier would turn negative,
//! so it ends, in finitely many steps, with the exact active set and its multipliers.
//!
//! With `N` the active normals (as columns, in the method's `c · z >= d` form, `c = −a`),
//! adding constraint `c_p` moves `z` along `H c_p`, `H = I − N (NᵀN)⁻¹ Nᵀ`, and the
//! multipliers along `−(NᵀN)⁻¹ Nᵀ c_p`.

use nalgebra::{Matrix3, Vector3};

use super::configuration_obstacle::Facet;

/// The projection and the constraints active at it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Projection {
    /// `z*`.
    pub z: Vector3<f64>,
    /// Indices of the active facets (the first `len`).
    pub active: [usize; 3],
    /// Their multipliers `λ_k > 0`: `z* = −Σ λ_k a_k`.
    pub lambda: [f64; 3],
    /// How many are active (1 to 3).
    pub len: usize,
}

/// The projection of the origin on the facets' polytope, or `None` when the method stalls
/// (the step cap; not seen on a CO, whose facets are few and bounded).
pub(crate) fn project_origin(facets: &[Facet]) -> Option<Projection> {
    let scale = 1.0 + facets.iter().map(|f| f.b.abs()).fold(0.0, f64::max);
    let feas_tol = 1e-13 * scale;
    let mut z = Vector3::zeros();
    let mut active = [0usize; 3];
    let mut u = [0.0; 3];
    let mut len = 0;
    let max_steps = 10 * facets.len() + 30;
    let mut steps = 0;
    loop {
        // Most violated: s = b − a · z < 0.
        let mut worst: Option<(usize, f64)> = None;
        for (k, f) in facets.iter().enumerate() {
            if active[..len].contains(&k) {
                continue;
            }
            let s = f.b - f.a.dot(&z);
            if s < -feas_tol && worst.is_none_or(|(_, w)| s < w) {
                worst = Some((k, s));
            }
        }
        let Some((p, mut s_p)) = worst else {
            return (len > 0).then_some(Projection {
                z,
                active,
                lambda: u,
                len,
            });
        };
        let c_p = -facets[p].a;
        let mut u_p = 0.0;
        loop {
            steps += 1;
            if steps > max_steps {
                return None;
            }
            let (step, r) = directions(facets, &active[..len], &c_p)?;
            // Largest dual step that keeps the active multipliers nonnegative.
            let mut t1: Option<(f64, usize)> = None;
            for i in 0..len {
                if r[i] > 0.0 {
                    let t = u[i] / r[i];
                    if t1.is_none_or(|(best, _)| t < best) {
                        t1 = Some((t, i));
                    }
                }
            }
            let along = step.dot(&c_p);
            let t2 = (len < 3 && along > 1e-10 * c_p.norm_squared()).then(|| -s_p / along);
            match (t1, t2) {
                (None, None) => return None,
                (Some((t, k)), None) => {
                    for i in 0..len {
                        u[i] -= t * r[i];
                    }
                    u_p += t;
                    remove(&mut active, &mut u, &mut len, k);
                }
                (t1, Some(t2)) => {
                    let (t, drop) = match t1 {
                        Some((t1, k)) if t1 < t2 => (t1, Some(k)),
                        _ => (t2, None),
                    };
                    z += step * t;
                    for i in 0..len {
                        u[i] -= t * r[i];
                    }
                    u_p += t;
                    s_p = c_p.dot(&z) + facets[p].b;
                    match drop {
                        Some(k) => remove(&mut active, &mut u, &mut len, k),
                        None => {
                            active[len] = p;
                            u[len] = u_p;
                            len += 1;
                            break;
                        }
                    }
                }
            }
        }
    }
}

fn remove(active: &mut [usize; 3], u: &mut [f64; 3], len: &mut usize, k: usize) {
    for i in k..*len - 1 {
        active[i] = active[i + 1];
        u[i] = u[i + 1];
    }
    *len -= 1;
}

/// Primal step `H c_p` and dual step `(NᵀN)⁻¹ Nᵀ c_p` for adding `c_p` to the active set.
fn directions(
    facets: &[Facet],
    active: &[usize],
    c_p: &Vector3<f64>,
) -> Option<(Vector3<f64>, [f64; 3])> {
    let mut r = [0.0; 3];
    match active.len() {
        0 => Some((*c_p, r)),
        1 => {
            let n1 = -facets[active[0]].a;
            let coef = n1.dot(c_p) / n1.norm_squared();
            r[0] = coef;
            Some((c_p - n1 * coef, r))
        }
        2 => {
            let n1 = -facets[active[0]].a;
            let n2 = -facets[active[1]].a;
            let (g11, g12, g22) = (n1.dot(&n1), n1.dot(&n2), n2.dot(&n2));
            let det = g11 * g22 - g12 * g12;
            if det <= 1e-14 * g11 * g22 {
                return None;
            }
            let (h1, h2) = (n1.dot(c_p), n2.dot(c_p));
            r[0] = (g22 * h1 - g12 * h2) / det;
            r[1] = (g11 * h2 - g12 * h1) / det;
            Some((c_p - n1 * r[0] - n2 * r[1], r))
        }
        _ => {
            let n = Matrix3::from_columns(&[
                -facets[active[0]].a,
                -facets[active[1]].a,
                -facets[active[2]].a,
            ]);
            let inv = n.try_inverse()?;
            let x = inv * c_p;
            r.copy_from_slice(x.as_slice());
            Some((Vector3::zeros(), r))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::space::configuration_obstacle::Feature;

    fn facet(a: [f64; 3], b: f64) -> Facet {
        Facet {
            a: Vector3::from(a).normalize(),
            b,
            feature: Feature::ObstacleFace {
                face: 0,
                robot_vertex: 0,
            },
        }
    }

    #[test]
    fn the_origin_projects_on_a_face_an_edge_or_a_corner_of_a_cube() {
        // The cube [1, 3] x [1, 3] x [1, 3]: facets x <= 3, −x <= −1, ...
        let mut cube = Vec::new();
        for axis in 0..3 {
            let mut a = [0.0; 3];
            a[axis] = 1.0;
            cube.push(facet(a, 3.0));
            a[axis] = -1.0;
            cube.push(facet(a, -1.0));
        }
        let p = project_origin(&cube).unwrap();
        assert_eq!(p.len, 3);
        assert!((p.z - Vector3::new(1.0, 1.0, 1.0)).norm() < 1e-14);
        // Shifted so the origin faces an edge, then a face.
        let shift = |c: &[Facet], d: Vector3<f64>| -> Vec<Facet> {
            c.iter()
                .map(|f| Facet {
                    b: f.b + f.a.dot(&d),
                    ..*f
                })
                .collect()
        };
        let p = project_origin(&shift(&cube, Vector3::new(-2.0, 0.0, 0.0))).unwrap();
        assert_eq!(p.len, 2);
        assert!((p.z - Vector3::new(0.0, 1.0, 1.0)).norm() < 1e-14);
        let p = project_origin(&shift(&cube, Vector3::new(-2.0, -2.0, 0.0))).unwrap();
        assert_eq!(p.len, 1);
        assert!((p.z - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-14);
        assert!((p.lambda[0] - 1.0).abs() < 1e-14);
    }
}
