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
//! parallel faces, is listed once). It costs `O(F_o V_r + F_r V_o + E_o E_r)` for `F`
//! faces, `V` corners and `E` edges: for two boxes 48 + 48 support dots, then 144 edge
//! pairs, most rejected by two dots and a product (a robot edge's mirrored arc must cross
//! the great circle of the obstacle edge's). The facets of chosen faces only (those through
//! the closest points, see [`super::distance`]) cost one support per chosen face and the
//! pairs of chosen edges (those whose two faces are chosen) only. For the depth (LP 12),
//! `least_facets_into` bounds each edge's facets' offsets from below by four dots and
//! pairs only the edges whose bound is not above the least face facet's offset.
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

/// A robot face's facet is the plane of an obstacle face's facet, and is listed once, when
/// their normals agree to this (as `1 − a · a'`) and their offsets to this relative to the
/// offset: parallel faces, which make the same facet twice. Nearly parallel faces with
/// offsets apart make two facets; QP (10) leaves out one that is dependent to rounding
/// (see `projection`).
const SAME_PLANE_EPS: f64 = 1e-13;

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

/// The faces in `set` below `count`, in increasing order.
#[inline]
fn faces_in(set: FaceSet, count: usize) -> impl Iterator<Item = usize> {
    // count <= 124 < 128, so the shift is in range.
    let mut bits = set & ((1 << count) - 1);
    std::iter::from_fn(move || {
        (bits != 0).then(|| {
            let k = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            k
        })
    })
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
    let mut supports = [0; MAX_FACES];
    face_facets(
        robot,
        obstacle,
        obstacle_faces,
        robot_faces,
        out,
        &mut supports,
    );
    // The edges whose two faces are chosen: through the chosen faces' edges when they are
    // a few of many, else by a look at every edge.
    let on = |shape: &ConvexPolyhedron, faces: FaceSet| {
        let mut set = EdgeSet::default();
        let both = |k: usize| {
            let e = shape.edges()[k];
            has_face(faces, e.left) && has_face(faces, e.right)
        };
        let count = shape.faces().len();
        let chosen = faces_in(faces, count).count();
        if chosen < 2 {
            // An edge needs two faces chosen.
        } else if 4 * chosen < count {
            for f in faces_in(faces, count) {
                for &k in shape.face_edges(f) {
                    if both(k) {
                        set.insert(k);
                    }
                }
            }
        } else {
            for k in (0..shape.edges().len()).filter(|&k| both(k)) {
                set.insert(k);
            }
        }
        set
    };
    let obstacle_edges = on(obstacle, obstacle_faces);
    let robot_edges = on(robot.shape, robot_faces);
    edge_facets(robot, obstacle, &obstacle_edges, &robot_edges, out);
}

/// The CO's facets but the edge pairs whose offset is provably above the least face facet's,
/// when that least offset `B*` is `>= 0` (the origin on the inner side of every face
/// facet): then the least of these facets is the least of the CO's, the same one, at the
/// same place in the list as in [`facets_into`]'s (LP 12's answer, eq. 13), and `true`.
/// When `B* < 0` the origin is outside the CO: every facet, for QP (10), and `false`.
///
/// # The bound
///
/// An edge pair's facet has a unit normal `a` on the Gauss arc of its obstacle edge `e`
/// (from `n_l` to `n_r`, its faces' normals) and offset `b = h_O(a) + h_(−R)(a)`, the
/// supports of `O` and `−R`. On that arc `h_O(a) = a · o_e` for any point `o_e` of `e`,
/// and `h_(−R)(a) >= −a · w_j` for any robot corner `w_j`, so `b >= a · (o_e − w_j)`. Take
/// `j` the robot's support corner at `n_l` or at `n_r` (the one the face facet of `l` or `r`
/// found). A unit `a` on the arc is `(α n_l + β n_r) / |α n_l + β n_r|`, `α, β >= 0`, where
/// `(α + β) cos(θ/2) <= |α n_l + β n_r| <= α + β` for the arc's angle `θ < π`, and the
/// numerator `α x + β y` (`x = n_l · d`, `y = n_r · d`, `d = o_e − w_j`) is at least
/// `(α + β) min(x, y)`. So `a · d >= min(x, y)` when that is `>= 0`, else
/// `>= min(x, y) / cos(θ/2)`, with `cos(θ/2) = √((1 + n_l · n_r) / 2)`: a lower bound for
/// every facet of `e` whatever the robot edge. The same holds for a robot edge `g`, its
/// mirrored arc from `−m_l` to `−m_r`, and the obstacle's support corners there:
/// `b >= a · (o_i − w_g)`. An edge whose bound exceeds `B*` (by a margin for rounding, far
/// above it) makes no facet below `B*`, so none that can be least, and is left out.
pub(crate) fn least_facets_into(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    out: &mut Vec<Facet>,
) -> bool {
    let mut supports = [0; MAX_FACES];
    face_facets(robot, obstacle, ALL_FACES, ALL_FACES, out, &mut supports);
    let least = out.iter().map(|f| f.b).fold(f64::INFINITY, f64::min);
    let w = robot.vertices();
    let o = obstacle.vertices();
    let every = |n: usize| {
        let mut set = EdgeSet::default();
        (0..n).for_each(|k| set.insert(k));
        set
    };
    if least < 0.0 {
        let obstacle_edges = every(obstacle.edges().len());
        let robot_edges = every(robot.shape.edges().len());
        edge_facets(robot, obstacle, &obstacle_edges, &robot_edges, out);
        return false;
    }
    let scale = 1.0 + obstacle.radius() + robot.shape.radius() + robot.pose.position.norm();
    let cut = least + PRUNE_EPS * scale;
    // The least of a · d over the arc from n1 to n2 is at least this (see above).
    let arc_min = |n1: &Vector3<f64>, n2: &Vector3<f64>, d: Vector3<f64>| {
        let m = n1.dot(&d).min(n2.dot(&d));
        if m >= 0.0 {
            m
        } else {
            m / (0.5 * (1.0 + n1.dot(n2))).max(0.0).sqrt()
        }
    };
    let faces = obstacle.faces();
    let mut obstacle_edges = EdgeSet::default();
    for (k, e) in obstacle.edges().iter().enumerate() {
        let (n_l, n_r) = (&faces[e.left].normal, &faces[e.right].normal);
        // Every obstacle face made a facet, at its own index.
        let corner = |face: usize| match out[face].feature {
            Feature::ObstacleFace { robot_vertex, .. } => w[robot_vertex],
            _ => unreachable!("the obstacle's face facets come first, one per face"),
        };
        let at = o[e.start];
        let bound =
            arc_min(n_l, n_r, at - corner(e.left)).max(arc_min(n_l, n_r, at - corner(e.right)));
        if bound <= cut {
            obstacle_edges.insert(k);
        }
    }
    let normals = robot.normals();
    let mut robot_edges = EdgeSet::default();
    for (k, g) in robot.shape.edges().iter().enumerate() {
        let (c_end, d_end) = (-normals[g.left], -normals[g.right]);
        let at = w[g.start];
        let corner = |face: usize| o[usize::from(supports[face])];
        let bound = arc_min(&c_end, &d_end, corner(g.left) - at).max(arc_min(
            &c_end,
            &d_end,
            corner(g.right) - at,
        ));
        if bound <= cut {
            robot_edges.insert(k);
        }
    }
    edge_facets(robot, obstacle, &obstacle_edges, &robot_edges, out);
    true
}

/// How far above the least face facet's offset an edge's bound must be, as a fraction of
/// the scene's size, for its facets to be left out: far above the rounding of either.
const PRUNE_EPS: f64 = 1e-9;

/// The most faces of a polyhedron: 2 · 64 − 4 = 124.
const MAX_FACES: usize = 2 * super::MAX_POLYHEDRON_VERTICES - 4;

/// A set of a polyhedron's edges by index, bit `k` for edge `k`: a hull of at most 64
/// corners has at most 3 · 64 − 6 = 186 edges.
#[derive(Debug, Clone, Copy, Default)]
struct EdgeSet([u64; 3]);

impl EdgeSet {
    fn insert(&mut self, k: usize) {
        self.0[k >> 6] |= 1 << (k & 63);
    }

    /// The members, in increasing order.
    fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        self.0.iter().enumerate().flat_map(|(word, &bits)| {
            let mut bits = bits;
            std::iter::from_fn(move || {
                (bits != 0).then(|| {
                    let k = bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    64 * word + k
                })
            })
        })
    }
}

/// Into `out`, cleared first: the obstacle faces' facets in `obstacle_faces`, then the robot
/// faces' in `robot_faces` but those on a plane already listed; `supports[k]` is set to the
/// obstacle's support corner of each chosen robot face `k`.
fn face_facets(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    obstacle_faces: FaceSet,
    robot_faces: FaceSet,
    out: &mut Vec<Facet>,
    supports: &mut [u8; MAX_FACES],
) {
    out.clear();
    let w = robot.vertices();
    let o = obstacle.vertices();
    let obstacle_face_list = obstacle.faces();
    for face in faces_in(obstacle_faces, obstacle_face_list.len()) {
        let f = &obstacle_face_list[face];
        let (robot_vertex, reach) = support(w, &-f.normal);
        out.push(Facet {
            a: f.normal,
            b: f.offset + reach,
            feature: Feature::ObstacleFace { face, robot_vertex },
        });
    }
    let listed = out.len();
    for face in faces_in(robot_faces, robot.shape.faces().len()) {
        let m = robot.normal(face);
        let (obstacle_vertex, reach) = support(o, &-m);
        // A corner index is below MAX_POLYHEDRON_VERTICES = 64.
        supports[face] = obstacle_vertex as u8;
        let a = -m;
        let b = robot.offset(face) + reach;
        let facet = Facet {
            a,
            b,
            feature: Feature::RobotFace {
                face,
                obstacle_vertex,
            },
        };
        let repeated = out[..listed].iter().any(|g| {
            1.0 - g.a.dot(&a) <= SAME_PLANE_EPS
                && (g.b - b).abs() <= SAME_PLANE_EPS * (1.0 + b.abs())
        });
        if !repeated {
            out.push(facet);
        }
    }
}

/// Appends the facets of the pairs of an obstacle edge in `obstacle_edges` and a robot edge
/// in `robot_edges` whose Gauss arcs cross, in order of obstacle edge then robot edge.
fn edge_facets(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    obstacle_edges: &EdgeSet,
    robot_edges: &EdgeSet,
    out: &mut Vec<Facet>,
) {
    let w = robot.vertices();
    let o = obstacle.vertices();
    let robot_normals = robot.normals();
    let robot_edge_list = robot.shape.edges();
    let obstacle_face_list = obstacle.faces();
    for obstacle_edge in obstacle_edges.iter() {
        let e = obstacle.edges()[obstacle_edge];
        let a_end = obstacle_face_list[e.left].normal;
        let b_end = obstacle_face_list[e.right].normal;
        let bxa = b_end.cross(&a_end);
        let u = o[e.end] - o[e.start];
        for robot_edge in robot_edges.iter() {
            let g = robot_edge_list[robot_edge];
            // The mirrored arc's ends C = −m_left, D = −m_right: it meets the great circle
            // of the obstacle edge's arc exactly when their sides of it differ, so most
            // pairs are rejected by two dots and a product.
            let c_end = -robot_normals[g.left];
            let d_end = -robot_normals[g.right];
            let (cba, dba) = (c_end.dot(&bxa), d_end.dot(&bxa));
            let crosses_circle = cba * dba < 0.0;
            if !crosses_circle {
                continue;
            }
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

/// `(∂a/∂q, ∂b/∂q)` of a facet in closed form (see the module's documentation); a face
/// facet's plane taken through `point` of the other body (world frame), if given, rather
/// than through its named corner: a robot point for an
/// obstacle face, an obstacle point for a robot face. Where a face or an edge of the other
/// body is parallel to the face, every point of it is on the facet's plane; under rotation
/// the plane follows the one at the critical point, so its derivative is taken there (the
/// formulas of the module's documentation with `w_j` or `o_i` that point).
#[inline]
pub(crate) fn facet_derivative_through(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    facet: &Facet,
    point: Option<Vector3<f64>>,
) -> FacetDerivative {
    let w = robot.vertices();
    let o = obstacle.vertices();
    let p = robot.pose.position;
    let mut da = Matrix3x6::zeros();
    let mut db = Vector6::zeros();
    let a = facet.a;
    match facet.feature {
        Feature::ObstacleFace { robot_vertex, .. } => {
            let arm = point.map_or_else(|| robot.arm(robot_vertex), |r| r - p);
            db.fixed_rows_mut::<3>(0).copy_from(&-a);
            db.fixed_rows_mut::<3>(3).copy_from(&a.cross(&arm));
        }
        Feature::RobotFace {
            obstacle_vertex, ..
        } => {
            let m = -a;
            let at = point.unwrap_or(o[obstacle_vertex].coords);
            da.fixed_columns_mut::<3>(3).copy_from(&-a.cross_matrix());
            db.fixed_rows_mut::<3>(0).copy_from(&m);
            db.fixed_rows_mut::<3>(3).copy_from(&m.cross(&(p - at)));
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
            let (da, db) = facet_derivative_through(&placed, &obstacle, f, None);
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
