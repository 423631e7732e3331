//! A map as the filter uses it: every polygon and parameter validated, obstacles on a grid.
//!
//! One check, [`Map::build`], for every map the store holds, written or loaded. What it
//! refuses, and with which code:
//! - counts, vertex counts, vector lengths and names: the protocol's limits
//!   (`limit_exceeded`, `bad_request` for a name);
//! - `limits` and `defaults` out of range: `bad_params` (`non_finite` for a NaN), so a
//!   map's defaults are never ones that every request relying on them would be refused
//!   for (crossed or huge bounds, a zero TTL);
//! - a vertex beyond [`MAX_MAP_COORDINATE`], a shape reaching beyond the map's
//!   `max_body_radius`: `limit_exceeded`; a polygon that is none: `bad_polygon`.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use crate::refusal::Refusal;
use polycbf_core::cbf::{CbfOrder, CbfParams, Geometry, ParamError};
use polycbf_core::grid::{Aabb, BoxGrid, CELL};
use polycbf_core::model::Model;
use polycbf_core::ConvexPolygon;
use polycbf_proto::limits::{MAX_MAP_COORDINATE, MAX_SPEED};
use polycbf_proto::{
    ErrorBody, ErrorCode, Limits, MapLimits, MapState, MapSummary, Order, ParamsPatch, Share,
    DEFAULT_D_SAFE, DEFAULT_EPSILON, DEFAULT_FLEET_TTL_S, DEFAULT_GAMMA, DEFAULT_KEEP_RIGHT,
    DEFAULT_ROBOT_D_SAFE, MAX_BODY_RADIUS, MAX_FLEET_TTL_S, MAX_PRIORITY, MIN_PRIORITY,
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
    /// The boxes of the obstacles' bounding circles on a grid: the broad phase of a robot
    /// whose barriers are on circles, which reach past a long obstacle's box.
    pub circle_grid: BoxGrid,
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
    /// How it splits a pair's constraint with a peer.
    pub share: Share,
    /// Its place in the order of way under [`Share::Priority`].
    pub priority: i32,
    /// Whether a robot held by a peer or an obstacle ahead turns right.
    pub keep_right: bool,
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
        let priority = patch.priority.unwrap_or(0);
        if !(MIN_PRIORITY..=MAX_PRIORITY).contains(&priority) {
            ParamError::check(
                "priority",
                f64::from(priority),
                false,
                format!("must be between {MIN_PRIORITY} and {MAX_PRIORITY}"),
            )?;
        }
        Ok(Self {
            peers: patch.peers.unwrap_or(true),
            robot_d_safe,
            ttl,
            share: patch.share.unwrap_or_default(),
            priority,
            keep_right: patch.keep_right.unwrap_or(DEFAULT_KEEP_RIGHT),
        })
    }

    /// A fleet entry's lifetime, seconds, as `field` gives it: `0 < s <=`
    /// [`MAX_FLEET_TTL_S`].
    pub fn check_ttl(field: &'static str, s: f64) -> Result<Duration, ParamError> {
        positive_up_to(field, s, MAX_FLEET_TTL_S).map(Duration::from_secs_f64)
    }
}

/// `value` if it is finite, `> 0` and at most `max`, else the error naming `field`. The
/// rule's text is written only for a value that breaks it: every request checks its
/// fleet parameters.
fn positive_up_to(field: &'static str, value: f64, max: f64) -> Result<f64, ParamError> {
    if value > 0.0 && value <= max {
        Ok(value)
    } else {
        ParamError::check(
            field,
            value,
            false,
            format!("must be > 0 and at most {max}"),
        )
    }
}

pub(super) fn polygon(what: &str, vertices: &[[f64; 2]]) -> Result<ConvexPolygon, ErrorBody> {
    ConvexPolygon::new(vertices).map_err(|e| e.refusal(what))
}

/// An obstacle part, `what` naming it: every coordinate finite (`non_finite`) and within
/// [`MAX_MAP_COORDINATE`] (`limit_exceeded`), then a convex polygon.
pub(super) fn obstacle(what: &str, vertices: &[[f64; 2]]) -> Result<ConvexPolygon, ErrorBody> {
    let beyond = vertices.iter().position(|v| {
        v.iter()
            .any(|c| c.is_finite() && c.abs() > MAX_MAP_COORDINATE)
    });
    if let Some(k) = beyond {
        let [x, y] = vertices[k];
        return Err(ErrorBody::new(
            ErrorCode::LimitExceeded,
            format!(
                "{what}: vertex {k} ({x}, {y}) is beyond the map bound of ±{MAX_MAP_COORDINATE} m"
            ),
        ));
    }
    polygon(what, vertices)
}

/// A map's `limits`: each in range, `bad_params` naming it (`non_finite` for a NaN).
fn check_map_limits(limits: &MapLimits) -> Result<(), ErrorBody> {
    let in_range = |field: &'static str, v: f64, max: f64| {
        positive_up_to(field, v, max).map_err(|e| e.refusal("limits"))
    };
    in_range("max_body_radius", limits.max_body_radius, MAX_BODY_RADIUS)?;
    in_range("max_robot_speed", limits.max_robot_speed, MAX_SPEED)?;
    in_range("max_agent_speed", limits.max_agent_speed, MAX_SPEED)?;
    Ok(())
}

/// A map's `defaults`, as far as they can be checked before a robot's model is known:
/// the gains, margins, orders and fleet parameters in range, the bounds finite, within
/// ±[`MAX_SPEED`] and not crossed where both are given (`bad_params`, `non_finite` for a
/// NaN). Their lengths are the protocol's limits' business, and the model's.
fn check_defaults(defaults: &ParamsPatch) -> Result<(), ErrorBody> {
    // Checked for any model (the high-order default included).
    let params = resolve_params(Model::Unicycle, defaults);
    params.validate_gains().map_err(|e| e.refusal("defaults"))?;
    for (what, bound) in [("u_min", &params.u_min), ("u_max", &params.u_max)] {
        let bound = bound.as_deref().unwrap_or_default();
        if let Some(k) = bound.iter().position(|v| v.abs() > MAX_SPEED) {
            return Err(ErrorBody::new(
                ErrorCode::BadParams,
                format!(
                    "defaults.{what}[{k}] = {} is out of range: at most {MAX_SPEED} in magnitude",
                    bound[k]
                ),
            ));
        }
    }
    FleetParams::of(defaults, "defaults")?;
    Ok(())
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
        geometry: match patch.geometry.unwrap_or_default() {
            polycbf_proto::Geometry::Polygons => Geometry::Polygons,
            polycbf_proto::Geometry::Circles => Geometry::Circles,
        },
        ..CbfParams::default()
    }
}

impl Map {
    /// Validates `state` whole and builds its grid: the map writes and the map files at
    /// start-up are held to this one check. In order: the protocol's counts and names
    /// ([`Limits`]), the map's `limits`, its `defaults`, every obstacle part (within
    /// [`MAX_MAP_COORDINATE`]) and every shape (within `limits.max_body_radius` of its
    /// origin, else `limit_exceeded`). Each error names its field.
    pub fn build(state: MapState) -> Result<Self, ErrorBody> {
        state.check_limits()?;
        check_map_limits(&state.limits)?;
        check_defaults(&state.defaults)?;
        let obstacles = state
            .obstacles
            .iter()
            .enumerate()
            .map(|(k, o)| obstacle(&format!("obstacles[{k}] ({})", o.id), &o.vertices))
            .collect::<Result<Vec<_>, _>>()?;
        let reach = state.limits.max_body_radius;
        let shapes = state
            .shapes
            .iter()
            .map(|(name, v)| {
                let shape = polygon(&format!("shapes.{name}"), v)?;
                if shape.radius() > reach {
                    return Err(ErrorBody::new(
                        ErrorCode::LimitExceeded,
                        format!(
                            "shapes.{name}: reaches {} m from its origin, beyond the map's \
                             limits.max_body_radius of {reach} m",
                            shape.radius()
                        ),
                    ));
                }
                Ok((name.clone(), Arc::new(shape)))
            })
            .collect::<Result<BTreeMap<_, _>, ErrorBody>>()?;
        let grid = BoxGrid::new(obstacles.iter().map(Aabb::of).collect(), CELL);
        let circle_box = |o: &ConvexPolygon| {
            let (centre, radius) = o.bounding_circle();
            Aabb {
                min: centre.coords.add_scalar(-radius),
                max: centre.coords.add_scalar(radius),
            }
        };
        let circle_grid = BoxGrid::new(obstacles.iter().map(circle_box).collect(), CELL);
        Ok(Self {
            state,
            obstacles,
            grid,
            circle_grid,
            shapes,
        })
    }

    /// Refuses a robot's or agent's (`what`'s) shape that reaches farther from its
    /// origin than the map's `max_body_radius`.
    pub fn within_body_radius(&self, what: &str, shape: &ConvexPolygon) -> Result<(), ErrorBody> {
        let max = self.state.limits.max_body_radius;
        if shape.radius() <= max {
            return Ok(());
        }
        Err(ErrorBody::new(
            ErrorCode::LimitExceeded,
            format!(
                "shape: reaches {:.3} m from the {what}'s origin, over map {:?}'s \
                 max_body_radius of {max} m",
                shape.radius(),
                self.state.map,
            ),
        ))
    }

    /// The summary for the status.
    pub fn summary(&self) -> MapSummary {
        MapSummary {
            map: self.state.map.clone(),
            version: self.state.version,
            obstacles: self.state.obstacles.len(),
            blocked_robots: 0,
            longest_blocked_s: 0.0,
        }
    }
}
