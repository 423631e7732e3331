//! Barriers, Lie derivatives and the two controllers.

use polycbf_core::cbf::{barriers, CbfOrder, CbfParams};
use polycbf_core::controller::{clf_cbf_qp, goal_clfs, safety_filter, ClfParams, FilterStatus};
use polycbf_core::model::Model;
use polycbf_core::sim::least_sd;
use polycbf_core::ConvexPolygon;
use proptest::prelude::*;

fn triangle() -> Vec<ConvexPolygon> {
    vec![ConvexPolygon::new(&[[0.6, 0.0], [-0.4, 0.45], [-0.4, -0.45]]).unwrap()]
}

fn obstacles() -> Vec<ConvexPolygon> {
    vec![
        ConvexPolygon::regular(5, 1.0).unwrap(),
        ConvexPolygon::rectangle(1.0, 3.0)
            .unwrap()
            .translated([4.0, 1.0].into()),
    ]
}

fn state(model: Model) -> impl Strategy<Value = Vec<f64>> {
    let n = model.state_dim();
    prop::collection::vec(-4.0..4.0f64, n).prop_map(move |mut x| {
        if model == Model::Unicycle {
            x[3] = x[3].abs() / 2.0;
        }
        x
    })
}

/// `∂h/∂x` and `L_f h`, `L_g h` against central differences of h along the dynamics:
/// `h(x + τ(f + g u)) − h(x − τ(f + g u))` over `2τ` equals `L_f h + L_g h u`.
fn lie_derivatives_match(model: Model, x: Vec<f64>, u: [f64; 2]) -> Result<(), TestCaseError> {
    let robot = triangle();
    let obs = obstacles();
    let params = CbfParams {
        skip_far: false,
        ..CbfParams::default()
    };
    let bs = barriers(model, &robot, &obs, &x, &params).unwrap();
    let dx = model.dynamics(&x, &u);
    let tau = 1e-6;
    for b in bs.iter().filter(|b| b.support.is_none()) {
        let h = |x: &[f64]| least_sd(model, &robot, &obs[b.against.obstacle().unwrap()], x);
        let xp: Vec<f64> = x.iter().zip(dx.iter()).map(|(a, d)| a + tau * d).collect();
        let xm: Vec<f64> = x.iter().zip(dx.iter()).map(|(a, d)| a - tau * d).collect();
        let fd = (h(&xp) - h(&xm)) / (2.0 * tau);
        let analytic = b.lf_h + b.lg_h[0] * u[0] + b.lg_h[1] * u[1];
        // Skip the measure-zero kinks: where sd is smooth, the one-step difference
        // agrees to O(tau^2 |h'''|) + O(1e-16 / tau).
        let fd_half = (h(&xp) - h(&x)) / tau;
        prop_assume!((fd - fd_half).abs() < 1e-4);
        prop_assert!(
            (fd - analytic).abs() < 1e-5,
            "{model:?} h' fd {fd} analytic {analytic}"
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn lie_derivatives_single_integrator(x in state(Model::SingleIntegrator), u0 in -5.0..5.0f64, u1 in -5.0..5.0f64) {
        lie_derivatives_match(Model::SingleIntegrator, x, [u0, u1])?;
    }

    #[test]
    fn lie_derivatives_unicycle(x in state(Model::Unicycle), u0 in -5.0..5.0f64, u1 in -8.0..8.0f64) {
        lie_derivatives_match(Model::Unicycle, x, [u0, u1])?;
    }

    #[test]
    fn lie_derivatives_kinematic_unicycle(x in state(Model::KinematicUnicycle), u0 in -1.0..1.0f64, u1 in -2.0..2.0f64) {
        lie_derivatives_match(Model::KinematicUnicycle, x, [u0, u1])?;
    }

    /// The filter never leaves the input bounds, whatever it is asked.
    #[test]
    fn filter_output_is_within_bounds(x in state(Model::Unicycle), u0 in -50.0..50.0f64, u1 in -50.0..50.0f64) {
        let params = CbfParams { gamma: 0.8, d_safe: 0.02, ..CbfParams::default() };
        let step = safety_filter(Model::Unicycle, &triangle(), &obstacles(), &x, &[u0, u1], None, &params).unwrap();
        let (lo, hi) = params.bounds(Model::Unicycle);
        for k in 0..2 {
            prop_assert!(step.u[k] >= lo[k] && step.u[k] <= hi[k], "{:?}", step.u);
        }
    }

    /// Skipping far obstacles changes nothing: the same input with and without skipping.
    #[test]
    fn skipping_far_obstacles_changes_nothing(x in state(Model::SingleIntegrator), u0 in -5.0..5.0f64, u1 in -5.0..5.0f64) {
        let skip = CbfParams { gamma: 3.0, ..CbfParams::default() };
        same_input_with_and_without_skipping(Model::SingleIntegrator, &x, [u0, u1], skip)?;
    }
}

/// The filter with far obstacles added gives the same input with and without skipping.
fn same_input_with_and_without_skipping(
    model: Model,
    x: &[f64],
    u: [f64; 2],
    skip: CbfParams,
) -> Result<(), TestCaseError> {
    let mut obs = obstacles();
    for k in 0..6 {
        obs.push(
            ConvexPolygon::regular(4, 0.5)
                .unwrap()
                .translated([30.0 + 5.0 * k as f64, -20.0].into()),
        );
    }
    let all = CbfParams {
        skip_far: false,
        ..skip.clone()
    };
    let a = safety_filter(model, &triangle(), &obs, x, &u, None, &skip).unwrap();
    let b = safety_filter(model, &triangle(), &obs, x, &u, None, &all).unwrap();
    prop_assert!(a.barriers.len() < b.barriers.len());
    // The same status; a relaxed one's violation sums more rows without skipping, so it
    // agrees to rounding (1e-9).
    match (a.status, b.status) {
        (FilterStatus::Relaxed { violation: va }, FilterStatus::Relaxed { violation: vb }) => {
            prop_assert!((va - vb).abs() < 1e-9, "violations {va} and {vb}");
        }
        (sa, sb) => prop_assert_eq!(sa, sb),
    }
    // Same QP up to constraints that are inactive everywhere in the box: the solutions
    // agree to solver tolerance.
    for k in 0..2 {
        prop_assert!((a.u[k] - b.u[k]).abs() < 1e-6, "{:?} vs {:?}", a.u, b.u);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// The unicycle's high-order constraints of far pairs are skipped only where they
    /// hold for every input: the filtered input is the same with and without skipping.
    #[test]
    fn skipping_far_obstacles_changes_nothing_high_order(
        x in state(Model::Unicycle), u0 in -5.0..5.0f64, u1 in -8.0..8.0f64,
    ) {
        let skip = CbfParams {
            order: CbfOrder::HighOrder { alpha1: 1.0, alpha2: 2.0 },
            ..CbfParams::default()
        };
        same_input_with_and_without_skipping(Model::Unicycle, &x, [u0, u1], skip)?;
    }

    /// Every skipped high-order constraint holds at every corner of the input box (so
    /// everywhere in it, being linear in u), for obstacles from 2 to 40 m away: the
    /// skip bound is sound where it is tight too. The second parameter set (weak brakes,
    /// `α1 < α2`) is where the turn row, not the high-order one, decides.
    #[test]
    fn skipped_high_order_constraints_hold_for_every_input(
        x in state(Model::Unicycle), v in 0.0..3.0f64, distances in prop::collection::vec(2.0..40.0f64, 6),
        weak_brakes in any::<bool>(),
    ) {
        let mut x = x;
        x[3] = v;
        let obs: Vec<ConvexPolygon> = distances
            .iter()
            .enumerate()
            .map(|(k, d)| {
                let phi = k as f64;
                ConvexPolygon::regular(5, 0.7)
                    .unwrap()
                    .translated([x[0] + d * phi.cos(), x[1] + d * phi.sin()].into())
            })
            .collect();
        let skip = if weak_brakes {
            CbfParams {
                order: CbfOrder::HighOrder { alpha1: 0.2, alpha2: 5.0 },
                u_min: Some(vec![-5.0, -0.01]),
                u_max: Some(vec![5.0, 0.01]),
                ..CbfParams::default()
            }
        } else {
            CbfParams {
                order: CbfOrder::HighOrder { alpha1: 1.0, alpha2: 2.0 },
                ..CbfParams::default()
            }
        };
        let all = CbfParams { skip_far: false, ..skip.clone() };
        let kept = barriers(Model::Unicycle, &triangle(), &obs, &x, &skip).unwrap();
        let every = barriers(Model::Unicycle, &triangle(), &obs, &x, &all).unwrap();
        let (lo, hi) = skip.bounds(Model::Unicycle);
        // Support barriers stand for a kink of sd, which matters only near d_safe: a
        // skipped pair is provably farther, and its supports go with it.
        for b in every
            .iter()
            .filter(|b| b.support.is_none() && kept.iter().all(|k| k.against != b.against))
        {
            for u in [[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]] {
                prop_assert!(b.violation(&u) == 0.0, "{:?} sd {} violated at {:?}", b.against, b.sd, u);
            }
        }
    }
}

/// The CLF Lie derivatives match finite differences of V along the dynamics.
#[test]
fn clf_lie_derivatives() {
    let clf = ClfParams {
        goal: [5.0, 8.0],
        v_d: 2.0,
        p: 10.0,
        c: 1.0,
    };
    for (model, x) in [
        (Model::SingleIntegrator, vec![-1.0, 0.5]),
        (Model::Unicycle, vec![0.3, -0.2, 0.4, 1.1]),
        (Model::KinematicUnicycle, vec![0.3, -0.2, 0.4]),
    ] {
        let u = [0.7, -0.4];
        let dx = model.dynamics(&x, &u);
        let v = |x: &[f64]| {
            goal_clfs(model, x, &clf)
                .iter()
                .map(|c| c.v)
                .collect::<Vec<_>>()
        };
        let tau = 1e-6;
        let xp: Vec<f64> = x.iter().zip(dx.iter()).map(|(a, d)| a + tau * d).collect();
        let xm: Vec<f64> = x.iter().zip(dx.iter()).map(|(a, d)| a - tau * d).collect();
        for (k, c) in goal_clfs(model, &x, &clf).iter().enumerate() {
            let fd = (v(&xp)[k] - v(&xm)[k]) / (2.0 * tau);
            let analytic = c.lf_v + c.lg_v[0] * u[0] + c.lg_v[1] * u[1];
            assert!(
                (fd - analytic).abs() < 1e-6,
                "{model:?} V{k}: fd {fd} analytic {analytic}"
            );
        }
    }
}

/// A robot pinned between two walls, told to move at full speed into one of them with
/// bounds too tight to obey both CBFs: the outcome is `relaxed`, with the violation.
#[test]
fn conflicting_constraints_are_relaxed_not_a_panic() {
    let robot = vec![ConvexPolygon::rectangle(1.0, 1.0).unwrap()];
    // Each wall overlaps the robot by 0.45; epsilon demands both h grow at once, which
    // needs moving away from both walls at once.
    let walls = vec![
        ConvexPolygon::rectangle(1.0, 4.0)
            .unwrap()
            .translated([-0.55, 0.0].into()),
        ConvexPolygon::rectangle(1.0, 4.0)
            .unwrap()
            .translated([0.55, 0.0].into()),
    ];
    let params = CbfParams {
        gamma: 1.0,
        epsilon: 0.5,
        ..CbfParams::default()
    };
    let step = safety_filter(
        Model::SingleIntegrator,
        &robot,
        &walls,
        &[0.0, 0.0],
        &[5.0, 0.0],
        None,
        &params,
    )
    .unwrap();
    match step.status {
        FilterStatus::Relaxed { violation } => assert!(violation > 0.0),
        other => panic!("expected relaxed, got {other:?}"),
    }
    assert!(step.u.iter().all(|u| u.abs() <= 5.0));
}

/// A NaN state and a wrong dimension are errors, not statuses.
#[test]
fn bad_states_are_errors() {
    let filter = |x: &[f64], u: &[f64], p: &CbfParams| {
        safety_filter(Model::Unicycle, &triangle(), &obstacles(), x, u, None, p)
    };
    let params = CbfParams::default();
    assert!(filter(&[0.0, f64::NAN, 0.0, 0.0], &[0.0, 0.0], &params).is_err());
    assert!(filter(&[0.0, 0.0, 0.0], &[0.0, 0.0], &params).is_err());
    assert!(filter(&[3.0, 3.0, 0.0, 0.0], &[0.0], &params).is_err());
    let bad = CbfParams {
        gamma: -1.0,
        ..CbfParams::default()
    };
    let err = filter(&[3.0, 3.0, 0.0, 0.0], &[0.0, 0.0], &bad).unwrap_err();
    assert!(err.to_string().contains("gamma"), "{err}");
}

/// The high-order constraint involves the unicycle's acceleration; the first-order one
/// does not (relative degree 2 in a).
#[test]
fn high_order_constraint_reaches_the_acceleration() {
    let x = [2.0, 0.3, 3.0, 1.5];
    let first = barriers(
        Model::Unicycle,
        &triangle(),
        &obstacles(),
        &x,
        &CbfParams {
            skip_far: false,
            ..CbfParams::default()
        },
    )
    .unwrap();
    assert!(first.iter().all(|b| b.lhs[1] == 0.0));
    let high = CbfParams {
        order: CbfOrder::HighOrder {
            alpha1: 1.0,
            alpha2: 1.0,
        },
        ..CbfParams::default()
    };
    let hocbf = barriers(Model::Unicycle, &triangle(), &obstacles(), &x, &high).unwrap();
    assert!(hocbf.iter().any(|b| b.lhs[1].abs() > 1e-3));
}

/// Case I's CLF-CBF-QP far from the goal and any obstacle saturates towards the goal:
/// V is large, so both components sit at their bounds (5, 5), exactly.
#[test]
fn clf_cbf_qp_heads_for_the_goal() {
    let clf = ClfParams {
        goal: [5.0, 8.0],
        v_d: 0.0,
        p: 10.0,
        c: 1.0,
    };
    let params = CbfParams {
        gamma: 3.0,
        u_min: Some(vec![-5.0; 2]),
        u_max: Some(vec![5.0; 2]),
        ..CbfParams::default()
    };
    let step = clf_cbf_qp(
        Model::SingleIntegrator,
        &triangle(),
        &[],
        &[-5.0, -5.0],
        &clf,
        &params,
    )
    .unwrap();
    assert_eq!(step.status, FilterStatus::Optimal);
    assert_eq!(step.u, vec![5.0, 5.0]);
}

/// `ψ₁ = L_f h + α₁ h` of every pair at `x`, from the first-order barriers.
fn psi1(x: &[f64], alpha1: f64) -> Vec<f64> {
    let params = CbfParams {
        skip_far: false,
        ..CbfParams::default()
    };
    barriers(Model::Unicycle, &triangle(), &obstacles(), x, &params)
        .unwrap()
        .iter()
        .filter(|b| b.support.is_none())
        .map(|b| b.lf_h + alpha1 * b.h)
        .collect()
}

/// Central differences of ψ₁ along coordinate `k`, with step `step`.
fn dpsi1(x: &[f64], k: usize, step: f64, alpha1: f64) -> Vec<f64> {
    let (mut plus, mut minus) = (x.to_vec(), x.to_vec());
    plus[k] += step;
    minus[k] -= step;
    psi1(&plus, alpha1)
        .iter()
        .zip(psi1(&minus, alpha1))
        .map(|(p, m)| (p - m) / (2.0 * step))
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 500, ..ProptestConfig::default() })]

    /// The high-order constraint `L_g ψ₁ u >= ε − L_f ψ₁ − α₂ ψ₁`, with `∂ψ₁/∂x` taken
    /// analytically (normal Jacobian of the signed distance), against central differences
    /// of ψ₁. Where the differences at steps 1e-5 and 5e-6 disagree by over 1e-7 the state
    /// sits by a kink (an active set changing) and is left out; elsewhere the two agree
    /// to 1e-5.
    #[test]
    fn high_order_constraint_matches_finite_differences(x in state(Model::Unicycle)) {
        let (alpha1, alpha2) = (1.0, 2.0);
        let params = CbfParams {
            skip_far: false,
            order: CbfOrder::HighOrder { alpha1, alpha2 },
            ..CbfParams::default()
        };
        let high = barriers(Model::Unicycle, &triangle(), &obstacles(), &x, &params).unwrap();
        let high: Vec<_> = high.into_iter().filter(|b| b.support.is_none()).collect();
        let psi = psi1(&x, alpha1);
        let fd: Vec<Vec<f64>> = (0..4).map(|k| dpsi1(&x, k, 1e-5, alpha1)).collect();
        let check: Vec<Vec<f64>> = (0..4).map(|k| dpsi1(&x, k, 5e-6, alpha1)).collect();
        let f = Model::Unicycle.f(&x);
        let g = Model::Unicycle.g(&x);
        for (i, b) in high.iter().enumerate() {
            if (0..4).any(|k| (fd[k][i] - check[k][i]).abs() > 1e-7) || b.sd.abs() < 0.05 {
                continue;
            }
            let d = nalgebra::DVector::from_fn(4, |k, _| fd[k][i]);
            let lg = g.transpose() * &d;
            let rhs = params.epsilon - d.dot(&f) - alpha2 * psi[i];
            prop_assert!((b.lhs - &lg).norm() < 1e-5, "lhs {} fd {}", b.lhs, lg);
            prop_assert!((b.rhs - rhs).abs() < 1e-5, "rhs {} fd {}", b.rhs, rhs);
        }
    }
}

/// Every gap between an edge's line and a vertex of the other polygon, the robot at `x`:
/// each obstacle edge against each robot vertex, then each robot edge against each
/// obstacle vertex. Brute force, from the placed polygons.
fn gaps(model: Model, robot: &ConvexPolygon, obstacle: &ConvexPolygon, x: &[f64]) -> Vec<f64> {
    let pose = model.pose(x);
    let placed = robot.transformed([pose.x, pose.y].into(), pose.theta);
    let mut out = Vec::new();
    for (a, b) in [(obstacle, &placed), (&placed, obstacle)] {
        for (n, c) in a.normals().iter().zip(a.offsets()) {
            out.extend(b.vertices().iter().map(|v| n.dot(&v.coords) - c));
        }
    }
    out
}

/// A support barrier's value is one of the brute-force gaps, and its Lie derivatives
/// match central differences of that gap along the dynamics (to 1e-6, step 1e-6); where
/// several gaps tie, one of them must match.
fn support_barriers_match_their_gaps(
    model: Model,
    x: Vec<f64>,
    u: [f64; 2],
) -> Result<(), TestCaseError> {
    let robot = triangle();
    let params = CbfParams {
        skip_far: false,
        gamma: 0.5,
        ..CbfParams::default()
    };
    let bs = barriers(model, &robot, &obstacles(), &x, &params).unwrap();
    let dx = model.dynamics(&x, &u);
    let tau = 1e-6;
    let moved = |s: f64| -> Vec<f64> { x.iter().zip(dx.iter()).map(|(a, d)| a + s * d).collect() };
    for b in bs.iter().filter(|b| b.support.is_some()) {
        let obstacle = &obstacles()[b.against.obstacle().unwrap()];
        let here = gaps(model, &robot[0], obstacle, &x);
        let plus = gaps(model, &robot[0], obstacle, &moved(tau));
        let minus = gaps(model, &robot[0], obstacle, &moved(-tau));
        let analytic = b.lf_h + b.lg_h[0] * u[0] + b.lg_h[1] * u[1];
        let matches = (0..here.len())
            .filter(|&i| (here[i] - b.sd).abs() < 1e-12)
            .any(|i| ((plus[i] - minus[i]) / (2.0 * tau) - analytic).abs() < 1e-6);
        prop_assert!(
            matches,
            "{model:?} support {:?} sd {} d/dt {analytic}",
            b.support,
            b.sd
        );
        prop_assert!(b.sd >= least_sd(model, &robot, obstacle, &x) - 1e-12);
    }
    Ok(())
}

/// A triangle whose back edge (length 0.9) is within `tilt` of parallel to a long wall,
/// `gap` from it.
fn by_the_wall(gap: f64, tilt: f64) -> (Vec<f64>, ConvexPolygon) {
    // At θ = 0 the back edge is the line x = −0.4 of the body: put the wall left of it.
    let wall = ConvexPolygon::rectangle(1.0, 6.0)
        .unwrap()
        .translated([-0.4 - gap - 0.5, 0.0].into());
    (vec![0.0, 0.0, tilt], wall)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 500, ..ProptestConfig::default() })]

    #[test]
    fn support_barriers_kinematic_unicycle(x in state(Model::KinematicUnicycle), u0 in -1.0..1.0f64, u1 in -2.0..2.0f64) {
        support_barriers_match_their_gaps(Model::KinematicUnicycle, x, [u0, u1])?;
    }

    #[test]
    fn support_barriers_unicycle(x in state(Model::Unicycle), u0 in -5.0..5.0f64, u1 in -8.0..8.0f64) {
        support_barriers_match_their_gaps(Model::Unicycle, x, [u0, u1])?;
    }

    /// Turning with its back edge nearly parallel to a wall hands the closest point from
    /// one back vertex to the other within a step. The filtered input, held for a step of
    /// 10 ms, keeps `sd` above what the barrier condition allows,
    /// `sd − dt (γ (sd − d_safe) − ε)`, up to the step's curvature (5e-4 m: the gaps'
    /// second derivatives are below 5 m/s² here). With the closest vertex's gradient
    /// alone, a step that turned towards the wall lost 4.8 mm beyond that.
    #[test]
    fn turning_by_a_wall_keeps_the_barrier_condition(
        gap in 0.06..0.3f64,
        tilt in -0.05..0.05f64,
        v in -1.0..1.0f64,
        omega in -2.0..2.0f64,
    ) {
        let model = Model::KinematicUnicycle;
        let (x, wall) = by_the_wall(gap, tilt);
        let params = CbfParams { gamma: 2.0, d_safe: 0.05, ..CbfParams::default() };
        let step = safety_filter(model, &triangle(), std::slice::from_ref(&wall), &x, &[v, omega], None, &params).unwrap();
        prop_assume!(step.status == FilterStatus::Optimal);
        let dt = 0.01;
        let next = polycbf_core::sim::step(model, &x, &step.u, dt, 4);
        let sd = least_sd(model, &triangle(), &wall, &x);
        let after = least_sd(model, &triangle(), &wall, &next);
        let allowed = sd - dt * (params.gamma * (sd - params.d_safe) - params.epsilon);
        prop_assert!(after >= allowed - 5e-4, "sd {sd} -> {after}, allowed {allowed}, u {:?}", step.u);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 500, ..ProptestConfig::default() })]

    /// A slow unicycle by a wall, told to turn hard: the high-order constraint alone
    /// (`ψ1 = L_f h + α1 h` leaves the turn rate out) would let it swing a corner into
    /// the wall at `|∂h/∂θ| ω`, up to 25 mm in a 10 ms step. With the turn row, where
    /// `ψ1 >= ε / α2`, a step of the filtered input keeps
    /// `sd >= sd − dt (α1 (sd − d_safe) − ε / α2)` up to the step's curvature (2 mm:
    /// accelerations up to 8 m/s², turns up to 5 rad/s).
    #[test]
    fn turning_by_a_wall_keeps_the_high_order_barrier(
        gap in 0.06..0.3f64,
        tilt in -0.5..0.5f64,
        v in -0.1..0.1f64,
        omega in -5.0..5.0f64,
        accel in -8.0..8.0f64,
    ) {
        let model = Model::Unicycle;
        let (mut x, wall) = by_the_wall(gap, tilt);
        x.push(v);
        let (alpha1, alpha2) = (1.0, 2.0);
        let params = CbfParams {
            d_safe: 0.05,
            epsilon: 0.01,
            order: CbfOrder::HighOrder { alpha1, alpha2 },
            ..CbfParams::default()
        };
        let step = safety_filter(model, &triangle(), std::slice::from_ref(&wall), &x, &[omega, accel], None, &params).unwrap();
        prop_assume!(step.status == FilterStatus::Optimal);
        let pair = step.barriers.iter().find(|b| b.support.is_none()).unwrap();
        prop_assume!(pair.lf_h + alpha1 * pair.h >= params.epsilon / alpha2);
        let dt = 0.01;
        let next = polycbf_core::sim::step(model, &x, &step.u, dt, 4);
        let sd = least_sd(model, &triangle(), &wall, &x);
        let after = least_sd(model, &triangle(), &wall, &next);
        let allowed = sd - dt * (alpha1 * (sd - params.d_safe) - params.epsilon / alpha2);
        prop_assert!(after >= allowed - 2e-3, "sd {sd} -> {after}, allowed {allowed}, u {:?}", step.u);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// The high-order constraint of a support barrier against differences of its gap:
    /// `ψ₁ = (gap(x + τ f) − gap(x − τ f)) / 2τ + α₁ gap`, then `∂ψ₁/∂x` by central
    /// differences (step 1e-4), to 1e-5. A gap is affine in the pose's position and `f`
    /// moves only the position, so the inner difference is exact for any τ: τ = 0.1 keeps
    /// its rounding at 1e-14 (at τ = 1e-6 the rounding of gaps about 3 m, divided by both
    /// steps, reached 2e-5 in a saved case). The outer difference is accurate to O(1e-8).
    #[test]
    fn high_order_support_barriers_match_their_gaps(x in state(Model::Unicycle)) {
        let model = Model::Unicycle;
        let (alpha1, alpha2) = (1.0, 2.0);
        let params = CbfParams {
            skip_far: false,
            gamma: 0.5,
            order: CbfOrder::HighOrder { alpha1, alpha2 },
            ..CbfParams::default()
        };
        let robot = triangle();
        let bs = barriers(model, &robot, &obstacles(), &x, &params).unwrap();
        let f = model.f(&x);
        let g = model.g(&x);
        for b in bs.iter().filter(|b| b.support.is_some()) {
            let obstacle = &obstacles()[b.against.obstacle().unwrap()];
            let here = gaps(model, &robot[0], obstacle, &x);
            let psi = |x: &[f64], i: usize| {
                let f = model.f(x);
                let at = |s: f64| -> Vec<f64> { x.iter().zip(f.iter()).map(|(a, d)| a + s * d).collect() };
                let tau = 0.1;
                (gaps(model, &robot[0], obstacle, &at(tau))[i]
                    - gaps(model, &robot[0], obstacle, &at(-tau))[i]) / (2.0 * tau)
                    + alpha1 * gaps(model, &robot[0], obstacle, x)[i]
            };
            let matches = (0..here.len())
                .filter(|&i| (here[i] - b.sd).abs() < 1e-12)
                .any(|i| {
                    let d = nalgebra::DVector::from_fn(4, |k, _| {
                        let (mut p, mut m) = (x.clone(), x.clone());
                        p[k] += 1e-4;
                        m[k] -= 1e-4;
                        (psi(&p, i) - psi(&m, i)) / 2e-4
                    });
                    let lhs = g.transpose() * &d;
                    let rhs = params.epsilon - d.dot(&f) - alpha2 * psi(&x, i);
                    (b.lhs - lhs).norm() < 1e-5 && (b.rhs - rhs).abs() < 1e-5
                });
            prop_assert!(matches, "support {:?} sd {} lhs {} rhs {}", b.support, b.sd, b.lhs, b.rhs);
        }
    }
}
