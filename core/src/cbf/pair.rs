//! The geometry of one (robot part, obstacle part) pair: its signed distance and the
//! derivatives a barrier needs, on the exact polygons or on their bounding circles.

use nalgebra::{Matrix2, Matrix2x3, Vector2, Vector3};

use super::params::Geometry;
use crate::configuration_obstacle::Feature;
use crate::distance::{signed_distance_placed, ActiveSet, SdError, SdOptions};
use crate::polygon::ConvexPolygon;
use crate::pose::{perp, PlacedRobot};

/// The signed distance of a pair and its pose derivatives, in world axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PairSd {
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
    /// The pair of `robot` (placed) and `obstacle` on the shapes `geometry` names.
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
