//! The protocol's limits, applied to each message before any work is done on it.

use std::collections::BTreeMap;

use super::{
    AgentSample, BatchItem, BatchRequest, FilterRequest, MapLimits, MapState, MapUpdate,
    ObstacleSpec, ParamsPatch, ShapeRef, MAX_BODY_RADIUS,
};
use crate::error::{ErrorBody, ErrorCode};
use crate::limits::*;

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

/// An obstacle's id or a shape's name: shown with every barrier, in `fleet/{map}` and in
/// logs, so held to the characters of a key's names ([`crate::check_name`]) and `@` (the
/// tiled copies' suffix): no wildcard, separator, space, control or bidi character.
fn label_check(what: &str, name: &str) -> Result<(), ErrorBody> {
    let ok = !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.' | b'@'));
    if ok {
        Ok(())
    } else {
        Err(ErrorBody::new(
            ErrorCode::BadRequest,
            format!(
                "{what}: name {name:?} must be 1 to {MAX_NAME_LEN} characters from \
                 [A-Za-z0-9_.@-]"
            ),
        ))
    }
}

fn obstacles_limit(what: &str, obstacles: &[ObstacleSpec]) -> Result<(), ErrorBody> {
    limit(what, obstacles.len(), MAX_OBSTACLES)?;
    for (k, o) in obstacles.iter().enumerate() {
        label_check(&format!("{what}[{k}].id"), &o.id)?;
        limit(
            &format!("{what}[{k}].vertices"),
            o.vertices.len(),
            MAX_VERTICES,
        )?;
    }
    Ok(())
}

fn map_limits(l: &MapLimits) -> Result<(), ErrorBody> {
    for (what, v, max) in [
        ("limits.max_body_radius", l.max_body_radius, MAX_BODY_RADIUS),
        ("limits.max_robot_speed", l.max_robot_speed, MAX_SPEED),
        ("limits.max_agent_speed", l.max_agent_speed, MAX_SPEED),
    ] {
        if !v.is_finite() {
            return Err(ErrorBody::new(
                ErrorCode::NonFinite,
                format!("{what}: {v} is not finite"),
            ));
        }
        if !(v > 0.0 && v <= max) {
            return Err(ErrorBody::new(
                ErrorCode::BadParams,
                format!("{what}: {v} must be > 0 and at most {max}"),
            ));
        }
    }
    Ok(())
}

fn shapes_limit(shapes: &BTreeMap<String, Vec<[f64; 2]>>) -> Result<(), ErrorBody> {
    limit("shapes", shapes.len(), MAX_SHAPES)?;
    for (name, v) in shapes {
        label_check("shapes", name)?;
        limit(&format!("shapes.{name}"), v.len(), MAX_VERTICES)?;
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
            for (k, id) in r.iter().enumerate() {
                label_check(&format!("remove[{k}]"), id)?;
            }
        }
        if let Some(shapes) = &self.shapes {
            shapes_limit(shapes)?;
        }
        if let Some(d) = &self.defaults {
            d.check_limits()?;
        }
        if let Some(l) = &self.limits {
            map_limits(l)?;
        }
        Ok(())
    }
}

/// A map as stored: the limits its writes were held to, for a map read from a file.
impl Limits for MapState {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        crate::check_name("map", &self.map)
            .map_err(|e| ErrorBody::new(ErrorCode::BadKey, e.to_string()))?;
        obstacles_limit("obstacles", &self.obstacles)?;
        shapes_limit(&self.shapes)?;
        map_limits(&self.limits)?;
        self.defaults.check_limits()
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
            ShapeRef::Named(n) => label_check("shape", n)?,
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
            if !ms.is_finite() {
                return Err(ErrorBody::new(
                    ErrorCode::NonFinite,
                    format!("deadline_ms: {ms} is not finite"),
                ));
            }
            if !(ms > 0.0 && ms <= MAX_DEADLINE_MS) {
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
        crate::check_name("robot", &self.robot)
            .map_err(|e| ErrorBody::new(ErrorCode::BadKey, e.to_string()))?;
        self.request.check_limits()
    }
}
