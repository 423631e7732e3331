//! The configuration obstacle `CO(q) = O ⊕ (−R(q))` of two convex polyhedra, in
//! H-representation, with the derivatives of its facets with respect to the robot's pose.
//!
//! # Construction
//!
//! Every facet of a Minkowski sum of polyhedra is the sum of a face of one and a vertex of
//! the other, or of an edge of each; its outward normal is a face normal of one, or the
//! normal `e_o × e_r` of an edge pair. In the Gauss map (unit normals on the sphere) a face
//! is a point and an edge the arc between its two faces' normals. So:
//!
//! * **obstacle face `f` + robot corner `j`**: normal `n_f`, with `j` the robot's corner
//!   least along `n_f` (the support of `−R` along `n_f`);
//! * **robot face `k` + obstacle corner `i`**: normal `−m_k` (the face of `−R`), with `i`
//!   the obstacle's corner least along `m_k`;
//! * **obstacle edge `e` + robot edge `g`**: a facet exactly when the arc of `e` and the arc
//!   of the mirrored `g` cross (the test of Gregorius, "The separating axis test between
//!   convex polyhedra", GDC 2013), with normal `±(u_e × w_g)` on `e`'s arc.
//!
//! Each facet's offset is the sum of the two supports, so this is exact: it lists every
//! facet of the CO, and only those (a facet whose plane equals one already listed, as for
//! parallel faces, is listed once). It costs `O(F_o V_r + F_r V_o + E_o (F_r + E_r))` for
//! `F` faces, `V` corners and `E` edges: for two boxes 48 + 48 support dots, then per
//! obstacle edge one dot per robot face, after which a robot edge's arc is rejected by one
//! product unless its faces' dots differ in sign (144 products, 12 · 6 dots). The facets of
//! chosen faces only (those through the closest points, see [`super::distance`]) cost the
//! same per chosen face and edge.
//!
//! # Facet derivatives
//!
//! Write `w_j = p + R v_j` for the robot's world corners, `m_k = R m_k^b` for its world face
//! normals, `r_j = w_j − p` for a corner's arm, and `(δp, ω)` for the pose's tangent (see
//! [`Pose`](super::Pose)): under it `δw_j = δp + ω × r_j` and `δm_k = ω × m_k`. A facet
//! `a · z <= b` is one of:
//!
//! * **obstacle face `f` + robot corner `j`**: `a = n_f`, constant, `b = b_f − n_f · w_j`:
//!   `∂a/∂q = 0`, `∂b/∂p = −n_f`, `∂b/∂ω = n_f × r_j`.
//! * **robot face `k` + obstacle corner `i`**: `a = −m_k` turns with the robot,
//!   `∂a/∂ω = −[a]×` (that is, `δa = ω × a`), `∂a/∂p = 0`; `b = m_k · (w_k − o_i)` for a
//!   corner `w_k` of the face, so `δb = (ω × m_k) · (w_k − o_i) + m_k · (δp + ω × (w_k − p))
//!   = m_k · δp + ω · (m_k × (p − o_i))`: `∂b/∂p = m_k`, `∂b/∂ω = m_k × (p − o_i)`.
//! * **obstacle edge `e` (from `o_e`, along `u`) + robot edge `g` (from `w_g`, along
//!   `w = R w^b`)**: `a = c / |c|` with `c = s (u × w)`, `s = ±1` fixed by the arc test.
//!   `δc = s u × (ω × w) = s ((u · w) I − w uᵀ) ω`, so `∂a/∂ω = (I − a aᵀ) s ((u · w) I −
//!   w uᵀ) / |c|` and `∂a/∂p = 0`; `b = a · (o_e − w_g)`, so `∂b/∂p = −a` and
//!   `∂b/∂ω = (∂a/∂ω)ᵀ (o_e − w_g) − (w_g − p) × a`.
//!
//! For translation all three reduce to the paper's `d_p A^c = 0`, `d_p b^c = −A^c`. The
//! features are piecewise constant in `q`, so these are exact wherever they do not change:
//! everywhere but where two faces are parallel or an arc ends on another (measure zero).

use nalgebra::{Matrix3, Matrix3x6, Vector3, Vector6};

use super::polyhedron::{support, ConvexPolyhedron};
use super::pose::PlacedRobot;

/// Two facet normals closer than this (as `1 − a · a'`) with offsets within it (relative)
/// are one plane.
const SAME_PLANE_EPS: f64 = 1e-12;

/// Which pair of features made a facet of the CO.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Feature {
    /// Obstacle face `face` swept by robot corner `robot_vertex`.
    ObstacleFace {
        /// Index of the obstacle's face.
        face: usize,
        /// Index of the robot's corner.
        robot_vertex: usize,
    },
    /// Robot face `face` (mirrored) swept by obstacle corner `obstacle_vertex`.
    RobotFace {
        /// Index of the robot's face.
        face: usize,
        /// Index of the obstacle's corner.
        obstacle_vertex: usize,
    },
    /// Obstacle edge `obstacle_edge` swept along robot edge `robot_edge`.
    Edges {
        /// Index of the obstacle's edge.
        obstacle_edge: usize,
        /// Index of the robot's edge.
        robot_edge: usize,
        /// Orientation of `u × w` that points out (`±1`).
        sign: i8,
    },
}

/// One facet `a · z <= b` of the CO, `a` a unit outward normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Facet {
    /// Unit outward normal (a row of `A^c`).
    pub a: Vector3<f64>,
    /// Offset (an entry of `b^c`): positive when the origin is on the inner side.
    pub b: f64,
    /// What made it.
    pub feature: Feature,
}

/// `(∂a/∂q, ∂b/∂q)` of one facet, columns `(δp, ω)`.
pub(crate) type FacetDerivative = (Matrix3x6<f64>, Vector6<f64>);

/// Every facet of `CO(q) = O ⊕ (−R(q))` (see the module's documentation).
pub fn facets(robot: &PlacedRobot<'_>, obstacle: &ConvexPolyhedron) -> Vec<Facet> {
    let mut out = Vec::with_capacity(obstacle.faces().len() + robot.shape.faces().len() + 16);
    facets_into(robot, obstacle, &mut out);
    out
}

/// [`facets`] into a buffer the caller keeps, cleared first.
pub fn facets_into(robot: &PlacedRobot<'_>, obstacle: &ConvexPolyhedron, out: &mut Vec<Facet>) {
    facets_of_faces_into(robot, obstacle, ALL_FACES, ALL_FACES, out);
}

/// A set of a polyhedron's faces by index, bit `k` for face `k`: a hull of at most
/// [`MAX_POLYHEDRON_VERTICES`](super::MAX_POLYHEDRON_VERTICES) = 64 corners has at most
/// 2 · 64 − 4 = 124 faces.
pub(crate) type FaceSet = u128;

/// Every face.
pub(crate) const ALL_FACES: FaceSet = FaceSet::MAX;

/// Whether face `k` is in `set`.
#[inline]
pub(crate) fn has_face(set: FaceSet, k: usize) -> bool {
    set >> k & 1 == 1
}

/// The facets of the CO made by the features on the chosen faces only: obstacle faces in
/// `obstacle_faces` (each with the robot's support corner), robot faces in `robot_faces`
/// (each with the obstacle's), and the edge pairs whose two faces on each side are chosen.
/// With [`ALL_FACES`] on both sides, every facet (see the module's documentation); with
/// fewer, a subset of them in the same order, so a polytope that holds the CO.
pub(crate) fn facets_of_faces_into(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    obstacle_faces: FaceSet,
    robot_faces: FaceSet,
    out: &mut Vec<Facet>,
) {
    out.clear();
    let w = robot.vertices();
    let o = obstacle.vertices();
    for (face, f) in obstacle.faces().iter().enumerate() {
        if !has_face(obstacle_faces, face) {
            continue;
        }
        let (robot_vertex, reach) = support(w, &-f.normal);
        out.push(Facet {
            a: f.normal,
            b: f.offset + reach,
            feature: Feature::ObstacleFace { face, robot_vertex },
        });
    }
    let listed = out.len();
    for face in 0..robot.shape.faces().len() {
        if !has_face(robot_faces, face) {
            continue;
        }
        let m = robot.normal(face);
        let (obstacle_vertex, reach) = support(o, &-m);
        let a = -m;
        let b = robot.offset(face) + reach;
        let repeated = out[..listed]
            .iter()
            .any(|g| 1.0 - g.a.dot(&a) <= SAME_PLANE_EPS);
        if !repeated {
            out.push(Facet {
                a,
                b,
                feature: Feature::RobotFace {
                    face,
                    obstacle_vertex,
                },
            });
        }
    }
    let robot_normals = &robot.normals;
    let robot_edges = robot.shape.edges();
    let obstacle_face_list = obstacle.faces();
    // Per obstacle edge, `m_k · (B × A)` for every robot face `k`: the mirrored arc of a
    // robot edge meets the great circle of the obstacle edge's arc exactly when its two
    // faces' values differ in sign, so most pairs are rejected by one product.
    let mut across = [0.0; 2 * super::MAX_POLYHEDRON_VERTICES];
    for (obstacle_edge, e) in obstacle.edges().iter().enumerate() {
        if !(has_face(obstacle_faces, e.left) && has_face(obstacle_faces, e.right)) {
            continue;
        }
        let a_end = obstacle_face_list[e.left].normal;
        let b_end = obstacle_face_list[e.right].normal;
        let bxa = b_end.cross(&a_end);
        let u = o[e.end] - o[e.start];
        for (k, m) in robot_normals.iter().enumerate() {
            across[k] = m.dot(&bxa);
        }
        for (robot_edge, g) in robot_edges.iter().enumerate() {
            // The mirrored arc's ends C = −m_left, D = −m_right.
            let (cba, dba) = (-across[g.left], -across[g.right]);
            let crosses_circle = cba * dba < 0.0;
            if !crosses_circle {
                continue;
            }
            if !(has_face(robot_faces, g.left) && has_face(robot_faces, g.right)) {
                continue;
            }
            let c_end = -robot_normals[g.left];
            let d_end = -robot_normals[g.right];
            let dxc = d_end.cross(&c_end);
            let adc = a_end.dot(&dxc);
            let bdc = b_end.dot(&dxc);
            if !(adc * bdc < 0.0 && cba * bdc > 0.0) {
                continue;
            }
            let wg = w[g.end] - w[g.start];
            let c = u.cross(&wg);
            let norm = c.norm();
            if norm == 0.0 {
                continue;
            }
            let sign: i8 = if c.dot(&(a_end + b_end)) >= 0.0 {
                1
            } else {
                -1
            };
            let a = c * (f64::from(sign) / norm);
            out.push(Facet {
                a,
                b: a.dot(&(o[e.start] - w[g.start])),
                feature: Feature::Edges {
                    obstacle_edge,
                    robot_edge,
                    sign,
                },
            });
        }
    }
}

/// The plane `(a, b)` of a facet with the given feature at the robot's pose, for checks by
/// finite differences with the features held.
pub(crate) fn plane(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    feature: Feature,
) -> (Vector3<f64>, f64) {
    let w = robot.vertices();
    let o = obstacle.vertices();
    match feature {
        Feature::ObstacleFace { face, robot_vertex } => {
            let f = &obstacle.faces()[face];
            (f.normal, f.offset - f.normal.dot(&w[robot_vertex].coords))
        }
        Feature::RobotFace {
            face,
            obstacle_vertex,
        } => {
            let m = robot.normal(face);
            (-m, robot.offset(face) - m.dot(&o[obstacle_vertex].coords))
        }
        Feature::Edges {
            obstacle_edge,
            robot_edge,
            sign,
        } => {
            let e = obstacle.edges()[obstacle_edge];
            let g = robot.shape.edges()[robot_edge];
            let c = (o[e.end] - o[e.start]).cross(&(w[g.end] - w[g.start]));
            let a = c * (f64::from(sign) / c.norm());
            (a, a.dot(&(o[e.start] - w[g.start])))
        }
    }
}

/// `(∂a/∂q, ∂b/∂q)` of a facet in closed form (see the module's documentation).
pub(crate) fn facet_derivative(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    facet: &Facet,
) -> FacetDerivative {
    let w = robot.vertices();
    let o = obstacle.vertices();
    let p = robot.pose.position;
    let mut da = Matrix3x6::zeros();
    let mut db = Vector6::zeros();
    let a = facet.a;
    match facet.feature {
        Feature::ObstacleFace { robot_vertex, .. } => {
            db.fixed_rows_mut::<3>(0).copy_from(&-a);
            db.fixed_rows_mut::<3>(3)
                .copy_from(&a.cross(&robot.arm(robot_vertex)));
        }
        Feature::RobotFace {
            obstacle_vertex, ..
        } => {
            let m = -a;
            da.fixed_columns_mut::<3>(3).copy_from(&-a.cross_matrix());
            db.fixed_rows_mut::<3>(0).copy_from(&m);
            db.fixed_rows_mut::<3>(3)
                .copy_from(&m.cross(&(p - o[obstacle_vertex].coords)));
        }
        Feature::Edges {
            obstacle_edge,
            robot_edge,
            sign,
        } => {
            let e = obstacle.edges()[obstacle_edge];
            let g = robot.shape.edges()[robot_edge];
            let u = o[e.end] - o[e.start];
            let wg = w[g.end] - w[g.start];
            let c_norm = u.cross(&wg).norm();
            let dc = (Matrix3::identity() * u.dot(&wg) - wg * u.transpose()) * f64::from(sign);
            let da_dw = (Matrix3::identity() - a * a.transpose()) * dc / c_norm;
            da.fixed_columns_mut::<3>(3).copy_from(&da_dw);
            let lever = o[e.start] - w[g.start];
            db.fixed_rows_mut::<3>(0).copy_from(&-a);
            let arm = w[g.start].coords - p;
            db.fixed_rows_mut::<3>(3)
                .copy_from(&(da_dw.transpose() * lever - arm.cross(&a)));
        }
    }
    (da, db)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::space::Pose;

    fn numeric(
        shape: &ConvexPolyhedron,
        pose: Pose,
        obstacle: &ConvexPolyhedron,
        feature: Feature,
    ) -> FacetDerivative {
        let h = 1e-6;
        let mut da = Matrix3x6::zeros();
        let mut db = Vector6::zeros();
        for c in 0..6 {
            let mut step = Vector6::zeros();
            step[c] = h;
            let plus = PlacedRobot::new(shape, pose.perturbed(&step));
            let minus = PlacedRobot::new(shape, pose.perturbed(&-step));
            let (ap, bp) = plane(&plus, obstacle, feature);
            let (am, bm) = plane(&minus, obstacle, feature);
            da.set_column(c, &((ap - am) / (2.0 * h)));
            db[c] = (bp - bm) / (2.0 * h);
        }
        (da, db)
    }

    #[test]
    fn every_kind_of_facet_has_its_closed_form_derivative() {
        let robot = ConvexPolyhedron::cuboid(0.4, 0.3, 0.2).unwrap();
        let obstacle = ConvexPolyhedron::new(&[
            [1.0, 0.1, -0.3],
            [2.2, 0.0, 0.1],
            [1.5, 1.1, 0.0],
            [1.6, 0.4, 1.2],
            [1.4, -0.6, 0.7],
        ])
        .unwrap();
        let pose = Pose::normalized([0.1, 0.2, -0.1], [0.9, 0.2, -0.3, 0.25]);
        let placed = PlacedRobot::new(&robot, pose);
        let all = facets(&placed, &obstacle);
        let mut kinds = [0; 3];
        for f in &all {
            kinds[match f.feature {
                Feature::ObstacleFace { .. } => 0,
                Feature::RobotFace { .. } => 1,
                Feature::Edges { .. } => 2,
            }] += 1;
            let (da, db) = facet_derivative(&placed, &obstacle, f);
            let (na, nb) = numeric(&robot, pose, &obstacle, f.feature);
            assert!((da - na).amax() < 1e-7, "{:?}: ∂a {da} vs {na}", f.feature);
            assert!((db - nb).amax() < 1e-7, "{:?}: ∂b {db} vs {nb}", f.feature);
        }
        assert!(kinds.iter().all(|&k| k > 0), "kinds {kinds:?}");
    }

    #[test]
    fn the_facets_of_two_boxes_are_the_box_of_summed_extents() {
        let robot = ConvexPolyhedron::cuboid(0.5, 0.5, 0.5).unwrap();
        let obstacle = ConvexPolyhedron::cuboid(1.0, 2.0, 3.0).unwrap();
        let placed = PlacedRobot::new(&robot, Pose::from_yaw([4.0, 0.0, 0.0], 0.0));
        let all = facets(&placed, &obstacle);
        // Axis-aligned: six planes, the robot's faces repeating the obstacle's.
        assert_eq!(all.len(), 6);
        let along_x = all
            .iter()
            .find(|f| (f.a - Vector3::x()).norm() < 1e-12)
            .unwrap();
        assert!((along_x.b - (1.0 + 0.5 - 4.0)).abs() < 1e-12);
    }
}
