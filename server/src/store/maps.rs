//! The map store: every map in memory for the filter, every acknowledged write on disk.
//!
//! A write is built outside every lock and swapped in:
//! 1. A snapshot of what it builds on, taken under `writes` for a moment: the map held
//!    (its `Arc`), or for a map not held, its version ceiling.
//! 2. With no lock held, the write's whole cost: the update applied to the snapshot,
//!    validated and built ([`Map::build`], its grid included), and its file encoded,
//!    sealed, written and fsynced under a temporary name of its own ([`DataDir::stage`]).
//!    Readers, and writers of every map, go on meanwhile.
//! 3. Under `writes`: if the snapshot is still current (the same `Arc` held; for a map not
//!    held, the same ceiling), the version record is written when the version passes its
//!    ceiling, the staged file renamed into place and the directory fsynced, and the map
//!    published. The disk steps stay under `writes`: they put one map's files on disk in
//!    the order of its versions, and each record before the version it covers is
//!    acknowledged. If another write landed since the snapshot, nothing is written and the
//!    write is built again on the new one; after [`OPTIMISTIC_ATTEMPTS`] such rounds it is
//!    built with `writes` held. So a write is never refused for contention and never
//!    lands on a map it was not built on; a refusal, too, is only answered once its
//!    snapshot is known to be current.
//!
//! Readers ([`MapStore::get`]) take only `maps`, which a write holds for one insert (the
//! map it replaces is dropped after), never across a build or a disk step: a filter is
//! answered on the map held while any write is built or written.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};
use std::time::{Duration, Instant};

use polycbf_proto::{
    check_name, ErrorBody, ErrorCode, Limits, MapAck, MapRecord, MapState, MapSummary, MapUpdate,
    DEFAULT_DIMENSION,
};

use super::disk::{DataDir, Quarantined, Staged};
use super::map::{check_dimension, obstacle, Map};
use crate::refusal::Refusal;

/// Versions a version record covers ahead of the map: a write records a new ceiling only
/// when its version passes the old one, so one write in this many pays for a second
/// file. After a lost map file, versions go on from the ceiling: they skip, never repeat.
pub const VERSION_LEASE: u64 = 1024;

/// Rounds a write is built outside the lock, each undone by a write that landed
/// meanwhile, before it is built holding the lock.
pub const OPTIMISTIC_ATTEMPTS: usize = 3;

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
    /// The readers' lock: held by a write for one insert or removal.
    maps: RwLock<BTreeMap<String, Arc<Map>>>,
    /// Held by every write to check its snapshot and put it on disk: writes land one at a
    /// time. Each map's version ceiling.
    writes: Mutex<BTreeMap<String, u64>>,
    /// Maps deleted since the store was opened, with the version of their deletion
    /// (one past their last state's); locked under `writes`.
    deleted: Mutex<BTreeMap<String, u64>>,
    quarantined: Vec<Quarantined>,
}

/// What a write builds on.
struct Snapshot {
    /// The map held; its `Arc` keeps it alive, so no later map can share its address.
    held: Option<Arc<Map>>,
    /// The map's version ceiling (0 without a record).
    ceiling: u64,
}

impl Snapshot {
    /// Whether a write built on `self` is the one that would be built on `now`: the same
    /// map held, or none and the same ceiling (all that a new map's version comes from).
    fn is_current(&self, now: &Snapshot) -> bool {
        match (&self.held, &now.held) {
            (Some(then), Some(now)) => Arc::ptr_eq(then, now),
            (None, None) => self.ceiling == now.ceiling,
            _ => false,
        }
    }
}

/// The one kind of write an update is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// `obstacles`, `defaults`, `shapes`, `limits`, `dimension`: each given replaces the
    /// map's.
    Replace,
    /// `upsert` and/or `remove`.
    Edit,
    Delete,
}

impl Kind {
    fn of(update: &MapUpdate) -> Result<Kind, ErrorBody> {
        let replace = update.obstacles.is_some()
            || update.defaults.is_some()
            || update.shapes.is_some()
            || update.limits.is_some()
            || update.dimension.is_some();
        let edit = update.upsert.is_some() || update.remove.is_some();
        match (replace, edit, update.delete) {
            (true, false, false) => Ok(Kind::Replace),
            (false, true, false) => Ok(Kind::Edit),
            (false, false, true) => Ok(Kind::Delete),
            _ => Err(ErrorBody::new(
                ErrorCode::BadRequest,
                "an update is one of: {\"obstacles\": [...]} (with optional defaults, shapes, \
                 limits and dimension), {\"upsert\": [...]} and/or {\"remove\": [...]}, or \
                 {\"delete\": true}",
            )),
        }
    }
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

fn unknown_map(name: &str) -> ErrorBody {
    ErrorBody::new(ErrorCode::UnknownMap, format!("no map {name:?}"))
}

impl MapStore {
    /// Opens `dir` (created if missing) and loads every map in it. Files that do not
    /// load as the map their name says are set aside ([`MapStore::quarantined`]); they do
    /// not stop the server. Maps written before files were sealed are loaded and sealed.
    /// The quarantine is then pruned to its bounds ([`DataDir::prune_quarantine`]).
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
                tracing::info!(
                    map = %name,
                    "map has a version record but no file (deleted, or its file lost); if written again it starts at version {}",
                    ceiling + 1
                );
            }
        }
        disk.prune_quarantine()?;
        Ok(Self {
            disk,
            maps: RwLock::new(maps),
            writes: Mutex::new(ceilings),
            deleted: Mutex::new(BTreeMap::new()),
            quarantined,
        })
    }

    /// Files set aside when the store was opened (some of them may have been deleted
    /// since, to keep the quarantine within its bounds).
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
    /// Nothing changes if any part is invalid or the write fails. Built outside the lock
    /// other writes wait on, and never behind the readers' (see the module docs).
    pub fn apply(&self, name: &str, update: MapUpdate) -> Result<MapAck, ErrorBody> {
        check_name("map", name).map_err(|e| e.refusal(""))?;
        update.check_limits()?;
        let kind = Kind::of(&update)?;
        if kind == Kind::Delete {
            return self.delete(name);
        }
        for _ in 0..OPTIMISTIC_ATTEMPTS {
            let base = self.snapshot(name, &lock(&self.writes));
            let started = Instant::now();
            let built = self.build(name, &base, kind, &update);
            let build_time = started.elapsed();
            #[cfg(test)]
            hooks::pause(hooks::Stage::Built);
            let mut ceilings = lock(&self.writes);
            let locked = Instant::now();
            if base.is_current(&self.snapshot(name, &ceilings)) {
                let (map, staged) = built?;
                return self.commit(name, &mut ceilings, map, staged, (build_time, locked));
            }
            tracing::info!(
                map = name,
                "another write landed while this one was built: building it again"
            );
        }
        let mut ceilings = lock(&self.writes);
        let locked = Instant::now();
        let base = self.snapshot(name, &ceilings);
        let (map, staged) = self.build(name, &base, kind, &update)?;
        let timing = (locked.elapsed(), locked);
        self.commit(name, &mut ceilings, map, staged, timing)
    }

    /// What a write to `name` builds on now; `ceilings` is `writes`, held.
    fn snapshot(&self, name: &str, ceilings: &BTreeMap<String, u64>) -> Snapshot {
        Snapshot {
            held: self.get(name),
            ceiling: ceilings.get(name).copied().unwrap_or(0),
        }
    }

    /// The map a `kind` update makes of `base`, validated and built, its file staged.
    fn build(
        &self,
        name: &str,
        base: &Snapshot,
        kind: Kind,
        update: &MapUpdate,
    ) -> Result<(Map, Staged), ErrorBody> {
        let held = base.held.as_ref().map(|m| &m.state);
        let mut state = MapState {
            map: name.to_string(),
            // A map whose file was lost goes on above every version it acknowledged.
            version: held.map_or(base.ceiling, |s| s.version) + 1,
            ..MapState::default()
        };
        match (kind, held) {
            (Kind::Replace, held) => {
                // What the update leaves out stays as it was (obstacles included).
                fn given_or_held<T: Clone + Default>(given: &Option<T>, held: Option<&T>) -> T {
                    given.as_ref().or(held).cloned().unwrap_or_default()
                }
                state.obstacles = given_or_held(&update.obstacles, held.map(|h| &h.obstacles));
                state.defaults = given_or_held(&update.defaults, held.map(|h| &h.defaults));
                state.shapes = given_or_held(&update.shapes, held.map(|h| &h.shapes));
                state.limits = given_or_held(&update.limits, held.map(|h| &h.limits));
                state.dimension = dimension_of(name, update, held)?;
            }
            (Kind::Edit, Some(held)) => {
                let upsert = update.upsert.as_deref().unwrap_or_default();
                // Named as the writer wrote them, before they join the map.
                for (k, o) in upsert.iter().enumerate() {
                    let what = format!("upsert[{k}] ({})", o.id);
                    obstacle(&what, name, held.dimension, &o.vertices)?;
                }
                let replaced: BTreeSet<&str> = (update.remove.iter().flatten())
                    .chain(upsert.iter().map(|o| &o.id))
                    .map(String::as_str)
                    .collect();
                state.obstacles = held
                    .obstacles
                    .iter()
                    .filter(|o| !replaced.contains(o.id.as_str()))
                    .chain(upsert)
                    .cloned()
                    .collect();
                state.defaults = held.defaults.clone();
                state.shapes = held.shapes.clone();
                state.limits = held.limits;
                state.dimension = held.dimension;
            }
            (Kind::Edit, None) => {
                return Err(ErrorBody::new(
                    ErrorCode::UnknownMap,
                    format!("no map {name:?} to edit; create it with {{\"obstacles\": [...]}}"),
                ))
            }
            (Kind::Delete, _) => unreachable!("a delete is no build"),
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
        let map = Map::build(state)?;
        let staged = self
            .disk
            .stage(&map.state)
            .map_err(storage(format!("writing map {name:?}")))?;
        Ok((map, staged))
    }

    /// Puts `map` on disk and publishes it; `ceilings` is `writes`, held since `locked`,
    /// and the snapshot `map` was built on (in `build_time`) is current.
    fn commit(
        &self,
        name: &str,
        ceilings: &mut BTreeMap<String, u64>,
        map: Map,
        staged: Staged,
        (build_time, locked): (Duration, Instant),
    ) -> Result<MapAck, ErrorBody> {
        let version = map.state.version;
        if version > ceilings.get(name).copied().unwrap_or(0) {
            self.disk
                .write_record(name, lease(version))
                .map_err(storage(format!("writing map {name:?}'s version record")))?;
            ceilings.insert(name.to_string(), lease(version));
        }
        self.disk
            .commit(staged)
            .map_err(storage(format!("writing map {name:?}")))?;
        let ack = MapAck {
            map: name.to_string(),
            version,
            obstacles: map.state.obstacles.len(),
        };
        #[cfg(test)]
        hooks::pause(hooks::Stage::Locked);
        #[cfg(test)]
        if PANIC_BEFORE_PUBLISH.with(|p| p.replace(false)) {
            panic!("a panic while writing map {name:?}");
        }
        let replaced = write(&self.maps).insert(name.to_string(), Arc::new(map));
        drop(replaced);
        lock(&self.deleted).remove(name);
        tracing::info!(
            map = name,
            version = ack.version,
            obstacles = ack.obstacles,
            built_ms = build_time.as_secs_f64() * 1e3,
            locked_ms = locked.elapsed().as_secs_f64() * 1e3,
            "stored map"
        );
        Ok(ack)
    }

    /// Deletes map `name`'s file, under `writes`. Its version record stays, so that a map
    /// written again under the name goes on above every version it had: a replica that
    /// still holds an old state can tell it from the new one. The deletion is held as a
    /// record one version past the last state's ([`MapStore::record`]).
    fn delete(&self, name: &str) -> Result<MapAck, ErrorBody> {
        let _ceilings = lock(&self.writes);
        let Some(held) = self.get(name) else {
            return Err(unknown_map(name));
        };
        self.remove(name)?;
        lock(&self.deleted).insert(name.to_string(), held.state.version + 1);
        tracing::info!(map = name, "deleted map");
        Ok(MapAck {
            map: name.to_string(),
            version: 0,
            obstacles: 0,
        })
    }

    /// Removes map `name`'s file and the map; `writes` is held.
    fn remove(&self, name: &str) -> Result<(), ErrorBody> {
        let path = self.disk.map_path(name);
        self.disk
            .remove(name)
            .map_err(storage(format!("deleting {}", path.display())))?;
        let removed = write(&self.maps).remove(name);
        drop(removed);
        Ok(())
    }

    /// Map `name` as replicas exchange it: its state, or its deletion while this store
    /// remembers it (since it was opened).
    pub fn record(&self, name: &str) -> Option<MapRecord> {
        let _ceilings = lock(&self.writes);
        match self.get(name) {
            Some(map) => Some(MapRecord::Written(Box::new(map.state.clone()))),
            None => (lock(&self.deleted).get(name)).map(|&version| MapRecord::Deleted {
                map: name.to_string(),
                version,
            }),
        }
    }

    /// Every map's record ([`MapStore::record`]) whose name `serves` accepts.
    pub fn records(&self, serves: impl Fn(&str) -> bool) -> Vec<MapRecord> {
        let names: BTreeSet<String> = (read(&self.maps).keys())
            .chain(lock(&self.deleted).keys())
            .filter(|name| serves(name))
            .cloned()
            .collect();
        names.iter().filter_map(|name| self.record(name)).collect()
    }

    /// Takes another replica's record of a map if it is ahead of this store's: a higher
    /// version, or at an equal version a deletion over a state and, between two states,
    /// the one whose encoding has the larger CRC-32 ([`precedence`]). So two writes that
    /// raced on two replicas end the same on both, and no map goes back in time. A state
    /// is held to the checks of a write ([`Map::build`]) and put on disk before it is
    /// served. `Ok(false)`: this store is as far or further.
    pub fn install(&self, record: MapRecord) -> Result<bool, ErrorBody> {
        let name = record.map().to_string();
        check_name("map", &name).map_err(|e| e.refusal(""))?;
        let mut ceilings = lock(&self.writes);
        let mine = match self.get(&name) {
            Some(map) => Some(precedence(&MapRecord::Written(Box::new(map.state.clone())))),
            None => (lock(&self.deleted).get(&name)).map(|&version| (version, 1, 0)),
        };
        if mine.is_some_and(|mine| mine >= precedence(&record)) {
            return Ok(false);
        }
        match record {
            MapRecord::Written(state) => {
                if state.obstacles.len() > polycbf_proto::limits::MAX_OBSTACLES {
                    return Err(ErrorBody::new(
                        ErrorCode::LimitExceeded,
                        format!(
                            "map {name:?} holds {} obstacles, over the limit",
                            state.obstacles.len()
                        ),
                    ));
                }
                let map = Map::build(*state)?;
                let staged = (self.disk.stage(&map.state))
                    .map_err(storage(format!("writing map {name:?}")))?;
                self.commit(
                    &name,
                    &mut ceilings,
                    map,
                    staged,
                    (Duration::ZERO, Instant::now()),
                )?;
            }
            MapRecord::Deleted { version, .. } => {
                if self.get(&name).is_some() {
                    self.remove(&name)?;
                }
                if version > ceilings.get(&name).copied().unwrap_or(0) {
                    self.disk
                        .write_record(&name, lease(version))
                        .map_err(storage(format!("writing map {name:?}'s version record")))?;
                    ceilings.insert(name.clone(), lease(version));
                }
                lock(&self.deleted).insert(name.clone(), version);
                tracing::info!(map = name, version, "deleted map, as another replica did");
            }
        }
        Ok(true)
    }
}

/// The dimension a replace-all `update` of map `name` gives it: its own `dimension`, else
/// the map `held`'s, else 2. One that changes the held map's must replace its obstacles
/// and shapes (either may be left out where the map has none), else `bad_request`.
fn dimension_of(name: &str, update: &MapUpdate, held: Option<&MapState>) -> Result<u8, ErrorBody> {
    let Some(dimension) = update.dimension else {
        return Ok(held.map_or(DEFAULT_DIMENSION, |h| h.dimension));
    };
    check_dimension("dimension", dimension)?;
    let Some(held) = held.filter(|h| h.dimension != dimension) else {
        return Ok(dimension);
    };
    let kept_obstacles = update.obstacles.is_none() && !held.obstacles.is_empty();
    let kept_shapes = update.shapes.is_none() && !held.shapes.is_empty();
    if kept_obstacles || kept_shapes {
        let missing = match (kept_obstacles, kept_shapes) {
            (true, true) => "\"obstacles\" and \"shapes\"",
            (true, false) => "\"obstacles\"",
            _ => "\"shapes\"",
        };
        return Err(ErrorBody::new(
            ErrorCode::BadRequest,
            format!(
                "dimension: map {name:?} is {}D; a write that makes it {dimension}D replaces all \
                 of its obstacles and shapes, and this one leaves out {missing}: give them \
                 with {} vertices (an empty list or map is fine)",
                held.dimension,
                polycbf_proto::Vertices::vertex_form(dimension),
            ),
        ));
    }
    Ok(dimension)
}

/// The order in which replicas take map records: by version, then a deletion over a
/// state, then by the CRC-32 of the state's postcard encoding (deterministic: the
/// encoding of equal states is equal bytes).
pub fn precedence(record: &MapRecord) -> (u64, u8, u32) {
    match record {
        MapRecord::Written(state) => {
            let bytes = polycbf_proto::Format::Postcard.encode(state);
            (state.version, 0, crc32fast::hash(&bytes))
        }
        MapRecord::Deleted { version, .. } => (*version, 1, 0),
    }
}

/// Points where a test holds a write, to see what goes on meanwhile.
#[cfg(test)]
mod hooks {
    use std::cell::RefCell;
    use std::sync::mpsc::{Receiver, Sender};

    /// Where a write waits.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Stage {
        /// Built and staged, no lock held.
        Built,
        /// Holding `writes`, its file in place, not yet published.
        Locked,
    }

    /// The next write on this thread stops `at` its stage, says so on `arrived` and waits
    /// for `resume`.
    pub struct Pause {
        pub at: Stage,
        pub arrived: Sender<()>,
        pub resume: Receiver<()>,
    }

    thread_local! {
        pub static PAUSE: RefCell<Option<Pause>> = const { RefCell::new(None) };
    }

    /// Waits at `stage` if this thread's write is set to, once.
    pub fn pause(stage: Stage) {
        let here = PAUSE.with(|p| {
            let mut p = p.borrow_mut();
            p.take_if(|p| p.at == stage)
        });
        if let Some(p) = here {
            let _ = p.arrived.send(());
            let _ = p.resume.recv();
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::mpsc;
    use std::thread::JoinHandle;

    use super::*;
    use crate::fleet::Fleet;
    use polycbf_proto::limits::{MAX_MAP_COORDINATE, MAX_OBSTACLES};
    use polycbf_proto::{FilterRequest, Format, ObstacleSpec, ShapeRef};

    /// Long enough for any step of a debug build on a loaded machine; a step that takes
    /// it is blocked.
    const PATIENCE: Duration = Duration::from_secs(60);

    /// A replace-all update of one unit square `id` at `(x, 0)`.
    fn square(id: &str, x: f64) -> MapUpdate {
        MapUpdate {
            obstacles: Some(vec![ObstacleSpec {
                id: id.to_string(),
                vertices: vec![[x, 0.0], [x + 1.0, 0.0], [x + 1.0, 1.0], [x, 1.0]].into(),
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

    /// The largest map the limits accept in one write, for its grid: every part a square
    /// over the whole map bound.
    fn largest_squares() -> MapUpdate {
        let c = MAX_MAP_COORDINATE;
        MapUpdate {
            obstacles: Some(
                (0..MAX_OBSTACLES)
                    .map(|k| ObstacleSpec {
                        id: format!("sq{k}"),
                        vertices: vec![[-c, -c], [c, -c], [c, c], [-c, c]].into(),
                    })
                    .collect(),
            ),
            ..MapUpdate::default()
        }
    }

    /// Starts `update` to `hall` on a thread of its own, held at `stage` once it gets
    /// there; returns the write, and the sender that resumes it.
    fn held_write(
        store: &Arc<MapStore>,
        stage: hooks::Stage,
        update: MapUpdate,
    ) -> (JoinHandle<Result<MapAck, ErrorBody>>, mpsc::Sender<()>) {
        let (arrived, at) = mpsc::channel();
        let (resume, resumed) = mpsc::channel();
        let store = store.clone();
        let write = std::thread::spawn(move || {
            hooks::PAUSE.with(|p| {
                *p.borrow_mut() = Some(hooks::Pause {
                    at: stage,
                    arrived,
                    resume: resumed,
                })
            });
            store.apply("hall", update)
        });
        at.recv_timeout(PATIENCE)
            .expect("the write reaches its stage");
        (write, resume)
    }

    /// `f` on another thread, its answer within [`PATIENCE`] or the test fails.
    fn answered<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || tx.send(f()));
        rx.recv_timeout(PATIENCE).expect("answered, not blocked")
    }

    /// The floor: while the largest write holds `writes` (its file in place, the map not
    /// yet published), reads, filters and status summaries are answered, on the map held
    /// before; once it lands, they see the new one.
    #[test]
    fn reads_and_filters_are_answered_while_a_write_holds_the_lock() {
        let dir = tempfile::tempdir().unwrap();
        let store = Arc::new(MapStore::open(dir.path()).unwrap());
        store.apply("hall", square("a", 5.0)).unwrap();
        let (write, resume) = held_write(&store, hooks::Stage::Locked, largest_squares());
        assert!(store.writes.try_lock().is_err(), "the write holds the lock");

        let request = FilterRequest {
            shape: ShapeRef::Vertices(vec![[0.2, 0.0], [-0.1, 0.1], [-0.1, -0.1]].into()),
            model: "single_integrator".into(),
            state: vec![0.0, 0.5],
            u_nom: vec![1.0, 0.0],
            params: None,
            reply: None,
        };
        let bytes = Format::Json.encode(&request);
        let reader = store.clone();
        let (version, summaries, filtered) = answered(move || {
            let fleet = Fleet::default();
            let filtered =
                crate::service::handle_filter(&reader, &fleet, "hall", "r1", Format::Json, &bytes);
            (
                reader.get("hall").unwrap().state.version,
                reader.summaries(),
                filtered,
            )
        });
        assert_eq!(version, 1);
        assert_eq!(summaries[0].obstacles, 1);
        filtered.expect("the filter is answered on version 1");

        resume.send(()).unwrap();
        let ack = write.join().unwrap().unwrap();
        assert_eq!((ack.version, ack.obstacles), (2, MAX_OBSTACLES));
        assert_eq!(store.get("hall").unwrap().state.version, 2);
    }

    /// A write built while another landed is built again on the one that landed: both
    /// edits are kept, whichever was built first. Writes of the same map and of others
    /// land while one is being built.
    #[test]
    fn a_write_built_on_a_stale_snapshot_is_built_again() {
        let dir = tempfile::tempdir().unwrap();
        let store = Arc::new(MapStore::open(dir.path()).unwrap());
        store.apply("hall", square("a", 0.0)).unwrap();
        let upsert = |id: &str, x: f64| MapUpdate {
            upsert: square(id, x).obstacles,
            ..MapUpdate::default()
        };
        let (write, resume) = held_write(&store, hooks::Stage::Built, upsert("b", 5.0));
        let other = store.clone();
        let landed = answered(move || {
            (
                other.apply("hall", upsert("c", 9.0)),
                other.apply("yard", square("y", 0.0)),
            )
        });
        assert_eq!(landed.0.unwrap().version, 2);
        assert_eq!(landed.1.unwrap().version, 1);
        resume.send(()).unwrap();
        let ack = write.join().unwrap().unwrap();
        assert_eq!((ack.version, ack.obstacles), (3, 3));
        let held = store.get("hall").unwrap();
        let mut ids: Vec<&str> = held.state.obstacles.iter().map(|o| o.id.as_str()).collect();
        ids.sort();
        assert_eq!(ids, ["a", "b", "c"]);
        drop(store);
        let reopened = MapStore::open(dir.path()).unwrap();
        assert_eq!(reopened.get("hall").unwrap().state.version, 3);
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .filter(|n| n.ends_with(".tmp"))
            .collect();
        assert!(
            left.is_empty(),
            "the stale write's file is removed: {left:?}"
        );
    }
}
