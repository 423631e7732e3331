//! Agent samples as they are put: checked, and stored in the map's fleet, or counted and
//! logged as refused (a put has no reply to carry an error).

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Vector2;
use polycbf_core::cbf::ParamError;
use polycbf_core::model::ModelError;
use polycbf_core::polygon::MAX_COORDINATE;
use polycbf_core::{ConvexPolygon, Pose};
use polycbf_proto::limits::MAX_SPEED;
use polycbf_proto::{AgentSample, ErrorBody, ErrorCode, Format, Keys};

use crate::fleet::{AgentEntry, Fleet};
use crate::refusal::Refusal;
use crate::store::{FleetParams, MapStore};

/// Takes the sample put on `key`: an agent on a 2D map the store holds (a 3D map's
/// agents are refused `bad_request` until its filter is served), with a convex shape
/// within the map's `max_body_radius` and finite numbers, `|velocity| <= max_speed <=`
/// the map's `max_agent_speed` (`max_speed` defaults to `|velocity|`) and a TTL within
/// the fleet's limits (default the map's `fleet_ttl_s`).
pub fn take(
    store: &MapStore,
    fleet: &Fleet,
    keys: &Keys,
    key: &str,
    format: Format,
    payload: &[u8],
) -> Result<(), ErrorBody> {
    let (map, agent) = keys.parse_agent(key).map_err(|e| e.refusal(""))?;
    let m = store
        .get(&map)
        .ok_or_else(|| ErrorBody::new(ErrorCode::UnknownMap, format!("no map {map:?}")))?;
    if m.is_3d() {
        return Err(ErrorBody::new(
            ErrorCode::BadRequest,
            format!("map {map:?} is 3D: agents in 3D are not served yet"),
        ));
    }
    let sample: AgentSample = format.decode(payload)?;
    let shape = ConvexPolygon::new(&sample.shape).map_err(|e| e.refusal("shape"))?;
    finite("pose", &sample.pose)?;
    finite("velocity", &sample.velocity)?;
    within_world("pose", sample.pose[0], sample.pose[1])?;
    let velocity = Vector2::new(sample.velocity[0], sample.velocity[1]);
    let speed = velocity.norm();
    let max_speed = sample.max_speed.unwrap_or(speed);
    let limits = &m.state.limits;
    let top = limits.max_agent_speed.min(MAX_SPEED);
    ParamError::check(
        "max_speed",
        max_speed,
        max_speed >= speed && max_speed <= top,
        format!(
            "must be at least |velocity| = {speed} and at most map {map:?}'s max_agent_speed \
             of {top}"
        ),
    )
    .map_err(|e| e.refusal(""))?;
    m.within_body_radius("agent", &shape)?;
    let ttl = match sample.ttl_s {
        Some(s) => FleetParams::check_ttl("ttl_s", s).map_err(|e| e.refusal(""))?,
        None => FleetParams::of(&m.state.defaults, "defaults")?.ttl,
    };
    fleet.map(&map).put_agent(
        &agent,
        AgentEntry {
            shape: Arc::new(shape),
            pose: Pose::new(sample.pose[0], sample.pose[1], sample.pose[2]),
            velocity,
            max_speed,
            at: Instant::now(),
            ttl: ttl.min(Duration::from_secs_f64(polycbf_proto::MAX_FLEET_TTL_S)),
        },
    );
    Ok(())
}

/// Refuses a NaN or infinite entry of `v`, naming it (`pose[2]`).
fn finite(what: &'static str, v: &[f64]) -> Result<(), ErrorBody> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(ModelError::NonFinite { what, index }.refusal("")),
        None => Ok(()),
    }
}

/// [`take`], counting and logging what it refuses.
pub fn take_or_count(
    store: &MapStore,
    fleet: &Fleet,
    keys: &Keys,
    key: &str,
    format: Format,
    payload: &[u8],
) {
    if let Err(e) = take(store, fleet, keys, key, format, payload) {
        fleet.bad_agent_samples.fetch_add(1, Ordering::Relaxed);
        tracing::warn!(
            key,
            code = e.code.as_str(),
            "agent sample refused: {}",
            e.message
        );
    }
}

/// Refuses a position further than [`MAX_COORDINATE`] from the origin on either axis, as
/// polygons are: past it, distances between shapes overflow or lose every digit.
pub(crate) fn within_world(what: &str, x: f64, y: f64) -> Result<(), ErrorBody> {
    if x.abs().max(y.abs()) <= MAX_COORDINATE {
        return Ok(());
    }
    Err(ErrorBody::new(
        ErrorCode::LimitExceeded,
        format!("{what}: position ({x:e}, {y:e}) is beyond the limit of {MAX_COORDINATE:e} m"),
    ))
}
