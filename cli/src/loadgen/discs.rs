//! The disc-cut copy of a map that a circles run (`geometry: circles`) drives on.
//!
//! On circles the service bounds every obstacle part by one disc, and a 24 × 0.3 m wall's
//! disc is 12 m wide: every robot would start inside it. Users of disc CBFs cover a long
//! obstacle with a chain of discs instead, so the load generator stores the map again as
//! `{map}-discs` ([`disc_map_name`]), each convex part cut across its long axis into
//! pieces no longer than the part is wide ([`cut_for_discs`]), and sends the circles
//! run's robots there. The pieces keep their part's id (the protocol's parts of one
//! obstacle), the map its defaults, shapes and limits; the load generator's own contact
//! check stays on the original polygons.

use anyhow::Context;
use nalgebra::Vector2;
use polycbf_client::Client;
use polycbf_proto::{MapState, MapUpdate, ObstacleSpec};

/// What [`disc_map_name`] appends to a map's name.
pub const DISC_MAP_SUFFIX: &str = "-discs";

/// A slab count `length / width` within this relative amount of an integer is that
/// integer: the extents come out of coordinate differences, a few ulps off.
const COUNT_TOLERANCE: f64 = 1e-9;

/// The name the disc-cut copy of `map` is stored under: `{map}-discs`.
pub fn disc_map_name(map: &str) -> String {
    format!("{map}{DISC_MAP_SUFFIX}")
}

/// The convex `part` (world frame, either winding) cut into `ceil(length / width)` slabs
/// of equal length by lines across its long axis, each in the part's winding: every
/// slab is at most as long as the part is wide, so its bounding circle is about as tight
/// as the part allows.
///
/// The long axis is the longer side of the part's minimum-area bounding rectangle (one of
/// whose sides lies along an edge of the part), not of its axis-aligned box: a shelf at
/// 30° is cut across its own length. A part no longer than it is wide, or one too
/// degenerate to measure, comes back whole.
pub fn cut_for_discs(part: &[[f64; 2]]) -> Vec<Vec<[f64; 2]>> {
    let Some(LongAxis {
        axis,
        lo,
        hi,
        width,
    }) = long_axis(part)
    else {
        return vec![part.to_vec()];
    };
    let length = hi - lo;
    let slabs = ((length / width) * (1.0 - COUNT_TOLERANCE)).ceil().max(1.0) as usize;
    if slabs == 1 {
        return vec![part.to_vec()];
    }
    let step = length / slabs as f64;
    let along = |v: &[f64; 2]| axis.dot(&Vector2::new(v[0], v[1]));
    (0..slabs)
        .map(|k| {
            let mut piece = part.to_vec();
            if k > 0 {
                let cut = lo + k as f64 * step;
                piece = clip(&piece, |v| cut - along(v));
            }
            if k + 1 < slabs {
                let cut = lo + (k + 1) as f64 * step;
                piece = clip(&piece, |v| along(v) - cut);
            }
            piece
        })
        .collect()
}

/// A part's minimum-area bounding rectangle, seen along its longer side.
#[derive(Debug, Clone, Copy)]
struct LongAxis {
    /// The direction of the longer side, a unit vector.
    axis: Vector2<f64>,
    /// The least and the greatest `axis · v` over the part's vertices `v`, m.
    lo: f64,
    hi: f64,
    /// The shorter side, m.
    width: f64,
}

/// `part`'s [`LongAxis`] (one of the rectangle's sides lies along an edge of the part:
/// each edge is tried); `None` for fewer than three vertices or no width.
fn long_axis(part: &[[f64; 2]]) -> Option<LongAxis> {
    if part.len() < 3 {
        return None;
    }
    let points: Vec<Vector2<f64>> = part.iter().map(|v| Vector2::new(v[0], v[1])).collect();
    let extent = |d: &Vector2<f64>| {
        points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                let s = d.dot(p);
                (lo.min(s), hi.max(s))
            })
    };
    let mut best: Option<(f64, LongAxis)> = None;
    for (k, p) in points.iter().enumerate() {
        let edge = points[(k + 1) % points.len()] - p;
        let Some(d) = edge.try_normalize(0.0) else {
            continue;
        };
        let across = Vector2::new(-d.y, d.x);
        let (a, b) = (extent(&d), extent(&across));
        let (la, lb) = (a.1 - a.0, b.1 - b.0);
        let area = la * lb;
        if best.is_none_or(|(least, _)| area < least) {
            let ((axis, (lo, hi)), width) = if la >= lb {
                ((d, a), lb)
            } else {
                ((across, b), la)
            };
            let long = LongAxis {
                axis,
                lo,
                hi,
                width,
            };
            best = Some((area, long));
        }
    }
    let (_, long) = best?;
    (long.width > 0.0 && long.width.is_finite()).then_some(long)
}

/// The part of the convex polygon `vertices` where `f <= 0` (`f` affine), in the same
/// winding; vertices on the line are kept once.
fn clip(vertices: &[[f64; 2]], f: impl Fn(&[f64; 2]) -> f64) -> Vec<[f64; 2]> {
    let mut out: Vec<[f64; 2]> = Vec::with_capacity(vertices.len() + 2);
    for (k, a) in vertices.iter().enumerate() {
        let b = &vertices[(k + 1) % vertices.len()];
        let (fa, fb) = (f(a), f(b));
        if fa <= 0.0 {
            out.push(*a);
        }
        if (fa < 0.0 && fb > 0.0) || (fa > 0.0 && fb < 0.0) {
            let t = fa / (fa - fb);
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }
    out
}

/// `state` with every obstacle part cut by [`cut_for_discs`] (each piece keeping its
/// part's id), and its defaults, shapes and limits: the replace-all update of its
/// disc-cut copy. A polyhedron (a 3D map's part) is kept whole: the cut is the plane's.
pub fn disc_map(state: MapState) -> MapUpdate {
    let obstacles: Vec<ObstacleSpec> = (state.obstacles.iter())
        .flat_map(|o| match o.vertices.plane() {
            Some(plane) => (cut_for_discs(plane).into_iter())
                .map(|vertices| ObstacleSpec {
                    id: o.id.clone(),
                    vertices: vertices.into(),
                })
                .collect(),
            None => vec![o.clone()],
        })
        .collect();
    MapUpdate {
        obstacles: Some(obstacles),
        ..MapUpdate::from(state)
    }
}

/// Stores the disc-cut copy of `map` as [`disc_map_name`]`(map)` on the server `client`
/// talks to (a write on `admin/maps/{name}`, as `--tiles` does); its name. A server that
/// refuses the write fails the circles run here rather than leaving it on the uncut map.
pub async fn store_disc_map(client: &Client, map: &str) -> anyhow::Result<String> {
    let name = disc_map_name(map);
    polycbf_proto::check_name("map", &name)
        .with_context(|| format!("naming the disc-cut copy of map {map:?}"))?;
    let state = client
        .get_map(map)
        .await
        .with_context(|| format!("reading map {map:?} to cut it for the circles run"))?;
    client
        .put_map(&name, &disc_map(state))
        .await
        .with_context(|| {
            format!(
                "storing the disc-cut map {name:?} the circles run drives on (the circles run \
             needs to write maps on this server)"
            )
        })?;
    Ok(name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use polycbf_core::ConvexPolygon;

    /// The signed area (shoelace), positive counter-clockwise.
    fn area(v: &[[f64; 2]]) -> f64 {
        (0..v.len())
            .map(|k| {
                let (a, b) = (v[k], v[(k + 1) % v.len()]);
                a[0] * b[1] - a[1] * b[0]
            })
            .sum::<f64>()
            / 2.0
    }

    fn rectangle(w: f64, h: f64, turn: f64, at: [f64; 2]) -> Vec<[f64; 2]> {
        let (s, c) = turn.sin_cos();
        [[-w, -h], [w, -h], [w, h], [-w, h]]
            .iter()
            .map(|[x, y]| {
                [
                    c * x / 2.0 - s * y / 2.0 + at[0],
                    s * x / 2.0 + c * y / 2.0 + at[1],
                ]
            })
            .collect()
    }

    /// Every piece is a valid convex polygon for the core, of the part's winding, and the
    /// pieces tile the part: their areas sum to its area (to 1e-9 relative: the cuts'
    /// intersection points are a few ulps off the true lines).
    fn assert_tiles(part: &[[f64; 2]], pieces: &[Vec<[f64; 2]>]) {
        let whole = area(part);
        let mut sum = 0.0;
        for (k, piece) in pieces.iter().enumerate() {
            let polygon = ConvexPolygon::new(piece)
                .unwrap_or_else(|e| panic!("piece {k} of {part:?}: {e}: {piece:?}"));
            let a = area(piece);
            assert!(a * whole > 0.0, "piece {k} turned over: {piece:?}");
            assert!(((polygon.area() - a.abs()) / a).abs() < 1e-9, "piece {k}");
            sum += a;
        }
        assert!(((sum - whole) / whole).abs() < 1e-9, "{sum} vs {whole}");
    }

    #[test]
    fn a_square_is_one_piece() {
        let square = rectangle(1.0, 1.0, 0.0, [2.0, 3.0]);
        assert_eq!(cut_for_discs(&square), vec![square.clone()]);
        // Turned, and wound the other way: still no longer than wide.
        let mut turned = rectangle(1.0, 1.0, 0.4, [0.0, 0.0]);
        turned.reverse();
        assert_eq!(cut_for_discs(&turned).len(), 1);
    }

    /// The warehouse's 24 × 0.3 m wall: 80 squares of 0.3 m, each bounded by a circle of
    /// √(0.15² + 0.15²) m instead of 12 m (to 1e-9 m: coordinates of order 10 m).
    #[test]
    fn a_long_wall_becomes_a_chain_of_squares() {
        let wall = vec![[-12.0, -8.15], [12.0, -8.15], [12.0, -7.85], [-12.0, -7.85]];
        let pieces = cut_for_discs(&wall);
        assert_eq!(pieces.len(), 80);
        assert_tiles(&wall, &pieces);
        let r = (0.15f64 * 0.15 + 0.15 * 0.15).sqrt();
        for piece in &pieces {
            let (_, radius) = ConvexPolygon::new(piece).unwrap().bounding_circle();
            assert!((radius - r).abs() < 1e-9, "radius {radius} of {piece:?}");
        }
        // Upright, the same.
        let upright: Vec<[f64; 2]> = wall.iter().map(|&[x, y]| [y, x]).collect();
        assert_eq!(cut_for_discs(&upright).len(), 80);
    }

    /// A 4 × 0.5 m shelf at 30° is cut across its own length into 8 squares, where its
    /// axis-aligned box (about 3.7 × 2.4 m) would have cut it into 2 long diagonal pieces.
    #[test]
    fn a_turned_rectangle_is_cut_along_its_own_axis() {
        let shelf = rectangle(4.0, 0.5, std::f64::consts::FRAC_PI_6, [1.0, -2.0]);
        let pieces = cut_for_discs(&shelf);
        assert_eq!(pieces.len(), 8);
        assert_tiles(&shelf, &pieces);
        let r = (0.25f64 * 0.25 + 0.25 * 0.25).sqrt();
        for piece in &pieces {
            let (_, radius) = ConvexPolygon::new(piece).unwrap().bounding_circle();
            assert!((radius - r).abs() < 1e-9, "radius {radius} of {piece:?}");
        }
    }

    /// A length that is not a whole number of widths (3.1 × 1 m: 4 slabs of 0.775 m), and
    /// parts that are not rectangles (a triangle, a flat hexagon): convex pieces that tile
    /// the part.
    #[test]
    fn other_convex_parts_are_cut_into_convex_pieces() {
        let shelf = rectangle(3.1, 1.0, 0.0, [0.0, 0.0]);
        let pieces = cut_for_discs(&shelf);
        assert_eq!(pieces.len(), 4);
        assert_tiles(&shelf, &pieces);
        let triangle = vec![[0.0, 0.0], [5.0, 0.0], [0.0, 1.0]];
        let pieces = cut_for_discs(&triangle);
        assert!(pieces.len() > 1);
        assert_tiles(&triangle, &pieces);
        let hexagon: Vec<[f64; 2]> = (0..6)
            .map(|k| {
                let a = k as f64 * std::f64::consts::FRAC_PI_3 + 0.2;
                [6.0 * a.cos(), 0.5 * a.sin()]
            })
            .collect();
        let pieces = cut_for_discs(&hexagon);
        assert!(pieces.len() > 5, "{}", pieces.len());
        assert_tiles(&hexagon, &pieces);
    }

    /// Fewer than three vertices or no width: nothing to measure, the part comes back.
    #[test]
    fn a_degenerate_part_comes_back_whole() {
        let segment = vec![[0.0, 0.0], [5.0, 0.0], [2.0, 0.0]];
        assert_eq!(cut_for_discs(&segment), vec![segment.clone()]);
        let two = vec![[0.0, 0.0], [5.0, 0.0]];
        assert_eq!(cut_for_discs(&two), vec![two.clone()]);
    }

    /// The disc map of the warehouse keeps its defaults, shapes and limits and the ids of
    /// its parts, and holds the same area in more parts; its name is a valid map name.
    #[test]
    fn the_disc_map_keeps_everything_but_the_cut() {
        let update: MapUpdate =
            serde_json::from_str(include_str!("../../../scenarios/maps/warehouse.json")).unwrap();
        let state = MapState {
            map: "warehouse".into(),
            version: 3,
            obstacles: update.obstacles.unwrap(),
            defaults: update.defaults.unwrap_or_default(),
            shapes: update.shapes.unwrap_or_default(),
            limits: update.limits.unwrap_or_default(),
            dimension: 2,
        };
        let cut = disc_map(state.clone());
        assert_eq!(cut.defaults.as_ref(), Some(&state.defaults));
        assert_eq!(cut.shapes.as_ref(), Some(&state.shapes));
        assert_eq!(cut.limits.as_ref(), Some(&state.limits));
        let obstacles = cut.obstacles.unwrap();
        assert!(obstacles.len() > 4 * state.obstacles.len());
        for o in &state.obstacles {
            let parts: Vec<_> = obstacles.iter().filter(|p| p.id == o.id).collect();
            assert!(!parts.is_empty(), "{}", o.id);
            let area = |v: &polycbf_proto::Vertices| area(v.plane().unwrap());
            let sum: f64 = parts.iter().map(|p| area(&p.vertices)).sum();
            assert!(((sum - area(&o.vertices)) / sum).abs() < 1e-9, "{}", o.id);
        }
        assert_eq!(disc_map_name("warehouse-2x2"), "warehouse-2x2-discs");
        polycbf_proto::check_name("map", &disc_map_name("warehouse-2x2")).unwrap();
    }
}
