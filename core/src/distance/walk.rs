//! The critical point by a local walk on the CO, without building all of it.
//!
//! When the origin is outside the CO, its projection lies on one of the few facets that
//! face the origin, near the facet whose normal points from the obstacle's centroid to
//! the robot's. The edge merge of Lemma 2 can be entered at any angle: binary search
//! finds the obstacle edge and the robot edge that come first at or after it. From there
//! the walk steps along the merge, forwards or backwards, the way the foot of the
//! perpendicular from the origin says, so the boundary comes nearer the origin with every
//! step, through facets that do not face it too (close or long shapes, whose start facet
//! may be on the side). Finding the start costs O(log n + log m), and each step one facet.
//!
//! Every answer carries a certificate that it is the projection: a facet that faces the
//! origin (`b < 0`) and holds the foot of the perpendicular from it, or a CO vertex whose
//! normal cone holds the origin, next to a facet that faces it. Where the walk cannot
//! produce one — the origin inside, a walk that comes down to the nearest point of a
//! facet that does not face the origin, rounding at a parallel pair — it returns `None`,
//! and the caller turns to the pass over the merge (which answers inside) and then to the
//! whole CO.
//!
//! The merge is walked as two infinite periodic sequences of normal angles: obstacle edge
//! `i` (any integer) is edge `i mod n` of the obstacle's merge order, at its angle plus
//! `2π ⌊i / n⌋`, and likewise for the robot, so a walk may cross angle 0 in either direction
//! without a special case.

use std::f64::consts::TAU;

use nalgebra::Vector2;

use super::exact::{foot, Foot};
use super::{Active, Critical};
use crate::configuration_obstacle::{make_facet, merge_step, Facet};
use crate::polygon::{ConvexPolygon, MergeEdge};
use crate::pose::PlacedRobot;

/// `z*` when the origin is outside the CO, by the walk; `None` hands over to the whole CO.
#[inline]
pub(crate) fn critical_point(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
) -> Option<Critical> {
    walk(robot, obstacle, towards(robot, obstacle))
}

/// The walk from the facet that faces `towards` (from the obstacle's centroid to the
/// robot's).
#[inline(never)]
fn walk(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
    towards: Vector2<f64>,
) -> Option<Critical> {
    let walk = Walk::new(robot, obstacle);
    if towards == Vector2::zeros() {
        return None;
    }
    walk.run(walk.start(rough_angle(&towards)))
}

impl Walk<'_> {
    /// The walk from the facet at `state` to the projection.
    #[inline(always)]
    fn run(&self, mut state: State) -> Option<Critical> {
        // The facet at `state`, the place after it and the CO vertex where it starts,
        // carried from step to step so that each step makes one new facet.
        let (mut facet, mut next, mut start) = self.facet(state);
        // +1 walking forwards, -1 backwards: a walk that turns back has lost its way.
        let mut heading = 0;
        for _ in 0..self.o.len() + self.r.len() {
            let (end_vertex, end) = self.vertex(next);
            match foot(&start, &end) {
                Foot::Before => {
                    // Its start vertex, if the origin is past the end of the facet before.
                    let (prev, before, prev_start) = self.prev(state)?;
                    if foot(&prev_start, &start) == Foot::Past && faces(&before, &facet) {
                        let active = Active::Vertex {
                            before,
                            after: facet,
                        };
                        return Some(outside(start, active));
                    }
                    if heading > 0 {
                        return None;
                    }
                    heading = -1;
                    (state, facet, next, start) = (prev, before, state, prev_start);
                }
                Foot::Past => {
                    // Its end vertex, if the origin is before the start of the next facet.
                    let (after, after_next, _) = self.facet(next);
                    if foot(&end, &self.point(after_next)) == Foot::Before && faces(&facet, &after)
                    {
                        let active = Active::Vertex {
                            before: facet,
                            after,
                        };
                        return Some(outside(end, active));
                    }
                    if heading < 0 {
                        return None;
                    }
                    heading = 1;
                    (state, facet, next, start) = (next, after, after_next, end);
                }
                // On the facet's line: exact from its plane rather than from the vertices.
                Foot::On if facet.b < 0.0 => {
                    let active = Active::Facet {
                        facet,
                        end: end_vertex,
                    };
                    return Some(outside(facet.a * facet.b, active));
                }
                // The nearest point of a facet that does not face the origin: the origin is
                // inside, or the walk came down to the far side.
                Foot::On => return None,
            }
        }
        None
    }
}

/// From the obstacle's centroid to the robot's, world frame, by the rough rotation (to
/// 1e-4 of the robot centroid's distance from its body origin): it only picks where the
/// walk starts, and needs no wait for `sin_cos`.
#[inline(always)]
fn towards(robot: &PlacedRobot<'_>, obstacle: &ConvexPolygon) -> Vector2<f64> {
    let (c, s) = robot.rough_cos_sin;
    let centre = robot.shape.centroid();
    let robot_centre = robot.pose.position()
        + Vector2::new(c * centre.x - s * centre.y, s * centre.x + c * centre.y);
    robot_centre - obstacle.centroid().coords
}

/// True when the discs inscribed about the two centroids overlap. Then so do the shapes:
/// the origin is inside the CO, and the walk would only find that out. The discs are
/// shrunk by the rough rotation's error in [`towards`] (each entry of the rough rotation is
/// within 4e-5, so the centroid moves by less than `1e-4 (|c_x| + |c_y|)`).
#[inline]
pub(crate) fn surely_inside(robot: &PlacedRobot<'_>, obstacle: &ConvexPolygon) -> bool {
    let centre = robot.shape.centroid();
    let slack = 1e-4 * (centre.x.abs() + centre.y.abs());
    let r = robot.shape.inradius() + obstacle.inradius() - slack;
    r > 0.0 && towards(robot, obstacle).norm_squared() < r * r
}

/// True when the bounding circles are apart. Then so are the shapes: the origin is
/// outside the CO, and the inside pass would only find that out.
#[inline]
pub(crate) fn surely_outside(robot: &PlacedRobot<'_>, obstacle: &ConvexPolygon) -> bool {
    let (centre, rb) = robot.bounding_circle();
    let (co, ro) = obstacle.bounding_circle();
    (centre - co.coords).norm_squared() > (rb + ro) * (rb + ro)
}

/// The angle of `v` in [0, 2π), to 4e-6 rad: where the walk starts matters only for
/// how far it walks, so `atan2` itself is not needed.
#[inline]
fn rough_angle(v: &Vector2<f64>) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (x, y) = (v.x.abs(), v.y.abs());
    let r = x.min(y) / x.max(y);
    let r2 = r * r;
    // atan on [0, 1]: an odd polynomial of degree 11 (3.4e-6 rad at most).
    let t = (((((-0.013_480_47 * r2 + 0.057_477_314) * r2 - 0.121_239_071) * r2 + 0.195_635_925)
        * r2
        - 0.332_994_597)
        * r2
        + 0.999_995_63)
        * r;
    let t = if y > x { FRAC_PI_2 - t } else { t };
    let t = if v.x < 0.0 { PI - t } else { t };
    if v.y < 0.0 {
        TAU - t
    } else {
        t
    }
}

/// True when either facet at a CO vertex faces the origin (`b < 0`): the origin in the
/// vertex's normal cone is then outside, as the whole CO's search asks of its answers.
#[inline(always)]
fn faces(before: &Facet, after: &Facet) -> bool {
    before.b < 0.0 || after.b < 0.0
}

fn outside(z_star: Vector2<f64>, active: Active) -> Critical {
    Critical {
        sd: z_star.norm(),
        z_star,
        active,
        inside: false,
    }
}

/// A place in the merge: `i` obstacle edges and `j` robot edges come before it, counted
/// from each polygon's first edge in merge order. The facet there is made by obstacle
/// edge or vertex `i` and robot vertex or edge `j`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct State {
    i: isize,
    j: isize,
}

struct Walk<'a> {
    robot: &'a PlacedRobot<'a>,
    /// The obstacle's edges in merge order.
    o: &'a [MergeEdge],
    /// The robot's body-frame edges in merge order; `−R`'s normal angles are theirs plus
    /// `turn`.
    r: &'a [MergeEdge],
    /// Their normal angles, packed for the binary search of [`start`](Self::start).
    oa: &'a [f64],
    ra: &'a [f64],
}

impl<'a> Walk<'a> {
    fn new(robot: &'a PlacedRobot<'a>, obstacle: &'a ConvexPolygon) -> Self {
        Self {
            robot,
            o: obstacle.merge_edges(),
            r: robot.shape.merge_edges(),
            oa: obstacle.merge_angles(),
            ra: robot.shape.merge_angles(),
        }
    }

    /// The place of the first facet whose normal angle is at least `phi` (in [0, 2π)).
    fn start(&self, phi: f64) -> State {
        let i = self.oa.partition_point(|&a| a < phi) as isize;
        let psi = phi - self.robot.turn;
        let j = if psi >= 0.0 {
            self.ra.partition_point(|&a| a < psi) as isize
        } else {
            self.ra.partition_point(|&a| a < psi + TAU) as isize - self.r.len() as isize
        };
        State { i, j }
    }

    /// Obstacle edge `i` of the merge: the edge, and its unwrapped normal angle.
    #[inline(always)]
    fn obstacle_edge(&self, i: isize) -> (&MergeEdge, f64) {
        let (k, turns) = wrap(i, self.o.len());
        let e = &self.o[k];
        (e, e.angle + TAU * turns as f64)
    }

    /// Robot edge `j` of the merge: the edge, and the unwrapped normal angle of `−m_j`.
    #[inline(always)]
    fn robot_edge(&self, j: isize) -> (&MergeEdge, f64) {
        let (k, turns) = wrap(j, self.r.len());
        let e = &self.r[k];
        (e, e.angle + self.robot.turn + TAU * turns as f64)
    }

    /// The facet at `s`, the place after it, and the CO vertex where it starts (the
    /// point [`point`](Self::point) gives, from the same subtraction).
    #[inline(always)]
    fn facet(&self, s: State) -> (Facet, State, Vector2<f64>) {
        let ((eo, ao), (er, ar)) = (self.obstacle_edge(s.i), self.robot_edge(s.j));
        let (take_o, take_r) = merge_step(ao, ar);
        let start = eo.start - self.robot.world(&er.start);
        let a = if take_o {
            eo.normal
        } else {
            -self.robot.rotate(&er.normal)
        };
        let facet = make_facet(a, &start, (eo.index, er.index), (take_o, take_r));
        let next = State {
            i: s.i + take_o as isize,
            j: s.j + take_r as isize,
        };
        (facet, next, start)
    }

    /// The place before `s`, with its facet and start vertex: the later of the two edges
    /// before it was taken last, both when they are parallel. `None` if stepping forward
    /// from there would not return to `s` (rounding at a parallel pair).
    fn prev(&self, s: State) -> Option<(State, Facet, Vector2<f64>)> {
        let ((_, ao), (_, ar)) = (self.obstacle_edge(s.i - 1), self.robot_edge(s.j - 1));
        let (robot_later, obstacle_later) = merge_step(ao, ar);
        let prev = State {
            i: s.i - obstacle_later as isize,
            j: s.j - robot_later as isize,
        };
        let (facet, next, start) = self.facet(prev);
        (next == s).then_some((prev, facet, start))
    }

    /// The CO vertex at `s` as `(obstacle vertex, robot vertex)`, and its position in
    /// M_D-space.
    #[inline(always)]
    fn vertex(&self, s: State) -> ((usize, usize), Vector2<f64>) {
        let (eo, er) = (
            &self.o[wrap(s.i, self.o.len()).0],
            &self.r[wrap(s.j, self.r.len()).0],
        );
        ((eo.index, er.index), eo.start - self.robot.world(&er.start))
    }

    /// The CO vertex at `s`, where its facet starts, in M_D-space.
    #[inline(always)]
    fn point(&self, s: State) -> Vector2<f64> {
        self.vertex(s).1
    }
}

/// `(k mod len, ⌊k / len⌋)`. A walk stays within a turn or so of its start, where this
/// needs no integer division.
#[inline]
fn wrap(k: isize, len: usize) -> (usize, isize) {
    let l = len as isize;
    if (0..l).contains(&k) {
        (k as usize, 0)
    } else if (l..2 * l).contains(&k) {
        ((k - l) as usize, 1)
    } else if (-l..0).contains(&k) {
        ((k + l) as usize, -1)
    } else {
        (k.rem_euclid(l) as usize, k.div_euclid(l))
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::configuration_obstacle::ConfigurationObstacle;
    use crate::distance::exact;
    use crate::pose::Pose;

    /// `n` corners on an ellipse at jittered, evenly spread angles.
    fn ellipse(n: usize, rx: f64, ry: f64, rot: f64, jitter: &[f64]) -> ConvexPolygon {
        let (s, c) = rot.sin_cos();
        let pts: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let t = TAU * (k as f64 + 0.4 * jitter[k % jitter.len()]) / n as f64;
                let (x, y) = (rx * t.cos(), ry * t.sin());
                [c * x - s * y, s * x + c * y]
            })
            .collect();
        ConvexPolygon::new(&pts).unwrap()
    }

    fn whole(robot: &PlacedRobot<'_>, obstacle: &ConvexPolygon) -> Critical {
        exact::critical_point(&ConfigurationObstacle::new(robot, obstacle))
    }

    fn features(a: &Active) -> Vec<crate::configuration_obstacle::Feature> {
        match a {
            Active::Facet { facet, .. } => vec![facet.feature],
            Active::Vertex { before, after } => vec![before.feature, after.feature],
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

        /// Wherever the walk answers, it gives the whole CO's sd, z* and active features
        /// (to 1e-12 of the pair's size: both evaluate the same facet planes).
        #[test]
        fn walk_agrees_with_the_whole_co(
            n in 3usize..40, m in 3usize..40,
            shape in (0.1..2.0f64, 0.1..2.0f64, 0.0..TAU, prop::collection::vec(0.0..1.0f64, 8)),
            obstacle in (0.1..2.0f64, 0.1..2.0f64, 0.0..TAU, prop::collection::vec(0.0..1.0f64, 8)),
            x in -5.0..5.0f64, y in -5.0..5.0f64, theta in -10.0..10.0f64,
        ) {
            let shape = ellipse(m, shape.0, shape.1, shape.2, &shape.3);
            let obstacle = ellipse(n, obstacle.0, obstacle.1, obstacle.2, &obstacle.3);
            let robot = PlacedRobot::new(&shape, Pose::new(x, y, theta));
            let want = whole(&robot, &obstacle);
            if let Some(got) = critical_point(&robot, &obstacle) {
                let tol = 1e-12 * (10.0 + x.abs() + y.abs());
                prop_assert!(!want.inside);
                prop_assert!((got.sd - want.sd).abs() <= tol, "sd {} whole {}", got.sd, want.sd);
                prop_assert!((got.z_star - want.z_star).norm() <= tol);
                prop_assert_eq!(features(&got.active), features(&want.active));
            }
        }
    }

    /// The walk's start angle is within 4e-6 rad of `atan2`'s, all round the circle.
    #[test]
    fn rough_angle_follows_atan2() {
        for k in 0..10_000 {
            let t = TAU * k as f64 / 10_000.0;
            let v = Vector2::new(t.cos(), t.sin()) * (0.1 + k as f64);
            let got = rough_angle(&v);
            let want = crate::polygon::normal_angle(&v);
            let diff = (got - want).abs();
            assert!((0.0..TAU).contains(&got), "{got} at {t}");
            assert!(diff.min(TAU - diff) < 4e-6, "{got} vs {want} at {t}");
        }
    }

    /// Rectangles at headings that line their edges up: parallel pairs merge into one
    /// facet, and the walk still finds the whole CO's distance.
    #[test]
    fn walk_handles_parallel_edges() {
        let shape = ConvexPolygon::regular(8, 0.7).unwrap();
        let obstacle = ConvexPolygon::regular(8, 1.1).unwrap();
        let mut answered = 0;
        for k in 0..64 {
            let theta = k as f64 * std::f64::consts::FRAC_PI_4 / 2.0;
            let phi = 0.3 * k as f64;
            let robot =
                PlacedRobot::new(&shape, Pose::new(3.0 * phi.cos(), 3.0 * phi.sin(), theta));
            let want = whole(&robot, &obstacle);
            if let Some(got) = critical_point(&robot, &obstacle) {
                answered += 1;
                assert!(
                    (got.sd - want.sd).abs() < 1e-12,
                    "k {k}: {} vs {}",
                    got.sd,
                    want.sd
                );
                assert!((got.z_star - want.z_star).norm() < 1e-12);
            }
        }
        assert!(answered >= 48, "the walk answered only {answered} of 64");
    }

    /// The walk answers almost every outside pair itself, on the benchmark's kind of
    /// pairs (32 vertices each, centres 0.5 to 4 apart), and every one of 4 to 6
    /// vertices each, whose start facet often does not face the origin.
    #[test]
    fn walk_answers_most_outside_pairs() {
        let (walked, outside) = walk_outside_pairs(32..=32, 0x1234_5678);
        assert!(outside > 300, "only {outside} of 1000 pairs are apart");
        assert!(
            walked * 100 >= outside * 95,
            "walked {walked} of {outside} outside pairs"
        );
        let (walked, outside) = walk_outside_pairs(4..=6, 0x5eed);
        assert!(outside > 300, "only {outside} of 1000 pairs are apart");
        assert_eq!(
            walked, outside,
            "walked {walked} of {outside} small outside pairs"
        );
    }

    /// Of 1000 seeded pairs of ellipse polygons with vertex counts in `sizes`: how many
    /// the walk answers, and how many are apart.
    fn walk_outside_pairs(sizes: std::ops::RangeInclusive<usize>, seed: u64) -> (usize, usize) {
        let mut seed = seed;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut walked, mut outside) = (0, 0);
        for _ in 0..1000 {
            let mut poly = || {
                let span = (sizes.end() - sizes.start() + 1) as f64;
                let n = sizes.start() + (span * next()) as usize;
                let (rx, ry, rot) = (0.5 + next(), 0.5 + next(), TAU * next());
                let jitter: Vec<f64> = (0..n).map(|_| next()).collect();
                ellipse(n, rx, ry, rot, &jitter)
            };
            let (shape, obstacle) = (poly(), poly());
            let (d, phi, theta) = (0.5 + 3.5 * next(), TAU * next(), TAU * next());
            let robot = PlacedRobot::new(&shape, Pose::new(d * phi.cos(), d * phi.sin(), theta));
            outside += !whole(&robot, &obstacle).inside as usize;
            walked += critical_point(&robot, &obstacle).is_some() as usize;
        }
        (walked, outside)
    }
}
