//! Which pairs and support barriers can be left out of a tick: those whose constraint
//! provably holds for every input in the bounds, by a lower bound of sd or exactly.

use nalgebra::Vector2;

use super::barrier::Barrier;
use super::params::{CbfOrder, CbfParams, Geometry};
use super::support::Outline;
use crate::model::Model;

/// The test, for one robot part at state `x`, of whether a pair whose sd is at least `lb`
/// can be skipped: its constraint holds for every input in the bounds.
///
/// First order: once `γ (lb − d_safe)` exceeds `horizon · γ = |p'|max + r |θ'|max + ε` (see
/// [`barriers`](super::barriers)). High order, the unicycle only (other models are never
/// skipped): with `v` the speed, `a`, `ω` the input bounds' largest magnitudes and `r` the
/// robot part's radius about its body origin, `ψ1 = v n·e + α1 h >= α1 h − |v|`, and
/// `ψ1' = a n·e + v (ṅ·e + n·ė) + α1 ḣ` with `|ḣ| <= |v| + r ω` and
/// `|ṅ| <= |v| / sd + max(1, r / sd) ω`: outside the CO the normal turns only at a CO vertex
/// (`∂n/∂p = (I − n nᵀ) / sd`, `|∂n/∂θ| <= r / sd`) or with a robot edge (`|∂n/∂θ| = 1`).
/// So `ψ1' + α2 ψ1 >= ε` for every input once
/// `α2 (α1 (lb − d_safe) − |v|) − a − |v| (|v| / lb + max(1, r / lb) ω + ω) − α1 (|v| + r ω) >= ε`.
pub(crate) fn far_pair_test(
    model: Model,
    x: &[f64],
    (u_min, u_max): (&[f64], &[f64]),
    r: f64,
    horizon: f64,
    params: &CbfParams,
) -> impl Fn(f64) -> bool {
    let largest = |k: usize| u_min[k].abs().max(u_max[k].abs());
    let (omega, accel, v) = if model == Model::Unicycle {
        (largest(0), largest(1), x[3].abs())
    } else {
        (0.0, 0.0, 0.0)
    };
    let (order, d_safe, epsilon) = (params.order, params.d_safe, params.epsilon);
    move |lb: f64| match order {
        CbfOrder::FirstOrder => lb - d_safe > horizon,
        CbfOrder::HighOrder { alpha1, alpha2 } => {
            if model != Model::Unicycle || lb <= 0.0 {
                return false;
            }
            let turn = v / lb + (r / lb).max(1.0) * omega;
            let worst = alpha2 * (alpha1 * (lb - d_safe) - v)
                - accel
                - v * (turn + omega)
                - alpha1 * (v + r * omega);
            // The turn row holds for every input once `ψ1 − r ω >= ε / α2`, and
            // `ψ1 >= α1 h − |v|`.
            let worst_turn = alpha1 * (lb - d_safe) - v - r * omega;
            worst >= epsilon && worst_turn >= epsilon / alpha2
        }
    }
}

/// A lower bound of sd between a robot part inside the circle (`centre`, `radius`) and
/// `obstacle`: the larger of the bounding circles' distance and how far the circle lies
/// beyond an obstacle edge's line (the obstacle is inside every one), which is the
/// tighter for long obstacles.
pub(crate) fn sd_lower_bound(centre: &Vector2<f64>, radius: f64, obstacle: &impl Outline) -> f64 {
    let (co, ro) = obstacle.circle();
    let beyond = (0..obstacle.edges())
        .map(|e| obstacle.normal(e).dot(centre) - obstacle.offset(e))
        .fold(f64::NEG_INFINITY, f64::max);
    ((centre - co).norm() - ro).max(beyond) - radius
}

/// `skip(sd_lower_bound(..))`, trying the bounding circles' part of the bound alone first:
/// it is a lower bound of sd by itself and costs one norm where the edge lines cost one dot
/// product an edge, and `skip` only grows with the bound, so the answer is the same. On
/// [`Geometry::Circles`] the barrier's sd *is* the circles' distance, which the edge lines
/// may exceed: the circles' part alone is the bound.
pub(crate) fn provably_far(
    skip: &impl Fn(f64) -> bool,
    (centre, radius): (&Vector2<f64>, f64),
    obstacle: &impl Outline,
    geometry: Geometry,
) -> bool {
    let (co, ro) = obstacle.circle();
    skip((centre - co).norm() - ro - radius)
        || (geometry == Geometry::Polygons && skip(sd_lower_bound(centre, radius, obstacle)))
}

/// Whether `b`'s constraint holds for every input in the box `[u_min, u_max]`.
pub(crate) fn holds_in_box(b: &Barrier, u_min: &[f64], u_max: &[f64]) -> bool {
    b.rows().all(|(lhs, rhs)| {
        let least: f64 = lhs
            .iter()
            .zip(u_min.iter().zip(u_max))
            .map(|(&c, (&lo, &hi))| (c * lo).min(c * hi))
            .sum();
        least >= rhs
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::polygon::ConvexPolygon;
    use crate::pose::{PlacedRobot, Pose};
    use crate::sim::least_sd;
    use proptest::prelude::*;

    /// Beside a long wall, 1 m off its side and within its bounding circle, the edge
    /// lines prove the polygons far; on circles the pair is not left out.
    #[test]
    fn on_circles_only_the_circles_prove_a_pair_far() {
        let wall = ConvexPolygon::rectangle(8.0, 0.6).unwrap();
        let centre = Vector2::new(0.0, 1.3);
        let skip = |lb: f64| lb > 0.5;
        assert!(provably_far(
            &skip,
            (&centre, 0.2),
            &wall,
            Geometry::Polygons
        ));
        assert!(!provably_far(
            &skip,
            (&centre, 0.2),
            &wall,
            Geometry::Circles
        ));
        let far = Vector2::new(0.0, 5.0);
        assert!(provably_far(&skip, (&far, 0.2), &wall, Geometry::Circles));
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

        /// `provably_far` may try the circles' bound alone first only because the skip
        /// test grows with its bound: where it skips at `lb` it skips at every larger one.
        #[test]
        fn the_skip_test_grows_with_its_bound(
            v in -2.0..2.0f64, theta in -4.0..4.0f64, alpha1 in 0.2..4.0f64,
            alpha2 in 0.2..4.0f64, first in any::<bool>(), lb in 0.0..6.0f64, more in 0.0..3.0f64,
        ) {
            let (model, x) = if first {
                (Model::KinematicUnicycle, vec![0.0, 0.0, theta])
            } else {
                (Model::Unicycle, vec![0.0, 0.0, theta, v])
            };
            let params = CbfParams {
                order: if first { CbfOrder::FirstOrder } else { CbfOrder::HighOrder { alpha1, alpha2 } },
                epsilon: 0.05,
                ..CbfParams::default()
            };
            let (u_min, u_max) = params.bounds(model);
            let skip = far_pair_test(model, &x, (u_min, u_max), 0.5, 0.8, &params);
            prop_assert!(!skip(lb) || skip(lb + more), "skips at {lb} but not at {}", lb + more);
        }

        /// The far-pair skip's bound never exceeds sd (to 1e-12), for a triangle at any
        /// pose about a long wall and a pentagon.
        #[test]
        fn sd_lower_bound_is_below_sd(x in -6.0..6.0f64, y in -6.0..6.0f64, theta in -4.0..4.0f64) {
            let robot = ConvexPolygon::new(&[[0.45, 0.0], [-0.3, 0.3], [-0.3, -0.3]]).unwrap();
            let obstacles = [
                ConvexPolygon::rectangle(8.0, 0.6).unwrap(),
                ConvexPolygon::regular(5, 1.5).unwrap().translated([2.0, 3.0].into()),
            ];
            let placed = PlacedRobot::new(&robot, Pose::new(x, y, theta));
            let (centre, rr) = placed.bounding_circle();
            for o in &obstacles {
                let sd = least_sd(Model::KinematicUnicycle, std::slice::from_ref(&robot), o, &[x, y, theta]);
                let lb = sd_lower_bound(&centre, rr, o);
                prop_assert!(lb <= sd + 1e-12, "bound {lb} over sd {sd}");
            }
        }
    }
}
