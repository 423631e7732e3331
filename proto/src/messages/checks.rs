//! The protocol's limits, applied to each message before any work is done on it.

use std::collections::BTreeMap;

use super::{
    AgentSample, BatchItem, BatchRequest, FilterRequest, FleetEntries, MapRecord, MapState,
    MapUpdate, ObstacleSpec, ParamsPatch, ReplyParts, ShapeRef, Vertices,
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

/// A vertex list's count, `what` naming it: at most [`MAX_VERTICES`] for a polygon,
/// [`MAX_SOLID_VERTICES`] for a polyhedron.
fn vertices_limit(what: &str, vertices: &Vertices) -> Result<(), ErrorBody> {
    let max = match vertices {
        Vertices::Plane(_) => MAX_VERTICES,
        Vertices::Space(_) => MAX_SOLID_VERTICES,
    };
    limit(what, vertices.len(), max)
}

fn obstacles_limit(what: &str, obstacles: &[ObstacleSpec]) -> Result<(), ErrorBody> {
    limit(what, obstacles.len(), MAX_OBSTACLES)?;
    for (k, o) in obstacles.iter().enumerate() {
        label_check(&format!("{what}[{k}].id"), &o.id)?;
        vertices_limit(&format!("{what}[{k}].vertices"), &o.vertices)?;
    }
    Ok(())
}

fn shapes_limit(shapes: &BTreeMap<String, Vertices>) -> Result<(), ErrorBody> {
    limit("shapes", shapes.len(), MAX_SHAPES)?;
    for (name, v) in shapes {
        label_check("shapes", name)?;
        vertices_limit(&format!("shapes.{name}"), v)?;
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
            vectors_limit("defaults", d)?;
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
        vectors_limit("defaults", &self.defaults)
    }
}

impl Limits for MapRecord {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        match self {
            MapRecord::Written(state) => state.check_limits(),
            MapRecord::Deleted { map, .. } => crate::check_name("map", map)
                .map_err(|e| ErrorBody::new(ErrorCode::BadKey, e.to_string())),
        }
    }
}

/// Each entry's fields within the limits of a filter request; what they hold is checked
/// by the replica that takes them.
impl Limits for FleetEntries {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        limit("entries", self.entries.len(), MAX_FLEET_ENTRIES)?;
        for (k, e) in self.entries.iter().enumerate() {
            label_check(&format!("entries[{k}].id"), &e.id)?;
            limit(&format!("entries[{k}].shape"), e.shape.len(), MAX_VERTICES)?;
            limit(&format!("entries[{k}].state"), e.state.len(), MAX_VECTOR)?;
            limit(&format!("entries[{k}].u"), e.u.len(), MAX_VECTOR)?;
        }
        Ok(())
    }
}

impl Limits for AgentSample {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        limit("shape", self.shape.len(), MAX_VERTICES)
    }
}

/// The lengths of `patch`'s bound vectors, `field` naming the patch (`params`, `defaults`).
fn vectors_limit(field: &str, patch: &ParamsPatch) -> Result<(), ErrorBody> {
    for (what, v) in [("u_min", &patch.u_min), ("u_max", &patch.u_max)] {
        if let Some(v) = v {
            limit(&format!("{field}.{what}"), v.len(), MAX_VECTOR)?;
        }
    }
    Ok(())
}

impl Limits for ParamsPatch {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        vectors_limit("params", self)
    }
}

impl Limits for FilterRequest {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        match &self.shape {
            ShapeRef::Vertices(v) => vertices_limit("shape", v)?,
            ShapeRef::Named(n) => label_check("shape", n)?,
        }
        limit("state", self.state.len(), MAX_VECTOR)?;
        limit("u_nom", self.u_nom.len(), MAX_VECTOR)?;
        if let Some(p) = &self.params {
            p.check_limits()?;
        }
        if let Some(names) = &self.reply {
            ReplyParts::parse(names)?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Format;

    /// Names that would read as something else in a key, a log line or a web page: a
    /// wildcard, a separator, a space, a line break, a right-to-left override, markup.
    const HOSTILE: [&str; 6] = ["*", "a/b", "a b", "a\nb", "a\u{202E}b", "<script>"];

    fn obstacle(id: &str) -> ObstacleSpec {
        ObstacleSpec {
            id: id.to_string(),
            vertices: vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]].into(),
        }
    }

    fn shapes(name: &str) -> BTreeMap<String, Vertices> {
        BTreeMap::from([(name.to_string(), obstacle("x").vertices)])
    }

    /// Every place a map write names an obstacle or a shape refuses every hostile name,
    /// `bad_request` naming the field, whether the update comes over the wire or not.
    #[test]
    fn map_writes_refuse_hostile_names_wherever_they_name_something() {
        type Place = (&'static str, fn(&str) -> MapUpdate);
        let places: [Place; 4] = [
            ("obstacles[0].id", |n| MapUpdate {
                obstacles: Some(vec![obstacle(n)]),
                ..MapUpdate::default()
            }),
            ("upsert[0].id", |n| MapUpdate {
                upsert: Some(vec![obstacle(n)]),
                ..MapUpdate::default()
            }),
            ("remove[0]", |n| MapUpdate {
                remove: Some(vec![n.to_string()]),
                ..MapUpdate::default()
            }),
            ("shapes", |n| MapUpdate {
                obstacles: Some(vec![obstacle("wall")]),
                shapes: Some(shapes(n)),
                ..MapUpdate::default()
            }),
        ];
        for (field, update) in places {
            assert_eq!(update("shelf-1@0.1").check_limits(), Ok(()), "{field}");
            for name in HOSTILE {
                for format in [Format::Json, Format::Postcard] {
                    let bytes = format.encode(&update(name));
                    let e = format.decode::<MapUpdate>(&bytes).unwrap_err();
                    assert_eq!(e.code, ErrorCode::BadRequest, "{field} {name:?}: {e}");
                    assert!(e.message.starts_with(field), "{field} {name:?}: {e}");
                }
            }
        }
    }

    /// A map file is held to the same names when it is loaded.
    #[test]
    fn a_stored_map_with_a_hostile_name_is_refused() {
        for name in HOSTILE {
            let state = |obstacle_id: &str, shape: &str| MapState {
                map: "hall".into(),
                version: 1,
                obstacles: vec![obstacle(obstacle_id)],
                shapes: shapes(shape),
                ..MapState::default()
            };
            assert_eq!(state("wall", "amr").check_limits(), Ok(()));
            let e = state(name, "amr").check_limits().unwrap_err();
            assert!(e.message.starts_with("obstacles[0].id"), "{name:?}: {e}");
            let e = state("wall", name).check_limits().unwrap_err();
            assert!(e.message.starts_with("shapes"), "{name:?}: {e}");
        }
    }

    /// A polyhedron over [`MAX_SOLID_VERTICES`] is refused wherever it stands (obstacle,
    /// upsert, shape, request shape), naming the field; a polygon of as many is not.
    #[test]
    fn a_polyhedron_over_its_vertex_limit_is_refused_naming_the_field() {
        let solid = |n: usize| Vertices::Space((0..n).map(|k| [k as f64, 0.0, 0.0]).collect());
        let plane = |n: usize| Vertices::Plane((0..n).map(|k| [k as f64, 0.0]).collect());
        let obstacle = |v: Vertices| ObstacleSpec {
            id: "wall".into(),
            vertices: v,
        };
        let n = MAX_SOLID_VERTICES + 1;
        let cases: [(&str, MapUpdate); 3] = [
            (
                "obstacles[0].vertices",
                MapUpdate {
                    obstacles: Some(vec![obstacle(solid(n))]),
                    ..MapUpdate::default()
                },
            ),
            (
                "upsert[0].vertices",
                MapUpdate {
                    upsert: Some(vec![obstacle(solid(n))]),
                    ..MapUpdate::default()
                },
            ),
            (
                "shapes.drone",
                MapUpdate {
                    shapes: Some([("drone".to_string(), solid(n))].into()),
                    ..MapUpdate::default()
                },
            ),
        ];
        for (field, update) in cases {
            let e = update.check_limits().unwrap_err();
            assert_eq!(e.code, ErrorCode::LimitExceeded, "{field}: {e}");
            assert!(e.message.starts_with(field), "{field}: {e}");
            assert!(e.message.contains("limit of 32"), "{field}: {e}");
        }
        let within = MapUpdate {
            obstacles: Some(vec![
                obstacle(solid(MAX_SOLID_VERTICES)),
                obstacle(plane(n)),
            ]),
            ..MapUpdate::default()
        };
        assert_eq!(within.check_limits(), Ok(()));
        let request = FilterRequest {
            shape: ShapeRef::Vertices(solid(n)),
            model: "single_integrator".into(),
            state: vec![0.0; 3],
            u_nom: vec![0.0; 3],
            params: None,
            reply: None,
        };
        let e = request.check_limits().unwrap_err();
        assert!(e.message.starts_with("shape:"), "{e}");
    }
}
