//! How near an obstacle must be to a robot part for its pair to matter this tick: the
//! radius within which a broad phase must look, so that what it leaves out is what
//! [`barriers`](super::barriers) would have skipped anyway.

use super::cull::far_pair_test;
use super::params::{CbfOrder, CbfParams, CheckedParams};
use crate::model::{Model, State};

/// Beyond this the skip test is not searched: the pair is taken to matter.
const FARTHEST: f64 = 1e6;

/// The distance `reach` such that every pair of this robot part (radius `part_radius`
/// about the body origin) with an obstacle whose sd lower bound exceeds `reach` is
/// skipped by [`barriers`](super::barriers) at state `x`: its constraint holds for every
/// input in the bounds. Infinite when no distance up to 1e6 m is provably harmless (the
/// high-order CBF on a model other than the unicycle, `skip_far` off, or parameters
/// that [`CbfParams::validate`] refuses).
///
/// First order: `d_safe + (|p'|max + r |θ'|max + ε) / γ` exactly. High order: the skip
/// test grows with its bound, so the least passing distance is found by bisection to
/// 1e-9 m relative, and `reach` is a distance where it passes.
pub fn obstacle_reach(model: Model, x: &[f64], part_radius: f64, params: &CbfParams) -> f64 {
    match (model.state(x), params.clone().checked(model)) {
        (Ok(state), Ok(params)) => obstacle_reach_at(&state, part_radius, &params),
        _ => f64::INFINITY,
    }
}

/// [`obstacle_reach`] at a state and with parameters parsed already (for one model).
pub fn obstacle_reach_at(state: &State, part_radius: f64, params: &CheckedParams) -> f64 {
    let (model, x, params): (_, &[f64], &CbfParams) = (state.model(), state, params);
    if !params.skip_far {
        return f64::INFINITY;
    }
    let bounds = params.bounds(model);
    let (p_rate, theta_rate) = model.pose_rate_bound(x, bounds.0, bounds.1);
    let horizon = (p_rate + part_radius * theta_rate + params.epsilon) / params.gamma;
    if params.order == CbfOrder::FirstOrder {
        return params.d_safe + horizon;
    }
    let skip = far_pair_test(model, x, bounds, part_radius, horizon, params);
    let mut hi = params.d_safe.max(1e-3);
    while !skip(hi) {
        hi *= 2.0;
        if hi > FARTHEST {
            return f64::INFINITY;
        }
    }
    let mut lo = hi / 2.0;
    while hi - lo > 1e-9 * hi {
        let mid = 0.5 * (lo + hi);
        if skip(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cbf::barriers;
    use crate::polygon::ConvexPolygon;

    /// An obstacle just beyond the reach is skipped by `barriers`, and one just inside
    /// it, on the first order, is not.
    #[test]
    fn beyond_the_reach_nothing_is_evaluated() {
        let robot = ConvexPolygon::new(&[[0.45, 0.0], [-0.3, 0.3], [-0.3, -0.3]]).unwrap();
        let cases = [
            (
                Model::KinematicUnicycle,
                vec![0.0, 0.0, 0.3],
                CbfOrder::FirstOrder,
            ),
            (
                Model::SingleIntegrator,
                vec![0.0, 0.0],
                CbfOrder::FirstOrder,
            ),
            (
                Model::Unicycle,
                vec![0.0, 0.0, 0.3, 0.8],
                CbfOrder::HighOrder {
                    alpha1: 1.0,
                    alpha2: 2.0,
                },
            ),
        ];
        for (model, x, order) in cases {
            let params = CbfParams {
                order,
                d_safe: 0.05,
                epsilon: 0.02,
                ..CbfParams::default()
            };
            let reach = obstacle_reach(model, &x, robot.radius(), &params);
            assert!(
                reach.is_finite() && reach > params.d_safe,
                "{model:?}: {reach}"
            );
            // A wall whose near face is `gap` beyond the robot's bounding circle.
            let (centre, rr) = model.pose(&x).bounding_circle_of(&robot);
            let wall = |gap: f64| {
                let left = centre.x + rr + gap;
                ConvexPolygon::new(&[
                    [left, -20.0],
                    [left + 1.0, -20.0],
                    [left + 1.0, 20.0],
                    [left, 20.0],
                ])
                .unwrap()
            };
            let far = barriers(
                model,
                std::slice::from_ref(&robot),
                &[wall(reach * 1.001 + 1e-9)],
                &x,
                &params,
            )
            .unwrap();
            assert!(
                far.is_empty(),
                "{model:?}: a wall beyond the reach was evaluated"
            );
            if order == CbfOrder::FirstOrder {
                let near = barriers(
                    model,
                    std::slice::from_ref(&robot),
                    &[wall(reach * 0.999)],
                    &x,
                    &params,
                )
                .unwrap();
                assert!(
                    !near.is_empty(),
                    "{model:?}: a wall inside the reach was skipped"
                );
            }
        }
    }

    #[test]
    fn no_reach_without_the_skip() {
        let params = CbfParams {
            skip_far: false,
            ..CbfParams::default()
        };
        assert_eq!(
            obstacle_reach(Model::SingleIntegrator, &[0.0, 0.0], 0.5, &params),
            f64::INFINITY
        );
        let bad = CbfParams {
            gamma: -1.0,
            ..CbfParams::default()
        };
        assert_eq!(
            obstacle_reach(Model::SingleIntegrator, &[0.0, 0.0], 0.5, &bad),
            f64::INFINITY
        );
    }
}
