//! Agents: uncontrolled movers the load generator walks through the map and tells the
//! service about, as a tracker would people or manual forklifts.
//!
//! Each agent is a person-sized convex outline on a random walk: a constant velocity of
//! up to [`MAX_SPEED`], drawn afresh every one to two seconds, reflected off the
//! obstacles and the map's bounds. Agents walk anywhere free and do not avoid robots. The
//! load generator integrates them every tick and puts each one's [`AgentSample`] on
//! `agents/{map}/{agent}`, the run's encoding, with the protocol version attached, on every
//! side of the run.

use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::shape::ConvexPolygon as ParryPolygon;
use polycbf_proto::{version_attachment, AgentSample, Format};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use zenoh::bytes::Encoding;

use super::sides::Sides;
use super::world::World;

/// The fastest an agent walks, m/s (sent as every sample's `max_speed`).
pub const MAX_SPEED: f64 = 1.0;
/// The slowest an agent walks between standstills, m/s.
const MIN_SPEED: f64 = 0.2;
/// A walk keeps its velocity for a time drawn in this range, s.
const LEG_S: std::ops::Range<f64> = 1.0..2.0;
/// An agent moves only to poses this far off every obstacle, m.
const GAP: f64 = 0.01;

/// An agent's outline in its own frame (x forward): 0.35 m deep and 0.5 m across the
/// shoulders, corners cut by 8 cm, counter-clockwise.
pub fn outline() -> Vec<[f64; 2]> {
    let (x, y, c) = (0.175, 0.25, 0.08);
    vec![
        [x, -y + c],
        [x, y - c],
        [x - c, y],
        [-x + c, y],
        [-x, y - c],
        [-x, -y + c],
        [-x + c, -y],
        [x - c, -y],
    ]
}

/// [`outline`] as parry sees it.
pub(super) fn outline_parry() -> ParryPolygon {
    let points = outline().iter().map(|v| Vector::new(v[0], v[1])).collect();
    ParryPolygon::from_convex_polyline(points).expect("the outline is convex")
}

/// One agent.
#[derive(Debug, Clone)]
pub struct Agent {
    /// Its name in the keys.
    pub name: String,
    /// Where it is, `[x, y, θ]`, world.
    pub pose: [f64; 3],
    /// Its velocity, world, m/s.
    pub velocity: [f64; 2],
    /// Time left on the current leg of the walk, s.
    leg_left: f64,
    rng: StdRng,
}

/// The run's agents.
#[derive(Debug, Clone)]
pub struct Agents {
    /// The agents.
    pub list: Vec<Agent>,
    shape: ParryPolygon,
    radius: f64,
    vertices: Vec<[f64; 2]>,
}

impl Agents {
    /// Agents at `poses`, each walking on its own stream of `seed`.
    pub(super) fn new(poses: &[[f64; 3]], seed: u64) -> Self {
        let shape = outline_parry();
        let radius = outline()
            .iter()
            .map(|v| v[0].hypot(v[1]))
            .fold(0.0, f64::max);
        let list = poses
            .iter()
            .enumerate()
            .map(|(k, &pose)| {
                let mut rng = StdRng::seed_from_u64(
                    seed.wrapping_mul(0x2545_F491_4F6C_DD1D)
                        .wrapping_add(k as u64),
                );
                let (velocity, leg_left) = leg(&mut rng);
                Agent {
                    name: format!("a{k}"),
                    pose,
                    velocity,
                    leg_left,
                    rng,
                }
            })
            .collect();
        Self {
            list,
            shape,
            radius,
            vertices: outline(),
        }
    }

    /// The outline's radius about its frame's origin, m.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// How many agents.
    pub fn len(&self) -> usize {
        self.list.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// Walks every agent `dt` seconds on in `world`.
    pub fn step(&mut self, world: &World, dt: f64) {
        for a in &mut self.list {
            a.leg_left -= dt;
            if a.leg_left <= 0.0 {
                (a.velocity, a.leg_left) = leg(&mut a.rng);
            }
            step_one(a, world, &self.shape, self.radius, dt);
        }
    }

    /// Agent `k`'s sample as the service takes it.
    pub fn sample(&self, k: usize) -> AgentSample {
        let a = &self.list[k];
        AgentSample {
            shape: self.vertices.clone(),
            pose: a.pose,
            velocity: a.velocity,
            max_speed: Some(MAX_SPEED),
            ttl_s: None,
        }
    }
}

/// A fresh leg of the walk: a velocity (a standstill one time in ten) and its duration.
fn leg(rng: &mut StdRng) -> ([f64; 2], f64) {
    let speed = if rng.gen_bool(0.1) {
        0.0
    } else {
        rng.gen_range(MIN_SPEED..MAX_SPEED)
    };
    let (s, c) = rng
        .gen_range(-std::f64::consts::PI..std::f64::consts::PI)
        .sin_cos();
    ([speed * c, speed * s], rng.gen_range(LEG_S))
}

/// One agent's step: to the moved pose, turned to face its velocity if that pose is free
/// too; else it stays and its velocity is reflected off what it would have hit (the
/// nearest obstacle's surface, or the bounds).
fn step_one(a: &mut Agent, world: &World, shape: &ParryPolygon, radius: f64, dt: f64) {
    let [vx, vy] = a.velocity;
    if vx == 0.0 && vy == 0.0 {
        return;
    }
    let p = [a.pose[0] + vx * dt, a.pose[1] + vy * dt];
    let (lo, hi) = world.extent();
    let out: Vec<usize> = (0..2)
        .filter(|&k| p[k] - radius < lo[k] || p[k] + radius > hi[k])
        .collect();
    if !out.is_empty() {
        for k in out {
            let inward = if p[k] - radius < lo[k] { 1.0 } else { -1.0 };
            a.velocity[k] = inward * a.velocity[k].abs();
        }
        return;
    }
    let facing = vy.atan2(vx);
    let free = |theta: f64| {
        let at = Pose::new(Vector::new(p[0], p[1]), theta);
        match world.nearest_obstacle(shape, radius, &at) {
            Some(c) if c.dist <= GAP => Err(c.normal1),
            _ => Ok(theta),
        }
    };
    match free(facing).or_else(|_| free(a.pose[2])) {
        Ok(theta) => a.pose = [p[0], p[1], theta],
        Err(n) => {
            // n points from the agent into the obstacle: take away the velocity along it.
            let v = Vector::new(vx, vy);
            let into = v.dot(n);
            if into > 0.0 {
                let r = v - 2.0 * into * n;
                a.velocity = [r.x, r.y];
            } else {
                // Sliding along a surface it already touches: turn back.
                a.velocity = [-vx, -vy];
            }
        }
    }
}

/// One declared publisher per agent and side, on the run's encoding: every side's
/// server is told where the agents are.
pub(super) struct Publishers {
    /// Agent index and its publisher, side by side.
    publishers: Vec<(usize, zenoh::pubsub::Publisher<'static>)>,
    format: Format,
}

impl Publishers {
    /// Declares a publisher on `keys.agent(map, name)` for every agent on every side.
    pub(super) async fn declare(sides: &Sides, map: &str, agents: &Agents) -> anyhow::Result<Self> {
        let format = sides.first().format();
        let mut publishers = Vec::with_capacity(agents.len() * sides.count());
        for client in sides.all() {
            for (k, a) in agents.list.iter().enumerate() {
                let key = client.keys().agent(map, &a.name);
                let publisher = client
                    .session()
                    .declare_publisher(key.clone())
                    .encoding(Encoding::from(format.encoding()))
                    .await
                    .map_err(|e| anyhow::anyhow!("declaring a publisher on {key}: {e}"))?;
                publishers.push((k, publisher));
            }
        }
        Ok(Self { publishers, format })
    }

    /// Puts every agent's sample on every side; returns how many puts went out.
    pub(super) async fn publish(&self, agents: &Agents) -> u64 {
        let mut sent = 0;
        for (k, publisher) in &self.publishers {
            let payload = self.format.encode(&agents.sample(*k));
            if publisher
                .put(payload)
                .attachment(version_attachment())
                .await
                .is_ok()
            {
                sent += 1;
            }
        }
        sent
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loadgen::world::warehouse;

    /// A minute of walking at 100 Hz in the warehouse: no agent's outline ever touches an
    /// obstacle or leaves the map, and they do walk (reflections do not pin them).
    #[test]
    fn agents_stay_off_obstacles() {
        let world = warehouse();
        let mut rng = StdRng::seed_from_u64(5);
        let shape = outline_parry();
        let poses: Vec<[f64; 3]> = (0..40)
            .map(|_| {
                let p = world.free_point_for(&mut rng, 0.31, 0.05).unwrap();
                [p[0], p[1], 0.0]
            })
            .collect();
        let mut agents = Agents::new(&poses, 9);
        let (lo, hi) = world.extent();
        let mut travelled = vec![0.0; agents.len()];
        for _ in 0..6000 {
            let before: Vec<[f64; 3]> = agents.list.iter().map(|a| a.pose).collect();
            agents.step(&world, 0.01);
            for (k, a) in agents.list.iter().enumerate() {
                let at = Pose::new(Vector::new(a.pose[0], a.pose[1]), a.pose[2]);
                let sd = world
                    .nearest_obstacle(&shape, agents.radius(), &at)
                    .map_or(f64::INFINITY, |c| c.dist);
                // Agents only move to poses more than GAP off everything.
                assert!(sd > GAP, "agent {k} at {:?}: sd {sd}", a.pose);
                for i in 0..2 {
                    assert!(a.pose[i] > lo[i] && a.pose[i] < hi[i]);
                }
                travelled[k] += (a.pose[0] - before[k][0]).hypot(a.pose[1] - before[k][1]);
                let speed = a.velocity[0].hypot(a.velocity[1]);
                assert!(speed <= MAX_SPEED + 1e-12, "{speed}");
            }
        }
        let least = travelled.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(least > 5.0, "an agent walked only {least} m in a minute");
    }

    #[test]
    fn samples_carry_the_outline_pose_and_speed_bound() {
        let agents = Agents::new(&[[3.0, 2.0, 0.5]], 1);
        let s = agents.sample(0);
        assert_eq!(s.shape, outline());
        assert_eq!(s.pose, [3.0, 2.0, 0.5]);
        assert_eq!(s.max_speed, Some(MAX_SPEED));
        assert_eq!(agents.list[0].name, "a0");
        for format in [Format::Json, Format::Postcard] {
            let back: AgentSample = format.decode(&format.encode(&s)).unwrap();
            assert_eq!(back, s);
        }
    }
}
