//! Maps: obstacles, shapes and parameter defaults as written and as read back, and the
//! protocol's defaults for the CBF and fleet parameters.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::Vertices;

/// An obstacle: one convex polygon (`[x, y]` vertices, either winding) on a 2D map, one
/// convex polyhedron (`[x, y, z]` vertices, any order, every one a corner) on a 3D map;
/// world frame. A non-convex obstacle is several entries with the same `id`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleSpec {
    /// Name, reported with each barrier.
    pub id: String,
    /// Vertices, `[x, y]` or `[x, y, z]` as the map's `dimension` says. `[x, y, z]` since
    /// version 9.
    pub vertices: Vertices,
}

/// The dimension of a map that does not say: the plane.
pub const DEFAULT_DIMENSION: u8 = 2;

/// The dimensions a map may have: 2 (the plane, polygons) and 3 (space, polyhedra).
pub const DIMENSIONS: [u8; 2] = [2, 3];

fn default_dimension() -> u8 {
    DEFAULT_DIMENSION
}

/// `gamma` when neither the request nor the map sets it.
pub const DEFAULT_GAMMA: f64 = 1.0;
/// `d_safe` when neither the request nor the map sets it, metres.
pub const DEFAULT_D_SAFE: f64 = 0.0;
/// `epsilon` when neither the request nor the map sets it.
pub const DEFAULT_EPSILON: f64 = 0.0;
/// `robot_d_safe`, the margin kept between two robots or a robot and an agent, when
/// neither the request nor the map sets it, metres.
pub const DEFAULT_ROBOT_D_SAFE: f64 = 0.05;
/// `fleet_ttl_s`, how long a robot's or an agent's latest entry is taken into account,
/// when neither the request nor the map sets it, seconds.
pub const DEFAULT_FLEET_TTL_S: f64 = 0.5;
/// The longest `fleet_ttl_s` (and agent `ttl_s`) accepted, seconds.
pub const MAX_FLEET_TTL_S: f64 = 60.0;

/// `max_body_radius` when the map does not set it, metres: a robot's or an agent's
/// outline reaches at most this far from its own frame's origin.
pub const DEFAULT_MAX_BODY_RADIUS: f64 = 5.0;
/// `max_robot_speed` when the map does not set it, m/s: the fastest a robot's input
/// bounds may let any point of it move.
pub const DEFAULT_MAX_ROBOT_SPEED: f64 = 10.0;
/// `max_agent_speed` when the map does not set it, m/s: the largest agent `max_speed`
/// (and `|velocity|`) accepted.
pub const DEFAULT_MAX_AGENT_SPEED: f64 = 15.0;
/// The largest `max_body_radius` a map may set, metres.
pub const MAX_BODY_RADIUS: f64 = 100.0;

/// What a map lets a robot or an agent on it be: how large and how fast. A request or
/// sample over them is refused, so that the fleet table's search radius (which grows with
/// the largest body and speed that are live) stays what the map's owner chose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapLimits {
    /// Largest distance from a body's frame origin to its outline, metres (default
    /// [`DEFAULT_MAX_BODY_RADIUS`], at most [`MAX_BODY_RADIUS`]).
    pub max_body_radius: f64,
    /// Fastest a robot's input bounds may move any point of it, m/s (default
    /// [`DEFAULT_MAX_ROBOT_SPEED`], at most [`crate::limits::MAX_SPEED`]).
    pub max_robot_speed: f64,
    /// Largest agent speed, m/s (default [`DEFAULT_MAX_AGENT_SPEED`], at most
    /// [`crate::limits::MAX_SPEED`]).
    pub max_agent_speed: f64,
}

impl Default for MapLimits {
    fn default() -> Self {
        Self {
            max_body_radius: DEFAULT_MAX_BODY_RADIUS,
            max_robot_speed: DEFAULT_MAX_ROBOT_SPEED,
            max_agent_speed: DEFAULT_MAX_AGENT_SPEED,
        }
    }
}

/// Barrier parameters; every field is optional and falls back to the map's defaults, then
/// to the protocol's ([`DEFAULT_GAMMA`] 1, [`DEFAULT_D_SAFE`] 0, [`DEFAULT_EPSILON`] 0, the
/// model's input bounds, first order except for `unicycle`: high order with alpha1 1,
/// alpha2 2).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParamsPatch {
    /// Class-K gain `γ > 0`.
    pub gamma: Option<f64>,
    /// Safety margin `d_safe >= 0`, metres.
    pub d_safe: Option<f64>,
    /// CBF right-hand side `ε >= 0`.
    pub epsilon: Option<f64>,
    /// Lower input bounds.
    pub u_min: Option<Vec<f64>>,
    /// Upper input bounds.
    pub u_max: Option<Vec<f64>>,
    /// The CBF's order (default: first order, high order for `unicycle`).
    pub order: Option<Order>,
    /// Margin between this robot and another robot or an agent, metres (default
    /// [`DEFAULT_ROBOT_D_SAFE`]).
    pub robot_d_safe: Option<f64>,
    /// Whether the robot is kept off the other robots and agents on the map (default true).
    pub peers: Option<bool>,
    /// How long another robot's or an agent's latest entry counts, seconds (default
    /// [`DEFAULT_FLEET_TTL_S`], at most [`MAX_FLEET_TTL_S`]).
    pub fleet_ttl_s: Option<f64>,
    /// How this robot and a peer split their pair's constraint (default
    /// [`Share::Half`]). Since version 6.
    pub share: Option<Share>,
    /// Its place in the order of way under [`Share::Priority`]: higher goes first, equal
    /// priorities by id, the lesser first (default 0, between [`MIN_PRIORITY`] and
    /// [`MAX_PRIORITY`]). Since version 6.
    pub priority: Option<i32>,
    /// Whether, held by a peer or an obstacle ahead, its nominal input is turned to the
    /// right before it is filtered again (default [`DEFAULT_KEEP_RIGHT`]). Since version 6.
    pub keep_right: Option<bool>,
    /// The shapes its barriers are computed on: the exact polygons, or every body's
    /// bounding circle (default [`Geometry::Polygons`]). Since version 7.
    pub geometry: Option<Geometry>,
}

/// `keep_right` when neither the request nor the map sets it.
pub const DEFAULT_KEEP_RIGHT: bool = true;
/// The lowest `priority` accepted.
pub const MIN_PRIORITY: i32 = -1_000_000;
/// The highest `priority` accepted.
pub const MAX_PRIORITY: i32 = 1_000_000;

/// How two peers split their pair's constraint: `"half"` each, or by `"priority"`: the
/// robot that goes first takes nine tenths of the rate at which the pair may close in,
/// the robot that gives way one tenth, so it is the one that slows or stands aside; or
/// `"joint"`: two robots of one batch are solved together, one QP over the inputs of all
/// the batch's robots linked by such pairs, each pair held to its whole condition rather
/// than two shares. A pair splits by priority, or is solved jointly, only when both of its
/// robots ask for it; otherwise half each (a single robot's request is always half).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Share {
    /// Half each, both robots alike.
    #[default]
    Half,
    /// The robot of higher priority (then lesser id) goes first.
    Priority,
    /// In a batch, one QP over the linked robots' inputs. Since version 7.
    Joint,
}

impl Share {
    /// Every rule.
    pub const ALL: [Share; 3] = [Share::Half, Share::Priority, Share::Joint];

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            Share::Half => "half",
            Share::Priority => "priority",
            Share::Joint => "joint",
        }
    }
}

/// The shapes barriers are computed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Geometry {
    /// The exact convex polygons (the paper's method).
    #[default]
    Polygons,
    /// Every robot, obstacle part, peer and agent as its bounding circle: the common
    /// disc CBF, for comparison; never less conservative than the polygons.
    Circles,
}

impl Geometry {
    /// Every geometry.
    pub const ALL: [Geometry; 2] = [Geometry::Polygons, Geometry::Circles];

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            Geometry::Polygons => "polygons",
            Geometry::Circles => "circles",
        }
    }
}

/// The order of the CBF constraint.
///
/// JSON: `"first"`, or `{"high": {"alpha1": 1.0, "alpha2": 2.0}}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Order {
    /// The paper's `L_f h + L_g h u + γ h >= ε`.
    First,
    /// `ψ1 = L_f h + α1 h`, imposed as `L_f ψ1 + L_g ψ1 u + α2 ψ1 >= ε`.
    High {
        /// `α1 > 0`.
        alpha1: f64,
        /// `α2 > 0`.
        alpha2: f64,
    },
}

impl ParamsPatch {
    /// `self` with the fields it leaves unset taken from `base`.
    pub fn or(&self, base: &ParamsPatch) -> ParamsPatch {
        ParamsPatch {
            gamma: self.gamma.or(base.gamma),
            d_safe: self.d_safe.or(base.d_safe),
            epsilon: self.epsilon.or(base.epsilon),
            u_min: self.u_min.clone().or_else(|| base.u_min.clone()),
            u_max: self.u_max.clone().or_else(|| base.u_max.clone()),
            order: self.order.or(base.order),
            robot_d_safe: self.robot_d_safe.or(base.robot_d_safe),
            peers: self.peers.or(base.peers),
            fleet_ttl_s: self.fleet_ttl_s.or(base.fleet_ttl_s),
            share: self.share.or(base.share),
            priority: self.priority.or(base.priority),
            keep_right: self.keep_right.or(base.keep_right),
            geometry: self.geometry.or(base.geometry),
        }
    }
}

/// A write to `maps/{map}`. Exactly one kind per message:
/// - replace all: `obstacles` (optionally with `defaults`, `shapes`, `limits` and
///   `dimension`);
/// - edit: `upsert` (obstacles replacing every part with the same id) and/or `remove` (ids);
/// - `delete: true` removes the map.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapUpdate {
    /// Replace every obstacle.
    pub obstacles: Option<Vec<ObstacleSpec>>,
    /// Replace the default parameters.
    pub defaults: Option<ParamsPatch>,
    /// Replace the named robot shapes (one convex polygon or polyhedron each, as the map's
    /// dimension says, body frame).
    pub shapes: Option<BTreeMap<String, Vertices>>,
    /// Replace the map's limits on bodies and speeds.
    pub limits: Option<MapLimits>,
    /// Insert or replace obstacles by id.
    pub upsert: Option<Vec<ObstacleSpec>>,
    /// Remove obstacles by id.
    pub remove: Option<Vec<String>>,
    /// Delete the map.
    pub delete: bool,
    /// Set the map's dimension, 2 or 3, in a replace-all write (unset: the map's own, 2
    /// for a new map). A write that changes it replaces all of the map's obstacles and
    /// shapes (those of a map that has none may be left out). Since version 9.
    pub dimension: Option<u8>,
}

impl MapUpdate {
    /// A replace-all update laying this one's obstacles out `tiles × tiles` times side by
    /// side in x and y, one metre apart, each copy's ids suffixed `@x.y` (the tiled
    /// warehouses the load generator and `batch_cost` drive in); a 3D obstacle's z is
    /// kept. Defaults, shapes and dimension are kept.
    pub fn tiled(mut self, tiles: usize) -> MapUpdate {
        let one = self.obstacles.take().unwrap_or_default();
        let xy = |o: &ObstacleSpec| -> Vec<[f64; 2]> {
            match &o.vertices {
                Vertices::Plane(v) => v.clone(),
                Vertices::Space(v) => v.iter().map(|&[x, y, _]| [x, y]).collect(),
            }
        };
        let (lo, hi) = one.iter().flat_map(xy).fold(
            ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
            |(lo, hi), v| {
                (
                    [lo[0].min(v[0]), lo[1].min(v[1])],
                    [hi[0].max(v[0]), hi[1].max(v[1])],
                )
            },
        );
        let (w, h) = ((hi[0] - lo[0]).max(0.0), (hi[1] - lo[1]).max(0.0));
        let mut obstacles = Vec::with_capacity(one.len() * tiles * tiles);
        for ty in 0..tiles {
            for tx in 0..tiles {
                let (dx, dy) = (tx as f64 * (w + 1.0), ty as f64 * (h + 1.0));
                obstacles.extend(one.iter().map(|o| {
                    ObstacleSpec {
                        id: format!("{}@{tx}.{ty}", o.id),
                        vertices: match &o.vertices {
                            Vertices::Plane(v) => v
                                .iter()
                                .map(|v| [v[0] + dx, v[1] + dy])
                                .collect::<Vec<_>>()
                                .into(),
                            Vertices::Space(v) => v
                                .iter()
                                .map(|v| [v[0] + dx, v[1] + dy, v[2]])
                                .collect::<Vec<_>>()
                                .into(),
                        },
                    }
                }));
            }
        }
        self.obstacles = Some(obstacles);
        self
    }
}

impl From<MapState> for MapUpdate {
    /// The replace-all update that recreates `state`.
    fn from(state: MapState) -> Self {
        MapUpdate {
            obstacles: Some(state.obstacles),
            defaults: Some(state.defaults),
            shapes: Some(state.shapes),
            limits: Some(state.limits),
            dimension: Some(state.dimension),
            ..MapUpdate::default()
        }
    }
}

/// A map as stored, returned by a get on `maps/{map}` without payload.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapState {
    /// Map name.
    pub map: String,
    /// Bumped by every acknowledged write, starting at 1.
    pub version: u64,
    /// Obstacles.
    pub obstacles: Vec<ObstacleSpec>,
    /// Default parameters.
    pub defaults: ParamsPatch,
    /// Named robot shapes, body frame.
    pub shapes: BTreeMap<String, Vertices>,
    /// How large and fast its robots and agents may be.
    #[serde(default)]
    pub limits: MapLimits,
    /// 2 (obstacles and shapes are polygons, `[x, y]`) or 3 (polyhedra, `[x, y, z]`);
    /// 2 in a JSON map that does not say (a map file written before version 9). Since
    /// version 9.
    #[serde(default = "default_dimension")]
    pub dimension: u8,
}

impl Default for MapState {
    /// An empty 2D map at version 0, named `""`.
    fn default() -> Self {
        Self {
            map: String::new(),
            version: 0,
            obstacles: Vec::new(),
            defaults: ParamsPatch::default(),
            shapes: BTreeMap::new(),
            limits: MapLimits::default(),
            dimension: DEFAULT_DIMENSION,
        }
    }
}

/// The reply to a map write: the write is on disk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapAck {
    /// Map name.
    pub map: String,
    /// Its version after the write (0 once deleted).
    pub version: u64,
    /// Obstacles it now holds.
    pub obstacles: usize,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Format;

    /// The right-of-way parameters of version 6: by name in JSON, after `fleet_ttl_s` in
    /// postcard (`share` as its variant index), and taken from the base where unset.
    #[test]
    fn the_right_of_way_parameters_travel_as_documented() {
        let patch: ParamsPatch =
            serde_json::from_str(r#"{"share": "priority", "priority": -3, "keep_right": false}"#)
                .unwrap();
        assert_eq!(
            (patch.share, patch.priority, patch.keep_right),
            (Some(Share::Priority), Some(-3), Some(false))
        );
        let mut want = vec![0; 9];
        want.extend([1, 1, 1, 5, 1, 0, 0]); // priority 1, zigzag −3, false, no geometry
        assert_eq!(postcard::to_stdvec(&patch).unwrap(), want);
        for format in [Format::Json, Format::Postcard] {
            assert_eq!(
                format.decode::<ParamsPatch>(&format.encode(&patch)),
                Ok(patch.clone())
            );
        }
        let e = Format::Json
            .decode::<ParamsPatch>(br#"{"share": "third"}"#)
            .unwrap_err();
        assert!(
            e.message.contains("half") && e.message.contains("priority"),
            "{e}"
        );
        let base = ParamsPatch {
            share: Some(Share::Half),
            priority: Some(7),
            keep_right: Some(true),
            ..ParamsPatch::default()
        };
        let merged = patch.or(&base);
        assert_eq!(
            (merged.share, merged.priority, merged.keep_right),
            (Some(Share::Priority), Some(-3), Some(false))
        );
        let inherited = ParamsPatch::default().or(&base);
        assert_eq!(inherited.priority, Some(7));
        for share in Share::ALL {
            let json = serde_json::to_string(&share).unwrap();
            assert_eq!(json, format!("{:?}", share.as_str()));
        }
    }

    /// Version 7's `joint` share (variant 2) and `geometry`, last in postcard.
    #[test]
    fn the_joint_share_and_the_geometry_travel_as_documented() {
        let patch: ParamsPatch =
            serde_json::from_str(r#"{"share": "joint", "geometry": "circles"}"#).unwrap();
        assert_eq!(
            (patch.share, patch.geometry),
            (Some(Share::Joint), Some(Geometry::Circles))
        );
        let mut want = vec![0; 9];
        want.extend([1, 2, 0, 0, 1, 1]); // joint, no priority or keep_right, circles
        assert_eq!(postcard::to_stdvec(&patch).unwrap(), want);
        let base = ParamsPatch {
            geometry: Some(Geometry::Polygons),
            ..ParamsPatch::default()
        };
        assert_eq!(ParamsPatch::default().or(&base).geometry, base.geometry);
        assert_eq!(patch.or(&base).geometry, Some(Geometry::Circles));
        let e = Format::Json
            .decode::<ParamsPatch>(br#"{"geometry": "spheres"}"#)
            .unwrap_err();
        assert!(
            e.message.contains("polygons") && e.message.contains("circles"),
            "{e}"
        );
        for geometry in Geometry::ALL {
            let json = serde_json::to_string(&geometry).unwrap();
            assert_eq!(json, format!("{:?}", geometry.as_str()));
        }
    }
}
