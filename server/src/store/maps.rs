//! The map store: every map in memory for the filter, every acknowledged write on disk.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};

use polycbf_proto::{
    check_name, ErrorBody, ErrorCode, Limits, MapAck, MapState, MapSummary, MapUpdate, ObstacleSpec,
};

use super::disk::{DataDir, Quarantined};
use super::map::{obstacle, Map};
use crate::refusal::Refusal;

/// Versions a version record covers ahead of the map: a write records a new ceiling only
/// when its version passes the old one, so one write in this many pays for a second
/// file. After a lost map file, versions go on from the ceiling: they skip, never repeat.
pub const VERSION_LEASE: u64 = 1024;

/// All maps, in memory and in a data directory.
///
/// A panic inside a write (a bug: the dispatcher answers it `internal`) leaves the store
/// as a failed write does. What the locks guard changes only by single inserts and
/// removals, each after the disk step it stands for is done: the ceilings never fall below
/// a record on disk that a later write relies on, and a map is published whole, after
/// its file. The locks are taken with their poison ignored, so every later write and read
/// goes on.
#[derive(Debug)]
pub struct MapStore {
    disk: DataDir,
    maps: RwLock<BTreeMap<String, Arc<Map>>>,
    /// Held by every write: writes are serialised. Each map's version ceiling.
    writes: Mutex<BTreeMap<String, u64>>,
    quarantined: Vec<Quarantined>,
}

/// `m`, locked, whether or not a panic poisoned it (see [`MapStore`]).
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// `m`, read-locked, poison ignored.
fn read<T>(m: &RwLock<T>) -> RwLockReadGuard<'_, T> {
    m.read().unwrap_or_else(PoisonError::into_inner)
}

/// `m`, write-locked, poison ignored.
fn write<T>(m: &RwLock<T>) -> RwLockWriteGuard<'_, T> {
    m.write().unwrap_or_else(PoisonError::into_inner)
}

#[cfg(test)]
thread_local! {
    /// Makes the next write on this thread panic once its files are on disk, before it is
    /// published: the latest point a panic can leave a write half done.
    static PANIC_BEFORE_PUBLISH: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// The ceiling recorded when `version` passes the old one.
fn lease(version: u64) -> u64 {
    version + VERSION_LEASE - 1
}

fn storage(what: String) -> impl FnOnce(std::io::Error) -> ErrorBody {
    move |e| ErrorBody::new(ErrorCode::Storage, format!("{what}: {e}"))
}

impl MapStore {
    /// Opens `dir` (created if missing) and loads every map in it. Files that do not
    /// load as the map their name says are set aside ([`MapStore::quarantined`]); they do
    /// not stop the server. Maps written before files were sealed are loaded and sealed.
    pub fn open(dir: &Path) -> anyhow::Result<Self> {
        let disk = DataDir::open(dir)?;
        let scan = disk.scan()?;
        let mut quarantined = scan.quarantined;
        let mut ceilings = scan.ceilings;
        let mut maps = BTreeMap::new();
        for found in scan.maps {
            // A file is held to the one check its writes were held to.
            let map = match Map::build(found.state) {
                Ok(map) => map,
                Err(e) => {
                    let why = format!("not a valid map: {e}");
                    quarantined.push(disk.quarantine(&found.file, &why)?);
                    continue;
                }
            };
            let (name, version) = (map.state.map.clone(), map.state.version);
            if found.unsealed {
                tracing::warn!(map = %name, "map file has no checksum: loaded, and rewritten with one");
                disk.write_map(&map.state)?;
            }
            if ceilings.get(&name).is_none_or(|&c| c < version) {
                disk.write_record(&name, lease(version))?;
                ceilings.insert(name.clone(), lease(version));
            }
            tracing::info!(map = %name, version, "loaded map");
            maps.insert(name, Arc::new(map));
        }
        for (name, ceiling) in &ceilings {
            if !maps.contains_key(name) {
                tracing::warn!(
                    map = %name,
                    "map has a version record but no file; if written again it starts at version {}",
                    ceiling + 1
                );
            }
        }
        Ok(Self {
            disk,
            maps: RwLock::new(maps),
            writes: Mutex::new(ceilings),
            quarantined,
        })
    }

    /// Files set aside when the store was opened.
    pub fn quarantined(&self) -> &[Quarantined] {
        &self.quarantined
    }

    /// A snapshot of one map.
    pub fn get(&self, name: &str) -> Option<Arc<Map>> {
        read(&self.maps).get(name).cloned()
    }

    /// Summaries of every map.
    pub fn summaries(&self) -> Vec<MapSummary> {
        read(&self.maps).values().map(|m| m.summary()).collect()
    }

    /// True when no map is held.
    pub fn is_empty(&self) -> bool {
        read(&self.maps).is_empty()
    }

    /// Applies an update: validates it whole, writes it to disk, then publishes it.
    /// Nothing changes if any part is invalid or the write fails.
    pub fn apply(&self, name: &str, update: MapUpdate) -> Result<MapAck, ErrorBody> {
        check_name("map", name).map_err(|e| e.refusal(""))?;
        update.check_limits()?;
        let replace = update.obstacles.is_some()
            || update.defaults.is_some()
            || update.shapes.is_some()
            || update.limits.is_some();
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
        let mut ceilings = lock(&self.writes);
        let current = self.get(name);
        if update.delete {
            if current.is_none() {
                return Err(ErrorBody::new(
                    ErrorCode::UnknownMap,
                    format!("no map {name:?}"),
                ));
            }
            let path = self.disk.map_path(name);
            self.disk
                .remove(name)
                .map_err(storage(format!("deleting {}", path.display())))?;
            ceilings.remove(name);
            write(&self.maps).remove(name);
            tracing::info!(map = name, "deleted map");
            return Ok(MapAck {
                map: name.to_string(),
                version: 0,
                obstacles: 0,
            });
        }
        let ceiling = ceilings.get(name).copied().unwrap_or(0);
        let mut state = current
            .as_ref()
            .map(|m| m.state.clone())
            .unwrap_or_else(|| MapState {
                map: name.to_string(),
                // A map whose file was lost goes on above every version it acknowledged.
                version: ceiling,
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
            if let Some(l) = update.limits {
                state.limits = l;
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
                obstacle(&format!("upsert[{k}] ({})", o.id), &o.vertices)?;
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
        let version = map.state.version;
        if version > ceiling {
            self.disk
                .write_record(name, lease(version))
                .map_err(storage(format!("writing map {name:?}'s version record")))?;
            ceilings.insert(name.to_string(), lease(version));
        }
        self.disk
            .write_map(&map.state)
            .map_err(storage(format!("writing map {name:?}")))?;
        let ack = MapAck {
            map: name.to_string(),
            version,
            obstacles: map.state.obstacles.len(),
        };
        #[cfg(test)]
        if PANIC_BEFORE_PUBLISH.with(|p| p.replace(false)) {
            panic!("a panic while writing map {name:?}");
        }
        write(&self.maps).insert(name.to_string(), Arc::new(map));
        tracing::info!(
            map = name,
            version = ack.version,
            obstacles = ack.obstacles,
            "stored map"
        );
        Ok(ack)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polycbf_proto::Format;

    /// A replace-all update of one unit square `id` at `(x, 0)`.
    fn square(id: &str, x: f64) -> MapUpdate {
        MapUpdate {
            obstacles: Some(vec![ObstacleSpec {
                id: id.to_string(),
                vertices: vec![[x, 0.0], [x + 1.0, 0.0], [x + 1.0, 1.0], [x, 1.0]],
            }]),
            ..MapUpdate::default()
        }
    }

    /// A write that panics with its file on disk is answered `internal` (as the dispatcher
    /// answers it), leaves the map it would have replaced in place, and the next write is
    /// stored, acknowledged and loaded again from disk.
    #[test]
    fn a_panicking_write_fails_alone() {
        let dir = tempfile::tempdir().unwrap();
        let store = MapStore::open(dir.path()).unwrap();
        let write = |update: MapUpdate| {
            let bytes = Format::Json.encode(&update);
            crate::dispatch::guarded(|| {
                crate::service::handle_map_write(&store, "hall", Format::Json, Some(&bytes))
            })
        };
        write(square("a", 0.0)).unwrap();
        PANIC_BEFORE_PUBLISH.with(|p| p.set(true));
        let e = write(square("b", 5.0)).unwrap_err();
        assert_eq!(e.code, ErrorCode::Internal, "{e}");
        assert!(
            store.writes.is_poisoned(),
            "the panic unwound through the lock"
        );
        let held = store.get("hall").unwrap();
        assert_eq!(
            (held.state.version, held.state.obstacles[0].id.as_str()),
            (1, "a")
        );
        // The unacknowledged version 2 is written again, as the next acknowledged one.
        let ack = store.apply("hall", square("c", 9.0)).unwrap();
        assert_eq!((ack.version, ack.obstacles), (2, 1));
        assert_eq!(store.get("hall").unwrap().state.obstacles[0].id, "c");
        drop(store);
        let reopened = MapStore::open(dir.path()).unwrap();
        let loaded = reopened.get("hall").unwrap();
        assert_eq!(
            (loaded.state.version, loaded.state.obstacles[0].id.as_str()),
            (2, "c")
        );
    }
}
