//! Barriers against bodies that move: peer robots that filter their own input, and agents
//! that do not.
//!
//! # The barrier and its derivatives
//!
//! A [`Mover`] `M` is a convex polygon in its body frame at pose `q_m`, its position moving
//! at `v_m` under its drift. Robot part `R_i` at `q_i` keeps
//! `h = sd(R_i(q_i), M(q_m)) − clearance >= 0`, with the mover's `clearance` in place of
//! `d_safe`. Placed at `q_m`, `M` is an obstacle polygon, so `sd`, `n = ∂sd/∂p_i` (from `M`
//! towards the robot), `∂sd/∂θ_i` and `∂n/∂q_i` are the robot–obstacle ones (see
//! [`crate::distance::signed_distance_posed`] for the other side). Translating both bodies
//! together changes nothing, so `∂sd/∂p_m = −n` and `∂n/∂p_m = −∂n/∂p_i`.
//!
//! Assumptions: a peer cooperates (it imposes its own share of every shared constraint) and
//! both states are current; an agent moves at constant velocity and does not turn, so its
//! `θ_m` does not enter. Whatever the states' age or an agent's turning add is the
//! caller's margin, already in `clearance`.
//!
//! # First order
//!
//! With both robots' inputs, `ḣ = ∂h/∂x_i (f_i + g_i u_i) + ∂h/∂x_j (f_j + g_j u_j)`.
//!
//! * **Peer** (shared): robot `i` imposes `∂h/∂x_i (f_i + g_i u_i) >= σ (ε − γ h)` with its
//!   share `σ` ([`Mover::share`]), and robot `j` the same on its side with `1 − σ`. Summed,
//!   when both hold, `ḣ >= (σ + 1 − σ)(ε − γ h)`, so `ḣ + γ h >= ε`: the pair's condition,
//!   for any `σ` in `[0, 1]`. `σ = ½` is the reciprocal half split. A robot of share 0
//!   may not close in at all (`ḣ_i >= 0` where `h > 0`): it yields, and its peer may
//!   approach as if it stood still. Inside (`h < 0`) the same split shares the way out:
//!   the larger share backs off faster. Each robot accounts for its own drift: the
//!   mover's velocity does not enter.
//! * **Agent** (the whole constraint, known drift): `ḣ = ∂h/∂x_i ẋ_i − n · v_a`, so the row
//!   is `∂h/∂x_i (f_i + g_i u) − n · v_a >= ε − γ h`.
//!
//! # High order
//!
//! `ψ1 = ḣ_drift + α1 h` takes the pair's whole drift: `ψ1 = ∇_i h · f_i − n · v_m + α1 h`,
//! for peers and agents alike. For a peer, `v_m = f_j^p(x_j)`, and `ψ1` is the same function
//! of the joint state seen from either side (`∇_j h · f_j = −n · f_j^p`: no drift turns `θ`).
//! Its gradient over the robot's state is the obstacle's with the robot's drift replaced by
//! the relative one in the Hessian term:
//! `∂ψ1/∂x_i = (∂f_i/∂x_i)ᵀ ∇_i h + (∂n/∂x_i)ᵀ (f_i^p − v_m) + α1 ∇_i h`.
//!
//! * **Peer**: `∂ψ1/∂x_i (f_i + g_i u) >= σ (ε − α2 ψ1)`, and the turn row (see
//!   [`Barrier::turn`]) `L_g h u >= σ min(0, ε / α2 − ψ1)`. Since `ψ1` is the same on both
//!   sides, the shares `σ` and `1 − σ` sum as in the first order: with both rows held,
//!   `ψ̇1 + α2 ψ1 >= ε` and `ḣ + α1 h >= min(ψ1, ε / α2)`.
//! * **Agent**: `ψ̇1 = ∂ψ1/∂x_i ẋ_i + ∂ψ1/∂p_a · v_a` (`v_a` is constant), with
//!   `∂ψ1/∂p_a · v_a = −(f_i^p − v_a)ᵀ (∂n/∂p_i) v_a − α1 n · v_a`, so the row is
//!   `∂ψ1/∂x_i (f_i + g_i u) + ∂ψ1/∂p_a · v_a >= ε − α2 ψ1`, and the turn row
//!   `L_g h u >= min(0, ε / α2 − ψ1)`.
//!
//! # People first: the agent held still
//!
//! An agent may walk at the robot faster than the robot can get away. Its rows above then
//! ask more than any input in the bounds gives, and the least violation of every row can
//! leave the robot closing in on the person, or trading that contact for one with a
//! shelf. So an agent's pair has a second barrier, *held still*
//! ([`Barrier::agent_held_still`], `support` [`HELD_STILL`], so that a reply lists the
//! agent once under `Against::Agent(k)`): the obstacle's rows with the agent where it is
//! now (`v_a = 0`), capped at what *stopping* gives where they or the predicted rows ask
//! more, or the pair is within its clearance (`h < 0`). Stopping is `u_s`, the input in
//! the bounds that brings the robot to rest soonest without turning: `u_s = 0` for the
//! single integrator and the kinematic unicycle, whose inputs are velocities; `ω = 0` and
//! `a = a_s`, full braking against `v`, for the unicycle (`a_s = 0` at rest).
//!
//! * **First order**: `∂h/∂x_i (f_i + g_i u) >= ε − γ h`, capped `L_g h u >= L_g h u_s`,
//!   which with no drift is `ḣ_own >= 0`: the robot's own motion does not close in on the
//!   agent as it stands. Every contact (`sd < 0`) is within the clearance, so a robot
//!   touching an agent is at rest or moves away from it.
//! * **High order** (the unicycle, `e` its heading): `ψ1_own = L_f h + α1 h`, the robot's
//!   drift alone, and `∂ψ1_own/∂x (f + g u) >= ε − α2 ψ1_own`; capped, the row keeps its
//!   acceleration's part alone, `(n · e) a >= (n · e) a_s` (`∂ψ1/∂a = ∂ψ1/∂v = n · e`):
//!   while its speed carries it towards the agent it brakes at full, at rest it may not
//!   set off towards it, moving away it may brake. The turn row is the stricter of the
//!   held-still and the predicted one, `L_g h u >= min(0, ε / α2 − min(ψ1_own, ψ1))`,
//!   met by not turning. Within the clearance `ḣ_own = v n · e + ∂sd/∂θ ω`: where
//!   `ψ1_own >= ε / α2` the turn row gives `ḣ_own >= ε / α2 − α1 h > 0`; elsewhere it
//!   gives `∂sd/∂θ ω >= 0`, so `ḣ_own >= v n · e`, and where `v n · e < 0` the capped row
//!   brakes at full. So a unicycle touching an agent moves away, is at rest, or closes in
//!   by its speed alone, braking at full, its turn not closing in; once at rest it stays
//!   within one tick of full braking of it (`|a|max Δt`: full braking may overshoot rest
//!   by that much before the next tick).
//!
//! Stopping meets every held-still row. The filter ([`crate::controller`]) solves with
//! every row, so that a robot flees while it can afford the prediction; where that
//! conflicts and some row takes an agent's predicted motion ([`Barrier::predicts_agent`]),
//! it solves once more without those rows, the held-still rows kept. That is feasible
//! wherever the obstacles' and peers' rows let the robot stop (first order: where each
//! of their `h >= ε / γ`): a conflict is resolved by stopping, not by fleeing through
//! other barriers.
//!
//! # Which mover pairs are left out
//!
//! A first-order pair is skipped only when its row holds for every input in the bounds.
//! With `|∂sd/∂p| = 1` and `|∂sd/∂θ| <= r` (the part's radius), the row's left side is at
//! least `−(|p'|max + r |θ'|max)`; so a peer's row of share `σ > 0` holds once
//! `σ γ (lb − clearance) > |p'|max + r |θ'|max + σ ε` (a share of 0 is never skipped), and an
//! agent's once
//! `γ (lb − clearance) > |p'|max + r |θ'|max + ε + |v_a|`, for `lb` a lower bound of sd.
//! There the held-still row holds too: no row asks more than stopping gives (each holds
//! at every input) and `h > 0`, so it is the obstacle's, whose threshold is the agent's
//! less `|v_a|`. A held-still barrier is left out wherever its rows hold for every input
//! in the bounds. High-order mover pairs are never skipped: the obstacle's bound on
//! `ψ1' + α2 ψ1` holds for a fixed obstacle only. Support barriers at the kink
//! ([`Barrier::support`]) follow as for obstacles, with the same split or whole rows, and
//! are left out only where their rows hold for every input in the bounds.

use nalgebra::Vector2;

use super::barrier::{Against, Other, StateTerms};
use super::barrier::{Barrier, BarrierError};
use super::cull::{holds_in_box, provably_far};
use super::pair::PairSd;
use super::params::{CbfOrder, CbfParams, CheckedParams};
use super::support::{neighbouring_supports, push_support_barriers, Outline};
use crate::model::Model;
use crate::polygon::ConvexPolygon;
use crate::pose::{PlacedRobot, Pose};

/// Whether a mover filters its own input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MoverKind {
    /// Another robot that the same filter runs for: cooperative, the constraint is shared.
    Peer,
    /// A body that is not filtered (a person, a robot of another fleet): the robot carries
    /// the whole constraint.
    Agent,
}

/// Another body the robot must keep off. A body of several convex parts is one mover a
/// part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mover<'a> {
    /// Its shape, body frame (or already in the world, with the identity pose).
    pub shape: &'a ConvexPolygon,
    /// Its current (predicted) pose.
    pub pose: Pose,
    /// The rate of its position under its drift, world frame, m/s: for a peer its
    /// model's `f(x_j)` position part ([`Model::position_drift`], zero for kinematic
    /// models); for an agent its measured velocity.
    pub velocity: Vector2<f64>,
    /// The pair's `d_safe >= 0`, metres, staleness margin included.
    pub clearance: f64,
    /// Peer or agent.
    pub kind: MoverKind,
    /// A peer's share `σ` of the pair's constraint, in `[0, 1]`: what this robot carries,
    /// the peer carrying `1 − σ` on its side ([`HALF`](super::share::HALF) splits it
    /// evenly; see [`super::share`] for the priority rule). An agent's constraint is always
    /// carried whole: its share is checked like every field, but not read.
    pub share: f64,
}

impl<'a> Mover<'a> {
    /// Checks that every number is finite and the clearance is not negative.
    pub(crate) fn check(&self, index: usize) -> Result<(), BarrierError> {
        let bad = |field, value, rule| BarrierError::Mover {
            index,
            field,
            value,
            rule,
        };
        let finite = [
            ("pose.x", self.pose.x),
            ("pose.y", self.pose.y),
            ("pose.theta", self.pose.theta),
            ("velocity.x", self.velocity.x),
            ("velocity.y", self.velocity.y),
            ("clearance", self.clearance),
            ("share", self.share),
        ];
        if let Some(&(field, value)) = finite.iter().find(|(_, v)| !v.is_finite()) {
            return Err(bad(field, value, "must be finite"));
        }
        if self.clearance < 0.0 {
            return Err(bad("clearance", self.clearance, "must be >= 0"));
        }
        if !(0.0..=1.0).contains(&self.share) {
            return Err(bad("share", self.share, "must be in [0, 1]"));
        }
        let coordinates = self.shape.vertices().iter().flat_map(|v| [v.x, v.y]);
        if let Some(value) = coordinates.into_iter().find(|v| !v.is_finite()) {
            return Err(bad("shape", value, "must be finite"));
        }
        Ok(())
    }

    fn other(&self, index: usize) -> Other {
        Other {
            against: match self.kind {
                MoverKind::Peer => Against::Peer(index),
                MoverKind::Agent => Against::Agent(index),
            },
            clearance: self.clearance,
            velocity: self.velocity,
            share: self.share,
        }
    }
}

/// What one robot keeps off at a tick: obstacles fixed in the world, and movers.
#[derive(Debug, Clone, Copy, Default)]
pub struct Scene<'a> {
    /// Obstacle parts, world frame.
    pub obstacles: &'a [ConvexPolygon],
    /// The obstacles to consider, by index (each once), from a broad phase; `None` for all.
    /// The far-pair skip applies to these as to all.
    pub near: Option<&'a [usize]>,
    /// Other bodies that move.
    pub movers: &'a [Mover<'a>],
    /// What is known already of the movers' pairs with the robot, by mover index: a pair
    /// evaluated once for both robots of it ([`PairSd::swapped`]), `None` where the pair
    /// is to be evaluated here. Empty, or one entry a mover for a robot of one part.
    pub known: &'a [Option<PairSd>],
}

impl<'a> Scene<'a> {
    /// Every obstacle of `obstacles` and no movers.
    pub fn obstacles(obstacles: &'a [ConvexPolygon]) -> Self {
        Self {
            obstacles,
            near: None,
            movers: &[],
            known: &[],
        }
    }

    /// Checks the candidate indices and the movers.
    pub(crate) fn check(&self) -> Result<(), BarrierError> {
        let count = self.obstacles.len();
        if let Some(&index) = self.near.unwrap_or_default().iter().find(|&&k| k >= count) {
            return Err(BarrierError::UnknownObstacle { index, count });
        }
        for (index, m) in self.movers.iter().enumerate() {
            m.check(index)?;
        }
        if !self.known.is_empty() && self.known.len() != self.movers.len() {
            return Err(BarrierError::KnownPairs {
                known: self.known.len(),
                movers: self.movers.len(),
            });
        }
        Ok(())
    }

    /// How many obstacles are considered.
    pub(crate) fn candidate_count(&self) -> usize {
        self.near.map_or(self.obstacles.len(), <[usize]>::len)
    }

    /// The index of the `k`-th obstacle considered.
    #[inline]
    pub(crate) fn candidate(&self, k: usize) -> usize {
        self.near.map_or(k, |near| near[k])
    }
}

/// The far-pair test of a first-order mover pair, lever `r` (see the module doc): true
/// when a pair whose sd is at least `lb` holds for every input in the bounds.
fn mover_far_test(
    params: &CbfParams,
    mover: &Mover<'_>,
    (p_rate, theta_rate): (f64, f64),
    r: f64,
) -> impl Fn(f64) -> bool {
    let reach = p_rate + r * theta_rate;
    let horizon = match mover.kind {
        MoverKind::Peer if mover.share > 0.0 => {
            (reach / mover.share + params.epsilon) / params.gamma
        }
        MoverKind::Peer => f64::INFINITY,
        MoverKind::Agent => (reach + params.epsilon + mover.velocity.norm()) / params.gamma,
    };
    let first = params.order == CbfOrder::FirstOrder;
    let clearance = mover.clearance;
    move |lb: f64| first && lb - clearance > horizon
}

/// The far-pair skip of one robot part against the movers it meets (first-order CBFs
/// only), set up once for all of them: the test the filter applies to a mover's pair
/// before it evaluates it. A pair evaluated ahead for both robots of it
/// ([`Scene::known`]) is not needed where both would leave it out.
#[derive(Debug, Clone, Copy)]
pub struct MoverSkip<'p> {
    params: &'p CbfParams,
    /// The part's `(|p'|max, |θ'|max)` under the input bounds.
    rates: (f64, f64),
    /// The part's bounding circle, world.
    centre: Vector2<f64>,
    radius: f64,
    /// The part's radius about the robot's origin.
    lever: f64,
}

impl<'p> MoverSkip<'p> {
    /// The skip of a robot of one part at state `x` of `params`' model, its bounding
    /// circle in the world `circle` and its radius about its origin `lever`.
    pub fn new(
        x: &[f64],
        params: &'p CheckedParams,
        (centre, radius): (Vector2<f64>, f64),
        lever: f64,
    ) -> Self {
        let (u_min, u_max) = params.input_bounds();
        Self {
            params,
            rates: params.model().pose_rate_bound(x, u_min, u_max),
            centre,
            radius,
            lever,
        }
    }

    /// Whether the part's pair with `mover` is left out as provably far: its constraint
    /// holds for every input in the bounds. A mover at the identity pose is read as the
    /// polygon it is.
    pub fn leaves_out(&self, mover: &Mover<'_>) -> bool {
        if mover.pose == Pose::default() {
            self.leaves_out_from(mover, mover.shape)
        } else {
            self.leaves_out_from(mover, &PlacedRobot::unlisted(mover.shape, mover.pose))
        }
    }

    /// [`Self::leaves_out`] with the mover placed already, `body`: a filter that goes on
    /// to evaluate the pair places it once. `body` is read only for a mover away from the
    /// identity pose, so that both give the same answer.
    fn leaves_out_placed(&self, mover: &Mover<'_>, body: &PlacedRobot<'_>) -> bool {
        if mover.pose == Pose::default() {
            self.leaves_out_from(mover, mover.shape)
        } else {
            self.leaves_out_from(mover, body)
        }
    }

    fn leaves_out_from(&self, mover: &Mover<'_>, outline: &impl Outline) -> bool {
        let skip = mover_far_test(self.params, mover, self.rates, self.lever);
        let circle = (&self.centre, self.radius);
        self.params.skip_far && provably_far(&skip, circle, outline, self.params.geometry)
    }
}

/// Appends the barriers of robot part `part` (`placed` at its pose) against every mover.
/// Each pair is evaluated from the mover's side, the mover placed at its pose against the
/// part as a polygon in the world, and read off for the robot ([`PairSd::swapped`]): the
/// part is placed in the world once for every mover (and only if some pair is not
/// known), and no mover is placed. `known[k]`, where given, is mover `k`'s pair with this
/// part already evaluated, seen from the robot.
pub(crate) fn push_mover_barriers(
    out: &mut Vec<Barrier>,
    at: &StateTerms,
    x: &[f64],
    params: &CbfParams,
    (part, placed): (usize, &PlacedRobot<'_>),
    movers: &[Mover<'_>],
    known: &[Option<PairSd>],
) -> Result<(), BarrierError> {
    let model = at.model;
    let (u_min, u_max) = params.bounds(model);
    let rates = model.pose_rate_bound(x, u_min, u_max);
    let shape = placed.shape;
    let (centre, radius) = placed.bounding_circle();
    let lever = shape.radius();
    let far = MoverSkip {
        params,
        rates,
        centre,
        radius,
        lever,
    };
    let mut world: Option<ConvexPolygon> = None;
    for (index, mover) in movers.iter().enumerate() {
        let body = PlacedRobot::unlisted(mover.shape, mover.pose);
        if far.leaves_out_placed(mover, &body) {
            continue;
        }
        let skip = mover_far_test(params, mover, rates, lever);
        let known = known.get(index).copied().flatten();
        let other = mover.other(index);
        let pair = match known {
            Some(pair) => pair,
            None => {
                let pose = placed.pose;
                let world =
                    world.get_or_insert_with(|| shape.transformed(pose.position(), pose.theta));
                PairSd::at(&body, world, params.geometry)?.swapped(mover.pose, pose)
            }
        };
        let predicted = Barrier::new(at, params, part, &other, None, &pair);
        let still = (mover.kind == MoverKind::Agent)
            .then(|| held_still_barrier(at, params, x, part, &other, &pair, &predicted))
            .filter(|still| !holds_in_box(still, u_min, u_max));
        out.push(predicted);
        out.extend(still);
        let facet = pair
            .facet
            .filter(|_| model != Model::SingleIntegrator && !skip(pair.sd));
        if let Some(facet) = facet {
            let supports = neighbouring_supports(placed, &body, facet);
            let far = |lever: f64, sd: f64| mover_far_test(params, mover, rates, lever)(sd);
            push_support_barriers(out, at, params, part, &other, far, supports);
        }
    }
    Ok(())
}

/// [`Barrier::support`] of an agent's held-still barrier (see the module doc): no vertex
/// has this index.
pub const HELD_STILL: usize = usize::MAX;

impl Barrier {
    /// Whether this is an agent pair's held-still barrier (see the module doc): its rows
    /// are met by stopping, and the filter keeps them whatever the agent's predicted
    /// motion asks.
    pub fn agent_held_still(&self) -> bool {
        matches!(self.against, Against::Agent(_)) && self.support == Some(HELD_STILL)
    }

    /// Whether this barrier's rows take an agent's predicted motion: an agent pair's own
    /// barrier and its support barriers, which the filter drops where they conflict (see
    /// the module doc).
    pub fn predicts_agent(&self) -> bool {
        matches!(self.against, Against::Agent(_)) && self.support != Some(HELD_STILL)
    }
}

/// The held-still barrier of `pair` against agent `other`, whose own barrier (the
/// agent's predicted motion in it) is `predicted`: see the module doc.
fn held_still_barrier(
    at: &StateTerms,
    params: &CbfParams,
    x: &[f64],
    part: usize,
    other: &Other,
    pair: &PairSd,
    predicted: &Barrier,
) -> Barrier {
    let still = Other {
        velocity: Vector2::zeros(),
        ..*other
    };
    let mut b = Barrier::new(at, params, part, &still, Some(HELD_STILL), pair);
    let stop = stopping_input(at.model, x, params.bounds(at.model));
    let beyond = |lhs: &Vector2<f64>, rhs: f64| rhs > lhs.dot(&stop);
    if b.h < 0.0 || beyond(&b.lhs, b.rhs) || beyond(&predicted.lhs, predicted.rhs) {
        (b.lhs, b.rhs) = match (params.order, at.model) {
            (CbfOrder::HighOrder { .. }, Model::Unicycle) => {
                (Vector2::new(0.0, b.lhs.y), b.lhs.y * stop.y)
            }
            _ => (b.lhs, b.lhs.dot(&stop)),
        };
    }
    if let (Some(turn), Some(predicted)) = (&mut b.turn, predicted.turn) {
        turn.1 = turn.1.max(predicted.1);
    }
    b
}

/// The input within the bounds that brings the robot at state `x` to rest soonest without
/// turning: none for the models whose input is a velocity, full braking for the
/// unicycle.
pub(crate) fn stopping_input(
    model: Model,
    x: &[f64],
    (u_min, u_max): (&[f64], &[f64]),
) -> Vector2<f64> {
    let none = |k: usize| 0.0_f64.clamp(u_min[k], u_max[k]);
    match model {
        Model::SingleIntegrator | Model::KinematicUnicycle => Vector2::new(none(0), none(1)),
        Model::Unicycle => {
            let brake = if x[3] > 0.0 {
                u_min[1]
            } else if x[3] < 0.0 {
                u_max[1]
            } else {
                none(1)
            };
            Vector2::new(none(0), brake)
        }
    }
}
