//! What a request may cost and what its reply may weigh, from its counts, checked before
//! any robot is filtered.
//!
//! A hostile batch once passed the older count of vertex pairs: 120 robots with 2 km
//! bodies on a map of 4,096 obstacles took 1.2–7.4 s of CPU and answered 61.8 MB, since
//! every robot gets a barrier, a gradient and QP rows per obstacle in its reach, and the
//! count had left the rows and the reply out. Here a request's work counts every pair
//! that passes the broad phase (each robot's obstacle parts within reach, `Robot::near`,
//! and the neighbours found for it) at what it takes: the pair's signed distance and
//! gradient by its vertices, its barrier and its part of the reply, and the QP by the
//! square of the rows the pairs can add (Seidel's method, which solves the filter's
//! two-variable QP, goes back over the rows before each row that cuts its point off, and
//! the least-violation fallback iterates over them all: both quadratic at worst); and the
//! robot's own share, with the batch's robots the search for its neighbours looks at (a
//! batch stacked on one spot makes that search quadratic). The constants are measured (`cargo run --release -p
//! polycbf-server --example work_cost`, see `docs/benchmarks.md`) at the worst of the
//! cases timed there, in units of about a nanosecond of one core of that machine, so that
//! [`MAX_REQUEST_WORK`] is about 100 ms of one core. A robot may have at most
//! [`MAX_BARRIERS_PER_ROBOT`] pairs, so that the quadratic part stays small.
//!
//! A batch is counted twice: its obstacle pairs and its search's candidates as soon as
//! its robots are resolved and placed (so that a batch far over the budget is refused
//! before its neighbours are searched), then with the neighbours found.
//!
//! The reply's size is bounded from the same counts: each robot's result as the largest
//! reply its barriers (one per pair, named by its obstacle's or neighbour's id) can
//! encode to in the request's encoding with the parts it asked for
//! ([`Format::reply_bound`] and its kin: the list only when asked, the least barrier as
//! the longest of their ids), or as its error. A batch whose bound is over [`MAX_REPLY_BYTES`] is refused before it is filtered.

use std::ops::Add;

use polycbf_core::cbf::CbfOrder;
use polycbf_core::model::Model;
use polycbf_proto::limits::{
    MAX_BARRIERS_PER_ROBOT, MAX_ERROR_MESSAGE_BYTES, MAX_REPLY_BYTES, MAX_REQUEST_WORK,
};
use polycbf_proto::{ErrorBody, ErrorCode, Format};

use super::Robot;
use crate::fleet::{EntryKind, Neighbour};
use crate::store::Map;

/// A robot's own share of a request, work units: decoding its item, resolving it,
/// placing it for its neighbours, finding them, encoding its reply's frame and storing
/// its entry.
pub(crate) const ROBOT_WORK: usize = 12_000;
/// A pair's fixed share, work units: its far-pair test, its barrier, its part of the
/// reply (in JSON, the dearer encoding) and the linear part of its QP rows.
pub(crate) const PAIR_WORK: usize = 1_000;
/// A pair's share per vertex of its two polygons, work units: the signed distance and its
/// gradient (an overlapping pair's depth is one pass over both).
pub(crate) const VERTEX_WORK: usize = 15;
/// A candidate's share, work units: a batch robot that the search for a robot's
/// neighbours looks at (its distance, its gap for the nearest, and the fleet table's
/// look-up of the entry it left the tick before).
pub(crate) const CANDIDATE_WORK: usize = 100;
/// The QP's share, work units per square of its rows: Seidel's method at its worst, and
/// the least-violation fallback's iterations, grow with the rows times the rows.
pub(crate) const ROW_PAIR_WORK: usize = 3;

/// The most robots of a batch one joint QP takes ([`polycbf_core::joint`]); a pair that
/// would link more keeps its split.
pub(crate) const JOINT_MEMBERS: usize = 16;
/// A robot's share of its batch's joint QP, work units: a component of `m` members costs
/// about `1,400 m²` (single integrators in a line, the exact method), so at most
/// `1,500 · JOINT_MEMBERS` a member.
pub(crate) const JOINT_MEMBER_WORK: usize = 1_500 * JOINT_MEMBERS;

/// What a request asks for: its pairs, and their work.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Work {
    /// Work units, about a nanosecond of one core each.
    pub units: usize,
    /// Pairs within its robots' reach, neighbour slots included.
    pub pairs: usize,
}

impl Add for Work {
    type Output = Work;
    fn add(self, other: Work) -> Work {
        Work {
            units: self.units.saturating_add(other.units),
            pairs: self.pairs.saturating_add(other.pairs),
        }
    }
}

impl Robot {
    /// The most QP rows one of its pairs adds: the pair's own barrier and, for a model
    /// that turns, the two support barriers at sd's kink; under the high-order CBF each
    /// with its turn row. An agent's pair adds its held-still barrier too, so counts
    /// twice (see [`Self::work`]).
    fn rows_per_pair(&self) -> usize {
        let barriers = if self.model == Model::SingleIntegrator {
            1
        } else {
            3
        };
        match self.params.order {
            CbfOrder::FirstOrder => barriers,
            CbfOrder::HighOrder { .. } => 2 * barriers,
        }
    }

    /// What its filter may cost among `neighbours`, found among `candidates` of its
    /// batch: a pair with every obstacle part within its reach and with each neighbour,
    /// by their vertices, and its QP, by the square of the rows they can add.
    pub(super) fn work<'n>(
        &self,
        map: &Map,
        neighbours: impl ExactSizeIterator<Item = &'n Neighbour>,
        candidates: usize,
    ) -> Work {
        let own = self.shape.len();
        let pair = |other: usize| PAIR_WORK + VERTEX_WORK * (own + other);
        let obstacles: usize = self
            .near
            .iter()
            .map(|&i| pair(map.obstacles[i].len()))
            .sum();
        let pairs = self.near.len() + neighbours.len();
        let (mut movers, mut agents) = (0, 0);
        for n in neighbours {
            movers += pair(n.shape.len());
            agents += usize::from(n.kind == EntryKind::Agent);
        }
        let rows = (pairs + agents).saturating_mul(self.rows_per_pair());
        Work {
            units: (ROBOT_WORK + obstacles + movers)
                .saturating_add(CANDIDATE_WORK.saturating_mul(candidates))
                .saturating_add(ROW_PAIR_WORK.saturating_mul(rows.saturating_mul(rows))),
            pairs,
        }
    }

    /// Refuses a robot whose pairs, the obstacle parts within its reach and its
    /// `neighbours`, are more than [`MAX_BARRIERS_PER_ROBOT`].
    pub(super) fn within_barrier_limit(&self, neighbours: usize) -> Result<(), ErrorBody> {
        let pairs = self.near.len() + neighbours;
        if pairs <= MAX_BARRIERS_PER_ROBOT {
            return Ok(());
        }
        Err(ErrorBody::new(
            ErrorCode::LimitExceeded,
            format!(
                "{} obstacle parts and {neighbours} robots or agents are within the robot's \
                 reach, {pairs} barriers over the limit of {MAX_BARRIERS_PER_ROBOT}: a smaller \
                 body, lower speeds or a larger gamma bring fewer within reach",
                self.near.len()
            ),
        ))
    }

    /// An upper bound on the bytes of its reply in `format`, with the parts it asked for:
    /// a barrier for every obstacle part within its reach and for each neighbour of
    /// `neighbours` (their ids), and a least barrier of the longest of those ids.
    pub(super) fn reply_bound<'a>(
        &self,
        map: &Map,
        neighbours: impl ExactSizeIterator<Item = &'a str>,
        format: Format,
    ) -> usize {
        let (state, input) = (self.model.state_dim(), self.model.input_dim());
        let point = usize::from(map.state.dimension);
        let count = self.near.len() + neighbours.len();
        let (mut least, mut barriers, mut holders) = (0, 0, 0);
        let mut add = |id: &str| {
            holders += format.holder_bound(id);
            if self.reply.least {
                least = least.max(format.least_bound(id));
            }
            if self.reply.barriers {
                barriers += format.barrier_bound(point, state, input, id);
            }
        };
        (self.near.iter()).for_each(|&k| add(&map.state.obstacles[k].id));
        neighbours.for_each(&mut add);
        let listed = if self.reply.barriers { count } else { 0 };
        format.reply_bound(input, listed, count) + least + barriers + holders
    }
}

/// An upper bound on what robot `robot`'s result adds to a batch reply in `format`:
/// its reply of at most `reply` bytes, or, refused, `refused` exactly; either way no less
/// than an error met while filtering, whose message is cut to
/// [`MAX_ERROR_MESSAGE_BYTES`].
pub(super) fn result_bound(
    format: Format,
    robot: &str,
    outcome: Result<usize, &ErrorBody>,
) -> usize {
    let answered = match outcome {
        Ok(reply) => format.ok_result_bound(robot, reply),
        Err(refused) => format.error_result_len(robot, refused),
    };
    answered.max(format.error_result_bound(robot, MAX_ERROR_MESSAGE_BYTES))
}

/// Refuses `work` over [`MAX_REQUEST_WORK`], naming both numbers.
pub(super) fn within_budget(what: &str, work: Work) -> Result<(), ErrorBody> {
    if work.units <= MAX_REQUEST_WORK {
        return Ok(());
    }
    Err(ErrorBody::new(
        ErrorCode::LimitExceeded,
        format!(
            "{what} asks for {} work units (about {:.0} ms of one core, for {} pairs of a robot \
             and an obstacle part or neighbour within its reach), over the limit of \
             {MAX_REQUEST_WORK}: split it, or give the robots fewer or smaller obstacles nearby",
            work.units,
            work.units as f64 * 1e-6,
            work.pairs,
        ),
    ))
}

/// Refuses a reply that may encode to more than [`MAX_REPLY_BYTES`], naming both numbers.
pub(super) fn within_reply_limit(what: &str, bound: usize) -> Result<(), ErrorBody> {
    if bound <= MAX_REPLY_BYTES {
        return Ok(());
    }
    Err(ErrorBody::new(
        ErrorCode::LimitExceeded,
        format!(
            "{what} may be up to {bound} bytes (a barrier per robot and obstacle part or \
             neighbour within its reach), over the limit of {MAX_REPLY_BYTES}: split it, or \
             ask in postcard"
        ),
    ))
}

#[cfg(test)]
mod tests {
    use std::time::Instant;

    use polycbf_proto::limits::{MAX_NAME_LEN, MAX_VECTOR, MAX_VERTICES};
    use polycbf_proto::{
        BatchItem, BatchRequest, FilterRequest, MapLimits, MapUpdate, ObstacleSpec, Order,
        ParamsPatch, ReplyParts, ShapeRef,
    };
    use proptest::prelude::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::fleet::Fleet;
    use crate::service::batch::batch;
    use crate::store::MapStore;

    /// A name of `1..=max` characters of a key's.
    fn name(rng: &mut StdRng, max: usize) -> String {
        const CHARS: &[u8] = b"abcXYZ019_.-";
        let len = rng.gen_range(1..=max);
        (0..len)
            .map(|_| CHARS[rng.gen_range(0..CHARS.len())] as char)
            .collect()
    }

    /// A regular polygon of `n` vertices and radius `r` about `(x, y)`, turned by `t`.
    fn gon(n: usize, r: f64, (x, y): (f64, f64), t: f64) -> Vec<[f64; 2]> {
        (0..n)
            .map(|k| {
                let a = t + std::f64::consts::TAU * k as f64 / n as f64;
                [x + r * a.cos(), y + r * a.sin()]
            })
            .collect()
    }

    /// A random map: up to 80 obstacle parts of 3 to 64 vertices in a 24 m square, ids of
    /// up to 128 characters, a shape `s` of up to 64 vertices.
    fn map_update(rng: &mut StdRng) -> MapUpdate {
        let obstacles = (0..rng.gen_range(0..80))
            .map(|k| ObstacleSpec {
                id: format!("{k}{}", name(rng, MAX_NAME_LEN - 4)),
                vertices: gon(
                    rng.gen_range(3..=MAX_VERTICES),
                    rng.gen_range(0.1..1.5),
                    (rng.gen_range(0.0..24.0), rng.gen_range(0.0..24.0)),
                    rng.gen_range(0.0..6.0),
                )
                .into(),
            })
            .collect();
        let shape = gon(rng.gen_range(3..=MAX_VERTICES), 0.4, (0.0, 0.0), 0.0);
        MapUpdate {
            obstacles: Some(obstacles),
            shapes: Some([("s".to_string(), shape.into())].into()),
            limits: Some(MapLimits::default()),
            ..MapUpdate::default()
        }
    }

    /// A random batch on that map: some robots that fail to resolve, some that see no
    /// peers, every model, inline and named shapes, every selection of reply parts, now
    /// and then a deadline too short for any robot.
    fn batch_request(rng: &mut StdRng, prefix: &str) -> BatchRequest {
        let robots = (0..rng.gen_range(1..48))
            .map(|k| {
                let model = ["single_integrator", "kinematic_unicycle", "unicycle"][k % 3];
                let (x, y) = (rng.gen_range(-2.0..26.0), rng.gen_range(-2.0..26.0));
                let mut state = match model {
                    "single_integrator" => vec![x, y],
                    "kinematic_unicycle" => vec![x, y, rng.gen_range(-3.0..3.0)],
                    _ => vec![x, y, rng.gen_range(-3.0..3.0), rng.gen_range(-1.0..1.0)],
                };
                let shape = match rng.gen_range(0..5) {
                    0 => ShapeRef::Named("s".into()),
                    1 => ShapeRef::Named(name(rng, 100)),
                    _ => ShapeRef::Vertices(
                        gon(
                            rng.gen_range(3..=MAX_VERTICES),
                            rng.gen_range(0.2..3.0),
                            (0.0, 0.0),
                            0.0,
                        )
                        .into(),
                    ),
                };
                if rng.gen_range(0..20) == 0 {
                    state.push(0.0);
                }
                let params = ParamsPatch {
                    gamma: Some(rng.gen_range(0.05..4.0)),
                    peers: Some(rng.gen_range(0..4) != 0),
                    order: (model != "unicycle" && rng.gen_range(0..3) == 0).then_some(
                        Order::High {
                            alpha1: rng.gen_range(0.5..3.0),
                            alpha2: rng.gen_range(0.5..3.0),
                        },
                    ),
                    ..ParamsPatch::default()
                };
                BatchItem {
                    robot: format!("{prefix}{k}{}", name(rng, MAX_NAME_LEN - 8)),
                    request: FilterRequest {
                        shape,
                        model: model.into(),
                        state,
                        u_nom: vec![rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)],
                        params: Some(params),
                        reply: match rng.gen_range(0..5) {
                            0 => None,
                            1 => Some(ReplyParts::NONE.names()),
                            2 => Some(ReplyParts::LEAST.names()),
                            3 => Some(vec!["barriers".into()]),
                            _ => Some(ReplyParts::FULL.names()),
                        },
                    },
                }
            })
            .collect();
        BatchRequest {
            robots,
            deadline_ms: (rng.gen_range(0..8) == 0).then_some(1e-6),
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

        /// Over random maps and batches, in both encodings, a batch's reply is never
        /// larger than the bound it was held to, peers met in the fleet table included
        /// (a second batch meets the first's robots there).
        #[test]
        fn the_reply_bound_bounds_the_reply(seed in any::<u64>()) {
            let mut rng = StdRng::seed_from_u64(seed);
            let dir = tempfile::tempdir().unwrap();
            let store = MapStore::open(dir.path()).unwrap();
            store.apply("m", map_update(&mut rng)).unwrap();
            let fleet = Fleet::default();
            let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
            for round in ["a", "b"] {
                let request = batch_request(&mut rng, round);
                for format in [Format::Json, Format::Postcard] {
                    let payload = format.encode(&request);
                    let (reply, bound) =
                        batch(&store, &fleet, &pool, "m", format, &payload, Instant::now())
                            .unwrap();
                    prop_assert!(
                        reply.len() <= bound,
                        "{format:?}: {} bytes over the bound of {bound}",
                        reply.len()
                    );
                }
            }
        }
    }

    /// The same batch held to the bound of the lean reply (a batch item's default) and of
    /// the full one, in both encodings: the lean bound is the smaller by far, and each
    /// bounds its reply.
    #[test]
    fn a_lean_batch_is_held_to_a_smaller_bound() {
        let dir = tempfile::tempdir().unwrap();
        let store = MapStore::open(dir.path()).unwrap();
        let obstacles = (0..36)
            .map(|k| ObstacleSpec {
                id: format!("shelf-{k}"),
                vertices: gon(6, 0.4, ((k % 6) as f64 * 2.0, (k / 6) as f64 * 2.0), 0.3).into(),
            })
            .collect();
        let update = MapUpdate {
            obstacles: Some(obstacles),
            ..MapUpdate::default()
        };
        store.apply("m", update).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let request = |reply: Option<ReplyParts>| BatchRequest {
            robots: (0..40)
                .map(|k| BatchItem {
                    robot: format!("r{k}"),
                    request: FilterRequest {
                        shape: ShapeRef::Vertices(gon(3, 0.2, (0.0, 0.0), 0.0).into()),
                        model: "single_integrator".into(),
                        state: vec![1.0 + 0.25 * k as f64, 1.0 + 0.2 * k as f64],
                        u_nom: vec![0.5, 0.5],
                        params: None,
                        reply: reply.map(ReplyParts::names),
                    },
                })
                .collect(),
            deadline_ms: None,
        };
        for format in [Format::Json, Format::Postcard] {
            let mut bounds = Vec::new();
            for reply in [None, Some(ReplyParts::FULL)] {
                let payload = format.encode(&request(reply));
                let (bytes, bound) = batch(
                    &store,
                    &Fleet::default(),
                    &pool,
                    "m",
                    format,
                    &payload,
                    Instant::now(),
                )
                .unwrap();
                assert!(
                    bytes.len() <= bound,
                    "{format:?} {reply:?}: {} > {bound}",
                    bytes.len()
                );
                bounds.push(bound);
            }
            let (lean, full) = (bounds[0], bounds[1]);
            assert!(lean * 3 < full, "{format:?}: lean {lean}, full {full}");
        }
    }

    /// One robot's reply is bounded far below [`MAX_REPLY_BYTES`] by
    /// [`MAX_BARRIERS_PER_ROBOT`], the longest ids and the largest state: a single filter
    /// needs no check of its own.
    #[test]
    fn one_robot_cannot_reach_the_reply_limit() {
        let id = "x".repeat(MAX_NAME_LEN);
        let state = Model::ALL.iter().map(|m| m.state_dim()).max().unwrap();
        assert!(state <= MAX_VECTOR);
        let input = Model::INPUT_DIM;
        let largest =
            Format::Json.reply_bound(input, MAX_BARRIERS_PER_ROBOT, MAX_BARRIERS_PER_ROBOT)
                + MAX_BARRIERS_PER_ROBOT
                    * (Format::Json.barrier_bound(3, state, input, &id)
                        + Format::Json.holder_bound(&id));
        assert!(largest * 8 < MAX_REPLY_BYTES, "{largest}");
    }
}
