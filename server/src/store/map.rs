//! A map as the filter uses it: every polygon and parameter validated, obstacles on a grid.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use crate::refusal::Refusal;
use polycbf_core::cbf::{CbfOrder, CbfParams, ParamError};
use polycbf_core::grid::{Aabb, BoxGrid, CELL};
use polycbf_core::model::Model;
use polycbf_core::ConvexPolygon;
use polycbf_proto::{
    ErrorBody, MapState, MapSummary, Order, ParamsPatch, DEFAULT_D_SAFE, DEFAULT_EPSILON,
    DEFAULT_FLEET_TTL_S, DEFAULT_GAMMA, DEFAULT_ROBOT_D_SAFE, MAX_FLEET_TTL_S,
};

/// A map ready for the filter.
#[derive(Debug)]
pub struct Map {
    /// The map as stored and served.
    pub state: MapState,
    /// Obstacle polygons, in `state.obstacles` order.
    pub obstacles: Vec<ConvexPolygon>,
    /// The obstacles' boxes on a grid, for the broad phase.
    pub grid: BoxGrid,
    /// Named robot shapes.
    pub shapes: BTreeMap<String, Arc<ConvexPolygon>>,
}

/// What the fleet parameters of a request or map say, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FleetParams {
    /// Whether the robot is kept off the other robots and agents.
    pub peers: bool,
    /// The margin between a robot and another robot or an agent, metres.
    pub robot_d_safe: f64,
    /// How long an entry counts.
    pub ttl: Duration,
}

impl FleetParams {
    /// The fleet parameters `patch` sets, the rest from the protocol's defaults;
    /// `field` names the patch in errors (`params`, `defaults`).
    pub fn of(patch: &ParamsPatch, field: &str) -> Result<Self, ErrorBody> {
        Self::parse(patch).map_err(|e| e.refusal(field))
    }

    /// [`FleetParams::of`], its error the core's: `robot_d_safe` is a margin as the
    /// core's are, `fleet_ttl_s` a lifetime of [`FleetParams::check_ttl`].
    fn parse(patch: &ParamsPatch) -> Result<Self, ParamError> {
        let robot_d_safe = CbfParams::check_margin(
            "robot_d_safe",
            patch.robot_d_safe.unwrap_or(DEFAULT_ROBOT_D_SAFE),
        )?;
        let ttl = Self::check_ttl(
            "fleet_ttl_s",
            patch.fleet_ttl_s.unwrap_or(DEFAULT_FLEET_TTL_S),
        )?;
        Ok(Self {
            peers: patch.peers.unwrap_or(true),
            robot_d_safe,
            ttl,
        })
    }

    /// A fleet entry's lifetime, seconds, as `field` gives it: `0 < s <=`
    /// [`MAX_FLEET_TTL_S`].
    pub fn check_ttl(field: &'static str, s: f64) -> Result<Duration, ParamError> {
        let ok = s > 0.0 && s <= MAX_FLEET_TTL_S;
        ParamError::check(
            field,
            s,
            ok,
            format!("must be > 0 and at most {MAX_FLEET_TTL_S}"),
        )
        .map(Duration::from_secs_f64)
    }
}

pub(super) fn polygon(what: &str, vertices: &[[f64; 2]]) -> Result<ConvexPolygon, ErrorBody> {
    ConvexPolygon::new(vertices).map_err(|e| e.refusal(what))
}

/// The CBF parameters `model`'s robots get from `patch`, the rest from the protocol's
/// defaults. Not checked here: the core checks them ([`CbfParams::validate`]).
pub fn resolve_params(model: Model, patch: &ParamsPatch) -> CbfParams {
    let order = match patch.order {
        None => CbfOrder::safe_default(model),
        Some(Order::First) => CbfOrder::FirstOrder,
        Some(Order::High { alpha1, alpha2 }) => CbfOrder::HighOrder { alpha1, alpha2 },
    };
    CbfParams {
        order,
        gamma: patch.gamma.unwrap_or(DEFAULT_GAMMA),
        d_safe: patch.d_safe.unwrap_or(DEFAULT_D_SAFE),
        epsilon: patch.epsilon.unwrap_or(DEFAULT_EPSILON),
        u_min: patch.u_min.clone(),
        u_max: patch.u_max.clone(),
        ..CbfParams::default()
    }
}

impl Map {
    /// Validates every polygon and parameter of `state`.
    pub fn build(state: MapState) -> Result<Self, ErrorBody> {
        let obstacles = state
            .obstacles
            .iter()
            .enumerate()
            .map(|(k, o)| polygon(&format!("obstacles[{k}] ({})", o.id), &o.vertices))
            .collect::<Result<Vec<_>, _>>()?;
        let shapes = state
            .shapes
            .iter()
            .map(|(name, v)| {
                let shape = polygon(&format!("shapes.{name}"), v)?;
                Ok((name.clone(), Arc::new(shape)))
            })
            .collect::<Result<BTreeMap<_, _>, ErrorBody>>()?;
        // Checked for any model (the high-order default included); bound lengths wait
        // for the robot's model.
        resolve_params(Model::Unicycle, &state.defaults)
            .validate_gains()
            .map_err(|e| e.refusal("defaults"))?;
        FleetParams::of(&state.defaults, "defaults")?;
        let grid = BoxGrid::new(obstacles.iter().map(Aabb::of).collect(), CELL);
        Ok(Self {
            state,
            obstacles,
            grid,
            shapes,
        })
    }

    /// The summary for the status.
    pub fn summary(&self) -> MapSummary {
        MapSummary {
            map: self.state.map.clone(),
            version: self.state.version,
            obstacles: self.state.obstacles.len(),
        }
    }
}
