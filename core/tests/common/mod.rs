//! Shared generators and the brute-force oracle for the geometry property tests.
#![allow(dead_code)]

use std::f64::consts::{FRAC_PI_2, TAU};

use nalgebra::{Point2, Vector2};
use polycbf_core::{signed_distance, ConvexPolygon, Feature, Pose, SdOptions, SignedDistance};
use proptest::prelude::*;

/// Brute-force signed distance of the origin to `hull(o_i − w_j)`: the CO built without
/// the merge, from all `n·m` vertex differences.
pub fn oracle_sd(robot: &ConvexPolygon, pose: Pose, obstacle: &ConvexPolygon) -> f64 {
    let (s, c) = pose.theta.sin_cos();
    let world: Vec<Point2<f64>> = robot
        .vertices()
        .iter()
        .map(|v| Point2::new(pose.x + c * v.x - s * v.y, pose.y + s * v.x + c * v.y))
        .collect();
    let mut diffs = Vec::new();
    for o in obstacle.vertices() {
        for w in &world {
            diffs.push(Point2::from(o - w));
        }
    }
    let hull = convex_hull(diffs);
    origin_sd(&hull)
}

/// Brute-force signed distance of two posed polygons: the origin against
/// `hull(w_j − w_i)` over every pair of world vertices, `w_i` of `robot` at `pose`, `w_j`
/// of `other` at `other_pose`.
pub fn oracle_sd_posed(
    robot: &ConvexPolygon,
    pose: Pose,
    other: &ConvexPolygon,
    other_pose: Pose,
) -> f64 {
    let world = |shape: &ConvexPolygon, q: Pose| -> Vec<Point2<f64>> {
        let (s, c) = q.theta.sin_cos();
        shape
            .vertices()
            .iter()
            .map(|v| Point2::new(q.x + c * v.x - s * v.y, q.y + s * v.x + c * v.y))
            .collect()
    };
    let (wi, wj) = (world(robot, pose), world(other, other_pose));
    let mut diffs = Vec::new();
    for o in &wj {
        for w in &wi {
            diffs.push(Point2::from(o - w));
        }
    }
    origin_sd(&convex_hull(diffs))
}

/// Andrew's monotone chain, CCW, collinear points dropped.
pub fn convex_hull(mut pts: Vec<Point2<f64>>) -> Vec<Point2<f64>> {
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let cross = |o: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>| {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut lower: Vec<Point2<f64>> = Vec::new();
    for p in &pts {
        while lower.len() >= 2 && cross(&lower[lower.len() - 2], &lower[lower.len() - 1], p) <= 0.0
        {
            lower.pop();
        }
        lower.push(*p);
    }
    let mut upper: Vec<Point2<f64>> = Vec::new();
    for p in pts.iter().rev() {
        while upper.len() >= 2 && cross(&upper[upper.len() - 2], &upper[upper.len() - 1], p) <= 0.0
        {
            upper.pop();
        }
        upper.push(*p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// Signed distance of the origin to a CCW convex polygon: + outside, − inside.
pub fn origin_sd(hull: &[Point2<f64>]) -> f64 {
    let n = hull.len();
    let mut inside = true;
    let mut min_seg = f64::INFINITY;
    let mut min_line = f64::INFINITY;
    for k in 0..n {
        let p = hull[k].coords;
        let q = hull[(k + 1) % n].coords;
        let d = q - p;
        // Outward normal of a CCW edge.
        let a = Vector2::new(d.y, -d.x).normalize();
        let b = a.dot(&p);
        if b < 0.0 {
            inside = false;
        }
        min_line = min_line.min(b);
        let t = (-p.dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
        min_seg = min_seg.min((p + d * t).norm());
    }
    if inside {
        -min_line
    } else {
        min_seg
    }
}

/// The brute-force CO of `robot` at `pose` against `obstacle`: `hull(o_i − w_j)`, CCW.
pub fn oracle_co(robot: &ConvexPolygon, pose: Pose, obstacle: &ConvexPolygon) -> Vec<Point2<f64>> {
    let (s, c) = pose.theta.sin_cos();
    let mut diffs = Vec::new();
    for o in obstacle.vertices() {
        for v in robot.vertices() {
            let w = Point2::new(pose.x + c * v.x - s * v.y, pose.y + s * v.x + c * v.y);
            diffs.push(Point2::from(o - w));
        }
    }
    convex_hull(diffs)
}

/// The point of a CCW convex polygon's boundary nearest `z`.
pub fn nearest_on_boundary(hull: &[Point2<f64>], z: &Vector2<f64>) -> Vector2<f64> {
    let n = hull.len();
    let mut best = (f64::INFINITY, Vector2::zeros());
    for k in 0..n {
        let (p, q) = (hull[k].coords, hull[(k + 1) % n].coords);
        let d = q - p;
        let t = ((z - p).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
        let foot = p + d * t;
        let dist = (foot - z).norm();
        if dist < best.0 {
            best = (dist, foot);
        }
    }
    best.1
}

/// A scale for tolerances: the size of the pair plus how far apart they are.
pub fn scale(robot: &ConvexPolygon, pose: Pose, obstacle: &ConvexPolygon) -> f64 {
    let c = obstacle.centroid();
    robot.radius() + obstacle.radius() + (pose.position() - c.coords).norm().max(1.0)
}

/// A convex polygon: points on an ellipse at sorted random angles, rotated and moved.
pub fn convex_polygon(max_vertices: usize) -> impl Strategy<Value = ConvexPolygon> {
    (
        prop::collection::vec(0.0..TAU, 3..=max_vertices),
        0.05..3.0f64,
        0.05..3.0f64,
        0.0..TAU,
        -2.0..2.0f64,
        -2.0..2.0f64,
    )
        .prop_filter_map("degenerate", |(mut angles, rx, ry, rot, cx, cy)| {
            angles.sort_by(f64::total_cmp);
            angles.dedup_by(|a, b| (*a - *b).abs() < 1e-2);
            let (s, c) = rot.sin_cos();
            let pts: Vec<[f64; 2]> = angles
                .iter()
                .map(|t| {
                    let (x, y) = (rx * t.cos(), ry * t.sin());
                    [cx + c * x - s * y, cy + s * x + c * y]
                })
                .collect();
            ConvexPolygon::new(&pts).ok()
        })
}

/// A convex polygon with exactly 4 to 6 vertices (a robot or obstacle of a fleet's size):
/// points on an ellipse at evenly spread, jittered angles, rotated and moved.
pub fn small_polygon() -> impl Strategy<Value = ConvexPolygon> {
    (
        4usize..=6,
        prop::collection::vec(0.0..0.8f64, 6),
        (0.05..3.0f64, 0.05..3.0f64, 0.0..TAU),
        (-2.0..2.0f64, -2.0..2.0f64),
    )
        .prop_map(|(n, jitter, (rx, ry, rot), (cx, cy))| {
            let (s, c) = rot.sin_cos();
            let pts: Vec<[f64; 2]> = (0..n)
                .map(|k| {
                    let t = TAU * (k as f64 + jitter[k]) / n as f64;
                    let (x, y) = (rx * t.cos(), ry * t.sin());
                    [cx + c * x - s * y, cy + s * x + c * y]
                })
                .collect();
            ConvexPolygon::new(&pts).unwrap()
        })
}

/// An axis-aligned box or regular polygon: shapes whose edges line up at special headings.
pub fn aligned_polygon() -> impl Strategy<Value = ConvexPolygon> {
    prop_oneof![
        (0.1..3.0f64, 0.1..3.0f64).prop_map(|(w, h)| ConvexPolygon::rectangle(w, h).unwrap()),
        (3usize..9, 0.1..2.0f64).prop_map(|(n, r)| ConvexPolygon::regular(n, r).unwrap()),
    ]
}

/// A pose near the obstacle so that both signs of sd occur often.
pub fn pose_near() -> impl Strategy<Value = Pose> {
    (-5.0..5.0f64, -5.0..5.0f64, -TAU..TAU).prop_map(|(x, y, t)| Pose::new(x, y, t))
}

/// A heading that lines edges up: a multiple of pi/2, or of pi/n for regular shapes.
pub fn aligned_heading() -> impl Strategy<Value = f64> {
    (0i32..8, prop_oneof![Just(1.0), Just(2.0), Just(3.0)])
        .prop_map(|(k, d)| k as f64 * FRAC_PI_2 / d)
}

/// Moves `pose` along the sd normal so that sd becomes (about) `target`.
pub fn near_contact(
    robot: &ConvexPolygon,
    pose: Pose,
    obstacle: &ConvexPolygon,
    target: f64,
) -> Pose {
    let mut p = pose;
    for _ in 0..3 {
        let s = signed_distance(robot, p, obstacle, &SdOptions::default()).unwrap();
        let step = (target - s.sd) * s.normal;
        p = Pose::new(p.x + step.x, p.y + step.y, p.theta);
    }
    p
}

/// Finite-difference step and tolerance. The central difference is Richardson-extrapolated
/// from steps `FD_STEP` and `FD_STEP / 2`, so it errs by O(FD_STEP^4 |sd^(5)|) plus O(eps |sd| / FD_STEP): near a
/// vertex-vertex contact sd curves like `lever^2 / sd`, and at sd = 2.5e-3 with a 2.3 m
/// lever the plain central difference alone was 1.1e-6 off.
pub const FD_STEP: f64 = 1e-6;
pub const FD_TOL: f64 = 1e-6;

/// The active features and side: sd is smooth in q while these stay the same.
pub fn signature(s: &SignedDistance) -> (bool, Vec<Feature>) {
    (s.sd < 0.0, s.active.features().collect())
}

/// `None` when q sits within FD_STEP of a kink (the active features change).
pub fn finite_difference(
    robot: &ConvexPolygon,
    pose: Pose,
    obstacle: &ConvexPolygon,
) -> Option<[f64; 3]> {
    let here = signed_distance(robot, pose, obstacle, &SdOptions::default()).unwrap();
    let sig = signature(&here);
    let central = |c: usize, h: f64| -> Option<f64> {
        let mut values = [0.0; 2];
        for (side, sign) in [1.0, -1.0].into_iter().enumerate() {
            let mut q = pose.to_vector();
            q[c] += sign * h;
            let p = Pose::from_vector(&q);
            let s = signed_distance(robot, p, obstacle, &SdOptions::default()).unwrap();
            if signature(&s) != sig {
                return None;
            }
            values[side] = s.sd;
        }
        Some((values[0] - values[1]) / (2.0 * h))
    };
    let mut fd = [0.0; 3];
    for (c, slot) in fd.iter_mut().enumerate() {
        let (coarse, fine) = (central(c, FD_STEP)?, central(c, FD_STEP / 2.0)?);
        *slot = (4.0 * fine - coarse) / 3.0;
    }
    Some(fd)
}

/// The analytic `∂sd/∂q` against [`finite_difference`] to [`FD_TOL`]; `Ok(false)` when
/// `pose` is too near a kink to check.
pub fn check_gradient(
    robot: &ConvexPolygon,
    pose: Pose,
    obstacle: &ConvexPolygon,
) -> Result<bool, TestCaseError> {
    let Some(fd) = finite_difference(robot, pose, obstacle) else {
        return Ok(false);
    };
    let s = signed_distance(robot, pose, obstacle, &SdOptions::default()).unwrap();
    for c in 0..3 {
        prop_assert!(
            (s.grad[c] - fd[c]).abs() < FD_TOL,
            "d sd/d q{}: analytic {} fd {} (sd {})",
            c,
            s.grad[c],
            fd[c],
            s.sd
        );
    }
    Ok(true)
}

/// The least oracle sd between any two robots of one `shape` at `poses`, and between any
/// robot and any of `obstacles` (in the world frame).
pub fn least_gap(shape: &ConvexPolygon, poses: &[Pose], obstacles: &[ConvexPolygon]) -> f64 {
    let mut least = f64::INFINITY;
    for (k, &p) in poses.iter().enumerate() {
        for &q in &poses[k + 1..] {
            least = least.min(oracle_sd_posed(shape, p, shape, q));
        }
        for o in obstacles {
            least = least.min(oracle_sd_posed(shape, p, o, Pose::default()));
        }
    }
    least
}
