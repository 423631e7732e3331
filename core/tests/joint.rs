//! The joint safety filter: each robot's own step from the real filter, then the joint QP
//! over the robots their peer pairs link. Every pair's condition is checked on a fresh
//! signed-distance rate along the inputs, not on the joint code's rows.

use std::f64::consts::PI;

use polycbf_core::cbf::share::HALF;
use polycbf_core::cbf::Scene;
use polycbf_core::cbf::{Against, Barrier, CbfOrder, CbfParams, CheckedParams, Mover, MoverKind};
use polycbf_core::controller::{safety_filter_among, ControlStep, FilterStatus};
use polycbf_core::joint::{filter_jointly, JointStep, Member, MAX_JOINT_MEMBERS};
use polycbf_core::model::Model;
use polycbf_core::{signed_distance, ConvexPolygon, Pose, SdOptions};
use proptest::prelude::*;

/// Step of the measured rates: forward differences over `DT` and `DT / 2`,
/// Richardson-extrapolated, so one-sided (the condition is on the rate forward in time)
/// and erring by `|h'''| DT² / 12`. Two single integrators close at up to 14 m/s; at a CO
/// vertex `|h'''| <~ rate³ / sd²`, 3e5 at sd = [`MIN_SD`]: 2e-8. h's rounding, 1e-15
/// over `DT / 2`, adds 6e-9. Both under [`RATE_TOL`].
const DT: f64 = 1e-6;

/// How far the measured `ḣ + γ h` may fall below `ε`: the rate's error bound above, with
/// room.
const RATE_TOL: f64 = 1e-7;

/// Pairs closer than this are left out of the measured rates (see [`DT`]); their rows
/// are checked all the same.
const MIN_SD: f64 = 0.1;

/// How far a row may be missed at the joint input, relative to `1 + |rhs|`: the joint
/// code's own acceptance (1e-9), with room.
const ROW_TOL: f64 = 1e-7;

/// How much more the joint cost may be than the stacked own steps': rounding of a sum of
/// a dozen squares of inputs of at most 5.
const COST_TOL: f64 = 1e-9;

fn robot_shape() -> ConvexPolygon {
    ConvexPolygon::rectangle(0.4, 0.4).unwrap()
}

/// One robot of a scene: its model, state and nominal input.
#[derive(Debug, Clone)]
struct Robot {
    model: Model,
    x: Vec<f64>,
    u_nom: Vec<f64>,
}

impl Robot {
    fn si(x: f64, y: f64, u_nom: [f64; 2]) -> Self {
        Self {
            model: Model::SingleIntegrator,
            x: vec![x, y],
            u_nom: u_nom.to_vec(),
        }
    }

    fn pose(&self) -> Pose {
        self.model.pose(&self.x)
    }

    /// The pose after `dt` along `u` (Euler; exact in `dt`'s first order, all a rate
    /// needs): `p += u dt` for the single integrator, `x += v cos θ dt`, `y += v sin θ dt`,
    /// `θ += ω dt` for the kinematic unicycle.
    fn pose_after(&self, u: &[f64], dt: f64) -> Pose {
        let q = self.pose();
        match self.model {
            Model::SingleIntegrator => Pose::new(q.x + u[0] * dt, q.y + u[1] * dt, 0.0),
            Model::KinematicUnicycle => Pose::new(
                q.x + u[0] * q.theta.cos() * dt,
                q.y + u[0] * q.theta.sin() * dt,
                q.theta + u[1] * dt,
            ),
            Model::Unicycle => unreachable!("the rates are measured for first-order models"),
        }
    }
}

/// A scene of robots, each filtered on its own against the obstacles and the others as
/// peers of share ½.
struct Fleet {
    shape: ConvexPolygon,
    robots: Vec<Robot>,
    params: Vec<CheckedParams>,
    steps: Vec<ControlStep>,
    peers: Vec<Vec<Option<usize>>>,
}

impl Fleet {
    fn new(robots: Vec<Robot>, obstacles: &[ConvexPolygon], cbf: &CbfParams) -> Self {
        let shape = robot_shape();
        let mut params = Vec::new();
        let mut steps = Vec::new();
        let mut peers = Vec::new();
        for (i, r) in robots.iter().enumerate() {
            let others: Vec<usize> = (0..robots.len()).filter(|&j| j != i).collect();
            let movers: Vec<Mover<'_>> = (others.iter())
                .map(|&j| Mover {
                    shape: &shape,
                    pose: robots[j].pose(),
                    velocity: robots[j].model.position_drift(&robots[j].x),
                    clearance: cbf.d_safe,
                    kind: MoverKind::Peer,
                    share: HALF,
                })
                .collect();
            let scene = Scene {
                obstacles,
                near: None,
                movers: &movers,
                known: &[],
            };
            let robot = [shape.clone()];
            let step = safety_filter_among(r.model, &robot, &scene, &r.x, &r.u_nom, None, cbf)
                .expect("a valid scene");
            params.push(cbf.clone().checked(r.model).unwrap());
            steps.push(step);
            peers.push(others.into_iter().map(Some).collect());
        }
        Self {
            shape,
            robots,
            params,
            steps,
            peers,
        }
    }

    fn members(&self) -> Vec<Member<'_>> {
        (0..self.robots.len())
            .map(|i| Member {
                u_nom: &self.robots[i].u_nom,
                weights: None,
                params: &self.params[i],
                step: &self.steps[i],
                peers: &self.peers[i],
            })
            .collect()
    }

    /// Robot `i`'s input in the end and whether it meets its rows: the joint one, else its
    /// own step's (which does where it is `Optimal`).
    fn input<'s>(&'s self, joint: &'s [Option<JointStep>], i: usize) -> (&'s [f64], bool) {
        match &joint[i] {
            Some(step) => (&step.u, true),
            None => (
                &self.steps[i].u,
                self.steps[i].status == FilterStatus::Optimal,
            ),
        }
    }

    /// The sd of robots `i` and `j` with each moved `t` along its input.
    fn sd(&self, (i, ui): (usize, &[f64]), (j, uj): (usize, &[f64]), t: f64) -> f64 {
        let qi = self.robots[i].pose_after(ui, t);
        let qj = self.robots[j].pose_after(uj, t);
        let other = self.shape.transformed(qj.position(), qj.theta);
        signed_distance(&self.shape, qi, &other, &SdOptions::default())
            .unwrap()
            .sd
    }

    /// The pair's `(sd, ḣ)` along both inputs, measured (see [`DT`]).
    fn measured_rate(&self, i: (usize, &[f64]), j: (usize, &[f64])) -> (f64, f64) {
        let at = |t: f64| self.sd(i, j, t);
        let s0 = at(0.0);
        let forward = |h: f64| (at(h) - s0) / h;
        (s0, 2.0 * forward(DT / 2.0) - forward(DT))
    }

    /// Robot `i`'s barrier of the pair's own against peer `j`, if it has one.
    fn pair_barrier(&self, i: usize, j: usize) -> Option<&Barrier> {
        let k = self.peers[i].iter().position(|&p| p == Some(j))?;
        (self.steps[i].barriers.iter())
            .find(|b| b.against == Against::Peer(k) && b.support.is_none())
    }

    /// Σ (u − u_nom)ᵀ (u − u_nom) over the robots of `which`, at the inputs of `input`.
    fn cost<'s>(&'s self, which: &[usize], input: impl Fn(usize) -> &'s [f64]) -> f64 {
        let deviation = |i: usize| -> f64 {
            let u = input(i);
            (u.iter().zip(&self.robots[i].u_nom))
                .map(|(u, n)| (u - n).powi(2))
                .sum()
        };
        which.iter().map(|&i| deviation(i)).sum()
    }

    /// Tests 1–2: at the end (joint inputs where there are any, own steps elsewhere) every
    /// pair of robots that meet their rows meets its condition, measured; every joint
    /// input meets its robot's obstacle rows and bounds; the joint cost is no more than
    /// the own steps'.
    fn check(&self, joint: &[Option<JointStep>], cbf: &CbfParams) -> Result<(), TestCaseError> {
        let n = self.robots.len();
        prop_assert_eq!(joint.len(), n);
        for i in 0..n {
            for j in i + 1..n {
                let ((ui, ok_i), (uj, ok_j)) = (self.input(joint, i), self.input(joint, j));
                if !(ok_i && ok_j) {
                    continue;
                }
                // The two halves' rows, summed, hold whether the pair was joined or not.
                if let (Some(bi), Some(bj)) = (self.pair_barrier(i, j), self.pair_barrier(j, i)) {
                    for ((li, ri), (lj, rj)) in bi.rows().zip(bj.rows()) {
                        let lhs = li[0] * ui[0] + li[1] * ui[1] + lj[0] * uj[0] + lj[1] * uj[1];
                        prop_assert!(
                            lhs >= ri + rj - ROW_TOL * (1.0 + (ri + rj).abs()),
                            "pair {i}-{j}: {lhs} < {}",
                            ri + rj
                        );
                    }
                }
                let (sd, rate) = self.measured_rate((i, ui), (j, uj));
                if sd >= MIN_SD {
                    let h = sd - cbf.d_safe;
                    prop_assert!(
                        rate + cbf.gamma * h >= cbf.epsilon - RATE_TOL,
                        "pair {i}-{j}: ḣ + γh = {} at sd {sd}",
                        rate + cbf.gamma * h
                    );
                }
            }
        }
        let some: Vec<usize> = (0..n).filter(|&i| joint[i].is_some()).collect();
        for &i in &some {
            let step = joint[i].as_ref().unwrap();
            prop_assert_eq!(step.status, FilterStatus::Optimal);
            prop_assert!(step.joined >= 1);
            let (lo, hi) = self.params[i].input_bounds();
            for k in 0..2 {
                prop_assert!(
                    lo[k] <= step.u[k] && step.u[k] <= hi[k],
                    "robot {i}: {:?}",
                    step.u
                );
            }
            let obstacles = self.steps[i]
                .barriers
                .iter()
                .filter(|b| b.against.obstacle().is_some());
            for (lhs, rhs) in obstacles.flat_map(Barrier::rows) {
                let at = lhs[0] * step.u[0] + lhs[1] * step.u[1];
                prop_assert!(at >= rhs - ROW_TOL, "robot {i}: obstacle row {at} < {rhs}");
            }
        }
        let joint_cost = self.cost(&some, |i| &joint[i].as_ref().unwrap().u);
        let own_cost = self.cost(&some, |i| &self.steps[i].u);
        prop_assert!(
            joint_cost <= own_cost + COST_TOL,
            "joint cost {joint_cost} > own {own_cost}"
        );
        Ok(())
    }
}

fn first_order() -> CbfParams {
    CbfParams {
        gamma: 1.0,
        ..CbfParams::default()
    }
}

/// A wall, world frame: `[x0, x1] × [y0, y1]`.
fn block(x0: f64, x1: f64, y0: f64, y1: f64) -> ConvexPolygon {
    ConvexPolygon::rectangle(x1 - x0, y1 - y0)
        .unwrap()
        .translated([(x0 + x1) / 2.0, (y0 + y1) / 2.0].into())
}

/// Test 3: robot A, its back 0.01 m from a wall, nominal 0; robot B 0.6 m from it driving
/// at it head on. Split, B may close at most at ½ γ h while A, which can hardly retreat,
/// leaves its half unused; jointly, B closes at γ h less A's part (A retreats its 0.01 m/s).
#[test]
fn a_robot_at_a_wall_lets_its_peer_close_at_the_whole_rate() {
    let cbf = first_order();
    let wall = [block(-0.71, -0.21, -1.0, 1.0)];
    let robots = vec![
        Robot::si(0.0, 0.0, [0.0, 0.0]),
        Robot::si(1.0, 0.0, [-1.0, 0.0]),
    ];
    let fleet = Fleet::new(robots, &wall, &cbf);
    assert!(fleet
        .steps
        .iter()
        .all(|s| s.status == FilterStatus::Optimal));
    let h = 0.6;
    // The split: B's half caps its closing at ½ γ h (rows solved exactly: 1e-9).
    let split_b = -fleet.steps[1].u[0];
    assert!(
        (split_b - 0.5 * cbf.gamma * h).abs() < 1e-9,
        "split: B closes at {split_b}"
    );
    assert!(
        fleet.steps[0].u[0].abs() < 1e-9,
        "split: A stays, {:?}",
        fleet.steps[0].u
    );

    let joint = filter_jointly(&fleet.members());
    let (a, b) = (joint[0].as_ref().unwrap(), joint[1].as_ref().unwrap());
    assert_eq!((a.joined, b.joined), (1, 1));
    let (closing_a, closing_b) = (a.u[0], -b.u[0]);
    // Exact QP answer; 1e-6 leaves room for the rounding of both rows.
    assert!(
        (closing_a + 0.01).abs() < 1e-6,
        "A retreats at its wall's 0.01: {closing_a}"
    );
    assert!(
        (closing_b - (cbf.gamma * h - closing_a)).abs() < 1e-6,
        "B closes at {closing_b}, A at {closing_a}"
    );
    assert!(
        closing_b > split_b,
        "joint {closing_b} is no faster than split {split_b}"
    );
    fleet.check(&joint, &cbf).unwrap();
}

/// Test 5: two unicycles under the high-order CBF, A at rest facing B, B driving at it
/// and accelerating, turned `TURN` off head on (face to face, the pair's support
/// barriers would be the pair's own gap again, and split). Joined with both rows (the
/// turn row too), the joint solve is `Optimal`, the two rows summed hold at the joint
/// inputs, and B, no longer held to half, brakes less than on its own. The rows are
/// checked directly here: a measured `ψ̇1` needs sd's second derivative, whose rate tests
/// are in `movers.rs`.
#[test]
fn two_unicycles_head_on_meet_the_summed_high_order_rows() {
    const TURN: f64 = 0.3;
    let cbf = CbfParams {
        order: CbfOrder::HighOrder {
            alpha1: 1.0,
            alpha2: 2.0,
        },
        ..CbfParams::default()
    };
    let unicycle = |x: Vec<f64>, u_nom: Vec<f64>| Robot {
        model: Model::Unicycle,
        x,
        u_nom,
    };
    let robots = vec![
        unicycle(vec![-0.6, 0.0, 0.0, 0.0], vec![0.0, 0.0]),
        unicycle(vec![0.6, 0.05, PI - TURN, 0.8], vec![0.0, 2.0]),
    ];
    let fleet = Fleet::new(robots, &[], &cbf);
    assert!(fleet
        .steps
        .iter()
        .all(|s| s.status == FilterStatus::Optimal));
    let (ba, bb) = (
        fleet.pair_barrier(0, 1).unwrap(),
        fleet.pair_barrier(1, 0).unwrap(),
    );
    assert!(
        ba.turn.is_some() && bb.turn.is_some(),
        "both turn rows are there"
    );

    let joint = filter_jointly(&fleet.members());
    let (a, b) = (joint[0].as_ref().unwrap(), joint[1].as_ref().unwrap());
    assert_eq!((a.status, a.joined), (FilterStatus::Optimal, 1));
    for ((la, ra), (lb, rb)) in ba.rows().zip(bb.rows()) {
        let lhs = la.dot(&nalgebra::Vector2::from_column_slice(&a.u))
            + lb.dot(&nalgebra::Vector2::from_column_slice(&b.u));
        let rhs = ra + rb;
        assert!(lhs >= rhs - ROW_TOL * (1.0 + rhs.abs()), "{lhs} < {rhs}");
    }
    // B brakes less than on its own (the exact method: well past rounding).
    let (own_b, joint_b) = (fleet.steps[1].u[1], b.u[1]);
    assert!(
        joint_b > own_b + 1e-6,
        "B accelerates at {joint_b}, on its own {own_b}"
    );
    let some = [0, 1];
    let joint_cost = fleet.cost(&some, |i| &joint[i].as_ref().unwrap().u);
    let own_cost = fleet.cost(&some, |i| &fleet.steps[i].u);
    assert!(
        joint_cost <= own_cost + COST_TOL,
        "{joint_cost} > {own_cost}"
    );
}

/// Three robots in a line, closing on one another: every own step `Optimal`, and every
/// pair near enough to be a barrier on both sides (three pairs).
fn line() -> Fleet {
    let robots = vec![
        Robot::si(0.0, 0.0, [1.0, 0.2]),
        Robot::si(0.8, 0.1, [0.0, 0.0]),
        Robot::si(1.6, 0.0, [-1.0, -0.2]),
    ];
    let fleet = Fleet::new(robots, &[], &first_order());
    assert!(fleet
        .steps
        .iter()
        .all(|s| s.status == FilterStatus::Optimal));
    fleet
}

#[test]
fn a_line_of_three_is_one_component() {
    let fleet = line();
    let joint = filter_jointly(&fleet.members());
    assert!(joint
        .iter()
        .all(|s| s.as_ref().is_some_and(|s| s.joined == 3)));
    fleet.check(&joint, &first_order()).unwrap();
}

/// A member whose own step fell back is left out: its fallback stands, and its peers keep
/// their halves against it.
#[test]
fn a_member_that_is_not_optimal_joins_nothing() {
    let mut fleet = line();
    fleet.steps[2].status = FilterStatus::Relaxed { violation: 0.0 };
    let joint = filter_jointly(&fleet.members());
    assert!(joint[2].is_none());
    assert_eq!(joint[0].as_ref().map(|s| s.joined), Some(1));
    // Robot 1's half against robot 2 is kept: robot 2's own input meets its own half.
    let b = fleet.pair_barrier(1, 2).unwrap();
    let u = &joint[1].as_ref().unwrap().u;
    assert!(b.lhs[0] * u[0] + b.lhs[1] * u[1] >= b.rhs - ROW_TOL);
}

/// A NaN in any barrier of a component leaves its members to their own steps.
#[test]
fn a_nan_in_a_barrier_leaves_the_own_steps() {
    let mut fleet = line();
    fleet.steps[1].barriers[0].rhs = f64::NAN;
    assert!(filter_jointly(&fleet.members()).iter().all(Option::is_none));
    let mut fleet = line();
    fleet.steps[0].barriers[0].lhs.x = f64::INFINITY;
    assert!(filter_jointly(&fleet.members()).iter().all(Option::is_none));
}

/// A pair is joined only through one barrier a side, both peers listed as members.
#[test]
fn pairs_without_exactly_one_barrier_a_side_stay_split() {
    // Robots 0 and 1 list robot 2 as no member: its pairs stay split, 0–1 is joined.
    let mut fleet = line();
    fleet.peers[0][1] = None;
    fleet.peers[1][1] = None;
    let joint = filter_jointly(&fleet.members());
    assert!(joint[2].is_none());
    assert_eq!(joint[1].as_ref().map(|s| s.joined), Some(1));
    fleet.check(&joint, &first_order()).unwrap();
    // Robot 0's barrier against robot 1 twice: that pair is not joined, the other two are.
    let mut fleet = line();
    let twice = fleet.pair_barrier(0, 1).unwrap().clone();
    fleet.steps[0].barriers.push(twice);
    let joint = filter_jointly(&fleet.members());
    assert!(joint
        .iter()
        .all(|s| s.as_ref().is_some_and(|s| s.joined == 2)));
    fleet.check(&joint, &first_order()).unwrap();
    // Robot 0 lists member 1 for both its movers (as for a robot 1 of two parts): robot 0
    // joins nothing, 1–2 is joined.
    let mut fleet = line();
    fleet.peers[0] = vec![Some(1), Some(1)];
    let joint = filter_jointly(&fleet.members());
    assert!(joint[0].is_none());
    assert_eq!(joint[1].as_ref().map(|s| s.joined), Some(1));
    // A peer index past the members, or a member's own: ignored, no panic.
    let mut fleet = line();
    fleet.peers[0] = vec![Some(7), Some(0)];
    let joint = filter_jointly(&fleet.members());
    assert!(joint[0].is_none());
    // A nominal of the wrong length: that member joins nothing, 0–2 is joined.
    let mut fleet = line();
    fleet.robots[1].u_nom = vec![0.0];
    let joint = filter_jointly(&fleet.members());
    assert!(joint[1].is_none());
    assert_eq!(joint[0].as_ref().map(|s| s.joined), Some(1));
    // Weights of the wrong length: the same.
    let fleet = line();
    let mut members = fleet.members();
    members[1].weights = Some(&[1.0]);
    let joint = filter_jointly(&members);
    assert!(joint[1].is_none());
    assert_eq!(joint[0].as_ref().map(|s| s.joined), Some(1));
    // Robot 1 under another order: its rows are not parts of its peers' conditions.
    let mut fleet = line();
    let high = CbfParams {
        order: CbfOrder::HighOrder {
            alpha1: 1.0,
            alpha2: 1.0,
        },
        ..first_order()
    };
    fleet.params[1] = high.checked(Model::SingleIntegrator).unwrap();
    let joint = filter_jointly(&fleet.members());
    assert!(joint[1].is_none());
    assert_eq!(joint[0].as_ref().map(|s| s.joined), Some(1));
}

/// Seventy robots in a line, every other one standing: joined, they would be one
/// component, but [`MAX_JOINT_MEMBERS`] caps it at the first 64 (pairs taken in member
/// order; solved by Clarabel, past the exact method's size), the last six a component of
/// their own, the pairs between the two kept split.
#[test]
fn a_line_past_the_cap_is_two_components() {
    let slow = CbfParams {
        u_min: Some(vec![-1.0; 2]),
        u_max: Some(vec![1.0; 2]),
        ..first_order()
    };
    let robots = (0..MAX_JOINT_MEMBERS + 6)
        .map(|i| {
            let nominal = if i % 2 == 0 { [0.8, 0.1] } else { [0.0, 0.0] };
            Robot::si(0.8 * i as f64, 0.05 * (i % 3) as f64, nominal)
        })
        .collect();
    let fleet = Fleet::new(robots, &[], &slow);
    assert!(fleet
        .steps
        .iter()
        .all(|s| s.status == FilterStatus::Optimal));
    let joint = filter_jointly(&fleet.members());
    let joined = |i: usize| joint[i].as_ref().map(|s| s.joined);
    let (first, last) = (joined(0), joined(MAX_JOINT_MEMBERS));
    assert!(first.is_some() && last.is_some(), "{first:?} {last:?}");
    assert_ne!(first, last, "one component");
    assert!((0..MAX_JOINT_MEMBERS).all(|i| joined(i) == first));
    assert!((MAX_JOINT_MEMBERS..joint.len()).all(|i| joined(i) == last));
    fleet.check(&joint, &slow).unwrap();
}

/// One robot of a scene, drawn: model, position in the 4 m box, heading, and a nominal
/// input within its model's default bounds.
fn robot() -> impl Strategy<Value = Robot> {
    (
        any::<bool>(),
        0.3..3.7f64,
        0.3..3.7f64,
        -PI..PI,
        -1.0..1.0f64,
        -1.0..1.0f64,
    )
        .prop_map(|(unicycle, x, y, theta, a, b)| {
            if unicycle {
                Robot {
                    model: Model::KinematicUnicycle,
                    x: vec![x, y, theta],
                    u_nom: vec![a, 2.0 * b],
                }
            } else {
                Robot::si(x, y, [5.0 * a, 5.0 * b])
            }
        })
}

/// An obstacle: a rectangle of sides 0.2–0.8 m in the box.
fn obstacle() -> impl Strategy<Value = ConvexPolygon> {
    (0.2..0.8f64, 0.2..0.8f64, 0.4..3.6f64, 0.4..3.6f64).prop_map(|(w, h, x, y)| {
        ConvexPolygon::rectangle(w, h)
            .unwrap()
            .translated([x, y].into())
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Test 4: random scenes of 2–6 robots (single integrators and kinematic unicycles)
    /// and two obstacles, random gains and margins: the joint filter never panics, tests
    /// 1–2's checks hold, and every pair that may be joined is.
    #[test]
    fn joint_steps_keep_every_pair_and_cost_no_more(
        robots in prop::collection::vec(robot(), 2..=6),
        obstacles in prop::collection::vec(obstacle(), 2),
        gamma in 0.5..3.0f64,
        d_safe in 0.0..0.1f64,
        epsilon in 0.0..0.05f64,
    ) {
        let cbf = CbfParams { gamma, d_safe, epsilon, ..CbfParams::default() };
        let fleet = Fleet::new(robots, &obstacles, &cbf);
        let joint = filter_jointly(&fleet.members());
        fleet.check(&joint, &cbf)?;
        // Every pair with both halves, both robots `Optimal`, is joined and solved: the
        // joint QP of such robots is feasible (the own steps meet it).
        let n = fleet.robots.len();
        for (i, j) in (0..n).flat_map(|i| (0..n).map(move |j| (i, j))).filter(|(i, j)| i != j) {
            let optimal = |i: usize| fleet.steps[i].status == FilterStatus::Optimal;
            let halves = fleet.pair_barrier(i, j).is_some() && fleet.pair_barrier(j, i).is_some();
            prop_assert!(!(optimal(i) && optimal(j) && halves) || joint[i].is_some(), "pair {i}-{j}");
        }
    }
}
