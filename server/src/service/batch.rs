//! `batch/{map}`: many robots filtered at one snapshot, each against the map, the
//! batch's other robots (found on a grid of the batch's own) and the fleet's entries,
//! on the batch pool. A pair of the batch's own robots is evaluated once, by one of the
//! two, and read off for the other ([`PairSd::swapped`]). Where two or more of its robots
//! ask for the share `joint`, every robot is stepped first, and those robots' pairs with
//! each other are solved as one QP a component of at most [`JOINT_MEMBERS`] robots
//! ([`polycbf_core::joint`]): each pair held to its whole condition, every other barrier
//! the robot's own; a component not solved to optimality keeps its robots' own steps.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Vector2;
use polycbf_core::cbf::PairSd;
use polycbf_core::grid::{Lattice, Search, SparseGrid, CELL};
use polycbf_core::joint::{filter_jointly_capped, Member};
use polycbf_core::PlacedRobot;
use polycbf_proto::limits::MAX_ERROR_MESSAGE_BYTES;
use polycbf_proto::{
    BatchItem, BatchRequest, BatchResult, Borrowed, ErrorBody, ErrorCode, FilterReply, Format,
    Limits, Share,
};
use rustc_hash::FxBuildHasher;

use super::budget::{
    result_bound, within_budget, within_reply_limit, Work, JOINT_MEMBERS, JOINT_MEMBER_WORK,
};
use super::{resolve, served_in_the_plane, unknown_map, widen_agents, Robot, Stepped};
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
    /// Each resolved robot as the others' neighbour, made once for the batch, at its
    /// dot's `slot`.
    as_neighbour: Vec<Neighbour>,
    max_speed: f64,
    max_radius: f64,
}

/// A robot as the neighbour search sees it.
#[derive(Debug, Clone, Copy)]
struct Dot {
    /// Its index in the batch.
    index: usize,
    /// Its place in the grid's `as_neighbour`.
    slot: usize,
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
            as_neighbour: Vec::with_capacity(robots.len()),
            max_speed: 0.0,
            max_radius: 0.0,
        };
        for (index, (r, n)) in robots.iter().zip(as_neighbour).enumerate() {
            if let (Ok(r), Some(n)) = (r, n) {
                let dot = Dot {
                    index,
                    slot: grid.as_neighbour.len(),
                    centre: r.centre,
                    radius: r.radius,
                    rate: r.rate,
                };
                grid.cells.insert(&r.centre, dot);
                grid.dots.push(dot);
                grid.as_neighbour.push(n);
                grid.max_speed = grid.max_speed.max(r.rate);
                grid.max_radius = grid.max_radius.max(r.radius);
            }
        }
        grid
    }

    /// Robot `k` as the batch's other robots meet it, if it resolved.
    fn neighbour_of(&self, k: usize) -> Option<&Neighbour> {
        let slot = self.dots.binary_search_by_key(&k, |d| d.index).ok()?;
        Some(&self.as_neighbour[slot])
    }

    /// How many of the batch's robots the search for robot `k`'s neighbours looks at:
    /// those in the cells of its range, or all of them for a search too wide for the
    /// cells; none for a robot that sees no peers.
    fn candidates(&self, robots: &[Result<Robot, ErrorBody>], k: usize) -> usize {
        let Ok(me) = &robots[k] else {
            return 0;
        };
        if !me.fleet.peers {
            return 0;
        }
        let reach = me.horizon(self.max_speed) + self.max_radius;
        match self.cells.lattice().search(&me.centre, reach) {
            Search::Cells(range) => {
                let mut count = 0;
                self.cells.visit(&range, |_| count += 1);
                count
            }
            Search::Everything => self.dots.len(),
        }
    }

    /// The batch's robots (other than `k`) within reach of robot `k`, as picks.
    fn near(&self, robots: &[Result<Robot, ErrorBody>], k: usize) -> Vec<Pick> {
        let Ok(me) = &robots[k] else {
            return Vec::new();
        };
        let reach = me.horizon(self.max_speed) + self.max_radius;
        let mut out = Vec::new();
        let visit = |dot: &Dot| {
            let gap = (dot.centre - me.centre).norm() - dot.radius;
            if dot.index != k && gap <= me.horizon(dot.rate) {
                out.push(Pick::Batch(dot.slot));
            }
        };
        match self.cells.lattice().search(&me.centre, reach) {
            Search::Cells(range) => self.cells.visit(&range, visit),
            Search::Everything => self.dots.iter().for_each(visit),
        }
        out
    }
}

/// One of a robot's neighbours: one of the batch's own robots, by its slot in the grid's
/// `as_neighbour` (shared by every robot that meets it, not copied), or a fleet entry
/// predicted to the batch's instant (boxed: few are, and a pick is moved when the
/// nearest are kept).
enum Pick {
    Batch(usize),
    Fleet(Box<Neighbour>),
}

/// A robot's neighbours as found for its filter, or why it has none (it failed, or is
/// over its limit of barriers), with what its filter asks for and may answer.
struct Found {
    neighbours: Result<Vec<Pick>, ErrorBody>,
    /// The work its filter asks for.
    work: Work,
    /// An upper bound on what its result adds to the reply, bytes.
    bound: usize,
}

/// A batch at one instant: its robots resolved, on a grid, and the fleet they meet.
struct BatchSnapshot {
    map: Arc<Map>,
    table: Arc<MapFleet>,
    robots: Vec<Result<Robot, ErrorBody>>,
    names: HashSet<Arc<str>, FxBuildHasher>,
    /// The batch's [`Tag`]: its entries from earlier ticks are skipped on it.
    tag: Tag,
    /// Whether the table held anything but the batch's own robots when the batch began.
    /// If not (a fleet that one client sends as one batch), no robot searches it; an
    /// entry stored meanwhile is met next tick, as one stored after a robot's own
    /// search is.
    others: bool,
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
        let (mut robots, as_neighbour): (Vec<_>, Vec<_>) = resolved
            .into_iter()
            .map(|r| match r {
                Ok((robot, neighbour)) => (Ok(robot), Some(neighbour)),
                Err(e) => (Err(e), None),
            })
            .unzip();
        let names: HashSet<Arc<str>, FxBuildHasher> =
            items.iter().map(|i| Arc::from(i.robot.as_str())).collect();
        // Fewer names than robots: some robot is named twice.
        if names.len() < items.len() {
            refuse_repeats(&table, items, &mut robots, now);
        }
        let grid = BatchGrid::new(&robots, as_neighbour);
        let others = !table.holds_only(|id, t| t == tag || names.contains(id));
        Self {
            others,
            map,
            table,
            robots,
            names,
            tag,
            grid,
            now,
        }
    }

    /// The neighbour `pick` names.
    fn neighbour<'s>(&'s self, pick: &'s Pick) -> &'s Neighbour {
        match pick {
            Pick::Batch(slot) => &self.grid.as_neighbour[*slot],
            Pick::Fleet(n) => n,
        }
    }

    /// Robot `k`'s neighbours, the [`MAX_NEIGHBOURS`](super::MAX_NEIGHBOURS) nearest of
    /// the batch's other robots and the fleet's entries, with the work its filter asks for
    /// and an upper bound on what its result adds to the reply in `format`. A robot that
    /// failed to resolve, or whose pairs are over
    /// [`MAX_BARRIERS_PER_ROBOT`](polycbf_proto::limits::MAX_BARRIERS_PER_ROBOT), has its
    /// error instead of neighbours.
    fn neighbours(&self, k: usize, robot: &str, candidates: usize, format: Format) -> Found {
        let r = match &self.robots[k] {
            Ok(r) => r,
            Err(e) => {
                return Found {
                    bound: result_bound(format, robot, Err(e)),
                    neighbours: Err(e.clone()),
                    work: Work::default(),
                }
            }
        };
        let plausible = self
            .table
            .check_plausible(&r.id, r.state.pose().position(), self.now);
        let (mut neighbours, table) = match plausible {
            Ok(interval) if r.fleet.peers => {
                let mut table = if !self.others {
                    Vec::new()
                } else {
                    self.table.near(
                        &r.centre,
                        |speed| r.horizon(speed),
                        self.now,
                        |id, tag| tag == self.tag || self.names.contains(id),
                    )
                };
                widen_agents(&mut table, interval);
                (self.grid.near(&self.robots, k), table)
            }
            _ => (Vec::new(), Vec::new()),
        };
        let arrived = plausible.and_then(|_| r.check_arrival(&self.table, &table, self.now));
        if let Err(e) = arrived {
            return Found {
                bound: result_bound(format, robot, Err(&e)),
                neighbours: Err(e),
                work: Work::default(),
            };
        }
        neighbours.extend(table.into_iter().map(|n| Pick::Fleet(Box::new(n))));
        r.nearest(&mut neighbours, |p| r.gap(self.neighbour(p)));
        let view = || neighbours.iter().map(|p| self.neighbour(p));
        let work = r.work(&self.map, view(), candidates);
        match r.within_barrier_limit(neighbours.len()) {
            Ok(()) => {
                let reply = r.reply_bound(&self.map, view().map(|n| &*n.id), format);
                Found {
                    bound: result_bound(format, robot, Ok(reply)),
                    neighbours: Ok(neighbours),
                    work,
                }
            }
            Err(e) => Found {
                bound: result_bound(format, robot, Err(&e)),
                neighbours: Err(e),
                work,
            },
        }
    }

    /// The pairs of robot `k` with the batch's robots among its neighbours that `k`
    /// evaluates for both: those with a robot after it, and those with a robot before it
    /// that does not have `k` among its own neighbours. Each is seen from `k`'s side, by
    /// the other's place in the batch. A pair is shared only between robots that see it
    /// on the same geometry, and evaluated only if a filter that meets it does not leave
    /// it out as provably far ([`MoverSkip`](polycbf_core::cbf::MoverSkip), the test the
    /// filter itself applies first).
    fn pairs(&self, k: usize, found: &[Result<Vec<Pick>, ErrorBody>]) -> Vec<(usize, PairSd)> {
        let (Ok(r), Ok(neighbours)) = (&self.robots[k], &found[k]) else {
            return Vec::new();
        };
        if !neighbours.iter().any(|p| matches!(p, Pick::Batch(_))) {
            return Vec::new();
        }
        let lists = |j: usize, k: usize| {
            found[j].as_ref().is_ok_and(|picks| {
                picks.iter().any(|p| {
                    matches!(p, Pick::Batch(slot) if self.grid.as_neighbour[*slot].batch_index == Some(k))
                })
            })
        };
        let Some(me) = self.grid.neighbour_of(k) else {
            return Vec::new();
        };
        let placed = PlacedRobot::new(&r.shape, r.state.pose());
        let geometry = r.params.geometry;
        let mine = r.mover_skip();
        let mut out = Vec::new();
        for n in neighbours.iter().map(|p| self.neighbour(p)) {
            let (Some(j), Some(world)) = (n.batch_index, &n.world) else {
                continue;
            };
            let Ok(o) = &self.robots[j] else {
                continue;
            };
            let j_lists = lists(j, k);
            if o.params.geometry != geometry || (j < k && j_lists) {
                continue;
            }
            // A pair that each filter meeting it leaves out as provably far is not needed.
            let needed = !mine.leaves_out(&r.mover(n))
                || (j_lists && !o.mover_skip().leaves_out(&o.mover(me)));
            if !needed {
                continue;
            }
            // An error here is the filter's to report, when it evaluates the pair itself.
            if let Ok(pair) = PairSd::at(&placed, world, geometry) {
                out.push((j, pair));
            }
        }
        out
    }

    /// What robot `k` knows already of its pairs with `neighbours`, in their order: the
    /// pairs evaluated once for both robots ([`Self::pairs`]), read off for `k` where
    /// the other robot evaluated them. Empty when none is.
    fn known(
        &self,
        k: usize,
        neighbours: &[&Neighbour],
        pairs: &[Vec<(usize, PairSd)>],
    ) -> Vec<Option<PairSd>> {
        let find =
            |of: usize, with: usize| pairs[of].iter().find(|(j, _)| *j == with).map(|(_, p)| *p);
        let pose = |j: usize| self.robots[j].as_ref().map(|r| r.state.pose());
        let known: Vec<Option<PairSd>> = neighbours
            .iter()
            .map(|n| {
                let j = n.batch_index?;
                find(k, j).or_else(|| {
                    let (Ok(theirs), Ok(mine)) = (pose(j), pose(k)) else {
                        return None;
                    };
                    find(j, k).map(|p| p.swapped(theirs, mine))
                })
            })
            .collect();
        if known.iter().all(Option::is_none) {
            return Vec::new();
        }
        known
    }

    /// Robot `k`'s own filter step among the map and `neighbours`.
    fn step(
        &self,
        k: usize,
        neighbours: &[Pick],
        pairs: &[Vec<(usize, PairSd)>],
    ) -> Result<Stepped, ErrorBody> {
        let r = self.robots[k].as_ref().map_err(Clone::clone)?;
        let neighbours: Vec<&Neighbour> = neighbours.iter().map(|p| self.neighbour(p)).collect();
        let known = self.known(k, &neighbours, pairs);
        r.step(&self.map, (&neighbours, &known))
    }

    /// Robot `k`'s reply of `stepped` among `neighbours`, handed to `reply` borrowed, and
    /// the entry it leaves.
    fn answer<R>(
        &self,
        k: usize,
        neighbours: &[Pick],
        stepped: &Stepped,
        reply: impl FnOnce(FilterReply<Borrowed<'_>>) -> R,
    ) -> Result<(R, RobotEntry), ErrorBody> {
        let r = self.robots[k].as_ref().map_err(Clone::clone)?;
        let neighbours: Vec<&Neighbour> = neighbours.iter().map(|p| self.neighbour(p)).collect();
        Ok(r.answer(&self.map, &neighbours, stepped, self.now, reply))
    }

    /// Every robot's step, those of the robots asking `joint` replaced by their joint
    /// QP's where it is solved ([`polycbf_core::joint`]): the pairs of two such robots of
    /// the batch are joined, every other barrier stays the robot's own.
    fn joint_steps(
        &self,
        found: &[Result<Vec<Pick>, ErrorBody>],
        mut stepped: Vec<Result<Stepped, ErrorBody>>,
    ) -> Vec<Result<Stepped, ErrorBody>> {
        let asks = |k: usize| {
            (self.robots[k].as_ref()).is_ok_and(|r| r.fleet.share == Share::Joint)
                && stepped[k].is_ok()
        };
        let members: Vec<usize> = (0..stepped.len()).filter(|&k| asks(k)).collect();
        if members.len() < 2 {
            return stepped;
        }
        let mut place = vec![None; stepped.len()];
        for (m, &k) in members.iter().enumerate() {
            place[k] = Some(m);
        }
        let peers: Vec<Vec<Option<usize>>> = (members.iter())
            .map(|&k| {
                let picks = found[k].as_deref().unwrap_or_default();
                (picks.iter())
                    .map(|p| self.neighbour(p).batch_index.and_then(|j| place[j]))
                    .collect()
            })
            .collect();
        let robot = |k: usize| self.robots[k].as_ref().ok();
        let own = |k: usize| stepped[k].as_ref().ok();
        let joint = {
            let (Some(rs), Some(ss)): (Option<Vec<_>>, Option<Vec<_>>) = (
                members.iter().map(|&k| robot(k)).collect(),
                members.iter().map(|&k| own(k)).collect(),
            ) else {
                return stepped;
            };
            let of = (rs.iter().zip(&ss)).zip(&peers);
            let all: Vec<Member<'_>> = of
                .map(|((r, s), peers)| Member {
                    u_nom: &s.nominal,
                    weights: None,
                    params: &r.params,
                    step: &s.step,
                    peers,
                })
                .collect();
            filter_jointly_capped(&all, JOINT_MEMBERS)
        };
        for (&k, joint) in members.iter().zip(joint) {
            let (Some(joint), Ok(r)) = (joint, &self.robots[k]) else {
                continue;
            };
            if let Ok(own) = &mut stepped[k] {
                r.jointly(own, joint.u);
            }
        }
        stepped
    }
}

/// Refuses `implausible_state` every robot of `resolved` that `items` names more than
/// once: one batch speaks for a robot once.
fn refuse_repeats<T>(
    table: &MapFleet,
    items: &[BatchItem],
    resolved: &mut [Result<T, ErrorBody>],
    now: Instant,
) {
    let mut seen: HashMap<&str, usize, FxBuildHasher> = HashMap::default();
    for item in items {
        *seen.entry(item.robot.as_str()).or_default() += 1;
    }
    for (item, result) in items.iter().zip(resolved) {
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
}

/// `batch/{map}`: one result per robot, in order, computed on `pool`; a bad robot fails
/// alone. The batch is filtered at one snapshot: each robot against the map, the batch's
/// other robots (peers, current states) and the fleet's other entries and agents; each
/// answered robot's entry is stored. Robots not reached within the batch's `deadline_ms`
/// of `received` are refused unanswered. The reply is encoded chunk by chunk, on the
/// pool, and joined.
///
/// Before any robot is filtered the batch is refused `limit_exceeded` if the work it asks
/// for is over [`MAX_REQUEST_WORK`](polycbf_proto::limits::MAX_REQUEST_WORK), or if its
/// reply may encode to more than [`MAX_REPLY_BYTES`](polycbf_proto::limits::MAX_REPLY_BYTES)
/// (see `server/src/service/budget.rs`).
pub fn handle_batch(
    store: &MapStore,
    fleet: &Fleet,
    pool: &rayon::ThreadPool,
    map: &str,
    format: Format,
    payload: &[u8],
    received: Instant,
) -> Result<Vec<u8>, ErrorBody> {
    let (reply, _bound) = batch(store, fleet, pool, map, format, payload, received)?;
    Ok(reply)
}

/// [`handle_batch`], and the bound its reply was held to.
pub(super) fn batch(
    store: &MapStore,
    fleet: &Fleet,
    pool: &rayon::ThreadPool,
    map: &str,
    format: Format,
    payload: &[u8],
    received: Instant,
) -> Result<(Vec<u8>, usize), ErrorBody> {
    let request: BatchRequest = format.decode(payload)?;
    let m = store.get(map).ok_or_else(|| unknown_map(map))?;
    served_in_the_plane(&m)?;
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
                        .and_then(|()| {
                            resolve(&m, &item.robot, &item.request, BatchItem::DEFAULT_REPLY)
                        })
                        .map(|r| {
                            let neighbour = r.as_neighbour(k);
                            (r, neighbour)
                        })
                })
                .collect()
        })
    };
    let tag = fleet.batch_tag(items.iter().map(|i| i.robot.as_str()));
    let snapshot = BatchSnapshot::new(m, fleet.map(map), tag, &items, resolved, now);
    let snapshot = Arc::new(snapshot);
    // The obstacle pairs and the neighbour search alone first: a batch far over the
    // budget is refused before its neighbours are searched.
    let candidates = {
        let snapshot = Arc::clone(&snapshot);
        hedge::map_chunks(pool, count, BATCH_CHUNK, move |range| {
            (range.map(|k| snapshot.grid.candidates(&snapshot.robots, k))).collect()
        })
    };
    let work = (snapshot.robots.iter().zip(&candidates))
        .filter_map(|(r, &c)| Some(r.as_ref().ok()?.work(&snapshot.map, [].iter(), c)))
        .fold(Work::default(), |sum, w| sum + w);
    within_budget("the batch", work)?;
    // Each robot's neighbours, found once on the pool: what its work and its reply's
    // bound count, and what it is filtered against.
    let found = {
        let (snapshot, items) = (Arc::clone(&snapshot), Arc::clone(&items));
        let candidates = Arc::new(candidates);
        hedge::map_chunks(pool, count, BATCH_CHUNK, move |range| {
            (range.map(|k| snapshot.neighbours(k, &items[k].robot, candidates[k], format)))
                .collect()
        })
    };
    // Robots asking `joint` are stepped first, all of them, and solved together (when
    // two or more ask); the rest are stepped as they are answered.
    let joint = (snapshot.robots.iter())
        .filter(|r| r.as_ref().is_ok_and(|r| r.fleet.share == Share::Joint))
        .count();
    let joint = if joint >= 2 { joint } else { 0 };
    let work = found.iter().fold(Work::default(), |sum, f| sum + f.work);
    let work = work
        + Work {
            units: joint * JOINT_MEMBER_WORK,
            pairs: 0,
        };
    within_budget("the batch", work)?;
    let bound = found
        .iter()
        .fold(format.batch_frame_bound(count), |sum, f| sum + f.bound);
    tracing::debug!(
        work = work.units,
        pairs = work.pairs,
        reply_bound = bound,
        "a batch's work and reply bound"
    );
    within_reply_limit("the batch's reply", bound)?;
    let found: Arc<Vec<_>> = Arc::new(found.into_iter().map(|f| f.neighbours).collect());
    // Each pair of the batch's own robots evaluated once, for both.
    let pairs = {
        let (snapshot, found) = (Arc::clone(&snapshot), Arc::clone(&found));
        Arc::new(hedge::map_chunks(pool, count, BATCH_CHUNK, move |range| {
            range.map(|k| snapshot.pairs(k, &found)).collect()
        }))
    };
    let stepped = (joint > 0).then(|| {
        let own = hedge::map_chunks(pool, count, BATCH_CHUNK, {
            let (snapshot, found, pairs) = (
                Arc::clone(&snapshot),
                Arc::clone(&found),
                Arc::clone(&pairs),
            );
            move |range| {
                (range.map(|k| match &found[k] {
                    Ok(neighbours) => snapshot.step(k, neighbours, &pairs),
                    Err(e) => Err(e.clone()),
                }))
                .collect()
            }
        });
        Arc::new(snapshot.joint_steps(&found, own))
    });
    // A fleet's tick is spread over the pool, hedged against a descheduled thread; the
    // clock is read once a chunk. A robot's entry is stored as soon as it is answered:
    // the batch's other robots skip the batch's names in the table, so none of them sees
    // it. A hedged chunk stores the same entries twice, and a copy whose results are
    // dropped (its twin finished first, or past the deadline) may have stored some: an
    // entry's margin covers any input within the robot's bounds, not only the one stored.
    // The batch's own copies, to be freed after the reply is made (below).
    let leftovers = (
        Arc::clone(&snapshot),
        Arc::clone(&found),
        Arc::clone(&pairs),
        Arc::clone(&items),
    );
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
            let outcome = match (budget, &found[k]) {
                (Some(b), _) if late => Err(ErrorBody::new(
                    ErrorCode::DeadlineExceeded,
                    format!("not reached within the batch's deadline_ms of {b:?}"),
                )),
                (_, Err(e)) => Err(e.clone()),
                (_, Ok(neighbours)) => match &stepped {
                    Some(all) => all[k].as_ref().map_err(Clone::clone).and_then(|s| {
                        snapshot.answer(k, neighbours, s, |reply| encode(&mut run, reply))
                    }),
                    None => snapshot.step(k, neighbours, &pairs).and_then(|s| {
                        snapshot.answer(k, neighbours, &s, |reply| encode(&mut run, reply))
                    }),
                },
            };
            match outcome {
                Ok(((), entry)) => snapshot.table.put_robot(robot, entry, snapshot.tag),
                Err(mut e) => {
                    // The robot's own refusal is what its bound counted; any other error
                    // (the deadline, a failure in the filter) had an error's allowance.
                    if found[k].as_ref().err() != Some(&e) {
                        format.cut_message(&mut e.message, MAX_ERROR_MESSAGE_BYTES);
                    }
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
    let reply = format.batch_reply(map_version, count, &runs);
    // Freeing a batch's robots, neighbours and placed polygons is one thread's serial
    // work, a tenth of what the batch cost: on the pool, after the reply, it is off the
    // reply's path.
    pool.spawn(move || drop(leftovers));
    Ok((reply, bound))
}

#[cfg(test)]
mod tests {
    use super::*;
    use polycbf_proto::{BarrierKind, BatchReply, FilterRequest, MapUpdate, ReplyParts, ShapeRef};

    fn item(robot: &str, x: f64) -> BatchItem {
        let square = vec![[0.2, 0.2], [-0.2, 0.2], [-0.2, -0.2], [0.2, -0.2]];
        BatchItem {
            robot: robot.into(),
            request: FilterRequest {
                shape: ShapeRef::Vertices(square.into()),
                model: "single_integrator".into(),
                state: vec![x, 0.0],
                u_nom: vec![0.5, 0.0],
                params: None,
                reply: Some(vec!["least".into(), "barriers".into()]),
            },
        }
    }

    /// The peers each robot of a batch reply names.
    fn peers_met(store: &MapStore, fleet: &Fleet, batch: &BatchRequest) -> Vec<Vec<String>> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let payload = Format::Json.encode(batch);
        let reply = handle_batch(
            store,
            fleet,
            &pool,
            "m",
            Format::Json,
            &payload,
            Instant::now(),
        )
        .unwrap();
        let reply: BatchReply = Format::Json.decode_reply(&reply).unwrap();
        (reply.results.iter())
            .map(|r| {
                let barriers = &r.ok().expect("answered").barriers;
                let peers = barriers.iter().filter(|b| b.kind == BarrierKind::Peer);
                let mut ids: Vec<String> = peers.map(|b| b.id.clone()).collect();
                ids.dedup();
                ids
            })
            .collect()
    }

    /// A batch whose robots are all the table holds skips the table's search; one with
    /// another client's robot in the table meets it. Either way the batch's robots meet
    /// each other, a pair evaluated once for both.
    #[test]
    fn a_batch_meets_its_own_robots_and_anyone_else_in_the_table() {
        let dir = tempfile::tempdir().unwrap();
        let store = MapStore::open(dir.path()).unwrap();
        let empty = MapUpdate {
            obstacles: Some(Vec::new()),
            ..MapUpdate::default()
        };
        store.apply("m", empty).unwrap();
        let fleet = Fleet::default();
        let batch = BatchRequest {
            robots: vec![item("a", 0.0), item("b", 0.6)],
            deadline_ms: None,
        };
        let want = vec![vec!["b".to_string()], vec!["a".to_string()]];
        // The first tick meets an empty table, the second the batch's own entries.
        assert_eq!(peers_met(&store, &fleet, &batch), want);
        assert_eq!(peers_met(&store, &fleet, &batch), want);
        assert!(fleet.map("m").holds_only(|id, _| id == "a" || id == "b"));
        // Another client's robot just behind a.
        let map = store.get("m").unwrap();
        let solo = item("solo", -0.6).request.with_reply(ReplyParts::FULL);
        let table = fleet.map("m");
        crate::service::filter(&map, &table, "solo", &solo).unwrap();
        assert!(!table.holds_only(|id, _| id == "a" || id == "b"));
        let want = vec![vec!["b", "solo"], vec!["a", "solo"]];
        assert_eq!(peers_met(&store, &fleet, &batch), want);
    }

    /// Robot `a` with its back 0.01 m from a wall, asking to stand, and `b` 0.2 m ahead
    /// driving at it at 1 m/s (γ 1, no margin, no rule of the road). Split, `b` closes at
    /// half the pair's rate, 0.1 m/s. Asking `joint`, the pair is one QP:
    /// `min u_a² + (u_b + 1)²` with `u_b − u_a >= −0.2` and `u_a >= −0.01` (the wall), so
    /// `a` backs to the wall's limit and `b` closes at 0.21 m/s. A batch where only one
    /// robot asks `joint` is split.
    #[test]
    fn a_joint_batch_gives_the_pair_whole_to_the_robot_that_can_move() {
        let dir = tempfile::tempdir().unwrap();
        let store = MapStore::open(dir.path()).unwrap();
        let wall = MapUpdate {
            obstacles: Some(vec![polycbf_proto::ObstacleSpec {
                id: "wall".into(),
                vertices: vec![[-1.21, -1.0], [-0.21, -1.0], [-0.21, 1.0], [-1.21, 1.0]].into(),
            }]),
            ..MapUpdate::default()
        };
        store.apply("m", wall).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let u_x = |shares: [Share; 2]| {
            let robots = (["a", "b"]
                .iter()
                .zip([0.0, 0.6])
                .zip([0.0, -1.0])
                .zip(shares))
            .map(|(((id, x), vx), share)| {
                let mut item = item(id, x);
                item.request.u_nom = vec![vx, 0.0];
                item.request.params = Some(polycbf_proto::ParamsPatch {
                    share: Some(share),
                    keep_right: Some(false),
                    robot_d_safe: Some(0.0),
                    ..Default::default()
                });
                item
            })
            .collect();
            let batch = BatchRequest {
                robots,
                deadline_ms: None,
            };
            let payload = Format::Json.encode(&batch);
            let fleet = Fleet::default();
            let (store, now) = (&store, Instant::now());
            let reply = handle_batch(store, &fleet, &pool, "m", Format::Json, &payload, now);
            let reply: BatchReply = Format::Json.decode_reply(&reply.unwrap()).unwrap();
            let u = |k: usize| reply.results[k].ok().expect("answered").u.clone();
            [u(0)[0], u(1)[0]]
        };
        let [a, b] = u_x([Share::Half, Share::Half]);
        assert!(a.abs() < 1e-9 && (b + 0.1).abs() < 1e-9, "split: {a}, {b}");
        let [a, b] = u_x([Share::Joint, Share::Half]);
        assert!(
            a.abs() < 1e-9 && (b + 0.1).abs() < 1e-9,
            "one asks: {a}, {b}"
        );
        let [a, b] = u_x([Share::Joint, Share::Joint]);
        assert!(
            (a + 0.01).abs() < 1e-6 && (b + 0.21).abs() < 1e-6,
            "joint: {a}, {b}"
        );
    }
}
