//! A map as the filter uses it: every polygon or polyhedron and parameter validated,
//! obstacles in a broad phase.
//!
//! One check, [`Map::build`], for every map the store holds, written or loaded. What it
//! refuses, and with which code:
//! - counts, vertex counts, vector lengths and names: the protocol's limits
//!   (`limit_exceeded`, `bad_request` for a name);
//! - a `dimension` other than 2 or 3, and an obstacle or shape of the other dimension
//!   than the map's (`[x, y]` vertices on a 3D map, `[x, y, z]` on a 2D one):
//!   `bad_request`, saying how to fix it;
//! - `limits` and `defaults` out of range: `bad_params` (`non_finite` for a NaN), so a
//!   map's defaults are never ones that every request relying on them would be refused
//!   for (crossed or huge bounds, a zero TTL);
//! - a vertex beyond [`MAX_MAP_COORDINATE`], a shape reaching beyond the map's
//!   `max_body_radius`: `limit_exceeded`; a polygon or polyhedron that is none (too few
//!   vertices, coinciding, flat, not convex): `bad_polygon`; a NaN or infinite
//!   coordinate: `non_finite`.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use crate::refusal::Refusal;
use polycbf_core::cbf::{CbfOrder, CbfParams, Geometry, ParamError};
use polycbf_core::grid::{Aabb, BoxGrid, CELL};
use polycbf_core::model::Model;
use polycbf_core::space::ConvexPolyhedron;
use polycbf_core::ConvexPolygon;
use polycbf_proto::limits::{MAX_MAP_COORDINATE, MAX_SPEED};
use polycbf_proto::{
    ErrorBody, ErrorCode, Limits, MapLimits, MapState, MapSummary, Order, ParamsPatch, Share,
    Vertices, DEFAULT_D_SAFE, DEFAULT_EPSILON, DEFAULT_FLEET_TTL_S, DEFAULT_GAMMA,
    DEFAULT_KEEP_RIGHT, DEFAULT_ROBOT_D_SAFE, DIMENSIONS, MAX_BODY_RADIUS, MAX_FLEET_TTL_S,
    MAX_PRIORITY, MIN_PRIORITY,
};

/// A map ready for the filter: a 2D map's polygons (`obstacles`, `grid`, `circle_grid`,
/// `shapes`), or a 3D map's polyhedra (`solids`, `solid_boxes`, `solid_shapes`); the
/// other dimension's fields are empty.
#[derive(Debug)]
pub struct Map {
    /// The map as stored and served.
    pub state: MapState,
    /// Obstacle polygons, in `state.obstacles` order (a 2D map).
    pub obstacles: Vec<ConvexPolygon>,
    /// The obstacles' boxes on a grid, for the broad phase.
    pub grid: BoxGrid,
    /// The boxes of the obstacles' bounding circles on a grid: the broad phase of a robot
    /// whose barriers are on circles, which reach past a long obstacle's box.
    pub circle_grid: BoxGrid,
    /// Named robot shapes (a 2D map), body frame.
    pub shapes: BTreeMap<String, Arc<ConvexPolygon>>,
    /// Obstacle polyhedra, in `state.obstacles` order (a 3D map), world frame.
    pub solids: Vec<ConvexPolyhedron>,
    /// The broad phase of a 3D map: each solid's axis-aligned box, in `solids` order.
    /// A list scanned whole ([`Map::solids_within`]): a grid, as the plane's, can come
    /// later, when maps in space grow to where the scan shows.
    pub solid_boxes: Vec<SolidBox>,
    /// Named robot shapes (a 3D map), body frame.
    pub solid_shapes: BTreeMap<String, Arc<ConvexPolyhedron>>,
}

/// An axis-aligned box in space, world frame: a 3D map's broad phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolidBox {
    /// Least x, y, z.
    pub min: [f64; 3],
    /// Greatest x, y, z.
    pub max: [f64; 3],
}

impl SolidBox {
    /// The box of `solid`'s corners.
    pub fn of(solid: &ConvexPolyhedron) -> Self {
        let mut b = SolidBox {
            min: [f64::INFINITY; 3],
            max: [f64::NEG_INFINITY; 3],
        };
        for v in solid.vertices() {
            for axis in 0..3 {
                b.min[axis] = b.min[axis].min(v[axis]);
                b.max[axis] = b.max[axis].max(v[axis]);
            }
        }
        b
    }

    /// The distance from `p` to the box, 0 inside it.
    pub fn distance(&self, p: &[f64; 3]) -> f64 {
        let gap = |axis: usize| {
            (self.min[axis] - p[axis])
                .max(p[axis] - self.max[axis])
                .max(0.0)
        };
        (gap(0).powi(2) + gap(1).powi(2) + gap(2).powi(2)).sqrt()
    }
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

/// A body of a map, as its dimension says.
#[derive(Debug)]
pub(super) enum Part {
    /// A 2D map's.
    Polygon(ConvexPolygon),
    /// A 3D map's.
    Solid(ConvexPolyhedron),
}

/// `dimension` if a map may have it, else `bad_request` naming `field`.
pub(super) fn check_dimension(field: &str, dimension: u8) -> Result<(), ErrorBody> {
    if DIMENSIONS.contains(&dimension) {
        return Ok(());
    }
    Err(ErrorBody::new(
        ErrorCode::BadRequest,
        format!(
            "{field}: {dimension} is not a map's dimension: 2 (the plane, [x, y] vertices) or 3 \
             (space, [x, y, z] vertices)"
        ),
    ))
}

/// Refuses `vertices`, `what` naming them, when they are not of map `map`'s `dimension`
/// (an empty list is left to the polygon or polyhedron check): `bad_request`, saying how
/// to fix it.
pub fn same_dimension(
    what: &str,
    map: &str,
    dimension: u8,
    vertices: &Vertices,
) -> Result<(), ErrorBody> {
    if vertices.is_empty() || vertices.dimension() == dimension {
        return Ok(());
    }
    let other = vertices.dimension();
    Err(ErrorBody::new(
        ErrorCode::BadRequest,
        format!(
            "{what}: map {map:?} is {dimension}D (dimension {dimension}) and takes {} vertices; \
             this has {}: give every vertex as {}, or make the map {other}D with a write of \
             \"dimension\": {other} and all of its obstacles and shapes",
            Vertices::vertex_form(dimension),
            Vertices::vertex_form(other),
            Vertices::vertex_form(dimension),
        ),
    ))
}

/// An obstacle part of map `map` of `dimension`, `what` naming it: of the map's
/// dimension (`bad_request`), every coordinate finite (`non_finite`) and within
/// [`MAX_MAP_COORDINATE`] (`limit_exceeded`), then a convex polygon or polyhedron
/// (`bad_polygon`).
pub(super) fn obstacle(
    what: &str,
    map: &str,
    dimension: u8,
    vertices: &Vertices,
) -> Result<Part, ErrorBody> {
    same_dimension(what, map, dimension, vertices)?;
    let beyond = |c: &f64| c.is_finite() && c.abs() > MAX_MAP_COORDINATE;
    let refuse = |k: usize, at: String| {
        ErrorBody::new(
            ErrorCode::LimitExceeded,
            format!("{what}: vertex {k} {at} is beyond the map bound of ±{MAX_MAP_COORDINATE} m"),
        )
    };
    if dimension == 3 {
        let v = vertices.space().unwrap_or_default();
        if let Some(k) = v.iter().position(|v| v.iter().any(beyond)) {
            let [x, y, z] = v[k];
            return Err(refuse(k, format!("({x}, {y}, {z})")));
        }
        let solid = ConvexPolyhedron::new(v).map_err(|e| e.refusal(what))?;
        return Ok(Part::Solid(solid));
    }
    let v = vertices.plane().unwrap_or_default();
    if let Some(k) = v.iter().position(|v| v.iter().any(beyond)) {
        let [x, y] = v[k];
        return Err(refuse(k, format!("({x}, {y})")));
    }
    polygon(what, v).map(Part::Polygon)
}

/// A robot shape `shapes.{name}` of map `map` of `dimension`: of the map's dimension
/// (`bad_request`), a convex polygon or polyhedron (`bad_polygon`, `non_finite`) reaching
/// no farther than `reach` from its origin (`limit_exceeded`).
fn shape(
    name: &str,
    map: &str,
    dimension: u8,
    reach: f64,
    vertices: &Vertices,
) -> Result<Part, ErrorBody> {
    let what = format!("shapes.{name}");
    same_dimension(&what, map, dimension, vertices)?;
    let (part, radius) = if dimension == 3 {
        let v = vertices.space().unwrap_or_default();
        let solid = ConvexPolyhedron::new(v).map_err(|e| e.refusal(&what))?;
        let r = solid.radius();
        (Part::Solid(solid), r)
    } else {
        let shape = polygon(&what, vertices.plane().unwrap_or_default())?;
        let r = shape.radius();
        (Part::Polygon(shape), r)
    };
    if radius > reach {
        return Err(ErrorBody::new(
            ErrorCode::LimitExceeded,
            format!(
                "{what}: reaches {radius} m from its origin, beyond the map's \
                 limits.max_body_radius of {reach} m"
            ),
        ));
    }
    Ok(part)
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
    /// Validates `state` whole and builds its broad phase: the map writes and the map
    /// files at start-up are held to this one check. In order: the protocol's counts and
    /// names ([`Limits`]), the map's `limits`, its `defaults`, its `dimension`, every
    /// obstacle part (of the map's dimension, within [`MAX_MAP_COORDINATE`]) and every
    /// shape (of the map's dimension, within `limits.max_body_radius` of its origin, else
    /// `limit_exceeded`). Each error names its field.
    pub fn build(state: MapState) -> Result<Self, ErrorBody> {
        state.check_limits()?;
        check_map_limits(&state.limits)?;
        check_defaults(&state.defaults)?;
        check_dimension("dimension", state.dimension)?;
        let (name, dimension) = (state.map.as_str(), state.dimension);
        let mut obstacles = Vec::new();
        let mut solids = Vec::new();
        for (k, o) in state.obstacles.iter().enumerate() {
            let what = format!("obstacles[{k}] ({})", o.id);
            match obstacle(&what, name, dimension, &o.vertices)? {
                Part::Polygon(p) => obstacles.push(p),
                Part::Solid(s) => solids.push(s),
            }
        }
        let reach = state.limits.max_body_radius;
        let mut shapes = BTreeMap::new();
        let mut solid_shapes = BTreeMap::new();
        for (shape_name, v) in &state.shapes {
            let _ = match shape(shape_name, name, dimension, reach, v)? {
                Part::Polygon(p) => shapes.insert(shape_name.clone(), Arc::new(p)).is_none(),
                Part::Solid(s) => solid_shapes
                    .insert(shape_name.clone(), Arc::new(s))
                    .is_none(),
            };
        }
        let grid = BoxGrid::new(obstacles.iter().map(Aabb::of).collect(), CELL);
        let circle_box = |o: &ConvexPolygon| {
            let (centre, radius) = o.bounding_circle();
            Aabb {
                min: centre.coords.add_scalar(-radius),
                max: centre.coords.add_scalar(radius),
            }
        };
        let circle_grid = BoxGrid::new(obstacles.iter().map(circle_box).collect(), CELL);
        let solid_boxes = solids.iter().map(SolidBox::of).collect();
        Ok(Self {
            state,
            obstacles,
            grid,
            circle_grid,
            shapes,
            solids,
            solid_boxes,
            solid_shapes,
        })
    }

    /// Whether it is a map in space (dimension 3).
    pub fn is_3d(&self) -> bool {
        self.state.dimension == 3
    }

    /// Appends to `out` the index of every solid whose box lies within `radius` of
    /// `centre`, ascending: a 3D map's broad phase.
    pub fn solids_within(&self, centre: &[f64; 3], radius: f64, out: &mut Vec<usize>) {
        let near =
            (self.solid_boxes.iter().enumerate()).filter(|(_, b)| b.distance(centre) <= radius);
        out.extend(near.map(|(k, _)| k));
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
