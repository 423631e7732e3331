//! Agent samples as they are put: checked, and stored in the map's fleet, or counted and
//! logged as refused (a put has no reply to carry an error).

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Vector2;
use polycbf_core::polygon::MAX_COORDINATE;
use polycbf_core::{ConvexPolygon, Pose};
use polycbf_proto::limits::MAX_SPEED;
use polycbf_proto::{AgentSample, ErrorBody, ErrorCode, Format, Keys, Limits};

use crate::fleet::{AgentEntry, Fleet};
use crate::refusal::Refusal;
use crate::store::{FleetParams, MapStore};

fn bad(message: String) -> ErrorBody {
    ErrorBody::new(ErrorCode::BadRequest, message)
}

/// Takes the sample put on `key`: an agent on a map the store holds, with a convex shape
/// and finite numbers, `max_speed >= |velocity|` (default `|velocity|`) and a TTL within
/// the fleet's limits (default the map's `fleet_ttl_s`).
pub fn take(
    store: &MapStore,
    fleet: &Fleet,
    keys: &Keys,
    key: &str,
    format: Format,
    payload: &[u8],
) -> Result<(), ErrorBody> {
    let (map, agent) = keys
        .parse_agent(key)
        .map_err(|e| ErrorBody::new(ErrorCode::BadKey, e.to_string()))?;
    let m = store
        .get(&map)
        .ok_or_else(|| ErrorBody::new(ErrorCode::UnknownMap, format!("no map {map:?}")))?;
    let sample: AgentSample = format.decode(payload)?;
    sample.check_limits()?;
    let shape = ConvexPolygon::new(&sample.shape).map_err(|e| e.refusal("shape"))?;
    let numbers = sample.pose.iter().chain(&sample.velocity);
    if numbers.clone().any(|v| !v.is_finite()) {
        return Err(ErrorBody::new(
            ErrorCode::NonFinite,
            "pose and velocity must be finite",
        ));
    }
    within_world("pose", sample.pose[0], sample.pose[1])?;
    let velocity = Vector2::new(sample.velocity[0], sample.velocity[1]);
    let max_speed = sample.max_speed.unwrap_or(velocity.norm());
    if !(max_speed >= velocity.norm() && max_speed <= MAX_SPEED) {
        return Err(bad(format!(
            "max_speed = {max_speed} must be at least |velocity| = {} and at most {MAX_SPEED}",
            velocity.norm()
        )));
    }
    let mut ttl = FleetParams::of(&m.state.defaults, "defaults")?.ttl;
    if let Some(s) = sample.ttl_s {
        let patch = polycbf_proto::ParamsPatch {
            fleet_ttl_s: Some(s),
            ..Default::default()
        };
        ttl = FleetParams::of(&patch, "sample").map(|p| p.ttl)?;
    }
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
