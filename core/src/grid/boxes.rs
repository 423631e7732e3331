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

/// The most cell entries a [`BoxGrid`] lists: on average 16 boxes in each of its
/// [`MAX_CELLS`] cells (4 MiB of indices).
pub const MAX_LISTED: usize = 16 * MAX_CELLS;

/// Boxes binned by the cells they overlap, in compressed rows, and the boxes too large to
/// list cell by cell in one list that every query checks.
///
/// A box covering many cells would be listed in each of them: 4,096 boxes over a whole
/// grid of [`MAX_CELLS`] cells are 268 million entries, a gigabyte and seconds to build.
/// Boxes are listed smallest first (by cells covered) while the entries stay within
/// [`MAX_LISTED`]; the rest, the largest, go into the list every query checks. So the
/// memory and the build time are bounded for any boxes (`O(n log n +` [`MAX_LISTED`] `+`
/// [`MAX_CELLS`]`)`), and a query's answer is what it would be if every box were listed:
/// each candidate is kept by its distance alone.
#[derive(Debug, Clone)]
pub struct BoxGrid {
    boxes: Vec<Aabb>,
    /// Cells from the boxes' lower corner; points beyond the boxes fall in the border
    /// cells.
    lattice: Lattice,
    dims: (usize, usize),
    /// `items[starts[c]..starts[c + 1]]` are the listed boxes overlapping cell `c`,
    /// ascending.
    starts: Vec<u32>,
    items: Vec<u32>,
    /// The boxes listed in no cell, ascending: every query checks them.
    everywhere: Vec<u32>,
}

impl BoxGrid {
    /// A grid over `boxes` with cells of about `cell` metres (grown to keep the grid
    /// within [`MAX_CELLS`]). Indices are positions in `boxes`.
    pub fn new(boxes: Vec<Aabb>, cell: f64) -> Self {
        Self::listing(boxes, cell, MAX_LISTED)
    }

    /// [`BoxGrid::new`] with at most `budget` cell entries.
    fn listing(boxes: Vec<Aabb>, cell: f64, budget: usize) -> Self {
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
            everywhere: Vec::new(),
        };
        // Each box's cells, and which boxes fit the budget: the smallest first.
        let spans: Vec<((usize, usize), (usize, usize))> = grid
            .boxes
            .iter()
            .map(|b| (grid.cell_of(&b.min), grid.cell_of(&b.max)))
            .collect();
        let covered = |k: usize| {
            let ((x0, y0), (x1, y1)) = spans[k];
            (x1 - x0 + 1) * (y1 - y0 + 1)
        };
        let mut by_size: Vec<usize> = (0..spans.len()).collect();
        by_size.sort_by_key(|&k| covered(k));
        let mut listed = vec![false; spans.len()];
        let mut entries = 0;
        for &k in &by_size {
            if entries + covered(k) > budget {
                break;
            }
            entries += covered(k);
            listed[k] = true;
        }
        // Compressed rows by counting: each listed box once to count its cells, once to
        // file it, in index order so that each cell's list ascends.
        let mut starts = vec![0u32; dims.0 * dims.1 + 1];
        let each_cell = |k: usize, f: &mut dyn FnMut(usize)| {
            let ((x0, y0), (x1, y1)) = spans[k];
            for cy in y0..=y1 {
                for cx in x0..=x1 {
                    f(cy * dims.0 + cx);
                }
            }
        };
        for k in (0..spans.len()).filter(|&k| listed[k]) {
            each_cell(k, &mut |c| starts[c + 1] += 1);
        }
        for c in 1..starts.len() {
            starts[c] += starts[c - 1];
        }
        let mut next = starts.clone();
        let mut items = vec![0u32; entries];
        for k in 0..spans.len() {
            if listed[k] {
                each_cell(k, &mut |c| {
                    items[next[c] as usize] = k as u32;
                    next[c] += 1;
                });
            } else {
                grid.everywhere.push(k as u32);
            }
        }
        grid.starts = starts;
        grid.items = items;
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
        out.extend(self.everywhere.iter().map(|&k| k as usize));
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

    /// What `grid` finds within `radius` of `(cx, cy)`, and what a scan of `boxes` finds.
    fn found_and_scanned(
        grid: &BoxGrid,
        boxes: &[Aabb],
        (cx, cy, radius): (f64, f64, f64),
    ) -> (Vec<usize>, Vec<usize>) {
        let centre = Vector2::new(cx, cy);
        let mut got = Vec::new();
        grid.within(&centre, radius, &mut got);
        let want = (0..boxes.len())
            .filter(|&k| boxes[k].distance(&centre) <= radius)
            .collect();
        (got, want)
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
            let (got, want) = found_and_scanned(&grid, &boxes, (cx, cy, radius));
            prop_assert_eq!(got, want);
        }

        /// With boxes of every size, some huge, and a budget that lists only some: the
        /// grid still finds exactly what a scan finds, and lists within its budget.
        #[test]
        fn the_boxes_left_unlisted_are_still_found(
            boxes in prop::collection::vec(
                (-50.0..50.0f64, -50.0..50.0f64, prop_oneof![3 => 0.01..8.0f64, 1 => 8.0..1e9f64]),
                0..120,
            ),
            cell in 0.1..10.0f64,
            budget in 0..3000usize,
            cx in -80.0..80.0f64, cy in -80.0..80.0f64, radius in 0.0..30.0f64,
        ) {
            let boxes: Vec<Aabb> = boxes.into_iter().map(|(x, y, s)| square(x, y, s)).collect();
            let grid = BoxGrid::listing(boxes.clone(), cell, budget);
            prop_assert!(grid.items.len() <= budget);
            prop_assert_eq!(grid.starts.len(), grid.dims.0 * grid.dims.1 + 1);
            let (got, want) = found_and_scanned(&grid, &boxes, (cx, cy, radius));
            prop_assert_eq!(got, want);
        }
    }

    /// The hostile map: 4,096 copies of a ±1e9 square, each over the whole grid, listed
    /// cell by cell until the budget and checked by every query after it. It was 268
    /// million entries (1.75 GB, 9.7 s to build in the map store).
    #[test]
    fn boxes_over_the_whole_grid_stay_within_the_budget() {
        let mut boxes = vec![square(-1e9, -1e9, 2e9); 4096];
        boxes.push(square(0.0, 0.0, 1.0));
        let grid = BoxGrid::new(boxes, 2.0);
        let cells = grid.dims.0 * grid.dims.1;
        assert!(cells <= MAX_CELLS && cells > MAX_CELLS / 2, "{cells}");
        assert!(grid.items.len() <= MAX_LISTED, "{}", grid.items.len());
        // The small square, then as many whole-grid squares as fit.
        assert_eq!(grid.everywhere.len(), 4096 - (MAX_LISTED - 1) / cells);
        let mut out = Vec::new();
        grid.within(&Vector2::new(0.5, 0.5), 0.1, &mut out);
        assert_eq!(out, (0..4097).collect::<Vec<_>>());
        grid.within(&Vector2::new(5e8, 5e8), 0.1, &mut out);
        assert_eq!(out, (0..4096).collect::<Vec<_>>());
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
