//! The barriers of a robot among a scene: every (robot part, obstacle) pair, their
//! support barriers, then the movers.

use super::barrier::{Barrier, BarrierError, Other, StateTerms};
use super::cull::{far_pair_test, provably_far};
use super::mover::{push_mover_barriers, Scene};
use super::pair::PairSd;
use super::params::{CbfParams, CheckedParams};
use super::support::{neighbouring_supports, push_support_barriers};
use crate::model::{Model, State};
use crate::polygon::ConvexPolygon;
use crate::pose::PlacedRobot;

/// The barriers of every (robot part, obstacle) pair at state `x`, with constraints.
///
/// `robot` is the robot's shape as a union of convex parts in its body frame;
/// `obstacles` are convex parts in the world. With `params.skip_far`, a pair is skipped
/// when it is provably so far apart that the constraint holds for *every* input in the
/// bounds: the first-order constraint is implied once
/// `γ (sd_lb − d_safe) > |p'|max + r |θ'|max + ε`, where `sd_lb` is a lower bound of sd
/// (`sd_lower_bound`), `r` the robot part's radius about its body origin
/// (which bounds `|∂sd/∂θ|`; `|∂sd/∂p| = 1`), and the rates come from
/// [`Model::pose_rate_bound`]. The unicycle's high-order constraint is skipped on a like
/// bound of `ψ1' + α2 ψ1` over the input box, which also bounds how fast the sd normal
/// turns (by `1 / sd`), and of the turn row. Where the closest features are an edge and
/// a vertex, the gaps to the neighbouring vertices follow as support barriers (see
/// [`Barrier::support`]), unless the pair passes that test on its exact sd. Skipping
/// therefore never changes the filtered input: what it leaves out holds for every input.
///
/// The output is reserved once for one barrier per pair; only support barriers beyond
/// that grow it.
pub fn barriers(
    model: Model,
    robot: &[ConvexPolygon],
    obstacles: &[ConvexPolygon],
    x: &[f64],
    params: &CbfParams,
) -> Result<Vec<Barrier>, BarrierError> {
    barriers_among(model, robot, &Scene::obstacles(obstacles), x, params)
}

/// [`barriers`] against a whole [`Scene`]: the obstacles it names (all, or the broad
/// phase's candidates) as there, then every mover, a barrier per (robot part, mover) pair
/// with rows shared with a peer or whole against an agent (see [`mover`](super::mover)). Robot part by
/// robot part, obstacles come before movers.
///
/// A mover whose pose, velocity or clearance is not finite, or whose clearance is
/// negative, is an error naming it, and so is a candidate index past the obstacles.
pub fn barriers_among(
    model: Model,
    robot: &[ConvexPolygon],
    scene: &Scene<'_>,
    x: &[f64],
    params: &CbfParams,
) -> Result<Vec<Barrier>, BarrierError> {
    let state = model.state(x)?;
    let params = params.clone().checked(model)?;
    barriers_at(robot, scene, &state, &params)
}

/// [`barriers_among`] at a state and with parameters parsed already (for the same
/// model): only the scene is checked.
pub fn barriers_at(
    robot: &[ConvexPolygon],
    scene: &Scene<'_>,
    state: &State,
    params: &CheckedParams,
) -> Result<Vec<Barrier>, BarrierError> {
    debug_assert_eq!(
        state.model(),
        params.model(),
        "state and parameters of one model"
    );
    let (model, x, params): (_, &[f64], &CbfParams) = (state.model(), state, params);
    scene.check()?;
    if robot.len() != 1 && !scene.known.is_empty() {
        return Err(BarrierError::KnownPairs {
            known: scene.known.len(),
            movers: 0,
        });
    }
    let (u_min, u_max) = params.bounds(model);
    let (p_rate, theta_rate) = model.pose_rate_bound(x, u_min, u_max);
    let at = StateTerms::new(model, x);
    let (obstacles, candidates) = (scene.obstacles, scene.candidate_count());
    let mut out = Vec::with_capacity(robot.len() * (candidates + scene.movers.len()));
    for (part, shape) in robot.iter().enumerate() {
        let placed = PlacedRobot::new(shape, model.pose(x));
        let horizon = (p_rate + shape.radius() * theta_rate + params.epsilon) / params.gamma;
        // The robot part's bounding circle in the world, once for all obstacles.
        let (centre, rr) = placed.bounding_circle();
        let skip = far_pair_test(model, x, (u_min, u_max), shape.radius(), horizon, params);
        for k in 0..candidates {
            let index = scene.candidate(k);
            let obstacle = &obstacles[index];
            if params.skip_far && provably_far(&skip, (&centre, rr), obstacle, params.geometry) {
                continue;
            }
            let other = Other::obstacle(index, params.d_safe);
            let pair = PairSd::at(&placed, obstacle, params.geometry)?;
            out.push(Barrier::new(&at, params, part, &other, None, &pair));
            // Translation alone never hands the support to another vertex: only models
            // that turn meet the kink. A pair that passes the far-pair test on its exact
            // sd holds for every input, kink or not (the test bounds sd's own rates), so
            // it needs no support barriers: they would hold the robot to a gap stricter
            // than sd, and drop out whenever the pair is skipped on a lower bound.
            let facet = pair
                .facet
                .filter(|_| model != Model::SingleIntegrator && !skip(pair.sd));
            if let Some(facet) = facet {
                let supports = neighbouring_supports(&placed, obstacle, facet);
                let far = |lever: f64, sd: f64| {
                    let horizon = (p_rate + lever * theta_rate + params.epsilon) / params.gamma;
                    far_pair_test(model, x, (u_min, u_max), lever, horizon, params)(sd)
                };
                push_support_barriers(&mut out, &at, params, part, &other, far, supports);
            }
        }
        push_mover_barriers(
            &mut out,
            &at,
            x,
            params,
            (part, &placed),
            scene.movers,
            scene.known,
        )?;
    }
    Ok(out)
}
