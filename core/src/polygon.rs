//! Convex polygons in V- and H-representation.

use nalgebra::{Point2, Vector2};

/// The most vertices a [`ConvexPolygon`] accepts, from any caller of the library (a
/// simulation, a scenario file, a service). Every query is linear in the vertex count:
/// the cap bounds one query's time whatever the caller checked. A service may hold its
/// requests to a smaller limit of its own, before any polygon is built (the protocol's is
/// 64 vertices); this one is the core's, and stays above it.
pub const MAX_POLYGON_VERTICES: usize = 256;

/// Largest coordinate magnitude accepted, metres (a million kilometres): far beyond any
/// map, and far enough below `f64::MAX` that differences and squares stay finite.
pub const MAX_COORDINATE: f64 = 1e9;

/// Relative tolerance under which two vertices coincide or three are collinear,
/// as a fraction of the polygon's diameter.
const REL_EPS: f64 = 1e-12;

/// Why a vertex list is not an acceptable convex polygon.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolygonError {
    /// Fewer than three distinct vertices remain after dropping duplicates.
    #[error("a polygon needs at least 3 distinct vertices, got {0}")]
    TooFewVertices(usize),
    /// More vertices than [`MAX_POLYGON_VERTICES`].
    #[error("a polygon may have at most {max} vertices, got {got}")]
    TooManyVertices {
        /// The number given.
        got: usize,
        /// [`MAX_POLYGON_VERTICES`].
        max: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("vertex {vertex} has a non-finite coordinate ({x}, {y})")]
    NonFinite {
        /// Index of the vertex in the input list.
        vertex: usize,
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
    },
    /// A coordinate is larger in magnitude than [`MAX_COORDINATE`].
    #[error("vertex {vertex} has a coordinate beyond ±{max:e}: ({x}, {y})")]
    OutOfRange {
        /// Index of the vertex in the input list.
        vertex: usize,
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
        /// [`MAX_COORDINATE`].
        max: f64,
    },
    /// The vertices are (nearly) collinear: the polygon has no interior.
    #[error("the polygon has zero area (area {area:e} for diameter {diameter:e})")]
    ZeroArea {
        /// The signed area found.
        area: f64,
        /// The largest distance between two vertices.
        diameter: f64,
    },
    /// The boundary turns the wrong way at a vertex.
    #[error("the polygon is not convex: it turns the wrong way at vertex {vertex}")]
    NonConvex {
        /// Index of the offending vertex in the input list.
        vertex: usize,
    },
    /// The boundary turns the right way everywhere but winds around more than once.
    #[error("the vertex list winds around {turns} times; a convex polygon winds once")]
    SelfIntersecting {
        /// Number of full turns of the boundary.
        turns: usize,
    },
}

/// One edge as the CO merge reads it: its normal angle, normal and start vertex side by
/// side, so that a pass in merge order walks one array.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MergeEdge {
    /// Angle of the outward normal, radians in [0, 2π).
    pub angle: f64,
    /// Unit outward normal.
    pub normal: Vector2<f64>,
    /// The vertex where the edge starts.
    pub start: Point2<f64>,
    /// Index of the edge (and of its start vertex).
    pub index: usize,
}

/// A convex polygon with nonempty interior.
///
/// Vertices are stored counter-clockwise (CCW). Edge `k` runs from vertex `k` to
/// vertex `k + 1 (mod n)`; its unit outward normal is `a_k` and its offset `b_k`, so
/// that the polygon is `{ y : a_k · y <= b_k for all k }` (the paper's H-rep).
/// Coordinates are in whatever frame the caller gave: a robot shape is in its body
/// frame, an obstacle in the world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPolygon {
    vertices: Vec<Point2<f64>>,
    normals: Vec<Vector2<f64>>,
    offsets: Vec<f64>,
    /// Angle of each outward normal, radians in [0, 2π).
    normal_angles: Vec<f64>,
    /// Index of the edge whose normal angle is least: where the CO merge starts.
    first_edge: usize,
    /// The edges in merge order (ascending normal angle), from `first_edge` on.
    merge_edges: Vec<MergeEdge>,
    /// Their normal angles alone, for binary search: packed, so that a search reads a
    /// cache line or two rather than one per step.
    merge_angles: Vec<f64>,
    radius: f64,
    /// Centroid and the distance from it to the farthest vertex.
    circle: (Point2<f64>, f64),
    /// The distance from the centroid to the nearest edge line: the disc of this radius
    /// about the centroid lies inside.
    inradius: f64,
}

impl ConvexPolygon {
    /// Builds a polygon from its vertices, listed in either winding.
    ///
    /// Duplicate and collinear vertices are dropped. Fails on fewer than three
    /// distinct vertices, a non-finite coordinate, (near-)zero area, a boundary that
    /// is not convex, or more than [`MAX_POLYGON_VERTICES`] vertices.
    pub fn new(vertices: &[[f64; 2]]) -> Result<Self, PolygonError> {
        if vertices.len() > MAX_POLYGON_VERTICES {
            return Err(PolygonError::TooManyVertices {
                got: vertices.len(),
                max: MAX_POLYGON_VERTICES,
            });
        }
        for (vertex, v) in vertices.iter().enumerate() {
            if !(v[0].is_finite() && v[1].is_finite()) {
                return Err(PolygonError::NonFinite {
                    vertex,
                    x: v[0],
                    y: v[1],
                });
            }
            if v[0].abs().max(v[1].abs()) > MAX_COORDINATE {
                return Err(PolygonError::OutOfRange {
                    vertex,
                    x: v[0],
                    y: v[1],
                    max: MAX_COORDINATE,
                });
            }
        }
        if vertices.len() < 3 {
            return Err(PolygonError::TooFewVertices(vertices.len()));
        }
        let points: Vec<Point2<f64>> = vertices.iter().map(|v| Point2::new(v[0], v[1])).collect();
        let diameter = diameter(&points);
        let eps = REL_EPS * diameter;

        // Drop duplicates, keeping the index each survivor had in the input.
        let mut kept: Vec<(usize, Point2<f64>)> = Vec::with_capacity(points.len());
        for (i, p) in points.iter().enumerate() {
            if kept.last().is_none_or(|(_, q)| (p - q).norm() > eps) {
                kept.push((i, *p));
            }
        }
        while kept.len() > 1 && (kept[0].1 - kept[kept.len() - 1].1).norm() <= eps {
            kept.pop();
        }
        if kept.len() < 3 {
            return Err(PolygonError::TooFewVertices(kept.len()));
        }

        let area = signed_area(kept.iter().map(|(_, p)| p));
        if area.abs() <= REL_EPS * diameter * diameter {
            return Err(PolygonError::ZeroArea { area, diameter });
        }
        if area < 0.0 {
            kept.reverse();
        }

        // Drop collinear vertices, then every remaining turn must be to the left.
        let mut changed = true;
        while changed && kept.len() >= 3 {
            changed = false;
            let n = kept.len();
            for k in 0..n {
                let prev = kept[(k + n - 1) % n].1;
                let (_, here) = kept[k];
                let next = kept[(k + 1) % n].1;
                let (e1, e2) = (here - prev, next - here);
                let turn = cross(&e1, &e2);
                if turn.abs() <= REL_EPS * e1.norm() * e2.norm() && e1.dot(&e2) > 0.0 {
                    kept.remove(k);
                    changed = true;
                    break;
                }
            }
        }
        let n = kept.len();
        let mut total_turn = 0.0;
        for k in 0..n {
            let prev = kept[(k + n - 1) % n].1;
            let (input_index, here) = kept[k];
            let next = kept[(k + 1) % n].1;
            let (e1, e2) = (here - prev, next - here);
            let turn = cross(&e1, &e2);
            if turn <= REL_EPS * e1.norm() * e2.norm() {
                return Err(PolygonError::NonConvex {
                    vertex: input_index,
                });
            }
            total_turn += turn.atan2(e1.dot(&e2));
        }
        let turns = (total_turn / std::f64::consts::TAU).round() as usize;
        if turns != 1 {
            return Err(PolygonError::SelfIntersecting { turns });
        }

        Ok(Self::from_ccw_unchecked(
            kept.into_iter().map(|(_, p)| p).collect(),
        ))
    }

    /// Builds from vertices already known to be strictly convex and CCW.
    fn from_ccw_unchecked(vertices: Vec<Point2<f64>>) -> Self {
        let n = vertices.len();
        let mut normals = Vec::with_capacity(n);
        let mut offsets = Vec::with_capacity(n);
        for k in 0..n {
            let edge = vertices[(k + 1) % n] - vertices[k];
            let a = Vector2::new(edge.y, -edge.x).normalize();
            offsets.push(a.dot(&vertices[k].coords));
            normals.push(a);
        }
        let normal_angles: Vec<f64> = normals.iter().map(normal_angle).collect();
        let first_edge = first_edge(&normal_angles);
        let merge_edges: Vec<MergeEdge> = (0..n)
            .map(|i| {
                let index = (first_edge + i) % n;
                MergeEdge {
                    angle: normal_angles[index],
                    normal: normals[index],
                    start: vertices[index],
                    index,
                }
            })
            .collect();
        let merge_angles = merge_edges.iter().map(|e| e.angle).collect();
        let radius = vertices.iter().map(|v| v.coords.norm()).fold(0.0, f64::max);
        let c = area_centroid(&vertices);
        let circle = (
            c,
            vertices.iter().map(|v| (v - c).norm()).fold(0.0, f64::max),
        );
        let inradius = (normals.iter().zip(&offsets))
            .map(|(a, b)| b - a.dot(&c.coords))
            .fold(f64::INFINITY, f64::min);
        Self {
            vertices,
            normals,
            offsets,
            normal_angles,
            first_edge,
            merge_edges,
            merge_angles,
            radius,
            circle,
            inradius,
        }
    }

    /// A rectangle centred on the origin of its frame.
    pub fn rectangle(width: f64, height: f64) -> Result<Self, PolygonError> {
        let (w, h) = (width / 2.0, height / 2.0);
        Self::new(&[[-w, -h], [w, -h], [w, h], [-w, h]])
    }

    /// A regular polygon with `n` vertices on a circle of `radius` about the origin.
    pub fn regular(n: usize, radius: f64) -> Result<Self, PolygonError> {
        let vertices: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / n as f64;
                [radius * t.cos(), radius * t.sin()]
            })
            .collect();
        Self::new(&vertices)
    }

    /// The vertices, counter-clockwise.
    pub fn vertices(&self) -> &[Point2<f64>] {
        &self.vertices
    }

    /// Unit outward normal `a_k` of edge `k` (from vertex `k` to `k + 1`).
    pub fn normals(&self) -> &[Vector2<f64>] {
        &self.normals
    }

    /// Offsets `b_k = a_k · v_k` of the H-representation.
    pub fn offsets(&self) -> &[f64] {
        &self.offsets
    }

    /// Number of vertices (and of edges).
    pub fn len(&self) -> usize {
        self.vertices.len()
    }

    /// Always false: a polygon has at least three vertices.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Angle of each edge's outward normal, radians in [0, 2π).
    pub fn normal_angles(&self) -> &[f64] {
        &self.normal_angles
    }

    /// The edge whose outward normal has the least angle in [0, 2π).
    pub fn first_edge(&self) -> usize {
        self.first_edge
    }

    /// The edges from [`first_edge`](Self::first_edge) on, by ascending normal angle.
    pub(crate) fn merge_edges(&self) -> &[MergeEdge] {
        &self.merge_edges
    }

    /// The normal angles of [`merge_edges`](Self::merge_edges), ascending.
    pub(crate) fn merge_angles(&self) -> &[f64] {
        &self.merge_angles
    }

    /// Distance from the frame's origin to the farthest vertex.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// The centroid of the polygon's area.
    pub fn centroid(&self) -> Point2<f64> {
        self.circle.0
    }

    /// The circle about the centroid through the farthest vertex: `(centre, radius)`.
    pub fn bounding_circle(&self) -> (Point2<f64>, f64) {
        self.circle
    }

    /// The distance from the [`centroid`](Self::centroid) to the nearest edge line.
    pub(crate) fn inradius(&self) -> f64 {
        self.inradius
    }

    /// The area.
    pub fn area(&self) -> f64 {
        signed_area(self.vertices.iter())
    }

    /// The same shape with every vertex moved by `offset`.
    pub fn translated(&self, offset: Vector2<f64>) -> Self {
        Self::from_ccw_unchecked(self.vertices.iter().map(|v| v + offset).collect())
    }

    /// The same shape rotated by `theta` about the frame's origin, then moved by `offset`.
    pub fn transformed(&self, offset: Vector2<f64>, theta: f64) -> Self {
        let (s, c) = theta.sin_cos();
        Self::from_ccw_unchecked(
            self.vertices
                .iter()
                .map(|v| Point2::new(c * v.x - s * v.y + offset.x, s * v.x + c * v.y + offset.y))
                .collect(),
        )
    }
}

fn area_centroid(vertices: &[Point2<f64>]) -> Point2<f64> {
    let n = vertices.len();
    let (mut cx, mut cy, mut a2) = (0.0, 0.0, 0.0);
    let o = vertices[0];
    for k in 1..n - 1 {
        let (p, q) = (vertices[k] - o, vertices[k + 1] - o);
        let w = cross(&p, &q);
        cx += w * (p.x + q.x);
        cy += w * (p.y + q.y);
        a2 += w;
    }
    Point2::new(o.x + cx / (3.0 * a2), o.y + cy / (3.0 * a2))
}

/// z-component of the 2-D cross product.
#[inline]
pub(crate) fn cross(a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

fn signed_area<'a>(points: impl Iterator<Item = &'a Point2<f64>> + Clone) -> f64 {
    let pts: Vec<&Point2<f64>> = points.collect();
    let n = pts.len();
    let o = pts[0];
    let mut a2 = 0.0;
    for k in 1..n.saturating_sub(1) {
        a2 += cross(&(pts[k] - o), &(pts[k + 1] - o));
    }
    a2 / 2.0
}

fn diameter(points: &[Point2<f64>]) -> f64 {
    let mut d: f64 = 0.0;
    for (i, p) in points.iter().enumerate() {
        for q in &points[i + 1..] {
            d = d.max((p - q).norm());
        }
    }
    d
}

/// The angle of a direction, in [0, 2π).
pub(crate) fn normal_angle(a: &Vector2<f64>) -> f64 {
    let t = a.y.atan2(a.x);
    if t < 0.0 {
        t + std::f64::consts::TAU
    } else {
        t
    }
}

/// Index of the least of a cyclically increasing sequence of angles: where it wraps.
pub(crate) fn first_edge(angles: &[f64]) -> usize {
    (1..angles.len())
        .find(|&k| angles[k] < angles[k - 1])
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clockwise_input_is_stored_ccw_with_unit_outward_normals() {
        let p = ConvexPolygon::new(&[[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]]).unwrap();
        assert!(p.area() > 0.0);
        for (k, a) in p.normals().iter().enumerate() {
            assert!((a.norm() - 1.0).abs() < 1e-15);
            // Every other vertex lies on the inner side of edge k.
            for v in p.vertices() {
                assert!(a.dot(&v.coords) <= p.offsets()[k] + 1e-15);
            }
        }
        // Edge 1 runs up the right side: its normal (1, 0) has angle 0.
        assert_eq!(p.vertices()[p.first_edge()], Point2::new(1.0, 0.0));
    }

    #[test]
    fn duplicate_and_collinear_vertices_are_dropped() {
        let p = ConvexPolygon::new(&[
            [0.0, 0.0],
            [0.5, 0.0],
            [1.0, 0.0],
            [1.0, 0.0],
            [1.0, 1.0],
            [0.0, 1.0],
            [0.0, 0.0],
        ])
        .unwrap();
        assert_eq!(p.len(), 4);
    }

    #[test]
    fn too_few_vertices() {
        assert_eq!(
            ConvexPolygon::new(&[[0.0, 0.0], [1.0, 0.0]]),
            Err(PolygonError::TooFewVertices(2))
        );
        assert_eq!(
            ConvexPolygon::new(&[[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0]]),
            Err(PolygonError::TooFewVertices(2))
        );
    }

    #[test]
    fn too_many_vertices() {
        let many = vec![[0.0, 0.0]; MAX_POLYGON_VERTICES + 1];
        assert!(matches!(
            ConvexPolygon::new(&many),
            Err(PolygonError::TooManyVertices { got, .. }) if got == MAX_POLYGON_VERTICES + 1
        ));
    }

    #[test]
    fn non_finite_names_the_vertex() {
        let err = ConvexPolygon::new(&[[0.0, 0.0], [1.0, f64::NAN], [0.0, 1.0]]).unwrap_err();
        assert!(matches!(err, PolygonError::NonFinite { vertex: 1, .. }));
        assert!(err.to_string().contains("vertex 1"));
        let err = ConvexPolygon::new(&[[0.0, 0.0], [1.0, 0.0], [f64::INFINITY, 1.0]]).unwrap_err();
        assert!(matches!(err, PolygonError::NonFinite { vertex: 2, .. }));
    }

    #[test]
    fn huge_coordinates_are_out_of_range() {
        let err = ConvexPolygon::new(&[[0.0, 0.0], [1e300, 0.0], [0.0, 1e300]]).unwrap_err();
        assert!(
            matches!(err, PolygonError::OutOfRange { vertex: 1, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("vertex 1"));
        // At the limit itself the polygon is fine.
        let p = [[0.0, 0.0], [MAX_COORDINATE, 0.0], [0.0, MAX_COORDINATE]];
        assert!(ConvexPolygon::new(&p).is_ok());
    }

    #[test]
    fn zero_area() {
        let err = ConvexPolygon::new(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0 + 1e-14]]).unwrap_err();
        assert!(matches!(err, PolygonError::ZeroArea { .. }), "{err:?}");
    }

    #[test]
    fn non_convex_names_the_vertex() {
        // A dart: vertex 2 points inward.
        let err = ConvexPolygon::new(&[[0.0, 0.0], [2.0, 0.0], [1.0, 0.5], [2.0, 2.0], [0.0, 2.0]])
            .unwrap_err();
        assert_eq!(err, PolygonError::NonConvex { vertex: 2 });
        assert!(err.to_string().contains("vertex 2"));
    }

    #[test]
    fn pentagram_is_rejected() {
        let star: Vec<[f64; 2]> = (0..5)
            .map(|k| {
                let t = std::f64::consts::TAU * (2 * k) as f64 / 5.0;
                [t.cos(), t.sin()]
            })
            .collect();
        assert_eq!(
            ConvexPolygon::new(&star),
            Err(PolygonError::SelfIntersecting { turns: 2 })
        );
    }

    #[test]
    fn thin_and_tiny_shapes_are_accepted() {
        assert!(ConvexPolygon::rectangle(1000.0, 1.0).is_ok());
        assert!(ConvexPolygon::rectangle(1e-4, 1e-4).is_ok());
        assert!(ConvexPolygon::rectangle(1.0, 1e-3).is_ok());
    }

    #[test]
    fn centroid_of_a_square() {
        let p = ConvexPolygon::rectangle(2.0, 2.0)
            .unwrap()
            .translated(Vector2::new(3.0, -1.0));
        assert!((p.centroid() - Point2::new(3.0, -1.0)).norm() < 1e-12);
    }
}
