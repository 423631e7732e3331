//! Signed distance between a posed robot polygon and an obstacle polygon, computed as the
//! signed distance of the origin to their configuration obstacle (paper eq. 7–14), with
//! its gradient with respect to the pose (eq. 15–17).
//!
//! Conventions: `sd > 0` is the minimum distance between disjoint shapes, `sd < 0` minus
//! the penetration depth of overlapping ones, `sd = 0` touching. The gradient `∂sd/∂q`
//! is over `q = (x, y, θ)`; its first two entries are the unit [`SignedDistance::normal`].

pub(crate) mod clarabel;
mod exact;
mod inside;
mod jacobian;
mod posed;
mod walk;

use nalgebra::{Matrix2x3, Point2, Vector2, Vector3};

use crate::configuration_obstacle::{witnesses_on_facet, ConfigurationObstacle, Facet, Feature};
use crate::polygon::ConvexPolygon;
use crate::pose::{PlacedRobot, Pose};

pub use jacobian::JacobianMethod;
pub(crate) use posed::other_side;
pub use posed::{signed_distance_posed, PosedSignedDistance};

/// How `sd` and `z*` are computed. Both give the same answer to solver tolerance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SdMethod {
    /// Closed form: projection of the origin on the CO polygon when outside, the facet of
    /// least offset when inside (eq. 12–13), no solver. Outside, a walk along the edge
    /// merge from the facet that faces the robot finds the projection without building
    /// the rest of the CO (O(log n + log m) and a step per facet passed); inside, one pass
    /// of the merge finds the facet of least offset without keeping the others, O(n + m).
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

/// The constraints of the CO that are active at `z*`, named by the features that make
/// them (see [`Feature`]), so they can be read without the CO at hand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActiveSet {
    /// One facet: `z*` lies on it (inside it, or it is the facet of least depth).
    Facet(Feature),
    /// Two facets: `z*` is the CO vertex where the first ends and the second begins.
    Vertex(Feature, Feature),
}

impl ActiveSet {
    /// The features of the active facets, in CO order.
    pub fn features(&self) -> impl Iterator<Item = Feature> {
        let (a, b) = match *self {
            ActiveSet::Facet(f) => (f, None),
            ActiveSet::Vertex(f, g) => (f, Some(g)),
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
    /// A pose in space has a NaN or infinite coordinate, `(x, y, z, qw, qx, qy, qz)`.
    #[error("the pose {0:?} is not finite")]
    NonFiniteSpatialPose([f64; 7]),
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
    /// Jacobian `∂n/∂q` of [`normal`](Self::normal): the `(x, y)` rows of the Hessian of
    /// `sd` with respect to `q`. Outside at a CO vertex it grows as `1 / sd`.
    pub normal_dq: Matrix2x3<f64>,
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
    let placed = PlacedRobot::unlisted(robot, pose);
    signed_distance_placed(&placed, obstacle, options)
}

/// [`signed_distance`] for a robot already placed at its pose (share one [`PlacedRobot`]
/// across all obstacles of a control step).
#[inline]
pub fn signed_distance_placed(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
    options: &SdOptions,
) -> Result<SignedDistance, SdError> {
    let critical = match options.method {
        SdMethod::Exact => {
            // The walk answers only when the origin is outside, the pass only when it is
            // inside, so their order changes nothing but the time taken; nor does leaving
            // out the pass where the bounding circles are apart.
            let walk = || walk::critical_point(robot, obstacle);
            let pass = || inside::critical_point(robot, obstacle);
            let found = if walk::surely_inside(robot, obstacle) {
                pass().or_else(walk)
            } else {
                walk().or_else(|| {
                    (!walk::surely_outside(robot, obstacle))
                        .then(pass)
                        .flatten()
                })
            };
            found.unwrap_or_else(|| {
                exact::critical_point(&ConfigurationObstacle::new(robot, obstacle))
            })
        }
        SdMethod::Clarabel => {
            clarabel::critical_point(&ConfigurationObstacle::new(robot, obstacle))?
        }
    };
    Ok(finish(robot, obstacle, critical, options.jacobian))
}

/// Active constraints by their place in a whole CO's facet list.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Slot {
    /// Facet `k`.
    Facet(usize),
    /// The vertex where facet `.0` ends and facet `.1` begins.
    Vertex(usize, usize),
}

/// The active facets, with what [`finish`] needs of their neighbours.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Active {
    /// One facet, and the CO vertex where it ends, `(obstacle vertex, robot vertex)`.
    Facet { facet: Facet, end: (usize, usize) },
    /// The facets before and after the active CO vertex.
    Vertex { before: Facet, after: Facet },
}

/// What a method finds: `sd`, `z*` and the active set.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Critical {
    pub sd: f64,
    pub z_star: Vector2<f64>,
    pub active: Active,
    /// True when the origin is inside (or on) the CO.
    pub inside: bool,
}

impl Critical {
    /// A critical point found on a whole CO, its active set given by facet positions.
    pub(crate) fn on(
        co: &ConfigurationObstacle<'_>,
        sd: f64,
        z_star: Vector2<f64>,
        slot: Slot,
        inside: bool,
    ) -> Self {
        let facets = co.facets();
        let active = match slot {
            Slot::Facet(k) => {
                let end = facets[(k + 1) % facets.len()].feature;
                Active::Facet {
                    facet: facets[k],
                    end: (end.obstacle, end.robot),
                }
            }
            Slot::Vertex(k, l) => Active::Vertex {
                before: facets[k],
                after: facets[l],
            },
        };
        Self {
            sd,
            z_star,
            active,
            inside,
        }
    }
}

/// Normal, witnesses and gradient from the critical point, common to every method.
#[inline]
fn finish(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
    c: Critical,
    jacobian: JacobianMethod,
) -> SignedDistance {
    let (normal, (witness_robot, witness_obstacle), active) = match c.active {
        Active::Facet { facet, end } => (
            facet.a,
            witnesses_on_facet(
                robot,
                obstacle,
                (facet.feature.obstacle, facet.feature.robot),
                end,
                &c.z_star,
            ),
            ActiveSet::Facet(facet.feature),
        ),
        Active::Vertex { before, after } => {
            let normal = if c.inside || c.z_star.norm() == 0.0 {
                after.a
            } else {
                -c.z_star / c.z_star.norm()
            };
            let v = after.feature;
            (
                normal,
                (robot.vertex(v.robot), obstacle.vertices()[v.obstacle]),
                ActiveSet::Vertex(before.feature, after.feature),
            )
        }
    };
    let (dz_dq, normal_dq) =
        jacobian::critical_point_jacobian(robot, obstacle, &c, &normal, jacobian);
    // sd = |z*| outside, -|z*| inside; either way d sd = -normal · dz*.
    let grad = -(dz_dq.transpose() * normal);
    SignedDistance {
        sd: c.sd,
        z_star: c.z_star,
        active,
        normal,
        witness_robot,
        witness_obstacle,
        grad,
        dz_dq,
        normal_dq,
    }
}
