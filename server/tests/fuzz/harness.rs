//! The fuzz oracle: the server's request handlers driven without Zenoh, and the properties
//! every answer must have. The bounded run in CI (`tests/fuzz/main.rs`) and the cargo-fuzz
//! targets (`fuzz/fuzz_targets/`) both call it, so a crash found by one replays in the other.
//!
//! For every input, whatever the bytes:
//! - no handler panics;
//! - an error is `{"error": {"code", "message"}}` in the request's format, its code one of
//!   those docs/protocol.md lists, and never `internal` (the server's own failure);
//! - an ok filter reply has one finite `u` per input within the bounds in force (the
//!   request's, else the map's, else the model's), finite barrier values, `h = sd − d_safe`
//!   for obstacles, and a violation that is finite, non-negative and zero unless `relaxed`;
//! - with status `optimal`, `u` meets every constraint row that can be rebuilt from the
//!   reply (see [`rows`]) within [`ROW_TOLERANCE`].

use std::collections::BTreeSet;
use std::sync::OnceLock;
use std::time::Instant;

use polycbf_core::cbf::CbfOrder;
use polycbf_core::model::Model;
use polycbf_core::ConvexPolygon;
use polycbf_proto::{
    AgentSample, BarrierKind, BarrierReply, BatchReply, BatchRequest, ErrorBody, ErrorCode,
    ErrorReply, FilterOutcome, FilterReply, FilterRequest, FleetReply, Format, Keys, MapAck,
    MapState, MapUpdate, ParamsPatch,
};
use polycbf_server::fleet::Fleet;
use polycbf_server::service::{
    handle_batch, handle_filter, handle_fleet, handle_map_read, handle_map_write,
};
use polycbf_server::store::{resolve_params, MapStore};
use polycbf_server::DEMO_MAP_NAME;

/// How far an `optimal` input may miss a row `lhs · u >= rhs`, relative to the row's
/// magnitude `1 + |rhs| + Σ |lhs_k u_k|`: the dual active-set solver is exact up to rounding,
/// and a row's terms are summed in floating point on both sides, so the error scales with
/// the largest term, not with the residual; 1e-6 leaves room for ill-conditioned pairs of
/// rows (and a last-digit change through JSON) without letting a real violation by.
pub const ROW_TOLERANCE: f64 = 1e-6;

/// The error codes docs/protocol.md documents, read from its errors section.
fn documented_codes() -> &'static BTreeSet<String> {
    static CODES: OnceLock<BTreeSet<String>> = OnceLock::new();
    CODES.get_or_init(|| {
        let protocol = include_str!("../../../docs/protocol.md");
        let start = protocol
            .find("Errors come back as Zenoh error replies")
            .expect("docs/protocol.md has the errors section");
        let paragraph = &protocol[start..];
        let paragraph = &paragraph[..paragraph.find("Limits (").expect("it ends at Limits")];
        let codes: BTreeSet<String> = paragraph
            .split('`')
            .skip(1)
            .step_by(2)
            .filter(|s| s.bytes().all(|b| b.is_ascii_lowercase() || b == b'_'))
            .map(str::to_string)
            .collect();
        assert!(codes.len() >= 15, "documented error codes: {codes:?}");
        codes
    })
}

/// A store with the demo map, a fleet, a batch pool: the server without Zenoh.
#[derive(Debug)]
pub struct Harness {
    _dir: tempfile::TempDir,
    /// The maps.
    pub store: MapStore,
    /// The robots and agents that requests leave behind.
    pub fleet: Fleet,
    pool: rayon::ThreadPool,
    keys: Keys,
}

impl Default for Harness {
    fn default() -> Self {
        Self::new()
    }
}

impl Harness {
    /// The demo map as `warehouse`, in a fresh directory (on tmpfs where there is one:
    /// every map write is fsynced).
    pub fn new() -> Self {
        let dir = tempfile::tempdir_in("/dev/shm")
            .or_else(|_| tempfile::tempdir())
            .expect("a temporary directory");
        let store = MapStore::open(dir.path()).expect("an empty store opens");
        polycbf_server::seed_demo(&store).expect("the demo map");
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .expect("the batch pool");
        Self {
            _dir: dir,
            store,
            fleet: Fleet::default(),
            pool,
            keys: Keys::default(),
        }
    }

    /// `filter/{map}/{robot}`, checked. The reply, when it is one.
    pub fn filter(
        &self,
        map: &str,
        robot: &str,
        format: Format,
        payload: &[u8],
    ) -> Option<FilterReply> {
        let result = handle_filter(&self.store, &self.fleet, map, robot, format, payload);
        let bytes = self.ok_or_check(format, result)?;
        let reply: FilterReply = format.decode_reply(&bytes).expect("a filter reply decodes");
        let request: FilterRequest = format.decode(payload).expect("an answered request decodes");
        self.check_filter(map, &request, &reply, format);
        Some(reply)
    }

    /// `batch/{map}`, checked: every robot's result as a filter's.
    pub fn batch(&self, map: &str, format: Format, payload: &[u8]) -> Option<BatchReply> {
        let result = handle_batch(
            &self.store,
            &self.fleet,
            &self.pool,
            map,
            format,
            payload,
            Instant::now(),
        );
        let bytes = self.ok_or_check(format, result)?;
        let reply: BatchReply = format.decode_reply(&bytes).expect("a batch reply decodes");
        let request: BatchRequest = format.decode(payload).expect("an answered batch decodes");
        assert_eq!(
            reply.results.len(),
            request.robots.len(),
            "one result per robot"
        );
        for (item, result) in request.robots.iter().zip(&reply.results) {
            assert_eq!(item.robot, result.robot, "results in request order");
            match &result.outcome {
                Ok(r) => self.check_filter(map, &item.request, r, format),
                Err(e) => check_error(format, e),
            }
        }
        Some(reply)
    }

    /// `admin/maps/{map}`, checked; an acknowledged write reads back as acknowledged.
    pub fn map_write(&self, map: &str, format: Format, payload: Option<&[u8]>) -> Option<MapAck> {
        let result = handle_map_write(&self.store, map, format, payload);
        if self.store.get(map).is_none() {
            self.fleet.drop_map(map);
        }
        let bytes = self.ok_or_check(format, result)?;
        let ack: MapAck = format.decode_reply(&bytes).expect("a map ack decodes");
        assert_eq!(ack.map, map);
        if ack.version > 0 {
            let state = self
                .map_read(map, format, None)
                .expect("a stored map reads");
            assert_eq!(
                (state.version, state.obstacles.len()),
                (ack.version, ack.obstacles)
            );
        } else {
            assert!(self.store.get(map).is_none(), "a deleted map is gone");
        }
        Some(ack)
    }

    /// `maps/{map}`, checked.
    pub fn map_read(&self, map: &str, format: Format, payload: Option<&[u8]>) -> Option<MapState> {
        let result = handle_map_read(&self.store, &self.keys, map, format, payload);
        let bytes = self.ok_or_check(format, result)?;
        let state: MapState = format.decode_reply(&bytes).expect("a map state decodes");
        assert_eq!(state.map, map);
        Some(state)
    }

    /// An agent sample put on `agents/{map}/{agent}`, through the server's intake
    /// (refusals are counted, never answered); then `fleet/{map}`, checked. True when the
    /// sample was taken.
    pub fn agent(&self, map: &str, agent: &str, format: Format, payload: &[u8]) -> bool {
        let key = self.keys.agent(map, agent);
        let refused = || {
            self.fleet
                .bad_agent_samples
                .load(std::sync::atomic::Ordering::Relaxed)
        };
        let before = refused();
        polycbf_server::agents::take_or_count(
            &self.store,
            &self.fleet,
            &self.keys,
            &key,
            format,
            payload,
        );
        let taken = refused() == before;
        // The direct call says why, and must say it with a documented code.
        if let Err(e) = polycbf_server::agents::take(
            &self.store,
            &self.fleet,
            &self.keys,
            &key,
            format,
            payload,
        ) {
            check_error(format, &e);
            assert!(!taken, "refused on the second put only: {e}");
        } else {
            let sample: AgentSample = format.decode(payload).expect("a taken sample decodes");
            assert!(sample
                .pose
                .iter()
                .chain(&sample.velocity)
                .all(|v| v.is_finite()));
        }
        if let Some(table) = self.fleet_table(map, format) {
            for a in &table.agents {
                let numbers = a.pose.iter().chain(&a.velocity).chain([&a.age_s]);
                assert!(numbers.clone().all(|v| v.is_finite()), "agent {a:?}");
            }
        }
        taken
    }

    /// `fleet/{map}`, checked.
    pub fn fleet_table(&self, map: &str, format: Format) -> Option<FleetReply> {
        let result = handle_fleet(&self.store, &self.fleet, map, format);
        let bytes = self.ok_or_check(format, result)?;
        Some(format.decode_reply(&bytes).expect("a fleet reply decodes"))
    }

    fn ok_or_check(&self, format: Format, result: Result<Vec<u8>, ErrorBody>) -> Option<Vec<u8>> {
        match result {
            Ok(bytes) => Some(bytes),
            Err(e) => {
                check_error(format, &e);
                None
            }
        }
    }

    /// The properties of one robot's ok reply to `request` on `map`.
    fn check_filter(&self, map: &str, request: &FilterRequest, reply: &FilterReply, f: Format) {
        let model = Model::from_name(&request.model).expect("an answered model exists");
        let state = self
            .store
            .get(map)
            .expect("an answered map exists")
            .state
            .clone();
        let patch = match &request.params {
            Some(p) => p.or(&state.defaults),
            None => state.defaults.clone(),
        };
        let params = resolve_params(model, &patch);
        let (lo, hi) = params.bounds(model);
        let u = &reply.u;
        assert_eq!(u.len(), model.input_dim(), "u: one entry per input");
        for k in 0..u.len() {
            assert!(
                u[k].is_finite() && lo[k] <= u[k] && u[k] <= hi[k],
                "u[{k}] = {} is not within [{}, {}]",
                u[k],
                lo[k],
                hi[k]
            );
        }
        assert!(reply.violation.is_finite() && reply.violation >= 0.0);
        if reply.status != FilterOutcome::Relaxed {
            assert_eq!(reply.violation, 0.0, "violation without relaxing");
        }
        assert!(reply.compute_us.is_finite() && reply.compute_us >= 0.0);
        let d_safe = params.d_safe;
        for b in &reply.barriers {
            let numbers = [b.h, b.sd, b.lf_h, b.z[0], b.z[1]];
            let all = numbers.iter().chain(&b.grad).chain(&b.lg_h);
            assert!(all.clone().all(|v| v.is_finite()), "barrier {b:?}");
            assert_eq!(b.grad.len(), model.state_dim(), "grad: one entry per state");
            assert_eq!(b.lg_h.len(), model.input_dim(), "lg_h: one entry per input");
            if b.kind == BarrierKind::Obstacle {
                // One subtraction: exact up to its rounding.
                let tol = 1e-12 * (1.0 + b.sd.abs() + d_safe);
                assert!(
                    (b.h - (b.sd - d_safe)).abs() <= tol,
                    "h = sd − d_safe: {b:?}"
                );
            }
        }
        if reply.status != FilterOutcome::Optimal {
            return;
        }
        let table = self.fleet_table(map, f).unwrap_or(FleetReply {
            map: map.to_string(),
            robots: Vec::new(),
            agents: Vec::new(),
        });
        for b in &reply.barriers {
            for (lhs, rhs) in rows(&params.order, params.gamma, params.epsilon, b, &table) {
                let dot: f64 = lhs.iter().zip(u).map(|(a, b)| a * b).sum();
                let scale: f64 =
                    1.0 + rhs.abs() + lhs.iter().zip(u).map(|(a, b)| (a * b).abs()).sum::<f64>();
                assert!(
                    dot - rhs >= -ROW_TOLERANCE * scale,
                    "optimal u = {u:?} misses the row {lhs:?} · u >= {rhs} by {} (scale {scale}) \
                     for {b:?}",
                    rhs - dot
                );
            }
        }
    }
}

/// The rows of barrier `b` that the reply carries enough to rebuild, `lhs · u >= rhs`.
///
/// First order, from `h`, `L_f h`, `L_g h` (and `n = ∂h/∂p`, the first two entries of
/// `grad`): an obstacle's `L_g h u >= ε − L_f h − γ h`, a peer's half
/// `L_g h u >= ½ (ε − γ h) − L_f h`, an agent's `L_g h u >= ε − L_f h − γ h + n · v_a` with
/// `v_a` from the fleet table.
///
/// High order, the turn row only, `L_g h u >= min(0, ε / α2 − ψ1)` with
/// `ψ1 = L_f h − n · v + α1 h` (halved for a peer): the high-order row itself needs
/// `L_f ψ1` and `L_g ψ1`, which take the Hessian of sd and are not in the reply. A peer's
/// `v` is its drift at its state predicted to the request, which the reply does not carry
/// either; its turn row is rebuilt only when that drift is zero (a kinematic peer).
fn rows(
    order: &CbfOrder,
    gamma: f64,
    epsilon: f64,
    b: &BarrierReply,
    table: &FleetReply,
) -> Vec<(Vec<f64>, f64)> {
    let n = [b.grad[0], b.grad[1]];
    // The mover's velocity when the table knows it (an expired entry is gone from it).
    let velocity = match b.kind {
        BarrierKind::Obstacle => Some([0.0, 0.0]),
        BarrierKind::Agent => table
            .agents
            .iter()
            .find(|a| a.id == b.id)
            .map(|a| a.velocity),
        BarrierKind::Peer => table.robots.iter().find(|r| r.id == b.id).and_then(|r| {
            let model = Model::from_name(&r.model)?;
            let v = model.position_drift(&r.state);
            (v.x == 0.0 && v.y == 0.0).then_some([0.0, 0.0])
        }),
    };
    let n_v = velocity.map(|v| n[0] * v[0] + n[1] * v[1]);
    let half = if b.kind == BarrierKind::Peer {
        0.5
    } else {
        1.0
    };
    match *order {
        CbfOrder::FirstOrder => {
            let rhs = match b.kind {
                BarrierKind::Obstacle => Some(epsilon - b.lf_h - gamma * b.h),
                BarrierKind::Peer => Some(0.5 * (epsilon - gamma * b.h) - b.lf_h),
                BarrierKind::Agent => n_v.map(|nv| epsilon - b.lf_h - gamma * b.h + nv),
            };
            rhs.map(|rhs| (b.lg_h.clone(), rhs)).into_iter().collect()
        }
        CbfOrder::HighOrder { alpha1, alpha2 } => {
            let Some(nv) = n_v else {
                return Vec::new();
            };
            if b.lg_h.iter().all(|&c| c == 0.0) {
                return Vec::new();
            }
            let psi = b.lf_h - nv + alpha1 * b.h;
            let room = half * (epsilon / alpha2 - psi).min(0.0);
            vec![(b.lg_h.clone(), room)]
        }
    }
}

/// An error's properties: it travels as an error reply in `format`, with a documented
/// code that is not `internal`, and a message.
pub fn check_error(format: Format, e: &ErrorBody) {
    let bytes = format.encode(&ErrorReply { error: e.clone() });
    let back: ErrorReply = format.decode_reply(&bytes).expect("an error reply decodes");
    assert_eq!(&back.error, e, "the error reply round-trips");
    let code = match format {
        Format::Json => {
            let v: serde_json::Value = serde_json::from_slice(&bytes).expect("JSON");
            v["error"]["code"]
                .as_str()
                .expect("the code is a string")
                .to_string()
        }
        Format::Postcard => back.error.code.as_str().to_string(),
    };
    assert_eq!(code, e.code.as_str(), "the code's wire name");
    assert!(
        documented_codes().contains(&code),
        "code {code:?} is not in docs/protocol.md's list {:?}",
        documented_codes()
    );
    assert_ne!(
        e.code,
        ErrorCode::Internal,
        "the server failed on its own: {}",
        e.message
    );
    assert!(!e.message.is_empty(), "an error names what is wrong");
}

/// [`ConvexPolygon::new`], checked: it refuses or returns a convex polygon with finite,
/// positive area, at least three and at most as many vertices as given, and unit normals.
pub fn polygon(vertices: &[[f64; 2]]) -> Option<ConvexPolygon> {
    let p = ConvexPolygon::new(vertices).ok()?;
    assert!(
        p.len() >= 3 && p.len() <= vertices.len(),
        "{} vertices",
        p.len()
    );
    assert!(p.area().is_finite() && p.area() > 0.0, "area {}", p.area());
    assert!(p.radius().is_finite());
    for n in p.normals() {
        // A normalised vector: one division's rounding.
        assert!((n.norm() - 1.0).abs() < 1e-12, "normal {n:?}");
    }
    let v = p.vertices();
    for k in 0..v.len() {
        let (a, b, c) = (v[k], v[(k + 1) % v.len()], v[(k + 2) % v.len()]);
        let turn = (b - a).perp(&(c - b));
        assert!(
            turn > 0.0,
            "vertex {} does not turn left: {turn}",
            (k + 1) % v.len()
        );
    }
    Some(p)
}

/// The request decoders alone, for both formats; a decoded message re-encodes and decodes
/// to itself.
pub fn decode(format: Format, payload: &[u8]) {
    fn one<T>(format: Format, payload: &[u8])
    where
        T: serde::de::DeserializeOwned + serde::Serialize + polycbf_proto::Limits + PartialEq,
        T: std::fmt::Debug,
    {
        match format.decode::<T>(payload) {
            Ok(m) => {
                let again: T = format
                    .decode(&format.encode(&m))
                    .expect("re-encoded decodes");
                // NaN is not equal to itself, and JSON cannot carry it: compare the bytes.
                assert_eq!(format.encode(&again), format.encode(&m));
            }
            Err(e) => check_error(format, &e),
        }
    }
    one::<FilterRequest>(format, payload);
    one::<BatchRequest>(format, payload);
    one::<MapUpdate>(format, payload);
    one::<AgentSample>(format, payload);
    one::<ParamsPatch>(format, payload);
}

/// The demo map's name.
pub const DEMO: &str = DEMO_MAP_NAME;

/// The cargo-fuzz targets, by name: `{entry}_{format}` for the handlers and decoders,
/// `map_read` and `polygon`. Their corpora are `fuzz/corpus/{target}/`.
pub const TARGETS: [&str; 12] = [
    "decode_json",
    "decode_postcard",
    "filter_json",
    "filter_postcard",
    "batch_json",
    "batch_postcard",
    "map_write_json",
    "map_write_postcard",
    "agent_json",
    "agent_postcard",
    "map_read",
    "polygon",
];

impl Harness {
    /// Feeds `bytes` to fuzz target `target` (one of [`TARGETS`]), checked. Handlers run on
    /// the demo map; map writes go to a map of their own, `corpus`.
    pub fn run(&self, target: &str, bytes: &[u8]) {
        let format = if target.ends_with("_postcard") {
            Format::Postcard
        } else {
            Format::Json
        };
        match target
            .trim_end_matches("_json")
            .trim_end_matches("_postcard")
        {
            "decode" => decode(format, bytes),
            "filter" => drop(self.filter(DEMO, "r-fuzz", format, bytes)),
            "batch" => drop(self.batch(DEMO, format, bytes)),
            "map_write" => drop(self.map_write("corpus", format, Some(bytes))),
            "agent" => drop(self.agent(DEMO, "a-fuzz", format, bytes)),
            "map_read" => drop(self.map_read(DEMO, format, Some(bytes).filter(|b| !b.is_empty()))),
            "polygon" => drop(polygon(&vertices_of(bytes))),
            other => panic!("{other:?} is not a fuzz target"),
        }
    }
}

/// Bytes as vertices: each 16 bytes two little-endian `f64`s, the rest dropped.
pub fn vertices_of(bytes: &[u8]) -> Vec<[f64; 2]> {
    bytes
        .chunks_exact(16)
        .map(|c| {
            let x = f64::from_le_bytes(c[..8].try_into().expect("8 bytes"));
            let y = f64::from_le_bytes(c[8..].try_into().expect("8 bytes"));
            [x, y]
        })
        .collect()
}
