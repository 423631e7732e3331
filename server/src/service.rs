//! What the service answers, independent of Zenoh: a route and a payload in, bytes out.

use std::sync::Arc;
use std::time::{Duration, Instant};

use polycbf_core::controller::{safety_filter, FilterStatus};
use polycbf_core::model::Model;
use polycbf_core::ConvexPolygon;
use polycbf_proto::{
    BarrierKind, BarrierReply, BatchReply, BatchRequest, BatchResult, ErrorBody, ErrorCode,
    FilterOutcome, FilterReply, FilterRequest, Format, Limits, MapUpdate, ShapeRef,
};

use crate::hedge;
use crate::refusal::Refusal;
use crate::store::{resolve_params, Map, MapStore};

/// One robot's filtered control against `map`.
pub fn filter(map: &Map, request: &FilterRequest) -> Result<FilterReply, ErrorBody> {
    let model = Model::from_name(&request.model).ok_or_else(|| {
        ErrorBody::new(
            ErrorCode::UnknownModel,
            format!(
                "model {:?} is not one of single_integrator, unicycle, kinematic_unicycle",
                request.model
            ),
        )
    })?;
    let own;
    let shape: &ConvexPolygon = match &request.shape {
        ShapeRef::Vertices(v) => {
            own = ConvexPolygon::new(v).map_err(|e| e.refusal("shape"))?;
            &own
        }
        ShapeRef::Named(name) => map.shapes.get(name).ok_or_else(|| {
            ErrorBody::new(
                ErrorCode::UnknownShape,
                format!("shape: map {:?} has no shape {name:?}", map.state.map),
            )
        })?,
    };
    let patch = match &request.params {
        Some(p) => p.or(&map.state.defaults),
        None => map.state.defaults.clone(),
    };
    let params = resolve_params(model, &patch);
    let step = safety_filter(
        model,
        std::slice::from_ref(shape),
        &map.obstacles,
        &request.state,
        &request.u_nom,
        None,
        &params,
    )
    .map_err(|e| e.refusal(""))?;
    let (status, violation) = match step.status {
        FilterStatus::Optimal => (FilterOutcome::Optimal, 0.0),
        FilterStatus::Relaxed { violation } => (FilterOutcome::Relaxed, violation),
        FilterStatus::Infeasible => (FilterOutcome::Infeasible, 0.0),
    };
    Ok(FilterReply {
        u: step.u,
        status,
        violation,
        map_version: map.state.version,
        barriers: step
            .barriers
            .iter()
            .filter(|b| b.support.is_none())
            .map(|b| BarrierReply {
                kind: BarrierKind::Obstacle,
                id: map.state.obstacles[b.obstacle].id.clone(),
                h: b.h,
                sd: b.sd,
                grad: b.grad.iter().copied().collect(),
                lf_h: b.lf_h,
                lg_h: b.lg_h.iter().copied().collect(),
                z: [b.z_star.x, b.z_star.y],
            })
            .collect(),
        compute_us: step.total_us,
    })
}

fn unknown_map(name: &str) -> ErrorBody {
    ErrorBody::new(ErrorCode::UnknownMap, format!("no map {name:?}"))
}

/// `filter/{map}/{robot}`.
pub fn handle_filter(
    store: &MapStore,
    map: &str,
    format: Format,
    payload: &[u8],
) -> Result<Vec<u8>, ErrorBody> {
    let request: FilterRequest = format.decode(payload)?;
    let map = store.get(map).ok_or_else(|| unknown_map(map))?;
    Ok(format.encode(&filter(&map, &request)?))
}

/// Robots a batch hands to one thread at a time.
const BATCH_CHUNK: usize = 16;

/// `batch/{map}`: one result per robot, in order, computed on `pool`; a bad robot fails
/// alone. Robots not reached within the batch's `deadline_ms` of `received` are refused
/// unanswered.
pub fn handle_batch(
    store: &MapStore,
    pool: &rayon::ThreadPool,
    map: &str,
    format: Format,
    payload: &[u8],
    received: Instant,
) -> Result<Vec<u8>, ErrorBody> {
    let request: BatchRequest = format.decode(payload)?;
    let map = store.get(map).ok_or_else(|| unknown_map(map))?;
    let budget = request
        .deadline_ms
        .map(|ms| Duration::from_secs_f64(ms / 1000.0));
    let map_version = map.state.version;
    let robots = Arc::new(request.robots);
    let items = Arc::clone(&robots);
    // A fleet's tick is spread over the pool, hedged against a descheduled thread; the
    // clock is read once a chunk.
    let results = hedge::map_chunks(pool, robots.len(), BATCH_CHUNK, move |range| {
        let late = budget.is_some_and(|b| received.elapsed() > b);
        items[range]
            .iter()
            .map(|item| {
                let outcome = match budget {
                    Some(b) if late => Err(ErrorBody::new(
                        ErrorCode::DeadlineExceeded,
                        format!("not reached within the batch's deadline_ms of {b:?}"),
                    )),
                    _ => item
                        .check_limits()
                        .and_then(|()| filter(&map, &item.request)),
                };
                BatchResult {
                    robot: item.robot.clone(),
                    outcome,
                }
            })
            .collect()
    });
    Ok(format.encode(&BatchReply {
        map_version,
        results,
    }))
}

/// `maps/{map}`: without payload, the map; with one, an update.
pub fn handle_map(
    store: &MapStore,
    map: &str,
    format: Format,
    payload: Option<&[u8]>,
) -> Result<Vec<u8>, ErrorBody> {
    match payload {
        None => {
            let m = store.get(map).ok_or_else(|| unknown_map(map))?;
            Ok(format.encode(&m.state))
        }
        Some(bytes) => {
            let update: MapUpdate = format.decode(bytes)?;
            Ok(format.encode(&store.apply(map, update)?))
        }
    }
}
