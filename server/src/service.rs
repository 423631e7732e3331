//! What the service answers, independent of Zenoh: a route and a payload in, bytes out.

use std::ops::Deref;
use std::sync::Arc;
use std::time::Instant;

use nalgebra::Vector2;
use polycbf_core::cbf::share::HALF;
use polycbf_core::cbf::{
    obstacle_reach_at, Against, CbfOrder, CheckedParams, Geometry, Mover, MoverKind, MoverSkip,
    PairSd, Rank, Scene, ShareRule,
};
use polycbf_core::controller::{safety_filter_at, ControlStep, FilterStatus};
use polycbf_core::flow::{filter_keeping_right, held, Held};
use polycbf_core::model::{Input, Model, State};
use polycbf_core::{signed_distance, ConvexPolygon, Pose, SdOptions};
use polycbf_proto::limits::MAX_SPEED;
use polycbf_proto::{
    BarrierKind, BarrierReply, Borrowed, ErrorBody, ErrorCode, FilterOutcome, FilterReply,
    FilterRequest, Format, Holder, Keys, LeastBarrier, MapUpdate, ReplyParts, ShapeRef, Share,
};

use crate::fleet::{EntryKind, Fleet, MapFleet, Neighbour, RobotEntry, NO_TAG};
use crate::phases::{Clock, Phase};
use crate::refusal::Refusal;
use crate::store::{resolve_params, same_dimension, FleetParams, Map, MapStore};
use budget::{within_budget, Work};

mod batch;
mod budget;

pub use batch::handle_batch;

/// The most robots and agents one robot is filtered against: the nearest, so that a
/// crowd (or a batch of robots stacked on one spot) costs each robot a bounded amount of
/// work. Past this many within reach a robot is in a jam, and the ones left out are
/// behind the nearest.
pub const MAX_NEIGHBOURS: usize = 12;

/// The deepest a robot new to the fleet table may lie inside a live robot's predicted
/// body beyond that robot's margin, metres: room for two localisations that disagree.
pub const MAX_ARRIVAL_OVERLAP_M: f64 = 0.05;

/// The longest interval between a robot's requests that its agents' margins cover,
/// seconds: a robot that asks more seldom is covered for this long.
pub const MAX_INPUT_INTERVAL_S: f64 = 0.2;

/// Widens the margin of each agent among `neighbours` by how far it may walk while the
/// robot applies the input it is given now: `max_speed` times `interval`, the time since
/// the robot's last request (at most [`MAX_INPUT_INTERVAL_S`]). Then where the agent may
/// reach the robot before its next request, the pair is within its clearance and the
/// agent's held-still barrier stops the robot's own motion towards it
/// ([`polycbf_core::cbf::mover`]): a person who steps into a robot within a tick meets
/// it at rest or moving away.
fn widen_agents(neighbours: &mut [Neighbour], interval: f64) {
    let interval = interval.clamp(0.0, MAX_INPUT_INTERVAL_S);
    for n in neighbours.iter_mut().filter(|n| n.kind == EntryKind::Agent) {
        n.margin += n.speed * interval;
    }
}

/// A robot of one request, resolved against its map: what its filter needs and what its
/// fleet entry keeps.
struct Robot {
    id: Arc<str>,
    model: Model,
    state: State,
    u_nom: Input,
    shape: Arc<ConvexPolygon>,
    params: CheckedParams,
    fleet: FleetParams,
    /// Its bounding circle in the world.
    centre: Vector2<f64>,
    radius: f64,
    /// `|p'|max + r |θ'|max` under its bounds.
    rate: f64,
    /// [`obstacle_reach_at`] its state.
    reach: f64,
    /// The obstacles its pairs may need, by index, ascending.
    near: Vec<usize>,
    /// The parts of the reply it asked for.
    reply: ReplyParts,
}

/// Refuses a filter or batch on a 3D map, `bad_request`: its maps are stored and served,
/// filtering in space is not yet. The one place the 3D filter takes over from.
pub(crate) fn served_in_the_plane(map: &Map) -> Result<(), ErrorBody> {
    if !map.is_3d() {
        return Ok(());
    }
    Err(ErrorBody::new(
        ErrorCode::BadRequest,
        format!(
            "map {:?} is 3D: filtering in 3D is not served yet",
            map.state.map
        ),
    ))
}

/// Parses `request` against `map`: every number, vector, shape and parameter is checked
/// here, once, into the core's checked types, and every error names its field. Its reply
/// carries the parts it names, `default_reply` if it names none.
fn resolve(
    map: &Map,
    id: &str,
    request: &FilterRequest,
    default_reply: ReplyParts,
) -> Result<Robot, ErrorBody> {
    served_in_the_plane(map)?;
    let model = Model::from_name(&request.model).ok_or_else(|| {
        ErrorBody::new(
            ErrorCode::UnknownModel,
            format!(
                "model {:?} is not one of single_integrator, unicycle, kinematic_unicycle",
                request.model
            ),
        )
    })?;
    let shape = match &request.shape {
        ShapeRef::Vertices(v) => {
            same_dimension("shape", &map.state.map, map.state.dimension, v)?;
            let v = v.plane().unwrap_or_default();
            Arc::new(ConvexPolygon::new(v).map_err(|e| e.refusal("shape"))?)
        }
        ShapeRef::Named(name) => map.shapes.get(name).cloned().ok_or_else(|| {
            ErrorBody::new(
                ErrorCode::UnknownShape,
                format!("shape: map {:?} has no shape {name:?}", map.state.map),
            )
        })?,
    };
    map.within_body_radius("robot", &shape)?;
    let limits = &map.state.limits;
    let patch = match &request.params {
        Some(p) => p.or(&map.state.defaults),
        None => map.state.defaults.clone(),
    };
    let fleet = FleetParams::of(&patch, "params")?;
    let state = model.state(&request.state).map_err(|e| e.refusal(""))?;
    let u_nom = model
        .input("u_nom", &request.u_nom)
        .map_err(|e| e.refusal(""))?;
    let params = resolve_params(model, &patch)
        .checked(model)
        .map_err(|e| e.refusal("params"))?;
    crate::agents::within_world("state", state[0], state[1])?;
    let (centre, radius) = state.pose().bounding_circle_of(&shape);
    let (lo, hi) = params.input_bounds();
    let (p_rate, theta_rate) = model.pose_rate_bound(&state, lo, hi);
    let rate = p_rate + shape.radius() * theta_rate;
    let top = limits.max_robot_speed.min(MAX_SPEED);
    if rate.is_nan() || rate > top {
        return Err(ErrorBody::new(
            ErrorCode::LimitExceeded,
            format!(
                "params: the input bounds let points of the robot move at {rate:e} m/s, over \
                 map {:?}'s max_robot_speed of {top} m/s",
                map.state.map
            ),
        ));
    }
    let reach = obstacle_reach_at(&state, shape.radius(), &params);
    let mut near = Vec::new();
    let grid = match params.geometry {
        Geometry::Polygons => &map.grid,
        Geometry::Circles => &map.circle_grid,
    };
    grid.within(&centre, reach + radius, &mut near);
    let reply = request.reply_parts(default_reply)?;
    Ok(Robot {
        reach,
        near,
        reply,
        id: Arc::from(id),
        state,
        u_nom,
        model,
        rate,
        shape,
        params,
        fleet,
        centre,
        radius,
    })
}

impl Robot {
    /// How far (between bounding circles, past the robot margin and the neighbour's own
    /// margin) a neighbour moving at `speed` may be before its pair provably cannot
    /// constrain this robot's input this tick.
    ///
    /// First order: a peer's half-row holds for every input once
    /// `½ γ (lb − c) > rate + ½ ε`, an agent's whole row once `γ (lb − c) > rate + ε + |v|`;
    /// `(2 rate + ε + speed) / γ` covers both. High order, where the core never skips a
    /// mover: twice the obstacle reach (which bounds the robot's own braking) plus what the
    /// neighbour covers in `1/α1 + 1/α2` seconds — a bound of the same form as the
    /// obstacles' far-pair test with the closing speed in place of the robot's, not a
    /// proof of its own.
    fn horizon(&self, speed: f64) -> f64 {
        let p = &self.params;
        let gap = match p.order {
            CbfOrder::FirstOrder => (2.0 * self.rate + p.epsilon + speed) / p.gamma,
            CbfOrder::HighOrder { alpha1, alpha2 } => {
                2.0 * self.reach + speed * (1.0 / alpha1 + 1.0 / alpha2)
            }
        };
        self.radius + self.fleet.robot_d_safe + gap
    }

    /// Refuses this robot, new to `table` at `now`, if it lies inside one of the robots
    /// `found` there: deeper than [`MAX_ARRIVAL_OVERLAP_M`] past that robot's margin. No
    /// robot arrives inside another; a sender that puts a new id on top of a robot
    /// would flip that robot's control.
    fn check_arrival(
        &self,
        table: &MapFleet,
        found: &[Neighbour],
        now: Instant,
    ) -> Result<(), ErrorBody> {
        let robots = found.iter().filter(|n| n.kind == EntryKind::Robot);
        // Most robots have been seen before: the table's lookup is the cheap test.
        let mut robots = robots.peekable();
        if robots.peek().is_none() || table.is_live(&self.id, now) {
            return Ok(());
        }
        let pose = self.state.pose();
        for n in robots {
            let depth = n.margin + MAX_ARRIVAL_OVERLAP_M;
            let (c, r) = n.circle;
            if (c - self.centre).norm() - r - self.radius >= -depth {
                continue;
            }
            let placed;
            let other = match &n.world {
                Some(w) => &**w,
                None => {
                    placed = n.shape.transformed(n.pose.position(), n.pose.theta);
                    &placed
                }
            };
            let sd = signed_distance(&self.shape, pose, other, &SdOptions::default())
                .map_err(|e| e.refusal(""))?;
            if sd.sd < -depth {
                return Err(table.refuse(
                    &self.id,
                    now,
                    format!(
                        "state: robot {:?} is new here and lies {:.3} m deep inside robot {:?} \
                         (more than its margin of {:.3} m and {MAX_ARRIVAL_OVERLAP_M} m): \
                         no robot arrives inside another",
                        self.id, -sd.sd, n.id, n.margin
                    ),
                ));
            }
        }
        Ok(())
    }

    /// This robot, `index` in its batch, as a neighbour of the batch's others: current,
    /// no margin, placed once for all of them.
    fn as_neighbour(&self, index: usize) -> Neighbour {
        let pose = self.state.pose();
        Neighbour {
            id: self.id.clone(),
            kind: EntryKind::Robot,
            shape: self.shape.clone(),
            pose,
            circle: (self.centre, self.radius),
            world: Some(Arc::new(
                self.shape.transformed(pose.position(), pose.theta),
            )),
            velocity: self.model.position_drift(&self.state),
            margin: 0.0,
            speed: self.rate,
            batch_index: Some(index),
            priority: self.priority(),
        }
    }

    /// Its priority, when it splits its pairs by priority.
    fn priority(&self) -> Option<i32> {
        (self.fleet.share == Share::Priority).then_some(self.fleet.priority)
    }

    /// The share of its pair's constraint with peer `n` that it carries: by priority
    /// when both robots split by priority, else half.
    fn share_with(&self, n: &Neighbour) -> f64 {
        match (self.priority(), n.priority) {
            (Some(mine), Some(theirs)) => ShareRule::Priority.share(
                &Rank {
                    priority: mine,
                    id: &self.id,
                },
                &Rank {
                    priority: theirs,
                    id: &n.id,
                },
            ),
            _ => HALF,
        }
    }

    /// Neighbour `n` as this robot's filter meets it. One placed already goes as a
    /// world-frame shape at the identity pose.
    fn mover<'n>(&self, n: &'n Neighbour) -> Mover<'n> {
        Mover {
            shape: n.world.as_deref().unwrap_or(&n.shape),
            pose: if n.world.is_some() {
                Pose::default()
            } else {
                n.pose
            },
            velocity: n.velocity,
            clearance: self.fleet.robot_d_safe + n.margin,
            kind: match n.kind {
                EntryKind::Robot => MoverKind::Peer,
                EntryKind::Agent => MoverKind::Agent,
            },
            share: self.share_with(n),
        }
    }

    /// The far-pair skip its filter applies to the movers it meets.
    fn mover_skip(&self) -> MoverSkip<'_> {
        let circle = (self.centre, self.radius);
        MoverSkip::new(&self.state, &self.params, circle, self.shape.radius())
    }

    /// The gap between this robot's bounding circle and neighbour `n`'s, less `n`'s margin.
    fn gap(&self, n: &Neighbour) -> f64 {
        let (c, r) = n.circle;
        (c - self.centre).norm() - r - n.margin
    }

    /// Keeps the [`MAX_NEIGHBOURS`] nearest of `neighbours` (`gap` each one's
    /// [`Self::gap`]), nearest first, ties in their given order. Each gap is computed
    /// once: the sort compares cached keys.
    fn nearest<T>(&self, neighbours: &mut Vec<T>, gap: impl Fn(&T) -> f64) {
        if neighbours.len() <= MAX_NEIGHBOURS {
            return;
        }
        let mut keyed: Vec<(f64, usize)> = neighbours.iter().map(gap).zip(0..).collect();
        let order = |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
        keyed.select_nth_unstable_by(MAX_NEIGHBOURS - 1, order);
        keyed.truncate(MAX_NEIGHBOURS);
        keyed.sort_unstable_by(order);
        let mut all: Vec<Option<T>> = neighbours.drain(..).map(Some).collect();
        neighbours.extend(keyed.iter().filter_map(|&(_, k)| all[k].take()));
    }

    /// Its filtered control among `neighbours`, handed to `reply` borrowed from the
    /// filter's own barriers (to encode it without copying them) with the parts it asked
    /// for, and the fleet entry it leaves. `known` is empty, or holds for each neighbour
    /// its pair with this robot where it was evaluated already ([`Scene::known`]).
    fn filter<R>(
        &self,
        map: &Map,
        (neighbours, known): (&[&Neighbour], &[Option<PairSd>]),
        now: Instant,
        reply: impl FnOnce(FilterReply<Borrowed<'_>>) -> R,
    ) -> Result<(R, RobotEntry), ErrorBody> {
        let stepped = self.step(map, (neighbours, known))?;
        Ok(self.answer(map, neighbours, &stepped, now, reply))
    }

    /// Its own filter's step among `neighbours` (see [`Self::filter`]): with `keep_right`,
    /// the rule's.
    fn step(
        &self,
        map: &Map,
        (neighbours, known): (&[&Neighbour], &[Option<PairSd>]),
    ) -> Result<Stepped, ErrorBody> {
        let near = &self.near;
        let movers: Vec<Mover<'_>> = neighbours.iter().map(|n| self.mover(n)).collect();
        let scene = Scene {
            obstacles: &map.obstacles,
            near: Some(near),
            movers: &movers,
            known,
        };
        let robot = std::slice::from_ref(&*self.shape);
        if self.fleet.keep_right {
            let way =
                filter_keeping_right(robot, &scene, &self.state, &self.u_nom, None, &self.params)
                    .map_err(|e| e.refusal(""))?;
            Ok(Stepped {
                step: way.step,
                held: way.held,
                nominal: way.nominal,
            })
        } else {
            let step =
                safety_filter_at(robot, &scene, &self.state, &self.u_nom, None, &self.params)
                    .map_err(|e| e.refusal(""))?;
            let held = held(self.model, self.state.as_slice(), &self.u_nom, &step);
            Ok(Stepped {
                step,
                held,
                nominal: self.u_nom.to_vec(),
            })
        }
    }

    /// `stepped` given `u` from the joint QP of its batch: held, or not, anew.
    fn jointly(&self, stepped: &mut Stepped, u: Vec<f64>) {
        stepped.step.u = u;
        stepped.step.status = FilterStatus::Optimal;
        let x = self.state.as_slice();
        stepped.held = held(self.model, x, &self.u_nom, &stepped.step);
    }

    /// The reply of `stepped` among `neighbours`, handed to `reply`, and the fleet entry
    /// it leaves.
    fn answer<R>(
        &self,
        map: &Map,
        neighbours: &[&Neighbour],
        Stepped { step, held, .. }: &Stepped,
        now: Instant,
        reply: impl FnOnce(FilterReply<Borrowed<'_>>) -> R,
    ) -> (R, RobotEntry) {
        let (status, violation) = match step.status {
            FilterStatus::Optimal => (FilterOutcome::Optimal, 0.0),
            FilterStatus::Relaxed { violation } => (FilterOutcome::Relaxed, violation),
            FilterStatus::Infeasible => (FilterOutcome::Infeasible, 0.0),
        };
        let name = |against: Against| match against {
            Against::Obstacle(k) => (BarrierKind::Obstacle, &*map.state.obstacles[k].id),
            Against::Peer(k) => (BarrierKind::Peer, &*neighbours[k].id),
            Against::Agent(k) => (BarrierKind::Agent, &*neighbours[k].id),
        };
        // The first of the least h among the barriers a full reply lists (a support
        // barrier at sd's kink is the QP's own); each part only when asked for.
        let least = (step.barriers.iter())
            .filter(|b| self.reply.least && b.support.is_none())
            .reduce(|least, b| if b.h < least.h { b } else { least })
            .map(|b| {
                let (kind, id) = name(b.against);
                LeastBarrier { kind, id, h: b.h }
            });
        // What holds it, each once, in the barriers' order.
        let mut blocked_by: Vec<Holder<&str>> = Vec::new();
        for &k in held.as_ref().map_or(&[][..], |h| &h.by) {
            let (kind, id) = name(step.barriers[k].against);
            if !blocked_by.iter().any(|h| h.kind == kind && h.id == id) {
                blocked_by.push(Holder { kind, id });
            }
        }
        let barriers = step
            .barriers
            .iter()
            .filter(|b| self.reply.barriers && b.support.is_none())
            .map(|b| {
                let (kind, id) = name(b.against);
                BarrierReply {
                    kind,
                    id,
                    h: b.h,
                    sd: b.sd,
                    grad: b.grad.as_slice(),
                    lf_h: b.lf_h,
                    lg_h: b.lg_h.as_slice(),
                    z: b.z_star.as_slice(),
                }
            })
            .collect();
        let entry = RobotEntry {
            shape: self.shape.clone(),
            model: self.model,
            state: self.state.to_vec(),
            u: step.u.clone(),
            rate: self.rate,
            at: now,
            ttl: self.fleet.ttl,
            priority: self.priority(),
            held_since: held.is_some().then_some(now),
            remote: false,
        };
        let view = FilterReply {
            u: step.u.as_slice(),
            status,
            violation,
            map_version: map.state.version,
            least,
            blocked_by,
            barriers,
            compute_us: step.total_us,
        };
        (reply(view), entry)
    }
}

/// A robot's own filter step, before it is answered.
#[derive(Debug, Clone)]
pub(crate) struct Stepped {
    step: ControlStep,
    held: Option<Held>,
    /// The nominal input it was solved for: its own, or turned right by `keep_right`.
    pub(crate) nominal: Vec<f64>,
}

/// One robot's filtered control against `map` and the other robots and agents of `fleet`
/// (unless its parameters say `peers: false`); its entry is stored once it is answered.
pub fn filter(
    map: &Map,
    fleet: &MapFleet,
    robot: &str,
    request: &FilterRequest,
) -> Result<FilterReply, ErrorBody> {
    filter_with(map, fleet, robot, request, |view| FilterReply::from(&view))
}

/// [`filter`], its reply handed to `reply` borrowed (to encode without copying).
pub fn filter_with<R>(
    map: &Map,
    fleet: &MapFleet,
    robot: &str,
    request: &FilterRequest,
    reply: impl FnOnce(FilterReply<Borrowed<'_>>) -> R,
) -> Result<R, ErrorBody> {
    prepare(map, fleet, robot, request, &mut Clock::off())?.compute(reply)
}

/// A filter request resolved against its map, its neighbours found and its work counted
/// within the budget: all that is left is [`Prepared::compute`], whose cost
/// [`Prepared::work_units`] bounds. `M` and `F` hold the map and its fleet, borrowed or
/// shared (`Arc`), so that a prepared filter can go to another thread.
pub struct Prepared<M, F> {
    map: M,
    fleet: F,
    robot: Robot,
    /// The nearest of its neighbours, nearest first, as the filter meets them.
    neighbours: Vec<Neighbour>,
    now: Instant,
    work: Work,
}

impl<M, F> std::fmt::Debug for Prepared<M, F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prepared")
            .field("robot", &self.robot.id)
            .field("neighbours", &self.neighbours.len())
            .field("work", &self.work)
            .finish()
    }
}

/// A filter prepared from `filter/{map}/{robot}`, to be computed on any thread.
pub type PreparedFilter = Prepared<Arc<Map>, Arc<MapFleet>>;

/// The first phase of a filter: `request` resolved against `map`, its state held to its
/// fleet entry, its neighbours in `fleet` found and the nearest kept, its barriers and
/// work within their limits. `clock` is charged [`Phase::Resolve`] and
/// [`Phase::Neighbours`].
pub fn prepare<M: Deref<Target = Map>, F: Deref<Target = MapFleet>>(
    map: M,
    fleet: F,
    robot: &str,
    request: &FilterRequest,
    clock: &mut Clock,
) -> Result<Prepared<M, F>, ErrorBody> {
    let now = Instant::now();
    let r = resolve(&map, robot, request, FilterRequest::DEFAULT_REPLY)?;
    clock.lap(Phase::Resolve);
    let interval = fleet.check_plausible(robot, r.state.pose().position(), now)?;
    let mut found = if r.fleet.peers {
        fleet.near(
            &r.centre,
            |speed| r.horizon(speed),
            now,
            |id, _| id == robot,
        )
    } else {
        Vec::new()
    };
    widen_agents(&mut found, interval);
    r.check_arrival(&fleet, &found, now)?;
    // Only a crowd is cut to the nearest (in their order); the rest keep their own.
    let mut neighbours = found;
    r.nearest(&mut neighbours, |n| r.gap(n));
    r.within_barrier_limit(neighbours.len())?;
    let work = r.work(&map, neighbours.iter(), 0);
    within_budget("the request", work)?;
    clock.lap(Phase::Neighbours);
    Ok(Prepared {
        map,
        fleet,
        robot: r,
        neighbours,
        now,
        work,
    })
}

impl<M: Deref<Target = Map>, F: Deref<Target = MapFleet>> Prepared<M, F> {
    /// What its compute may cost, in the budget's work units (about a nanosecond of one
    /// core each; see [`MAX_REQUEST_WORK`](polycbf_proto::limits::MAX_REQUEST_WORK)).
    pub fn work_units(&self) -> usize {
        self.work.units
    }

    /// The second phase: the robot's filtered control, handed to `reply` borrowed, and
    /// its fleet entry stored once it is answered.
    pub fn compute<R>(
        self,
        reply: impl FnOnce(FilterReply<Borrowed<'_>>) -> R,
    ) -> Result<R, ErrorBody> {
        let neighbours: Vec<&Neighbour> = self.neighbours.iter().collect();
        let (reply, entry) = self
            .robot
            .filter(&self.map, (&neighbours, &[]), self.now, reply)?;
        self.fleet.put_robot(&self.robot.id, entry, NO_TAG);
        Ok(reply)
    }
}

fn unknown_map(name: &str) -> ErrorBody {
    ErrorBody::new(ErrorCode::UnknownMap, format!("no map {name:?}"))
}

/// `filter/{map}/{robot}`.
pub fn handle_filter(
    store: &MapStore,
    fleet: &Fleet,
    map: &str,
    robot: &str,
    format: Format,
    payload: &[u8],
) -> Result<Vec<u8>, ErrorBody> {
    prepare_filter(store, fleet, map, robot, format, payload, &mut Clock::off())?
        .compute(|view| format.encode(&view))
}

/// [`handle_filter`]'s first phase: the request decoded (charged to `clock` as
/// [`Phase::Decode`]) and [`prepare`]d against map `map` and its fleet.
pub fn prepare_filter(
    store: &MapStore,
    fleet: &Fleet,
    map: &str,
    robot: &str,
    format: Format,
    payload: &[u8],
    clock: &mut Clock,
) -> Result<PreparedFilter, ErrorBody> {
    let request: FilterRequest = format.decode(payload)?;
    clock.lap(Phase::Decode);
    let m = store.get(map).ok_or_else(|| unknown_map(map))?;
    prepare(m, fleet.map(map), robot, &request, clock)
}

/// `fleet/{map}`: the robots and agents the service takes into account there.
pub fn handle_fleet(
    store: &MapStore,
    fleet: &Fleet,
    map: &str,
    format: Format,
) -> Result<Vec<u8>, ErrorBody> {
    store.get(map).ok_or_else(|| unknown_map(map))?;
    Ok(format.encode(&fleet.map(map).table(map, Instant::now())))
}

/// A read of map `map` (`maps/{map}`). A payload there is a map write sent to the key
/// protocol version 2 used: refused, naming the key writes go to now.
pub fn handle_map_read(
    store: &MapStore,
    keys: &Keys,
    map: &str,
    format: Format,
    payload: Option<&[u8]>,
) -> Result<Vec<u8>, ErrorBody> {
    if payload.is_some() {
        return Err(ErrorBody::new(
            ErrorCode::BadRequest,
            format!(
                "{} is read-only since protocol version 3: send map updates to {}",
                keys.map(map),
                keys.map_write(map)
            ),
        ));
    }
    let m = store.get(map).ok_or_else(|| unknown_map(map))?;
    Ok(format.encode(&m.state))
}

/// A write of map `map` (`admin/maps/{map}`): the payload is the [`MapUpdate`].
pub fn handle_map_write(
    store: &MapStore,
    map: &str,
    format: Format,
    payload: Option<&[u8]>,
) -> Result<Vec<u8>, ErrorBody> {
    let bytes = payload.ok_or_else(|| {
        ErrorBody::new(
            ErrorCode::BadRequest,
            "a map write needs a map update as its payload; maps are read on maps/{map}",
        )
    })?;
    let update: MapUpdate = format.decode(bytes)?;
    Ok(format.encode(&store.apply(map, update)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use polycbf_proto::{MapState, Order, ParamsPatch, MAX_PRIORITY};

    fn hall() -> Map {
        Map::build(MapState {
            map: "hall".into(),
            version: 1,
            ..MapState::default()
        })
        .unwrap()
    }

    fn request() -> FilterRequest {
        FilterRequest {
            shape: ShapeRef::Vertices(vec![[0.3, 0.0], [-0.2, 0.2], [-0.2, -0.2]].into()),
            model: "unicycle".into(),
            state: vec![0.0, 0.0, 0.0, 0.5],
            u_nom: vec![0.0, 0.0],
            params: None,
            reply: None,
        }
    }

    /// A NaN or an infinity in any numeric field of a filter request is `non_finite`, its
    /// message naming the field, whichever check finds it.
    #[test]
    fn every_non_finite_field_is_non_finite() {
        type Edit = fn(&mut FilterRequest, f64);
        fn patch(r: &mut FilterRequest) -> &mut ParamsPatch {
            r.params.get_or_insert_with(ParamsPatch::default)
        }
        let cases: [(&str, Edit); 13] = [
            ("state[1]", |r, v| r.state[1] = v),
            ("u_nom[0]", |r, v| r.u_nom[0] = v),
            ("vertex 2", |r, v| {
                r.shape = ShapeRef::Vertices(vec![[0.3, 0.0], [-0.2, 0.2], [v, -0.2]].into())
            }),
            ("params.gamma", |r, v| patch(r).gamma = Some(v)),
            ("params.d_safe", |r, v| patch(r).d_safe = Some(v)),
            ("params.epsilon", |r, v| patch(r).epsilon = Some(v)),
            ("u_min[1]", |r, v| patch(r).u_min = Some(vec![-1.0, v])),
            ("u_max[0]", |r, v| patch(r).u_max = Some(vec![v, 1.0])),
            ("params.alpha1", |r, v| {
                patch(r).order = Some(Order::High {
                    alpha1: v,
                    alpha2: 1.0,
                })
            }),
            ("params.alpha2", |r, v| {
                patch(r).order = Some(Order::High {
                    alpha1: 1.0,
                    alpha2: v,
                })
            }),
            ("params.robot_d_safe", |r, v| {
                patch(r).robot_d_safe = Some(v)
            }),
            ("params.fleet_ttl_s", |r, v| patch(r).fleet_ttl_s = Some(v)),
            ("state[3]", |r, v| r.state[3] = v),
        ];
        let map = hall();
        assert!(resolve(&map, "r1", &request(), FilterRequest::DEFAULT_REPLY).is_ok());
        for (field, edit) in cases {
            for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut r = request();
                edit(&mut r, v);
                let e = resolve(&map, "r1", &r, FilterRequest::DEFAULT_REPLY)
                    .err()
                    .expect(field);
                assert_eq!(e.code, ErrorCode::NonFinite, "{field} = {v}: {e}");
                assert!(e.message.contains(field), "{field} = {v}: {e}");
            }
        }
    }

    /// A single-integrator square of side 0.4 at `x` asking to drive along x at `vx`,
    /// with `params`.
    fn driving(x: f64, vx: f64, params: ParamsPatch) -> FilterRequest {
        FilterRequest {
            shape: ShapeRef::Vertices(
                vec![[0.2, 0.2], [-0.2, 0.2], [-0.2, -0.2], [0.2, -0.2]].into(),
            ),
            model: "single_integrator".into(),
            state: vec![x, 0.0],
            u_nom: vec![vx, 0.0],
            params: Some(params),
            reply: None,
        }
    }

    /// The reply with its compute time zeroed, the one field that differs run to run.
    fn timeless(mut reply: FilterReply) -> FilterReply {
        reply.compute_us = 0.0;
        reply
    }

    fn keeping_right(on: bool) -> ParamsPatch {
        ParamsPatch {
            keep_right: Some(on),
            ..ParamsPatch::default()
        }
    }

    /// Face to face 0.2 m apart, a robot driving at its peer is held by that peer, and
    /// says so; the peer, asking for nothing, is not held, nor is a robot on its own.
    #[test]
    fn blocked_by_names_the_peer_that_holds_a_robot_and_nothing_for_a_free_one() {
        let (map, fleet) = (hall(), MapFleet::default());
        for on in [false, true] {
            let still = filter(&map, &fleet, "r2", &driving(0.6, 0.0, keeping_right(on))).unwrap();
            assert!(still.blocked_by.is_empty(), "{still:?}");
            let held = filter(&map, &fleet, "r1", &driving(0.0, 1.0, keeping_right(on))).unwrap();
            let want = vec![Holder {
                kind: BarrierKind::Peer,
                id: "r2".to_string(),
            }];
            assert_eq!(held.blocked_by, want, "keep_right {on}: {held:?}");
            assert!(held.is_blocked());
            // Held by a peer ahead, with the rule, it turns right (−y) on the same barriers.
            let turned = held.u[1] < -1e-3;
            assert_eq!(turned, on, "keep_right {on}: u {:?}", held.u);
        }
        let alone = filter(
            &hall(),
            &MapFleet::default(),
            "r1",
            &driving(0.0, 1.0, keeping_right(true)),
        );
        assert!(alone.unwrap().blocked_by.is_empty());
        let blocked = fleet.blocked(Instant::now());
        assert_eq!(blocked.0, 1, "only r1 is held: {blocked:?}");
    }

    /// `geometry: circles` computes the barrier between the bounding circles: for the
    /// 0.4 m square 1 m short of a 1 m × 2 m shelf, `h` is the circles' gap
    /// `1.7 − √1.25 − √0.08` instead of the polygons' 1.
    #[test]
    fn circles_keep_the_bounding_circles_apart() {
        let map = Map::build(MapState {
            map: "shelf".into(),
            version: 1,
            obstacles: vec![polycbf_proto::ObstacleSpec {
                id: "shelf".into(),
                vertices: vec![[1.2, -1.0], [2.2, -1.0], [2.2, 1.0], [1.2, 1.0]].into(),
            }],
            ..MapState::default()
        })
        .unwrap();
        let least_h = |geometry| {
            let params = ParamsPatch {
                geometry,
                peers: Some(false),
                ..ParamsPatch::default()
            };
            let reply = filter(&map, &MapFleet::default(), "r1", &driving(0.0, 1.0, params));
            reply.unwrap().least.unwrap().h
        };
        let polygons = least_h(None);
        assert!((polygons - 1.0).abs() < 1e-12, "{polygons}");
        assert_eq!(least_h(Some(polycbf_proto::Geometry::Polygons)), polygons);
        let circles = least_h(Some(polycbf_proto::Geometry::Circles));
        let want = 1.7 - 1.25f64.sqrt() - 0.08f64.sqrt();
        assert!((circles - want).abs() < 1e-12, "{circles} against {want}");
    }

    /// An agent's margin grows by how far it may walk while the robot applies its input
    /// (`max_speed` times the robot's interval, at most [`MAX_INPUT_INTERVAL_S`]); a
    /// peer's does not.
    #[test]
    fn agents_are_widened_by_the_robots_interval_and_peers_are_not() {
        let square = Arc::new(ConvexPolygon::rectangle(0.4, 0.4).unwrap());
        let body = |kind, speed| Neighbour {
            id: Arc::from("n"),
            kind,
            shape: square.clone(),
            pose: Pose::default(),
            circle: (Vector2::zeros(), 0.3),
            world: None,
            velocity: Vector2::zeros(),
            margin: 0.01,
            speed,
            batch_index: None,
            priority: None,
        };
        for (interval, widened) in [(0.0, 0.01), (0.02, 0.05), (1.0, 0.41), (-1.0, 0.01)] {
            let mut n = vec![body(EntryKind::Agent, 2.0), body(EntryKind::Robot, 2.0)];
            widen_agents(&mut n, interval);
            assert!(
                (n[0].margin - widened).abs() < 1e-12,
                "{interval}: {}",
                n[0].margin
            );
            assert_eq!(n[1].margin, 0.01);
        }
    }

    /// `keep_right` moves only the nominal input of a held robot: a robot that is not
    /// held gets the same reply with the rule on and off, and a held one the same
    /// barriers.
    #[test]
    fn keep_right_changes_nothing_for_a_robot_not_held_and_never_the_barriers() {
        let map = hall();
        for (vx, peer_at) in [(1.0, 3.0), (0.3, 0.6), (-1.0, 0.6), (1.0, 0.6)] {
            // Both robots current (margin 0) at one instant: the replies are comparable.
            let now = Instant::now();
            let replies: [FilterReply; 2] = [false, true].map(|on| {
                let peer = resolve(
                    &map,
                    "r2",
                    &driving(peer_at, 0.0, keeping_right(on)),
                    ReplyParts::FULL,
                );
                let me = resolve(
                    &map,
                    "r1",
                    &driving(0.0, vx, keeping_right(on)),
                    ReplyParts::FULL,
                );
                let peer = peer.unwrap().as_neighbour(1);
                let (reply, _) = (me.unwrap())
                    .filter(&map, (&[&peer], &[]), now, |view| FilterReply::from(&view))
                    .unwrap();
                timeless(reply)
            });
            assert_eq!(
                replies[0].barriers, replies[1].barriers,
                "vx {vx}, peer at {peer_at}"
            );
            if replies[0].blocked_by.is_empty() {
                let bytes = replies.each_ref().map(|r| Format::Postcard.encode(r));
                assert_eq!(bytes[0], bytes[1], "vx {vx}, peer at {peer_at}");
            } else {
                assert_ne!(replies[0].u, replies[1].u, "vx {vx}: a held robot turns");
            }
        }
    }

    /// Under `share: priority` two robots' shares of their pair sum to one and the
    /// higher priority leads; a robot splitting by priority against one splitting half
    /// takes half.
    #[test]
    fn a_pair_splits_by_priority_only_when_both_ask() {
        let map = hall();
        let ask = |share: Share, priority: i32| ParamsPatch {
            share: Some(share),
            priority: Some(priority),
            ..ParamsPatch::default()
        };
        let robot = |id: &str, params: ParamsPatch, x: f64| {
            let r = resolve(&map, id, &driving(x, 0.0, params), ReplyParts::FULL).unwrap();
            let n = r.as_neighbour(0);
            (r, n)
        };
        let cases = [
            (ask(Share::Priority, 0), ask(Share::Priority, 0), 0.9), // tie: the lesser id leads
            (ask(Share::Priority, -1), ask(Share::Priority, 0), 0.1),
            (ask(Share::Priority, 5), ask(Share::Half, 0), 0.5),
            (ask(Share::Half, 5), ask(Share::Priority, 9), 0.5),
        ];
        for (a, b, want) in cases {
            let (ra, na) = robot("a", a.clone(), 0.0);
            let (rb, nb) = robot("b", b.clone(), 1.0);
            let (sa, sb) = (ra.share_with(&nb), rb.share_with(&na));
            assert!((sa - want).abs() < 1e-12, "{a:?} {b:?}: {sa}");
            assert!((sa + sb - 1.0).abs() < 1e-12, "{sa} + {sb}");
        }
        let bad = ParamsPatch {
            priority: Some(MAX_PRIORITY + 1),
            ..ParamsPatch::default()
        };
        let e = resolve(&map, "a", &driving(0.0, 0.0, bad), ReplyParts::FULL)
            .err()
            .unwrap();
        assert_eq!(e.code, ErrorCode::BadParams, "{e}");
        assert!(e.message.contains("priority"), "{e}");
    }
}
