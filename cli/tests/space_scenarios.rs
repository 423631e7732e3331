//! Every scenario file in space runs to the outcome its `expect` block states: the window
//! that the exact box flies through and its bounding sphere does not, the start in
//! collision that recovers, and eight drones swapping corners of a cube. Contacts are
//! counted by parry3d (`intersection_test` on the world's convex hulls), not by the code
//! whose safety is claimed.

use std::path::{Path, PathBuf};

use parry3d_f64::math::{Pose as ParryPose, Vector};
use parry3d_f64::query::intersection_test;
use parry3d_f64::shape::ConvexPolyhedron as ParryPolyhedron;
use polycbf_cli::cli::sim::run_space_file;
use polycbf_core::space::ConvexPolyhedron;

fn files() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/space");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    files
}

/// parry's hull of a polyhedron's corners, world frame.
fn hull(p: &ConvexPolyhedron) -> ParryPolyhedron {
    let points: Vec<Vector> = p
        .vertices()
        .iter()
        .map(|v| Vector::new(v.x, v.y, v.z))
        .collect();
    ParryPolyhedron::from_convex_hull(&points).expect("a polyhedron's corners span a hull")
}

fn overlap(a: &ParryPolyhedron, b: &ParryPolyhedron) -> bool {
    let at = ParryPose::identity();
    intersection_test(&at, a, &at, b)
        .expect("convex shapes are supported")
        .intersecting
}

#[test]
fn every_scenario_in_space_runs_to_its_expected_outcome() {
    let files = files();
    assert!(files.len() >= 4, "{files:?}");
    for path in files {
        let name = path.display();
        let run = run_space_file(&path).unwrap_or_else(|e| panic!("{name}: {e:#}"));
        let expect = &run.file.expect;
        let reached = run.result.reached.iter().filter(|&&r| r).count();
        if let Some(want) = expect.reached {
            assert_eq!(reached, want, "{name}: robots at their goals");
        }
        let obstacles: Vec<ParryPolyhedron> = run.scenario.obstacles.iter().map(hull).collect();
        let robots = &run.scenario.robots;
        let mut contacts = 0;
        for tick in 0..run.result.steps {
            let bodies: Vec<ParryPolyhedron> = (robots.iter().zip(&run.result.traces))
                .filter_map(|(r, trace)| trace.get(tick).map(|s| (r, s)))
                .map(|(r, s)| hull(&r.shape.transformed(&r.model.pose(&s.x))))
                .collect();
            for (i, body) in bodies.iter().enumerate() {
                contacts += obstacles.iter().filter(|o| overlap(body, o)).count();
                contacts += bodies[i + 1..].iter().filter(|b| overlap(body, b)).count();
            }
        }
        if expect.collision_free {
            assert_eq!(contacts, 0, "{name}: contacts by parry3d");
        } else {
            assert!(contacts > 0, "{name}: expected to start in contact");
        }
        println!(
            "{name}: {reached} at their goals, {contacts} contacts over {} ticks",
            run.result.steps
        );
    }
}

/// `polycbf sim` on a scenario in space writes its trace, summary and figure.
#[test]
fn sim_writes_the_trace_summary_and_figure_of_a_run_in_space() {
    let dir = tempfile::tempdir().unwrap();
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/space/window.json");
    let written = polycbf_cli::cli::sim::run(&file, dir.path()).unwrap();
    let names: Vec<String> = written
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        ["trace.csv", "summary.json", "space.svg", "space.png"]
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&written[1]).unwrap()).unwrap();
    assert_eq!(summary["robots"][0]["reached_goal"], true);
    let trace = std::fs::read_to_string(&written[0]).unwrap();
    assert!(trace.starts_with("t,robot,x1,x2,x3,x4,u1,u2,u3,u4,least_h,status,control_us\n"));
}
