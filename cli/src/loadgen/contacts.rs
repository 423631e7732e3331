//! The independent check between bodies: every robot against the other robots and the
//! agents near it, by parry's contact query as for obstacles ([`super::world`]), never by
//! polycbf's signed distance.
//!
//! The broad phase is the [`Grid`] of latest poses; a pair goes to parry only when its
//! bounding circles come within the look-ahead. The batch loop checks each robot pair
//! once, after the whole fleet moved, and gives the result to both; the per-robot loop
//! checks a robot against its neighbours' latest poses right after it moved. Either way a
//! robot in contact counts once in a tick, however many bodies it touches.

use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::query;
use parry2d_f64::shape::ConvexPolygon as ParryPolygon;
use rayon::prelude::*;

use super::keep_right;
use super::world::World;

/// Bodies' latest poses `[x, y, θ]` (world), robots first, then agents: the broad phase
/// of the robot–robot and robot–agent check, on core's grid.
pub(super) type Grid = polycbf_core::grid::BodyGrid<[f64; 3]>;

/// Contacts between bodies are looked for this far out, so the check also measures the
/// clearance between robots (reported capped at it), m.
pub const ROBOT_PREDICTION: f64 = 0.25;

/// The shapes of the run's bodies: robots `0..robots`, then agents.
#[derive(Debug, Clone)]
pub(super) struct Bodies {
    robots: usize,
    robot: ParryPolygon,
    robot_radius: f64,
    agent: ParryPolygon,
    agent_radius: f64,
}

/// What a robot met this tick among the other bodies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Encounter {
    /// Least signed distance to another robot, capped at [`ROBOT_PREDICTION`], m.
    pub robot_sd: f64,
    /// Least signed distance to an agent, capped likewise, m.
    pub agent_sd: f64,
    /// The unit normal of that contact, out of the robot towards the agent (parry's).
    pub agent_normal: [f64; 2],
    /// The robot's point of that contact, from the robot's frame origin, world axes.
    pub agent_point: [f64; 2],
    /// The gap between bounding circles to the closest robot ahead within
    /// [`keep_right::CLOSE`], m.
    pub ahead: Option<f64>,
}

impl Default for Encounter {
    fn default() -> Self {
        Self {
            robot_sd: ROBOT_PREDICTION,
            agent_sd: ROBOT_PREDICTION,
            agent_normal: [0.0; 2],
            agent_point: [0.0; 2],
            ahead: None,
        }
    }
}

impl Encounter {
    fn met_robot(&mut self, sd: f64) {
        self.robot_sd = self.robot_sd.min(sd);
    }
}

/// Which robot pairs [`Bodies::check`] looks at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Pairs {
    /// Every robot near this one (it alone hears of the result).
    All,
    /// Only robots after this one; the caller gives each result to both.
    Later,
}

fn isometry(pose: [f64; 3]) -> Pose {
    Pose::new(Vector::new(pose[0], pose[1]), pose[2])
}

impl Bodies {
    /// `robots` robots of the world's robot shape and agents of `agent` (body frame,
    /// counter-clockwise).
    pub(super) fn new(world: &World, robots: usize, agent: &ParryPolygon) -> Self {
        let (robot, robot_radius) = world.robot_parry();
        let agent_radius = agent
            .points()
            .iter()
            .map(|p| p.length())
            .fold(0.0, f64::max);
        Self {
            robots,
            robot: robot.clone(),
            robot_radius,
            agent: agent.clone(),
            agent_radius,
        }
    }

    /// How many robots.
    pub(super) fn robots(&self) -> usize {
        self.robots
    }

    /// The shape of body `b` and its radius about its frame's origin.
    pub(super) fn shape(&self, b: usize) -> (&ParryPolygon, f64) {
        if b < self.robots {
            (&self.robot, self.robot_radius)
        } else {
            (&self.agent, self.agent_radius)
        }
    }

    /// The centre distance beyond which no two bodies matter to each other: contact
    /// look-ahead and the keep-right rule's reach, beyond both bounding circles.
    pub(super) fn reach(&self) -> f64 {
        2.0 * self.robot_radius.max(self.agent_radius) + ROBOT_PREDICTION.max(keep_right::CLOSE)
    }

    /// A grid over `world` for the robots and `agents` agents, cells [`Bodies::reach`]
    /// wide.
    pub(super) fn grid(&self, world: &World, agents: usize) -> Grid {
        let (lo, _) = world.extent();
        Grid::new(lo, self.reach(), self.robots + agents, [f64::NAN; 3])
    }

    /// The signed distance between bodies `a` and `b` at their poses, by parry; `None`
    /// when their bounding circles are farther apart than `prediction`, or their shapes.
    pub(super) fn sd(
        &self,
        a: usize,
        pose_a: [f64; 3],
        b: usize,
        pose_b: [f64; 3],
        prediction: f64,
    ) -> Option<f64> {
        self.contact(a, pose_a, b, pose_b, prediction)
            .map(|c| c.dist)
    }

    /// [`Bodies::sd`]'s contact: its distance, the unit normal out of `a` towards `b`
    /// and `a`'s point of it (the deepest, in contact), world.
    fn contact(
        &self,
        a: usize,
        pose_a: [f64; 3],
        b: usize,
        pose_b: [f64; 3],
        prediction: f64,
    ) -> Option<query::Contact> {
        let ((sa, ra), (sb, rb)) = (self.shape(a), self.shape(b));
        let centres = length([pose_a[0] - pose_b[0], pose_a[1] - pose_b[1]]);
        if centres - ra - rb > prediction {
            return None;
        }
        query::contact(&isometry(pose_a), sa, &isometry(pose_b), sb, prediction)
            .ok()
            .flatten()
    }

    /// Bodies near robot `k` at `pose` in `grid` (itself left out), into `out`: what
    /// [`Bodies::check`] needs, copied so that a shared grid's lock need not be held
    /// for the narrow phase.
    pub(super) fn neighbours(
        &self,
        grid: &Grid,
        k: usize,
        pose: [f64; 3],
        out: &mut Vec<(usize, [f64; 3])>,
    ) {
        out.clear();
        let reach = self.reach();
        grid.near([pose[0], pose[1]], reach, |b, at| {
            if b != k && length([at[0] - pose[0], at[1] - pose[1]]) <= reach {
                out.push((b, at));
            }
        });
    }

    /// Checks robot `k` at `pose`, travelling along the unit vector `travel`, against
    /// `neighbours` (from [`Bodies::neighbours`]). With [`Pairs::Later`] robots before `k`
    /// are left out and `later(j, sd)` hears of every robot `j > k` within the look-ahead.
    pub(super) fn check(
        &self,
        k: usize,
        pose: [f64; 3],
        travel: [f64; 2],
        neighbours: &[(usize, [f64; 3])],
        pairs: Pairs,
        mut later: impl FnMut(usize, f64),
    ) -> Encounter {
        let mut met = Encounter::default();
        for &(b, at) in neighbours {
            if b < self.robots {
                let d = [at[0] - pose[0], at[1] - pose[1]];
                let gap = length(d) - 2.0 * self.robot_radius;
                if keep_right::is_ahead(travel, d) && gap < keep_right::CLOSE {
                    met.ahead = Some(met.ahead.map_or(gap, |g: f64| g.min(gap)));
                }
                if pairs == Pairs::Later && b < k {
                    continue;
                }
                if let Some(sd) = self.sd(k, pose, b, at, ROBOT_PREDICTION) {
                    met.met_robot(sd);
                    if pairs == Pairs::Later {
                        later(b, sd);
                    }
                }
            } else if let Some(c) = self.contact(k, pose, b, at, ROBOT_PREDICTION) {
                if c.dist < met.agent_sd {
                    met.agent_sd = c.dist;
                    met.agent_normal = [c.normal1.x, c.normal1.y];
                    met.agent_point = [c.point1.x - pose[0], c.point1.y - pose[1]];
                }
            }
        }
        met
    }

    /// [`Bodies::check`] for every robot of the batch loop, each pair once: the robots'
    /// poses and those of the agents are already in `grid`; `travel[k]` is robot `k`'s
    /// direction of travel. Runs in chunks of robots on rayon's pool; what a chunk finds
    /// for robots after its own is folded in once every chunk is done (the least sd, so
    /// the order does not matter).
    pub(super) fn check_all(&self, grid: &Grid, travel: &[[f64; 2]]) -> Vec<Encounter> {
        const CHUNK: usize = 64;
        let n = self.robots;
        // A chunk's own robots' encounters, and the (later robot, sd) pairs it found.
        type Found = (Vec<Encounter>, Vec<(usize, f64)>);
        let chunks: Vec<Found> = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let (mut near, mut later) = (Vec::new(), Vec::new());
                let own = (c * CHUNK..((c + 1) * CHUNK).min(n))
                    .map(|k| {
                        let pose = grid.pose(k);
                        self.neighbours(grid, k, pose, &mut near);
                        self.check(k, pose, travel[k], &near, Pairs::Later, |j, sd| {
                            later.push((j, sd))
                        })
                    })
                    .collect();
                (own, later)
            })
            .collect();
        let mut met: Vec<Encounter> = chunks.iter().flat_map(|(own, _)| own.clone()).collect();
        for (j, sd) in chunks.iter().flat_map(|(_, later)| later.iter().copied()) {
            met[j].met_robot(sd);
        }
        met
    }
}

/// The length of `d`: the root of its squares' sum, for the many pairs of every tick
/// (cheaper than `f64::hypot`, which guards against an overflow no map comes near).
pub(super) fn length(d: [f64; 2]) -> f64 {
    (d[0] * d[0] + d[1] * d[1]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use polycbf_proto::{MapState, ParamsPatch};

    fn bodies(robots: usize) -> (World, Bodies) {
        let map = MapState {
            map: "open".into(),
            version: 1,
            obstacles: Vec::new(),
            defaults: ParamsPatch::default(),
            shapes: [(
                "amr".to_string(),
                vec![[0.35, 0.25], [-0.35, 0.25], [-0.35, -0.25], [0.35, -0.25]].into(),
            )]
            .into(),
            ..MapState::default()
        };
        let world = World::new(&map, None).unwrap();
        let agent = super::super::agents::outline_parry();
        let b = Bodies::new(&world, robots, &agent);
        (world, b)
    }

    fn run(poses: &[[f64; 3]]) -> Vec<Encounter> {
        let (world, b) = bodies(poses.len());
        let mut grid = b.grid(&world, 0);
        for (k, &p) in poses.iter().enumerate() {
            grid.place(k, p);
        }
        b.check_all(&grid, &vec![[1.0, 0.0]; poses.len()])
    }

    /// Two 0.7 × 0.5 m boxes side by side along x: centres 0.69 m apart overlap by
    /// 1 cm, 0.71 m apart miss by 1 cm. parry's polygon contact is exact to rounding, so
    /// the 1e-9 m tolerance only absorbs that.
    #[test]
    fn a_planted_overlap_is_found_and_a_near_miss_is_not() {
        let overlap = run(&[[5.0, 5.0, 0.0], [5.69, 5.0, 0.0], [9.0, 9.0, 1.0]]);
        assert!((overlap[0].robot_sd + 0.01).abs() < 1e-9, "{overlap:?}");
        assert!((overlap[1].robot_sd + 0.01).abs() < 1e-9, "{overlap:?}");
        assert_eq!(overlap[2].robot_sd, ROBOT_PREDICTION);

        let miss = run(&[[5.0, 5.0, 0.0], [5.71, 5.0, 0.0]]);
        assert!((miss[0].robot_sd - 0.01).abs() < 1e-9, "{miss:?}");
        assert!((miss[1].robot_sd - 0.01).abs() < 1e-9, "{miss:?}");
        // Turned a quarter, the second box's long side faces the first: 0.6 m apart
        // their extents (0.35 + 0.25) just touch, 0.59 m apart they overlap.
        let turned = run(&[[5.0, 5.0, 0.0], [5.59, 5.0, std::f64::consts::FRAC_PI_2]]);
        assert!((turned[0].robot_sd + 0.01).abs() < 1e-9, "{turned:?}");
    }

    /// The grid and the bounding-circle cull only skip pairs beyond the look-ahead: over a
    /// dense random fleet every robot's least sd is the one found by asking parry about
    /// every other robot (to the last bits, see below).
    #[test]
    fn the_broad_phase_misses_no_pair() {
        use rand::{rngs::StdRng, Rng, SeedableRng};
        let mut rng = StdRng::seed_from_u64(11);
        let poses: Vec<[f64; 3]> = (0..300)
            .map(|_| {
                [
                    rng.gen_range(-9.0..9.0),
                    rng.gen_range(-9.0..9.0),
                    rng.gen_range(-3.2..3.2),
                ]
            })
            .collect();
        let met = run(&poses);
        let (_, b) = bodies(poses.len());
        let mut contacts = 0;
        for (k, p) in poses.iter().enumerate() {
            let every = poses
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != k)
                .filter_map(|(_, q)| {
                    query::contact(
                        &isometry(*p),
                        &b.robot,
                        &isometry(*q),
                        &b.robot,
                        ROBOT_PREDICTION,
                    )
                    .unwrap()
                    .map(|c| c.dist)
                })
                .fold(ROBOT_PREDICTION, f64::min);
            contacts += usize::from(every < 0.0);
            // Each pair is asked once, one way round; parry's answer the other way round
            // may differ in the last bits.
            assert!(
                (met[k].robot_sd - every).abs() < 1e-12,
                "robot {k}: {} {every}",
                met[k].robot_sd
            );
        }
        assert!(contacts > 20, "only {contacts} robots in contact");
    }

    #[test]
    fn agents_are_checked_apart_from_robots() {
        let (world, b) = bodies(1);
        let mut grid = b.grid(&world, 1);
        grid.place(0, [0.0, 0.0, 0.0]);
        // The agent's outline reaches 0.175 m ahead of its centre: 0.5 m from the
        // robot's centre it overlaps the robot's front (0.35 m) by 0.025 m.
        grid.place(1, [0.5, 0.0, 0.0]);
        let met = b.check_all(&grid, &[[1.0, 0.0]]);
        assert_eq!(met[0].robot_sd, ROBOT_PREDICTION);
        assert!((met[0].agent_sd + 0.025).abs() < 1e-9, "{met:?}");
        assert_eq!(met[0].ahead, None, "agents take no part in keeping right");
    }
}
