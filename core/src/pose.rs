//! Robot poses in SE(2) and the robot shape placed at a pose.

use nalgebra::{Point2, Vector2, Vector3};

use crate::polygon::ConvexPolygon;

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

/// `Rot(θ) v` with `cos_sin = (cos θ, sin θ)`: a body-frame vector `v` in world axes.
/// One `sin_cos` serves every vector of a pose.
#[inline]
pub fn rotate((c, s): (f64, f64), v: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// A robot shape placed at a pose: world vertices and normals, computed once per pose
/// and shared by every obstacle.
#[derive(Debug, Clone)]
pub struct PlacedRobot<'a> {
    /// The robot's shape in its body frame.
    pub shape: &'a ConvexPolygon,
    /// The pose it is placed at.
    pub pose: Pose,
    /// World vertices `w_j = p + Rot(theta) v_j`.
    pub(crate) vertices: Vec<Point2<f64>>,
    /// `(cos θ, sin θ)`.
    pub(crate) cos_sin: (f64, f64),
    /// `θ + π` wrapped to [0, 2π): angle(−m_j) = angle(m_j^body) + turn (mod 2π).
    pub(crate) turn: f64,
    /// The edge of `−R` whose normal angle is least: where the CO merge starts.
    pub(crate) first_edge: usize,
}

impl<'a> PlacedRobot<'a> {
    /// Places `shape` (body frame) at `pose`.
    pub fn new(shape: &'a ConvexPolygon, pose: Pose) -> Self {
        use std::f64::consts::{PI, TAU};
        let (s, c) = pose.theta.sin_cos();
        let rot = |v: &Vector2<f64>| Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y);
        let p = pose.position();
        let vertices = shape
            .vertices()
            .iter()
            .map(|v| Point2::from(p + rot(&v.coords)))
            .collect();
        let turn = (pose.theta + PI).rem_euclid(TAU);
        // The body's normal angles increase from its first edge; adding `turn`, the world
        // sequence starts where the sum first passes 2π (or at the body's first edge).
        let m = shape.len();
        let wrapped = shape.merge_angles().partition_point(|&t| t + turn < TAU);
        let first_edge = (shape.first_edge() + wrapped % m) % m;
        Self {
            shape,
            pose,
            vertices,
            cos_sin: (c, s),
            turn,
            first_edge,
        }
    }

    /// Merge key of edge `j` of `−R`: the angle of `−m_j` in [0, 2π).
    #[inline]
    pub(crate) fn mirror_angle(&self, j: usize) -> f64 {
        use std::f64::consts::TAU;
        let t = self.shape.normal_angles()[j] + self.turn;
        if t >= TAU {
            t - TAU
        } else {
            t
        }
    }

    /// World unit outward normal `m_j = Rot(θ) m_j^body` of edge `j`.
    #[inline]
    pub fn normal(&self, j: usize) -> Vector2<f64> {
        let (c, s) = self.cos_sin;
        let v = self.shape.normals()[j];
        Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
    }

    /// World vertices, counter-clockwise.
    pub fn vertices(&self) -> &[Point2<f64>] {
        &self.vertices
    }

    /// `Rot(θ) v_j`: vertex `j` relative to the body origin, in world axes.
    #[inline]
    pub(crate) fn arm(&self, j: usize) -> Vector2<f64> {
        let (c, s) = self.cos_sin;
        let v = self.shape.vertices()[j];
        Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
    }
}

impl PlacedRobot<'_> {
    /// `Rot(θ) v`: a body-frame vector in world axes, at this pose.
    #[inline]
    pub fn rotate(&self, v: &Vector2<f64>) -> Vector2<f64> {
        rotate(self.cos_sin, v)
    }
}
