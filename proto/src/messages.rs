//! Every message of the protocol. JSON field names are the serde names below; postcard
//! carries the same fields in the same order.

use std::collections::BTreeMap;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::{ErrorBody, ErrorCode};
use crate::limits::*;

/// An obstacle: one convex polygon, world frame, either winding. A non-convex obstacle is
/// several entries with the same `id`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleSpec {
    /// Name, reported with each barrier.
    pub id: String,
    /// Vertices `[x, y]`.
    pub vertices: Vec<[f64; 2]>,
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
        }
    }
}

/// A write to `maps/{map}`. Exactly one kind per message:
/// - replace all: `obstacles` (optionally with `defaults` and `shapes`);
/// - edit: `upsert` (obstacles replacing every part with the same id) and/or `remove` (ids);
/// - `delete: true` removes the map.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapUpdate {
    /// Replace every obstacle.
    pub obstacles: Option<Vec<ObstacleSpec>>,
    /// Replace the default parameters.
    pub defaults: Option<ParamsPatch>,
    /// Replace the named robot shapes (one convex polygon each, body frame).
    pub shapes: Option<BTreeMap<String, Vec<[f64; 2]>>>,
    /// Insert or replace obstacles by id.
    pub upsert: Option<Vec<ObstacleSpec>>,
    /// Remove obstacles by id.
    pub remove: Option<Vec<String>>,
    /// Delete the map.
    pub delete: bool,
}

impl MapUpdate {
    /// A replace-all update laying this one's obstacles out `tiles × tiles` times side by
    /// side, one metre apart, each copy's ids suffixed `@x.y` (the tiled warehouses the
    /// load generator and `batch_cost` drive in). Defaults and shapes are kept.
    pub fn tiled(mut self, tiles: usize) -> MapUpdate {
        let one = self.obstacles.take().unwrap_or_default();
        let (lo, hi) = one.iter().flat_map(|o| &o.vertices).fold(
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
                obstacles.extend(one.iter().map(|o| ObstacleSpec {
                    id: format!("{}@{tx}.{ty}", o.id),
                    vertices: o.vertices.iter().map(|v| [v[0] + dx, v[1] + dy]).collect(),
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
            ..MapUpdate::default()
        }
    }
}

/// A map as stored, returned by a get on `maps/{map}` without payload.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MapState {
    /// Map name.
    pub map: String,
    /// Bumped by every acknowledged write, starting at 1.
    pub version: u64,
    /// Obstacles.
    pub obstacles: Vec<ObstacleSpec>,
    /// Default parameters.
    pub defaults: ParamsPatch,
    /// Named robot shapes.
    pub shapes: BTreeMap<String, Vec<[f64; 2]>>,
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

/// The robot's shape: vertices in its body frame, or the name of a shape in the map.
/// JSON: `[[x, y], ...]` or `"name"`.
#[derive(Debug, Clone, PartialEq)]
pub enum ShapeRef {
    /// Vertices `[x, y]`, body frame.
    Vertices(Vec<[f64; 2]>),
    /// A shape stored in the map.
    Named(String),
}

#[derive(Serialize, Deserialize)]
enum ShapeTagged {
    Vertices(Vec<[f64; 2]>),
    Named(String),
}

#[derive(Deserialize)]
#[serde(untagged, expecting = "a shape name, or a list of [x, y] vertices")]
enum ShapeUntagged {
    Vertices(Vec<[f64; 2]>),
    Named(String),
}

impl Serialize for ShapeRef {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match (self, s.is_human_readable()) {
            (ShapeRef::Vertices(v), true) => v.serialize(s),
            (ShapeRef::Named(n), true) => n.serialize(s),
            (ShapeRef::Vertices(v), false) => ShapeTagged::Vertices(v.clone()).serialize(s),
            (ShapeRef::Named(n), false) => ShapeTagged::Named(n.clone()).serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for ShapeRef {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        if d.is_human_readable() {
            Ok(match ShapeUntagged::deserialize(d)? {
                ShapeUntagged::Vertices(v) => ShapeRef::Vertices(v),
                ShapeUntagged::Named(n) => ShapeRef::Named(n),
            })
        } else {
            Ok(match ShapeTagged::deserialize(d)? {
                ShapeTagged::Vertices(v) => ShapeRef::Vertices(v),
                ShapeTagged::Named(n) => ShapeRef::Named(n),
            })
        }
    }
}

/// One robot's request on `filter/{map}/{robot}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterRequest {
    /// The robot's shape.
    pub shape: ShapeRef,
    /// `single_integrator`, `unicycle` or `kinematic_unicycle`.
    pub model: String,
    /// State, as the model defines it.
    pub state: Vec<f64>,
    /// Nominal input.
    pub u_nom: Vec<f64>,
    /// Parameters overriding the map's defaults.
    #[serde(default)]
    pub params: Option<ParamsPatch>,
}

/// What a barrier keeps the robot off: `"obstacle"` (a part of the map), `"peer"` (another
/// robot the service filters; the pair's constraint is shared half and half) or `"agent"`
/// (a moving body the service does not filter; the robot takes the whole constraint). The
/// same string in JSON and postcard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BarrierKind {
    /// A part of the map.
    Obstacle,
    /// Another robot the service filters.
    Peer,
    /// A moving body published to the service.
    Agent,
}

impl BarrierKind {
    /// Every kind.
    pub const ALL: [BarrierKind; 3] =
        [BarrierKind::Obstacle, BarrierKind::Peer, BarrierKind::Agent];

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            BarrierKind::Obstacle => "obstacle",
            BarrierKind::Peer => "peer",
            BarrierKind::Agent => "agent",
        }
    }
}

/// A unit enum that travels as its name in both encodings.
macro_rules! named_on_the_wire {
    ($ty:ty, $what:literal) => {
        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl Serialize for $ty {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.as_str())
            }
        }

        impl<'de> Deserialize<'de> for $ty {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let name = std::borrow::Cow::<'de, str>::deserialize(d)?;
                <$ty>::ALL
                    .into_iter()
                    .find(|o| o.as_str() == name)
                    .ok_or_else(|| {
                        let names: Vec<&str> = <$ty>::ALL.iter().map(|o| o.as_str()).collect();
                        serde::de::Error::custom(format!(
                            "{} {name:?} is not one of {}",
                            $what,
                            names.join(", ")
                        ))
                    })
            }
        }
    };
}

named_on_the_wire!(BarrierKind, "barrier kind");

/// One barrier in a reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BarrierReply {
    /// What the barrier keeps the robot off.
    pub kind: BarrierKind,
    /// Its id: the obstacle's, the peer robot's or the agent's.
    pub id: String,
    /// `h = sd − d_safe`.
    pub h: f64,
    /// Signed distance.
    pub sd: f64,
    /// `∂h/∂x`, one entry per state.
    pub grad: Vec<f64>,
    /// `L_f h`.
    pub lf_h: f64,
    /// `L_g h`, one entry per input.
    pub lg_h: Vec<f64>,
    /// Critical point `z*`.
    pub z: [f64; 2],
}

/// How a filter's QP ended: `"optimal"` (every constraint met), `"relaxed"` (the
/// constraints conflict; `u` minimises their violation) or `"infeasible"` (no answer; `u`
/// is the nominal input clamped to the bounds). The same string in JSON and postcard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FilterOutcome {
    /// Every CBF constraint and bound met.
    Optimal,
    /// The constraints conflict; `violation` says by how much `u` misses them.
    Relaxed,
    /// The solver gave no answer.
    Infeasible,
}

impl FilterOutcome {
    /// Every outcome.
    pub const ALL: [FilterOutcome; 3] = [
        FilterOutcome::Optimal,
        FilterOutcome::Relaxed,
        FilterOutcome::Infeasible,
    ];

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            FilterOutcome::Optimal => "optimal",
            FilterOutcome::Relaxed => "relaxed",
            FilterOutcome::Infeasible => "infeasible",
        }
    }
}

named_on_the_wire!(FilterOutcome, "status");

/// The filtered control.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FilterReply {
    /// Input to apply, within the bounds.
    pub u: Vec<f64>,
    /// How the filter's QP ended.
    pub status: FilterOutcome,
    /// Total CBF violation when `relaxed`, else 0.
    pub violation: f64,
    /// Version of the map used.
    pub map_version: u64,
    /// The barriers that were evaluated (far obstacles that cannot matter are skipped).
    pub barriers: Vec<BarrierReply>,
    /// Server compute time, microseconds.
    pub compute_us: f64,
}

/// One robot of a batch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchItem {
    /// Robot name.
    pub robot: String,
    /// Its request.
    pub request: FilterRequest,
}

/// Many robots against one map: `batch/{map}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchRequest {
    /// The robots, answered in this order.
    pub robots: Vec<BatchItem>,
    /// How long the sender will wait, ms. Robots the server has not reached this long
    /// after receiving the batch are answered `deadline_exceeded` instead of computed, so a
    /// batch its sender has given up on does not hold up the next one. Optional in JSON.
    #[serde(default)]
    pub deadline_ms: Option<f64>,
}

/// One robot's outcome in a batch: its reply or its error, never both, never neither.
///
/// On the wire, `{"robot", "ok": reply or null, "error": error or null}` (postcard: the
/// same three fields in order, `ok` and `error` as options); a message with both or
/// neither is refused on decode.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchResult {
    /// Robot name.
    pub robot: String,
    /// Its reply, or why it has none.
    pub outcome: Result<FilterReply, ErrorBody>,
}

impl BatchResult {
    /// The reply, when the robot succeeded.
    pub fn ok(&self) -> Option<&FilterReply> {
        self.outcome.as_ref().ok()
    }

    /// The error, when the robot failed.
    pub fn error(&self) -> Option<&ErrorBody> {
        self.outcome.as_ref().err()
    }
}

#[derive(Serialize)]
struct BatchResultOut<'a> {
    robot: &'a str,
    ok: Option<&'a FilterReply>,
    error: Option<&'a ErrorBody>,
}

#[derive(Deserialize)]
struct BatchResultIn {
    robot: String,
    ok: Option<FilterReply>,
    error: Option<ErrorBody>,
}

impl Serialize for BatchResult {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        BatchResultOut {
            robot: &self.robot,
            ok: self.ok(),
            error: self.error(),
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for BatchResult {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let r = BatchResultIn::deserialize(d)?;
        let outcome = match (r.ok, r.error) {
            (Some(ok), None) => Ok(ok),
            (None, Some(e)) => Err(e),
            (ok, _) => {
                return Err(serde::de::Error::custom(format!(
                    "batch result of {:?} has {} of ok and error, not exactly one",
                    r.robot,
                    if ok.is_some() { "both" } else { "neither" }
                )))
            }
        };
        Ok(BatchResult {
            robot: r.robot,
            outcome,
        })
    }
}

/// The reply to a batch: one result per robot, in request order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BatchReply {
    /// Version of the map used.
    pub map_version: u64,
    /// Results.
    pub results: Vec<BatchResult>,
}

/// A moving body's latest sample, put on `agents/{map}/{agent}` by whoever tracks it: a
/// person, a manual forklift, another vendor's robot. The service keeps its robots off it
/// for `ttl_s` (default the map's `fleet_ttl_s`), predicting it forward at `velocity`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentSample {
    /// Its outline, a convex polygon in its own frame.
    pub shape: Vec<[f64; 2]>,
    /// Where its frame is: `[x, y, θ]`, world.
    pub pose: [f64; 3],
    /// Its velocity `[vx, vy]`, world, m/s.
    pub velocity: [f64; 2],
    /// The most it can move, m/s: how far it may stray from the prediction while its
    /// sample ages (default: `|velocity|`).
    #[serde(default)]
    pub max_speed: Option<f64>,
    /// How long the sample counts, seconds (default the map's `fleet_ttl_s`).
    #[serde(default)]
    pub ttl_s: Option<f64>,
}

/// A robot in the fleet table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetRobot {
    /// Its name.
    pub id: String,
    /// Its model.
    pub model: String,
    /// Its state when it last asked.
    pub state: Vec<f64>,
    /// The control it was given.
    pub u: Vec<f64>,
    /// Seconds since.
    pub age_s: f64,
}

/// An agent in the fleet table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetAgent {
    /// Its name.
    pub id: String,
    /// Its pose when sampled.
    pub pose: [f64; 3],
    /// Its velocity when sampled.
    pub velocity: [f64; 2],
    /// Seconds since.
    pub age_s: f64,
}

/// The reply to `fleet/{map}`: every robot and agent the service currently takes into
/// account on the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetReply {
    /// Map name.
    pub map: String,
    /// Robots, by name.
    pub robots: Vec<FleetRobot>,
    /// Agents, by name.
    pub agents: Vec<FleetAgent>,
}

/// One map in the status.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapSummary {
    /// Name.
    pub map: String,
    /// Version.
    pub version: u64,
    /// Obstacle count.
    pub obstacles: usize,
}

/// Latency of served requests, microseconds, since start.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Requests measured.
    pub count: u64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

/// `status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusReply {
    /// Protocol version the server speaks.
    pub protocol: u16,
    /// Seconds since start.
    pub uptime_s: f64,
    /// Maps held.
    pub maps: Vec<MapSummary>,
    /// Requests answered (successes and errors).
    pub requests: u64,
    /// Requests answered with an error.
    pub errors: u64,
    /// Requests refused because the queue was full or their deadline passed.
    pub refused: u64,
    /// Agent samples that were put but refused (malformed, unknown map, bad numbers): a
    /// put has no reply, so they are counted here and logged.
    pub bad_agent_samples: u64,
    /// Latency from arrival to reply.
    pub latency_us: LatencySummary,
    /// Zenoh ids of other servers alive on the same prefix (since version 3). Any is an
    /// error: queries reach one server or the other, and their maps diverge.
    pub other_servers: Vec<String>,
    /// Files the map store set aside into its quarantine folder at start-up (since version
    /// 3): copies under another name, bad checksums, leftovers; the log says which.
    pub quarantined_files: u64,
}

/// `status` as protocol version 2 has it: [`StatusReply`] without `other_servers`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusReplyV2 {
    /// Protocol version the server speaks.
    pub protocol: u16,
    /// Seconds since start.
    pub uptime_s: f64,
    /// Maps held.
    pub maps: Vec<MapSummary>,
    /// Requests answered (successes and errors).
    pub requests: u64,
    /// Requests answered with an error.
    pub errors: u64,
    /// Requests refused because the queue was full or their deadline passed.
    pub refused: u64,
    /// Agent samples that were put but refused.
    pub bad_agent_samples: u64,
    /// Latency from arrival to reply.
    pub latency_us: LatencySummary,
}

impl From<StatusReply> for StatusReplyV2 {
    fn from(s: StatusReply) -> Self {
        Self {
            protocol: s.protocol,
            uptime_s: s.uptime_s,
            maps: s.maps,
            requests: s.requests,
            errors: s.errors,
            refused: s.refused,
            bad_agent_samples: s.bad_agent_samples,
            latency_us: s.latency_us,
        }
    }
}

fn limit(what: &str, got: usize, max: usize) -> Result<(), ErrorBody> {
    if got > max {
        Err(ErrorBody::new(
            ErrorCode::LimitExceeded,
            format!("{what}: {got} is over the limit of {max}"),
        ))
    } else {
        Ok(())
    }
}

fn name_limit(what: &str, name: &str) -> Result<(), ErrorBody> {
    if name.is_empty() || name.len() > MAX_NAME_LEN {
        Err(ErrorBody::new(
            ErrorCode::BadRequest,
            format!("{what}: a name must have 1 to {MAX_NAME_LEN} characters"),
        ))
    } else {
        Ok(())
    }
}

fn obstacles_limit(what: &str, obstacles: &[ObstacleSpec]) -> Result<(), ErrorBody> {
    limit(what, obstacles.len(), MAX_OBSTACLES)?;
    for (k, o) in obstacles.iter().enumerate() {
        name_limit(&format!("{what}[{k}].id"), &o.id)?;
        limit(
            &format!("{what}[{k}].vertices"),
            o.vertices.len(),
            MAX_VERTICES,
        )?;
    }
    Ok(())
}

/// Counts checked right after decoding, before any work.
pub trait Limits {
    /// `Err` naming the field over its limit.
    fn check_limits(&self) -> Result<(), ErrorBody>;
}

impl Limits for MapUpdate {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        if let Some(o) = &self.obstacles {
            obstacles_limit("obstacles", o)?;
        }
        if let Some(o) = &self.upsert {
            obstacles_limit("upsert", o)?;
        }
        if let Some(r) = &self.remove {
            limit("remove", r.len(), MAX_OBSTACLES)?;
        }
        if let Some(shapes) = &self.shapes {
            limit("shapes", shapes.len(), MAX_SHAPES)?;
            for (name, v) in shapes {
                name_limit("shapes", name)?;
                limit(&format!("shapes.{name}"), v.len(), MAX_VERTICES)?;
            }
        }
        if let Some(d) = &self.defaults {
            d.check_limits()?;
        }
        Ok(())
    }
}

impl Limits for AgentSample {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        limit("shape", self.shape.len(), MAX_VERTICES)
    }
}

impl Limits for ParamsPatch {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        for (what, v) in [("params.u_min", &self.u_min), ("params.u_max", &self.u_max)] {
            if let Some(v) = v {
                limit(what, v.len(), MAX_VECTOR)?;
            }
        }
        Ok(())
    }
}

impl Limits for FilterRequest {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        match &self.shape {
            ShapeRef::Vertices(v) => limit("shape", v.len(), MAX_VERTICES)?,
            ShapeRef::Named(n) => name_limit("shape", n)?,
        }
        limit("state", self.state.len(), MAX_VECTOR)?;
        limit("u_nom", self.u_nom.len(), MAX_VECTOR)?;
        if let Some(p) = &self.params {
            p.check_limits()?;
        }
        Ok(())
    }
}

impl Limits for BatchRequest {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        limit("robots", self.robots.len(), MAX_BATCH)?;
        if let Some(ms) = self.deadline_ms {
            if !(ms.is_finite() && ms > 0.0 && ms <= MAX_DEADLINE_MS) {
                return Err(ErrorBody::new(
                    ErrorCode::BadParams,
                    format!(
                        "deadline_ms: {ms} must be a positive number of milliseconds, at most \
                         {MAX_DEADLINE_MS}"
                    ),
                ));
            }
        }
        // Each robot's own limits are its own error (see `BatchItem`), not the batch's.
        Ok(())
    }
}

impl Limits for BatchItem {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        name_limit("robot", &self.robot)?;
        self.request.check_limits()
    }
}
