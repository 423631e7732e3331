//! Robot poses in SE(2) and the robot shape placed at a pose.

use nalgebra::{Point2, Vector2, Vector3};

use crate::polygon::{first_edge, ConvexPolygon};

/// A planar pose `q = (x, y, theta)`: a body-frame point `v` lands at
/// `p + Rot(theta) v` in the world, with `p = (x, y)` and `theta` in radians, CCW.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// World x of the body origin.
    pub x: f64,
    /// World y of the body origin.
    pub y: f64,
    /// Heading, radians counter-clockwise from the world x axis.
    pub theta: f64,
}

impl Pose {
    /// A pose from its three coordinates.
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    /// The pose as the vector `q = (x, y, theta)`.
    pub fn to_vector(self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, self.theta)
    }

    /// The pose of a vector `q = (x, y, theta)`.
    pub fn from_vector(q: &Vector3<f64>) -> Self {
        Self::new(q.x, q.y, q.z)
    }

    /// True when every coordinate is finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }

    /// The world position `p` of the body origin.
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }
}

/// `J = Rot(pi/2)`: `d/dtheta Rot(theta) = J Rot(theta)`, and `J v` turns `v` a quarter left.
#[inline]
pub(crate) fn perp(v: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.y, v.x)
}

/// A robot shape placed at a pose: world vertices and normals, computed once per pose
/// and shared by every obstacle.
#[derive(Debug, Clone)]
pub struct PlacedRobot<'a> {
    /// The robot's shape in its body frame.
    pub shape: &'a ConvexPolygon,
    /// The pose it is placed at.
    pub pose: Pose,
    /// `Rot(theta) v_j`: each vertex relative to the body origin, in world axes.
    pub(crate) arms: Vec<Vector2<f64>>,
    /// World vertices `w_j = p + Rot(theta) v_j`.
    pub(crate) vertices: Vec<Point2<f64>>,
    /// World unit outward normals `m_j = Rot(theta) m_j^body`.
    pub(crate) normals: Vec<Vector2<f64>>,
    /// Angle in [0, 2π) of each outward normal of `−R`, `−m_j`: the merge keys.
    pub(crate) mirror_angles: Vec<f64>,
    /// The edge of `−R` whose normal angle is least.
    pub(crate) first_edge: usize,
}

impl<'a> PlacedRobot<'a> {
    /// Places `shape` (body frame) at `pose`.
    pub fn new(shape: &'a ConvexPolygon, pose: Pose) -> Self {
        let (s, c) = pose.theta.sin_cos();
        let rot = |v: &Vector2<f64>| Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y);
        let p = pose.position();
        let arms: Vec<Vector2<f64>> = shape.vertices().iter().map(|v| rot(&v.coords)).collect();
        let vertices: Vec<Point2<f64>> = arms.iter().map(|a| Point2::from(p + a)).collect();
        let normals = shape.normals().iter().map(rot).collect();
        // angle(−m_j) = angle(m_j^body) + θ + π, wrapped: no trigonometry per edge.
        let turn = (pose.theta + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU);
        let mirror_angles: Vec<f64> = shape
            .normal_angles()
            .iter()
            .map(|b| {
                let t = b + turn;
                if t >= std::f64::consts::TAU {
                    t - std::f64::consts::TAU
                } else {
                    t
                }
            })
            .collect();
        let first_edge = first_edge(&mirror_angles);
        Self {
            shape,
            pose,
            arms,
            vertices,
            normals,
            mirror_angles,
            first_edge,
        }
    }

    /// World vertices, counter-clockwise.
    pub fn vertices(&self) -> &[Point2<f64>] {
        &self.vertices
    }

    /// World unit outward normals; edge `j` runs from vertex `j` to `j + 1`.
    pub fn normals(&self) -> &[Vector2<f64>] {
        &self.normals
    }
}
