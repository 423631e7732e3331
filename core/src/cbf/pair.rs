//! The geometry of one (robot part, obstacle part) pair: its signed distance and the
//! derivatives a barrier needs, on the exact polygons or on their bounding circles.
//!
//! # The other side of a pair, read off
//!
//! Two bodies `A` at `q_A` and `B` at `q_B` (both may move) have one signed distance
//! `sd(q_A, q_B)`, symmetric in the two. [`PairSd::at`] evaluates it from `A`'s side
//! (`B` placed in the world as an obstacle): `sd`, `n_A = ∂sd/∂p_A`, `∂sd/∂θ_A`, `z*` and
//! `∂n_A/∂q_A`. [`PairSd::swapped`] gives `B`'s side from those alone, with no second
//! evaluation, from two facts that hold for every `(q_A, q_B)`:
//!
//! * moving both bodies by the same translation changes nothing, so
//!   `∂sd/∂p_B = −n_A` and `∂n_A/∂p_B = −∂n_A/∂p_A`;
//! * turning both by the same angle `δ` about `p_B` turns `p_A − p_B`, both headings and
//!   `n_A` with them and leaves `sd`, so (with `J = Rot(π/2)`, `d = p_A − p_B`)
//!   `∂sd/∂θ_B = −∂sd/∂θ_A − n_A · J d` and
//!   `∂n_A/∂θ_B = J n_A − ∂n_A/∂θ_A − (∂n_A/∂p_A) J d`.
//!
//! `B`'s normal is `n_B = ∂sd/∂p_B = −n_A`, so `∂n_B/∂p_B = ∂n_A/∂p_A` and
//! `∂n_B/∂θ_B = ∂n_A/∂θ_A + (∂n_A/∂p_A) J d − J n_A`. `B`'s configuration obstacle is
//! `A`'s reflected through the origin, so `z*_B = −z*_A`, and the active facet names the
//! same two features with the roles of robot and obstacle exchanged. Both identities are
//! exact wherever sd is differentiable (the features stay the same), and on the bounding
//! circles as on the polygons; the tests hold them against a second evaluation from `B`'s
//! side and against finite differences.

use nalgebra::{Matrix2, Matrix2x3, Vector2, Vector3};

use super::params::Geometry;
use crate::configuration_obstacle::{Feature, FeatureKind};
use crate::distance::{other_side, signed_distance_placed, ActiveSet, SdError, SdOptions};
use crate::polygon::ConvexPolygon;
use crate::pose::{perp, PlacedRobot, Pose};

/// The signed distance of a pair and its pose derivatives, in world axes, seen from the
/// robot's side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairSd {
    /// Signed distance: `> 0` disjoint, `< 0` overlapping.
    pub sd: f64,
    /// `∂sd/∂q` over the pose `q = (x, y, θ)`; its `(x, y)` part is the unit normal `n`,
    /// pointing from the obstacle towards the robot.
    pub grad_q: Vector3<f64>,
    /// Critical point `z*` in M_D-space.
    pub z_star: Vector2<f64>,
    /// `∂n/∂q` of the unit normal `n = ∂sd/∂(x, y)`.
    pub normal_dq: Matrix2x3<f64>,
    /// The active facet when the foot of the origin lies on one facet outside the CO:
    /// where the closest features are an edge and a vertex (see
    /// [`super::Barrier::support`]).
    pub facet: Option<Feature>,
}

impl PairSd {
    /// The pair of `robot` (placed) and `obstacle` (world frame) on the shapes `geometry`
    /// names.
    pub fn at(
        robot: &PlacedRobot<'_>,
        obstacle: &ConvexPolygon,
        geometry: Geometry,
    ) -> Result<PairSd, SdError> {
        match geometry {
            Geometry::Polygons => Self::polygons(robot, obstacle),
            Geometry::Circles => Ok(Self::circles(robot, obstacle)),
        }
    }

    /// The exact polygons: sd of the origin to their configuration obstacle.
    fn polygons(robot: &PlacedRobot<'_>, obstacle: &ConvexPolygon) -> Result<PairSd, SdError> {
        let s = signed_distance_placed(robot, obstacle, &SdOptions::default())?;
        let facet = match s.active {
            ActiveSet::Facet(f) if s.sd > 0.0 => Some(f),
            _ => None,
        };
        Ok(PairSd {
            sd: s.sd,
            grad_q: s.grad,
            z_star: s.z_star,
            normal_dq: s.normal_dq,
            facet,
        })
    }

    /// The same pair seen from the obstacle's side, where the obstacle is a body at
    /// `other_pose` and this side's robot was at `pose`: see the module docs.
    ///
    /// ```
    /// # use polycbf_core::cbf::{Geometry, PairSd};
    /// # use polycbf_core::{ConvexPolygon, PlacedRobot, Pose};
    /// let square = ConvexPolygon::rectangle(1.0, 1.0).unwrap();
    /// let (a, b) = (Pose::new(0.0, 0.0, 0.3), Pose::new(2.5, 0.4, -0.2));
    /// let world = |q: Pose| square.transformed(q.position(), q.theta);
    /// let from_a = PairSd::at(&PlacedRobot::new(&square, a), &world(b), Geometry::Polygons).unwrap();
    /// let from_b = PairSd::at(&PlacedRobot::new(&square, b), &world(a), Geometry::Polygons).unwrap();
    /// let read_off = from_a.swapped(a, b);
    /// assert!((read_off.sd - from_b.sd).abs() < 1e-12);
    /// assert!((read_off.grad_q - from_b.grad_q).norm() < 1e-12);
    /// ```
    pub fn swapped(&self, pose: Pose, other_pose: Pose) -> PairSd {
        let d = pose.position() - other_pose.position();
        // The other body's normal is `−n`: its Jacobian is minus that of `n`.
        let (grad_q, dn_dq) = other_side(&self.grad_q, &self.normal_dq, &d);
        PairSd {
            sd: self.sd,
            grad_q,
            z_star: -self.z_star,
            normal_dq: -dn_dq,
            facet: self.facet.map(mirrored),
        }
    }

    /// Each polygon replaced by its bounding circle about its centroid.
    fn circles(robot: &PlacedRobot<'_>, obstacle: &ConvexPolygon) -> PairSd {
        let (centre, rr) = robot.bounding_circle();
        let (co, ro) = obstacle.bounding_circle();
        // The world arm from the body origin to the circle's centre, for ∂d/∂θ.
        let arm = robot.rotate(&robot.shape.centroid().coords);
        let d = centre - co.coords;
        let dist = d.norm();
        let u = if dist > 0.0 { d / dist } else { Vector2::x() };
        let sd = dist - rr - ro;
        // u = d / |d| with ∂d/∂q = [I | J arm]: ∂u/∂q = (I − u uᵀ) ∂d/∂q / |d|.
        let dd = Matrix2x3::new(1.0, 0.0, -arm.y, 0.0, 1.0, arm.x);
        let du = if dist > 0.0 {
            (Matrix2::identity() - u * u.transpose()) * dd / dist
        } else {
            Matrix2x3::zeros()
        };
        PairSd {
            sd,
            grad_q: Vector3::new(u.x, u.y, u.dot(&perp(&arm))),
            z_star: -u * sd,
            normal_dq: du,
            facet: None,
        }
    }
}

/// The features of a facet with the roles of robot and obstacle exchanged: an obstacle
/// edge swept by a robot vertex is, seen from the other body, its robot edge swept by an
/// obstacle vertex, and parallel edges stay parallel edges.
fn mirrored(f: Feature) -> Feature {
    let kind = match f.kind {
        FeatureKind::ObstacleEdge => FeatureKind::RobotEdge,
        FeatureKind::RobotEdge => FeatureKind::ObstacleEdge,
        FeatureKind::ParallelEdges => FeatureKind::ParallelEdges,
    };
    Feature {
        kind,
        obstacle: f.robot,
        robot: f.obstacle,
    }
}
