//! `batch/{map}`: many robots filtered at one snapshot, each against the map, the
//! batch's other robots (found on a grid of the batch's own) and the fleet's entries,
//! on the batch pool.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Vector2;
use polycbf_core::grid::{Lattice, Search, SparseGrid, CELL};
use polycbf_proto::{
    BatchItem, BatchRequest, BatchResult, Borrowed, ErrorBody, ErrorCode, FilterReply, Format,
    Limits,
};
use rustc_hash::FxBuildHasher;

use super::{resolve, unknown_map, within_budget, Robot};
use crate::fleet::{Fleet, MapFleet, Neighbour, RobotEntry, Tag};
use crate::hedge;
use crate::store::{Map, MapStore};

/// Robots a batch hands to one thread at a time.
const BATCH_CHUNK: usize = 16;

/// A batch's own robots on a grid of cells, to find each one's neighbours among them.
struct BatchGrid {
    /// Each cell's robots, what the search reads of them kept together: a robot's own
    /// record is large, and reading it for every candidate missed the cache.
    cells: SparseGrid<Dot, FxBuildHasher>,
    /// Every robot's dot, for a search too wide for the cells.
    dots: Vec<Dot>,
    /// Each robot as the others' neighbour, made once for the batch.
    as_neighbour: Vec<Option<Neighbour>>,
    max_speed: f64,
    max_radius: f64,
}

/// A robot as the neighbour search sees it.
#[derive(Debug, Clone, Copy)]
struct Dot {
    /// Its index in the batch.
    index: usize,
    /// Its bounding circle in the world.
    centre: Vector2<f64>,
    radius: f64,
    /// `|p'|max + r |θ'|max`.
    rate: f64,
}

impl BatchGrid {
    /// The grid of `robots`, `as_neighbour` each one's [`Robot::as_neighbour`].
    fn new(robots: &[Result<Robot, ErrorBody>], as_neighbour: Vec<Option<Neighbour>>) -> Self {
        let mut grid = BatchGrid {
            cells: SparseGrid::new(Lattice::at_zero(CELL)),
            dots: Vec::with_capacity(robots.len()),
            as_neighbour,
            max_speed: 0.0,
            max_radius: 0.0,
        };
        for (index, r) in robots.iter().enumerate() {
            if let Ok(r) = r {
                let dot = Dot {
                    index,
                    centre: r.centre,
                    radius: r.radius,
                    rate: r.rate,
                };
                grid.cells.insert(&r.centre, dot);
                grid.dots.push(dot);
                grid.max_speed = grid.max_speed.max(r.rate);
                grid.max_radius = grid.max_radius.max(r.radius);
            }
        }
        grid
    }

    /// The batch's robots (other than `k`) within reach of robot `k`.
    fn near(&self, robots: &[Result<Robot, ErrorBody>], k: usize) -> Vec<&Neighbour> {
        let Ok(me) = &robots[k] else {
            return Vec::new();
        };
        let reach = me.horizon(self.max_speed) + self.max_radius;
        let mut out = Vec::new();
        let visit = |dot: &Dot| {
            let gap = (dot.centre - me.centre).norm() - dot.radius;
            if dot.index != k && gap <= me.horizon(dot.rate) {
                if let Some(n) = &self.as_neighbour[dot.index] {
                    out.push(n);
                }
            }
        };
        match self.cells.lattice().search(&me.centre, reach) {
            Search::Cells(range) => self.cells.visit(&range, visit),
            Search::Everything => self.dots.iter().for_each(visit),
        }
        out
    }
}

/// A batch at one instant: its robots resolved, on a grid, and the fleet they meet.
struct BatchSnapshot {
    map: Arc<Map>,
    table: Arc<MapFleet>,
    robots: Vec<Result<Robot, ErrorBody>>,
    names: HashSet<Arc<str>, FxBuildHasher>,
    /// The batch's [`Tag`]: its entries from earlier ticks are skipped on it.
    tag: Tag,
    grid: BatchGrid,
    now: Instant,
}

impl BatchSnapshot {
    /// The snapshot of `items`, each resolved (with its neighbour form) in `resolved`.
    fn new(
        map: Arc<Map>,
        table: Arc<MapFleet>,
        tag: Tag,
        items: &[BatchItem],
        resolved: Vec<Result<(Robot, Neighbour), ErrorBody>>,
        now: Instant,
    ) -> Self {
        let (robots, as_neighbour): (Vec<_>, Vec<_>) = resolved
            .into_iter()
            .map(|r| match r {
                Ok((robot, neighbour)) => (Ok(robot), Some(neighbour)),
                Err(e) => (Err(e), None),
            })
            .unzip();
        let names = items.iter().map(|i| Arc::from(i.robot.as_str())).collect();
        let grid = BatchGrid::new(&robots, as_neighbour);
        Self {
            map,
            table,
            robots,
            names,
            tag,
            grid,
            now,
        }
    }

    /// Robot `k`'s control among the map, the batch's other robots and the fleet's,
    /// handed to `reply` borrowed.
    fn filter<R>(
        &self,
        k: usize,
        reply: impl FnOnce(FilterReply<Borrowed<'_>>) -> R,
    ) -> Result<(R, RobotEntry), ErrorBody> {
        let r = self.robots[k].as_ref().map_err(Clone::clone)?;
        self.table
            .check_plausible(&r.id, r.state.pose().position(), self.now)?;
        if !r.fleet.peers {
            return r.filter(&self.map, &[], self.now, reply);
        }
        let found = self.table.near(
            &r.centre,
            |speed| r.horizon(speed),
            self.now,
            |id, tag| tag == self.tag || self.names.contains(id),
        );
        r.check_arrival(&self.table, &found, self.now)?;
        let mut neighbours = self.grid.near(&self.robots, k);
        neighbours.extend(found.iter());
        r.nearest(&mut neighbours);
        r.filter(&self.map, &neighbours, self.now, reply)
    }
}

/// `resolved` with every robot that `items` names more than once refused
/// `implausible_state`: one batch speaks for a robot once.
fn refuse_repeats<T>(
    table: &MapFleet,
    items: &[BatchItem],
    mut resolved: Vec<Result<T, ErrorBody>>,
    now: Instant,
) -> Vec<Result<T, ErrorBody>> {
    let mut seen: HashMap<&str, usize, FxBuildHasher> = HashMap::default();
    for item in items {
        *seen.entry(item.robot.as_str()).or_default() += 1;
    }
    if seen.len() == items.len() {
        return resolved;
    }
    for (item, result) in items.iter().zip(&mut resolved) {
        let times = seen[item.robot.as_str()];
        if times > 1 {
            *result = Err(table.refuse(
                &item.robot,
                now,
                format!(
                    "robot: {:?} is named {times} times in this batch; a batch speaks for a \
                     robot once",
                    item.robot
                ),
            ));
        }
    }
    resolved
}

/// `batch/{map}`: one result per robot, in order, computed on `pool`; a bad robot fails
/// alone. The batch is filtered at one snapshot: each robot against the map, the batch's
/// other robots (peers, current states) and the fleet's other entries and agents; each
/// answered robot's entry is stored. Robots not reached within the batch's `deadline_ms`
/// of `received` are refused unanswered. The reply is encoded chunk by chunk, on the
/// pool, and joined.
pub fn handle_batch(
    store: &MapStore,
    fleet: &Fleet,
    pool: &rayon::ThreadPool,
    map: &str,
    format: Format,
    payload: &[u8],
    received: Instant,
) -> Result<Vec<u8>, ErrorBody> {
    let request: BatchRequest = format.decode(payload)?;
    let m = store.get(map).ok_or_else(|| unknown_map(map))?;
    // Validated on decode: finite, positive and at most a minute.
    let budget = request
        .deadline_ms
        .and_then(|ms| Duration::try_from_secs_f64(ms / 1000.0).ok());
    let map_version = m.state.version;
    let now = Instant::now();
    let count = request.robots.len();
    let items = Arc::new(request.robots);
    // Every step that is per robot runs on the pool: resolving each robot and placing it
    // for its neighbours, then filtering, storing and encoding it.
    let resolved = {
        let (items, m) = (Arc::clone(&items), Arc::clone(&m));
        hedge::map_chunks(pool, count, BATCH_CHUNK, move |range| {
            range
                .map(|k| {
                    let item = &items[k];
                    item.check_limits()
                        .and_then(|()| resolve(&m, &item.robot, &item.request))
                        .map(|r| {
                            let neighbour = r.as_neighbour();
                            (r, neighbour)
                        })
                })
                .collect()
        })
    };
    let tag = fleet.batch_tag(items.iter().map(|i| i.robot.as_str()));
    let table = fleet.map(map);
    let resolved = refuse_repeats(&table, &items, resolved, now);
    let snapshot = BatchSnapshot::new(m, table, tag, &items, resolved, now);
    let work = (snapshot.robots.iter().flatten())
        .map(|r| r.work(&snapshot.map))
        .fold(0usize, usize::saturating_add);
    within_budget("the batch", work)?;
    let snapshot = Arc::new(snapshot);
    // A fleet's tick is spread over the pool, hedged against a descheduled thread; the
    // clock is read once a chunk. A robot's entry is stored as soon as it is answered:
    // the batch's other robots skip the batch's names in the table, so none of them sees
    // it. A hedged chunk stores the same entries twice, and a copy whose results are
    // dropped (its twin finished first, or past the deadline) may have stored some: an
    // entry's margin covers any input within the robot's bounds, not only the one stored.
    let runs = hedge::map_chunks(pool, count, BATCH_CHUNK, move |range| {
        let late = budget.is_some_and(|b| received.elapsed() > b);
        let mut run = Vec::new();
        for k in range {
            let robot = items[k].robot.as_str();
            // An answered robot's result is encoded from the filter's own barriers.
            let encode = |run: &mut Vec<u8>, reply: FilterReply<Borrowed<'_>>| {
                let result = BatchResult {
                    robot,
                    outcome: Ok(reply),
                };
                format.encode_results(run, &[result]);
            };
            let outcome = match budget {
                Some(b) if late => Err(ErrorBody::new(
                    ErrorCode::DeadlineExceeded,
                    format!("not reached within the batch's deadline_ms of {b:?}"),
                )),
                _ => snapshot.filter(k, |reply| encode(&mut run, reply)),
            };
            match outcome {
                Ok(((), entry)) => snapshot.table.put_robot(robot, entry, snapshot.tag),
                Err(e) => {
                    let result = BatchResult::<Borrowed<'_>, _> {
                        robot,
                        outcome: Err(e),
                    };
                    format.encode_results(&mut run, &[result]);
                }
            }
        }
        vec![run]
    });
    Ok(format.batch_reply(map_version, count, &runs))
}
