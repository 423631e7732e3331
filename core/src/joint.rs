//! The joint safety filter of a batch of robots: the robots that a robot–robot ("peer")
//! pair links solved as one QP over all their inputs, each linked pair with its whole
//! condition instead of the two halves its robots impose on their own (as the
//! Robotarium's central barrier certificate does, here on the exact shapes).
//!
//! # The problem
//!
//! Each robot `i` of the batch ([`Member`]) was filtered on its own first
//! ([`crate::controller::safety_filter_at`]); of its step's barriers, the one against peer
//! `j` carries the share `σ` of the pair's constraint, and `j`'s against `i` the share
//! `1 − σ` (see [`crate::cbf::mover`] for the split). A pair is *joined* when both halves
//! are there (below). Over the robots that joined pairs link (a component), with `W_i` the
//! diagonal weights:
//!
//! ```text
//! min  Σ_i (u_i − u_nom_i)ᵀ W_i (u_i − u_nom_i)
//! s.t. lhs · u_i >= rhs                      every row of every barrier of i not joined,
//!      lhs_i · u_i + lhs_j · u_j >= rhs_i + rhs_j   each row of each joined pair, and
//!      u_min_i <= u_i <= u_max_i.
//! ```
//!
//! # Why the sum of the two rows
//!
//! A joined row is the sum of the two halves, row by row (main row with main row, turn
//! row with turn row): it asks exactly what the two halves promise about the pair
//! together, and lets the pair divide it as the cost likes. With the shares summing to 1
//! (every [`ShareRule`](crate::cbf::ShareRule) does) that is the pair's whole condition:
//!
//! * **First order**: `rhs_i = σ (ε − γ h) − L_f h_i` and
//!   `rhs_j = (1 − σ)(ε − γ h) − L_f h_j`, so the joined row is
//!   `L_g h_i u_i + L_g h_j u_j >= (ε − γ h) − L_f h_i − L_f h_j`: `ḣ + γ h >= ε`.
//! * **High order**: `ψ1` is the same function of the joint state from either side, so
//!   each side's `∂ψ1/∂x_i` is its part of `ψ̇1`, and the main rows sum to
//!   `ψ̇1 + α2 ψ1 >= ε`. The turn rows `L_g h_i u_i >= σ min(0, ε / α2 − ψ1)` sum to
//!   `L_g h_i u_i + L_g h_j u_j >= min(0, ε / α2 − ψ1)`; with
//!   `ψ1 = L_f h_i + L_f h_j + α1 h`, that is `ḣ + α1 h >= min(ψ1, ε / α2)`, the split's
//!   guarantee.
//!
//! The shares drop out of the sum: who of a joined pair gives way is what the weights
//! make cheaper, not its [`Rank`](crate::cbf::Rank). A caller that wants a pair's split
//! kept gives `None` for it in [`Member::peers`].
//!
//! # Never worse than the robots' own steps
//!
//! The stacked own inputs meet every row of the joint QP: the rows kept as they were, and
//! each joined row as the sum of two rows each met. So where every member's own step is
//! `Optimal` the joint QP is feasible and its optimum costs no more than theirs. Only such
//! members join; one that is not keeps its own step (its fallback, stopping for agents
//! and the like, stands), and its peers keep their halves against it. Every barrier that
//! is not joined (obstacles, agents and their held-still rows, support barriers, peers
//! not joined) stays as the member's own rows: a half row alone is conservative, and the
//! peer's half, in its own step or its component's QP, holds too. Where the joint QP is
//! not solved to optimality (a NaN in a barrier, rounding, a solver failure) every member
//! of the component keeps its own step.
//!
//! # What is joined
//!
//! Member `i`'s barrier against `Against::Peer(k)` of the pair's own (`support == None`),
//! with `peers[k] == Some(j)`, and member `j`'s against `Against::Peer(k2)` with
//! `peers_j[k2] == Some(i)`: each member listed once in the other's `peers`, exactly one
//! such barrier on each side, both on robot part 0 (members are robots of one part: one
//! with a peer barrier on another part joins nothing), both with as many rows, both
//! members `Optimal` under the same [`CbfOrder`](crate::cbf::CbfOrder) and
//! [`Geometry`](crate::cbf::Geometry) (otherwise the two rows are not parts of one
//! condition). The pair's support barriers (at sd's kink, models that turn) stay split:
//! where one binds, the pair gets no more than the split there.
//!
//! Components are the union of joined pairs, taken in member order; a pair that would
//! link a component past [`MAX_JOINT_MEMBERS`] members is left split, so a long chain of
//! robots becomes several QPs whose boundary pairs keep their halves.

use std::time::Instant;

use nalgebra::DVectorView;

use crate::cbf::{Against, CheckedParams};
use crate::controller::{ControlStep, FilterStatus};
use crate::model::Model;
use crate::qp::{DenseQp, QpStatus};

/// The most members one joint QP takes: a pair that would link more stays split.
pub const MAX_JOINT_MEMBERS: usize = 64;

/// The largest component solved by the exact dual active-set method
/// ([`DenseQp::solve`]); larger ones go to Clarabel. On robots in a line (release build)
/// the exact method takes 3 µs for 2 members and 30 µs for 8, where Clarabel takes 50 µs
/// and 0.2 ms; they meet near 32 (0.7–1.3 ms against 0.7–2.2 ms), and at 64 Clarabel is
/// ahead (1.7–5.8 ms against 5–8 ms), the exact method's dense steps growing as the cube
/// of the active rows.
const EXACT_MEMBERS: usize = 32;

/// How far, relative to `1 + |rhs|`, the joint input may miss a row before the answer is
/// not taken: rounding, as the planar filter's final check allows.
const ROW_TOLERANCE: f64 = 1e-9;

/// How much more, relative to `1 + cost`, the joint input may cost than the stacked own
/// steps before it is not taken: rounding. The own steps meet every joint row, so only an
/// inexact solve (Clarabel's, within its 1e-8 tolerances) costs more, and then they are
/// the better answer.
const COST_TOLERANCE: f64 = 1e-12;

/// One robot of the batch, with the step its own filter took.
#[derive(Debug, Clone, Copy)]
pub struct Member<'a> {
    /// The nominal input its own step was solved for.
    pub u_nom: &'a [f64],
    /// The diagonal of its `W`, as given to its own filter (all ones when `None`).
    pub weights: Option<&'a [f64]>,
    /// Its checked parameters: its model, input bounds, order and geometry.
    pub params: &'a CheckedParams,
    /// Its own filter's step: barriers, input and status.
    pub step: &'a ControlStep,
    /// For each of its movers (the `k` of `Against::Peer(k)` in its barriers), that
    /// mover's index among the members when it is one of them, else `None`.
    pub peers: &'a [Option<usize>],
}

/// A member's joint input.
#[derive(Debug, Clone, PartialEq)]
pub struct JointStep {
    /// The input to apply, within the member's bounds.
    pub u: Vec<f64>,
    /// How the joint QP ended: `Optimal` (any other end leaves the own steps standing).
    pub status: FilterStatus,
    /// How many pairs were joined in the member's component.
    pub joined: usize,
    /// Time spent building and solving the component's QP, microseconds.
    pub qp_us: f64,
}

/// The joint inputs of `members`, one entry a member: `Some` for a member of a component
/// of two or more solved to optimality, `None` where its own step stands (see the module
/// doc). Never panics: a member whose lengths do not fit its model joins nothing.
pub fn filter_jointly(members: &[Member<'_>]) -> Vec<Option<JointStep>> {
    filter_jointly_capped(members, MAX_JOINT_MEMBERS)
}

/// [`filter_jointly`] with components of at most `cap` members: a caller that bounds
/// what one QP may cost (about `1.4 µs · m²` for `m` members of a single integrator
/// each, release build) picks a smaller one.
pub fn filter_jointly_capped(members: &[Member<'_>], cap: usize) -> Vec<Option<JointStep>> {
    let mut sets = Components::new(members.len());
    let joined: Vec<Joined> = joinable_pairs(members)
        .into_iter()
        .filter(|pair| sets.union_within(pair.ends[0].0, pair.ends[1].0, cap))
        .collect();
    let (components, slot) = sets.groups();
    let mut pairs: Vec<Vec<&Joined>> = vec![Vec::new(); components.len()];
    for pair in &joined {
        pairs[slot[pair.ends[0].0]].push(pair);
    }
    let mut out = vec![None; members.len()];
    for (component, pairs) in components.iter().zip(&pairs) {
        if component.len() < 2 {
            continue;
        }
        if let Some((inputs, qp_us)) = solve_component(members, component, pairs) {
            for (&i, u) in component.iter().zip(inputs) {
                out[i] = Some(JointStep {
                    u,
                    status: FilterStatus::Optimal,
                    joined: pairs.len(),
                    qp_us,
                });
            }
        }
    }
    out
}

/// A joined pair: `(member, index of its barrier)` at each end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Joined {
    ends: [(usize, usize); 2],
}

/// Whether member `m` may join: its own step `Optimal`, its step's input, nominal input
/// and weights finite and of its model's length, and a robot of one part as far as its
/// peer barriers show.
fn may_join(m: &Member<'_>) -> bool {
    let fits = |v: &[f64]| v.len() == Model::INPUT_DIM && v.iter().all(|v| v.is_finite());
    m.step.status == FilterStatus::Optimal
        && fits(&m.step.u)
        && fits(m.u_nom)
        && m.weights.is_none_or(fits)
        && (m.step.barriers.iter())
            .all(|b| !matches!(b.against, Against::Peer(_)) || b.robot_part == 0)
}

/// Member `i`'s pair barriers against other members: `(peer member, barrier index)`,
/// sorted by peer.
fn links(i: usize, m: &Member<'_>, count: usize) -> Vec<(usize, usize)> {
    let mut out: Vec<(usize, usize)> = (m.step.barriers.iter().enumerate())
        .filter(|(_, b)| b.support.is_none())
        .filter_map(|(at, b)| match b.against {
            Against::Peer(k) => m.peers.get(k).copied().flatten().map(|j| (j, at)),
            Against::Obstacle(_) | Against::Agent(_) => None,
        })
        .filter(|&(j, _)| j != i && j < count)
        .collect();
    out.sort_unstable();
    out
}

/// The one barrier of `links` (sorted by peer) against `j`, if exactly one.
fn only_link(links: &[(usize, usize)], j: usize) -> Option<usize> {
    let from = links.partition_point(|&(peer, _)| peer < j);
    match links[from..] {
        [(peer, at), ..] if peer == j && links.get(from + 1).is_none_or(|&(p, _)| p != j) => {
            Some(at)
        }
        _ => None,
    }
}

/// Every pair that may be joined (see the module doc), in member order.
fn joinable_pairs(members: &[Member<'_>]) -> Vec<Joined> {
    let n = members.len();
    let links: Vec<Option<Vec<(usize, usize)>>> = (members.iter().enumerate())
        .map(|(i, m)| may_join(m).then(|| links(i, m, n)))
        .collect();
    let mut out = Vec::new();
    for (i, mine) in links.iter().enumerate() {
        let Some(mine) = mine else { continue };
        let mut peers: Vec<usize> = mine.iter().map(|&(j, _)| j).filter(|&j| j > i).collect();
        peers.dedup();
        for j in peers {
            let Some(theirs) = &links[j] else { continue };
            let (mi, mj) = (&members[i], &members[j]);
            // Listed twice, a member is a robot of several parts: its barriers here and
            // there may be of different parts.
            let once = |m: &Member<'_>, other: usize| {
                m.peers.iter().filter(|&&p| p == Some(other)).count() == 1
            };
            if !(once(mi, j) && once(mj, i)) {
                continue;
            }
            let (Some(a), Some(b)) = (only_link(mine, j), only_link(theirs, i)) else {
                continue;
            };
            let rows = |m: &Member<'_>, at: usize| m.step.barriers[at].rows().count();
            let alike =
                mi.params.order == mj.params.order && mi.params.geometry == mj.params.geometry;
            if alike && rows(mi, a) == rows(mj, b) {
                out.push(Joined {
                    ends: [(i, a), (j, b)],
                });
            }
        }
    }
    out
}

/// The joint QP of `component` (member indices, ascending) with its joined `pairs`,
/// solved: each member's input, clamped to its bounds, and the time taken; `None` unless
/// it is solved to optimality with every row met, at no more cost than the own steps.
fn solve_component(
    members: &[Member<'_>],
    component: &[usize],
    pairs: &[&Joined],
) -> Option<(Vec<Vec<f64>>, f64)> {
    let start = Instant::now();
    let qp = joint_problem(members, component, pairs)?;
    let sol = if component.len() <= EXACT_MEMBERS {
        qp.solve()
    } else {
        qp.solve_clarabel()
    };
    let finite = |v: &[f64]| v.iter().all(|v| v.is_finite());
    if sol.status != QpStatus::Solved || !finite(sol.x.as_slice()) {
        return None;
    }
    let u: Vec<f64> = (0..qp.dim())
        .map(|k| sol.x[k].clamp(qp.lo[k], qp.hi[k]))
        .collect();
    let missed = |(a, b): (DVectorView<'_, f64>, f64)| {
        a.iter().zip(&u).map(|(a, u)| a * u).sum::<f64>() - b > ROW_TOLERANCE * (1.0 + b.abs())
    };
    let own: Vec<f64> = (component.iter())
        .flat_map(|&i| members[i].step.u.iter().copied())
        .collect();
    let (cost, own_cost) = (
        deviation(members, component, &u),
        deviation(members, component, &own),
    );
    if qp.rows.iter().any(missed) || cost > own_cost + COST_TOLERANCE * (1.0 + own_cost.abs()) {
        return None;
    }
    let inputs = u.chunks(Model::INPUT_DIM).map(<[f64]>::to_vec).collect();
    Some((inputs, start.elapsed().as_secs_f64() * 1e6))
}

/// `Σ_i (u_i − u_nom_i)ᵀ W_i (u_i − u_nom_i)` over `component`, `u` its stacked inputs:
/// the joint QP's cost.
fn deviation(members: &[Member<'_>], component: &[usize], u: &[f64]) -> f64 {
    let m = Model::INPUT_DIM;
    (component.iter().zip(u.chunks(m)))
        .flat_map(|(&i, u)| (0..m).map(move |k| (&members[i], k, u[k])))
        .map(|(member, k, u)| weight(member, k) * (u - member.u_nom[k]).powi(2))
        .sum()
}

/// Entry `k` of member's `W`: as its own filter takes it, at least 1e-9.
fn weight(member: &Member<'_>, k: usize) -> f64 {
    member.weights.map_or(1.0, |w| w[k]).max(1e-9)
}

/// The joint QP (see the module doc) of `component` with its joined `pairs`, the inputs
/// stacked in component order, each row `lhs · u >= rhs` as `−lhs · u <= −rhs`; `None`
/// where a row or the cost is not finite.
fn joint_problem(
    members: &[Member<'_>],
    component: &[usize],
    pairs: &[&Joined],
) -> Option<DenseQp> {
    let m = Model::INPUT_DIM;
    let offset = |i: usize| component.binary_search(&i).ok().map(|slot| slot * m);
    let mut joined: Vec<Vec<bool>> = (component.iter())
        .map(|&i| vec![false; members[i].step.barriers.len()])
        .collect();
    for pair in pairs {
        for (i, at) in pair.ends {
            joined[offset(i)? / m][at] = true;
        }
    }
    let mut qp = DenseQp::new(m * component.len());
    for (slot, &i) in component.iter().enumerate() {
        let member = &members[i];
        let (lo, hi) = member.params.input_bounds();
        let base = slot * m;
        for k in 0..m {
            let w = weight(member, k);
            qp.p[(base + k, base + k)] = 2.0 * w;
            qp.q[base + k] = -2.0 * w * member.u_nom[k];
        }
        qp.lo[base..base + m].copy_from_slice(lo);
        qp.hi[base..base + m].copy_from_slice(hi);
        let own = (member.step.barriers.iter().zip(&joined[slot]))
            .filter(|(_, &joined)| !joined)
            .flat_map(|(b, _)| b.rows());
        for (lhs, rhs) in own {
            let row = qp.rows.push_zeroed(-rhs);
            for (r, l) in row[base..base + m].iter_mut().zip(lhs.iter()) {
                *r = -l;
            }
        }
    }
    for pair in pairs {
        let [(i, a), (j, b)] = pair.ends;
        let (bi, bj) = (&members[i].step.barriers[a], &members[j].step.barriers[b]);
        let (oi, oj) = (offset(i)?, offset(j)?);
        for ((li, ri), (lj, rj)) in bi.rows().zip(bj.rows()) {
            let row = qp.rows.push_zeroed(-(ri + rj));
            for k in 0..m {
                row[oi + k] = -li[k];
                row[oj + k] = -lj[k];
            }
        }
    }
    // A NaN in a barrier (or an overflow in the cost) is no problem to solve.
    let finite = |v: &[f64]| v.iter().all(|v| v.is_finite());
    let rows_finite = (qp.rows.iter()).all(|(a, b)| b.is_finite() && finite(a.as_slice()));
    (rows_finite && finite(qp.q.as_slice())).then_some(qp)
}

/// Union–find over the members, by size: the components of the joined pairs.
#[derive(Debug)]
struct Components {
    parent: Vec<usize>,
    size: Vec<usize>,
}

impl Components {
    fn new(n: usize) -> Self {
        Self {
            parent: (0..n).collect(),
            size: vec![1; n],
        }
    }

    fn find(&self, mut i: usize) -> usize {
        while self.parent[i] != i {
            i = self.parent[i];
        }
        i
    }

    /// Links `a` and `b` unless that makes a component of more than `cap` members; true
    /// when they are linked (already or now).
    fn union_within(&mut self, a: usize, b: usize, cap: usize) -> bool {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra == rb {
            return true;
        }
        if self.size[ra] + self.size[rb] > cap {
            return false;
        }
        let (big, small) = if self.size[ra] >= self.size[rb] {
            (ra, rb)
        } else {
            (rb, ra)
        };
        self.parent[small] = big;
        self.size[big] += self.size[small];
        true
    }

    /// Every component's members, ascending, in order of their least member, and each
    /// member's component.
    fn groups(&self) -> (Vec<Vec<usize>>, Vec<usize>) {
        let n = self.parent.len();
        let mut of_root = vec![usize::MAX; n];
        let mut out: Vec<Vec<usize>> = Vec::new();
        let mut slot = Vec::with_capacity(n);
        for i in 0..n {
            let root = self.find(i);
            if of_root[root] == usize::MAX {
                of_root[root] = out.len();
                out.push(Vec::new());
            }
            out[of_root[root]].push(i);
            slot.push(of_root[root]);
        }
        (out, slot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cbf::share::HALF;
    use crate::cbf::{CbfParams, Mover, MoverKind, Scene};
    use crate::controller::safety_filter_among;
    use crate::polygon::ConvexPolygon;

    /// Three single integrators in a line at x = 0, 0.8, 1.6, the outer two closing in,
    /// each filtered against the other two as peers: (params, steps, peers).
    fn line_of_three() -> (
        Vec<CheckedParams>,
        Vec<ControlStep>,
        Vec<Vec<Option<usize>>>,
    ) {
        let shape = ConvexPolygon::rectangle(0.4, 0.4).unwrap();
        let xs = [[0.0, 0.0], [0.8, 0.1], [1.6, 0.0]];
        let nominals = [[1.0, 0.2], [0.0, 0.0], [-1.0, -0.2]];
        let params = CbfParams::default();
        let model = Model::SingleIntegrator;
        let (mut steps, mut peers) = (Vec::new(), Vec::new());
        for i in 0..3 {
            let others: Vec<usize> = (0..3).filter(|&j| j != i).collect();
            let movers: Vec<Mover<'_>> = (others.iter())
                .map(|&j| Mover {
                    shape: &shape,
                    pose: model.pose(&xs[j]),
                    velocity: model.position_drift(&xs[j]),
                    clearance: 0.0,
                    kind: MoverKind::Peer,
                    share: HALF,
                })
                .collect();
            let scene = Scene {
                obstacles: &[],
                near: None,
                movers: &movers,
                known: &[],
            };
            let robot = [shape.clone()];
            let step =
                safety_filter_among(model, &robot, &scene, &xs[i], &nominals[i], None, &params)
                    .unwrap();
            assert_eq!(step.status, FilterStatus::Optimal);
            steps.push(step);
            peers.push(others.into_iter().map(Some).collect());
        }
        let checked = vec![params.checked(model).unwrap(); 3];
        (checked, steps, peers)
    }

    /// A cap of 2: the pairs are taken in member order, 0–1 joined first; 0–2 and 1–2
    /// would make a component of three, so they keep their halves and robot 2 its own
    /// step. With a cap of 3, all three pairs are one QP.
    #[test]
    fn the_cap_leaves_a_pair_split_rather_than_grow_a_component_past_it() {
        let (params, steps, peers) = line_of_three();
        let nominals = [[1.0, 0.2], [0.0, 0.0], [-1.0, -0.2]];
        let members: Vec<Member<'_>> = (0..3)
            .map(|i| Member {
                u_nom: &nominals[i],
                weights: None,
                params: &params[i],
                step: &steps[i],
                peers: &peers[i],
            })
            .collect();
        let capped = filter_jointly_capped(&members, 2);
        assert_eq!(capped[0].as_ref().map(|s| s.joined), Some(1));
        assert_eq!(capped[1].as_ref().map(|s| s.joined), Some(1));
        assert!(capped[2].is_none());
        // The split pairs' halves hold at the joint inputs (the exact method: 1e-9).
        for i in 0..2 {
            let u = &capped[i].as_ref().unwrap().u;
            let half = (steps[i].barriers.iter())
                .find(|b| b.against == Against::Peer(1) && b.support.is_none())
                .unwrap();
            assert!(half.lhs[0] * u[0] + half.lhs[1] * u[1] >= half.rhs - 1e-9);
        }
        let whole = filter_jointly_capped(&members, 3);
        assert!(whole
            .iter()
            .all(|s| s.as_ref().is_some_and(|s| s.joined == 3)));
        let inputs = |steps: &[Option<JointStep>]| -> Vec<Vec<f64>> {
            steps.iter().flatten().map(|s| s.u.clone()).collect()
        };
        assert_eq!(inputs(&filter_jointly(&members)), inputs(&whole));
    }

    #[test]
    fn components_are_the_unions_in_member_order() {
        let mut sets = Components::new(5);
        assert!(sets.union_within(0, 3, 2));
        assert!(!sets.union_within(3, 4, 2), "past the cap");
        assert!(sets.union_within(1, 4, 2));
        assert!(sets.union_within(0, 3, 2), "linked already");
        let (groups, slot) = sets.groups();
        assert_eq!(groups, vec![vec![0, 3], vec![1, 4], vec![2]]);
        assert_eq!(slot, vec![0, 1, 2, 0, 1]);
    }
}
