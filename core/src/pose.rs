//! Robot poses in SE(2) and the robot shape placed at a pose.

use std::sync::OnceLock;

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
    /// `shape`'s [`bounding_circle`](ConvexPolygon::bounding_circle) with the shape placed
    /// at this pose: `(centre, radius)`, world frame. (The circle about the frame's origin
    /// instead has radius [`ConvexPolygon::radius`].)
    #[inline]
    pub fn bounding_circle_of(&self, shape: &ConvexPolygon) -> (Vector2<f64>, f64) {
        let (s, c) = self.theta.sin_cos();
        placed_circle(shape, &self.position(), (c, s))
    }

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

/// A robot shape placed at a pose, shared by every obstacle: the rotation, world vertices
/// and normals.
///
/// The distance code finds each world vertex where it uses it ([`vertex`](Self::vertex),
/// the same arithmetic every time), so it needs no vertex list; [`PlacedRobot::new`] still
/// makes the list [`vertices`](Self::vertices) up front (one allocation per placement, none
/// per obstacle), and a one-off placement inside [`crate::signed_distance`] skips it.
#[derive(Debug, Clone)]
pub struct PlacedRobot<'a> {
    /// The robot's shape in its body frame.
    pub shape: &'a ConvexPolygon,
    /// The pose it is placed at.
    pub pose: Pose,
    /// World vertices `w_j = p + Rot(theta) v_j`: made by `new`, on the first call to
    /// `vertices` after `unlisted`.
    vertices: OnceLock<Vec<Point2<f64>>>,
    /// `(cos θ, sin θ)`.
    pub(crate) cos_sin: (f64, f64),
    /// `θ + π` wrapped to [0, 2π): angle(−m_j) = angle(m_j^body) + turn (mod 2π).
    pub(crate) turn: f64,
    /// `(cos θ, sin θ)` to 4e-5 (see [`rough_cos_sin`]), ready before `sin_cos` returns:
    /// for guesses that only decide how much work is done, never what is found.
    pub(crate) rough_cos_sin: (f64, f64),
}

impl<'a> PlacedRobot<'a> {
    /// Places `shape` (body frame) at `pose`, with its world vertex list.
    pub fn new(shape: &'a ConvexPolygon, pose: Pose) -> Self {
        let mut placed = Self::unlisted(shape, pose);
        let vertices: Vec<_> = (0..shape.len()).map(|j| placed.vertex(j)).collect();
        placed.vertices = OnceLock::from(vertices);
        placed
    }

    /// Places `shape` at `pose` without making the vertex list (no allocation), for a
    /// placement that serves one query.
    pub(crate) fn unlisted(shape: &'a ConvexPolygon, pose: Pose) -> Self {
        use std::f64::consts::PI;
        let turn = wrap_turn(pose.theta + PI);
        let rough_cos_sin = rough_cos_sin(turn);
        let (s, c) = pose.theta.sin_cos();
        Self {
            shape,
            pose,
            vertices: OnceLock::new(),
            cos_sin: (c, s),
            turn,
            rough_cos_sin,
        }
    }

    /// The edge of `−R` whose normal angle is least, where the CO merge starts, by its
    /// place in the shape's [`merge_edges`](ConvexPolygon::merge_edges).
    #[inline]
    pub(crate) fn merge_start(&self) -> usize {
        use std::f64::consts::TAU;
        // The body's normal angles increase from its first edge; adding `turn`, the world
        // sequence starts where the sum first passes 2π (or at the body's first edge).
        let turn = self.turn;
        let k = self
            .shape
            .merge_edges()
            .partition_point(|e| e.angle + turn < TAU);
        if k == self.shape.len() {
            0
        } else {
            k
        }
    }

    /// World unit outward normal `m_j = Rot(θ) m_j^body` of edge `j`.
    #[inline]
    pub fn normal(&self, j: usize) -> Vector2<f64> {
        let (c, s) = self.cos_sin;
        let v = self.shape.normals()[j];
        Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
    }

    /// World vertices, counter-clockwise (made, and allocated, on the first call).
    pub fn vertices(&self) -> &[Point2<f64>] {
        self.vertices
            .get_or_init(|| (0..self.shape.len()).map(|j| self.vertex(j)).collect())
    }

    /// World vertex `w_j = p + Rot(θ) v_j`.
    #[inline]
    pub fn vertex(&self, j: usize) -> Point2<f64> {
        self.world(&self.shape.vertices()[j])
    }

    /// `p + Rot(θ) v`: a body-frame point in the world.
    #[inline]
    pub(crate) fn world(&self, v: &Point2<f64>) -> Point2<f64> {
        Point2::from(self.pose.position() + self.rotate(&v.coords))
    }

    /// `Rot(θ) v_j`: vertex `j` relative to the body origin, in world axes.
    #[inline]
    pub(crate) fn arm(&self, j: usize) -> Vector2<f64> {
        let (c, s) = self.cos_sin;
        let v = self.shape.vertices()[j];
        Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
    }
}

/// `t.rem_euclid(2π)`, bit for bit, without the float remainder for `t` within a turn
/// of [0, 2π) (every heading in (−3π, 3π)): there the remainder is `t` or `t ± 2π`, the
/// subtraction exact (Sterbenz) and the addition the one `rem_euclid` makes.
#[inline]
fn wrap_turn(t: f64) -> f64 {
    use std::f64::consts::TAU;
    if (0.0..TAU).contains(&t) {
        t
    } else if (TAU..2.0 * TAU).contains(&t) {
        t - TAU
    } else if t > -TAU && t < 0.0 {
        t + TAU
    } else {
        t.rem_euclid(TAU)
    }
}

/// `(cos θ, sin θ)` to 4e-5 in each, from `turn = θ + π` in [0, 2π] and a few
/// multiplications, no call.
///
/// With `q` the nearest whole number of quarter turns in `turn`, `r = turn − q π/2` lies in
/// [−π/4, π/4], where Taylor polynomials give `sin r` to `r⁷/7! < 3.7e-5` and `cos r` to
/// `r⁸/8! < 3.6e-6`. `θ = turn − π` is `q + 2` quarter turns plus `r`: `k = (q + 2) mod 4`
/// swaps the two for odd `k` and sets the signs.
#[inline(always)]
fn rough_cos_sin(turn: f64) -> (f64, f64) {
    use std::f64::consts::{FRAC_2_PI, FRAC_PI_2};
    // Adding 1.5 · 2^52 rounds `turn / (π/2)` (in [0, 4]) to a whole number, which the
    // sum's low mantissa bits then hold.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    let big = turn * FRAC_2_PI + ROUND;
    let q = big.to_bits();
    let r = turn - (big - ROUND) * FRAC_PI_2;
    let r2 = r * r;
    let sin_r = r * (1.0 - r2 * (1.0 / 6.0 - r2 * (1.0 / 120.0)));
    let cos_r = 1.0 - r2 * (0.5 - r2 * (1.0 / 24.0 - r2 * (1.0 / 720.0)));
    let k = (q + 2) & 3;
    // Odd `k` swaps the two; cos θ < 0 for k = 1, 2 (cos θ = −sin r at k = 1), sin θ < 0
    // for k = 2, 3. Bit masks rather than branches: `k` is as likely one as another.
    let swap = 0u64.wrapping_sub(k & 1);
    let (cb, sb) = (cos_r.to_bits(), sin_r.to_bits());
    let (c, s) = ((cb & !swap) | (sb & swap), (sb & !swap) | (cb & swap));
    (
        f64::from_bits(c ^ ((((k + 1) >> 1) & 1) << 63)),
        f64::from_bits(s ^ ((k >> 1) << 63)),
    )
}

impl PlacedRobot<'_> {
    /// `Rot(θ) v`: a body-frame vector in world axes, at this pose.
    #[inline]
    pub fn rotate(&self, v: &Vector2<f64>) -> Vector2<f64> {
        rotate(self.cos_sin, v)
    }

    /// The shape's bounding circle in the world: `(centre, radius)`, the body-frame
    /// circle about the centroid ([`ConvexPolygon::bounding_circle`]) moved with the body.
    #[inline]
    pub fn bounding_circle(&self) -> (Vector2<f64>, f64) {
        placed_circle(self.shape, &self.pose.position(), self.cos_sin)
    }
}

/// `shape`'s bounding circle, world frame, for the body at `position` turned by
/// `(cos θ, sin θ)`: the one arithmetic behind [`PlacedRobot::bounding_circle`] and
/// [`Pose::bounding_circle_of`].
#[inline]
pub(crate) fn placed_circle(
    shape: &ConvexPolygon,
    position: &Vector2<f64>,
    cos_sin: (f64, f64),
) -> (Vector2<f64>, f64) {
    let (cb, r) = shape.bounding_circle();
    (position + rotate(cos_sin, &cb.coords), r)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rough rotation is within its stated 4e-5 of `sin_cos` at every heading,
    /// whole turns away included.
    #[test]
    fn rough_cos_sin_follows_sin_cos() {
        let shape = ConvexPolygon::regular(3, 1.0).unwrap();
        for k in -20_000..20_000 {
            let theta = k as f64 * 1e-3;
            let placed = PlacedRobot::unlisted(&shape, Pose::new(0.0, 0.0, theta));
            let (c, s) = placed.cos_sin;
            let (rc, rs) = placed.rough_cos_sin;
            assert!((rc - c).abs() < 4e-5 && (rs - s).abs() < 4e-5, "{theta}");
        }
    }
}
