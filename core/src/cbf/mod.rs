//! Control barrier functions `h_i(x) = sd(R(x), O_i) − d_safe` (paper eq. 14) and their
//! constraints `L_f h + L_g h u + γ h >= ε` (eq. 3, 18), one per (robot part, obstacle
//! part) pair (Remarks 1–2).
//!
//! [`barriers`] is the front door. Behind it: `params` (the settings), `pair` (a pair's
//! signed distance and derivatives), `barrier` (a barrier's constraint rows), `support`
//! (the support barriers at sd's kink) and `cull` (which pairs provably cannot constrain).

mod barrier;
mod cull;
mod pair;
mod params;
mod reach;
mod support;

pub use barrier::{Barrier, BarrierError};
pub use params::{CbfOrder, CbfParams, Geometry, ParamError};
pub use reach::obstacle_reach;

use barrier::StateTerms;
use cull::{far_pair_test, holds_in_box, provably_far};
use pair::PairSd;
use support::neighbouring_supports;

use crate::model::Model;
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
    model.check_state(x)?;
    params.validate(model)?;
    let (u_min, u_max) = params.bounds(model);
    let (p_rate, theta_rate) = model.pose_rate_bound(x, u_min, u_max);
    let at = StateTerms::new(model, x);
    let mut out = Vec::with_capacity(robot.len() * obstacles.len());
    for (part, shape) in robot.iter().enumerate() {
        let placed = PlacedRobot::new(shape, model.pose(x));
        let horizon = (p_rate + shape.radius() * theta_rate + params.epsilon) / params.gamma;
        // The robot part's bounding circle in the world, once for all obstacles.
        let (cb, rr) = shape.bounding_circle();
        let centre = placed.pose.position() + placed.rotate(&cb.coords);
        let skip = far_pair_test(model, x, (u_min, u_max), shape.radius(), horizon, params);
        for (index, obstacle) in obstacles.iter().enumerate() {
            if params.skip_far && provably_far(&skip, &centre, rr, obstacle) {
                continue;
            }
            let pair = PairSd::at(&placed, obstacle, params.geometry)?;
            out.push(Barrier::new(&at, params, (part, index), None, &pair));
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
                push_support_barriers(&mut out, &at, x, params, (part, index), supports);
            }
        }
    }
    Ok(out)
}

/// Appends to `out` the barriers of the `supports` gaps `(vertex, gap, |∂gap/∂θ|)` of
/// pair `(part, obstacle)` that can constrain the input: the far-pair test holds for a gap
/// as for sd, with its `|∂gap/∂θ|` in place of the radius; what passes it is checked
/// exactly, and what holds in the whole input box is left out.
fn push_support_barriers(
    out: &mut Vec<Barrier>,
    at: &StateTerms,
    x: &[f64],
    params: &CbfParams,
    pair: (usize, usize),
    supports: impl Iterator<Item = (usize, PairSd, f64)>,
) {
    let model = at.model;
    let (u_min, u_max) = params.bounds(model);
    let (p_rate, theta_rate) = model.pose_rate_bound(x, u_min, u_max);
    for (k, gap, lever) in supports {
        let horizon = (p_rate + lever * theta_rate + params.epsilon) / params.gamma;
        if far_pair_test(model, x, (u_min, u_max), lever, horizon, params)(gap.sd) {
            continue;
        }
        let b = Barrier::new(at, params, pair, Some(k), &gap);
        if !holds_in_box(&b, u_min, u_max) {
            out.push(b);
        }
    }
}
