//! The service's view of the fleet, per map: the latest entry of every robot it filtered
//! and of every agent published to it, each counted for its TTL, and the neighbours of a
//! robot found through a uniform grid of cells, so that a request meets only what is
//! near it.
//!
//! Workers share the table without a global lock: the maps, the entries and the cells
//! are sharded hash maps (`dashmap`), so a robot's update locks one shard of each. No
//! reference into a shard is held across another operation on the same map.
//!
//! An entry is predicted to the moment it is read: a robot from its state under the
//! control it was given, an agent at its constant velocity. How far the real one may be
//! from the prediction is the entry's margin, added to the pair's clearance:
//! `2 (|p'|max + r |θ'|max) age` for a robot (both the real and the predicted pose move at
//! most that fast from the same start), `(max_speed + |v|) age` for an agent.

use std::collections::hash_map::RandomState;
use std::hash::{BuildHasher, Hash, Hasher};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use dashmap::DashMap;
use nalgebra::Vector2;
use polycbf_core::model::Model;
use polycbf_core::pose::rotate;
use polycbf_core::sim::step;
use polycbf_core::{ConvexPolygon, Pose};
use polycbf_proto::{FleetAgent, FleetReply, FleetRobot};
use rustc_hash::FxBuildHasher;

/// Side of a cell, metres: about a robot's reach at a metre a second.
const CELL: f64 = 4.0;
/// Above this many cells a neighbour search scans every entry instead.
const MAX_CELLS_SEARCHED: i64 = 1024;

type Cell = (i64, i64);

/// Which batch an entry came from: a keyed hash of the batch's robot names in order
/// ([`Fleet::batch_tag`], never 0), or [`NO_TAG`] for a per-robot request. Two batches of
/// the same names have the same tag, so a batch leaves out its own robots' entries on the
/// tag alone; the keys are drawn when the service starts and no client knows them, so two
/// different name lists share a tag with odds of 2⁻¹²⁷.
pub type Tag = u128;

/// The tag of an entry that no batch stored.
pub const NO_TAG: Tag = 0;

/// An entry as its cell lists it.
#[derive(Debug, Clone)]
struct Member {
    id: Arc<str>,
    kind: Kind,
    /// The tag it was stored with (agents: [`NO_TAG`]).
    tag: Tag,
}

fn cell_of(p: &Vector2<f64>) -> Cell {
    // Saturating casts: a far-off (but finite) position lands in an edge cell.
    ((p.x / CELL).floor() as i64, (p.y / CELL).floor() as i64)
}

/// How many cells the box from cell `lo` to cell `hi` spans, saturating: a huge but
/// finite reach spans more cells than an `i64` counts.
pub(crate) fn cells_between(lo: Cell, hi: Cell) -> i64 {
    let span = |a: i64, b: i64| b.saturating_sub(a).saturating_add(1);
    span(lo.0, hi.0).saturating_mul(span(lo.1, hi.1))
}

/// What an entry is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kind {
    /// A robot the service filters.
    Robot,
    /// A moving body published to the service.
    Agent,
}

/// A robot's latest filtered request.
#[derive(Debug, Clone)]
pub struct RobotEntry {
    /// Its shape, body frame.
    pub shape: Arc<ConvexPolygon>,
    /// Its model.
    pub model: Model,
    /// Its state then.
    pub state: Vec<f64>,
    /// The control it was given.
    pub u: Vec<f64>,
    /// `|p'|max + r |θ'|max` under its input bounds at that state.
    pub rate: f64,
    /// When.
    pub at: Instant,
    /// How long the entry counts.
    pub ttl: Duration,
}

/// An agent's latest sample.
#[derive(Debug, Clone)]
pub struct AgentEntry {
    /// Its outline, own frame.
    pub shape: Arc<ConvexPolygon>,
    /// Its pose then.
    pub pose: Pose,
    /// Its velocity, world.
    pub velocity: Vector2<f64>,
    /// The most any point of it moves, m/s.
    pub max_speed: f64,
    /// When.
    pub at: Instant,
    /// How long the sample counts.
    pub ttl: Duration,
}

/// A neighbour as a filter sees it now.
#[derive(Debug, Clone)]
pub struct Neighbour {
    /// Its name.
    pub id: Arc<str>,
    /// Robot or agent.
    pub kind: Kind,
    /// Its shape, own frame.
    pub shape: Arc<ConvexPolygon>,
    /// Its predicted pose.
    pub pose: Pose,
    /// Its shape placed at `pose`, when made once for the many robots that meet it (a
    /// batch's own robots); `None` leaves it to the filter.
    pub world: Option<Arc<ConvexPolygon>>,
    /// The rate of its position under its drift (a robot's model drift, an agent's
    /// velocity).
    pub velocity: Vector2<f64>,
    /// How far it may be from `pose`, metres.
    pub margin: f64,
    /// The most its position and turning move points of it, m/s (for search radii).
    pub speed: f64,
}

/// The world centre of a shape's bounding circle at `pose`, and the circle's radius.
pub fn bounding_disc(shape: &ConvexPolygon, pose: Pose) -> (Vector2<f64>, f64) {
    let (cb, r) = shape.bounding_circle();
    let c = pose.position() + rotate((pose.theta.cos(), pose.theta.sin()), &cb.coords);
    (c, r)
}

/// One map's robots and agents.
/// Keys are hashed with FxHash: names and cells come from the service's own checks, and
/// SipHash over a neighbour search's cells was a tenth of a request's time.
#[derive(Debug, Default)]
pub struct MapFleet {
    robots: DashMap<Arc<str>, (RobotEntry, Cell, Tag), FxBuildHasher>,
    agents: DashMap<Arc<str>, (AgentEntry, Cell), FxBuildHasher>,
    cells: DashMap<Cell, Vec<Member>, FxBuildHasher>,
    /// The largest `radius + speed · ttl` of any entry so far (f64 bits): how far from
    /// its cell an entry's body may reach while it counts.
    reach: AtomicU64,
    /// The largest speed of any entry so far (f64 bits).
    max_speed: AtomicU64,
}

impl MapFleet {
    fn reach(&self) -> f64 {
        f64::from_bits(self.reach.load(Ordering::Relaxed))
    }

    /// The largest speed of any entry so far, m/s.
    pub fn max_speed(&self) -> f64 {
        f64::from_bits(self.max_speed.load(Ordering::Relaxed))
    }

    fn widen(&self, reach: f64, speed: f64) {
        let grow = |cell: &AtomicU64, value: f64| {
            let _ = cell.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |bits| {
                (value > f64::from_bits(bits)).then_some(value.to_bits())
            });
        };
        grow(&self.reach, reach);
        grow(&self.max_speed, speed);
    }

    /// Lists `id` in cell `to` with `tag`, out of cell `from` (where it was listed with
    /// `was`, if anywhere).
    fn move_member(
        &self,
        id: &Arc<str>,
        kind: Kind,
        tag: Tag,
        from: Option<(Cell, Tag)>,
        to: Cell,
    ) {
        match from {
            Some((from, was)) if from == to => {
                if was != tag {
                    if let Some(mut members) = self.cells.get_mut(&to) {
                        let found = members.iter_mut().find(|m| m.kind == kind && m.id == *id);
                        found.into_iter().for_each(|m| m.tag = tag);
                    }
                }
                return;
            }
            Some((from, _)) => self.leave(from, id, kind),
            None => {}
        }
        let member = Member {
            id: id.clone(),
            kind,
            tag,
        };
        self.cells.entry(to).or_default().push(member);
    }

    /// Stores robot `id`'s latest entry, from the batch tagged `tag` or from a request of
    /// its own ([`NO_TAG`]).
    pub fn put_robot(&self, id: &str, entry: RobotEntry, tag: Tag) {
        let pose = entry.model.pose(&entry.state);
        let (centre, radius) = bounding_disc(&entry.shape, pose);
        let cell = cell_of(&centre);
        self.widen(radius + entry.rate * entry.ttl.as_secs_f64(), entry.rate);
        let id: Arc<str> = Arc::from(id);
        let from = self
            .robots
            .insert(id.clone(), (entry, cell, tag))
            .map(|(_, c, was)| (c, was));
        self.move_member(&id, Kind::Robot, tag, from, cell);
    }

    /// Stores agent `id`'s latest sample.
    pub fn put_agent(&self, id: &str, entry: AgentEntry) {
        let (centre, radius) = bounding_disc(&entry.shape, entry.pose);
        let cell = cell_of(&centre);
        self.widen(
            radius + entry.max_speed * entry.ttl.as_secs_f64(),
            entry.max_speed,
        );
        let id: Arc<str> = Arc::from(id);
        let from = self
            .agents
            .insert(id.clone(), (entry, cell))
            .map(|(_, c)| (c, NO_TAG));
        self.move_member(&id, Kind::Agent, NO_TAG, from, cell);
    }

    /// The robots and agents whose bodies may lie within `radius(speed)` of `centre` at
    /// `now` (`speed` the neighbour's; `radius` must grow with it), predicted to `now`,
    /// leaving out the robots `skip(name, tag)` names. Expired entries are dropped on the
    /// way.
    pub fn near(
        &self,
        centre: &Vector2<f64>,
        radius: impl Fn(f64) -> f64,
        now: Instant,
        skip: impl Fn(&str, Tag) -> bool,
    ) -> Vec<Neighbour> {
        let reach = radius(self.max_speed()) + self.reach();
        let (x0, y0) = cell_of(&(centre - Vector2::repeat(reach)));
        let (x1, y1) = cell_of(&(centre + Vector2::repeat(reach)));
        let cells = cells_between((x0, y0), (x1, y1));
        if self.cells.is_empty() {
            return Vec::new();
        }
        // The robots `skip` names are left out before anything is cloned or looked up:
        // in a batch they are most of what is near.
        let mut members: Vec<(Arc<str>, Kind)> = Vec::new();
        let mut take = |id: &Arc<str>, kind: Kind, tag: Tag| {
            if kind == Kind::Agent || !skip(id, tag) {
                members.push((id.clone(), kind));
            }
        };
        if !reach.is_finite() || cells > MAX_CELLS_SEARCHED {
            self.robots
                .iter()
                .for_each(|e| take(e.key(), Kind::Robot, e.2));
            self.agents
                .iter()
                .for_each(|e| take(e.key(), Kind::Agent, NO_TAG));
        } else if cells > self.cells.len() as i64 {
            // Fewer occupied cells than cells in range: visit those.
            for c in self.cells.iter() {
                let (cx, cy) = *c.key();
                if (x0..=x1).contains(&cx) && (y0..=y1).contains(&cy) {
                    c.value().iter().for_each(|m| take(&m.id, m.kind, m.tag));
                }
            }
        } else {
            for cy in y0..=y1 {
                for cx in x0..=x1 {
                    if let Some(m) = self.cells.get(&(cx, cy)) {
                        m.iter().for_each(|m| take(&m.id, m.kind, m.tag));
                    }
                }
            }
        }
        let mut out = Vec::new();
        let mut expired = Vec::new();
        // An entry is predicted only when its stored pose is near enough. Its predicted
        // bounding circle (centre `c`, radius `r`) lies within `|c_b| + r` of its
        // predicted origin (`c_b` the circle's centre in the body frame), and that origin
        // within `rate · age` of the stored one; so the exact test below, with its margin
        // of `2 rate · age`, can pass only if this one does (for an agent, its velocity
        // and margin in place of the rate).
        let may_reach = |origin: Vector2<f64>, shape: &ConvexPolygon, spread: f64, speed| {
            let (cb, r) = shape.bounding_circle();
            (origin - centre).norm() - cb.coords.norm() - r - spread <= radius(speed)
        };
        for (id, kind) in members {
            let found = match kind {
                Kind::Robot => self.robots.get(&id).map(|e| {
                    let e = &e.0;
                    let dt = now.saturating_duration_since(e.at).as_secs_f64();
                    let origin = e.model.pose(&e.state).position();
                    (dt > e.ttl.as_secs_f64()
                        || may_reach(origin, &e.shape, 3.0 * e.rate * dt, e.rate))
                    .then(|| predict_robot(&id, e, now))
                }),
                Kind::Agent => self.agents.get(&id).map(|e| {
                    let e = &e.0;
                    let dt = now.saturating_duration_since(e.at).as_secs_f64();
                    let spread = (e.max_speed + 2.0 * e.velocity.norm()) * dt;
                    (dt > e.ttl.as_secs_f64()
                        || may_reach(e.pose.position(), &e.shape, spread, e.max_speed))
                    .then(|| predict_agent(&id, e, now))
                }),
            };
            match found.flatten() {
                Some(Some(n)) => {
                    let (c, r) = bounding_disc(&n.shape, n.pose);
                    if (c - centre).norm() - r - n.margin <= radius(n.speed) {
                        out.push(n);
                    }
                }
                Some(None) => expired.push((id, kind)),
                None => {}
            }
        }
        for (id, kind) in expired {
            self.forget(&id, kind, now);
        }
        out
    }

    /// Drops `id` if it has expired by `now`.
    fn forget(&self, id: &Arc<str>, kind: Kind, now: Instant) {
        let cell = match kind {
            Kind::Robot => self
                .robots
                .remove_if(id, |_, (e, _, _)| {
                    now.saturating_duration_since(e.at) > e.ttl
                })
                .map(|(_, (_, c, _))| c),
            Kind::Agent => self
                .agents
                .remove_if(id, |_, (e, _)| now.saturating_duration_since(e.at) > e.ttl)
                .map(|(_, (_, c))| c),
        };
        if let Some(c) = cell {
            self.leave(c, id, kind);
        }
    }

    /// Takes `id` out of `cell`, and the cell out of the grid once it is empty.
    fn leave(&self, cell: Cell, id: &Arc<str>, kind: Kind) {
        if let Some(mut members) = self.cells.get_mut(&cell) {
            members.retain(|m| !(m.kind == kind && m.id == *id));
        }
        self.cells.remove_if(&cell, |_, members| members.is_empty());
    }

    /// The live table, for `fleet/{map}`: every entry that has not expired, by name.
    pub fn table(&self, map: &str, now: Instant) -> FleetReply {
        let age = |at: Instant| now.saturating_duration_since(at).as_secs_f64();
        let mut robots: Vec<FleetRobot> = self
            .robots
            .iter()
            .filter(|e| now.saturating_duration_since(e.0.at) <= e.0.ttl)
            .map(|e| FleetRobot {
                id: e.key().to_string(),
                model: e.0.model.name().to_string(),
                state: e.0.state.clone(),
                u: e.0.u.clone(),
                age_s: age(e.0.at),
            })
            .collect();
        let mut agents: Vec<FleetAgent> = self
            .agents
            .iter()
            .filter(|e| now.saturating_duration_since(e.0.at) <= e.0.ttl)
            .map(|e| FleetAgent {
                id: e.key().to_string(),
                pose: [e.0.pose.x, e.0.pose.y, e.0.pose.theta],
                velocity: [e.0.velocity.x, e.0.velocity.y],
                age_s: age(e.0.at),
            })
            .collect();
        robots.sort_by(|a, b| a.id.cmp(&b.id));
        agents.sort_by(|a, b| a.id.cmp(&b.id));
        FleetReply {
            map: map.to_string(),
            robots,
            agents,
        }
    }
}

/// The drift part of a model's position rate at `x` (zero for models whose position
/// moves only by the input).
pub fn drift_velocity(model: Model, x: &[f64]) -> Vector2<f64> {
    match model {
        Model::Unicycle => Vector2::new(x[3] * x[2].cos(), x[3] * x[2].sin()),
        Model::SingleIntegrator | Model::KinematicUnicycle => Vector2::zeros(),
    }
}

fn predict_robot(id: &Arc<str>, e: &RobotEntry, now: Instant) -> Option<Neighbour> {
    let age = now.saturating_duration_since(e.at);
    if age > e.ttl {
        return None;
    }
    let dt = age.as_secs_f64();
    // One RK4 step over the age: its position moves at most `rate · dt` from the entry's
    // (every stage's velocity is within the rate), which is all the margin relies on.
    let state = if dt > 0.0 {
        step(e.model, &e.state, &e.u, dt, 1)
    } else {
        e.state.clone()
    };
    Some(Neighbour {
        id: id.clone(),
        kind: Kind::Robot,
        shape: e.shape.clone(),
        pose: e.model.pose(&state),
        world: None,
        velocity: drift_velocity(e.model, &state),
        margin: 2.0 * e.rate * dt,
        speed: e.rate,
    })
}

fn predict_agent(id: &Arc<str>, e: &AgentEntry, now: Instant) -> Option<Neighbour> {
    let age = now.saturating_duration_since(e.at);
    if age > e.ttl {
        return None;
    }
    let dt = age.as_secs_f64();
    let p = e.pose.position() + e.velocity * dt;
    Some(Neighbour {
        id: id.clone(),
        kind: Kind::Agent,
        shape: e.shape.clone(),
        pose: Pose::new(p.x, p.y, e.pose.theta),
        world: None,
        velocity: e.velocity,
        margin: (e.max_speed + e.velocity.norm()) * dt,
        speed: e.max_speed,
    })
}

/// Every map's fleet.
#[derive(Debug, Default)]
pub struct Fleet {
    maps: DashMap<String, Arc<MapFleet>, FxBuildHasher>,
    /// The keys of [`Fleet::batch_tag`], drawn at start.
    tag_keys: [RandomState; 2],
    /// Agent samples refused (a put has no reply).
    pub bad_agent_samples: AtomicU64,
}

impl Fleet {
    /// Map `map`'s fleet, created on first use.
    pub fn map(&self, map: &str) -> Arc<MapFleet> {
        if let Some(m) = self.maps.get(map) {
            return m.clone();
        }
        self.maps.entry(map.to_string()).or_default().clone()
    }

    /// The [`Tag`] of a batch of robots `names`, in order: SipHash under two secret keys,
    /// never [`NO_TAG`].
    pub fn batch_tag<'a>(&self, names: impl Iterator<Item = &'a str> + Clone) -> Tag {
        let half = |keys: &RandomState| {
            let mut h = keys.build_hasher();
            names.clone().for_each(|n| n.hash(&mut h));
            h.finish()
        };
        let tag = (u128::from(half(&self.tag_keys[0])) << 64) | u128::from(half(&self.tag_keys[1]));
        tag | 1
    }

    /// Forgets a map's fleet (the map was deleted).
    pub fn drop_map(&self, map: &str) {
        self.maps.remove(map);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Arc<ConvexPolygon> {
        Arc::new(ConvexPolygon::rectangle(0.5, 0.5).unwrap())
    }

    fn robot(x: f64, y: f64, vx: f64, at: Instant) -> RobotEntry {
        RobotEntry {
            shape: square(),
            model: Model::SingleIntegrator,
            state: vec![x, y],
            u: vec![vx, 0.0],
            rate: 1.0,
            at,
            ttl: Duration::from_millis(500),
        }
    }

    #[test]
    fn neighbours_are_found_predicted_and_expire() {
        let fleet = MapFleet::default();
        let t0 = Instant::now();
        fleet.put_robot("a", robot(0.0, 0.0, 1.0, t0), NO_TAG);
        fleet.put_robot("far", robot(40.0, 0.0, 0.0, t0), NO_TAG);
        let now = t0 + Duration::from_millis(100);
        let near = fleet.near(&Vector2::new(1.0, 0.0), |_| 1.0, now, |id, _| id == "me");
        assert_eq!(near.len(), 1);
        let a = &near[0];
        assert_eq!(&*a.id, "a");
        // Predicted 0.1 s at 1 m/s, to rounding; margin 2 · 1 m/s · 0.1 s.
        assert!((a.pose.x - 0.1).abs() < 1e-12, "{}", a.pose.x);
        assert!((a.margin - 0.2).abs() < 1e-12);
        assert!(fleet
            .near(&Vector2::new(1.0, 0.0), |_| 1.0, now, |id, _| id == "a")
            .is_empty());
        assert_eq!(fleet.table("m", now).robots.len(), 2);
        // Past the TTL it is gone, from the table too.
        let later = t0 + Duration::from_millis(600);
        assert!(fleet
            .near(&Vector2::new(1.0, 0.0), |_| 1.0, later, |_, _| false)
            .is_empty());
        assert!(fleet.table("m", later).robots.is_empty());
    }

    #[test]
    fn a_robot_that_moves_changes_cells() {
        let fleet = MapFleet::default();
        let t0 = Instant::now();
        fleet.put_robot("a", robot(0.0, 0.0, 0.0, t0), NO_TAG);
        fleet.put_robot("a", robot(30.0, 0.0, 0.0, t0), NO_TAG);
        assert!(fleet
            .near(&Vector2::zeros(), |_| 1.0, t0, |_, _| false)
            .is_empty());
        assert_eq!(
            fleet
                .near(&Vector2::new(30.0, 0.0), |_| 1.0, t0, |_, _| false)
                .len(),
            1
        );
        let members: usize = fleet.cells.iter().map(|c| c.len()).sum();
        assert_eq!(
            (members, fleet.cells.len()),
            (1, 1),
            "the cell left is dropped"
        );
    }

    #[test]
    fn agents_move_at_their_velocity() {
        let fleet = MapFleet::default();
        let t0 = Instant::now();
        fleet.put_agent(
            "p",
            AgentEntry {
                shape: square(),
                pose: Pose::new(0.0, 0.0, 0.0),
                velocity: Vector2::new(0.0, 1.0),
                max_speed: 1.5,
                at: t0,
                ttl: Duration::from_secs(1),
            },
        );
        let n = fleet.near(
            &Vector2::new(0.0, 0.5),
            |_| 0.5,
            t0 + Duration::from_millis(200),
            |_, _| true,
        );
        assert_eq!(n.len(), 1, "agents are not skipped as robots are");
        assert!((n[0].pose.y - 0.2).abs() < 1e-12);
        assert!((n[0].margin - 0.5).abs() < 1e-12);
    }

    /// The cheap test on stored poses leaves out only entries the exact test on predicted
    /// poses would: over random robots (some turning, a shape off its origin) and agents
    /// of random ages, `near` finds exactly the entries that predicting every one finds.
    #[test]
    fn entries_left_unpredicted_are_all_out_of_reach() {
        use rand::{rngs::StdRng, Rng, SeedableRng};
        let mut rng = StdRng::seed_from_u64(11);
        // A triangle whose bounding circle is centred far from its origin.
        let off = Arc::new(
            ConvexPolygon::new(
                &[[0.0, 0.9], [-0.87, -0.5], [0.87, -0.5]].map(|[x, y]| [x, y - 0.85]),
            )
            .unwrap(),
        );
        for round in 0..300 {
            let fleet = MapFleet::default();
            let t0 = Instant::now();
            let now = t0 + Duration::from_millis(400);
            let mut entries = Vec::new();
            for k in 0..60 {
                let at = t0 + Duration::from_millis(rng.gen_range(0..400));
                let (x, y) = (rng.gen_range(-6.0..6.0), rng.gen_range(-6.0..6.0));
                let shape = if k % 2 == 0 { off.clone() } else { square() };
                if k % 3 == 0 {
                    let e = AgentEntry {
                        shape,
                        pose: Pose::new(x, y, rng.gen_range(-3.0..3.0)),
                        velocity: Vector2::new(rng.gen_range(-1.5..1.5), rng.gen_range(-1.5..1.5)),
                        max_speed: rng.gen_range(0.0..2.0),
                        at,
                        ttl: Duration::from_secs(1),
                    };
                    fleet.put_agent(&format!("a{k}"), e.clone());
                    entries.push(predict_agent(&Arc::from(format!("a{k}")), &e, now));
                } else {
                    let e = RobotEntry {
                        shape,
                        model: Model::KinematicUnicycle,
                        state: vec![x, y, rng.gen_range(-3.0..3.0)],
                        u: vec![rng.gen_range(-1.0..1.0), rng.gen_range(-2.0..2.0)],
                        rate: 1.0 + 2.0 * 1.3,
                        at,
                        ttl: Duration::from_secs(1),
                    };
                    fleet.put_robot(&format!("r{k}"), e.clone(), NO_TAG);
                    entries.push(predict_robot(&Arc::from(format!("r{k}")), &e, now));
                }
            }
            let centre = Vector2::new(rng.gen_range(-2.0..2.0), rng.gen_range(-2.0..2.0));
            let radius = |speed: f64| 0.5 + 0.2 * speed;
            let mut want: Vec<String> = entries
                .into_iter()
                .flatten()
                .filter(|n| {
                    let (c, r) = bounding_disc(&n.shape, n.pose);
                    (c - centre).norm() - r - n.margin <= radius(n.speed)
                })
                .map(|n| n.id.to_string())
                .collect();
            let mut got: Vec<String> = fleet
                .near(&centre, radius, now, |_, _| false)
                .into_iter()
                .map(|n| n.id.to_string())
                .collect();
            want.sort();
            got.sort();
            assert!(
                !want.is_empty() || round > 0,
                "the test reaches some entries"
            );
            assert_eq!(got, want, "round {round}");
        }
    }

    /// A batch's tag is its names in order; entries keep the tag of their latest put, so
    /// a robot stored by a request of its own after a batch is no longer skipped as the
    /// batch's.
    #[test]
    fn entries_carry_the_tag_of_their_latest_put() {
        let fleet = Fleet::default();
        let tag = fleet.batch_tag(["a", "b"].into_iter());
        assert_eq!(tag, fleet.batch_tag(["a", "b"].into_iter()));
        assert_ne!(tag, fleet.batch_tag(["b", "a"].into_iter()));
        assert_ne!(tag, fleet.batch_tag(["ab"].into_iter()));
        assert_ne!(tag, NO_TAG);
        let table = MapFleet::default();
        let t0 = Instant::now();
        table.put_robot("a", robot(0.0, 0.0, 0.0, t0), tag);
        table.put_robot("c", robot(0.5, 0.0, 0.0, t0), NO_TAG);
        let seen = |table: &MapFleet| {
            let mut ids: Vec<String> = table
                .near(&Vector2::zeros(), |_| 2.0, t0, |_, t| t == tag)
                .iter()
                .map(|n| n.id.to_string())
                .collect();
            ids.sort();
            ids
        };
        assert_eq!(seen(&table), ["c"]);
        table.put_robot("a", robot(0.1, 0.0, 0.0, t0), NO_TAG);
        assert_eq!(
            seen(&table),
            ["a", "c"],
            "re-put in the same cell, untagged"
        );
        table.put_robot("a", robot(0.1, 0.0, 0.0, t0), tag);
        assert_eq!(seen(&table), ["c"]);
    }
}
