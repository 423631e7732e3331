//! Projections of the origin on a polytope in three variables.
//!
//! QP (10) on the H-representation, `min ½ |z|² s.t. A z <= b`, is solved by the dual
//! active-set method of Goldfarb and Idnani with the Hessian the identity. It starts from
//! the unconstrained minimum `z = 0` and adds the most violated constraint at a time,
//! dropping one whose multiplier would turn negative, so it ends, in finitely many steps,
//! with the exact active set and its multipliers.
//!
//! With `N` the active normals (as columns, in the method's `c · z >= d` form, `c = −a`),
//! adding constraint `c_p` moves `z` along `H c_p`, `H = I − N (NᵀN)⁻¹ Nᵀ`, and the
//! multipliers along `−(NᵀN)⁻¹ Nᵀ c_p`.
//!
//! [`closest_points`] finds the same point from the corners alone (GJK, with the closest
//! point of a simplex by Voronoi regions as in Ericson, "Real-Time Collision Detection"
//! §5.1): not the facets, but a pair of points of the two bodies whose difference it is,
//! which names the few features whose facets can be active.

use nalgebra::{Matrix3, Point3, Vector3};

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

/// A constraint whose step along its normal, left by the active ones, is below this
/// fraction of its normal's square is in their span: two facets at an angle `θ` leave
/// `θ²`, so this tells facets apart down to `θ = 1e-7` rad.
const DEPENDENT_REL: f64 = 1e-14;

/// The largest violation, relative to the facets' scale, of a dependent constraint that is
/// left out as redundant. Two supporting planes of the CO at an angle `θ < 1e-7` have
/// offsets within `θ` times its size of each other, so this covers them; leaving one out
/// grows the polytope, so the distance found is at most this much short (conservative).
const REDUNDANT_REL: f64 = 1e-6;

/// The most constraints left out as redundant in one projection.
const MAX_REDUNDANT: usize = 8;

/// The projection of the origin on the facets' polytope, or `None` when the method stalls
/// (the step cap; not seen on a CO, whose facets are few and bounded).
pub(crate) fn project_origin(facets: &[Facet]) -> Option<Projection> {
    let scale = 1.0 + facets.iter().map(|f| f.b.abs()).fold(0.0, f64::max);
    let feas_tol = 1e-13 * scale;
    let mut z = Vector3::zeros();
    let mut active = [0usize; 3];
    let mut u = [0.0; 3];
    let mut len = 0;
    // Constraints left out as redundant: violated by at most `REDUNDANT_REL · scale` and
    // parallel to the active ones to rounding (see below).
    let mut redundant = [usize::MAX; MAX_REDUNDANT];
    let mut redundant_len = 0;
    let max_steps = 10 * facets.len() + 30;
    let mut steps = 0;
    loop {
        // Most violated: s = b − a · z < 0.
        let mut worst: Option<(usize, f64)> = None;
        // Nothing active yet, the origin is outside by less than the tolerance (it
        // touches): the first constraint is taken at any violation, so the projection is
        // never empty.
        let tol = if len == 0 { 0.0 } else { feas_tol };
        for (k, f) in facets.iter().enumerate() {
            let s = f.b - f.a.dot(&z);
            // The active and redundant constraints are passed over; asked only of the few
            // violated ones.
            if s < -tol
                && worst.is_none_or(|(_, w)| s < w)
                && !active[..len].contains(&k)
                && !redundant[..redundant_len].contains(&k)
            {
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
            let t2 = (len < 3 && along > DEPENDENT_REL * c_p.norm_squared()).then(|| -s_p / along);
            match (t1, t2) {
                // `c_p` is in the span of the active normals to rounding, and no active
                // constraint can make room: a plane parallel to the active ones within
                // rounding (two facets of the CO that are one plane but for rounding, as
                // an edge pair whose arc ends on a face normal). Violated by a hair, it is
                // redundant and left out; else the method has failed.
                (None, None)
                    if u_p == 0.0
                        && s_p >= -REDUNDANT_REL * scale
                        && redundant_len < MAX_REDUNDANT =>
                {
                    redundant[redundant_len] = p;
                    redundant_len += 1;
                    break;
                }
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

/// The closest points of an obstacle and a robot, both given by their world corners.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ClosestPoints {
    /// The obstacle's point `o*`.
    pub obstacle: Vector3<f64>,
    /// The robot's point `r*`; `o* − r*` is the CO's point nearest the origin.
    pub robot: Vector3<f64>,
}

/// One corner of a GJK simplex: `o_i − r_j` and where it came from.
#[derive(Debug, Clone, Copy)]
struct Corner {
    y: Vector3<f64>,
    i: usize,
    j: usize,
}

/// GJK's steps at most; a polytope pair converges in a handful.
const GJK_MAX_STEPS: usize = 64;

/// The closest points of `obstacle` and `robot` (their corners), when the two are apart by
/// more than `apart`; `None` when they are closer, overlap, or GJK does not settle (the
/// caller then builds every facet). The points are exact to rounding when GJK settles on
/// the final simplex, which for polytopes it does in finitely many steps. GJK starts from
/// the CO's corner least along `towards`, a guess at the direction from the robot to the
/// obstacle (any direction is correct; a good one saves steps).
pub(crate) fn closest_points(
    obstacle: &[Point3<f64>],
    robot: &[Point3<f64>],
    apart: f64,
    towards: &Vector3<f64>,
) -> Option<ClosestPoints> {
    let corner = |i: usize, j: usize| Corner {
        y: obstacle[i].coords - robot[j].coords,
        i,
        j,
    };
    let (i0, _) = super::polyhedron::support(obstacle, &-towards);
    let (j0, _) = super::polyhedron::support(robot, towards);
    let mut simplex = [corner(i0, j0); 4];
    let mut weights = [1.0, 0.0, 0.0, 0.0];
    let mut len = 1;
    let mut v = simplex[0].y;
    for _ in 0..GJK_MAX_STEPS {
        let vv = v.norm_squared();
        // The CO's corner least along v: the obstacle's least, minus the robot's most.
        let (i, _) = super::polyhedron::support(obstacle, &-v);
        let (j, _) = super::polyhedron::support(robot, &v);
        let w = corner(i, j);
        // v · w / |v| bounds the distance from below; v itself from above.
        let gap = vv - v.dot(&w.y);
        let known = simplex[..len].iter().any(|c| c.i == i && c.j == j);
        if gap <= 1e-14 * vv || known {
            if v.dot(&w.y) <= apart * vv.sqrt() {
                return None;
            }
            let mut point = ClosestPoints {
                obstacle: Vector3::zeros(),
                robot: Vector3::zeros(),
            };
            for (c, &l) in simplex[..len].iter().zip(&weights) {
                point.obstacle += obstacle[c.i].coords * l;
                point.robot += robot[c.j].coords * l;
            }
            return Some(point);
        }
        simplex[len] = w;
        len += 1;
        let (next, next_weights, next_len) = closest_on_simplex(&simplex[..len])?;
        let progress = next.norm_squared() < vv;
        if !progress {
            // No progress (rounding at the floor), or a flat simplex.
            return None;
        }
        v = next;
        let old = simplex;
        for k in 0..next_len {
            simplex[k] = old[next_weights[k].0];
            weights[k] = next_weights[k].1;
        }
        len = next_len;
    }
    None
}

/// The point of the simplex nearest the origin, with the corners that span it (index into
/// `s`, weight); `None` when the origin is inside a tetrahedron or the simplex is flat.
#[allow(clippy::type_complexity)]
fn closest_on_simplex(s: &[Corner]) -> Option<(Vector3<f64>, [(usize, f64); 4], usize)> {
    let mut out = [(0, 0.0); 4];
    match s.len() {
        2 => {
            let (a, b) = (s[0].y, s[1].y);
            let ab = b - a;
            let t = -a.dot(&ab) / ab.norm_squared();
            Some(if t <= 0.0 {
                out[0] = (0, 1.0);
                (a, out, 1)
            } else if t >= 1.0 {
                out[0] = (1, 1.0);
                (b, out, 1)
            } else {
                out[0] = (0, 1.0 - t);
                out[1] = (1, t);
                (a + ab * t, out, 2)
            })
        }
        3 => {
            let (z, w, n) = closest_on_triangle(s[0].y, s[1].y, s[2].y);
            for k in 0..n {
                out[k] = ([0, 1, 2][w[k].0], w[k].1);
            }
            Some((z, out, n))
        }
        4 => {
            let mut best: Option<(Vector3<f64>, [(usize, f64); 4], usize)> = None;
            for (face, opposite) in [
                ([0, 1, 2], 3),
                ([0, 2, 3], 1),
                ([0, 3, 1], 2),
                ([1, 3, 2], 0),
            ] {
                let [a, b, c] = face.map(|k| s[k].y);
                let n = (b - a).cross(&(c - a));
                let origin_side = -a.dot(&n);
                let opposite_side = (s[opposite].y - a).dot(&n);
                if origin_side * opposite_side >= 0.0 {
                    continue;
                }
                let (z, w, len) = closest_on_triangle(a, b, c);
                if best.is_none_or(|(bz, _, _)| z.norm_squared() < bz.norm_squared()) {
                    let mut mapped = [(0, 0.0); 4];
                    for k in 0..len {
                        mapped[k] = (face[w[k].0], w[k].1);
                    }
                    best = Some((z, mapped, len));
                }
            }
            best
        }
        _ => None,
    }
}

/// The point of triangle `abc` nearest the origin, with its corners (0, 1, 2 for a, b, c)
/// and weights.
fn closest_on_triangle(
    a: Vector3<f64>,
    b: Vector3<f64>,
    c: Vector3<f64>,
) -> (Vector3<f64>, [(usize, f64); 3], usize) {
    let mut w = [(0, 0.0); 3];
    let (ab, ac) = (b - a, c - a);
    let (d1, d2) = (-ab.dot(&a), -ac.dot(&a));
    if d1 <= 0.0 && d2 <= 0.0 {
        w[0] = (0, 1.0);
        return (a, w, 1);
    }
    let (d3, d4) = (-ab.dot(&b), -ac.dot(&b));
    if d3 >= 0.0 && d4 <= d3 {
        w[0] = (1, 1.0);
        return (b, w, 1);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let t = d1 / (d1 - d3);
        w[0] = (0, 1.0 - t);
        w[1] = (1, t);
        return (a + ab * t, w, 2);
    }
    let (d5, d6) = (-ab.dot(&c), -ac.dot(&c));
    if d6 >= 0.0 && d5 <= d6 {
        w[0] = (2, 1.0);
        return (c, w, 1);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let t = d2 / (d2 - d6);
        w[0] = (0, 1.0 - t);
        w[1] = (2, t);
        return (a + ac * t, w, 2);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        let t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        w[0] = (1, 1.0 - t);
        w[1] = (2, t);
        return (b + (c - b) * t, w, 2);
    }
    let denom = 1.0 / (va + vb + vc);
    let (tb, tc) = (vb * denom, vc * denom);
    w[0] = (0, 1.0 - tb - tc);
    w[1] = (1, tb);
    w[2] = (2, tc);
    (a + ab * tb + ac * tc, w, 3)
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
