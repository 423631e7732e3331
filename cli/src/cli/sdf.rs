//! `polycbf sdf`: signed distance and pose gradient for JSON-lines cases, a robot against
//! an obstacle in the world or against another posed polygon.

use std::io::{BufRead, Write};

use anyhow::{anyhow, bail, Context};
use polycbf_core::{
    signed_distance, signed_distance_posed, ConvexPolygon, Pose, PosedSignedDistance, SdMethod,
    SdOptions, SignedDistance,
};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// One input line: robot vertices in its body frame and its pose, against obstacle
/// vertices in the world or another polygon's vertices in its body frame and its pose.
#[derive(Debug)]
enum Case {
    Obstacle(ObstacleCase),
    Posed(PosedCase),
}

/// A robot against an obstacle in the world.
#[derive(Debug)]
struct ObstacleCase {
    robot: Vec<[f64; 2]>,
    pose: [f64; 3],
    obstacle: Vec<[f64; 2]>,
}

/// A robot against another posed polygon (both in their body frames).
#[derive(Debug)]
struct PosedCase {
    robot: Vec<[f64; 2]>,
    pose: [f64; 3],
    other: Vec<[f64; 2]>,
    other_pose: [f64; 3],
}

/// The fields of a case against an obstacle in the world.
const OBSTACLE_FIELDS: [&str; 3] = ["robot", "pose", "obstacle"];
/// The fields of a case against another posed polygon.
const POSED_FIELDS: [&str; 4] = ["robot", "pose", "other", "other_pose"];
/// What a field of vertices holds.
const POINTS: &str = "a list of [x, y]";
/// What a field of a pose holds.
const POSE: &str = "[x, y, theta]";

impl Case {
    /// Reads one line. An error says what the line lacks or has wrong: it is not JSON or
    /// not an object, a field is missing or unknown, or a field is not of its form.
    fn read(line: &str) -> anyhow::Result<Self> {
        let value: serde_json::Value = serde_json::from_str(line).context("not JSON")?;
        let serde_json::Value::Object(fields) = value else {
            bail!("a case is a JSON object, not {value}");
        };
        let posed = fields.contains_key("other") || fields.contains_key("other_pose");
        let known: &[&str] = if posed {
            &POSED_FIELDS
        } else {
            &OBSTACLE_FIELDS
        };
        let unknown = fields.keys().find(|k| !known.contains(&k.as_str()));
        if unknown.is_some() || !(posed || fields.contains_key("obstacle")) {
            let what = match unknown {
                Some(name) => format!("unknown field `{name}`"),
                None => "missing field `obstacle`".to_string(),
            };
            bail!(
                "{what}: a case has {} (an obstacle in the world) or {} (another polygon and \
                 its pose)",
                listed(&OBSTACLE_FIELDS),
                listed(&POSED_FIELDS),
            );
        }
        let robot = field(&fields, "robot", POINTS)?;
        let pose = field(&fields, "pose", POSE)?;
        Ok(if posed {
            Case::Posed(PosedCase {
                robot,
                pose,
                other: field(&fields, "other", POINTS)?,
                other_pose: field(&fields, "other_pose", POSE)?,
            })
        } else {
            Case::Obstacle(ObstacleCase {
                robot,
                pose,
                obstacle: field(&fields, "obstacle", POINTS)?,
            })
        })
    }
}

/// Field `name` of a case, which should hold `form`.
fn field<T: DeserializeOwned>(
    fields: &serde_json::Map<String, serde_json::Value>,
    name: &str,
    form: &str,
) -> anyhow::Result<T> {
    let value = fields
        .get(name)
        .ok_or_else(|| anyhow!("missing field `{name}` ({form})"))?;
    T::deserialize(value).with_context(|| format!("`{name}` is not {form}"))
}

/// "`a`, `b` and `c`".
fn listed(fields: &[&str]) -> String {
    let quoted: Vec<String> = fields.iter().map(|f| format!("`{f}`")).collect();
    match quoted.split_last() {
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} and {last}", rest.join(", ")),
        None => String::new(),
    }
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
    match Case::read(line)? {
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

    /// A line the reader cannot take is answered with its number and what it lacks or
    /// has wrong, by field name.
    #[test]
    fn a_bad_line_says_what_it_lacks_or_has_wrong() {
        let sq = "[[-1,-1],[1,-1],[1,1],[-1,1]]";
        let cases = [
            (
                format!(r#"{{"robot": {sq}, "obstacle": {sq}}}"#),
                "missing field `pose`",
            ),
            (
                format!(r#"{{"robot": [1, 2], "pose": [0,0,0], "obstacle": {sq}}}"#),
                "`robot` is not a list of [x, y]",
            ),
            (
                format!(r#"{{"robot": {sq}, "pose": [0,0], "obstacle": {sq}}}"#),
                "`pose` is not [x, y, theta]",
            ),
            (
                format!(r#"{{"robot": {sq}, "pose": [0,0,0], "obstacles": {sq}}}"#),
                "unknown field `obstacles`",
            ),
            (
                format!(r#"{{"robot": {sq}, "pose": [0,0,0]}}"#),
                "missing field `obstacle`",
            ),
            (
                format!(r#"{{"robot": {sq}, "pose": [0,0,0], "other": {sq}}}"#),
                "missing field `other_pose`",
            ),
            (
                format!(r#"{{"robot": {sq}, "pose": [0,0,0], "obstacle": {sq}, "other": {sq}}}"#),
                "unknown field `obstacle`",
            ),
            ("[1, 2]".to_string(), "a case is a JSON object"),
            (r#"{"robot": "#.to_string(), "not JSON"),
        ];
        let input: String = cases.iter().map(|(line, _)| format!("{line}\n")).collect();
        let mut out = Vec::new();
        let failed = run(input.as_bytes(), &mut out, SdMethod::Exact).unwrap();
        assert_eq!(failed, cases.len());
        let out = String::from_utf8(out).unwrap();
        for (k, (answer, (_, says))) in out.lines().zip(&cases).enumerate() {
            let answer: serde_json::Value = serde_json::from_str(answer).unwrap();
            assert_eq!(answer["line"], k + 1);
            let error = answer["error"].as_str().unwrap();
            assert!(error.contains(says), "line {}: {error}", k + 1);
        }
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
