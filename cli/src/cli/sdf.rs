//! `polycbf sdf`: signed distance and pose gradient for JSON-lines cases, a robot against
//! an obstacle in the world or against another posed body, in the plane (polygons, poses
//! `[x, y, theta]`) or in space (polyhedra, poses `[x, y, z, qw, qx, qy, qz]`).

use std::io::{BufRead, Write};

use anyhow::{anyhow, bail, Context};
use polycbf_core::space;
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
    Obstacle(ObstacleCase<[f64; 2], [f64; 3]>),
    Posed(PosedCase<[f64; 2], [f64; 3]>),
    SpaceObstacle(ObstacleCase<[f64; 3], [f64; 7]>),
    SpacePosed(PosedCase<[f64; 3], [f64; 7]>),
}

/// A robot against an obstacle in the world, points `P` and poses `Q`.
#[derive(Debug)]
struct ObstacleCase<P, Q> {
    robot: Vec<P>,
    pose: Q,
    obstacle: Vec<P>,
}

/// A robot against another posed body (both in their body frames).
#[derive(Debug)]
struct PosedCase<P, Q> {
    robot: Vec<P>,
    pose: Q,
    other: Vec<P>,
    other_pose: Q,
}

/// The fields of a case against an obstacle in the world.
const OBSTACLE_FIELDS: [&str; 3] = ["robot", "pose", "obstacle"];
/// The fields of a case against another posed polygon.
const POSED_FIELDS: [&str; 4] = ["robot", "pose", "other", "other_pose"];
/// What a field of vertices holds, in the plane.
const POINTS: &str = "a list of [x, y]";
/// What a field of a pose holds, in the plane.
const POSE: &str = "[x, y, theta]";
/// What a field of vertices holds, in space.
const SPACE_POINTS: &str = "a list of [x, y, z]";
/// What a field of a pose holds, in space.
const SPACE_POSE: &str = "[x, y, z, qw, qx, qy, qz]";
/// What a pose holds, either way.
const ANY_POSE: &str = "[x, y, theta] (in the plane) or [x, y, z, qw, qx, qy, qz] (in space)";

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
        // The pose's length says the dimension: 3 numbers in the plane, 7 in space.
        let in_space = match fields.get("pose") {
            Some(serde_json::Value::Array(q)) if q.len() == 7 => true,
            Some(serde_json::Value::Array(q)) if q.len() == 3 => false,
            Some(_) => bail!("`pose` is not {ANY_POSE}"),
            None => bail!("missing field `pose` ({ANY_POSE})"),
        };
        Ok(match (in_space, posed) {
            (false, true) => Case::Posed(PosedCase::read(&fields, POINTS, POSE)?),
            (false, false) => Case::Obstacle(ObstacleCase::read(&fields, POINTS, POSE)?),
            (true, true) => Case::SpacePosed(PosedCase::read(&fields, SPACE_POINTS, SPACE_POSE)?),
            (true, false) => {
                Case::SpaceObstacle(ObstacleCase::read(&fields, SPACE_POINTS, SPACE_POSE)?)
            }
        })
    }
}

type Fields = serde_json::Map<String, serde_json::Value>;

impl<P: DeserializeOwned, Q: DeserializeOwned> ObstacleCase<P, Q> {
    fn read(fields: &Fields, points: &str, pose: &str) -> anyhow::Result<Self> {
        Ok(Self {
            robot: field(fields, "robot", points)?,
            pose: field(fields, "pose", pose)?,
            obstacle: field(fields, "obstacle", points)?,
        })
    }
}

impl<P: DeserializeOwned, Q: DeserializeOwned> PosedCase<P, Q> {
    fn read(fields: &Fields, points: &str, pose: &str) -> anyhow::Result<Self> {
        Ok(Self {
            robot: field(fields, "robot", points)?,
            pose: field(fields, "pose", pose)?,
            other: field(fields, "other", points)?,
            other_pose: field(fields, "other_pose", pose)?,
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

/// One output line in space: `grad` is `∂sd/∂p` then `∂sd/∂ω` for a world rotation vector
/// `ω` (`R ← exp([ω]×) R`), six numbers.
#[derive(Debug, Serialize)]
struct SpaceAnswer {
    sd: f64,
    z: [f64; 3],
    grad: [f64; 6],
    #[serde(skip_serializing_if = "Option::is_none")]
    grad_other: Option<[f64; 6]>,
    normal: [f64; 3],
    witness_robot: [f64; 3],
    witness_obstacle: [f64; 3],
}

impl From<&space::SignedDistance> for SpaceAnswer {
    fn from(s: &space::SignedDistance) -> Self {
        Self {
            sd: s.sd,
            z: s.z_star.into(),
            grad: s.grad.into(),
            grad_other: None,
            normal: s.normal.into(),
            witness_robot: s.witness_robot.coords.into(),
            witness_obstacle: s.witness_obstacle.coords.into(),
        }
    }
}

impl From<&space::PosedSignedDistance> for SpaceAnswer {
    fn from(s: &space::PosedSignedDistance) -> Self {
        Self {
            sd: s.sd,
            z: s.z_star.into(),
            grad: s.grad.into(),
            grad_other: Some(s.grad_other.into()),
            normal: s.normal.into(),
            witness_robot: s.witness_robot.coords.into(),
            witness_obstacle: s.witness_other.coords.into(),
        }
    }
}

fn space_pose(name: &str, [x, y, z, qw, qx, qy, qz]: [f64; 7]) -> anyhow::Result<space::Pose> {
    space::Pose::new([x, y, z], [qw, qx, qy, qz]).with_context(|| format!("`{name}`"))
}

/// The answer to one line, as its JSON.
fn answer(line: &str, options: &SdOptions) -> anyhow::Result<String> {
    let pose = |[x, y, theta]: [f64; 3]| Pose::new(x, y, theta);
    let json = match Case::read(line)? {
        Case::Obstacle(case) => {
            let robot = ConvexPolygon::new(&case.robot).context("robot")?;
            let obstacle = ConvexPolygon::new(&case.obstacle).context("obstacle")?;
            let sd = signed_distance(&robot, pose(case.pose), &obstacle, options)?;
            serde_json::to_string(&Answer::from(&sd))?
        }
        Case::Posed(case) => {
            let robot = ConvexPolygon::new(&case.robot).context("robot")?;
            let other = ConvexPolygon::new(&case.other).context("other")?;
            let (q, q_other) = (pose(case.pose), pose(case.other_pose));
            let sd = signed_distance_posed(&robot, q, &other, q_other, options)?;
            serde_json::to_string(&Answer::from(&sd))?
        }
        Case::SpaceObstacle(case) => {
            let robot = space::ConvexPolyhedron::new(&case.robot).context("robot")?;
            let obstacle = space::ConvexPolyhedron::new(&case.obstacle).context("obstacle")?;
            let pose = space_pose("pose", case.pose)?;
            let sd = space::signed_distance(&robot, &pose, &obstacle, options)?;
            serde_json::to_string(&SpaceAnswer::from(&sd))?
        }
        Case::SpacePosed(case) => {
            let robot = space::ConvexPolyhedron::new(&case.robot).context("robot")?;
            let other = space::ConvexPolyhedron::new(&case.other).context("other")?;
            let pose = space_pose("pose", case.pose)?;
            let other_pose = space_pose("other_pose", case.other_pose)?;
            let sd = space::signed_distance_posed(&robot, &pose, &other, &other_pose, options)?;
            serde_json::to_string(&SpaceAnswer::from(&sd))?
        }
    };
    Ok(json)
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
            Ok(a) => a,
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

    /// Lines in space: a drone box 1 m from a wall, by both methods; a turn towards the wall
    /// brings its corner nearer; a posed other box; bad space lines name what is wrong.
    #[test]
    fn space_lines_answer_six_numbers() {
        let cube = |h: f64| -> String {
            let mut c = Vec::new();
            for x in [-h, h] {
                for y in [-h, h] {
                    for z in [-h, h] {
                        c.push(format!("[{x},{y},{z}]"));
                    }
                }
            }
            format!("[{}]", c.join(","))
        };
        let (small, big) = (cube(0.5), cube(1.0));
        let lines = [
            format!(r#"{{"robot": {small}, "pose": [2.5,0,0,1,0,0,0], "obstacle": {big}}}"#),
            format!(
                r#"{{"robot": {small}, "pose": [0,0,0,1,0,0,0], "other": {big}, "other_pose": [2.5,0,0,1,0,0,0]}}"#
            ),
            format!(r#"{{"robot": {small}, "pose": [2.5,0,0,2,0,0,0], "obstacle": {big}}}"#),
            format!(
                r#"{{"robot": [[0,0,0],[1,0,0],[0,1,0],[1,1,0]], "pose": [2.5,0,0,1,0,0,0], "obstacle": {big}}}"#
            ),
            format!(r#"{{"robot": {small}, "pose": [2.5,0,0,1,0,0], "obstacle": {big}}}"#),
            format!(
                r#"{{"robot": [[0,0],[1,0],[0,1]], "pose": [2.5,0,0,1,0,0,0], "obstacle": {big}}}"#
            ),
        ];
        let input: String = lines.iter().map(|l| format!("{l}\n")).collect();
        for method in [SdMethod::Exact, SdMethod::Clarabel] {
            let mut out = Vec::new();
            assert_eq!(run(input.as_bytes(), &mut out, method).unwrap(), 4);
            let out: Vec<serde_json::Value> = String::from_utf8(out)
                .unwrap()
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect();
            let g = |v: &serde_json::Value, k: usize| v.as_array().unwrap()[k].as_f64().unwrap();
            // Clarabel's gap tolerance: 1e-7 on sd, 1e-6 on the gradient.
            assert!((out[0]["sd"].as_f64().unwrap() - 1.0).abs() < 1e-7);
            assert_eq!(out[0]["grad"].as_array().unwrap().len(), 6);
            assert!((g(&out[0]["grad"], 0) - 1.0).abs() < 1e-6);
            assert!((out[1]["sd"].as_f64().unwrap() + 0.0 - 1.0).abs() < 1e-7);
            assert!((g(&out[1]["grad_other"], 0) - 1.0).abs() < 1e-6);
            assert!((g(&out[1]["grad"], 0) + 1.0).abs() < 1e-6);
            let error = |k: usize| out[k]["error"].as_str().unwrap().to_string();
            assert!(error(2).contains("norm"), "{}", error(2));
            assert!(
                error(3).contains("robot") && error(3).contains("flat"),
                "{}",
                error(3)
            );
            assert!(
                error(4).contains("[x, y, z, qw, qx, qy, qz]"),
                "{}",
                error(4)
            );
            assert!(error(5).contains("a list of [x, y, z]"), "{}", error(5));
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
