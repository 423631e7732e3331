//! The dual active-set QP solver against Clarabel on random small problems.

use nalgebra::{DMatrix, DVector, Vector2};
use polycbf_core::qp::{planar, DenseQp, QpStatus};
use proptest::prelude::*;

fn objective(qp: &DenseQp, x: &DVector<f64>) -> f64 {
    0.5 * (x.transpose() * &qp.p * x)[0] + qp.q.dot(x)
}

fn max_violation(qp: &DenseQp, x: &DVector<f64>) -> f64 {
    let rows = qp.rows.iter().map(|(a, b)| a.dot(x) - b);
    let bounds = (0..qp.dim()).flat_map(|j| [qp.lo[j] - x[j], x[j] - qp.hi[j]]);
    rows.chain(bounds).fold(0.0, f64::max)
}

/// How much lower the objective can be at `x` than anywhere feasible, to first order, for
/// lying as far past a row or bound as `x` does: `|∇f(x)|` times that distance.
fn infeasibility_allowance(qp: &DenseQp, x: &DVector<f64>) -> f64 {
    let rows =
        (qp.rows.iter().filter(|(a, _)| a.norm() > 0.0)).map(|(a, b)| (a.dot(x) - b) / a.norm());
    let bounds = (0..qp.dim()).flat_map(|j| [qp.lo[j] - x[j], x[j] - qp.hi[j]]);
    let past = rows.chain(bounds).fold(0.0, f64::max);
    (&qp.p * x + &qp.q).norm() * past
}

/// A random problem of the control QPs' shape: diagonal positive cost, rows with a random
/// point of the box on their side (feasible) or, with `infeasible`, two opposed rows that
/// cannot both hold; and whether it is infeasible.
fn problem() -> impl Strategy<Value = (DenseQp, bool)> {
    problem_in(2..=4)
}

/// As [`problem`], in `dims` variables.
fn problem_in(dims: std::ops::RangeInclusive<usize>) -> impl Strategy<Value = (DenseQp, bool)> {
    dims.prop_flat_map(|n| {
        (
            prop::collection::vec(0.05..20.0f64, n),
            prop::collection::vec(-5.0..5.0f64, n),
            prop::collection::vec((prop::collection::vec(-1.0..1.0f64, n), 0.0..3.0f64), 0..14),
            prop::collection::vec(-1.0..1.0f64, n),
            any::<bool>(),
            any::<bool>(),
        )
    })
    .prop_map(|(diag, q, rows, x0, infeasible, boxed)| {
        let n = diag.len();
        let mut qp = DenseQp::new(n);
        qp.p = DMatrix::from_diagonal(&DVector::from_vec(diag));
        qp.q = DVector::from_vec(q);
        let x0 = DVector::from_vec(x0);
        for (a, slack) in rows {
            let a = DVector::from_vec(a);
            let b = a.dot(&x0) + slack;
            qp.rows.push((a, b));
        }
        if boxed {
            qp.lo = vec![-2.0; n];
            qp.hi = vec![2.0; n];
        }
        if infeasible {
            let mut a = DVector::zeros(n);
            a[0] = 1.0;
            qp.rows.push((a.clone(), -3.0)); // x0 <= -3
            qp.rows.push((-a, -1.0)); // x0 >= 1
        }
        (qp, infeasible)
    })
}

/// The least-violation problem with one slack per soft row: `min |u − u_ref|² + weight Σ σ²`
/// s.t. `lhs · u >= rhs` for the hard rows, `lhs · u + σ >= rhs`, `σ >= 0` for the soft
/// ones, and `lo <= u <= hi`; variables `[u; σ]`.
fn slack_form(
    hard: &[(Vector2<f64>, f64)],
    soft: &[(Vector2<f64>, f64)],
    weight: f64,
    u_ref: Vector2<f64>,
    (lo, hi): (Vector2<f64>, Vector2<f64>),
) -> DenseQp {
    let mut qp = DenseQp::new(2 + soft.len());
    qp.p[(0, 0)] = 2.0;
    qp.p[(1, 1)] = 2.0;
    qp.q[0] = -2.0 * u_ref.x;
    qp.q[1] = -2.0 * u_ref.y;
    for (l, r) in hard {
        let row = qp.rows.push_zeroed(-r);
        row[0] = -l.x;
        row[1] = -l.y;
    }
    for (i, (l, r)) in soft.iter().enumerate() {
        qp.p[(2 + i, 2 + i)] = 2.0 * weight;
        qp.lo[2 + i] = 0.0;
        let row = qp.rows.push_zeroed(-r);
        row[0] = -l.x;
        row[1] = -l.y;
        row[2 + i] = -1.0;
    }
    qp.lo[..2].copy_from_slice(lo.as_slice());
    qp.hi[..2].copy_from_slice(hi.as_slice());
    qp
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// The status the problem was built with; when solved, feasible and, where Clarabel
    /// solved it too, the same optimal value and no worse. Clarabel stops at its 1e-8 gap tolerance, so
    /// values agree to 1e-6 (relative to the objective's size). Clarabel is not the judge
    /// of feasibility: on nearly opposed rows it has called an infeasible problem solved.
    #[test]
    fn dual_active_set_matches_clarabel((qp, infeasible) in problem()) {
        let (x, status) = qp.solve_dual_active_set().expect("positive definite");
        let truth = if infeasible { QpStatus::Infeasible } else { QpStatus::Solved };
        prop_assert_eq!(status, truth);
        if status == QpStatus::Solved {
            prop_assert!(max_violation(&qp, &x) < 1e-9, "violation {}", max_violation(&qp, &x));
            let reference = qp.solve_clarabel();
            prop_assume!(reference.status == QpStatus::Solved);
            let (f, g) = (objective(&qp, &x), objective(&qp, &reference.x));
            prop_assert!((f - g).abs() < 1e-6 * (1.0 + g.abs()), "dual {f} clarabel {g}");
            // Clarabel's point may lie past a row by its tolerance, and be that much lower.
            let allowance = 1e-9 * (1.0 + g.abs()) + infeasibility_allowance(&qp, &reference.x);
            prop_assert!(f <= g + allowance, "dual {f} worse than clarabel {g} by more than {allowance}");
        }
    }
}

/// The case that made Clarabel stop at its iteration limit: a box and eight loose rows,
/// some nearly parallel, whose optimum is the unconstrained minimum.
#[test]
fn loose_nearly_parallel_rows() {
    let rows = [
        ([0.309, 0.951], 7.93),
        ([0.774, 0.633], 14.9),
        ([0.877, -0.481], 102.1),
        ([0.905, -0.425], 115.5),
        ([0.925, -0.380], 129.2),
        ([0.939, -0.343], 143.2),
        ([0.950, -0.312], 157.4),
        ([0.958, -0.286], 171.7),
    ];
    let mut qp = DenseQp::new(2);
    qp.p = DMatrix::identity(2, 2) * 2.0;
    for (a, b) in rows {
        qp.rows.push((DVector::from_row_slice(&a), b));
    }
    qp.lo = vec![-5.0; 2];
    qp.hi = vec![5.0; 2];
    let s = qp.solve();
    assert_eq!(s.status, QpStatus::Solved);
    assert_eq!(s.x, DVector::zeros(2));
}

/// Two-variable problems with a full positive definite cost whose rows come in bunches
/// of near-duplicates, as a crowd's peer barriers do: a few base rows, each repeated with
/// its normal turned by up to 1e-5 rad and its offset moved by up to 1e-7. A point of the
/// box holds every row, so each problem is feasible.
fn crowded_planar() -> impl Strategy<Value = DenseQp> {
    let base = (0.0..std::f64::consts::TAU, 0.0..1.0f64);
    let copies = prop::collection::vec((-1e-5..1e-5f64, 0.0..1e-7f64), 1..5);
    (
        (0.05..20.0f64, 0.05..20.0f64, -0.9..0.9f64),
        prop::collection::vec(-5.0..5.0f64, 2),
        prop::collection::vec((base, copies), 1..6),
        prop::collection::vec(-1.0..1.0f64, 2),
    )
        .prop_map(|((a, b, rho), q, bunches, x0)| {
            let mut qp = DenseQp::new(2);
            let c = rho * (a * b).sqrt();
            qp.p = DMatrix::from_row_slice(2, 2, &[a, c, c, b]);
            qp.q = DVector::from_vec(q);
            let x0 = DVector::from_vec(x0);
            for ((theta, slack), copies) in bunches {
                for (turn, shift) in copies {
                    let (s, c) = (theta + turn).sin_cos();
                    let a = DVector::from_vec(vec![c, s]);
                    let b = a.dot(&x0) + slack + shift;
                    qp.rows.push((a, b));
                }
            }
            qp.lo = vec![-2.0; 2];
            qp.hi = vec![2.0; 2];
            qp
        })
}

/// `x` is feasible to 1e-9 and, where Clarabel solves `qp` too, has its optimal value to
/// 1e-6 and is no worse (as in `dual_active_set_matches_clarabel`).
fn agrees_with_clarabel(qp: &DenseQp, x: &DVector<f64>) -> Result<(), TestCaseError> {
    prop_assert!(
        max_violation(qp, x) < 1e-9,
        "violation {}",
        max_violation(qp, x)
    );
    let reference = qp.solve_clarabel();
    if reference.status != QpStatus::Solved {
        return Ok(());
    }
    let (f, g) = (objective(qp, x), objective(qp, &reference.x));
    prop_assert!(
        (f - g).abs() < 1e-6 * (1.0 + g.abs()),
        "exact {f} clarabel {g}"
    );
    let allowance = 1e-9 * (1.0 + g.abs()) + infeasibility_allowance(qp, &reference.x);
    prop_assert!(
        f <= g + allowance,
        "exact {f} worse than clarabel {g} by more than {allowance}"
    );
    Ok(())
}

/// `|u − u_ref|² + M Σ max(0, rhs − lhs · u)²`, the least-violation objective.
fn violation_objective(
    rows: &[(Vector2<f64>, f64)],
    m: f64,
    u_ref: Vector2<f64>,
    u: &[f64],
) -> f64 {
    let u = Vector2::new(u[0], u[1]);
    let short: f64 = rows
        .iter()
        .map(|(l, r)| (r - l.dot(&u)).max(0.0).powi(2))
        .sum();
    (u - u_ref).norm_squared() + m * short
}

/// The optimum of a two-variable QP in exact rational arithmetic, by brute force: the
/// least objective among the feasible candidates (the unconstrained minimum, the minimum
/// on each row's line, and each two lines' crossing), one of which is the optimum.
mod exact {
    use num_rational::BigRational;
    use num_traits::ToPrimitive;
    use polycbf_core::qp::DenseQp;

    type Q = BigRational;
    type V = [Q; 2];

    fn q(x: f64) -> Q {
        BigRational::from_float(x).expect("finite")
    }

    fn dot(a: &V, x: &V) -> Q {
        &a[0] * &x[0] + &a[1] * &x[1]
    }

    /// `None` when no point holds every row and bound.
    pub fn optimum(qp: &DenseQp) -> Option<f64> {
        let zero = || q(0.0);
        let p = [
            [q(qp.p[(0, 0)]), q(qp.p[(0, 1)])],
            [q(qp.p[(1, 0)]), q(qp.p[(1, 1)])],
        ];
        let lin: V = [q(qp.q[0]), q(qp.q[1])];
        let mut rows: Vec<(V, Q)> = qp
            .rows
            .iter()
            .map(|(a, b)| ([q(a[0]), q(a[1])], q(b)))
            .collect();
        for j in 0..2 {
            let mut e: V = [zero(), zero()];
            e[j] = q(1.0);
            if qp.hi[j].is_finite() {
                rows.push((e.clone(), q(qp.hi[j])));
            }
            if qp.lo[j].is_finite() {
                rows.push(([-&e[0], -&e[1]], -q(qp.lo[j])));
            }
        }
        let det = &p[0][0] * &p[1][1] - &p[0][1] * &p[1][0];
        let p_inv = |w: &V| -> V {
            [
                (&p[1][1] * &w[0] - &p[0][1] * &w[1]) / &det,
                (&p[0][0] * &w[1] - &p[1][0] * &w[0]) / &det,
            ]
        };
        let objective = |x: &V| {
            let px = [dot(&p[0], x), dot(&p[1], x)];
            dot(x, &px) / q(2.0) + dot(&lin, x)
        };
        let mut candidates: Vec<V> = Vec::new();
        let free = p_inv(&lin);
        candidates.push([-&free[0], -&free[1]]);
        for (a, b) in &rows {
            // x = −P⁻¹ (q + λ a) with a · x = b.
            let pa = p_inv(a);
            let den = dot(a, &pa);
            if den != zero() {
                let lambda = -(b + dot(a, &free)) / den;
                candidates.push([
                    -(&free[0] + &lambda * &pa[0]),
                    -(&free[1] + &lambda * &pa[1]),
                ]);
            }
        }
        for (i, (a, b)) in rows.iter().enumerate() {
            for (c, d) in &rows[i + 1..] {
                let det = &a[0] * &c[1] - &a[1] * &c[0];
                if det != zero() {
                    candidates.push([
                        (b * &c[1] - &a[1] * d) / &det,
                        (&a[0] * d - b * &c[0]) / &det,
                    ]);
                }
            }
        }
        candidates
            .iter()
            .filter(|x| rows.iter().all(|(a, b)| dot(a, x) <= *b))
            .map(objective)
            .min()
            .map(|f| f.to_f64().expect("in range"))
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Seidel's method on two variables: the status the problem was built with, and
    /// Clarabel's optimum when solved.
    #[test]
    fn planar_matches_clarabel((qp, infeasible) in problem_in(2..=2)) {
        let (x, status) = qp.solve_planar().expect("positive definite, two variables");
        let truth = if infeasible { QpStatus::Infeasible } else { QpStatus::Solved };
        prop_assert_eq!(status, truth);
        if status == QpStatus::Solved {
            agrees_with_clarabel(&qp, &x)?;
        }
    }

    /// The least-violation problem over `u` alone against the same problem with one slack
    /// per row, `min |u − u_ref|² + M Σ σ²` s.t. `lhs · u + σ >= rhs`, `σ >= 0`, solved
    /// by Clarabel: the same value to 1e-6 relative, and never worse than Clarabel's point
    /// (clamped to the box) by more than 1e-9 relative.
    #[test]
    fn least_violation_matches_the_slack_form(
        rows in prop::collection::vec(((0.0..std::f64::consts::TAU), 0.1..3.0f64, -2.0..2.0f64), 1..12),
        u_ref in prop::collection::vec(-3.0..3.0f64, 2),
    ) {
        const M: f64 = 1e4;
        let rows: Vec<(Vector2<f64>, f64)> = rows
            .into_iter()
            .map(|(theta, len, rhs)| (Vector2::new(theta.cos(), theta.sin()) * len, rhs))
            .collect();
        let u_ref = Vector2::new(u_ref[0], u_ref[1]);
        let (lo, hi) = (Vector2::new(-1.0, -1.5), Vector2::new(1.0, 1.5));
        let u = planar::least_violation(&rows, M, u_ref, lo, hi).expect("settles");
        prop_assert!(u.x >= lo.x && u.x <= hi.x && u.y >= lo.y && u.y <= hi.y, "{u}");

        let reference = slack_form(&[], &rows, M, u_ref, (lo, hi)).solve_clarabel();
        prop_assume!(reference.status == QpStatus::Solved);
        let f = violation_objective(&rows, M, u_ref, u.as_slice());
        // Clarabel's u may lie past a bound by its tolerance, where the weighted rows make
        // a lower value: it is judged at the nearest point of the box.
        let clarabel_u = [reference.x[0].clamp(lo.x, hi.x), reference.x[1].clamp(lo.y, hi.y)];
        let g = violation_objective(&rows, M, u_ref, &clarabel_u);
        prop_assert!(f <= g + 1e-9 * (1.0 + g), "planar {f} worse than clarabel {g}");
        prop_assert!((f - g).abs() < 1e-6 * (1.0 + g), "planar {f} clarabel {g}");
    }

    /// The least violation of soft rows among inputs that hold hard rows exactly, against
    /// the slack form with slacks on the soft rows only, solved by Clarabel. The hard rows
    /// pass through the origin's side (`rhs <= 0`, as a peer's or an obstacle's row at
    /// standstill does), so they always leave the origin feasible: every hard row held to
    /// 1e-9, and the same value as Clarabel's to 1e-6 relative.
    #[test]
    fn least_violation_keeps_the_hard_rows(
        hard in prop::collection::vec(((0.0..std::f64::consts::TAU), 0.1..3.0f64, -2.0..0.0f64), 1..6),
        soft in prop::collection::vec(((0.0..std::f64::consts::TAU), 0.1..3.0f64, -2.0..2.0f64), 1..8),
        u_ref in prop::collection::vec(-3.0..3.0f64, 2),
    ) {
        const M: f64 = 1e4;
        let to_rows = |rows: Vec<(f64, f64, f64)>| -> Vec<(Vector2<f64>, f64)> {
            rows.into_iter()
                .map(|(theta, len, rhs)| (Vector2::new(theta.cos(), theta.sin()) * len, rhs))
                .collect()
        };
        let (hard, soft) = (to_rows(hard), to_rows(soft));
        let u_ref = Vector2::new(u_ref[0], u_ref[1]);
        let (lo, hi) = (Vector2::new(-1.0, -1.5), Vector2::new(1.0, 1.5));
        let u = planar::least_violation_within(&hard, &soft, M, u_ref, lo, hi).expect("settles");
        prop_assert!(u.x >= lo.x && u.x <= hi.x && u.y >= lo.y && u.y <= hi.y, "{u}");
        for (l, r) in &hard {
            prop_assert!(l.dot(&u) >= r - 1e-9, "hard row {l} >= {r} broken at {u}");
        }

        let reference = slack_form(&hard, &soft, M, u_ref, (lo, hi)).solve_clarabel();
        prop_assume!(reference.status == QpStatus::Solved);
        let f = violation_objective(&soft, M, u_ref, u.as_slice());
        let g = violation_objective(&soft, M, u_ref, &reference.x.as_slice()[..2]);
        prop_assert!((f - g).abs() < 1e-6 * (1.0 + g), "planar {f} clarabel {g}");
    }
}

proptest! {
    // Each case runs an exact rational oracle over every pair of rows.
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Near-duplicate rows: Seidel's method settles every one of them, feasible to 1e-9
    /// and with the exact optimal value to 1e-9 relative. Clarabel is no judge here: on
    /// such rows it stops at points past a row with a lower objective.
    #[test]
    fn planar_settles_near_duplicate_rows(qp in crowded_planar()) {
        let (x, status) = qp.solve_planar().expect("settles");
        prop_assert_eq!(status, QpStatus::Solved);
        prop_assert!(max_violation(&qp, &x) < 1e-9, "violation {}", max_violation(&qp, &x));
        let f = objective(&qp, &x);
        let g = exact::optimum(&qp).expect("feasible by construction");
        prop_assert!((f - g).abs() < 1e-9 * (1.0 + g.abs()), "planar {f} exact {g}");
    }
}
