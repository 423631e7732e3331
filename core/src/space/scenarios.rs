//! Scenarios in space, for the tests and the command line: a window that only the exact
//! shape fits through, a start in collision, and eight drones swapping corners of a cube.

use nalgebra::{Rotation3, Vector3};

use super::filter::{SpaceGeometry, SpaceParams};
use super::model::SpaceModel;
use super::polyhedron::ConvexPolyhedron;
use super::pose::Pose;
use super::sim::{SpaceController, SpaceRobot, SpaceScenario, DEFAULT_DT};

/// The drone of every scenario: a flat box, half extents 0.35 × 0.35 × 0.06 m (0.7 m
/// across, 0.12 m tall). Its bounding sphere about its centroid has radius
/// `√(0.35² + 0.35² + 0.06²) = 0.4986` m, diameter 0.997 m.
pub fn flat_drone() -> ConvexPolyhedron {
    ConvexPolyhedron::cuboid(0.35, 0.35, 0.06).expect("a box is a polyhedron")
}

/// The axis-aligned box from corner `lo` to corner `hi`, world frame.
fn block(lo: [f64; 3], hi: [f64; 3]) -> ConvexPolyhedron {
    let half = |k: usize| 0.5 * (hi[k] - lo[k]);
    let centre = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    ConvexPolyhedron::cuboid(half(0), half(1), half(2))
        .expect("a box is a polyhedron")
        .transformed(&Pose::from_yaw(centre, 0.0))
}

/// A wall at `x ∈ [−0.05, 0.05]` (4 m wide, 3 m tall) made of 4 boxes around a window
/// 1.0 m wide (`y ∈ [−0.5, 0.5]`) × 0.3 m tall (`z ∈ [1.35, 1.65]`), and one
/// [`flat_drone`] (multirotor velocity model, proportional nominal, gain 1/s) flying from
/// `(−2, 0, 1.5)` to `(2, 0, 1.5)`, yaw 0.
///
/// Level and square on, the box (0.7 × 0.12) clears the window by 0.15 m each side and
/// 0.09 m above and below; its bounding sphere, 0.997 m across, is more than three times
/// the window's height. With [`SpaceGeometry::Polyhedra`] the drone flies through; with
/// [`SpaceGeometry::Spheres`] (every body, the wall's boxes too, by its bounding sphere) it
/// stalls before the wall. `γ = 2`, `d_safe = 0`, 30 s at most.
pub fn window(geometry: SpaceGeometry) -> SpaceScenario {
    let (x0, x1) = (-0.05, 0.05);
    let obstacles = vec![
        block([x0, -2.0, 0.0], [x1, -0.5, 3.0]),
        block([x0, 0.5, 0.0], [x1, 2.0, 3.0]),
        block([x0, -0.5, 0.0], [x1, 0.5, 1.35]),
        block([x0, -0.5, 1.65], [x1, 0.5, 3.0]),
    ];
    SpaceScenario {
        name: "window".into(),
        robots: vec![SpaceRobot {
            model: SpaceModel::MultirotorVelocity,
            shape: flat_drone(),
            start: vec![-2.0, 0.0, 1.5, 0.0],
            goal: vec![2.0, 0.0, 1.5, 0.0],
            controller: SpaceController::Proportional {
                gain: 1.0,
                swirl: 0.0,
            },
        }],
        obstacles,
        params: SpaceParams {
            gamma: 2.0,
            geometry,
            ..SpaceParams::default()
        },
        dt: DEFAULT_DT,
        max_steps: 1500,
        goal_tolerance: 0.05,
    }
}

/// A [`flat_drone`] starting 0.27 m deep in a 1 m cube (centred at `(0, 0, 1)`; the drone
/// at `(0.6, 0, 1)`, yaw 0.3) whose goal `(−2.5, 1.8, 1)` lies beyond the cube, so the
/// nominal first pushes further in. `ε = 0.2` gives `ḣ >= ε − γ h > 0` while inside: the
/// drone backs out, slides along the cube and reaches its goal. Multirotor velocity
/// model, `γ = 1`, 40 s at most.
pub fn recovery() -> SpaceScenario {
    SpaceScenario {
        name: "recovery".into(),
        robots: vec![SpaceRobot {
            model: SpaceModel::MultirotorVelocity,
            shape: flat_drone(),
            start: vec![0.6, 0.0, 1.0, 0.3],
            goal: vec![-2.5, 1.8, 1.0, 0.0],
            controller: SpaceController::Proportional {
                gain: 1.0,
                swirl: 0.0,
            },
        }],
        obstacles: vec![block([-0.5, -0.5, 0.5], [0.5, 0.5, 1.5])],
        params: SpaceParams {
            epsilon: 0.2,
            ..SpaceParams::default()
        },
        dt: DEFAULT_DT,
        max_steps: 2000,
        goal_tolerance: 0.05,
    }
}

/// Eight [`flat_drone`]s on the corners of a cube of side 3 m centred at `(0, 0, 3)`,
/// turned by roll 0.3, pitch 0.5, yaw 0.7 rad so that no two corners share a vertical
/// column (two drones meeting head-on along z, faces flat to each other, is a deadlock
/// of any reciprocal filter), each flying to the point opposite its start through the
/// shared centre (multirotor velocity model, proportional nominal, gain 1/s), the peers'
/// constraints shared half each, `d_safe = 0.05`, `γ = 1`. Each drone starts at its own
/// yaw (`0.4 i`) and a few centimetres off its corner, so that the eight are not exactly
/// symmetric (an exactly symmetric jam at the centre is an equilibrium of the filtered
/// dynamics), and the nominal circulates right-handed (`swirl` 0.5, see
/// [`SpaceController::Proportional`]) so that drones meeting head on sidestep. 60 s at most.
pub fn swap8() -> SpaceScenario {
    let centre = Vector3::new(0.0, 0.0, 3.0);
    let turn = Rotation3::from_euler_angles(0.3, 0.5, 0.7);
    let mut robots = Vec::with_capacity(8);
    for i in 0..8 {
        let s = |bit: usize| if i & (1 << bit) == 0 { -1.5 } else { 1.5 };
        let jitter = 0.03 * (i as f64 - 3.5);
        let offset = turn * Vector3::new(s(0), s(1), s(2)) + Vector3::new(jitter, -jitter, 0.0);
        let (start, goal) = (centre + offset, centre - offset);
        let yaw = 0.4 * i as f64;
        robots.push(SpaceRobot {
            model: SpaceModel::MultirotorVelocity,
            shape: flat_drone(),
            start: vec![start.x, start.y, start.z, yaw],
            goal: vec![goal.x, goal.y, goal.z, yaw],
            controller: SpaceController::Proportional {
                gain: 1.0,
                swirl: 0.5,
            },
        });
    }
    SpaceScenario {
        name: "swap8".into(),
        robots,
        obstacles: Vec::new(),
        params: SpaceParams {
            d_safe: 0.05,
            ..SpaceParams::default()
        },
        dt: DEFAULT_DT,
        max_steps: 3000,
        goal_tolerance: 0.05,
    }
}
