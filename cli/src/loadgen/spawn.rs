//! Where a run starts: robots apart from the obstacles and from each other, goals off the
//! other robots' starts, agents apart from everything.
//!
//! Robots start on sites of a lattice, parked in rows as in a depot, each facing along
//! its row one way or the other. The sites are as far apart as the fleet allows: spread
//! out for a small fleet, with room for every robot to turn in place while there are
//! enough such sites, packed closer (down to outlines [`ROBOT_CLEARANCE`] apart along
//! both axes) beyond. Each site keeps
//! the robot [`SPAWN_CLEARANCE`] from every obstacle (outline to outline, by parry); the
//! lattice is shifted and its sites shuffled by the seed, robot `k` takes site `k` and
//! draws its facing and goals from its own stream. So a seed always gives the same
//! fleet, and the map's capacity is known before the run: asking for more robots than
//! the tightest lattice has sites is an error that says how many fit. (Starts drawn at
//! random, as goals are, fill the demo warehouse with about 200 robots 0.15 m apart
//! before a new one finds no room in 2,000 tries; the tightest lattice holds 411.)
//! Goals are drawn once every start is known; a first goal keeps the robot's bounding
//! circle off every other start when one is found among the goals tried.

use std::f64::consts::PI;

use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::query;
use parry2d_f64::shape::Ball;
use polycbf_core::model::Model;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};

use super::agents::{outline_parry, Agents};
use super::config::LoadConfig;
use super::contacts::Bodies;
use super::contacts::Grid;
use super::robot::Robot;
use super::world::{World, SPAWN_CLEARANCE};

/// Start poses keep at least this much between the outlines of two robots, or of a
/// robot and an agent, m: three times the service's default `robot_d_safe`, so that every robot
/// starts with its peers' barriers positive.
pub const ROBOT_CLEARANCE: f64 = 0.15;
/// Agents start this far beyond their bounding circle from the obstacles, m.
const AGENT_SPAWN_CLEARANCE: f64 = 0.05;
/// Draws of an agent's start before the map counts as full.
const TRIES: usize = 2_000;

/// A run's bodies where they start.
#[derive(Debug)]
pub(super) struct Start {
    /// The robots.
    pub robots: Vec<Robot>,
    /// The agents.
    pub agents: Agents,
    /// Their shapes.
    pub bodies: Bodies,
    /// Every body at its start.
    pub grid: Grid,
}

/// Robot `k`'s stream of `seed`.
fn robot_rng(seed: u64, k: usize) -> StdRng {
    StdRng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9).wrapping_add(k as u64))
}

/// How far apart the lattice's sites are for `robots` robots: the widest spacing that
/// has a site for each, from three times the room every robot needs to turn in place
/// (bounding circles [`ROBOT_CLEARANCE`] apart) down to outlines that far apart along
/// both axes; the tightest when even that is too few. Returns the sites in the order
/// robots take them and the spacing (along x, along y).
pub(super) fn sites_for(world: &World, seed: u64, robots: usize) -> (Vec<[f64; 2]>, [f64; 2]) {
    let reach = |k: usize| {
        world
            .robot
            .vertices()
            .iter()
            .map(|v| v[k].abs())
            .fold(0.0, f64::max)
    };
    let tight = [
        2.0 * reach(0) + ROBOT_CLEARANCE,
        2.0 * reach(1) + ROBOT_CLEARANCE,
    ];
    let turn = 2.0 * world.robot.radius() + ROBOT_CLEARANCE;
    let spread = [3.0, 2.0, 1.5, 1.0].map(|m| [m * turn, m * turn]);
    let packed = [0.75, 0.5, 0.25, 0.0].map(|t| {
        [
            tight[0] + t * (turn - tight[0]),
            tight[1] + t * (turn - tight[1]),
        ]
    });
    let mut last = (Vec::new(), tight);
    for step in spread.into_iter().chain(packed) {
        last = (lattice(world, seed, step), step);
        if last.0.len() >= robots {
            break;
        }
    }
    last
}

/// The sites `step` apart, shifted by `seed`, where the robot facing along x either way
/// keeps [`SPAWN_CLEARANCE`] from every obstacle; shuffled by `seed`.
fn lattice(world: &World, seed: u64, step: [f64; 2]) -> Vec<[f64; 2]> {
    let (shape, radius) = world.robot_parry();
    let clear = |p: [f64; 2], theta: f64| {
        let at = Pose::new(Vector::new(p[0], p[1]), theta);
        world
            .nearest_obstacle(shape, radius, &at)
            .is_none_or(|c| c.dist > SPAWN_CLEARANCE)
    };
    let mut rng = StdRng::seed_from_u64(seed ^ 0x517E_5EED);
    let (lo, hi) = world.extent();
    let first = [
        lo[0] + rng.gen_range(0.0..step[0]),
        lo[1] + rng.gen_range(0.0..step[1]),
    ];
    let mut sites = Vec::new();
    let mut y = first[1];
    while y < hi[1] {
        let mut x = first[0];
        while x < hi[0] {
            let p = [x, y];
            if clear(p, 0.0) && clear(p, PI) && world.inside(p) {
                sites.push(p);
            }
            x += step[0];
        }
        y += step[1];
    }
    sites.shuffle(&mut rng);
    sites
}

/// The state of `model` at `p` with `heading` (the single integrator has none).
fn state(model: Model, p: [f64; 2], heading: f64) -> Vec<f64> {
    match model {
        Model::SingleIntegrator => vec![p[0], p[1]],
        Model::KinematicUnicycle => vec![p[0], p[1], heading],
        Model::Unicycle => vec![p[0], p[1], heading, 0.0],
    }
}

/// Whether body `b` at `pose` keeps [`ROBOT_CLEARANCE`] from every body in `grid`.
fn apart(bodies: &Bodies, grid: &Grid, b: usize, pose: [f64; 3]) -> bool {
    let mut free = true;
    grid.near([pose[0], pose[1]], grid.cell(), |other, at| {
        free = free && bodies.sd(b, pose, other, at, ROBOT_CLEARANCE).is_none();
    });
    free
}

/// Places `config.robots` robots and `config.agents` agents in `world`.
pub(super) fn start(world: &World, config: &LoadConfig) -> anyhow::Result<Start> {
    let model = config.model;
    let bodies = Bodies::new(world, config.robots, &outline_parry());
    let mut grid = bodies.grid(world, config.agents);
    let radius = world.robot.radius();
    let no_room = || {
        anyhow::anyhow!(
            "map {:?} has no free space for the robot (bounding radius {radius:.2} m)",
            world.map,
        )
    };
    let full = |placed: usize| {
        anyhow::anyhow!(
            "map {:?} is full: {placed} agents placed {ROBOT_CLEARANCE} m off the robots and \
             each other, and no room for the next in {TRIES} tries; ask for fewer (--robots \
             {}, --agents {})",
            world.map,
            config.robots,
            config.agents,
        )
    };
    let (sites, step) = sites_for(world, config.seed, config.robots);
    if config.robots > sites.len() {
        anyhow::bail!(
            "map {:?} has room for {} robots of this shape on a lattice of {:.2} × {:.2} m \
             sites ({ROBOT_CLEARANCE} m apart, {SPAWN_CLEARANCE} m off the obstacles): \
             --robots {} asks for more",
            world.map,
            sites.len(),
            step[0],
            step[1],
            config.robots,
        );
    }
    let mut rngs = Vec::with_capacity(config.robots);
    let mut starts = Vec::with_capacity(config.robots);
    for (k, &p) in sites.iter().take(config.robots).enumerate() {
        let mut rng = robot_rng(config.seed, k);
        let x = state(model, p, if rng.gen_bool(0.5) { 0.0 } else { PI });
        let pose = model.pose(&x);
        grid.place(k, [pose.x, pose.y, pose.theta]);
        starts.push(x);
        rngs.push(rng);
    }
    let ball = Ball::new(radius);
    let off_starts = |k: usize, g: [f64; 2]| {
        let at = Pose::from_translation(Vector::new(g[0], g[1]));
        let mut off = true;
        grid.near(g, grid.cell(), |j, pose| {
            if off && j != k {
                let (shape, _) = bodies.shape(j);
                let there = Pose::new(Vector::new(pose[0], pose[1]), pose[2]);
                off = query::distance(&at, &ball, &there, shape).is_ok_and(|d| d.distance > 0.0);
            }
        });
        off
    };
    let mut robots = Vec::with_capacity(config.robots);
    for (k, (x, mut rng)) in starts.into_iter().zip(rngs).enumerate() {
        let goal = world
            .goal_where(&mut rng, [x[0], x[1]], SPAWN_CLEARANCE, |g| {
                off_starts(k, g)
            })
            .ok_or_else(no_room)?;
        robots.push(Robot::new(k, x, goal, rng));
    }
    let mut rng = StdRng::seed_from_u64(config.seed ^ 0xA6E7_5EED);
    let mut poses = Vec::with_capacity(config.agents);
    for k in 0..config.agents {
        let b = config.robots + k;
        let (_, agent_radius) = bodies.shape(b);
        let mut found = None;
        for _ in 0..TRIES {
            let p = world
                .free_point_for(&mut rng, agent_radius, AGENT_SPAWN_CLEARANCE)
                .ok_or_else(no_room)?;
            let pose = [p[0], p[1], rng.gen_range(-PI..PI)];
            if apart(&bodies, &grid, b, pose) {
                found = Some(pose);
                break;
            }
        }
        let pose = found.ok_or_else(|| full(k))?;
        grid.place(b, pose);
        poses.push(pose);
    }
    Ok(Start {
        robots,
        agents: Agents::new(&poses, config.seed),
        bodies,
        grid,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loadgen::world::warehouse;

    fn config(robots: usize, agents: usize, seed: u64) -> LoadConfig {
        LoadConfig {
            robots,
            agents,
            seed,
            ..LoadConfig::default()
        }
    }

    fn isometry(pose: [f64; 3]) -> Pose {
        Pose::new(Vector::new(pose[0], pose[1]), pose[2])
    }

    /// Every pair of bodies asked of parry directly, without the grid: no two starts
    /// overlap or come closer than the clearance, and none comes near an obstacle. Two
    /// 0.7 × 0.5 m robots on neighbouring sites are the clearance apart exactly; parry's
    /// distance may miss that by rounding, hence the 1e-9 m.
    #[test]
    fn starts_never_overlap() {
        let world = warehouse();
        let (sites, _) = sites_for(&world, 1, usize::MAX);
        let n = sites.len() - 40;
        let start = start(&world, &config(n, 20, 1)).unwrap();
        let poses: Vec<[f64; 3]> = (0..n + 20).map(|b| start.grid.pose(b)).collect();
        for (a, &pa) in poses.iter().enumerate() {
            let (sa, _) = start.bodies.shape(a);
            for (b, &pb) in poses.iter().enumerate().skip(a + 1) {
                let (sb, _) = start.bodies.shape(b);
                let d = query::distance(&isometry(pa), sa, &isometry(pb), sb)
                    .unwrap()
                    .distance;
                assert!(
                    d >= ROBOT_CLEARANCE - 1e-9,
                    "bodies {a} and {b}: {d} m apart"
                );
            }
        }
        for r in &start.robots {
            assert!(world.clearance(Model::KinematicUnicycle, &r.x) > SPAWN_CLEARANCE);
        }
        // The demo's fleet fits, with room to spare.
        assert!(sites.len() >= 350, "{} sites", sites.len());
    }

    #[test]
    fn a_seed_gives_one_fleet() {
        let world = warehouse();
        let a = start(&world, &config(50, 3, 7)).unwrap();
        let b = start(&world, &config(50, 3, 7)).unwrap();
        let d = start(&world, &config(50, 0, 8)).unwrap();
        for k in 0..50 {
            assert_eq!(a.robots[k].x, b.robots[k].x);
            assert_eq!(a.robots[k].goal, b.robots[k].goal);
        }
        assert_eq!(a.agents.list[2].pose, b.agents.list[2].pose);
        assert_ne!(a.robots[0].x, d.robots[0].x);
    }

    /// A fleet that fits with room to turn gets it: every robot can turn in place at its
    /// start without touching another (bounding circles the clearance apart, to
    /// rounding).
    #[test]
    fn a_small_fleet_has_room_to_turn() {
        let world = warehouse();
        let start = start(&world, &config(150, 0, 2)).unwrap();
        let r = world.robot.radius();
        for (a, ra) in start.robots.iter().enumerate() {
            for rb in &start.robots[a + 1..] {
                let d = (ra.x[0] - rb.x[0]).hypot(ra.x[1] - rb.x[1]);
                assert!(d >= 2.0 * r + ROBOT_CLEARANCE - 1e-9, "{d}");
            }
        }
    }

    /// 1,000 robots of the warehouse's first shape (0.7 × 0.5 m) cover 350 m², more than
    /// the map's free floor (about 344 m²): spawning says so instead of overlapping them.
    #[test]
    fn a_full_map_is_an_error_that_says_so() {
        let world = warehouse();
        let e = start(&world, &config(1000, 0, 1)).unwrap_err().to_string();
        assert!(
            e.contains("has room for") && e.contains("--robots 1000"),
            "{e}"
        );
    }

    /// First goals keep off the other robots' starts far more often than goals drawn
    /// with no regard to them, from the same streams.
    #[test]
    fn first_goals_keep_off_the_other_starts() {
        let world = warehouse();
        // 100 robots: a spread lattice. A fleet that fills its lattice leaves few points
        // off every start, and a goal in sight counts for more (see World::goal_where).
        let start = start(&world, &config(100, 0, 3)).unwrap();
        let ball = Ball::new(world.robot.radius());
        let on_a_start = |k: usize, goal: [f64; 2]| {
            let at = Pose::from_translation(Vector::new(goal[0], goal[1]));
            start.robots.iter().enumerate().any(|(j, other)| {
                let pose = Model::KinematicUnicycle.pose(&other.x);
                let there = isometry([pose.x, pose.y, pose.theta]);
                let (shape, _) = start.bodies.shape(j);
                j != k && query::distance(&at, &ball, &there, shape).unwrap().distance <= 0.0
            })
        };
        let kept = (0..100)
            .filter(|&k| on_a_start(k, start.robots[k].goal))
            .count();
        let blind = (0..100)
            .filter(|&k| {
                let mut rng = robot_rng(3, k);
                let _facing = rng.gen_bool(0.5);
                let x = &start.robots[k].x;
                let goal = world.goal_from(&mut rng, [x[0], x[1]], SPAWN_CLEARANCE);
                on_a_start(k, goal.unwrap())
            })
            .count();
        assert!(
            kept * 4 <= blind,
            "{kept} goals on another robot's start, {blind} blind"
        );
    }
}
