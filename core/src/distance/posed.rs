//! Signed distance between two posed polygons, `R_i(q_i)` and `R_j(q_j)`, with its
//! gradient with respect to both poses: the geometry of two robots that see each other.
//!
//! # Derivation
//!
//! Place `R_j` at `q_j` in the world: it is an obstacle polygon `O = R_j(q_j)`, and
//! `CO = R_j(q_j) ⊕ (−R_i(q_i))` is the configuration obstacle of the robot `R_i` against
//! it. Holding `q_j` fixed, `sd(R_i(q_i), O)` is the robot–obstacle signed distance of
//! [`crate::configuration_obstacle`], so `∂sd/∂q_i` and `∂n/∂q_i` are its derivatives,
//! rotation included.
//!
//! For `q_j`, the "obstacle" turns as well as moves, and the facet derivatives of that
//! module do not cover it. Two facts about the pair give them without a second
//! evaluation ([`other_side`]). Translating both polygons by the same `t` changes
//! nothing, so `∂sd/∂p_i + ∂sd/∂p_j = 0`, that is `∂sd/∂p_j = −n`, and likewise
//! `∂n/∂p_j = −∂n/∂p_i`. Turning the whole scene by `δ` about `p_j` turns `d = p_i − p_j`,
//! both headings and the normal with it and keeps sd, which gives
//! `∂sd/∂θ_i + ∂sd/∂θ_j + n · J d = 0` (`J = Rot(π/2)`) and
//! `∂n/∂p_i J d + ∂n/∂θ_i + ∂n/∂θ_j = J n`. Both hold for every `(q_i, q_j)`, so they hold
//! of the derivatives wherever sd is differentiable. The swapped pair (`R_j` the robot,
//! `R_i(q_i)` the obstacle) has the configuration obstacle `−CO` and the same sd, and its
//! robot-side derivatives are an independent account of the same numbers; the tests
//! check `grad_other` against it and against finite differences.
//!
//! Both computations are smooth where the active features stay the same, and sd has the
//! kinks of the robot–obstacle case (a change of the closest features) in `q_j` as in
//! `q_i`. At a tie (two facets of equal depth inside) the two sides may pick different
//! facets; each derivative is then one of the one-sided ones.

use nalgebra::{Matrix2x3, Point2, Vector2, Vector3};

use super::{signed_distance, ActiveSet, SdError, SdOptions};
use crate::polygon::ConvexPolygon;
use crate::pose::Pose;

/// The signed distance of two posed polygons and its derivatives with respect to both
/// poses, in world axes. Robot `i` is the first polygon, `j` the other.
#[derive(Debug, Clone, PartialEq)]
pub struct PosedSignedDistance {
    /// `sd(R_i(q_i), R_j(q_j))`: `> 0` disjoint, `< 0` overlapping; symmetric in `i, j`.
    pub sd: f64,
    /// Critical point `z*` of QP (10) or LP (12) on `CO = R_j(q_j) ⊕ (−R_i(q_i))`.
    pub z_star: Vector2<f64>,
    /// The active constraints at `z*`, features named as robot `i`, obstacle `j`.
    pub active: ActiveSet,
    /// `∂sd/∂p_i`, unit: it points from `j` towards `i`. `∂sd/∂p_j = −normal`.
    pub normal: Vector2<f64>,
    /// The point of `R_i` (world frame) closest to `R_j`, or deepest inside it.
    pub witness_robot: Point2<f64>,
    /// The point of `R_j` (world frame) closest to `R_i`, or deepest inside it.
    /// `witness_other − witness_robot = z*`.
    pub witness_other: Point2<f64>,
    /// `∂sd/∂q_i` over `q_i = (x_i, y_i, θ_i)`.
    pub grad: Vector3<f64>,
    /// `∂sd/∂q_j` over `q_j = (x_j, y_j, θ_j)`.
    pub grad_other: Vector3<f64>,
    /// `∂n/∂q_i` of [`normal`](Self::normal).
    pub normal_dq: Matrix2x3<f64>,
    /// `∂n/∂q_j` of [`normal`](Self::normal).
    pub normal_dq_other: Matrix2x3<f64>,
}

/// Signed distance between `robot` at `pose` and `other` at `other_pose` (both polygons
/// in their body frames), with its gradient over both poses. `options` serve both sides.
///
/// ```
/// use polycbf_core::{signed_distance_posed, ConvexPolygon, Pose, SdOptions};
/// let square = ConvexPolygon::rectangle(1.0, 1.0).unwrap();
/// let (i, j) = (Pose::new(0.0, 0.0, 0.0), Pose::new(3.0, 0.0, 0.0));
/// let s = signed_distance_posed(&square, i, &square, j, &SdOptions::default()).unwrap();
/// assert!((s.sd - 2.0).abs() < 1e-12);
/// assert!((s.grad.x + 1.0).abs() < 1e-12 && (s.grad_other.x - 1.0).abs() < 1e-12);
/// ```
pub fn signed_distance_posed(
    robot: &ConvexPolygon,
    pose: Pose,
    other: &ConvexPolygon,
    other_pose: Pose,
    options: &SdOptions,
) -> Result<PosedSignedDistance, SdError> {
    for p in [pose, other_pose] {
        if !p.is_finite() {
            return Err(SdError::NonFinitePose {
                x: p.x,
                y: p.y,
                theta: p.theta,
            });
        }
    }
    let placed = other.transformed(other_pose.position(), other_pose.theta);
    let ij = signed_distance(robot, pose, &placed, options)?;
    let (grad_other, normal_dq_other) = other_side(
        &ij.grad,
        &ij.normal_dq,
        &(pose.position() - other_pose.position()),
    );
    Ok(PosedSignedDistance {
        sd: ij.sd,
        z_star: ij.z_star,
        active: ij.active,
        normal: ij.normal,
        witness_robot: ij.witness_robot,
        witness_other: ij.witness_obstacle,
        grad: ij.grad,
        grad_other,
        normal_dq: ij.normal_dq,
        normal_dq_other,
    })
}

/// `(∂sd/∂q_j, ∂n/∂q_j)` of a pair from robot `i`'s side, `∂sd/∂q_i` and `∂n/∂q_i`, with
/// `d = p_i − p_j` the offset between the two body origins (see the module docs).
#[inline]
pub(crate) fn other_side(
    grad: &Vector3<f64>,
    normal_dq: &Matrix2x3<f64>,
    d: &Vector2<f64>,
) -> (Vector3<f64>, Matrix2x3<f64>) {
    let n = grad.xy();
    let jd = Vector2::new(-d.y, d.x);
    let dn_dp = normal_dq.fixed_columns::<2>(0);
    let dn_dtheta = Vector2::new(-n.y, n.x) - normal_dq.column(2) - dn_dp * jd;
    let mut dn_dq = -*normal_dq;
    dn_dq.set_column(2, &dn_dtheta);
    (Vector3::new(-n.x, -n.y, -grad.z - n.dot(&jd)), dn_dq)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exchanging the two polygons exchanges the two gradients and negates the normal.
    #[test]
    fn swapping_the_pair_swaps_the_gradients() {
        let tri = ConvexPolygon::new(&[[0.5, 0.0], [-0.3, 0.3], [-0.3, -0.3]]).unwrap();
        let hex = ConvexPolygon::regular(6, 0.7).unwrap();
        let (qi, qj) = (Pose::new(-0.4, 0.9, 0.3), Pose::new(1.1, -0.2, 2.0));
        let o = SdOptions::default();
        let ij = signed_distance_posed(&tri, qi, &hex, qj, &o).unwrap();
        let ji = signed_distance_posed(&hex, qj, &tri, qi, &o).unwrap();
        // Two merges of mirrored COs: equal to rounding of a few operations on O(1) data.
        assert!((ij.sd - ji.sd).abs() < 1e-12);
        assert!((ij.normal + ji.normal).norm() < 1e-12);
        assert!((ij.grad - ji.grad_other).norm() < 1e-12);
        assert!((ij.grad_other - ji.grad).norm() < 1e-12);
    }

    /// A pose with a NaN is an error whichever side it is on.
    #[test]
    fn a_non_finite_pose_is_an_error() {
        let sq = ConvexPolygon::rectangle(1.0, 1.0).unwrap();
        let (ok, bad) = (Pose::new(0.0, 0.0, 0.0), Pose::new(f64::NAN, 0.0, 0.0));
        let o = SdOptions::default();
        assert!(signed_distance_posed(&sq, bad, &sq, ok, &o).is_err());
        assert!(signed_distance_posed(&sq, ok, &sq, bad, &o).is_err());
    }
}
