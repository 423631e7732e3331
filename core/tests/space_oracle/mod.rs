//! Brute-force oracle for the signed distance between two convex polyhedra in 3D.
//!
//! Reference for property tests of the exact implementation, so it is written to be
//! obviously correct rather than fast: no GJK, no EPA, no incremental hull.
//!
//! The configuration obstacle is CO = O ⊕ (−R) = conv{o_i − r_j}; the bodies overlap
//! exactly when the origin lies in the CO, and
//!
//! - origin outside: sd = min over z in CO of |z| (the distance between the bodies);
//! - origin inside: sd = −min_k b_k over the CO's facet planes a_k·z <= b_k (the
//!   penetration depth: the shortest translation of R that separates the bodies).
//!
//! The facet planes come from every triple of difference points whose plane has all
//! points on one side. Outside, the closest point lies on a facet (when the origin's
//! projection falls inside it), on a segment between two CO points, or on a CO point;
//! every such candidate is itself in the CO, so the minimum over them is exact.
//!
//! The facet search is O(N^4) in the number N of difference points. Points certified
//! to lie deep inside the CO are dropped first, which changes no result (a unit test
//! compares with and without): one call then takes about 1 ms for two boxes and
//! 15–25 ms for two 20-vertex polytopes (N = 400; 1.2 s without the pruning), 0.25 s
//! for 40 vertices each, on a 2-core machine in dev or release profile alike.
//!
//! Frames: every vertex list here is in the world frame; `z_star` and `normal` too.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Relative tolerance for "this point lies on this plane", times the CO's radius.
const PLANE_TOL: f64 = 1e-9;
/// Relative tolerance under which a triple of points counts as collinear, times the
/// CO's radius squared (the cross product is quadratic in the scale).
const COLLINEAR_TOL: f64 = 1e-12;

/// Signed distance between a robot and an obstacle, with its witness.
///
/// Invariant: `z_star == -sd * normal` (to rounding), in both cases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OracleSd {
    /// `> 0` disjoint (distance), `< 0` overlapping (minus the penetration depth).
    pub sd: f64,
    /// Critical point z*: the point of the CO's boundary nearest the origin, world frame.
    pub z_star: Vector3<f64>,
    /// The CO's outward unit normal at z*: `−z*/|z*|` outside, the nearest facet's
    /// normal inside (and the most violated facet's normal when the origin is on the
    /// boundary, where `z*` is the origin).
    pub normal: Vector3<f64>,
}

/// A supporting plane of the CO: `a·q <= b` for every point q, `a` the outward unit normal.
#[derive(Debug, Clone)]
struct Facet {
    a: Vector3<f64>,
    b: f64,
    /// Indices of the points on the plane, ascending; they span the facet polygon.
    members: Vec<usize>,
}

/// Signed distance between two convex bodies given by their world-frame vertices.
///
/// The vertex lists may contain interior or repeated points. Panics if either is empty
/// or if all differences are collinear (a test-support function: the caller builds the
/// bodies; a flat CO is fine).
pub fn oracle_sd(robot_world: &[[f64; 3]], obstacle_world: &[[f64; 3]]) -> OracleSd {
    signed_distance(robot_world, obstacle_world, true)
}

/// [`oracle_sd`], optionally without the pruning of deep points (to test the pruning).
fn signed_distance(robot_world: &[[f64; 3]], obstacle_world: &[[f64; 3]], prune: bool) -> OracleSd {
    assert!(
        !robot_world.is_empty() && !obstacle_world.is_empty(),
        "empty body"
    );
    let differences = minkowski_differences(robot_world, obstacle_world);

    // Work about the centroid so that the tolerances are translation invariant.
    let centroid = differences.iter().sum::<Vector3<f64>>() / differences.len() as f64;
    let points: Vec<Vector3<f64>> = differences.iter().map(|p| p - centroid).collect();
    let radius = points.iter().map(|q| q.norm()).fold(0.0, f64::max);
    if radius == 0.0 {
        // Both bodies are single points: the CO is the point `centroid`.
        return outside_result(centroid, None);
    }
    let origin = -centroid;
    let points = if prune {
        without_deep_points(points, radius)
    } else {
        points
    };
    let facets = supporting_planes(&points, radius);

    // Slack of the origin against every facet: positive means strictly inside that plane.
    let (nearest, depth) = facets
        .iter()
        .map(|f| (f, f.b - f.a.dot(&origin)))
        .min_by(|x, y| x.1.total_cmp(&y.1))
        .expect("the differences are not all collinear");
    if depth > 0.0 {
        return OracleSd {
            sd: -depth,
            z_star: depth * nearest.a,
            normal: nearest.a,
        };
    }

    let closest = closest_point(&points, &facets, origin, radius);
    let fallback = (closest - origin).norm() <= PLANE_TOL * radius;
    outside_result(closest + centroid, fallback.then_some(nearest.a))
}

/// The result for an origin on or outside the CO, from the CO point `z_star` nearest it;
/// `boundary_normal` is used when `z_star` is (to tolerance) the origin itself.
fn outside_result(z_star: Vector3<f64>, boundary_normal: Option<Vector3<f64>>) -> OracleSd {
    let sd = z_star.norm();
    let normal = match boundary_normal {
        Some(n) => n,
        None if sd > 0.0 => -z_star / sd,
        None => Vector3::x(),
    };
    OracleSd { sd, z_star, normal }
}

/// All differences `o_i − r_j`, exact duplicates removed.
fn minkowski_differences(robot: &[[f64; 3]], obstacle: &[[f64; 3]]) -> Vec<Vector3<f64>> {
    let mut out: Vec<Vector3<f64>> = Vec::with_capacity(robot.len() * obstacle.len());
    for o in obstacle {
        for r in robot {
            let z = Vector3::from(*o) - Vector3::from(*r);
            if !out.contains(&z) {
                out.push(z);
            }
        }
    }
    out
}

/// Drops the points that lie deep inside the CO, which can be neither on a supporting
/// plane nor nearest an outside origin, so the result does not change; only the cost
/// (the O(N^4) facet search) does.
///
/// "Deep" is certified without trusting any hull: the point lies, by more than
/// `10 * PLANE_TOL * radius`, inside a tetrahedron whose corners are CO points (the
/// apex being a mean of CO points); the tetrahedra come from the hull of the points
/// extreme along 26 directions, and a wrong hull there only makes fewer points go.
fn without_deep_points(points: Vec<Vector3<f64>>, radius: f64) -> Vec<Vector3<f64>> {
    let mut extreme: Vec<Vector3<f64>> = Vec::new();
    for d in (0..27).filter(|&d| d != 13) {
        let u = Vector3::new(
            (d % 3) as f64 - 1.0,
            (d / 3 % 3) as f64 - 1.0,
            (d / 9) as f64 - 1.0,
        );
        let best = points
            .iter()
            .copied()
            .max_by(|p, q| u.dot(p).total_cmp(&u.dot(q)))
            .expect("points are not empty");
        if !extreme.contains(&best) {
            extreme.push(best);
        }
    }
    let apex = extreme.iter().sum::<Vector3<f64>>() / extreme.len() as f64;
    let mut tetrahedra: Vec<[Vector3<f64>; 4]> = Vec::new();
    for f in supporting_planes(&extreme, radius) {
        for (s, &i) in f.members.iter().enumerate() {
            for (t, &j) in f.members.iter().enumerate().skip(s + 1) {
                for &k in &f.members[t + 1..] {
                    tetrahedra.push([apex, extreme[i], extreme[j], extreme[k]]);
                }
            }
        }
    }
    let margin = 10.0 * PLANE_TOL * radius;
    let deep = |q: &Vector3<f64>| tetrahedra.iter().any(|t| inside_by(t, q, margin));
    points.into_iter().filter(|q| !deep(q)).collect()
}

/// Whether `q` lies inside the tetrahedron `t` by more than `margin` from every face.
fn inside_by(t: &[Vector3<f64>; 4], q: &Vector3<f64>, margin: f64) -> bool {
    (0..4).all(|opposite| {
        let [a, b, c] = [1, 2, 3].map(|i| t[(opposite + i) % 4]);
        let Some(n) = (b - a).cross(&(c - a)).try_normalize(0.0) else {
            return false;
        };
        // Height of the opposite corner over the face: a flat tetrahedron holds nothing.
        let height = n.dot(&(t[opposite] - a));
        height.abs() > margin && height.signum() * n.dot(&(q - a)) > margin
    })
}

/// The distinct supporting planes through at least three non-collinear points.
///
/// A flat CO (all points on one plane) yields that plane with both orientations.
fn supporting_planes(points: &[Vector3<f64>], radius: f64) -> Vec<Facet> {
    let tol = PLANE_TOL * radius;
    let mut facets: Vec<Facet> = Vec::new();
    let n = points.len();
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                let normal = (points[j] - points[i]).cross(&(points[k] - points[i]));
                let norm = normal.norm();
                if norm <= COLLINEAR_TOL * radius * radius {
                    continue;
                }
                let a = normal / norm;
                let b = a.dot(&points[i]);
                let (mut above, mut below) = (false, false);
                for q in points {
                    let s = a.dot(q) - b;
                    above |= s > tol;
                    below |= s < -tol;
                    if above && below {
                        break;
                    }
                }
                let orientations: &[f64] = match (above, below) {
                    (true, true) => continue,
                    (false, true) => &[1.0],
                    (true, false) => &[-1.0],
                    (false, false) => &[1.0, -1.0],
                };
                let members: Vec<usize> = (0..n)
                    .filter(|&m| (a.dot(&points[m]) - b).abs() <= tol)
                    .collect();
                for &sign in orientations {
                    let (a, b) = (sign * a, sign * b);
                    // Same member set and same orientation: the same facet.
                    let known = facets
                        .iter()
                        .any(|f| f.members == members && f.a.dot(&a) > 0.0);
                    if !known {
                        facets.push(Facet {
                            a,
                            b,
                            members: members.clone(),
                        });
                    }
                }
            }
        }
    }
    facets
}

/// The CO point nearest `origin`, the origin being on or outside the CO.
fn closest_point(
    points: &[Vector3<f64>],
    facets: &[Facet],
    origin: Vector3<f64>,
    radius: f64,
) -> Vector3<f64> {
    let mut best = points[0];
    let mut consider = |z: Vector3<f64>| {
        if (z - origin).norm_squared() < (best - origin).norm_squared() {
            best = z;
        }
    };
    for &p in points {
        consider(p);
    }
    for (i, &p) in points.iter().enumerate() {
        for &q in &points[i + 1..] {
            consider(closest_on_segment(p, q, origin));
        }
    }
    for f in facets {
        let projection = origin - (f.a.dot(&origin) - f.b) * f.a;
        if in_facet_polygon(points, f, projection, radius) {
            consider(projection);
        }
    }
    best
}

/// The point of the segment `[p, q]` nearest `x`.
fn closest_on_segment(p: Vector3<f64>, q: Vector3<f64>, x: Vector3<f64>) -> Vector3<f64> {
    let e = q - p;
    let len2 = e.norm_squared();
    if len2 == 0.0 {
        return p;
    }
    let t = ((x - p).dot(&e) / len2).clamp(0.0, 1.0);
    p + t * e
}

/// Whether `y`, a point of the facet's plane, lies in the facet polygon: on the inner
/// side of every polygon edge, an edge being a pair of members with every other member
/// on one side of the line through them (within the facet's plane).
fn in_facet_polygon(points: &[Vector3<f64>], facet: &Facet, y: Vector3<f64>, radius: f64) -> bool {
    let tol = PLANE_TOL * radius;
    let m = &facet.members;
    for (s, &i) in m.iter().enumerate() {
        for &j in &m[s + 1..] {
            let e = points[j] - points[i];
            let Some(u) = e.cross(&facet.a).try_normalize(COLLINEAR_TOL * radius) else {
                continue;
            };
            let side = |z: Vector3<f64>| u.dot(&(z - points[i]));
            let (mut above, mut below) = (false, false);
            for &k in m {
                above |= side(points[k]) > tol;
                below |= side(points[k]) < -tol;
            }
            let outside = match (above, below) {
                (true, true) | (false, false) => continue,
                (false, true) => side(y) > tol,
                (true, false) => side(y) < -tol,
            };
            if outside {
                return false;
            }
        }
    }
    true
}

/// Rotates each vertex by the quaternion `(w, x, y, z)`, normalised first, then translates.
pub fn transform(
    vertices: &[[f64; 3]],
    position: [f64; 3],
    quaternion_wxyz: [f64; 4],
) -> Vec<[f64; 3]> {
    let [w, x, y, z] = quaternion_wxyz;
    let rotation = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    let translation = Vector3::from(position);
    vertices
        .iter()
        .map(|v| (rotation * Vector3::from(*v) + translation).into())
        .collect()
}

/// The 8 corners `(±hx, ±hy, ±hz)` of a box centred at the origin, body frame.
pub fn box_vertices(hx: f64, hy: f64, hz: f64) -> Vec<[f64; 3]> {
    let mut out = Vec::with_capacity(8);
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                out.push([sx * hx, sy * hy, sz * hz]);
            }
        }
    }
    out
}

/// Vertices of a random convex body of radius at most `radius`, body frame.
///
/// `coords` holds four numbers in [-1, 1] per vertex (a proptest strategy's output):
/// three give a direction, the fourth a radial factor in [0.7, 1], so most vertices are
/// hull vertices and a few are interior. Directions shorter than 0.1 are skipped.
pub fn random_polytope(coords: &[f64], radius: f64) -> Vec<[f64; 3]> {
    coords
        .chunks_exact(4)
        .filter_map(|c| {
            let d = Vector3::new(c[0], c[1], c[2]);
            let n = d.norm();
            (n >= 0.1).then(|| (d * (radius * (0.85 + 0.15 * c[3]) / n)).into())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Touching unit cubes: nearly repeated differences once made a nearly flat
    /// tetrahedron "contain" boundary points, and pruning them moved the CO's facet.
    #[test]
    fn pruning_keeps_the_facets_of_touching_cubes() {
        let robot = transform(
            &box_vertices(0.5, 0.5, 0.5),
            [1.0, 0.3, 0.2],
            [1.0, 0.0, 0.0, 0.0],
        );
        let obstacle = box_vertices(0.5, 0.5, 0.5);
        assert_eq!(oracle_sd(&robot, &obstacle).sd, 0.0);
        assert_eq!(signed_distance(&robot, &obstacle, false).sd, 0.0);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(16))]

        /// Pruning deep points changes the cost only: same sd, z* and normal.
        #[test]
        fn pruning_changes_nothing(
            r in prop::collection::vec(-1.0..1.0f64, 4 * 10),
            o in prop::collection::vec(-1.0..1.0f64, 4 * 10),
            offset in prop::array::uniform3(-1.5..1.5f64),
        ) {
            let robot = transform(&random_polytope(&r, 1.0), offset, [0.9, 0.1, -0.3, 0.2]);
            let obstacle = random_polytope(&o, 0.7);
            prop_assume!(robot.len() >= 4 && obstacle.len() >= 4);
            let (pruned, full) = (oracle_sd(&robot, &obstacle), signed_distance(&robot, &obstacle, false));
            // Same facets (renumbered): equal to rounding, unless two facets tie, which
            // random bodies do not.
            prop_assert!((pruned.sd - full.sd).abs() < 1e-12, "{pruned:?} {full:?}");
            prop_assert!((pruned.z_star - full.z_star).norm() < 1e-9, "{pruned:?} {full:?}");
        }

        /// The same on axis-aligned boxes on a 0.1 grid: coplanar, nearly collinear and
        /// nearly repeated differences, touching and tied facets (a nearly flat
        /// tetrahedron once pruned boundary points here).
        #[test]
        fn pruning_changes_nothing_on_aligned_boxes(
            h in prop::array::uniform6(1..10u8),
            cube in any::<bool>(),
            offset in prop::array::uniform3(-20..20i8),
        ) {
            // Equal cubes make many differences coincide up to rounding.
            let q = |i: usize| f64::from(if cube { h[0] } else { h[i] }) * 0.1;
            let offset = offset.map(|c| f64::from(c) * 0.1);
            let robot = transform(&box_vertices(q(0), q(1), q(2)), offset, [1.0, 0.0, 0.0, 0.0]);
            let obstacle = box_vertices(q(3), q(4), q(5));
            let (pruned, full) = (oracle_sd(&robot, &obstacle), signed_distance(&robot, &obstacle, false));
            // Ties pick any of the tied facets: compare sd only.
            prop_assert!((pruned.sd - full.sd).abs() < 1e-12, "{pruned:?} {full:?}");
        }
    }
}
