//! Barriers against movers: each row's prediction of `ḣ` (first order) or `ψ̇1` (high
//! order) against the rate measured along a short simulated step of both bodies, the
//! far-pair skip, and the errors of bad movers.

mod common;

use common::*;
use nalgebra::Vector2;
use polycbf_core::cbf::share::HALF;
use polycbf_core::cbf::{
    barriers_among, Against, Barrier, BarrierError, CbfOrder, CbfParams, Mover, MoverKind, Scene,
};
use polycbf_core::model::Model;
use polycbf_core::sim::step;
use polycbf_core::{signed_distance_posed, ConvexPolygon, Feature, Pose, SdOptions};
use proptest::prelude::*;

/// Half the simulated step. Rates are central differences over `±DT` and `±DT / 2`,
/// Richardson-extrapolated: they err by O(DT⁴ |h⁽⁵⁾|) plus h's rounding over `DT`. A
/// unicycle turning at 5 rad/s swings a 3.5 m lever at 17 m/s, and at a CO vertex
/// `h⁽⁵⁾ ~ rate⁵ / sd⁴`: with sd >= 0.05 (closer pairs are left out) that is 2e-9; the
/// rounding is 1e-15 · 10 / 5e-6, 2e-9. (The plain central difference was 1.1e-6 off on
/// such a case.)
const DT: f64 = 1e-5;

/// The rows' predictions of `ḣ` agree with the measured rate to 1e-6, a hundred times
/// the error bound above.
const RATE_TOL: f64 = 1e-6;

/// Tolerance of the high-order checks: `ψ1` holds the normal, whose rate grows as `1/sd`
/// at a CO vertex, so each of its derivatives carries one more `1/sd` (20) than h's, and
/// its rounding (1e-13, from the normal) over `DT` adds 2e-8.
const PSI_TOL: f64 = 1e-5;

/// Pairs closer than this are left out of the rate checks (see [`DT`]).
const MIN_SD: f64 = 0.05;

/// `d/dt` at 0 of `at(t)`, the extrapolated central difference of [`DT`].
fn rate(at: impl Fn(f64) -> f64) -> f64 {
    let central = |h: f64| (at(h) - at(-h)) / (2.0 * h);
    (4.0 * central(DT / 2.0) - central(DT)) / 3.0
}

/// A robot of `model` with shape, state and input.
#[derive(Debug, Clone)]
struct Body {
    model: Model,
    shape: ConvexPolygon,
    x: Vec<f64>,
    u: Vec<f64>,
}

impl Body {
    fn pose(&self) -> Pose {
        self.model.pose(&self.x)
    }

    /// The body `dt` later (or earlier), its input held.
    fn stepped(&self, dt: f64) -> Body {
        Body {
            x: step(self.model, &self.x, &self.u, dt, 1),
            ..self.clone()
        }
    }

    fn drift(&self) -> Vector2<f64> {
        self.model.position_drift(&self.x)
    }

    /// This body as another's peer (or agent, moving at its drift velocity).
    fn mover(&self, kind: MoverKind, clearance: f64) -> Mover<'_> {
        Mover {
            shape: &self.shape,
            pose: self.pose(),
            velocity: self.drift(),
            clearance,
            kind,
            share: HALF,
        }
    }

    /// The barrier of this body against `movers[0]`, its own (not a support barrier).
    fn barrier(&self, movers: &[Mover<'_>], params: &CbfParams) -> Barrier {
        let scene = Scene {
            movers,
            known: &[],
            ..Scene::default()
        };
        let all = barriers_among(
            self.model,
            std::slice::from_ref(&self.shape),
            &scene,
            &self.x,
            params,
        )
        .unwrap();
        all.into_iter().find(|b| b.support.is_none()).unwrap()
    }
}

/// `lhs · u − rhs`: how far the row holds.
fn slack((lhs, rhs): (Vector2<f64>, f64), u: &[f64]) -> f64 {
    lhs[0] * u[0] + lhs[1] * u[1] - rhs
}

/// A body of `model`: a shape, a state near the origin, an input in the default bounds.
fn body(model: Model) -> impl Strategy<Value = Body> {
    let (lo, hi) = model.bound_slices();
    (
        convex_polygon(6),
        prop::collection::vec(-4.0..4.0f64, model.state_dim()),
        lo[0]..hi[0],
        lo[1]..hi[1],
    )
        .prop_map(move |(shape, mut x, u0, u1)| {
            if model == Model::Unicycle {
                x[3] /= 3.0;
            }
            Body {
                model,
                shape,
                x,
                u: vec![u0, u1],
            }
        })
}

/// The pair's active features and side at the pose of `i` and of the mover.
fn signature(i: &Body, shape: &ConvexPolygon, pose: Pose) -> (bool, Vec<Feature>) {
    let s = signed_distance_posed(&i.shape, i.pose(), shape, pose, &SdOptions::default()).unwrap();
    (s.sd < 0.0, s.active.features().collect())
}

/// A mover's pose at time `t`: a peer's by its own step, an agent's moved by `v t`.
type Motion<'a> = &'a dyn Fn(f64) -> Pose;

/// Whether the pair keeps its active features over `±DT` and is at least [`MIN_SD`]
/// apart: sd is smooth there and the differences accurate.
fn smooth(i: &Body, shape: &ConvexPolygon, at: Motion<'_>) -> bool {
    let sig = signature(i, shape, at(0.0));
    oracle(i, shape, at(0.0)).abs() >= MIN_SD
        && [DT, -DT]
            .iter()
            .all(|&t| signature(&i.stepped(t), shape, at(t)) == sig)
}

/// `sd` between `i` and a mover by the brute-force oracle.
fn oracle(i: &Body, shape: &ConvexPolygon, pose: Pose) -> f64 {
    oracle_sd_posed(&i.shape, i.pose(), shape, pose)
}

/// The measured `ḣ` of `i` against a mover moving as `at` says.
fn h_rate(i: &Body, shape: &ConvexPolygon, at: Motion<'_>) -> f64 {
    rate(|t| oracle(&i.stepped(t), shape, at(t)))
}

/// `ψ1 = ∇_i h · f_i − n · v_m + α1 h`, from the posed signed distance (checked on its own
/// in `posed.rs`), not from the barrier.
fn psi1(
    i: &Body,
    shape: &ConvexPolygon,
    pose: Pose,
    v_m: Vector2<f64>,
    clearance: f64,
    alpha1: f64,
) -> f64 {
    let s = signed_distance_posed(&i.shape, i.pose(), shape, pose, &SdOptions::default()).unwrap();
    s.normal.dot(&(i.drift() - v_m)) + alpha1 * (s.sd - clearance)
}

/// Moves an agent's pose by `v dt`; it does not turn.
fn drifted(pose: Pose, v: Vector2<f64>, dt: f64) -> Pose {
    Pose::new(pose.x + v.x * dt, pose.y + v.y * dt, pose.theta)
}

fn first_order(gamma: f64) -> CbfParams {
    CbfParams {
        gamma,
        epsilon: 0.05,
        skip_far: false,
        ..CbfParams::default()
    }
}

fn high_order(alpha1: f64, alpha2: f64) -> CbfParams {
    CbfParams {
        order: CbfOrder::HighOrder { alpha1, alpha2 },
        epsilon: 0.05,
        skip_far: false,
        ..CbfParams::default()
    }
}

fn agent(shape: &ConvexPolygon, pose: Pose, velocity: Vector2<f64>, clearance: f64) -> Mover<'_> {
    Mover {
        shape,
        pose,
        velocity,
        clearance,
        kind: MoverKind::Agent,
        share: HALF,
    }
}

/// Two peers, first order: robot i's row and robot j's add up to `ḣ + γ h − ε`, `ḣ`
/// measured with both bodies stepped.
fn peer_rows_add_up(i: Body, j: Body, gamma: f64, clearance: f64) -> Result<(), TestCaseError> {
    let params = first_order(gamma);
    let bi = i.barrier(&[j.mover(MoverKind::Peer, clearance)], &params);
    let bj = j.barrier(&[i.mover(MoverKind::Peer, clearance)], &params);
    prop_assert_eq!(
        (bi.against, bj.against),
        (Against::Peer(0), Against::Peer(0))
    );
    let at = |t: f64| j.stepped(t).pose();
    prop_assume!(smooth(&i, &j.shape, &at));
    let measured = h_rate(&i, &j.shape, &at);
    let h = oracle(&i, &j.shape, j.pose()) - clearance;
    let predicted =
        slack((bi.lhs, bi.rhs), &i.u) + slack((bj.lhs, bj.rhs), &j.u) - gamma * h + 0.05;
    prop_assert!(
        (measured - predicted).abs() < RATE_TOL,
        "ḣ measured {} predicted {}",
        measured,
        predicted
    );
    // Both sides see the same h, to the oracle's tolerance of `posed.rs`.
    prop_assert!(
        (bi.h - h).abs() < 1e-8 && (bj.h - h).abs() < 1e-8,
        "{} {} {}",
        bi.h,
        bj.h,
        h
    );
    Ok(())
}

/// An agent moving at `v`, first order: the row is `ḣ + γ h − ε`, `ḣ` measured with the
/// robot stepped and the agent moved by `v dt`.
fn agent_row_predicts(
    i: Body,
    shape: ConvexPolygon,
    pose: Pose,
    v: Vector2<f64>,
    gamma: f64,
) -> Result<(), TestCaseError> {
    let params = first_order(gamma);
    let b = i.barrier(&[agent(&shape, pose, v, 0.1)], &params);
    prop_assert_eq!(b.against, Against::Agent(0));
    let at = |t: f64| drifted(pose, v, t);
    prop_assume!(smooth(&i, &shape, &at));
    let measured = h_rate(&i, &shape, &at);
    let h = oracle(&i, &shape, pose) - 0.1;
    let predicted = slack((b.lhs, b.rhs), &i.u) - gamma * h + 0.05;
    prop_assert!(
        (measured - predicted).abs() < RATE_TOL,
        "ḣ measured {} predicted {}",
        measured,
        predicted
    );
    Ok(())
}

/// Two unicycle peers, high order: the two rows add up to `ψ̇1 + α2 ψ1 − ε`, and the two
/// turn rows' left sides to `ḣ − (ψ1 − α1 h)`, each turn row's right side half of
/// `min(0, ε / α2 − ψ1)`.
fn high_order_peer_rows_add_up(i: Body, j: Body, a1: f64, a2: f64) -> Result<(), TestCaseError> {
    let (params, clearance) = (high_order(a1, a2), 0.05);
    let bi = i.barrier(&[j.mover(MoverKind::Peer, clearance)], &params);
    let bj = j.barrier(&[i.mover(MoverKind::Peer, clearance)], &params);
    let at = |t: f64| j.stepped(t).pose();
    prop_assume!(smooth(&i, &j.shape, &at));
    let psi = |a: &Body, b: &Body| psi1(a, &b.shape, b.pose(), b.drift(), clearance, a1);
    let here = psi(&i, &j);
    // ψ1 is the same seen from either side, to rounding of the normals (1e-9).
    prop_assert!(
        (here - psi(&j, &i)).abs() < 1e-9,
        "ψ1 {} from j {}",
        here,
        psi(&j, &i)
    );
    let measured = rate(|t| psi(&i.stepped(t), &j.stepped(t)));
    let predicted =
        slack((bi.lhs, bi.rhs), &i.u) + slack((bj.lhs, bj.rhs), &j.u) - a2 * here + 0.05;
    prop_assert!(
        (measured - predicted).abs() < PSI_TOL,
        "ψ̇1 measured {} predicted {}",
        measured,
        predicted
    );
    let (ti, tj) = (bi.turn.unwrap(), bj.turn.unwrap());
    let h_dot = h_rate(&i, &j.shape, &at);
    let turned = slack((ti.0, 0.0), &i.u) + slack((tj.0, 0.0), &j.u);
    let drift = here - a1 * bi.h;
    prop_assert!(
        (h_dot - drift - turned).abs() < RATE_TOL,
        "ḣ {} ψ1 − α1 h {} turn {}",
        h_dot,
        drift,
        turned
    );
    // Each turn row's right side, from ψ1 as computed here: to rounding (1e-9).
    let room = 0.5 * (0.05 / a2 - here).min(0.0);
    prop_assert!(
        (ti.1 - room).abs() < 1e-9 && (tj.1 - room).abs() < 1e-9,
        "{} {} {}",
        ti.1,
        tj.1,
        room
    );
    Ok(())
}

/// A unicycle and an agent at constant velocity, high order: the row is
/// `ψ̇1 + α2 ψ1 − ε` with `ψ̇1` measured as the agent moves, and the turn row's right side
/// `min(0, ε / α2 − ψ1)`.
fn high_order_agent_row_predicts(
    i: Body,
    shape: ConvexPolygon,
    pose: Pose,
    v: Vector2<f64>,
    a1: f64,
    a2: f64,
) -> Result<(), TestCaseError> {
    let (params, clearance) = (high_order(a1, a2), 0.1);
    let b = i.barrier(&[agent(&shape, pose, v, clearance)], &params);
    let at = |t: f64| drifted(pose, v, t);
    prop_assume!(smooth(&i, &shape, &at));
    let here = psi1(&i, &shape, pose, v, clearance, a1);
    let measured = rate(|t| psi1(&i.stepped(t), &shape, at(t), v, clearance, a1));
    let predicted = slack((b.lhs, b.rhs), &i.u) - a2 * here + 0.05;
    prop_assert!(
        (measured - predicted).abs() < PSI_TOL,
        "ψ̇1 measured {} predicted {}",
        measured,
        predicted
    );
    let (lhs, room) = b.turn.unwrap();
    prop_assert!((room - (0.05 / a2 - here).min(0.0)).abs() < 1e-9);
    let turned = slack((lhs, 0.0), &i.u);
    let h_dot = h_rate(&i, &shape, &at);
    prop_assert!(
        (h_dot - (here - a1 * b.h) - turned).abs() < RATE_TOL,
        "ḣ {} turn {}",
        h_dot,
        turned
    );
    Ok(())
}

fn pose() -> impl Strategy<Value = Pose> {
    pose_near()
}

fn velocity() -> impl Strategy<Value = Vector2<f64>> {
    (-1.5..1.5f64, -1.5..1.5f64).prop_map(|(x, y)| Vector2::new(x, y))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1500, ..ProptestConfig::default() })]

    #[test]
    fn peer_rows_add_up_single_integrators(i in body(Model::SingleIntegrator), j in body(Model::SingleIntegrator), gamma in 0.2..5.0f64) {
        peer_rows_add_up(i, j, gamma, 0.05)?;
    }

    #[test]
    fn peer_rows_add_up_kinematic_unicycles(i in body(Model::KinematicUnicycle), j in body(Model::KinematicUnicycle), gamma in 0.2..5.0f64) {
        peer_rows_add_up(i, j, gamma, 0.05)?;
    }

    /// Peers of different models share as well: each row is its own robot's.
    #[test]
    fn peer_rows_add_up_across_models(i in body(Model::SingleIntegrator), j in body(Model::KinematicUnicycle), gamma in 0.2..5.0f64) {
        peer_rows_add_up(i, j, gamma, 0.2)?;
    }

    #[test]
    fn agent_row_predicts_single_integrator(i in body(Model::SingleIntegrator), shape in convex_polygon(6), p in pose(), v in velocity(), gamma in 0.2..5.0f64) {
        agent_row_predicts(i, shape, p, v, gamma)?;
    }

    #[test]
    fn agent_row_predicts_kinematic_unicycle(i in body(Model::KinematicUnicycle), shape in convex_polygon(6), p in pose(), v in velocity(), gamma in 0.2..5.0f64) {
        agent_row_predicts(i, shape, p, v, gamma)?;
    }

    #[test]
    fn high_order_peer_rows_add_up_unicycles(i in body(Model::Unicycle), j in body(Model::Unicycle), a1 in 0.3..3.0f64, a2 in 0.3..3.0f64) {
        high_order_peer_rows_add_up(i, j, a1, a2)?;
    }

    #[test]
    fn high_order_agent_row_predicts_unicycle(i in body(Model::Unicycle), shape in convex_polygon(6), p in pose(), v in velocity(), a1 in 0.3..3.0f64, a2 in 0.3..3.0f64) {
        high_order_agent_row_predicts(i, shape, p, v, a1, a2)?;
    }
}

fn triangle() -> ConvexPolygon {
    ConvexPolygon::new(&[[0.6, 0.0], [-0.4, 0.45], [-0.4, -0.45]]).unwrap()
}

/// Every non-finite number of a mover, and a negative clearance, is an error naming the
/// mover and the field; nothing panics.
#[test]
fn bad_movers_are_errors_naming_them() {
    let (robot, shape) = ([triangle()], triangle());
    let good = agent(&shape, Pose::new(3.0, 0.0, 0.0), Vector2::zeros(), 0.1);
    let cases: [(&str, Mover<'_>); 9] = [
        (
            "pose.x",
            Mover {
                pose: Pose::new(f64::NAN, 0.0, 0.0),
                ..good
            },
        ),
        (
            "pose.y",
            Mover {
                pose: Pose::new(3.0, f64::INFINITY, 0.0),
                ..good
            },
        ),
        (
            "pose.theta",
            Mover {
                pose: Pose::new(3.0, 0.0, f64::NAN),
                ..good
            },
        ),
        (
            "velocity.x",
            Mover {
                velocity: Vector2::new(f64::NAN, 0.0),
                ..good
            },
        ),
        (
            "velocity.y",
            Mover {
                velocity: Vector2::new(0.0, f64::NEG_INFINITY),
                ..good
            },
        ),
        (
            "clearance",
            Mover {
                clearance: f64::NAN,
                ..good
            },
        ),
        (
            "clearance",
            Mover {
                clearance: -0.1,
                ..good
            },
        ),
        (
            "share",
            Mover {
                share: f64::NAN,
                ..good
            },
        ),
        ("share", Mover { share: 1.5, ..good }),
    ];
    for (want, bad) in cases {
        let movers = [good, bad];
        let scene = Scene {
            movers: &movers,
            known: &[],
            ..Scene::default()
        };
        let err = barriers_among(
            Model::KinematicUnicycle,
            &robot,
            &scene,
            &[0.0; 3],
            &CbfParams::default(),
        )
        .unwrap_err();
        assert!(
            matches!(err, BarrierError::Mover { index: 1, field, .. } if field == want),
            "{err}"
        );
        assert!(err.to_string().starts_with("mover 1: "), "{err}");
    }
}

/// A broad-phase candidate past the obstacles is an error, not a panic.
#[test]
fn an_unknown_candidate_obstacle_is_an_error() {
    let (robot, obstacles) = ([triangle()], [ConvexPolygon::regular(5, 1.0).unwrap()]);
    let scene = Scene {
        obstacles: &obstacles,
        near: Some(&[0, 1]),
        movers: &[],
        known: &[],
    };
    let err = barriers_among(
        Model::SingleIntegrator,
        &robot,
        &scene,
        &[3.0, 0.0],
        &CbfParams::default(),
    )
    .unwrap_err();
    assert_eq!(err, BarrierError::UnknownObstacle { index: 1, count: 1 });
}

/// Candidates name obstacles by their index in the whole slice: the barriers of a subset
/// are those of all obstacles against that subset.
#[test]
fn candidates_keep_their_obstacle_indices() {
    let robot = [triangle()];
    let obstacles: Vec<ConvexPolygon> = (0..6)
        .map(|k| {
            ConvexPolygon::regular(5, 0.5)
                .unwrap()
                .translated([1.5 * k as f64 - 3.0, 1.2].into())
        })
        .collect();
    let params = CbfParams {
        skip_far: false,
        ..CbfParams::default()
    };
    let x = [0.0, 0.0, 0.3];
    let all = barriers_among(
        Model::KinematicUnicycle,
        &robot,
        &Scene::obstacles(&obstacles),
        &x,
        &params,
    )
    .unwrap();
    let near = [4, 1];
    let scene = Scene {
        near: Some(&near),
        ..Scene::obstacles(&obstacles)
    };
    let some = barriers_among(Model::KinematicUnicycle, &robot, &scene, &x, &params).unwrap();
    let of = |k: usize| {
        all.iter()
            .filter(move |b| b.against == Against::Obstacle(k))
    };
    let want: Vec<&Barrier> = near.iter().flat_map(|&k| of(k)).collect();
    assert_eq!(some.iter().collect::<Vec<_>>(), want);
}

/// The far-pair skip leaves out only mover pairs whose rows hold for every input in the
/// bounds: each barrier the skip drops holds at every corner of the input box (the rows
/// are linear in u, so at the whole box).
fn skip_is_sound(model: Model, i: Body, movers: &[Mover<'_>]) -> Result<(), TestCaseError> {
    let robot = [i.shape.clone()];
    let scene = Scene {
        movers,
        known: &[],
        ..Scene::default()
    };
    let (params, kept) = (
        first_order(1.5),
        CbfParams {
            skip_far: true,
            ..first_order(1.5)
        },
    );
    let every = barriers_among(model, &robot, &scene, &i.x, &params).unwrap();
    let left = barriers_among(model, &robot, &scene, &i.x, &kept).unwrap();
    let (lo, hi) = model.bound_slices();
    let corners = [
        [lo[0], lo[1]],
        [lo[0], hi[1]],
        [hi[0], lo[1]],
        [hi[0], hi[1]],
    ];
    for b in every
        .iter()
        .filter(|b| b.support.is_none() && left.iter().all(|k| k.against != b.against))
    {
        for u in &corners {
            prop_assert!(
                b.violation(u) == 0.0,
                "{:?} sd {} skipped but violated at {:?}",
                b.against,
                b.sd,
                u
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    #[test]
    fn mover_skip_is_sound(
        i in body(Model::KinematicUnicycle), shapes in prop::collection::vec(convex_polygon(5), 4),
        poses in prop::collection::vec(pose_near(), 4), vs in prop::collection::vec(velocity(), 4),
        scale in 1.0..4.0f64,
    ) {
        let movers: Vec<Mover<'_>> = shapes.iter().zip(&poses).zip(&vs).enumerate().map(|(k, ((s, p), v))| Mover {
            shape: s,
            pose: Pose::new(p.x * scale, p.y * scale, p.theta),
            velocity: *v,
            clearance: 0.1,
            kind: if k % 2 == 0 { MoverKind::Peer } else { MoverKind::Agent },
            share: HALF,
        }).collect();
        skip_is_sound(Model::KinematicUnicycle, i, &movers)?;
    }
}

/// The skip thresholds of the module doc, kinematic unicycle (`|v| <= 1`, `|ω| <= 2`),
/// triangle of radius 0.602, `γ = 1`, `ε = 0`: an obstacle goes once sd exceeds
/// `1 + 0.602 · 2 = 2.2`, a peer (half the constraint) once it exceeds `2 · 2.2 = 4.4`, an
/// agent at 1 m/s once it exceeds `2.2 + 1 = 3.2`.
#[test]
fn far_movers_are_skipped_at_their_own_thresholds() {
    let (robot, box_) = ([triangle()], ConvexPolygon::rectangle(1.0, 1.0).unwrap());
    let params = CbfParams::default();
    // The box's near face at x = gap + 0.6 puts the triangle's nose `gap` away.
    let at = |gap: f64| Pose::new(gap + 0.6 + 0.5, 0.0, 0.0);
    let count = |gap: f64, kind: MoverKind| {
        let m = Mover {
            shape: &box_,
            pose: at(gap),
            velocity: Vector2::new(-1.0, 0.0),
            clearance: 0.0,
            kind,
            share: HALF,
        };
        let scene = Scene {
            movers: &[m],
            known: &[],
            ..Scene::default()
        };
        barriers_among(Model::KinematicUnicycle, &robot, &scene, &[0.0; 3], &params)
            .unwrap()
            .len()
    };
    let obstacle = |gap: f64| {
        let o = [box_.translated(at(gap).position())];
        barriers_among(
            Model::KinematicUnicycle,
            &robot,
            &Scene::obstacles(&o),
            &[0.0; 3],
            &params,
        )
        .unwrap()
        .len()
    };
    assert_eq!((obstacle(2.1), obstacle(2.3)), (1, 0));
    assert_eq!(
        (count(3.1, MoverKind::Agent), count(3.3, MoverKind::Agent)),
        (1, 0)
    );
    assert_eq!(
        (count(4.3, MoverKind::Peer), count(4.5, MoverKind::Peer)),
        (1, 0)
    );
    // High order never skips a mover.
    let high = CbfParams {
        order: CbfOrder::HighOrder {
            alpha1: 1.0,
            alpha2: 2.0,
        },
        ..CbfParams::default()
    };
    let m = Mover {
        shape: &box_,
        pose: at(50.0),
        velocity: Vector2::zeros(),
        clearance: 0.0,
        kind: MoverKind::Peer,
        share: HALF,
    };
    let scene = Scene {
        movers: &[m],
        known: &[],
        ..Scene::default()
    };
    assert_eq!(
        barriers_among(Model::Unicycle, &robot, &scene, &[0.0; 4], &high)
            .unwrap()
            .len(),
        1
    );
}
