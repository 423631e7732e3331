//! Replicas: several servers on one prefix serve the same maps and see each other's
//! robots, on Zenoh's own routing and with no registry or consensus of their own.
//!
//! - **Queries.** Every replica declares the service's queryables `complete`, so a
//!   robot's query (`BestMatching`, Zenoh's default target) goes to one replica, the
//!   first complete queryable on its route, as long as the replicas are all south of one
//!   router (its clients): Zenoh 1.10 picks one best match per routing region, so a
//!   replica that is itself a router with robots attached gets their queries and so does
//!   one more past it. When the replica that answers dies, Zenoh drops its queryables
//!   and the next query goes to another. There is no load balancing: spread load by
//!   shards ([`crate::shard`]).
//! - **Maps.** After every acknowledged write, and before its acknowledgement is sent, the
//!   replica puts the map's record ([`MapRecord`]: its whole state, or its deletion) on
//!   `replica/maps/{map}`; every other replica takes it if it is ahead of its own
//!   ([`MapStore::install`]: by version, then a deletion over a state, then the larger
//!   CRC-32 of the state's encoding), checked as a write is and on disk before it is
//!   served. So a map never goes back in time, and two writes that raced on two replicas
//!   end the same on both. A replica that starts catches up from every live replica
//!   (`replica/sync/{zid}`) before it declares the service's queryables; a replica whose
//!   token reappears (it restarted, or its link came back) is caught up with in both
//!   directions. A write acknowledged on a replica that died before its record got out
//!   is on that replica's disk, and reaches the others when it comes back.
//! - **Fleet.** Every [`FLUSH_PERIOD`], while another replica is alive, a replica puts
//!   the fleet entries it made since its previous flush on `replica/fleet/{map}`; the
//!   others take them into their tables with their age ([`MapFleet::put_remote`]), so
//!   robots served by different replicas get barriers between them, with the margin of
//!   any aged entry. Agents' samples already reach every server.
//!
//! The `replica/**` keys are server to server: a deployment with access control lets
//! only servers put and answer them (`config/router-mtls-acl.json5`).
//!
//! Why not Zenoh's storage manager: its replication aligns key-value samples by
//! timestamp, last writer wins by the hybrid logical clock. A map write here is a
//! read-modify-write checked against the map it builds on and acknowledged once on disk;
//! replicas must order records by the map's own version, validate what they take, and
//! keep a write that raced with another one decidable on every replica, which the
//! versioned records do in a few hundred lines with no plugin to load.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use polycbf_core::model::Model;
use polycbf_core::ConvexPolygon;
use polycbf_proto::limits::{MAX_NAME_LEN, MAX_VECTOR, MAX_VERTICES};
use polycbf_proto::{
    check_name, ErrorBody, FleetEntries, FleetEntry, Format, Keys, Limits, MapRecord,
    ReplicationCounts,
};
use serde::{Deserialize, Serialize};
use zenoh::bytes::ZBytes;
use zenoh::pubsub::Subscriber;
use zenoh::query::{ConsolidationMode, QueryTarget, Queryable};
use zenoh::sample::Locality;
use zenoh::Wait;

use crate::fleet::{Fleet, MapFleet, RobotEntry};
use crate::shard::Serves;
use crate::store::MapStore;
use crate::ServerState;

/// How often a replica publishes the fleet entries it made.
pub const FLUSH_PERIOD: Duration = Duration::from_millis(5);

/// The most entries in one fleet message (about 160 bytes each).
pub const ENTRIES_PER_MESSAGE: usize = polycbf_proto::limits::MAX_FLEET_ENTRIES;

/// How long a replica waits for another's records when it catches up.
pub const SYNC_TIMEOUT: Duration = Duration::from_secs(2);

/// A replica's counters, and how it publishes and takes map records.
#[derive(Debug, Default)]
pub struct Replication {
    entries_sent: AtomicU64,
    entry_bytes_sent: AtomicU64,
    entries_taken: AtomicU64,
    maps_sent: AtomicU64,
    maps_taken: AtomicU64,
    maps_refused: AtomicU64,
}

impl Replication {
    /// The counters, for `status`.
    pub fn counts(&self) -> ReplicationCounts {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        ReplicationCounts {
            entries_sent: get(&self.entries_sent),
            entry_bytes_sent: get(&self.entry_bytes_sent),
            entries_taken: get(&self.entries_taken),
            maps_sent: get(&self.maps_sent),
            maps_taken: get(&self.maps_taken),
            maps_refused: get(&self.maps_refused),
        }
    }

    /// Puts map `map`'s record, after a write that was acknowledged (or is about to be).
    pub fn publish_map(&self, session: &zenoh::Session, keys: &Keys, store: &MapStore, map: &str) {
        let Some(record) = store.record(map) else {
            return;
        };
        let bytes = Format::Postcard.encode(&record);
        match session
            .put(keys.replica_map(map), bytes)
            .allowed_destination(Locality::Remote)
            .wait()
        {
            Ok(()) => {
                self.maps_sent.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => tracing::warn!(map, "publishing the map to the other replicas: {e}"),
        }
    }

    /// Takes another replica's record of a map this server serves; `true` if taken.
    fn take_map(&self, store: &MapStore, fleet: &Fleet, serves: &Serves, bytes: &[u8]) -> bool {
        let record: MapRecord = match Format::Postcard.decode(bytes) {
            Ok(r) => r,
            Err(e) => {
                self.maps_refused.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("a replica's map record does not decode: {}", e.message);
                return false;
            }
        };
        let map = record.map().to_string();
        if !serves.accepts(&map) {
            return false;
        }
        let version = record.version();
        let before = store.get(&map).map(|m| m.state.dimension);
        match store.install(record) {
            Ok(true) => {
                self.maps_taken.fetch_add(1, Ordering::Relaxed);
                // Gone, or of another dimension: its robots and agents are not of it.
                let after = store.get(&map).map(|m| m.state.dimension);
                if after.is_none() || after != before {
                    fleet.drop_map(&map);
                }
                tracing::info!(map, version, "took another replica's map");
                true
            }
            Ok(false) => false,
            Err(e) => {
                self.maps_refused.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(map, version, "refused another replica's map: {}", e.message);
                false
            }
        }
    }
}

/// One reply of `replica/sync/{zid}`: a record, then the end, so that a catch-up knows
/// it read them all.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum SyncReply {
    Record(MapRecord),
    End { records: u32 },
}

impl Limits for SyncReply {
    fn check_limits(&self) -> Result<(), ErrorBody> {
        match self {
            SyncReply::Record(r) => r.check_limits(),
            SyncReply::End { .. } => Ok(()),
        }
    }
}

/// What keeps a replica's subscriptions and its catch-up queryable declared.
pub struct Links {
    /// `replica/maps/{expr}` and `replica/fleet/{expr}`, per expression served.
    pub subscribers: Vec<Subscriber<()>>,
    /// `replica/sync/{zid}`.
    pub sync: Queryable<()>,
}

impl std::fmt::Debug for Links {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Links")
            .field("subscribers", &self.subscribers.len())
            .finish()
    }
}

/// Declares the subscriptions to the other replicas' records and entries, and this
/// replica's catch-up queryable.
pub(crate) async fn link(
    session: &zenoh::Session,
    shared: &Arc<ServerState>,
) -> anyhow::Result<Links> {
    let mut subscribers = Vec::new();
    let prefix = shared.keys.prefix().to_string();
    for expr in shared.serves.exprs() {
        let s = Arc::clone(shared);
        let maps = session
            .declare_subscriber(format!("{prefix}/replica/maps/{expr}"))
            .allowed_origin(Locality::Remote)
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                s.replication
                    .take_map(&s.store, &s.fleet, &s.serves, &bytes);
            })
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to the replicas' maps: {e}"))?;
        let s = Arc::clone(shared);
        let fleet = session
            .declare_subscriber(format!("{prefix}/replica/fleet/{expr}"))
            .allowed_origin(Locality::Remote)
            .callback(move |sample| {
                let Ok(map) = s.keys.parse_replica(sample.key_expr().as_str()) else {
                    return;
                };
                // A 3D map's robots are not filtered here yet: none are taken.
                if s.store.get(map).is_none_or(|m| m.is_3d()) {
                    return;
                }
                let bytes = sample.payload().to_bytes();
                take_entries(&s, map, &bytes);
            })
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to the replicas' fleet entries: {e}"))?;
        subscribers.extend([maps, fleet]);
    }
    let s = Arc::clone(shared);
    let sync = session
        .declare_queryable(sync_key(&shared.keys, &session.zid().to_string()))
        .callback(move |query| {
            let records = s.store.records(|name| s.serves.accepts(name));
            let key = query.key_expr().clone();
            let n = records.len() as u32;
            let replies =
                (records.into_iter().map(SyncReply::Record)).chain([SyncReply::End { records: n }]);
            for r in replies {
                if let Err(e) = query.reply(key.clone(), Format::Postcard.encode(&r)).wait() {
                    tracing::warn!("answering a replica's catch-up: {e}");
                    return;
                }
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("declaring the catch-up queryable: {e}"))?;
    Ok(Links { subscribers, sync })
}

fn sync_key(keys: &Keys, zid: &str) -> String {
    format!("{}/replica/sync/{zid}", keys.prefix())
}

/// Catches up with every other live replica: reads their records and takes those ahead
/// of this store's. Returns the ids of the replicas it read in full.
pub(crate) async fn catch_up_all(
    session: &zenoh::Session,
    shared: &ServerState,
) -> BTreeSet<String> {
    let mut others: BTreeSet<String> = match session
        .liveliness()
        .get(shared.keys.servers())
        .timeout(SYNC_TIMEOUT)
        .await
    {
        Ok(replies) => {
            let mut zids = BTreeSet::new();
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    if let Some(zid) = sample.key_expr().as_str().rsplit('/').next() {
                        zids.insert(zid.to_string());
                    }
                }
            }
            zids
        }
        Err(e) => {
            tracing::warn!("listing the other replicas: {e}");
            BTreeSet::new()
        }
    };
    // The tokens the presence watch has seen meanwhile, which a fresh session's
    // liveliness get may not have had routed yet.
    others.extend(shared.presence.others());
    others.remove(&session.zid().to_string());
    let mut read = BTreeSet::new();
    for zid in others {
        if catch_up(session, shared, &zid).await {
            read.insert(zid);
        }
    }
    read
}

/// Catches up with replica `zid`, retrying until its catch-up queryable answers to the
/// end or [`SYNC_TIMEOUT`] passes (a replica just seen may not be routed yet).
pub(crate) async fn catch_up(session: &zenoh::Session, shared: &ServerState, zid: &str) -> bool {
    let started = Instant::now();
    let key = sync_key(&shared.keys, zid);
    while started.elapsed() < SYNC_TIMEOUT {
        let Ok(replies) = session
            .get(&key)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(SYNC_TIMEOUT)
            .await
        else {
            return false;
        };
        let (mut taken, mut ended) = (0, false);
        while let Ok(reply) = replies.recv_async().await {
            let Ok(sample) = reply.result() else { continue };
            match Format::Postcard.decode::<SyncReply>(&sample.payload().to_bytes()) {
                Ok(SyncReply::Record(record)) => {
                    let bytes = Format::Postcard.encode(&record);
                    let r = &shared.replication;
                    taken += usize::from(r.take_map(
                        &shared.store,
                        &shared.fleet,
                        &shared.serves,
                        &bytes,
                    ));
                }
                Ok(SyncReply::End { records }) => {
                    ended = true;
                    tracing::info!(replica = zid, records, taken, "caught up with a replica");
                }
                Err(e) => tracing::warn!(
                    replica = zid,
                    "a catch-up reply does not decode: {}",
                    e.message
                ),
            }
        }
        if ended {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tracing::warn!(
        replica = zid,
        "the replica did not answer its catch-up in {SYNC_TIMEOUT:?}"
    );
    false
}

/// Takes another replica's fleet entries of map `map` into the table.
fn take_entries(shared: &ServerState, map: &str, bytes: &[u8]) {
    match take_message(&shared.fleet, map, bytes, Instant::now()) {
        Ok(taken) => {
            shared
                .replication
                .entries_taken
                .fetch_add(taken, Ordering::Relaxed);
        }
        Err(e) => tracing::warn!(
            map,
            "a replica's fleet entries do not decode: {}",
            e.message
        ),
    }
}

/// Takes a fleet message of map `map` (one [`fleet_messages`] made) into `fleet`'s table,
/// aged from `now`: how many entries it took. A message of another map takes none; an
/// entry no replica could have made is dropped.
pub fn take_message(
    fleet: &Fleet,
    map: &str,
    bytes: &[u8],
    now: Instant,
) -> Result<u64, ErrorBody> {
    let message: FleetEntries = Format::Postcard.decode(bytes)?;
    if message.map != map {
        return Ok(0);
    }
    let table = fleet.map(map);
    let mut taken = 0;
    for e in message.entries {
        let id = e.id.clone();
        match entry_of(e, now) {
            Some(entry) => taken += u64::from(table.put_remote(&id, entry)),
            None => tracing::debug!(map, robot = id, "a replica's fleet entry is not valid"),
        }
    }
    Ok(taken)
}

/// A fleet entry as the table holds it, if it is one a replica could have made.
fn entry_of(e: FleetEntry, now: Instant) -> Option<RobotEntry> {
    let model = Model::from_name(&e.model)?;
    let sane = check_name("robot", &e.id).is_ok()
        && e.id.len() <= MAX_NAME_LEN
        && e.shape.len() <= MAX_VERTICES
        && e.state.len() == model.state_dim()
        && e.u.len() == model.input_dim()
        && e.u.len() <= MAX_VECTOR
        && (e.state.iter().chain(&e.u)).all(|v| v.is_finite())
        && e.rate.is_finite()
        && e.rate >= 0.0;
    if !sane {
        return None;
    }
    let shape = ConvexPolygon::new(&e.shape).ok()?;
    let at = now.checked_sub(Duration::from_micros(u64::from(e.age_us)))?;
    Some(RobotEntry {
        shape: Arc::new(shape),
        model,
        state: e.state,
        u: e.u,
        rate: e.rate,
        at,
        ttl: Duration::from_millis(u64::from(e.ttl_ms)),
        priority: e.priority,
        held_since: e
            .held_us
            .and_then(|held| at.checked_sub(Duration::from_micros(u64::from(held)))),
        remote: true,
    })
}

/// An entry as it is published, `now`.
fn wire_entry(id: &str, e: &RobotEntry, now: Instant) -> FleetEntry {
    let micros = |d: Duration| u32::try_from(d.as_micros()).unwrap_or(u32::MAX);
    FleetEntry {
        id: id.to_string(),
        model: e.model.name().to_string(),
        shape: e.shape.vertices().iter().map(|p| [p.x, p.y]).collect(),
        state: e.state.clone(),
        u: e.u.clone(),
        rate: e.rate,
        age_us: micros(now.saturating_duration_since(e.at)),
        ttl_ms: u32::try_from(e.ttl.as_millis()).unwrap_or(u32::MAX),
        priority: e.priority,
        held_us: e
            .held_since
            .map(|since| micros(e.at.saturating_duration_since(since))),
    }
}

/// The fleet messages of map `map`'s entries `made` (as [`MapFleet::made_between`] gives
/// them), as published at `now`: at most [`ENTRIES_PER_MESSAGE`] entries each, with how
/// many each holds.
pub fn fleet_messages(
    map: &str,
    made: &[(Arc<str>, RobotEntry)],
    now: Instant,
) -> Vec<(usize, Vec<u8>)> {
    (made.chunks(ENTRIES_PER_MESSAGE))
        .map(|chunk| {
            let message = FleetEntries {
                map: map.to_string(),
                entries: chunk.iter().map(|(id, e)| wire_entry(id, e, now)).collect(),
            };
            (chunk.len(), Format::Postcard.encode(&message))
        })
        .collect()
}

/// Publishes one map's entries stored after number `after` and up to `upto`; returns
/// how many.
fn flush_map(
    session: &zenoh::Session,
    shared: &ServerState,
    (map, table): (&str, &MapFleet),
    stored: (u64, u64),
) -> usize {
    let now = Instant::now();
    let made = table.made_between(stored, now);
    let mut sent = 0;
    for (entries, bytes) in fleet_messages(map, &made, now) {
        sent += entries;
        let len = bytes.len() as u64;
        match session
            .put(shared.keys.replica_fleet(map), ZBytes::from(bytes))
            .allowed_destination(Locality::Remote)
            .wait()
        {
            Ok(()) => {
                let r = &shared.replication;
                r.entries_sent.fetch_add(entries as u64, Ordering::Relaxed);
                r.entry_bytes_sent.fetch_add(len, Ordering::Relaxed);
            }
            Err(e) => tracing::debug!(map, "publishing fleet entries: {e}"),
        }
    }
    sent
}

/// Publishes the entries this replica makes every [`FLUSH_PERIOD`] while `others` says
/// another replica is alive, on a thread of its own, until `shared` is gone.
pub(crate) fn flush_fleet(session: zenoh::Session, shared: std::sync::Weak<ServerState>) {
    let run = move || {
        // Per map, the number of the last entry published (or passed over while no other
        // replica was alive).
        let mut published: std::collections::HashMap<String, u64> = Default::default();
        while let Some(shared) = shared.upgrade() {
            let others = shared.presence.has_others();
            for (map, table) in shared.fleet.maps() {
                let upto = table.stored();
                let after = published.insert(map.clone(), upto).unwrap_or(0);
                if others && upto > after {
                    flush_map(&session, &shared, (&map, &table), (after, upto));
                }
            }
            drop(shared);
            std::thread::sleep(FLUSH_PERIOD);
        }
    };
    std::thread::Builder::new()
        .name("polycbf-replica".into())
        .spawn(run)
        .expect("spawning the replica's flush");
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An entry goes out and comes back as the same entry, aged by the time it was held.
    #[test]
    fn an_entry_travels_with_its_age() {
        let now = Instant::now();
        let at = now - Duration::from_millis(30);
        let entry = RobotEntry {
            shape: Arc::new(
                ConvexPolygon::new(&[[-0.2, -0.2], [0.2, -0.2], [0.2, 0.2], [-0.2, 0.2]]).unwrap(),
            ),
            model: Model::KinematicUnicycle,
            state: vec![1.0, 2.0, 0.5],
            u: vec![0.3, -0.1],
            rate: 0.6,
            at,
            ttl: Duration::from_millis(500),
            priority: Some(3),
            held_since: Some(at - Duration::from_millis(200)),
            remote: false,
        };
        let wire = wire_entry("r1", &entry, now);
        let message = FleetEntries {
            map: "m".into(),
            entries: vec![wire.clone()],
        };
        let back = Format::Postcard
            .decode::<FleetEntries>(&Format::Postcard.encode(&message))
            .unwrap()
            .entries
            .remove(0);
        assert_eq!(back, wire);
        let later = now + Duration::from_millis(2);
        let taken = entry_of(back, later).unwrap();
        let age = later.duration_since(taken.at).as_secs_f64();
        assert!((age - 0.030).abs() < 1e-6, "age {age}");
        let held = taken
            .at
            .duration_since(taken.held_since.unwrap())
            .as_secs_f64();
        assert!((held - 0.2).abs() < 1e-6, "held {held}");
        assert!(taken.remote);
        assert_eq!(
            (taken.state, taken.u, taken.priority),
            (entry.state, entry.u, Some(3))
        );
    }

    /// Entries no replica could have made are dropped, not stored.
    #[test]
    fn invalid_entries_are_dropped() {
        let now = Instant::now();
        let good = FleetEntry {
            id: "r1".into(),
            model: "single_integrator".into(),
            shape: vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
            state: vec![0.0, 0.0],
            u: vec![0.0, 0.0],
            rate: 1.0,
            age_us: 0,
            ttl_ms: 500,
            priority: None,
            held_us: None,
        };
        assert!(entry_of(good.clone(), now).is_some());
        let bad = [
            FleetEntry {
                model: "boat".into(),
                ..good.clone()
            },
            FleetEntry {
                state: vec![0.0; 3],
                ..good.clone()
            },
            FleetEntry {
                u: vec![f64::NAN, 0.0],
                ..good.clone()
            },
            FleetEntry {
                shape: vec![[0.0, 0.0], [1.0, 0.0]],
                ..good.clone()
            },
            FleetEntry {
                id: "a/b".into(),
                ..good.clone()
            },
            FleetEntry {
                rate: -1.0,
                ..good.clone()
            },
        ];
        for b in bad {
            assert!(entry_of(b.clone(), now).is_none(), "{b:?}");
        }
    }
}
