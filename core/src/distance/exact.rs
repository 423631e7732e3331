//! Closed-form critical point: the projection of the origin on the CO polygon.

use nalgebra::Vector2;

use super::{Critical, Slot};
use crate::configuration_obstacle::ConfigurationObstacle;

/// `z*` of QP (10) when the origin is outside the CO, of eq. (13) when inside.
///
/// Inside (every `b_k >= 0`, touching included) the depth (12) is the least offset
/// `min_k b_k`, reached on that facet, and `z* = b_k a_k`; ties go to the first such
/// facet, which the paper allows ("any of the active constraints"). Outside, the
/// closest point lies on a facet that faces the origin (`b_k < 0`); it is either inside
/// that facet (one active constraint) or a CO vertex (two).
pub(crate) fn critical_point(co: &ConfigurationObstacle<'_>) -> Critical {
    let facets = co.facets();
    let n = facets.len();

    let (deepest, least) =
        facets
            .iter()
            .enumerate()
            .fold((0, f64::INFINITY), |(kb, bb), (k, f)| {
                if f.b < bb {
                    (k, f.b)
                } else {
                    (kb, bb)
                }
            });
    if least >= 0.0 {
        // -0.0 for an origin on the boundary would print as "-0": report +0.
        let sd = if least == 0.0 { 0.0 } else { -least };
        let z_star = facets[deepest].a * least;
        return Critical::on(co, sd, z_star, Slot::Facet(deepest), true);
    }

    // Outside: the origin projects into the interior of exactly one facet that faces it,
    // or onto the vertex whose normal cone holds it. Either way the first such feature met
    // is the answer, at distance `|z|`: on a facet `a · z <= b` with `b < 0` that contains
    // the foot of the perpendicular, the distance to the line is the distance to the CO.
    let point = |k: usize| co.vertex_point(k).coords;
    let next = |k: usize| if k + 1 == n { 0 } else { k + 1 };
    let prev = |k: usize| if k == 0 { n - 1 } else { k - 1 };
    let on = |k: usize| foot(&point(k), &point(next(k)));
    for (k, facet) in facets.iter().enumerate() {
        if facet.b >= 0.0 {
            continue;
        }
        match on(k) {
            Foot::Before if on(prev(k)) == Foot::Past => {
                return outside(co, point(k), Slot::Vertex(prev(k), k));
            }
            Foot::Past if on(next(k)) == Foot::Before => {
                return outside(co, point(next(k)), Slot::Vertex(k, next(k)));
            }
            // On the facet's line: exact from its plane rather than from the vertices.
            Foot::On => return outside(co, facet.a * facet.b, Slot::Facet(k)),
            _ => {}
        }
    }
    // Rounding left no feature claiming the origin (a facet of almost zero length next to
    // it): fall back to the nearest of all candidates.
    let mut best = (f64::INFINITY, Vector2::zeros(), Slot::Facet(deepest));
    for (k, facet) in facets.iter().enumerate() {
        if facet.b >= 0.0 {
            continue;
        }
        let (z, active) = match on(k) {
            Foot::Before => (point(k), Slot::Vertex(prev(k), k)),
            Foot::Past => (point(next(k)), Slot::Vertex(k, next(k))),
            Foot::On => (facet.a * facet.b, Slot::Facet(k)),
        };
        let dist = z.norm();
        if dist < best.0 {
            best = (dist, z, active);
        }
    }
    outside(co, best.1, best.2)
}

fn outside(co: &ConfigurationObstacle<'_>, z_star: Vector2<f64>, slot: Slot) -> Critical {
    Critical::on(co, z_star.norm(), z_star, slot, false)
}

/// Where the foot of the perpendicular from the origin falls on the segment
/// `start → end`. The origin is in the normal cone of the vertex between two facets when
/// the foot is past the end of the first and before the start of the second.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Foot {
    /// At or before `start`.
    Before,
    /// Strictly inside the segment.
    On,
    /// At or past `end`.
    Past,
}

pub(crate) fn foot(start: &Vector2<f64>, end: &Vector2<f64>) -> Foot {
    let d = end - start;
    // The foot is at start + t d with t = along / |d|².
    let along = -start.dot(&d);
    if along <= 0.0 {
        Foot::Before
    } else if along >= d.norm_squared() {
        Foot::Past
    } else {
        Foot::On
    }
}
