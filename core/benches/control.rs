//! One control step of the paper's Case II.2 (unicycle, four obstacles): CO, sd,
//! gradients and the CLF-CBF-QP, and the QP alone by the dual active-set method and by
//! Clarabel, on states taken along the closed-loop run.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use polycbf_core::cbf::CbfParams;
use polycbf_core::controller::{clf_cbf_problem, clf_cbf_qp, ClfParams};
use polycbf_core::model::Model;
use polycbf_core::sim::{simulate, Control, SimConfig};
use polycbf_core::ConvexPolygon;

fn case_2_2() -> SimConfig {
    let poly = |v: &[[f64; 2]]| ConvexPolygon::new(v).unwrap();
    SimConfig {
        model: Model::Unicycle,
        robot: vec![poly(&[[0.6, 0.0], [-0.4, 0.45], [-0.4, -0.45]])],
        obstacles: vec![
            poly(&[[0.4, 1.0], [2.0, 1.1], [2.0, 7.5], [0.5, 7.6]]),
            poly(&[[4.0, 1.1], [5.6, 1.0], [5.5, 7.6], [4.0, 7.5]]),
            poly(&[[-1.8, 9.0], [-0.3, 9.4], [-0.9, 10.8]]),
            poly(&[[6.3, 10.4], [7.9, 10.8], [7.5, 12.2], [6.2, 11.8]]),
        ],
        x0: vec![3.0, 2.5, std::f64::consts::FRAC_PI_2, 0.0],
        goal: [3.0, 13.5],
        goal_tolerance: 0.1,
        cbf: CbfParams {
            gamma: 0.3,
            d_safe: 0.02,
            epsilon: 0.0,
            u_min: Some(vec![-5.0, -8.0]),
            u_max: Some(vec![5.0, 8.0]),
            ..CbfParams::default()
        },
        control: Control::ClfCbf(ClfParams {
            goal: [3.0, 13.5],
            v_d: 1.8,
            p: 10.0,
            c: 6.0,
        }),
        dt: 0.01,
        t_max: 20.0,
        substeps: 10,
        stop_at_goal: true,
    }
}

fn bench(c: &mut Criterion) {
    let config = case_2_2();
    let run = simulate(&config).unwrap();
    let states: Vec<Vec<f64>> = run.trace.iter().step_by(7).map(|r| r.x.clone()).collect();
    let Control::ClfCbf(clf) = &config.control else {
        unreachable!()
    };
    let mut group = c.benchmark_group("case2_2");
    let mut i = 0;
    group.bench_function("control_step", |b| {
        b.iter(|| {
            let x = &states[i % states.len()];
            i += 1;
            black_box(clf_cbf_qp(
                config.model,
                &config.robot,
                &config.obstacles,
                black_box(x),
                clf,
                &config.cbf,
            ))
        })
    });
    let problems: Vec<_> = states
        .iter()
        .map(|x| {
            clf_cbf_problem(
                config.model,
                &config.robot,
                &config.obstacles,
                x,
                clf,
                &config.cbf,
            )
            .unwrap()
            .0
        })
        .collect();
    let mut i = 0;
    group.bench_function("qp_dual_active_set", |b| {
        b.iter(|| {
            i += 1;
            black_box(black_box(&problems[i % problems.len()]).solve_dual_active_set())
        })
    });
    let mut i = 0;
    group.bench_function("qp_clarabel", |b| {
        b.iter(|| {
            i += 1;
            black_box(black_box(&problems[i % problems.len()]).solve_clarabel())
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
