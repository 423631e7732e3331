//! Closed-form critical point: the projection of the origin on the CO polygon.

use nalgebra::Vector2;

use super::{ActiveSet, Critical};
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
        let a = facets[deepest].a;
        return Critical {
            // -0.0 for an origin on the boundary would print as "-0": report +0.
            sd: if least == 0.0 { 0.0 } else { -least },
            z_star: a * least,
            active: ActiveSet::Facet(deepest),
            inside: true,
        };
    }

    let mut best = (f64::INFINITY, Vector2::zeros(), ActiveSet::Facet(deepest));
    for (k, facet) in facets.iter().enumerate() {
        if facet.b >= 0.0 {
            continue;
        }
        let k1 = if k + 1 == n { 0 } else { k + 1 };
        let start = co.vertex_point(k).coords;
        let end = co.vertex_point(k1).coords;
        let d = end - start;
        let t = -start.dot(&d) / d.norm_squared();
        let (z, active) = if t <= 0.0 {
            (
                start,
                ActiveSet::Vertex(if k == 0 { n - 1 } else { k - 1 }, k),
            )
        } else if t >= 1.0 {
            (end, ActiveSet::Vertex(k, k1))
        } else {
            // On the facet's line: exact from its plane rather than from the vertices.
            (facet.a * facet.b, ActiveSet::Facet(k))
        };
        let dist = z.norm();
        if dist < best.0 {
            best = (dist, z, active);
        }
    }
    Critical {
        sd: best.0,
        z_star: best.1,
        active: best.2,
        inside: false,
    }
}
