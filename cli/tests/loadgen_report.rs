//! The load generator's report names what the independent check found, kind by kind, in
//! the JSON and the table: a short embedded run with agents, robots blind to each other
//! (`--peers off`, so the exit status speaks of the obstacles alone).

use std::process::Command;

#[test]
fn the_report_has_the_fleet_fields() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("report.json");
    let out = Command::new(env!("CARGO_BIN_EXE_polycbf"))
        .args([
            "loadgen",
            "--embedded",
            "--batch",
            "--robots",
            "12",
            "--rate",
            "50",
            "--seconds",
            "1",
            "--agents",
            "3",
            "--peers",
            "off",
            "--quiet",
            "--json",
        ])
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let r = &report["service"];
    for field in [
        "collisions",
        "obstacle_collisions",
        "robot_collisions",
        "agent_collisions",
        "agent_caused",
        "agent_moving_away",
        "agent_moving_towards",
        "goals_reached",
        "goals_abandoned",
        "agent_samples",
    ] {
        assert!(r[field].is_u64(), "{field}: {}", r[field]);
    }
    for field in ["min_clearance", "min_robot_clearance", "blocked_robot_s"] {
        assert!(r[field].is_f64(), "{field}: {}", r[field]);
    }
    assert_eq!(r["peers"], false);
    assert_eq!(r["agents"], 3);
    assert_eq!(r["obstacle_collisions"], 0);
    // Every robot tick in contact counts once in `collisions`, whatever it touched.
    let kinds = [
        "obstacle_collisions",
        "robot_collisions",
        "agent_collisions",
    ]
    .map(|f| r[f].as_u64().unwrap());
    let any = r["collisions"].as_u64().unwrap();
    assert!(any <= kinds.iter().sum::<u64>() && any >= *kinds.iter().max().unwrap());
    // Every agent contact is at rest, moving away or moving towards, once.
    let ways = ["agent_caused", "agent_moving_away", "agent_moving_towards"]
        .map(|f| r[f].as_u64().unwrap());
    assert_eq!(ways.iter().sum::<u64>(), kinds[2], "{r}");
    assert_eq!(r["right_of_way"], "service");
    // Three agents a tick for the ticks the run had.
    let ticks = r["queries"]["sent"].as_u64().unwrap();
    assert!(r["agent_samples"].as_u64().unwrap() >= 3 * ticks.saturating_sub(1));
    for row in [
        "obstacle / robot ticks",
        "robot at rest / away / towards",
        "blocked robot-seconds",
        "min robot clearance",
        "goals reached / given up",
        "peers / agents",
    ] {
        assert!(stdout.contains(row), "no {row:?} in\n{stdout}");
    }
}
