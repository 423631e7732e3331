//! The load generator's own view of a map: obstacle polygons, free space to spawn robots
//! and goals in, and the independent collision check.
//!
//! The collision check uses parry's contact query, not polycbf's signed distance, so a
//! bug in the service's geometry cannot hide a collision from the report.

use nalgebra::Vector2;
use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::query;
use parry2d_f64::shape::{Ball, ConvexPolygon as ParryPolygon, Segment};
use polycbf_core::cbf::CbfOrder;
use polycbf_core::grid::{Aabb, BoxGrid, CELL};
use polycbf_core::model::Model;
use polycbf_core::ConvexPolygon;
use polycbf_proto::{MapState, Order, ShapeRef};
use rand::Rng;

/// A signed distance below this is a collision.
pub const COLLISION_TOLERANCE: f64 = 1e-6;

/// Start poses and goals keep this much free space around the robot's bounding circle
/// to the obstacles, m.
pub const SPAWN_CLEARANCE: f64 = 0.3;

/// Contacts are looked for this far out, so the check also measures clearance.
const PREDICTION: f64 = 1.0;

/// An obstacle, as the independent check sees it.
#[derive(Debug)]
struct Obstacle {
    shape: ParryPolygon,
    center: Vector,
    radius: f64,
    /// Axis-aligned bounds (lower, upper corner): far tighter than the circle for a
    /// long shelf.
    aabb: ([f64; 2], [f64; 2]),
}

impl Obstacle {
    /// A lower bound on the distance from `p` to the obstacle.
    fn distance_bound(&self, p: &Vector) -> f64 {
        let (lo, hi) = self.aabb;
        let dx = (lo[0] - p.x).max(p.x - hi[0]).max(0.0);
        let dy = (lo[1] - p.y).max(p.y - hi[1]).max(0.0);
        (dx * dx + dy * dy)
            .sqrt()
            .max((self.center - p).length() - self.radius)
    }
}

/// A map and a robot shape, ready for spawning and checking.
#[derive(Debug)]
pub struct World {
    /// The map's name.
    pub map: String,
    /// The map's version when it was read.
    pub version: u64,
    /// Obstacles as (id, vertices), for plots.
    pub outlines: Vec<(String, Vec<[f64; 2]>)>,
    /// The robot's body-frame shape.
    pub robot: ConvexPolygon,
    /// How requests name the robot's shape.
    pub shape_ref: ShapeRef,
    /// The CBF rate the map asks for (`defaults.gamma`, else the server's default).
    pub gamma: f64,
    /// The CBF order the map asks for (`defaults.order`; `None`: the model's default).
    pub order: Option<Order>,
    /// How long the service counts a robot's entry (`defaults.fleet_ttl_s`, else the
    /// protocol's default), s.
    pub fleet_ttl_s: f64,
    obstacles: Vec<Obstacle>,
    /// The obstacles' boxes on a grid: the broad phase of [`World::nearest_obstacle`].
    grid: BoxGrid,
    robot_parry: ParryPolygon,
    robot_radius: f64,
    lo: [f64; 2],
    hi: [f64; 2],
}

fn parry_polygon(vertices: &[[f64; 2]]) -> Option<ParryPolygon> {
    let points: Vec<Vector> = vertices.iter().map(|v| Vector::new(v[0], v[1])).collect();
    ParryPolygon::from_convex_polyline(points)
}

impl World {
    /// The map's obstacles and the robot `shape` (a shape named in the map; `None` takes
    /// the map's first shape, or a 0.4 m triangle if it has none).
    pub fn new(map: &MapState, shape: Option<&str>) -> anyhow::Result<Self> {
        anyhow::ensure!(
            map.dimension == 2,
            "map {:?} is {}D: the load generator drives robots on 2D maps only",
            map.map,
            map.dimension
        );
        // A 2D map holds [x, y] vertices only (the server refuses any other).
        let plane = |v: &polycbf_proto::Vertices| v.plane().unwrap_or_default().to_vec();
        let (shape_ref, vertices) = match shape {
            Some(name) => {
                let v = map.shapes.get(name).ok_or_else(|| {
                    anyhow::anyhow!(
                        "map {:?} has no shape {name:?} (it has: {})",
                        map.map,
                        map.shapes.keys().cloned().collect::<Vec<_>>().join(", ")
                    )
                })?;
                (ShapeRef::Named(name.to_string()), plane(v))
            }
            None => match map.shapes.iter().next() {
                Some((name, v)) => (ShapeRef::Named(name.clone()), plane(v)),
                None => {
                    let v = vec![[0.25, 0.0], [-0.15, 0.15], [-0.15, -0.15]];
                    (ShapeRef::Vertices(v.clone().into()), v)
                }
            },
        };
        let robot =
            ConvexPolygon::new(&vertices).map_err(|e| anyhow::anyhow!("robot shape: {e}"))?;
        let robot_parry =
            parry_polygon(&vertices).ok_or_else(|| anyhow::anyhow!("robot shape: degenerate"))?;
        let mut obstacles = Vec::new();
        let mut boxes = Vec::new();
        let mut outlines = Vec::new();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for o in &map.obstacles {
            let vertices = plane(&o.vertices);
            let polygon = ConvexPolygon::new(&vertices)
                .map_err(|e| anyhow::anyhow!("obstacle {}: {e}", o.id))?;
            let (center, radius) = polygon.bounding_circle();
            boxes.push(Aabb::of(&polygon));
            let shape = parry_polygon(&vertices)
                .ok_or_else(|| anyhow::anyhow!("obstacle {}: degenerate", o.id))?;
            let mut aabb = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
            for v in &vertices {
                for k in 0..2 {
                    aabb.0[k] = aabb.0[k].min(v[k]);
                    aabb.1[k] = aabb.1[k].max(v[k]);
                }
            }
            for k in 0..2 {
                lo[k] = lo[k].min(aabb.0[k]);
                hi[k] = hi[k].max(aabb.1[k]);
            }
            obstacles.push(Obstacle {
                shape,
                center: Vector::new(center.x, center.y),
                radius,
                aabb,
            });
            outlines.push((o.id.clone(), vertices));
        }
        if obstacles.is_empty() {
            lo = [-10.0, -10.0];
            hi = [10.0, 10.0];
        }
        Ok(Self {
            map: map.map.clone(),
            version: map.version,
            outlines,
            robot_radius: robot.radius(),
            robot,
            robot_parry,
            shape_ref,
            gamma: map.defaults.gamma.unwrap_or(polycbf_proto::DEFAULT_GAMMA),
            order: map.defaults.order,
            fleet_ttl_s: (map.defaults.fleet_ttl_s).unwrap_or(polycbf_proto::DEFAULT_FLEET_TTL_S),
            obstacles,
            grid: BoxGrid::new(boxes, CELL),
            lo,
            hi,
        })
    }

    /// What multiplies the most h can fall in one tick to give the sampling margin ε:
    /// h settles where the constraint's right-hand side vanishes, at ε/γ for the first
    /// order and ε/(α1 α2) for the high order the server will use for `model` here.
    pub fn margin_gain(&self, model: Model) -> f64 {
        let order = match self.order {
            Some(Order::First) => CbfOrder::FirstOrder,
            Some(Order::High { alpha1, alpha2 }) => CbfOrder::HighOrder { alpha1, alpha2 },
            None => CbfOrder::safe_default(model),
        };
        match order {
            CbfOrder::FirstOrder => self.gamma,
            CbfOrder::HighOrder { alpha1, alpha2 } => alpha1 * alpha2,
        }
    }

    /// The map `config` names, read from the server, with the robot shape it asks for.
    pub async fn read(
        client: &polycbf_client::Client,
        config: &super::config::LoadConfig,
    ) -> anyhow::Result<Self> {
        let map = client.get_map(&config.map).await?;
        Self::new(&map, config.shape.as_deref())
    }

    /// The box spanned by the obstacles (the map's extent).
    pub fn extent(&self) -> ([f64; 2], [f64; 2]) {
        (self.lo, self.hi)
    }

    /// A point where a disk around the robot, `clearance` wider than it, touches nothing.
    pub fn free_point(&self, rng: &mut impl Rng, clearance: f64) -> Option<[f64; 2]> {
        self.free_point_for(rng, self.robot_radius, clearance)
    }

    /// A point where a disk of `radius + clearance` touches nothing, inside the map.
    pub(super) fn free_point_for(
        &self,
        rng: &mut impl Rng,
        radius: f64,
        clearance: f64,
    ) -> Option<[f64; 2]> {
        let ball = Ball::new(radius + clearance);
        (0..10_000).find_map(|_| {
            let p = [
                rng.gen_range(self.lo[0]..self.hi[0]),
                rng.gen_range(self.lo[1]..self.hi[1]),
            ];
            let at = Pose::translation(p[0], p[1]);
            let free = self.obstacles.iter().all(|o| {
                query::distance(&at, &ball, &Pose::identity(), &o.shape)
                    .is_ok_and(|d| d.distance > 0.0)
            });
            (free && self.inside(p)).then_some(p)
        })
    }

    /// A free point (as [`World::free_point`]) that the robot can see from `from`: the
    /// straight segment between them keeps the robot's bounding circle off every
    /// obstacle. Falls back to any free point when none is found in a hundred tries.
    pub fn goal_from(
        &self,
        rng: &mut impl Rng,
        from: [f64; 2],
        clearance: f64,
    ) -> Option<[f64; 2]> {
        self.goal_where(rng, from, clearance, |_| true)
    }

    /// [`World::goal_from`] among the points `keep` accepts; failing that, the first
    /// visible point tried, then any free point (a goal out of sight strands a robot
    /// behind a shelf until it gives up: sight matters more than `keep`).
    pub(super) fn goal_where(
        &self,
        rng: &mut impl Rng,
        from: [f64; 2],
        clearance: f64,
        keep: impl Fn([f64; 2]) -> bool,
    ) -> Option<[f64; 2]> {
        let visible = |p: [f64; 2]| {
            let segment = Segment::new(Vector::new(from[0], from[1]), Vector::new(p[0], p[1]));
            self.obstacles.iter().all(|o| {
                query::distance(&Pose::identity(), &segment, &Pose::identity(), &o.shape)
                    .is_ok_and(|d| d.distance > self.robot_radius)
            })
        };
        let mut seen = None;
        (0..100)
            .filter_map(|_| self.free_point(rng, clearance))
            .find(|&p| {
                if keep(p) {
                    return visible(p);
                }
                if seen.is_none() && visible(p) {
                    seen = Some(p);
                }
                false
            })
            .or(seen)
            .or_else(|| self.free_point(rng, clearance))
    }

    /// Whether `p` is enclosed by the map, not just within its bounding box: a ray to
    /// each side meets an obstacle (the walls).
    pub(super) fn inside(&self, p: [f64; 2]) -> bool {
        if self.obstacles.len() < 4 {
            return true;
        }
        let origin = Vector::new(p[0], p[1]);
        [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]
            .iter()
            .all(|&(dx, dy)| {
                let ray = parry2d_f64::query::Ray::new(origin, Vector::new(dx, dy));
                self.obstacles.iter().any(|o| {
                    parry2d_f64::query::RayCast::intersects_ray(
                        &o.shape,
                        &Pose::identity(),
                        &ray,
                        f64::MAX,
                    )
                })
            })
    }

    /// The robot's smallest signed distance to any obstacle at state `x` (capped at the
    /// look-ahead of 1 m), by parry: negative is a collision.
    pub fn clearance(&self, model: Model, x: &[f64]) -> f64 {
        let pose = model.pose(x);
        let at = Pose::new(Vector::new(pose.x, pose.y), pose.theta);
        self.nearest_obstacle(&self.robot_parry, self.robot_radius, &at)
            .map_or(PREDICTION, |c| c.dist.min(PREDICTION))
    }

    /// The contact of `shape` at `at` with its nearest obstacle within the look-ahead of
    /// 1 m (`dist` its signed distance, `normal1` the world unit vector from the shape
    /// towards the obstacle); `radius` bounds the shape about its frame's origin.
    pub(super) fn nearest_obstacle(
        &self,
        shape: &ParryPolygon,
        radius: f64,
        at: &Pose,
    ) -> Option<query::Contact> {
        let center = at.translation;
        let mut near = Vec::new();
        let reach = radius + PREDICTION;
        (self.grid).within(&Vector2::new(center.x, center.y), reach, &mut near);
        let mut nearest: Option<query::Contact> = None;
        for o in near.iter().map(|&k| &self.obstacles[k]) {
            if o.distance_bound(&center) > reach {
                continue;
            }
            if let Ok(Some(c)) = query::contact(at, shape, &Pose::identity(), &o.shape, PREDICTION)
            {
                if nearest.is_none_or(|n| c.dist < n.dist) {
                    nearest = Some(c);
                }
            }
        }
        nearest
    }

    /// The robot's shape as parry sees it, and its radius about the frame's origin.
    pub(super) fn robot_parry(&self) -> (&ParryPolygon, f64) {
        (&self.robot_parry, self.robot_radius)
    }
}

/// The demo's warehouse, as the embedded server serves it.
#[cfg(test)]
pub(super) fn warehouse() -> World {
    let update: polycbf_proto::MapUpdate =
        serde_json::from_str(include_str!("../../../scenarios/maps/warehouse.json")).unwrap();
    let map = MapState {
        map: "warehouse".into(),
        version: 1,
        obstacles: update.obstacles.unwrap(),
        defaults: update.defaults.unwrap_or_default(),
        shapes: update.shapes.unwrap_or_default(),
        limits: update.limits.unwrap_or_default(),
        dimension: 2,
    };
    World::new(&map, None).unwrap()
}

#[cfg(test)]
mod tests {
    use super::*;
    use polycbf_proto::{ObstacleSpec, ParamsPatch};

    fn map(defaults: ParamsPatch) -> MapState {
        MapState {
            map: "m".into(),
            version: 1,
            obstacles: vec![ObstacleSpec {
                id: "box".into(),
                vertices: vec![[2.0, 0.0], [3.0, 0.0], [3.0, 1.0], [2.0, 1.0]].into(),
            }],
            defaults,
            ..MapState::default()
        }
    }

    #[test]
    fn the_margin_follows_the_order_the_server_will_use() {
        let plain = World::new(&map(ParamsPatch::default()), None).unwrap();
        assert_eq!(plain.margin_gain(Model::KinematicUnicycle), 1.0);
        // The unicycle's default high order, alpha1 1 and alpha2 2.
        assert_eq!(plain.margin_gain(Model::Unicycle), 2.0);
        let first = World::new(
            &map(ParamsPatch {
                gamma: Some(3.0),
                order: Some(Order::First),
                ..ParamsPatch::default()
            }),
            None,
        )
        .unwrap();
        assert_eq!(first.margin_gain(Model::Unicycle), 3.0);
    }

    /// The culls only skip obstacles beyond the look-ahead: the clearance is exactly the
    /// one found by asking parry about every obstacle.
    #[test]
    fn culled_clearance_is_the_clearance_over_every_obstacle() {
        use rand::{rngs::StdRng, SeedableRng};
        let mut state = map(ParamsPatch::default());
        // A long shelf at 30°, where the bounding circle is loose and the box is not
        // tight either, and a small box.
        let (s, c) = 0.5f64.sin_cos();
        let shelf = [[-2.0, -0.3], [2.0, -0.3], [2.0, 0.3], [-2.0, 0.3]]
            .map(|[x, y]| [c * x - s * y - 1.0, s * x + c * y + 1.5]);
        state.obstacles.push(ObstacleSpec {
            id: "shelf".into(),
            vertices: shelf.to_vec().into(),
        });
        state.obstacles.push(ObstacleSpec {
            id: "small".into(),
            vertices: vec![[0.0, -2.0], [0.2, -2.0], [0.2, -1.8]].into(),
        });
        let world = World::new(&state, None).unwrap();
        let model = Model::KinematicUnicycle;
        let mut rng = StdRng::seed_from_u64(7);
        let mut near = 0;
        for _ in 0..3000 {
            let x = [
                rng.gen_range(-5.0..5.0),
                rng.gen_range(-4.0..5.0),
                rng.gen_range(-3.2..3.2),
            ];
            let pose = model.pose(&x);
            let at = Pose::new(Vector::new(pose.x, pose.y), pose.theta);
            let every = world
                .obstacles
                .iter()
                .filter_map(|o| {
                    query::contact(
                        &at,
                        &world.robot_parry,
                        &Pose::identity(),
                        &o.shape,
                        PREDICTION,
                    )
                    .unwrap()
                    .map(|c| c.dist)
                })
                .fold(PREDICTION, f64::min);
            near += usize::from(every < PREDICTION);
            assert_eq!(world.clearance(model, &x), every, "at {x:?}");
        }
        assert!(near > 500, "only {near} poses came near an obstacle");
    }
}
