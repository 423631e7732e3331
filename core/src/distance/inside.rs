//! The critical point when the origin is inside the CO, from one pass of the edge merge.
//!
//! Inside, the depth (12) is the least facet offset `min_k b_k`, so every facet is visited
//! but none needs to be kept: the pass holds the least one and where it ends (the start of
//! the facet after it). It visits the same facets, in the same order and with the same
//! planes, as [`ConfigurationObstacle::new`] (both run [`Merge`]), so its answer is the one
//! [`exact::critical_point`] gives on the whole CO. Where the whole CO would merge its
//! first and last facets (see [`wrap_around`]) it leaves the answer to the whole CO.
//!
//! [`ConfigurationObstacle::new`]: crate::configuration_obstacle::ConfigurationObstacle::new
//! [`exact::critical_point`]: super::exact::critical_point

use super::{Active, Critical};
use crate::configuration_obstacle::{wrap_around, Merge, Step};
use crate::polygon::ConvexPolygon;
use crate::pose::PlacedRobot;

/// `z*` of eq. (13) when the origin is inside (or on) the CO; `None` when it is outside,
/// or when the whole CO is needed.
pub(crate) fn critical_point(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
) -> Option<Critical> {
    let mut merge = Merge::new(robot, obstacle);
    // The least offset, ties to the first, as `exact::critical_point` folds them, and
    // where that facet ends (the start of the one after it). Only offsets are found on the
    // way; the facets needed are made from their steps at the end.
    let first = merge.step()?;
    if !holds_origin(&first) {
        return None;
    }
    // The first facet, the start of the second and the last are kept for `wrap_around`.
    let second = merge.start();
    let (mut deepest, mut end, mut last) = (first, second, first);
    while let Some(s) = merge.step() {
        if !holds_origin(&s) {
            return None;
        }
        if s.b < deepest.b {
            (deepest, end) = (s, merge.start());
        }
        last = s;
    }
    if wrap_around(robot, obstacle, &first.facet(), second, &last.facet()).is_some() {
        return None;
    }
    let (facet, least) = (deepest.facet(), deepest.b);
    // -0.0 for an origin on the boundary would print as "-0": report +0.
    let sd = if least == 0.0 { 0.0 } else { -least };
    Some(Critical {
        sd,
        z_star: facet.a * least,
        active: Active::Facet { facet, end },
        inside: true,
    })
}

/// True when the origin is on the inner side of the facet, `b >= 0` (false for a NaN
/// offset). The origin is inside the CO when this holds of every facet.
#[inline(always)]
fn holds_origin(s: &Step) -> bool {
    s.b >= 0.0
}

#[cfg(test)]
mod tests {
    use std::f64::consts::TAU;

    use proptest::prelude::*;

    use super::*;
    use crate::configuration_obstacle::ConfigurationObstacle;
    use crate::distance::exact;
    use crate::pose::Pose;

    fn polygon(n: usize, rx: f64, ry: f64, jitter: &[f64]) -> ConvexPolygon {
        let pts: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let t = TAU * (k as f64 + 0.4 * jitter[k % jitter.len()]) / n as f64;
                [rx * t.cos(), ry * t.sin()]
            })
            .collect();
        ConvexPolygon::new(&pts).unwrap()
    }

    /// Whenever the pass answers, the whole CO gives the same answer bit for bit, and the
    /// pass answers every inside pair whose CO keeps its first and last facets apart.
    fn agrees(robot: &PlacedRobot<'_>, obstacle: &ConvexPolygon) -> Result<(), TestCaseError> {
        let co = ConfigurationObstacle::new(robot, obstacle);
        let whole = exact::critical_point(&co);
        match critical_point(robot, obstacle) {
            Some(got) => {
                prop_assert!(whole.inside);
                prop_assert_eq!(got.sd.to_bits(), whole.sd.to_bits());
                prop_assert_eq!(got.z_star, whole.z_star);
                match (got.active, whole.active) {
                    (Active::Facet { facet, end }, Active::Facet { facet: f, end: e }) => {
                        prop_assert_eq!(facet, f);
                        prop_assert_eq!(end, e);
                    }
                    _ => return Err(TestCaseError::fail("inside answers name one facet")),
                }
            }
            None => {
                let merged = co.len() < merge_len(robot, obstacle);
                prop_assert!(!whole.inside || merged, "an inside pair was left");
            }
        }
        Ok(())
    }

    /// Number of facets of the merge before its first and last are joined.
    fn merge_len(robot: &PlacedRobot<'_>, obstacle: &ConvexPolygon) -> usize {
        crate::configuration_obstacle::Merge::new(robot, obstacle).count()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

        #[test]
        fn pass_agrees_with_the_whole_co(
            n in 3usize..20, m in 3usize..20,
            shape in (0.1..2.0f64, 0.1..2.0f64, prop::collection::vec(0.0..1.0f64, 8)),
            obstacle in (0.1..2.0f64, 0.1..2.0f64, prop::collection::vec(0.0..1.0f64, 8)),
            x in -2.0..2.0f64, y in -2.0..2.0f64, theta in -10.0..10.0f64,
        ) {
            let shape = polygon(m, shape.0, shape.1, &shape.2);
            let obstacle = polygon(n, obstacle.0, obstacle.1, &obstacle.2);
            agrees(&PlacedRobot::new(&shape, Pose::new(x, y, theta)), &obstacle)?;
        }
    }

    /// Squares lined up with each other (every facet a parallel pair, the first and last
    /// facets joined across angle 0 at some headings) and turned a little off it.
    #[test]
    fn pass_agrees_on_parallel_edges() {
        let shape = ConvexPolygon::rectangle(0.8, 0.6).unwrap();
        let obstacle = ConvexPolygon::rectangle(2.0, 1.0).unwrap();
        let (mut joined, mut answered) = (0, 0);
        for k in 0..64 {
            let theta = k as f64 * std::f64::consts::FRAC_PI_4 + [0.0, 1e-13, -1e-13, 1e-3][k % 4];
            let robot = PlacedRobot::new(&shape, Pose::new(0.1 * k as f64 - 3.0, 0.2, theta));
            agrees(&robot, &obstacle).unwrap();
            joined += (ConfigurationObstacle::new(&robot, &obstacle).len()
                < merge_len(&robot, &obstacle)) as usize;
            answered += critical_point(&robot, &obstacle).is_some() as usize;
        }
        assert!(
            joined > 0 && answered > 0,
            "joined {joined}, answered {answered}"
        );
    }
}
