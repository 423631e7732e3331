//! The edge merge of Lemma 2: the facets of the CO in order, one at a time, from the two
//! polygons' edges sorted by normal angle, and the rule that orders two edges.

use nalgebra::{Point2, Vector2};

use super::{Facet, Feature, FeatureKind, PARALLEL_EPS};
use crate::polygon::{ConvexPolygon, MergeEdge};
use crate::pose::{rotate, PlacedRobot};

/// The facets of the CO in order, by the O(n + m) merge of edges sorted by angle
/// (Lemma 2), before [`wrap_around`](super::wrap_around). Both edge sequences start at
/// their least normal angle.
///
/// It reads each polygon's [`merge_edges`](ConvexPolygon::merge_edges) in order and holds
/// what it needs of the current edge of each, so a step loads nothing but the edge it
/// moves to.
#[derive(Debug, Clone)]
pub(crate) struct Merge<'a> {
    /// The obstacle's edges and the robot's body-frame edges, in merge order.
    o: &'a [MergeEdge],
    r: &'a [MergeEdge],
    /// The robot's pose: position, `(cos θ, sin θ)`, and `turn` (see [`PlacedRobot`]).
    p: Vector2<f64>,
    cos_sin: (f64, f64),
    turn: f64,
    /// Obstacle edges taken: the current one is `o[i]`, and `o[0]` once all are.
    i: usize,
    /// Robot edges taken, and the place of the current one in `r`.
    j: usize,
    rk: usize,
    /// The merge keys of the current edges, `+∞` once all of a polygon's edges are taken.
    ao: f64,
    ar: f64,
    /// The current edge (= start vertex) of each, by index.
    oi: usize,
    rj: usize,
    /// The current obstacle edge's normal and start vertex.
    no: Vector2<f64>,
    vo: Point2<f64>,
    /// The current robot edge's body-frame normal, and its world start vertex `w_rj`
    /// (found once per robot edge, not once per facet).
    nr: Vector2<f64>,
    w: Point2<f64>,
}

impl<'a> Merge<'a> {
    #[inline]
    pub(crate) fn new(robot: &'a PlacedRobot<'a>, obstacle: &'a ConvexPolygon) -> Self {
        let (o, r) = (obstacle.merge_edges(), robot.shape.merge_edges());
        let rk = robot.merge_start();
        let (eo, er) = (&o[0], &r[rk]);
        Self {
            o,
            r,
            p: robot.pose.position(),
            cos_sin: robot.cos_sin,
            turn: robot.turn,
            i: 0,
            j: 0,
            rk,
            ao: eo.angle,
            ar: robot_key(er.angle, robot.turn),
            oi: eo.index,
            rj: er.index,
            no: eo.normal,
            vo: eo.start,
            nr: er.normal,
            w: robot.vertex(er.index),
        }
    }

    /// Where the next facet starts, `(obstacle vertex, robot vertex)`: after the last
    /// facet, where the first one started.
    #[inline]
    pub(crate) fn start(&self) -> (usize, usize) {
        (self.oi, self.rj)
    }

    /// The next facet, by what makes it, and its plane. Normals and vertices are
    /// [`PlacedRobot::normal`] and [`PlacedRobot::vertex`]'s arithmetic on the edges held.
    #[inline(always)]
    pub(crate) fn step(&mut self) -> Option<Step> {
        let (n, m) = (self.o.len(), self.r.len());
        if self.i == n && self.j == m {
            return None;
        }
        // Both keys are in [0, 2π] or +∞, their own magnitudes (a −0.0 makes the same
        // tolerance as +0.0).
        let (take_o, take_r) = merge_step_positive(self.ao, self.ar, self.ao, self.ar);
        let a = if take_o {
            self.no
        } else {
            -rotate(self.cos_sin, &self.nr)
        };
        // Each facet passes through its start vertex c = o_i − w_j, so b = a · c.
        let b = a.dot(&(self.vo - self.w));
        let step = Step {
            oi: self.oi,
            rj: self.rj,
            a,
            b,
            take_o,
            take_r,
        };
        if take_o {
            self.i += 1;
            let e = match self.o.get(self.i) {
                Some(e) => {
                    self.ao = e.angle;
                    e
                }
                None => {
                    self.ao = f64::INFINITY;
                    &self.o[0]
                }
            };
            (self.oi, self.no, self.vo) = (e.index, e.normal, e.start);
        }
        if take_r {
            self.j += 1;
            self.rk = if self.rk + 1 == m { 0 } else { self.rk + 1 };
            let e = &self.r[self.rk];
            self.ar = if self.j < m {
                robot_key(e.angle, self.turn)
            } else {
                f64::INFINITY
            };
            (self.rj, self.nr) = (e.index, e.normal);
            self.w = Point2::from(self.p + rotate(self.cos_sin, &e.start.coords));
        }
        Some(step)
    }
}

/// The merge key of a robot edge: the angle of `−m_j` in [0, 2π), `angle(m_j^body) + turn`
/// wrapped once.
#[inline(always)]
fn robot_key(body_angle: f64, turn: f64) -> f64 {
    use std::f64::consts::TAU;
    let t = body_angle + turn;
    if t >= TAU {
        t - TAU
    } else {
        t
    }
}

impl Iterator for Merge<'_> {
    type Item = Facet;

    #[inline]
    fn next(&mut self) -> Option<Facet> {
        Some(self.step()?.facet())
    }
}

/// A facet of the merge by what makes it: its start vertex `(oi, rj)` (obstacle, robot),
/// which edges the merge takes there, and its plane.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Step {
    pub oi: usize,
    pub rj: usize,
    pub a: Vector2<f64>,
    pub b: f64,
    pub take_o: bool,
    pub take_r: bool,
}

impl Step {
    /// The facet.
    #[inline]
    pub(crate) fn facet(&self) -> Facet {
        Facet {
            a: self.a,
            b: self.b,
            feature: Feature {
                kind: kind(self.take_o, self.take_r),
                obstacle: self.oi,
                robot: self.rj,
            },
        }
    }
}

/// Which edge the merge takes next, by normal angle: the obstacle's, the robot's, or both
/// when they are parallel.
#[inline]
pub(crate) fn merge_step(obstacle_angle: f64, robot_angle: f64) -> (bool, bool) {
    merge_step_positive(
        obstacle_angle.abs(),
        robot_angle.abs(),
        obstacle_angle,
        robot_angle,
    )
}

/// [`merge_step`] of `(obstacle_angle, robot_angle)` given their magnitudes `(o, r)`, so
/// that angles known to be `>= 0`, as the [`Merge`]'s are, need no `abs`.
#[inline(always)]
fn merge_step_positive(o: f64, r: f64, obstacle_angle: f64, robot_angle: f64) -> (bool, bool) {
    // `f64::min` without its NaN handling: with a NaN angle both comparisons below are
    // false either way.
    let tol = PARALLEL_EPS * (1.0 + if o < r { o } else { r });
    (
        obstacle_angle <= robot_angle + tol,
        robot_angle <= obstacle_angle + tol,
    )
}

/// The facet with normal `a` that starts at CO vertex `start = o_oi − w_rj`, made by
/// obstacle edge (or vertex) `oi` and robot vertex (or edge) `rj` when the merge takes the
/// edges `take` says.
#[inline(always)]
pub(crate) fn make_facet(
    a: Vector2<f64>,
    start: &Vector2<f64>,
    (oi, rj): (usize, usize),
    (take_o, take_r): (bool, bool),
) -> Facet {
    Facet {
        a,
        // Each facet passes through its start vertex, so b = a · start.
        b: a.dot(start),
        feature: Feature {
            kind: kind(take_o, take_r),
            obstacle: oi,
            robot: rj,
        },
    }
}

/// The kind of facet the merge makes when it takes the obstacle's edge, the robot's, or both.
#[inline]
fn kind(take_o: bool, take_r: bool) -> FeatureKind {
    match (take_o, take_r) {
        (true, false) => FeatureKind::ObstacleEdge,
        (false, _) => FeatureKind::RobotEdge,
        (true, true) => FeatureKind::ParallelEdges,
    }
}
