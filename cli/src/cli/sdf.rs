//! `polycbf sdf`: signed distance and pose gradient for JSON-lines cases, a robot against
//! an obstacle in the world or against another posed polygon.

use std::io::{BufRead, Write};

use anyhow::Context;
use polycbf_core::{
    signed_distance, signed_distance_posed, ConvexPolygon, Pose, PosedSignedDistance, SdMethod,
    SdOptions, SignedDistance,
};
use serde::{Deserialize, Serialize};

/// One input line: robot vertices in its body frame and its pose, against obstacle
/// vertices in the world or another polygon's vertices in its body frame and its pose.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Case {
    Obstacle(ObstacleCase),
    Posed(PosedCase),
}

/// A robot against an obstacle in the world.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObstacleCase {
    robot: Vec<[f64; 2]>,
    pose: [f64; 3],
    obstacle: Vec<[f64; 2]>,
}

/// A robot against another posed polygon (both in their body frames).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PosedCase {
    robot: Vec<[f64; 2]>,
    pose: [f64; 3],
    other: Vec<[f64; 2]>,
    other_pose: [f64; 3],
}

/// One output line. `grad_other` (∂sd/∂q_other) only for a posed other polygon, whose
/// closest point is `witness_obstacle`.
#[derive(Debug, Serialize)]
struct Answer {
    sd: f64,
    z: [f64; 2],
    grad: [f64; 3],
    #[serde(skip_serializing_if = "Option::is_none")]
    grad_other: Option<[f64; 3]>,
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
            grad_other: None,
            normal: [s.normal.x, s.normal.y],
            witness_robot: [s.witness_robot.x, s.witness_robot.y],
            witness_obstacle: [s.witness_obstacle.x, s.witness_obstacle.y],
        }
    }
}

impl From<&PosedSignedDistance> for Answer {
    fn from(s: &PosedSignedDistance) -> Self {
        Self {
            sd: s.sd,
            z: [s.z_star.x, s.z_star.y],
            grad: [s.grad.x, s.grad.y, s.grad.z],
            grad_other: Some([s.grad_other.x, s.grad_other.y, s.grad_other.z]),
            normal: [s.normal.x, s.normal.y],
            witness_robot: [s.witness_robot.x, s.witness_robot.y],
            witness_obstacle: [s.witness_other.x, s.witness_other.y],
        }
    }
}

fn answer(line: &str, options: &SdOptions) -> anyhow::Result<Answer> {
    let pose = |[x, y, theta]: [f64; 3]| Pose::new(x, y, theta);
    match serde_json::from_str(line)? {
        Case::Obstacle(case) => {
            let robot = ConvexPolygon::new(&case.robot).context("robot")?;
            let obstacle = ConvexPolygon::new(&case.obstacle).context("obstacle")?;
            let sd = signed_distance(&robot, pose(case.pose), &obstacle, options)?;
            Ok(Answer::from(&sd))
        }
        Case::Posed(case) => {
            let robot = ConvexPolygon::new(&case.robot).context("robot")?;
            let other = ConvexPolygon::new(&case.other).context("other")?;
            let (q, q_other) = (pose(case.pose), pose(case.other_pose));
            let sd = signed_distance_posed(&robot, q, &other, q_other, options)?;
            Ok(Answer::from(&sd))
        }
    }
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

    /// A posed other polygon: the same sd as the obstacle placed by hand, `grad_other`
    /// beside it, by both methods; a bad other polygon names itself.
    #[test]
    fn posed_lines_answer_grad_other() {
        let input = concat!(
            r#"{"robot": [[-0.5,-0.5],[0.5,-0.5],[0.5,0.5],[-0.5,0.5]], "pose": [0,0,0], "other": [[-0.5,-0.5],[0.5,-0.5],[0.5,0.5],[-0.5,0.5]], "other_pose": [3,0,0]}"#,
            "\n",
            r#"{"robot": [[-0.5,-0.5],[0.5,-0.5],[0.5,0.5],[-0.5,0.5]], "pose": [0,0,0], "obstacle": [[2.5,-0.5],[3.5,-0.5],[3.5,0.5],[2.5,0.5]]}"#,
            "\n",
            r#"{"robot": [[0,0],[1,0],[0,1]], "pose": [0,0,0], "other": [[0,0],[1,0]], "other_pose": [3,0,0]}"#,
            "\n",
        );
        for method in [SdMethod::Exact, SdMethod::Clarabel] {
            let mut out = Vec::new();
            assert_eq!(run(input.as_bytes(), &mut out, method).unwrap(), 1);
            let lines: Vec<serde_json::Value> = String::from_utf8(out)
                .unwrap()
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect();
            let (posed, placed) = (&lines[0], &lines[1]);
            // Clarabel solves QP (10) to a duality gap of 1e-12 relative to |z|²: 1e-7 on sd.
            let sd = posed["sd"].as_f64().unwrap();
            assert!((sd - 2.0).abs() < 1e-7 && (sd - placed["sd"].as_f64().unwrap()).abs() < 1e-7);
            let g = |v: &serde_json::Value, k: usize| v.as_array().unwrap()[k].as_f64().unwrap();
            // Moving the other square right (away) opens the gap; the robot's is the opposite.
            assert!((g(&posed["grad_other"], 0) - 1.0).abs() < 1e-6);
            assert!((g(&posed["grad"], 0) + 1.0).abs() < 1e-6);
            assert!(placed.get("grad_other").is_none());
            assert_eq!(lines[2]["line"], 3);
            assert!(lines[2]["error"].as_str().unwrap().contains("other"));
        }
    }
}
