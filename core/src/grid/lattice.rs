//! The cells every grid files by: one cell index, the cell sizes and the limits of a
//! search, so that the map's obstacles, the fleet's entries, a batch's robots and the
//! load generator's bodies all land in cells the same way.
//!
//! A point's cell is `floor((p - origin) / cell)` on each axis, cast with Rust's
//! saturating float-to-integer cast: a far-off (but finite) point lands in an edge cell
//! (`i64::MIN` or `i64::MAX`) and a NaN in cell 0, never a panic. A search that would
//! visit more than [`MAX_CELLS_SEARCHED`] cells, or whose centre or reach is not finite,
//! is not a range of cells at all ([`Search::Everything`]): its caller scans what it
//! holds, so no search loops over an unbounded range.

use nalgebra::Vector2;

/// Cells of the map's obstacle grid and of a batch's own robots, metres: about a robot's
/// reach at a metre a second.
pub const CELL: f64 = 2.0;

/// Cells of the fleet's table, metres: an entry is filed by where it was stored, and
/// reaches `speed · ttl` farther than a robot of one request does.
pub const FLEET_CELL: f64 = 4.0;

/// The most cells a dense grid holds; a sparse set of boxes gets larger cells instead.
pub const MAX_CELLS: usize = 1 << 16;

/// Above this many cells a search scans every entry instead.
pub const MAX_CELLS_SEARCHED: u64 = 1024;

/// A cell: its column and row.
pub type Cell = (i64, i64);

/// Square cells of side `cell` metres, cell `(0, 0)` with its lower corner at `origin`
/// (world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lattice {
    origin: Vector2<f64>,
    cell: f64,
}

impl Lattice {
    /// Cells `cell` metres wide from `origin`.
    pub fn new(origin: Vector2<f64>, cell: f64) -> Self {
        Self { origin, cell }
    }

    /// Cells `cell` metres wide from the world origin.
    pub fn at_zero(cell: f64) -> Self {
        Self::new(Vector2::zeros(), cell)
    }

    /// The side of a cell, metres.
    pub fn cell(&self) -> f64 {
        self.cell
    }

    /// The corner of cell `(0, 0)`.
    pub fn origin(&self) -> Vector2<f64> {
        self.origin
    }

    /// The cell holding `p`: saturating at the edges of `i64`, a NaN coordinate in 0.
    #[inline]
    pub fn cell_of(&self, p: &Vector2<f64>) -> Cell {
        let at = |v: f64, o: f64| ((v - o) / self.cell).floor() as i64;
        (at(p.x, self.origin.x), at(p.y, self.origin.y))
    }

    /// The cells of the square of half-side `reach` about `centre`: every point within
    /// `reach` of `centre` lies in one of them.
    #[inline]
    pub fn range(&self, centre: &Vector2<f64>, reach: f64) -> CellRange {
        let r = Vector2::repeat(reach);
        CellRange {
            lo: self.cell_of(&(centre - r)),
            hi: self.cell_of(&(centre + r)),
        }
    }

    /// What a search for everything within `reach` of `centre` visits: the cells of
    /// [`range`](Self::range), or everything when the centre or reach is not finite or
    /// the range spans more than [`MAX_CELLS_SEARCHED`] cells.
    #[inline]
    pub fn search(&self, centre: &Vector2<f64>, reach: f64) -> Search {
        if !reach.is_finite() || !centre.iter().all(|v| v.is_finite()) {
            return Search::Everything;
        }
        let range = self.range(centre, reach);
        if range.len() > MAX_CELLS_SEARCHED {
            Search::Everything
        } else {
            Search::Cells(range)
        }
    }
}

/// What a search visits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Search {
    /// The cells of a range, at most [`MAX_CELLS_SEARCHED`] of them.
    Cells(CellRange),
    /// Everything the grid holds: the search is too wide for its cells.
    Everything,
}

/// The cells from `lo` to `hi`, both included.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CellRange {
    /// The least column and row.
    pub lo: Cell,
    /// The greatest column and row.
    pub hi: Cell,
}

impl CellRange {
    /// How many cells it spans, saturating: a huge but finite reach spans more cells
    /// than a `u64` counts. Zero if `hi` is below `lo` on either axis.
    pub fn len(&self) -> u64 {
        let span = |a: i64, b: i64| {
            let n = i128::from(b) - i128::from(a) + 1;
            u64::try_from(n.max(0)).unwrap_or(u64::MAX)
        };
        span(self.lo.0, self.hi.0).saturating_mul(span(self.lo.1, self.hi.1))
    }

    /// Whether it spans no cell.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether `cell` is one of its cells.
    #[inline]
    pub fn contains(&self, cell: Cell) -> bool {
        (self.lo.0..=self.hi.0).contains(&cell.0) && (self.lo.1..=self.hi.1).contains(&cell.1)
    }

    /// Calls `f` on each of its cells, row by row from the lowest, each row by
    /// ascending column.
    #[inline]
    pub fn for_each(&self, mut f: impl FnMut(Cell)) {
        for y in self.lo.1..=self.hi.1 {
            for x in self.lo.0..=self.hi.0 {
                f((x, y));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A NaN lands in cell 0 and a far-off point in an edge cell; a search about either,
    /// or of an infinite reach, is a scan of everything, never a range to loop over.
    #[test]
    fn nan_and_far_off_points_land_in_defined_cells() {
        let lattice = Lattice::at_zero(FLEET_CELL);
        assert_eq!(lattice.cell_of(&Vector2::new(f64::NAN, -5.0)), (0, -2));
        assert_eq!(
            lattice.cell_of(&Vector2::new(1e300, -1e300)),
            (i64::MAX, i64::MIN)
        );
        let far = Vector2::new(f64::INFINITY, 0.0);
        assert_eq!(lattice.search(&far, 1.0), Search::Everything);
        assert_eq!(
            lattice.search(&Vector2::zeros(), f64::NAN),
            Search::Everything
        );
        assert_eq!(lattice.search(&Vector2::zeros(), 1e300), Search::Everything);
        let huge = lattice.range(&Vector2::zeros(), 1e300);
        assert_eq!(huge.len(), u64::MAX, "saturates");
    }

    /// A range's cells are exactly the cells of the points in its square, visited row by
    /// row; a search is a range up to the limit and everything past it.
    #[test]
    fn a_range_holds_the_cells_of_its_square() {
        let lattice = Lattice::new(Vector2::new(1.0, -1.0), 2.0);
        let range = lattice.range(&Vector2::new(2.0, -0.6), 1.5);
        assert_eq!(
            range,
            CellRange {
                lo: (-1, -1),
                hi: (1, 0)
            }
        );
        let mut seen = Vec::new();
        range.for_each(|c| seen.push(c));
        assert_eq!(seen, [(-1, -1), (0, -1), (1, -1), (-1, 0), (0, 0), (1, 0)]);
        assert_eq!(range.len(), 6);
        assert!(range.contains((1, 0)) && !range.contains((2, 0)));
        // 32 × 32 cells is the most a search visits.
        let side = |cells: f64| (cells * 2.0 - 1.0) / 2.0;
        let at = Vector2::new(1.0, -1.0);
        assert!(matches!(lattice.search(&at, side(32.0)), Search::Cells(r) if r.len() == 1024));
        assert_eq!(lattice.search(&at, side(33.0)), Search::Everything);
    }
}
