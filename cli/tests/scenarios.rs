//! Every scenario file runs to the outcome its `expect` block states: the paper's three
//! cases, Case II.2's passage (first order goes around, high order binds two obstacles,
//! bounding circles stall), an L-shaped obstacle in two parts, the narrow passage (exact
//! polygons pass, bounding circles do not), a unicycle through a gap narrower than its
//! bounding circle (high order passes, circles stall), and the unicycle at a wall (first
//! order collides, high order brakes).

use std::path::{Path, PathBuf};

use polycbf_cli::cli::sim::run_file;

/// After the first safe tick, h may dip below 0 only by the zero-order hold's O(dt^2)
/// error: 1e-6 m.
const H_TOL: f64 = 1e-6;

fn scenario_files() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut files = Vec::new();
    let mut dirs = vec![root];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                // scenarios/maps/ holds obstacle maps for the service, not simulations;
                // scenarios/space/ runs in space (tests/space_scenarios.rs).
                if path
                    .file_name()
                    .is_some_and(|n| n != "maps" && n != "space")
                {
                    dirs.push(path);
                }
            } else if path.extension().is_some_and(|e| e == "json")
                && path.to_string_lossy().contains("scenarios")
            {
                files.push(path);
            }
        }
    }
    files.sort();
    files
}

fn check(path: &Path) {
    let run = run_file(path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
    let s = &run.result.summary;
    let expect = &run.scenario.expect;
    let name = path.display();
    if let Some(reached) = expect.reached_goal {
        assert_eq!(s.reached_goal, reached, "{name}: reached_goal");
    }
    let first_safe = s.first_safe_time.unwrap_or(f64::INFINITY);
    if expect.starts_unsafe {
        assert!(first_safe > 0.0, "{name}: expected to start with h < 0");
    } else {
        assert_eq!(
            s.first_safe_time,
            Some(0.0),
            "{name}: expected to start safe"
        );
    }
    let min_h_after_safe = run
        .result
        .trace
        .iter()
        .filter(|r| r.t >= first_safe)
        .flat_map(|r| r.h.iter().copied())
        .fold(f64::INFINITY, f64::min);
    match expect.collision_free {
        Some(true) => {
            assert!(first_safe.is_finite(), "{name}: never became safe");
            assert_eq!(s.collisions, 0, "{name}: collisions");
            assert!(
                min_h_after_safe >= -H_TOL,
                "{name}: min h after first safe time {min_h_after_safe}"
            );
        }
        Some(false) => assert!(s.collisions > 0, "{name}: expected a collision"),
        None => {}
    }
    if let Some(relaxed) = expect.relaxed {
        assert_eq!(
            s.relaxed > 0,
            relaxed,
            "{name}: {} relaxed ticks",
            s.relaxed
        );
    }
    if let Some(binds) = expect.binds {
        let closest = closest_approaches(&run);
        let near: Vec<_> = closest
            .iter()
            .filter(|(_, h, _)| *h <= binds.within)
            .collect();
        assert_eq!(
            near.len(),
            binds.obstacles,
            "{name}: obstacles within {} m of d_safe, of {closest:?}",
            binds.within
        );
        for (k, a) in near.iter().enumerate() {
            for b in &near[..k] {
                assert!(
                    (a.2 - b.2).abs() >= BIND_APART,
                    "{name}: {} and {} closest at the same time",
                    a.0,
                    b.0
                );
            }
        }
    }
}

/// Two obstacles bind "at different times" when their closest approaches are at least
/// this far apart, seconds: more than the time the robot takes to pass a corner.
const BIND_APART: f64 = 1.0;

/// Each obstacle's least h over the run and when, its parts (entries sharing an `id`)
/// taken together.
fn closest_approaches(run: &polycbf_cli::cli::sim::Run) -> Vec<(String, f64, f64)> {
    let mut out: Vec<(String, f64, f64)> = Vec::new();
    for (k, o) in run.scenario.obstacles.iter().enumerate() {
        let (h, t) = run
            .result
            .trace
            .iter()
            .map(|r| (r.h[k], r.t))
            .fold((f64::INFINITY, 0.0), |a, b| if b.0 < a.0 { b } else { a });
        match out.iter_mut().find(|(id, _, _)| *id == o.id) {
            Some(entry) if h < entry.1 => *entry = (o.id.clone(), h, t),
            Some(_) => {}
            None => out.push((o.id.clone(), h, t)),
        }
    }
    out
}

macro_rules! scenario_test {
    ($name:ident, $file:literal) => {
        #[test]
        fn $name() {
            check(
                &Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("../scenarios")
                    .join($file),
            );
        }
    };
}

scenario_test!(paper_case_1_single_integrator, "paper/case1.json");
scenario_test!(
    paper_case_2_1_starts_in_collision_and_recovers,
    "paper/case2_1_start_in_collision.json"
);
scenario_test!(
    paper_case_2_1_facing_away_recovers_later,
    "paper/case2_1_facing_away.json"
);
scenario_test!(
    paper_case_2_2_four_obstacles,
    "paper/case2_2_four_obstacles.json"
);
scenario_test!(
    paper_case_2_2_passage_first_order_goes_around,
    "paper/case2_2_passage.json"
);
scenario_test!(
    paper_case_2_2_passage_high_order_binds_two_obstacles,
    "paper/case2_2_passage_hocbf.json"
);
scenario_test!(
    paper_case_2_2_passage_bounding_circles_stall,
    "paper/case2_2_passage_circles.json"
);
scenario_test!(
    l_shaped_obstacle_in_two_convex_parts,
    "paper/l_shaped_obstacle.json"
);
scenario_test!(
    narrow_passage_exact_polygons_pass,
    "paper/narrow_passage.json"
);
scenario_test!(
    narrow_passage_bounding_circles_stall,
    "paper/narrow_passage_circles.json"
);
scenario_test!(
    shape_tight_passage_high_order_fits_a_gap_below_the_bounding_circle,
    "paper/shape_tight_passage.json"
);
scenario_test!(
    shape_tight_passage_bounding_circles_stall,
    "paper/shape_tight_passage_circles.json"
);
scenario_test!(
    first_order_cbf_cannot_brake_a_unicycle,
    "unicycle_brake.json"
);
scenario_test!(
    high_order_cbf_brakes_the_unicycle,
    "unicycle_brake_hocbf.json"
);

/// No scenario file is left out of the tests above.
#[test]
fn every_scenario_file_has_a_test() {
    let this = include_str!("scenarios.rs");
    for f in scenario_files() {
        let rel = f
            .to_string_lossy()
            .split("scenarios/")
            .last()
            .unwrap()
            .to_string();
        assert!(this.contains(&format!("\"{rel}\"")), "{rel} has no test");
    }
}

/// The paper's Case II.1 claim: the collision is resolved early (the paper: by 2.15 s).
#[test]
fn case_2_1_is_resolved_within_three_seconds() {
    let run = run_file(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../scenarios/paper/case2_1_start_in_collision.json"),
    )
    .unwrap();
    let t = run.result.summary.first_safe_time.unwrap();
    assert!(t > 0.0 && t < 3.0, "first safe at {t}");
}

/// Facing away from the goal, the robot turns about before it drives out: resolved near
/// the paper's 2.15 s, later than the 0.88 s of the start that faces the goal.
#[test]
fn case_2_1_facing_away_is_resolved_near_the_papers_time() {
    let run = run_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper/case2_1_facing_away.json"),
    )
    .unwrap();
    let t = run.result.summary.first_safe_time.unwrap();
    assert!(t > 1.5 && t < 3.0, "first safe at {t}");
}

/// `polycbf sim` whose reader goes away before the run ends (`| head -1`) still writes
/// every file and exits 0, instead of panicking on the broken pipe.
#[test]
fn sim_outlives_a_reader_that_stops_early() {
    use std::process::{Command, Stdio};
    let out = tempfile::tempdir().unwrap();
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper/case1.json");
    let mut child = Command::new(env!("CARGO_BIN_EXE_polycbf"))
        .arg("sim")
        .arg(&scenario)
        .arg("--out")
        .arg(out.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader closes before the first line is written.
    drop(child.stdout.take());
    let done = child.wait_with_output().unwrap();
    assert!(
        done.status.success(),
        "{:?}: {}",
        done.status,
        String::from_utf8_lossy(&done.stderr)
    );
    for file in ["trace.csv", "summary.json", "paper.svg"] {
        assert!(out.path().join(file).is_file(), "{file} written");
    }
}
