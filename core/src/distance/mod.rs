//! Signed distance between a posed robot polygon and an obstacle polygon, computed as the
//! signed distance of the origin to their configuration obstacle (paper eq. 7–14), with
//! its gradient with respect to the pose (eq. 15–17).
//!
//! Conventions: `sd > 0` is the minimum distance between disjoint shapes, `sd < 0` minus
//! the penetration depth of overlapping ones, `sd = 0` touching. The gradient `∂sd/∂q`
//! is over `q = (x, y, θ)`; its first two entries are the unit [`SignedDistance::normal`].

mod clarabel;
mod exact;
mod jacobian;

use nalgebra::{Matrix2x3, Point2, Vector2, Vector3};

use crate::configuration_obstacle::ConfigurationObstacle;
use crate::polygon::ConvexPolygon;
use crate::pose::{PlacedRobot, Pose};

pub use jacobian::JacobianMethod;

/// How `sd` and `z*` are computed. Both give the same answer to solver tolerance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SdMethod {
    /// Closed form: projection of the origin on the CO polygon when outside, the facet of
    /// least offset when inside (eq. 12–13). O(n + m), no solver.
    #[default]
    Exact,
    /// The paper's optimisation route: QP (10) when outside, LP (12) when inside, solved by
    /// Clarabel, with the active set read from the duals (Sec. IV-A).
    Clarabel,
}

/// Options of a signed-distance query.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SdOptions {
    /// How `sd` and `z*` are found.
    pub method: SdMethod,
    /// How `∂A^c/∂q`, `∂b^c/∂q` are found.
    pub jacobian: JacobianMethod,
}

/// The constraints of the CO that are active at `z*`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActiveSet {
    /// One facet: `z*` lies on facet `k` (inside it, or the facet of least depth).
    Facet(usize),
    /// Two facets: `z*` is the CO vertex where facet `.0` ends and facet `.1` begins.
    Vertex(usize, usize),
}

impl ActiveSet {
    /// The active facet indices.
    pub fn facets(&self) -> impl Iterator<Item = usize> {
        let (a, b) = match *self {
            ActiveSet::Facet(k) => (k, None),
            ActiveSet::Vertex(k, l) => (k, Some(l)),
        };
        std::iter::once(a).chain(b)
    }
}

/// Why a signed-distance query could not be answered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SdError {
    /// The pose has a NaN or infinite coordinate.
    #[error("the pose ({x}, {y}, {theta}) is not finite")]
    NonFinitePose {
        /// x.
        x: f64,
        /// y.
        y: f64,
        /// theta.
        theta: f64,
    },
    /// Clarabel did not solve QP (10) or LP (12).
    #[error("the {problem} solver stopped with status {status}")]
    Solver {
        /// Which problem.
        problem: &'static str,
        /// Clarabel's status.
        status: String,
    },
}

/// The answer to a signed-distance query.
#[derive(Debug, Clone, PartialEq)]
pub struct SignedDistance {
    /// `sd(R(q), O)`: distance if disjoint (> 0), minus penetration depth if overlapping.
    pub sd: f64,
    /// Critical point `z*` in M_D-space: the projection of the origin on the CO boundary
    /// (eq. 10 outside, eq. 13 inside). `|z*| = |sd|`.
    pub z_star: Vector2<f64>,
    /// The active constraints at `z*`.
    pub active: ActiveSet,
    /// Unit vector, world frame, along which translating the robot increases `sd` fastest:
    /// it points from the obstacle towards the robot. Equal to `∂sd/∂(x, y)` and to the
    /// CO's outward normal at `z*`.
    pub normal: Vector2<f64>,
    /// The point of the robot (world frame) closest to the obstacle, or deepest inside it.
    pub witness_robot: Point2<f64>,
    /// The point of the obstacle (world frame) closest to the robot, or deepest inside it.
    /// `witness_obstacle − witness_robot = z*`.
    pub witness_obstacle: Point2<f64>,
    /// `∂sd/∂q` for `q = (x, y, θ)`.
    pub grad: Vector3<f64>,
    /// Jacobian `∂z*/∂q` of the critical point (from eq. 16).
    pub dz_dq: Matrix2x3<f64>,
}

/// Signed distance between `robot` (body frame) placed at `pose` and `obstacle` (world
/// frame), with its pose gradient.
///
/// ```
/// use polycbf_core::{signed_distance, ConvexPolygon, Pose, SdOptions};
/// let robot = ConvexPolygon::rectangle(1.0, 1.0).unwrap();
/// let wall = ConvexPolygon::rectangle(2.0, 2.0).unwrap();
/// let sd = signed_distance(&robot, Pose::new(3.0, 0.0, 0.0), &wall, &SdOptions::default()).unwrap();
/// assert!((sd.sd - 1.5).abs() < 1e-12);
/// assert!((sd.grad.x - 1.0).abs() < 1e-12); // moving right moves away
/// ```
pub fn signed_distance(
    robot: &ConvexPolygon,
    pose: Pose,
    obstacle: &ConvexPolygon,
    options: &SdOptions,
) -> Result<SignedDistance, SdError> {
    if !pose.is_finite() {
        return Err(SdError::NonFinitePose {
            x: pose.x,
            y: pose.y,
            theta: pose.theta,
        });
    }
    let placed = PlacedRobot::new(robot, pose);
    signed_distance_placed(&placed, obstacle, options)
}

/// [`signed_distance`] for a robot already placed at its pose (share one [`PlacedRobot`]
/// across all obstacles of a control step).
pub fn signed_distance_placed(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
    options: &SdOptions,
) -> Result<SignedDistance, SdError> {
    let co = ConfigurationObstacle::new(robot, obstacle);
    let critical = match options.method {
        SdMethod::Exact => exact::critical_point(&co),
        SdMethod::Clarabel => clarabel::critical_point(&co)?,
    };
    Ok(finish(&co, critical, options.jacobian))
}

/// What a method finds: `sd`, `z*` and the active set.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Critical {
    pub sd: f64,
    pub z_star: Vector2<f64>,
    pub active: ActiveSet,
    /// True when the origin is inside (or on) the CO.
    pub inside: bool,
}

/// Normal, witnesses and gradient from the critical point, common to every method.
fn finish(co: &ConfigurationObstacle<'_>, c: Critical, jacobian: JacobianMethod) -> SignedDistance {
    let facets = co.facets();
    let (normal, (witness_robot, witness_obstacle)) = match c.active {
        ActiveSet::Facet(k) => (facets[k].a, co.witnesses_on_facet(k, &c.z_star)),
        ActiveSet::Vertex(_, l) => {
            let normal = if c.inside || c.z_star.norm() == 0.0 {
                facets[l].a
            } else {
                -c.z_star / c.z_star.norm()
            };
            (normal, co.witnesses_at_vertex(l))
        }
    };
    let dz_dq = jacobian::critical_point_jacobian(co, &c, jacobian);
    // sd = |z*| outside, -|z*| inside; either way d sd = -normal · dz*.
    let grad = -(dz_dq.transpose() * normal);
    SignedDistance {
        sd: c.sd,
        z_star: c.z_star,
        active: c.active,
        normal,
        witness_robot,
        witness_obstacle,
        grad,
        dz_dq,
    }
}
