//! Static boxes in compressed rows: the broad phase that hands a robot only the
//! obstacles within its reach ([`crate::cbf::obstacle_reach`]), so that its cost grows
//! with its neighbours, not with the map.

use nalgebra::Vector2;

use super::lattice::{Lattice, MAX_CELLS};
use crate::polygon::ConvexPolygon;

/// An axis-aligned box `[min, max]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: Vector2<f64>,
    /// Upper corner.
    pub max: Vector2<f64>,
}

impl Aabb {
    /// The box of `polygon`'s vertices.
    pub fn of(polygon: &ConvexPolygon) -> Self {
        let mut b = Aabb {
            min: Vector2::repeat(f64::INFINITY),
            max: Vector2::repeat(f64::NEG_INFINITY),
        };
        for v in polygon.vertices() {
            b.min = b.min.inf(&v.coords);
            b.max = b.max.sup(&v.coords);
        }
        b
    }

    /// The distance from `p` to the box (0 inside).
    pub fn distance(&self, p: &Vector2<f64>) -> f64 {
        let below = self.min - p;
        let above = p - self.max;
        below.sup(&above).sup(&Vector2::zeros()).norm()
    }
}

/// Boxes binned by the cells they overlap, in compressed rows.
#[derive(Debug, Clone)]
pub struct BoxGrid {
    boxes: Vec<Aabb>,
    /// Cells from the boxes' lower corner; points beyond the boxes fall in the border
    /// cells.
    lattice: Lattice,
    dims: (usize, usize),
    /// `items[starts[c]..starts[c + 1]]` are the boxes overlapping cell `c`.
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl BoxGrid {
    /// A grid over `boxes` with cells of about `cell` metres (grown to keep the grid
    /// within [`MAX_CELLS`]). Indices are positions in `boxes`.
    pub fn new(boxes: Vec<Aabb>, cell: f64) -> Self {
        let mut lo = Vector2::repeat(f64::INFINITY);
        let mut hi = Vector2::repeat(f64::NEG_INFINITY);
        for b in &boxes {
            lo = lo.inf(&b.min);
            hi = hi.sup(&b.max);
        }
        if boxes.is_empty() {
            lo = Vector2::zeros();
            hi = Vector2::zeros();
        }
        let span = hi - lo;
        let mut cell = cell.max(1e-3);
        let count = |cell: f64| {
            let n = |s: f64| (s / cell).floor() as usize + 1;
            (n(span.x), n(span.y))
        };
        while count(cell).0.saturating_mul(count(cell).1) > MAX_CELLS {
            cell *= 2.0;
        }
        let dims = count(cell);
        let mut grid = BoxGrid {
            boxes,
            lattice: Lattice::new(lo, cell),
            dims,
            starts: Vec::new(),
            items: Vec::new(),
        };
        let mut per_cell = vec![Vec::new(); dims.0 * dims.1];
        for (k, b) in grid.boxes.iter().enumerate() {
            let (x0, y0) = grid.cell_of(&b.min);
            let (x1, y1) = grid.cell_of(&b.max);
            for cy in y0..=y1 {
                for cx in x0..=x1 {
                    per_cell[cy * dims.0 + cx].push(k as u32);
                }
            }
        }
        grid.starts.push(0);
        for c in per_cell {
            grid.items.extend(c);
            grid.starts.push(grid.items.len() as u32);
        }
        grid
    }

    /// The cell holding `p`, clamped to the grid (a NaN coordinate in column or row 0).
    fn cell_of(&self, p: &Vector2<f64>) -> (usize, usize) {
        let (x, y) = self.lattice.cell_of(p);
        let clamp = |c: i64, n: usize| c.clamp(0, n as i64 - 1) as usize;
        (clamp(x, self.dims.0), clamp(y, self.dims.1))
    }

    /// How many boxes the grid holds.
    pub fn len(&self) -> usize {
        self.boxes.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.boxes.is_empty()
    }

    /// Writes into `out`, in ascending order, every box within `radius` of `centre`
    /// (all of them for an infinite or NaN radius).
    pub fn within(&self, centre: &Vector2<f64>, radius: f64, out: &mut Vec<usize>) {
        out.clear();
        if radius.is_nan() || radius == f64::INFINITY || !centre.iter().all(|v| v.is_finite()) {
            out.extend(0..self.boxes.len());
            return;
        }
        let r = Vector2::repeat(radius.max(0.0));
        let (x0, y0) = self.cell_of(&(centre - r));
        let (x1, y1) = self.cell_of(&(centre + r));
        for cy in y0..=y1 {
            for cx in x0..=x1 {
                let c = cy * self.dims.0 + cx;
                let cell = &self.items[self.starts[c] as usize..self.starts[c + 1] as usize];
                out.extend(cell.iter().map(|&k| k as usize));
            }
        }
        out.sort_unstable();
        out.dedup();
        out.retain(|&k| self.boxes[k].distance(centre) <= radius);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn square(x: f64, y: f64, s: f64) -> Aabb {
        Aabb {
            min: Vector2::new(x, y),
            max: Vector2::new(x + s, y + s),
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 500, ..ProptestConfig::default() })]

        /// The grid finds exactly the boxes a scan of all of them finds.
        #[test]
        fn the_grid_finds_what_a_scan_finds(
            boxes in prop::collection::vec((-50.0..50.0f64, -50.0..50.0f64, 0.01..8.0f64), 0..200),
            cell in 0.1..10.0f64,
            cx in -80.0..80.0f64, cy in -80.0..80.0f64, radius in 0.0..30.0f64,
        ) {
            let boxes: Vec<Aabb> = boxes.into_iter().map(|(x, y, s)| square(x, y, s)).collect();
            let grid = BoxGrid::new(boxes.clone(), cell);
            let centre = Vector2::new(cx, cy);
            let mut got = Vec::new();
            grid.within(&centre, radius, &mut got);
            let want: Vec<usize> = (0..boxes.len()).filter(|&k| boxes[k].distance(&centre) <= radius).collect();
            prop_assert_eq!(got, want);
        }
    }

    #[test]
    fn an_unbounded_query_returns_everything() {
        let grid = BoxGrid::new(vec![square(0.0, 0.0, 1.0), square(1e6, 1e6, 1.0)], 1.0);
        let mut out = Vec::new();
        grid.within(&Vector2::zeros(), f64::INFINITY, &mut out);
        assert_eq!(out, [0, 1]);
        grid.within(&Vector2::new(f64::NAN, 0.0), 1.0, &mut out);
        assert_eq!(out, [0, 1]);
        grid.within(&Vector2::new(0.5, 0.5), 0.0, &mut out);
        assert_eq!(out, [0]);
    }
}
