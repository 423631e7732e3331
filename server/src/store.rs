//! Obstacle maps: validated, held in memory for the filter, and durable on disk.
//!
//! Every acknowledged write is on disk first: the new map is written to a temporary
//! file, fsynced, renamed over the old one, and the directory fsynced. Writes to all
//! maps are serialised; reads take a snapshot (`Arc<Map>`) and never wait for a write.

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, RwLock};

use crate::refusal::Refusal;
use polycbf_core::cbf::{CbfOrder, CbfParams};
use polycbf_core::grid::{Aabb, BoxGrid};
use polycbf_core::model::Model;
use polycbf_core::ConvexPolygon;
use polycbf_proto::{
    check_name, ErrorBody, ErrorCode, MapAck, MapState, MapSummary, MapUpdate, ObstacleSpec, Order,
    ParamsPatch, DEFAULT_D_SAFE, DEFAULT_EPSILON, DEFAULT_FLEET_TTL_S, DEFAULT_GAMMA,
    DEFAULT_ROBOT_D_SAFE, MAX_FLEET_TTL_S,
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

/// Cells of the obstacle grid, metres: about a robot's reach at a metre a second.
const GRID_CELL: f64 = 2.0;

/// What the fleet parameters of a request or map say, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FleetParams {
    /// Whether the robot is kept off the other robots and agents.
    pub peers: bool,
    /// The margin between a robot and another robot or an agent, metres.
    pub robot_d_safe: f64,
    /// How long an entry counts.
    pub ttl: std::time::Duration,
}

impl FleetParams {
    /// The fleet parameters `patch` sets, the rest from the protocol's defaults;
    /// `field` names the patch in errors (`params`, `defaults`).
    pub fn of(patch: &ParamsPatch, field: &str) -> Result<Self, ErrorBody> {
        let robot_d_safe = patch.robot_d_safe.unwrap_or(DEFAULT_ROBOT_D_SAFE);
        let ttl = patch.fleet_ttl_s.unwrap_or(DEFAULT_FLEET_TTL_S);
        let bad = |name: &str, v: f64, rule: &str| {
            let code = if v.is_finite() {
                ErrorCode::BadParams
            } else {
                ErrorCode::NonFinite
            };
            ErrorBody::new(
                code,
                format!("{field}.{name} = {v} is out of range: {rule}"),
            )
        };
        if !(robot_d_safe.is_finite() && robot_d_safe >= 0.0) {
            return Err(bad("robot_d_safe", robot_d_safe, "must be >= 0"));
        }
        if !(ttl.is_finite() && ttl > 0.0 && ttl <= MAX_FLEET_TTL_S) {
            return Err(bad(
                "fleet_ttl_s",
                ttl,
                &format!("must be > 0 and at most {MAX_FLEET_TTL_S}"),
            ));
        }
        Ok(Self {
            peers: patch.peers.unwrap_or(true),
            robot_d_safe,
            ttl: std::time::Duration::from_secs_f64(ttl),
        })
    }
}

fn polygon(what: &str, vertices: &[[f64; 2]]) -> Result<ConvexPolygon, ErrorBody> {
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
        let grid = BoxGrid::new(obstacles.iter().map(Aabb::of).collect(), GRID_CELL);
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

/// All maps, in memory and under `dir`.
#[derive(Debug)]
pub struct MapStore {
    dir: PathBuf,
    maps: RwLock<BTreeMap<String, Arc<Map>>>,
    writes: Mutex<()>,
}

impl MapStore {
    /// Opens `dir` (created if missing) and loads every `*.json` map in it. A file that
    /// does not load is reported and left alone; it does not stop the server.
    pub fn open(dir: &Path) -> anyhow::Result<Self> {
        fs::create_dir_all(dir)?;
        let mut maps = BTreeMap::new();
        for entry in fs::read_dir(dir)? {
            let path = entry?.path();
            if path.extension().is_none_or(|e| e != "json") {
                continue;
            }
            let loaded = fs::read(&path)
                .map_err(|e| e.to_string())
                .and_then(|b| serde_json::from_slice::<MapState>(&b).map_err(|e| e.to_string()))
                .and_then(|s| Map::build(s).map_err(|e| e.to_string()));
            match loaded {
                Ok(map) => {
                    tracing::info!(map = %map.state.map, version = map.state.version, "loaded map");
                    maps.insert(map.state.map.clone(), Arc::new(map));
                }
                Err(e) => tracing::warn!(file = %path.display(), "skipping unreadable map: {e}"),
            }
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            maps: RwLock::new(maps),
            writes: Mutex::new(()),
        })
    }

    /// A snapshot of one map.
    pub fn get(&self, name: &str) -> Option<Arc<Map>> {
        self.maps.read().expect("map lock").get(name).cloned()
    }

    /// Summaries of every map.
    pub fn summaries(&self) -> Vec<MapSummary> {
        self.maps
            .read()
            .expect("map lock")
            .values()
            .map(|m| m.summary())
            .collect()
    }

    /// True when no map is held.
    pub fn is_empty(&self) -> bool {
        self.maps.read().expect("map lock").is_empty()
    }

    /// Applies an update: validates it whole, writes it to disk, then publishes it.
    /// Nothing changes if any part is invalid or the write fails.
    pub fn apply(&self, name: &str, update: MapUpdate) -> Result<MapAck, ErrorBody> {
        check_name("map", name).map_err(|e| ErrorBody::new(ErrorCode::BadKey, e.to_string()))?;
        let replace =
            update.obstacles.is_some() || update.defaults.is_some() || update.shapes.is_some();
        let edit = update.upsert.is_some() || update.remove.is_some();
        if [replace, edit, update.delete]
            .iter()
            .filter(|&&k| k)
            .count()
            != 1
        {
            return Err(ErrorBody::new(
                ErrorCode::BadRequest,
                "an update is one of: {\"obstacles\": [...]} (with optional defaults and shapes), \
                 {\"upsert\": [...]} and/or {\"remove\": [...]}, or {\"delete\": true}",
            ));
        }
        let _write = self.writes.lock().expect("write lock");
        let current = self.get(name);
        if update.delete {
            if current.is_none() {
                return Err(ErrorBody::new(
                    ErrorCode::UnknownMap,
                    format!("no map {name:?}"),
                ));
            }
            let path = self.path(name);
            fs::remove_file(&path)
                .and_then(|()| sync_dir(&self.dir))
                .map_err(|e| {
                    ErrorBody::new(
                        ErrorCode::Storage,
                        format!("deleting {}: {e}", path.display()),
                    )
                })?;
            self.maps.write().expect("map lock").remove(name);
            tracing::info!(map = name, "deleted map");
            return Ok(MapAck {
                map: name.to_string(),
                version: 0,
                obstacles: 0,
            });
        }
        let mut state = current
            .as_ref()
            .map(|m| m.state.clone())
            .unwrap_or_else(|| MapState {
                map: name.to_string(),
                ..MapState::default()
            });
        if replace {
            if current.is_some() && update.obstacles.is_none() {
                // Defaults or shapes alone leave the obstacles as they are.
            } else {
                state.obstacles = update.obstacles.unwrap_or_default();
            }
            if let Some(d) = update.defaults {
                state.defaults = d;
            }
            if let Some(s) = update.shapes {
                state.shapes = s;
            }
        } else {
            if current.is_none() {
                return Err(ErrorBody::new(
                    ErrorCode::UnknownMap,
                    format!("no map {name:?} to edit; create it with {{\"obstacles\": [...]}}"),
                ));
            }
            let remove: Vec<String> = update.remove.unwrap_or_default();
            let upsert: Vec<ObstacleSpec> = update.upsert.unwrap_or_default();
            // Named as the writer wrote them, before they join the map.
            for (k, o) in upsert.iter().enumerate() {
                polygon(&format!("upsert[{k}] ({})", o.id), &o.vertices)?;
            }
            state
                .obstacles
                .retain(|o| !remove.contains(&o.id) && !upsert.iter().any(|u| u.id == o.id));
            state.obstacles.extend(upsert);
        }
        if state.obstacles.len() > polycbf_proto::limits::MAX_OBSTACLES {
            return Err(ErrorBody::new(
                ErrorCode::LimitExceeded,
                format!(
                    "obstacles: the map would hold {}, over the limit",
                    state.obstacles.len()
                ),
            ));
        }
        state.version += 1;
        let map = Map::build(state)?;
        self.persist(&map.state).map_err(|e| {
            ErrorBody::new(ErrorCode::Storage, format!("writing map {name:?}: {e}"))
        })?;
        let ack = MapAck {
            map: name.to_string(),
            version: map.state.version,
            obstacles: map.state.obstacles.len(),
        };
        self.maps
            .write()
            .expect("map lock")
            .insert(name.to_string(), Arc::new(map));
        tracing::info!(
            map = name,
            version = ack.version,
            obstacles = ack.obstacles,
            "stored map"
        );
        Ok(ack)
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.json"))
    }

    fn persist(&self, state: &MapState) -> std::io::Result<()> {
        let path = self.path(&state.map);
        let tmp = self.dir.join(format!(".{}.json.tmp", state.map));
        let mut f = File::create(&tmp)?;
        f.write_all(&serde_json::to_vec_pretty(state).expect("maps serialize"))?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, &path)?;
        sync_dir(&self.dir)
    }
}

fn sync_dir(dir: &Path) -> std::io::Result<()> {
    File::open(dir)?.sync_all()
}
