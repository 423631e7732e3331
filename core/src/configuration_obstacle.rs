//! The configuration obstacle `CO(q) = O ⊕ (−R(q))` in M_D-space (paper eq. 6, Lemma 2),
//! with the analytic derivatives of its facets with respect to the robot pose.
//!
//! # Facet derivatives under rotation
//!
//! The paper differentiates `A^c, b^c` analytically only for translation and calls the
//! rotational case open (Sec. IV-D). It is closed here by tracking, for every facet of the
//! edge merge, the two features that made it. Write `w_j = p + Rot(θ) v_j` for the robot's
//! world vertices, `m_j = Rot(θ) m_j^b` for its world edge normals, and `J = Rot(π/2)`, so
//! `d/dθ Rot(θ) = J Rot(θ)`. A facet `a · z <= b` of the CO is one of:
//!
//! * **obstacle edge `i` + robot vertex `j`**: the facet is obstacle edge `i` shifted by
//!   `−w_j`. Its normal is the obstacle's, `a = n_i`, constant; its offset is
//!   `b = b_i − n_i · w_j`, so `∂b/∂p = −n_i` and `∂b/∂θ = −n_i · J Rot(θ) v_j`.
//! * **robot edge `j` + obstacle vertex `i`**: the facet is the mirrored robot edge shifted
//!   by `o_i`. Its normal turns with the robot, `a = −m_j`, so `∂a/∂p = 0` and
//!   `∂a/∂θ = J a`; its offset is `b = m_j · (w_j − o_i)`, so `∂b/∂p = m_j` and
//!   `∂b/∂θ = (J m_j) · (w_j − o_i) + m_j · J Rot(θ) v_j`.
//!
//! For translation both reduce to the paper's `d_p A^c = 0`, `d_p b^c = −A^c`. The features
//! of the merge are piecewise constant in `q`: these formulas are exact wherever the merge
//! order does not change, that is everywhere except where an obstacle edge and a robot edge
//! are exactly parallel (a measure-zero set of headings). There the two facets coincide and
//! are merged into one ([`FeatureKind::ParallelEdges`]); its derivative is taken as the
//! obstacle-edge form with the robot vertex at the start of the robot edge, one of the
//! one-sided derivatives.

use nalgebra::{Matrix2x3, Point2, Vector2, Vector3};

use crate::polygon::{cross, ConvexPolygon};
use crate::pose::{perp, PlacedRobot};

mod facet_list;
mod merge;

use facet_list::FacetList;
pub(crate) use merge::{make_facet, merge_step, Merge, Step};

/// Two edges whose normal angles differ by less than this (radians) are treated as
/// parallel and merged into one facet.
const PARALLEL_EPS: f64 = 1e-12;

/// Which kind of feature pair made a facet of the CO.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FeatureKind {
    /// Obstacle edge `obstacle` swept by robot vertex `robot`.
    ObstacleEdge,
    /// Robot edge `robot` (mirrored) swept by obstacle vertex `obstacle`.
    RobotEdge,
    /// Obstacle edge `obstacle` and robot edge `robot`, exactly parallel, merged.
    ParallelEdges,
}

/// The features of the robot and the obstacle that make one facet of the CO. Edge `k`
/// of a polygon runs from its vertex `k` to `k + 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Feature {
    /// What the two indices name.
    pub kind: FeatureKind,
    /// Obstacle edge (`ObstacleEdge`, `ParallelEdges`) or vertex (`RobotEdge`).
    pub obstacle: usize,
    /// Robot vertex (`ObstacleEdge`) or edge (`RobotEdge`, `ParallelEdges`).
    pub robot: usize,
}

/// One facet `a · z <= b` of the CO, with `a` a unit outward normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Facet {
    /// Unit outward normal `a_k` (a row of `A^c`).
    pub a: Vector2<f64>,
    /// Offset `b_k` (an entry of `b^c`): the signed distance of the facet's line from the
    /// origin along `a`, positive when the origin is on the inner side.
    pub b: f64,
    /// What made it.
    pub feature: Feature,
}

/// A vertex of the CO, `o_i − w_j`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoVertex {
    /// Its position in M_D-space.
    pub point: Point2<f64>,
    /// Index `i` of the obstacle vertex.
    pub obstacle_vertex: usize,
    /// Index `j` of the robot vertex.
    pub robot_vertex: usize,
}

/// `CO(q) = O ⊕ (−R(q))`, counter-clockwise. Facet `k` runs from vertex `k` to `k + 1`.
/// The robot and the obstacle collide iff the origin lies inside it (Lemma 1).
#[derive(Debug, Clone)]
pub struct ConfigurationObstacle<'a> {
    robot: &'a PlacedRobot<'a>,
    obstacle: &'a ConvexPolygon,
    /// Facet `k` starts at CO vertex `o_i − w_j` with `(i, j) = (feature.obstacle,
    /// feature.robot)`, for every kind of feature, so the vertices need no storage.
    /// Inline, with no allocation, for pairs of up to 16 vertices in all.
    facets: FacetList,
}

impl<'a> ConfigurationObstacle<'a> {
    /// Computes the CO by the O(n + m) merge of edges sorted by angle (Lemma 2). Allocates
    /// only when the two polygons have more than 16 vertices in all.
    pub fn new(robot: &'a PlacedRobot<'a>, obstacle: &'a ConvexPolygon) -> Self {
        let capacity = obstacle.len() + robot.shape.len();
        let mut facets = FacetList::collect(Merge::new(robot, obstacle), capacity);
        let list = facets.as_slice();
        let n = list.len();
        if let Some(merged) = wrap_around(robot, obstacle, &list[0], start(&list[1]), &list[n - 1])
        {
            facets.pop();
            facets.as_mut_slice()[0] = merged;
        }
        Self {
            robot,
            obstacle,
            facets,
        }
    }

    /// Vertex `k` (where facet `k` starts).
    pub fn vertex(&self, k: usize) -> CoVertex {
        vertex_of(self.robot, self.obstacle, &self.facets()[k])
    }

    /// Position of vertex `k` in M_D-space.
    #[inline]
    pub fn vertex_point(&self, k: usize) -> Point2<f64> {
        let f = &self.facets()[k].feature;
        Point2::from(self.obstacle.vertices()[f.obstacle] - self.robot.vertex(f.robot))
    }

    /// The vertices, counter-clockwise.
    pub fn vertices(&self) -> Vec<CoVertex> {
        (0..self.len()).map(|k| self.vertex(k)).collect()
    }

    /// The facets; facet `k` runs from vertex `k` to `k + 1`.
    pub fn facets(&self) -> &[Facet] {
        self.facets.as_slice()
    }

    /// Number of facets (equal to the number of vertices).
    pub fn len(&self) -> usize {
        self.facets().len()
    }

    /// Always false: a CO has at least three facets.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The placed robot this CO was computed for.
    pub fn robot(&self) -> &PlacedRobot<'a> {
        self.robot
    }

    /// The obstacle this CO was computed for.
    pub fn obstacle(&self) -> &ConvexPolygon {
        self.obstacle
    }

    /// `(∂a_k/∂q, ∂b_k/∂q)` of facet `k`, columns in the order `q = (x, y, θ)`
    /// (the paper's `d_q A^c`, `d_q b^c` for one row).
    pub fn facet_derivative(&self, k: usize) -> (Matrix2x3<f64>, Vector3<f64>) {
        facet_derivative(self.robot, self.obstacle, &self.facets()[k])
    }

    /// World witness points `(on robot, on obstacle)` for a point `z` on facet `k`:
    /// the pair whose difference `obstacle − robot` is `z`.
    pub fn witnesses_on_facet(&self, k: usize, z: &Vector2<f64>) -> (Point2<f64>, Point2<f64>) {
        let start = self.facets()[k].feature;
        let end = self.facets()[(k + 1) % self.len()].feature;
        witnesses_on_facet(
            self.robot,
            self.obstacle,
            (start.obstacle, start.robot),
            (end.obstacle, end.robot),
            z,
        )
    }
}

/// The merge starts at the least normal angle of each polygon. When a normal of one lies
/// within rounding of angle 0, it may sort last in one polygon while its parallel partner
/// sorts first in the other; the two then sit at the two ends of the facet list as
/// collinear facets. Returns the one facet they merge into, as the merge does everywhere
/// else; it replaces `first` and `last` is dropped. `second` is where the second facet
/// starts, `(obstacle vertex, robot vertex)`.
pub(crate) fn wrap_around(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
    first: &Facet,
    second: (usize, usize),
    last: &Facet,
) -> Option<Facet> {
    let (f, l) = (first.feature, last.feature);
    let (o_edge, r_edge) = match (f.kind, l.kind) {
        (FeatureKind::ObstacleEdge, FeatureKind::RobotEdge) => (f.obstacle, l.robot),
        (FeatureKind::RobotEdge, FeatureKind::ObstacleEdge) => (l.obstacle, f.robot),
        _ => return None,
    };
    let feature = Feature {
        kind: FeatureKind::ParallelEdges,
        obstacle: o_edge,
        robot: r_edge,
    };
    let point = |(i, j): (usize, usize)| obstacle.vertices()[i] - robot.vertex(j);
    let d_last = point(start(first)) - point(start(last));
    let d_first = point(second) - point(start(first));
    if d_last.dot(&d_first) <= 0.0 {
        return None;
    }
    let c = cross(&d_last, &d_first);
    if c.abs() > PARALLEL_EPS * d_last.norm() * d_first.norm() {
        return None;
    }
    // The merged facet starts where the last one did: (o_edge, r_edge) is that vertex.
    let (a, b) = plane(robot, obstacle, feature);
    Some(Facet { a, b, feature })
}

/// Where a facet starts, `(obstacle vertex, robot vertex)`.
#[inline]
fn start(facet: &Facet) -> (usize, usize) {
    (facet.feature.obstacle, facet.feature.robot)
}

fn vertex_of(robot: &PlacedRobot<'_>, obstacle: &ConvexPolygon, facet: &Facet) -> CoVertex {
    let (i, j) = (facet.feature.obstacle, facet.feature.robot);
    CoVertex {
        point: Point2::from(obstacle.vertices()[i] - robot.vertex(j)),
        obstacle_vertex: i,
        robot_vertex: j,
    }
}

/// World witness points `(on robot, on obstacle)` for a point `z` on the facet that runs
/// from CO vertex `start` to CO vertex `end`, each given as `(obstacle vertex, robot
/// vertex)`. Where one side's feature is a vertex (the facet of one edge) that vertex is
/// its witness and the other is `z` away; only a facet of two parallel edges places both
/// along their edges.
#[inline]
pub(crate) fn witnesses_on_facet(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
    start: (usize, usize),
    end: (usize, usize),
    z: &Vector2<f64>,
) -> (Point2<f64>, Point2<f64>) {
    let o = obstacle.vertices();
    if start.1 == end.1 {
        let w = robot.vertex(start.1);
        return (w, w + z);
    }
    if start.0 == end.0 {
        let v = o[start.0];
        return (v - z, v);
    }
    let (ws, we) = (robot.vertex(start.1), robot.vertex(end.1));
    let p = o[start.0] - ws;
    let d = (o[end.0] - we) - p;
    let t = ((z - p).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
    let lerp = |p: &Point2<f64>, q: &Point2<f64>| p + (q - p) * t;
    (lerp(&ws, &we), lerp(&o[start.0], &o[end.0]))
}

/// The plane `(a, b)` of the facet that `feature` makes, at the robot's current pose.
pub(crate) fn plane(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
    feature: Feature,
) -> (Vector2<f64>, f64) {
    let (i, j) = (feature.obstacle, feature.robot);
    match feature.kind {
        FeatureKind::ObstacleEdge | FeatureKind::ParallelEdges => {
            let n = obstacle.normals()[i];
            (n, obstacle.offsets()[i] - n.dot(&robot.vertex(j).coords))
        }
        FeatureKind::RobotEdge => {
            let m = robot.normal(j);
            (-m, m.dot(&(robot.vertex(j) - obstacle.vertices()[i])))
        }
    }
}

/// Analytic `(∂a/∂q, ∂b/∂q)` of one facet; see the module docs for the derivation.
#[inline]
pub(crate) fn facet_derivative(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
    facet: &Facet,
) -> (Matrix2x3<f64>, Vector3<f64>) {
    let (i, j) = (facet.feature.obstacle, facet.feature.robot);
    match facet.feature.kind {
        FeatureKind::ObstacleEdge | FeatureKind::ParallelEdges => {
            let n = obstacle.normals()[i];
            let db_dtheta = -n.dot(&perp(&robot.arm(j)));
            (Matrix2x3::zeros(), Vector3::new(-n.x, -n.y, db_dtheta))
        }
        FeatureKind::RobotEdge => {
            let m = robot.normal(j);
            let a = -m;
            let mut da = Matrix2x3::zeros();
            da.set_column(2, &perp(&a));
            let rel = robot.vertex(j) - obstacle.vertices()[i];
            let db_dtheta = perp(&m).dot(&rel) + m.dot(&perp(&robot.arm(j)));
            (da, Vector3::new(m.x, m.y, db_dtheta))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose;

    fn square(side: f64) -> ConvexPolygon {
        ConvexPolygon::rectangle(side, side).unwrap()
    }

    #[test]
    fn square_minus_square_merges_parallel_edges() {
        let o = square(2.0);
        let shape = square(1.0);
        let robot = PlacedRobot::new(&shape, Pose::new(5.0, 0.0, 0.0));
        let co = ConfigurationObstacle::new(&robot, &o);
        assert_eq!(co.len(), 4);
        assert!(co
            .facets()
            .iter()
            .all(|f| f.feature.kind == FeatureKind::ParallelEdges));
        // CO = square of side 3 centred at (-5, 0).
        let xs: Vec<f64> = co.vertices().iter().map(|v| v.point.x).collect();
        let min = xs.iter().cloned().fold(f64::INFINITY, f64::min);
        let max = xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        assert!((min + 6.5).abs() < 1e-12 && (max + 3.5).abs() < 1e-12);
    }

    #[test]
    fn generic_pair_has_n_plus_m_facets_each_tight_on_its_vertices() {
        let o = ConvexPolygon::regular(5, 1.0).unwrap();
        let shape = ConvexPolygon::new(&[[0.0, 0.0], [1.0, 0.2], [0.1, 0.7]]).unwrap();
        let robot = PlacedRobot::new(&shape, Pose::new(0.3, -2.0, 0.4));
        let co = ConfigurationObstacle::new(&robot, &o);
        assert_eq!(co.len(), 8);
        let n = co.len();
        for k in 0..n {
            let f = co.facets()[k];
            for end in [k, (k + 1) % n] {
                let v = co.vertices()[end].point.coords;
                assert!(
                    (f.a.dot(&v) - f.b).abs() < 1e-12,
                    "facet {k} misses vertex {end}"
                );
            }
            for v in co.vertices() {
                assert!(f.a.dot(&v.point.coords) <= f.b + 1e-12);
            }
        }
    }

    #[test]
    fn facet_derivatives_match_central_differences_of_the_same_feature() {
        let o = ConvexPolygon::regular(6, 1.3).unwrap();
        let shape = ConvexPolygon::new(&[[-0.4, -0.3], [0.8, 0.0], [-0.2, 0.5]]).unwrap();
        let pose = Pose::new(0.7, -2.2, 0.9);
        let robot = PlacedRobot::new(&shape, pose);
        let co = ConfigurationObstacle::new(&robot, &o);
        let h = 1e-6;
        for (k, facet) in co.facets().iter().enumerate() {
            let (da, db) = co.facet_derivative(k);
            for c in 0..3 {
                let mut qp = pose.to_vector();
                let mut qm = pose.to_vector();
                qp[c] += h;
                qm[c] -= h;
                let rp = PlacedRobot::new(&shape, Pose::from_vector(&qp));
                let rm = PlacedRobot::new(&shape, Pose::from_vector(&qm));
                let (ap, bp) = plane(&rp, &o, facet.feature);
                let (am, bm) = plane(&rm, &o, facet.feature);
                // Central differences are O(h^2) ~ 1e-12 accurate; rounding adds ~1e-10.
                assert!(
                    ((bp - bm) / (2.0 * h) - db[c]).abs() < 1e-8,
                    "db facet {k} q{c}"
                );
                let fd = (ap - am) / (2.0 * h);
                assert!((fd - da.column(c)).norm() < 1e-8, "da facet {k} q{c}");
            }
        }
    }
}
