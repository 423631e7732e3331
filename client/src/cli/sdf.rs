//! `polycbf sdf`: signed distance and pose gradient for JSON-lines cases.

use std::io::{BufRead, Write};

use anyhow::Context;
use polycbf_core::{signed_distance, ConvexPolygon, Pose, SdMethod, SdOptions, SignedDistance};
use serde::{Deserialize, Serialize};

/// One input line: robot vertices in its body frame, its pose, obstacle vertices in the world.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Case {
    robot: Vec<[f64; 2]>,
    pose: [f64; 3],
    obstacle: Vec<[f64; 2]>,
}

/// One output line.
#[derive(Debug, Serialize)]
struct Answer {
    sd: f64,
    z: [f64; 2],
    grad: [f64; 3],
    normal: [f64; 2],
    witness_robot: [f64; 2],
    witness_obstacle: [f64; 2],
}

impl From<&SignedDistance> for Answer {
    fn from(s: &SignedDistance) -> Self {
        Self {
            sd: s.sd,
            z: [s.z_star.x, s.z_star.y],
            grad: [s.grad.x, s.grad.y, s.grad.z],
            normal: [s.normal.x, s.normal.y],
            witness_robot: [s.witness_robot.x, s.witness_robot.y],
            witness_obstacle: [s.witness_obstacle.x, s.witness_obstacle.y],
        }
    }
}

fn answer(line: &str, options: &SdOptions) -> anyhow::Result<Answer> {
    let case: Case = serde_json::from_str(line)?;
    let robot = ConvexPolygon::new(&case.robot).context("robot")?;
    let obstacle = ConvexPolygon::new(&case.obstacle).context("obstacle")?;
    let [x, y, theta] = case.pose;
    let sd = signed_distance(&robot, Pose::new(x, y, theta), &obstacle, options)?;
    Ok(Answer::from(&sd))
}

/// Answers every non-blank line of `input` on `output`; returns how many lines failed.
pub fn run(input: impl BufRead, mut output: impl Write, method: SdMethod) -> anyhow::Result<usize> {
    let options = SdOptions {
        method,
        ..SdOptions::default()
    };
    let mut failed = 0;
    for (index, line) in input.lines().enumerate() {
        let line = line.context("reading input")?;
        if line.trim().is_empty() {
            continue;
        }
        let out = match answer(&line, &options) {
            Ok(a) => serde_json::to_string(&a)?,
            Err(e) => {
                failed += 1;
                serde_json::json!({"line": index + 1, "error": format!("{e:#}")}).to_string()
            }
        };
        writeln!(output, "{out}")?;
    }
    output.flush()?;
    Ok(failed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_lines_are_reported_and_the_run_goes_on() {
        let input = concat!(
            r#"{"robot": [[0,0],[1,0],[0,1]], "pose": [3,0,0], "obstacle": [[-1,-1],[1,-1],[1,1],[-1,1]]}"#,
            "\n",
            "not json\n",
            "\n",
            r#"{"robot": [[0,0],[1,0]], "pose": [3,0,0], "obstacle": [[-1,-1],[1,-1],[1,1],[-1,1]]}"#,
            "\n",
            r#"{"robot": [[0,0],[1,0],[0,1]], "pose": [0,0,0], "obstacle": [[-1,-1],[1,-1],[1,1],[-1,1]]}"#,
            "\n",
        );
        let mut out = Vec::new();
        let failed = run(input.as_bytes(), &mut out, SdMethod::Exact).unwrap();
        assert_eq!(failed, 2);
        let lines: Vec<serde_json::Value> = String::from_utf8(out)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 4);
        assert!((lines[0]["sd"].as_f64().unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(lines[1]["line"], 2);
        assert_eq!(lines[2]["line"], 4);
        assert!(lines[2]["error"].as_str().unwrap().contains("robot"));
        assert!(lines[3]["sd"].as_f64().unwrap() < 0.0);
    }
}
