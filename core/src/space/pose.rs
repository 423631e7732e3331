//! Poses in SE(3), their tangent space, and a robot's shape placed at a pose.

use nalgebra::{Point3, Quaternion, UnitQuaternion, Vector3, Vector6};

use super::polyhedron::ConvexPolyhedron;
use crate::polygon::MAX_COORDINATE;

/// How far from 1 a quaternion's norm may be and still be taken (and normalised) as a
/// rotation. A quaternion written out to 6 significant digits is within 1e-5; one further
/// off is a caller's mistake, not rounding.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// A pose `q = (p, R)`: a body-frame point `v` lands at `p + R v` in the world.
///
/// Its tangent space is `(δp, ω)`: a translation, and a rotation vector applied in the
/// world frame, `R ← exp([ω]×) R`, about the body origin. Every gradient "with respect to
/// the pose" in [`crate::space`] is the six numbers `(∂/∂p, ∂/∂ω)` in that order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// World position of the body origin.
    pub position: Vector3<f64>,
    /// Orientation of the body frame in the world.
    pub rotation: UnitQuaternion<f64>,
}

/// Why seven numbers are not a pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    /// A coordinate is NaN or infinite.
    #[error("the pose {0:?} is not finite")]
    NonFinite([f64; 7]),
    /// A position coordinate is beyond [`MAX_COORDINATE`].
    #[error("the position {0:?} is beyond ±{MAX_COORDINATE:e}")]
    OutOfRange([f64; 3]),
    /// The quaternion's norm is further than [`QUATERNION_NORM_TOLERANCE`] from 1.
    #[error("the quaternion (w, x, y, z) = {quaternion:?} has norm {norm}, not 1 (within {QUATERNION_NORM_TOLERANCE})")]
    NotUnit {
        /// As given, (w, x, y, z).
        quaternion: [f64; 4],
        /// Its norm.
        norm: f64,
    },
}

impl Pose {
    /// The pose at `position` with the unit quaternion `(w, x, y, z)`, normalised.
    pub fn new(position: [f64; 3], quaternion: [f64; 4]) -> Result<Self, PoseError> {
        let all = [
            position[0],
            position[1],
            position[2],
            quaternion[0],
            quaternion[1],
            quaternion[2],
            quaternion[3],
        ];
        if all.iter().any(|c| !c.is_finite()) {
            return Err(PoseError::NonFinite(all));
        }
        if position.iter().any(|c| c.abs() > MAX_COORDINATE) {
            return Err(PoseError::OutOfRange(position));
        }
        let [w, x, y, z] = quaternion;
        let q = Quaternion::new(w, x, y, z);
        let norm = q.norm();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(PoseError::NotUnit { quaternion, norm });
        }
        Ok(Self {
            position: Vector3::from(position),
            rotation: UnitQuaternion::from_quaternion(q),
        })
    }

    /// The pose at `position` with the quaternion `(w, x, y, z)` scaled to unit norm,
    /// whatever its norm (not zero): for poses made in code, where [`Pose::new`] is for
    /// poses read from outside.
    pub fn normalized(position: [f64; 3], [w, x, y, z]: [f64; 4]) -> Self {
        Self {
            position: Vector3::from(position),
            rotation: UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z)),
        }
    }

    /// The pose at `position`, turned by `yaw` about the world z axis.
    pub fn from_yaw(position: [f64; 3], yaw: f64) -> Self {
        Self {
            position: Vector3::from(position),
            rotation: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        }
    }

    /// The identity: body frame = world frame.
    pub fn identity() -> Self {
        Self {
            position: Vector3::zeros(),
            rotation: UnitQuaternion::identity(),
        }
    }

    /// The seven numbers `(x, y, z, qw, qx, qy, qz)`.
    pub fn to_array(&self) -> [f64; 7] {
        let q = self.rotation.quaternion();
        let p = self.position;
        [p.x, p.y, p.z, q.w, q.i, q.j, q.k]
    }

    /// The pose moved along the tangent vector `(δp, ω)`: `p + δp`, `exp([ω]×) R`.
    pub fn perturbed(&self, delta: &Vector6<f64>) -> Self {
        let dp = delta.fixed_rows::<3>(0).into_owned();
        let omega = delta.fixed_rows::<3>(3).into_owned();
        Self {
            position: self.position + dp,
            rotation: UnitQuaternion::from_scaled_axis(omega) * self.rotation,
        }
    }

    /// `(centre, radius)` of the sphere about the body origin that holds `shape` at this
    /// pose.
    pub fn bounding_sphere_of(&self, shape: &ConvexPolyhedron) -> (Vector3<f64>, f64) {
        (self.position, shape.radius())
    }
}

/// A robot's shape placed at a pose: its corners, face normals and edge directions in the
/// world, computed once for every query against it.
#[derive(Debug, Clone)]
pub struct PlacedRobot<'a> {
    /// The shape, body frame.
    pub shape: &'a ConvexPolyhedron,
    /// Where it is.
    pub pose: Pose,
    /// Corners in the world: `w_j = p + R v_j`.
    vertices: Inline<Point3<f64>, INLINE_CORNERS>,
    /// Face normals in the world: `m_k = R m_k^b`.
    normals: Inline<Vector3<f64>, INLINE_FACES>,
}

/// Corners and faces a [`PlacedRobot`] holds in place; a larger shape's go on the heap.
/// Twelve corners have at most 2 · 12 − 4 = 20 faces; a box has 8 and 6.
const INLINE_CORNERS: usize = 12;
const INLINE_FACES: usize = 2 * INLINE_CORNERS - 4;

/// Up to `N` items in place, more on the heap: a query on a small shape allocates nothing.
#[derive(Debug, Clone)]
enum Inline<T, const N: usize> {
    Here { items: [T; N], len: usize },
    Heap(Vec<T>),
}

impl<T: Copy, const N: usize> Inline<T, N> {
    /// `place` of each of `from`; `blank` fills the unused places.
    #[inline]
    fn new<S>(from: &[S], blank: T, place: impl Fn(&S) -> T) -> Self {
        if from.len() > N {
            return Self::Heap(from.iter().map(place).collect());
        }
        Self::Here {
            items: std::array::from_fn(|k| from.get(k).map_or(blank, &place)),
            len: from.len(),
        }
    }

    #[inline]
    fn as_slice(&self) -> &[T] {
        match self {
            Self::Here { items, len } => &items[..*len],
            Self::Heap(items) => items,
        }
    }
}

impl<'a> PlacedRobot<'a> {
    /// `shape` at `pose`.
    pub fn new(shape: &'a ConvexPolyhedron, pose: Pose) -> Self {
        let r = pose.rotation.to_rotation_matrix();
        let vertices = Inline::new(shape.vertices(), Point3::origin(), |v| {
            Point3::from(r * v.coords + pose.position)
        });
        let normals = Inline::new(shape.faces(), Vector3::zeros(), |f| r * f.normal);
        Self {
            shape,
            pose,
            vertices,
            normals,
        }
    }

    /// The world corners.
    #[inline]
    pub fn vertices(&self) -> &[Point3<f64>] {
        self.vertices.as_slice()
    }

    /// The world normals of the faces, in the shape's order.
    #[inline]
    pub(crate) fn normals(&self) -> &[Vector3<f64>] {
        self.normals.as_slice()
    }

    /// The world normal of face `k`.
    #[inline]
    pub fn normal(&self, k: usize) -> Vector3<f64> {
        self.normals()[k]
    }

    /// The world offset of face `k`: `m_k · w` for its corners `w`.
    #[inline]
    pub fn offset(&self, k: usize) -> f64 {
        self.shape.faces()[k].offset + self.normals()[k].dot(&self.pose.position)
    }

    /// A world point in the body frame, `Rᵀ (x − p)`: to test it against the shape's faces
    /// with one dot each.
    #[inline]
    pub(crate) fn to_body(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.pose
            .rotation
            .inverse_transform_vector(&(x - self.pose.position))
    }

    /// Arm of corner `j` about the body origin, world frame: `w_j − p`.
    pub fn arm(&self, j: usize) -> Vector3<f64> {
        self.vertices()[j].coords - self.pose.position
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quaternion_far_from_unit_is_refused_and_a_near_one_normalised() {
        assert!(matches!(
            Pose::new([0.0; 3], [2.0, 0.0, 0.0, 0.0]),
            Err(PoseError::NotUnit { .. })
        ));
        let p = Pose::new([1.0, 2.0, 3.0], [1.0 + 1e-5, 0.0, 0.0, 0.0]).unwrap();
        assert!((p.rotation.quaternion().norm() - 1.0).abs() < 1e-15);
        assert!(matches!(
            Pose::new([f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
            Err(PoseError::NonFinite(_))
        ));
    }

    #[test]
    fn perturbing_by_a_world_rotation_vector_turns_the_body_about_its_origin() {
        let p = Pose::from_yaw([1.0, 0.0, 0.0], 0.0);
        let turned = p.perturbed(&Vector6::new(
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            std::f64::consts::FRAC_PI_2,
        ));
        let x = turned.rotation * Vector3::x();
        assert!((x - Vector3::y()).norm() < 1e-15);
        assert_eq!(turned.position, p.position);
    }
}
