//! Convex polyhedra from their vertices: the hull's faces, edges and outward normals.

use nalgebra::{Point3, Vector3};

use super::pose::Pose;
use crate::polygon::MAX_COORDINATE;

/// The most vertices a [`ConvexPolyhedron`] accepts. The hull is found by testing every
/// triple of vertices as a supporting plane, O(n⁴) at worst (about a millisecond at 64);
/// every query after that is linear in the faces and edges, and an edge–edge pass is
/// quadratic in the edges, so the cap bounds one query's time whatever the caller checked.
pub const MAX_POLYHEDRON_VERTICES: usize = 64;

/// Relative tolerance, as a fraction of the polyhedron's diameter, under which a point lies
/// on a plane, two points coincide or a polyhedron is flat.
const REL_EPS: f64 = 1e-9;

/// Why a vertex list is not an acceptable convex polyhedron.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolyhedronError {
    /// Fewer than four vertices.
    #[error("a polyhedron needs at least 4 vertices, got {0}")]
    TooFewVertices(usize),
    /// More vertices than [`MAX_POLYHEDRON_VERTICES`].
    #[error("a polyhedron may have at most {max} vertices, got {got}")]
    TooManyVertices {
        /// The number given.
        got: usize,
        /// [`MAX_POLYHEDRON_VERTICES`].
        max: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("vertex {vertex} has a non-finite coordinate {point:?}")]
    NonFinite {
        /// Index of the vertex in the input list.
        vertex: usize,
        /// Its coordinates.
        point: [f64; 3],
    },
    /// A coordinate is larger in magnitude than [`MAX_COORDINATE`].
    #[error("vertex {vertex} has a coordinate beyond ±{max:e}: {point:?}")]
    OutOfRange {
        /// Index of the vertex in the input list.
        vertex: usize,
        /// Its coordinates.
        point: [f64; 3],
        /// [`MAX_COORDINATE`].
        max: f64,
    },
    /// Two vertices coincide.
    #[error("vertices {first} and {second} coincide")]
    Duplicate {
        /// The earlier index.
        first: usize,
        /// The later index.
        second: usize,
    },
    /// The vertices (nearly) lie in one plane: the polyhedron has no interior.
    #[error("the polyhedron is flat: its vertices lie within {thickness:e} of a plane, for diameter {diameter:e}")]
    Flat {
        /// The least width found across a supporting plane.
        thickness: f64,
        /// The largest distance between two vertices.
        diameter: f64,
    },
    /// A vertex is not a corner of the hull: it lies inside it, or inside one of its faces
    /// or edges.
    #[error(
        "the vertex list is not convex: vertex {vertex} is not a corner of the hull of the others"
    )]
    NotAVertex {
        /// Index of the offending vertex in the input list.
        vertex: usize,
    },
}

/// A face `a · y <= b` of a polyhedron, and its corners.
#[derive(Debug, Clone, PartialEq)]
pub struct Face {
    /// Unit outward normal.
    pub normal: Vector3<f64>,
    /// Offset: `normal · v = offset` for every corner `v`.
    pub offset: f64,
    /// Indices of its corners, counter-clockwise seen from outside.
    pub corners: Vec<usize>,
}

/// An edge between two faces. Its direction `end − start` is that of
/// `normal(left) × normal(right)`, so an edge's Gauss-map arc runs from `left` to `right`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Edge {
    /// Start vertex.
    pub start: usize,
    /// End vertex.
    pub end: usize,
    /// The face on whose counter-clockwise boundary it runs from `start` to `end`.
    pub left: usize,
    /// The other face.
    pub right: usize,
}

/// A convex polyhedron with nonempty interior, in V- and H-representation: its corners,
/// its faces `{ y : a_k · y <= b_k }` with unit outward normals, and its edges with the
/// two faces that meet at each. Coordinates are in whatever frame the caller gave: a
/// robot's shape in its body frame, an obstacle in the world.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPolyhedron {
    vertices: Vec<Point3<f64>>,
    faces: Vec<Face>,
    edges: Vec<Edge>,
    /// The edges of each face, by index into `edges`.
    face_edges: Vec<Vec<usize>>,
    /// Largest distance of a vertex from the frame's origin.
    radius: f64,
    /// Mean of the corners, kept: every query against the shape starts from it.
    centroid: Point3<f64>,
}

impl ConvexPolyhedron {
    /// The convex hull of `vertices`, which must all be its corners (in any order).
    ///
    /// Refused: fewer than 4 or more than [`MAX_POLYHEDRON_VERTICES`] vertices, a
    /// non-finite or out-of-range coordinate, coinciding vertices, a flat set, and a
    /// vertex that is not a corner of the hull (the list is not convex).
    ///
    /// ```
    /// use polycbf_core::space::ConvexPolyhedron;
    /// let tetra = ConvexPolyhedron::new(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).unwrap();
    /// assert_eq!((tetra.faces().len(), tetra.edges().len()), (4, 6));
    /// assert!(ConvexPolyhedron::new(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]]).is_err());
    /// ```
    pub fn new(vertices: &[[f64; 3]]) -> Result<Self, PolyhedronError> {
        let n = vertices.len();
        if n < 4 {
            return Err(PolyhedronError::TooFewVertices(n));
        }
        if n > MAX_POLYHEDRON_VERTICES {
            return Err(PolyhedronError::TooManyVertices {
                got: n,
                max: MAX_POLYHEDRON_VERTICES,
            });
        }
        for (vertex, &point) in vertices.iter().enumerate() {
            if point.iter().any(|c| !c.is_finite()) {
                return Err(PolyhedronError::NonFinite { vertex, point });
            }
            if point.iter().any(|c| c.abs() > MAX_COORDINATE) {
                return Err(PolyhedronError::OutOfRange {
                    vertex,
                    point,
                    max: MAX_COORDINATE,
                });
            }
        }
        let points: Vec<Point3<f64>> = vertices.iter().map(|&p| Point3::from(p)).collect();
        let diameter = diameter(&points);
        let eps = REL_EPS * diameter;
        for i in 0..n {
            for j in i + 1..n {
                if (points[i] - points[j]).norm() <= eps {
                    return Err(PolyhedronError::Duplicate {
                        first: i,
                        second: j,
                    });
                }
            }
        }
        let planes = supporting_planes(&points, eps);
        if planes.is_empty() {
            return Err(PolyhedronError::Flat {
                thickness: thickness(&points),
                diameter,
            });
        }
        let thick = planes
            .iter()
            .map(|(a, b)| {
                points
                    .iter()
                    .map(|p| b - a.dot(&p.coords))
                    .fold(0.0, f64::max)
            })
            .fold(f64::INFINITY, f64::min);
        if thick <= 1e3 * eps {
            return Err(PolyhedronError::Flat {
                thickness: thick,
                diameter,
            });
        }
        let mut faces = Vec::with_capacity(planes.len());
        let mut is_corner = vec![false; n];
        for (normal, offset) in planes {
            let on: Vec<usize> = (0..n)
                .filter(|&i| (normal.dot(&points[i].coords) - offset).abs() <= eps)
                .collect();
            let corners = face_corners(&points, &normal, &on, eps);
            for &c in &corners {
                is_corner[c] = true;
            }
            faces.push(Face {
                normal,
                offset,
                corners,
            });
        }
        if let Some(vertex) = is_corner.iter().position(|&c| !c) {
            return Err(PolyhedronError::NotAVertex { vertex });
        }
        let edges = edges_of(&faces);
        let mut face_edges = vec![Vec::new(); faces.len()];
        for (k, e) in edges.iter().enumerate() {
            face_edges[e.left].push(k);
            face_edges[e.right].push(k);
        }
        let radius = points.iter().map(|p| p.coords.norm()).fold(0.0, f64::max);
        let centroid = mean(&points);
        Ok(Self {
            vertices: points,
            faces,
            edges,
            face_edges,
            radius,
            centroid,
        })
    }

    /// The box `[−hx, hx] × [−hy, hy] × [−hz, hz]` (half extents, metres).
    pub fn cuboid(hx: f64, hy: f64, hz: f64) -> Result<Self, PolyhedronError> {
        let mut corners = Vec::with_capacity(8);
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    corners.push([sx * hx, sy * hy, sz * hz]);
                }
            }
        }
        Self::new(&corners)
    }

    /// The corners.
    pub fn vertices(&self) -> &[Point3<f64>] {
        &self.vertices
    }

    /// The faces, each with its unit outward normal, offset and corners.
    pub fn faces(&self) -> &[Face] {
        &self.faces
    }

    /// The edges, each with the faces that meet at it.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// The edges of face `k`, by index into [`edges`](Self::edges).
    #[inline]
    pub(crate) fn face_edges(&self, k: usize) -> &[usize] {
        &self.face_edges[k]
    }

    /// Largest distance of a corner from the frame's origin: the radius of the bounding
    /// sphere about the origin, the one a pose rotates the shape about.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Mean of the corners: a point inside.
    pub fn centroid(&self) -> Point3<f64> {
        self.centroid
    }

    /// The same polyhedron moved by `pose` (a body-frame shape placed in the world). The
    /// faces and edges keep their indices; nothing is recomputed but coordinates.
    pub fn transformed(&self, pose: &Pose) -> Self {
        let rotation = pose.rotation;
        let position = pose.position;
        let faces = self
            .faces
            .iter()
            .map(|f| {
                let normal = rotation * f.normal;
                Face {
                    normal,
                    offset: f.offset + normal.dot(&position),
                    corners: f.corners.clone(),
                }
            })
            .collect();
        let vertices: Vec<Point3<f64>> = self
            .vertices
            .iter()
            .map(|v| Point3::from(rotation * v.coords + position))
            .collect();
        let radius = vertices.iter().map(|p| p.coords.norm()).fold(0.0, f64::max);
        let centroid = mean(&vertices);
        Self {
            vertices,
            faces,
            edges: self.edges.clone(),
            face_edges: self.face_edges.clone(),
            radius,
            centroid,
        }
    }

    /// The corner furthest along `direction`, and how far: `max_v direction · v`.
    #[inline]
    pub fn support(&self, direction: &Vector3<f64>) -> (usize, f64) {
        support(&self.vertices, direction)
    }
}

/// Mean of `points` (not empty).
fn mean(points: &[Point3<f64>]) -> Point3<f64> {
    let sum: Vector3<f64> = points.iter().map(|p| p.coords).sum();
    Point3::from(sum / points.len() as f64)
}

/// The point of `points` furthest along `direction` (the first of equals), and its reach.
#[inline]
pub(crate) fn support(points: &[Point3<f64>], direction: &Vector3<f64>) -> (usize, f64) {
    let mut best = (0, f64::NEG_INFINITY);
    for (i, p) in points.iter().enumerate() {
        let h = direction.dot(&p.coords);
        if h > best.1 {
            best = (i, h);
        }
    }
    best
}

fn diameter(points: &[Point3<f64>]) -> f64 {
    let mut d: f64 = 0.0;
    for (i, p) in points.iter().enumerate() {
        for q in &points[i + 1..] {
            d = d.max((p - q).norm());
        }
    }
    d
}

/// Every distinct plane through three of `points` with all of them on its inner side
/// (within `eps`), as `(unit outward normal, offset)`.
fn supporting_planes(points: &[Point3<f64>], eps: f64) -> Vec<(Vector3<f64>, f64)> {
    let n = points.len();
    let mut planes: Vec<(Vector3<f64>, f64)> = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                let c = (points[j] - points[i]).cross(&(points[k] - points[i]));
                let norm = c.norm();
                // The triangle's height over its longest side must exceed eps.
                let longest = (points[j] - points[i])
                    .norm()
                    .max((points[k] - points[i]).norm())
                    .max((points[k] - points[j]).norm());
                if norm <= eps * longest {
                    continue;
                }
                let mut a = c / norm;
                let mut b = a.dot(&points[i].coords);
                let (mut above, mut below) = (false, false);
                for p in points {
                    let s = a.dot(&p.coords) - b;
                    above |= s > eps;
                    below |= s < -eps;
                    if above && below {
                        break;
                    }
                }
                if above && below {
                    continue;
                }
                if above {
                    a = -a;
                    b = -b;
                } else if !below {
                    // Every point on the plane: flat.
                    continue;
                }
                let known = planes
                    .iter()
                    .any(|(a2, b2)| (a - a2).norm() <= 1e-9 && (b - b2).abs() <= eps);
                if !known {
                    planes.push((a, b));
                }
            }
        }
    }
    planes
}

/// Largest distance from the plane of the first non-degenerate triangle, for the message of
/// a flat set.
fn thickness(points: &[Point3<f64>]) -> f64 {
    let n = points.len();
    for j in 1..n {
        for k in j + 1..n {
            let c = (points[j] - points[0]).cross(&(points[k] - points[0]));
            if c.norm() > 0.0 {
                let a = c.normalize();
                return points
                    .iter()
                    .map(|p| a.dot(&(p - points[0])).abs())
                    .fold(0.0, f64::max);
            }
        }
    }
    0.0
}

/// The corners of a face, counter-clockwise about `normal`: the 2D hull (monotone chain) of
/// the points `on` its plane, so points inside the face or on its edges are left out.
fn face_corners(
    points: &[Point3<f64>],
    normal: &Vector3<f64>,
    on: &[usize],
    eps: f64,
) -> Vec<usize> {
    // A right-handed basis (u, v, normal) of the plane.
    let helper = if normal.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = normal.cross(&helper).normalize();
    let v = normal.cross(&u);
    let mut flat: Vec<(f64, f64, usize)> = on
        .iter()
        .map(|&i| (u.dot(&points[i].coords), v.dot(&points[i].coords), i))
        .collect();
    flat.sort_by(|p, q| p.0.total_cmp(&q.0).then(p.1.total_cmp(&q.1)));
    let turn = |o: &(f64, f64, usize), a: &(f64, f64, usize), b: &(f64, f64, usize)| {
        let cross = (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
        let span = ((a.0 - o.0).hypot(a.1 - o.1)).max((b.0 - o.0).hypot(b.1 - o.1));
        cross > eps * span
    };
    let mut hull: Vec<(f64, f64, usize)> = Vec::with_capacity(flat.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64, usize)>> = if pass == 0 {
            Box::new(flat.iter())
        } else {
            Box::new(flat.iter().rev())
        };
        for p in iter {
            while hull.len() >= start + 2 && !turn(&hull[hull.len() - 2], &hull[hull.len() - 1], p)
            {
                hull.pop();
            }
            hull.push(*p);
        }
        hull.pop();
    }
    hull.into_iter().map(|p| p.2).collect()
}

/// Each edge once, from the faces' counter-clockwise boundaries.
fn edges_of(faces: &[Face]) -> Vec<Edge> {
    let mut edges: Vec<Edge> = Vec::new();
    for (f, face) in faces.iter().enumerate() {
        let k = face.corners.len();
        for c in 0..k {
            let (start, end) = (face.corners[c], face.corners[(c + 1) % k]);
            if let Some(e) = edges.iter_mut().find(|e| e.start == end && e.end == start) {
                // Met from the other side: that face is this edge's right.
                e.right = f;
            } else {
                edges.push(Edge {
                    start,
                    end,
                    left: f,
                    right: usize::MAX,
                });
            }
        }
    }
    edges
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cube_has_six_faces_and_twelve_edges_with_outward_normals() {
        let cube = ConvexPolyhedron::cuboid(1.0, 2.0, 3.0).unwrap();
        assert_eq!(cube.faces().len(), 6);
        assert_eq!(cube.edges().len(), 12);
        for face in cube.faces() {
            assert_eq!(face.corners.len(), 4);
            // The centre is inside every face.
            assert!(face.offset > 0.9);
            for &c in &face.corners {
                assert!((face.normal.dot(&cube.vertices()[c].coords) - face.offset).abs() < 1e-12);
            }
        }
        for e in cube.edges() {
            assert_ne!(e.right, usize::MAX);
            let d = cube.vertices()[e.end] - cube.vertices()[e.start];
            let n = cube.faces()[e.left]
                .normal
                .cross(&cube.faces()[e.right].normal);
            assert!(
                d.dot(&n) > 0.0,
                "edge {e:?} runs against its faces' cross product"
            );
        }
    }

    #[test]
    fn bad_vertex_lists_are_refused_by_name() {
        let square = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 1e-12],
        ];
        assert!(matches!(
            ConvexPolyhedron::new(&square),
            Err(PolyhedronError::Flat { .. })
        ));
        let mut inner = ConvexPolyhedron::cuboid(1.0, 1.0, 1.0)
            .unwrap()
            .vertices()
            .iter()
            .map(|p| [p.x, p.y, p.z])
            .collect::<Vec<_>>();
        inner.push([0.1, 0.0, 0.0]);
        assert_eq!(
            ConvexPolyhedron::new(&inner),
            Err(PolyhedronError::NotAVertex { vertex: 8 })
        );
        inner[8] = [1.0, 0.0, 0.0]; // inside a face
        assert_eq!(
            ConvexPolyhedron::new(&inner),
            Err(PolyhedronError::NotAVertex { vertex: 8 })
        );
        inner[8] = [1.0, 1.0, 0.0]; // inside an edge
        assert_eq!(
            ConvexPolyhedron::new(&inner),
            Err(PolyhedronError::NotAVertex { vertex: 8 })
        );
        inner[8] = [f64::NAN, 0.0, 0.0];
        assert!(matches!(
            ConvexPolyhedron::new(&inner),
            Err(PolyhedronError::NonFinite { vertex: 8, .. })
        ));
        inner[8] = inner[3];
        assert_eq!(
            ConvexPolyhedron::new(&inner),
            Err(PolyhedronError::Duplicate {
                first: 3,
                second: 8
            })
        );
        assert_eq!(
            ConvexPolyhedron::new(&inner[..3]),
            Err(PolyhedronError::TooFewVertices(3))
        );
        let many: Vec<[f64; 3]> = (0..65).map(|i| [i as f64, (i * i) as f64, 0.0]).collect();
        assert!(matches!(
            ConvexPolyhedron::new(&many),
            Err(PolyhedronError::TooManyVertices { got: 65, .. })
        ));
    }

    #[test]
    fn an_octahedron_has_triangular_faces() {
        let o = ConvexPolyhedron::new(&[
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
        ])
        .unwrap();
        assert_eq!((o.faces().len(), o.edges().len()), (8, 12));
        for f in o.faces() {
            assert!((f.offset - 1.0 / 3f64.sqrt()).abs() < 1e-12);
        }
    }
}
