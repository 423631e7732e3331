//! The support barriers at sd's kink: where a pair's closest features are an edge and a
//! vertex, the gaps between that edge's line and the vertices next to the supporting one,
//! any of which can take over as the robot turns.

use nalgebra::{Matrix2x3, Point2, Vector2, Vector3};

use super::barrier::{Barrier, Other, StateTerms};
use super::cull::holds_in_box;
use super::pair::PairSd;
use super::params::CbfParams;
use crate::configuration_obstacle::{Feature, FeatureKind};
use crate::polygon::ConvexPolygon;
use crate::pose::{perp, PlacedRobot};

/// The gaps between the line of `facet`'s edge and the other polygon's vertices next to
/// the one that supports it, with their derivatives: `(vertex, gap, |∂gap/∂θ|)`.
///
/// Obstacle edge `e` (outward normal `n`, offset `b`) against robot vertex `w_k = p + R v_k`:
/// the gap `n · w_k − b` has `∂/∂p = n`, `∂/∂θ = n · J R v_k`, and a fixed normal. Robot
/// edge `j` (world normal `m = R m_j`) against obstacle vertex `o_i`: the gap
/// `m · (o_i − w_j)` has `∂/∂p = −m`, `∂/∂θ = J m · (o_i − p)`, and its normal `−m` turns
/// with the robot, `∂(−m)/∂θ = −J m`. Parallel edges merged into one facet have both
/// robot vertices of their robot edge as candidates.
///
/// A gap to an edge's line is what sd becomes if that vertex takes over with its foot
/// on the edge; where the foot would fall beyond the edge's end the gap is stricter
/// than sd, and holds the robot back more than needed (a robot edge's line runs on past
/// a shelf's far corner), which the far-pair test and the box check mostly drop.
pub(crate) fn neighbouring_supports<'a>(
    placed: &'a PlacedRobot<'_>,
    obstacle: &'a impl Outline,
    facet: Feature,
) -> impl Iterator<Item = (usize, PairSd, f64)> + 'a {
    let m = placed.shape.len();
    let n_o = obstacle.edges();
    let candidates = match facet.kind {
        FeatureKind::ObstacleEdge => [(facet.robot + m - 1) % m, (facet.robot + 1) % m],
        FeatureKind::ParallelEdges => [facet.robot, (facet.robot + 1) % m],
        FeatureKind::RobotEdge => [(facet.obstacle + n_o - 1) % n_o, (facet.obstacle + 1) % n_o],
    };
    candidates.into_iter().map(move |k| {
        let gap = match facet.kind {
            FeatureKind::ObstacleEdge | FeatureKind::ParallelEdges => {
                let w = placed.vertices()[k];
                let e = facet.obstacle;
                let n = obstacle.normal(e);
                let gap = n.dot(&w.coords) - obstacle.offset(e);
                PairSd {
                    sd: gap,
                    grad_q: Vector3::new(n.x, n.y, n.dot(&perp(&placed.arm(k)))),
                    z_star: -n * gap,
                    normal_dq: Matrix2x3::zeros(),
                    facet: None,
                }
            }
            FeatureKind::RobotEdge => {
                let o = obstacle.vertex(k);
                let j = facet.robot;
                let mj = placed.normal(j);
                let gap = mj.dot(&(o - placed.vertices()[j]));
                let turn = perp(&mj);
                let mut normal_dq = Matrix2x3::zeros();
                normal_dq.set_column(2, &-turn);
                PairSd {
                    sd: gap,
                    grad_q: Vector3::new(
                        -mj.x,
                        -mj.y,
                        turn.dot(&(o.coords - placed.pose.position())),
                    ),
                    z_star: mj * gap,
                    normal_dq,
                    facet: None,
                }
            }
        };
        (k, gap, gap.grad_q.z.abs())
    })
}

/// The other polygon of a pair as the support barriers read it, in the world: an obstacle,
/// or a mover placed at its pose (whose vertices and normals are found where used).
pub(crate) trait Outline {
    /// How many edges (and vertices).
    fn edges(&self) -> usize;
    /// Vertex `k`.
    fn vertex(&self, k: usize) -> Point2<f64>;
    /// The unit outward normal of edge `e`.
    fn normal(&self, e: usize) -> Vector2<f64>;
    /// The offset `b` of edge `e`'s line `normal · z = b`.
    fn offset(&self, e: usize) -> f64;
    /// Its bounding circle, `(centre, radius)`.
    fn circle(&self) -> (Vector2<f64>, f64);
}

impl Outline for ConvexPolygon {
    fn edges(&self) -> usize {
        self.len()
    }
    fn vertex(&self, k: usize) -> Point2<f64> {
        self.vertices()[k]
    }
    fn normal(&self, e: usize) -> Vector2<f64> {
        self.normals()[e]
    }
    fn offset(&self, e: usize) -> f64 {
        self.offsets()[e]
    }
    fn circle(&self) -> (Vector2<f64>, f64) {
        let (centre, radius) = self.bounding_circle();
        (centre.coords, radius)
    }
}

impl Outline for PlacedRobot<'_> {
    fn edges(&self) -> usize {
        self.shape.len()
    }
    fn vertex(&self, k: usize) -> Point2<f64> {
        PlacedRobot::vertex(self, k)
    }
    fn normal(&self, e: usize) -> Vector2<f64> {
        PlacedRobot::normal(self, e)
    }
    fn offset(&self, e: usize) -> f64 {
        PlacedRobot::normal(self, e).dot(&PlacedRobot::vertex(self, e).coords)
    }
    fn circle(&self) -> (Vector2<f64>, f64) {
        self.bounding_circle()
    }
}

/// Appends to `out` the barriers of the `supports` gaps `(vertex, gap, |∂gap/∂θ|)` of
/// robot part `part` against `other` that can constrain the input: `far(lever, gap)` is
/// the far-pair test of the pair, which holds for a gap as for sd with its `|∂gap/∂θ|` in
/// place of the radius; what passes it is checked exactly, and what holds in the whole
/// input box is left out.
pub(super) fn push_support_barriers(
    out: &mut Vec<Barrier>,
    at: &StateTerms,
    params: &CbfParams,
    part: usize,
    other: &Other,
    far: impl Fn(f64, f64) -> bool,
    supports: impl Iterator<Item = (usize, PairSd, f64)>,
) {
    let (u_min, u_max) = params.bounds(at.model);
    for (k, gap, lever) in supports {
        if far(lever, gap.sd) {
            continue;
        }
        let b = Barrier::new(at, params, part, other, Some(k), &gap);
        if !holds_in_box(&b, u_min, u_max) {
            out.push(b);
        }
    }
}
