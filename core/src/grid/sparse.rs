//! Items filed by the cell of a point, only occupied cells stored: a grid with no bounds
//! to fix in advance, for bodies that may be anywhere (a batch's robots, the load
//! generator's bodies).

use std::collections::hash_map::RandomState;
use std::collections::HashMap;
use std::hash::BuildHasher;

use nalgebra::Vector2;

use super::lattice::{Cell, CellRange, Lattice};

/// Items in the cells of a [`Lattice`], each cell's in the order they were inserted. `S`
/// hashes the cells (the service uses a faster hasher than std's: cells are its own).
#[derive(Debug, Clone)]
pub struct SparseGrid<T, S = RandomState> {
    lattice: Lattice,
    cells: HashMap<Cell, Vec<T>, S>,
}

impl<T, S: BuildHasher + Default> SparseGrid<T, S> {
    /// An empty grid on `lattice`.
    pub fn new(lattice: Lattice) -> Self {
        Self {
            lattice,
            cells: HashMap::default(),
        }
    }

    /// The lattice it files by.
    pub fn lattice(&self) -> &Lattice {
        &self.lattice
    }

    /// Files `item` in the cell of `p`, after the cell's others; returns the cell.
    pub fn insert(&mut self, p: &Vector2<f64>, item: T) -> Cell {
        let cell = self.lattice.cell_of(p);
        self.cells.entry(cell).or_default().push(item);
        cell
    }

    /// Takes the first item of `cell` that `is` picks out of it (the cell's last item
    /// takes its place), and the cell out of the grid once it is empty.
    pub fn remove(&mut self, cell: Cell, is: impl FnMut(&T) -> bool) -> Option<T> {
        let items = self.cells.get_mut(&cell)?;
        let at = items.iter().position(is)?;
        let item = items.swap_remove(at);
        if items.is_empty() {
            self.cells.remove(&cell);
        }
        Some(item)
    }

    /// How many cells hold an item.
    pub fn occupied(&self) -> usize {
        self.cells.len()
    }

    /// Calls `f` on every item in the cells of `range`, cell by cell in the range's
    /// order.
    #[inline]
    pub fn visit(&self, range: &CellRange, mut f: impl FnMut(&T)) {
        range.for_each(|cell| {
            if let Some(items) = self.cells.get(&cell) {
                items.iter().for_each(&mut f);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Search;

    /// Items go to the cell of their point and come out of it; an emptied cell is
    /// dropped; a visit sees the range's cells in order, each cell's items as inserted.
    #[test]
    fn items_are_filed_visited_and_removed_by_cell() {
        let mut grid: SparseGrid<u32> = SparseGrid::new(Lattice::at_zero(2.0));
        let a = grid.insert(&Vector2::new(0.5, 0.5), 1);
        grid.insert(&Vector2::new(-0.5, 0.5), 2);
        grid.insert(&Vector2::new(1.5, 1.0), 3);
        assert_eq!(a, (0, 0));
        let Search::Cells(range) = grid.lattice().search(&Vector2::zeros(), 1.0) else {
            panic!("a small search is a range");
        };
        let mut seen = Vec::new();
        grid.visit(&range, |&k| seen.push(k));
        assert_eq!(seen, [2, 1, 3]);
        assert_eq!(grid.remove(a, |&k| k == 1), Some(1));
        assert_eq!(grid.remove(a, |&k| k == 1), None);
        assert_eq!(grid.occupied(), 2);
        assert_eq!(grid.remove(a, |&k| k == 3), Some(3));
        assert_eq!(grid.occupied(), 1, "the emptied cell is dropped");
    }
}
