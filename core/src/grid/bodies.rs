//! Bodies `0..n` at their latest poses, each filed by its position and moved between
//! cells in place: a pose update is O(1) plus its cell's length, so a loop that moves
//! one body at a time and one that moves them all share the grid. A bounding-volume tree
//! would have to be refitted or rebuilt for every move and gains nothing over a grid for
//! bodies of about one size.

use nalgebra::Vector2;

use super::lattice::{Cell, Lattice, Search};
use super::sparse::SparseGrid;
use crate::pose::Pose;

/// A pose that a [`BodyGrid`] files by its position.
pub trait Placed: Copy {
    /// The world position it is filed by.
    fn position(&self) -> Vector2<f64>;
}

impl Placed for Pose {
    fn position(&self) -> Vector2<f64> {
        Pose::position(self)
    }
}

/// A pose `[x, y, θ]`, world frame.
impl Placed for [f64; 3] {
    fn position(&self) -> Vector2<f64> {
        Vector2::new(self[0], self[1])
    }
}

/// Bodies' latest poses `P` in the cells of a [`Lattice`].
#[derive(Debug, Clone)]
pub struct BodyGrid<P> {
    cells: SparseGrid<u32>,
    /// Each body's cell, `None` before it is placed.
    home: Vec<Option<Cell>>,
    poses: Vec<P>,
}

impl<P: Placed> BodyGrid<P> {
    /// A grid of `bodies` bodies, none placed yet (each at pose `unplaced` until it is),
    /// in cells `cell` metres wide from `origin`.
    pub fn new(origin: impl Into<Vector2<f64>>, cell: f64, bodies: usize, unplaced: P) -> Self {
        Self {
            cells: SparseGrid::new(Lattice::new(origin.into(), cell)),
            home: vec![None; bodies],
            poses: vec![unplaced; bodies],
        }
    }

    /// The cell width, m.
    pub fn cell(&self) -> f64 {
        self.cells.lattice().cell()
    }

    /// Puts body `k` at `pose`.
    pub fn place(&mut self, k: usize, pose: P) {
        let p = pose.position();
        let to = self.cells.lattice().cell_of(&p);
        if self.home[k] != Some(to) {
            if let Some(from) = self.home[k] {
                self.cells.remove(from, |&b| b as usize == k);
            }
            self.cells.insert(&p, k as u32);
            self.home[k] = Some(to);
        }
        self.poses[k] = pose;
    }

    /// Body `k`'s latest pose (`unplaced` before it is placed).
    pub fn pose(&self, k: usize) -> P {
        self.poses[k]
    }

    /// Calls `f(body, pose)` for every placed body whose position may be within `range`
    /// of `p`: every body within it, and some beyond.
    pub fn near(&self, p: impl Into<Vector2<f64>>, range: f64, mut f: impl FnMut(usize, P)) {
        match self.cells.lattice().search(&p.into(), range) {
            Search::Cells(cells) => self
                .cells
                .visit(&cells, |&b| f(b as usize, self.poses[b as usize])),
            Search::Everything => (0..self.poses.len())
                .filter(|&k| self.home[k].is_some())
                .for_each(|k| f(k, self.poses[k])),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against every pair: `near` never misses a body within range, wherever the bodies
    /// are and however often they have moved.
    #[test]
    fn near_finds_every_body_within_range() {
        // A fixed-seed xorshift: core takes no random-number crate for one test.
        let mut seed = 0x9E37_79B9_7F4A_7C15_u64;
        let mut uniform = |lo: f64, hi: f64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            lo + (hi - lo) * (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut grid = BodyGrid::new([0.0, 0.0], 1.2, 200, [f64::NAN; 3]);
        let mut poses = vec![[0.0; 3]; 200];
        for round in 0..5 {
            for (k, pose) in poses.iter_mut().enumerate() {
                *pose = [uniform(-2.0, 12.0), uniform(-2.0, 8.0), 0.0];
                grid.place(k, *pose);
            }
            for (k, p) in poses.iter().enumerate() {
                for range in [0.5, 1.2, 2.0, 1e9] {
                    let mut found = vec![false; poses.len()];
                    grid.near([p[0], p[1]], range, |b, at| {
                        assert_eq!(at, poses[b]);
                        found[b] = true;
                    });
                    for (j, q) in poses.iter().enumerate() {
                        let d = (p[0] - q[0]).hypot(p[1] - q[1]);
                        assert!(
                            found[j] || d > range,
                            "round {round}: {k} misses {j} at {d}"
                        );
                    }
                }
            }
        }
    }

    /// A body is in one cell at a time, and bodies not placed are never found.
    #[test]
    fn a_body_moves_between_cells_once() {
        let mut grid = BodyGrid::new([0.0, 0.0], 1.0, 3, [f64::NAN; 3]);
        grid.place(0, [0.5, 0.5, 0.0]);
        grid.place(0, [3.5, 3.5, 0.0]);
        grid.place(1, [0.5, 0.5, 0.0]);
        let mut seen = Vec::new();
        grid.near([3.5, 3.5], 1.0, |b, _| seen.push(b));
        assert_eq!(seen, vec![0]);
        assert_eq!(grid.cells.occupied(), 2);
        seen.clear();
        grid.near([f64::NAN, 0.0], 1.0, |b, _| seen.push(b));
        assert_eq!(seen, vec![0, 1], "a NaN point searches every placed body");
        assert!(grid.pose(2)[0].is_nan());
    }
}
