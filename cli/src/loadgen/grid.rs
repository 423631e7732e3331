//! The broad phase of the robot–robot and robot–agent check: a uniform grid over the
//! latest poses of every body (robots first, then agents).
//!
//! Every robot is the same shape and every agent too, so one cell size, the longest
//! centre distance at which two bodies still matter, makes "near" a look at the 3 × 3
//! cells around a body: finding a body's neighbours costs the few bodies there, and a
//! tick O(bodies), not O(bodies²). A body moves between cells in place (a pose update is
//! O(1) plus its cell's length), so the per-robot loop's tasks, which move one at a time,
//! and the batch loop, which moves all, share it. A bounding-volume tree (parry's `Qbvh`)
//! would have to be refitted or rebuilt for every move and gains nothing over a grid for
//! bodies of one size.

/// A cell index for a body not yet placed.
const NOWHERE: u32 = u32::MAX;

/// Bodies' latest poses `[x, y, θ]` (world) in cells of a fixed size.
#[derive(Debug, Clone)]
pub(super) struct Grid {
    lo: [f64; 2],
    cell: f64,
    nx: usize,
    ny: usize,
    cells: Vec<Vec<u32>>,
    home: Vec<u32>,
    poses: Vec<[f64; 3]>,
}

impl Grid {
    /// A grid over the box `lo`..`hi` for `bodies` bodies, cells `cell` wide. Poses
    /// outside the box fall in its border cells, so nothing is ever missed there, only
    /// looked at more often.
    pub(super) fn new(lo: [f64; 2], hi: [f64; 2], cell: f64, bodies: usize) -> Self {
        let count = |k: usize| (((hi[k] - lo[k]) / cell).ceil() as usize).clamp(1, 4096);
        let (nx, ny) = (count(0), count(1));
        Self {
            lo,
            cell,
            nx,
            ny,
            cells: vec![Vec::new(); nx * ny],
            home: vec![NOWHERE; bodies],
            poses: vec![[f64::NAN; 3]; bodies],
        }
    }

    /// The cell width, m.
    pub(super) fn cell(&self) -> f64 {
        self.cell
    }

    fn column(&self, v: f64, k: usize, n: usize) -> usize {
        // Clamping keeps neighbours neighbours: two points less than a cell apart land at
        // most one cell apart. A NaN lands in cell 0.
        ((v - self.lo[k]) / self.cell)
            .floor()
            .clamp(0.0, (n - 1) as f64) as usize
    }

    fn cell_of(&self, p: [f64; 2]) -> (usize, usize) {
        (self.column(p[0], 0, self.nx), self.column(p[1], 1, self.ny))
    }

    /// Puts body `k` at `pose`.
    pub(super) fn place(&mut self, k: usize, pose: [f64; 3]) {
        let (ix, iy) = self.cell_of([pose[0], pose[1]]);
        let to = (iy * self.nx + ix) as u32;
        let from = self.home[k];
        if from != to {
            if from != NOWHERE {
                let cell = &mut self.cells[from as usize];
                let at = cell
                    .iter()
                    .position(|&b| b as usize == k)
                    .expect("body in its cell");
                cell.swap_remove(at);
            }
            self.cells[to as usize].push(k as u32);
            self.home[k] = to;
        }
        self.poses[k] = pose;
    }

    /// Body `k`'s latest pose (NaN before it is placed).
    pub(super) fn pose(&self, k: usize) -> [f64; 3] {
        self.poses[k]
    }

    /// Calls `f(body, pose)` for every placed body whose centre may be within `range` of
    /// `p`: every body within it, and some beyond.
    pub(super) fn near(&self, p: [f64; 2], range: f64, mut f: impl FnMut(usize, [f64; 3])) {
        let rings = (range / self.cell).ceil().max(1.0) as usize;
        let (ix, iy) = self.cell_of(p);
        for y in iy.saturating_sub(rings)..=(iy + rings).min(self.ny - 1) {
            for x in ix.saturating_sub(rings)..=(ix + rings).min(self.nx - 1) {
                for &b in &self.cells[y * self.nx + x] {
                    f(b as usize, self.poses[b as usize]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    /// Against every pair: `near` never misses a body within range, wherever the bodies
    /// are (outside the box too) and however often they have moved.
    #[test]
    fn near_finds_every_body_within_range() {
        let mut rng = StdRng::seed_from_u64(3);
        let mut grid = Grid::new([0.0, 0.0], [10.0, 6.0], 1.2, 200);
        let mut poses = vec![[0.0; 3]; 200];
        for round in 0..5 {
            for (k, pose) in poses.iter_mut().enumerate() {
                *pose = [rng.gen_range(-2.0..12.0), rng.gen_range(-2.0..8.0), 0.0];
                grid.place(k, *pose);
            }
            for (k, p) in poses.iter().enumerate() {
                for range in [0.5, 1.2, 2.0] {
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

    #[test]
    fn a_body_moves_between_cells_once() {
        let mut grid = Grid::new([0.0, 0.0], [4.0, 4.0], 1.0, 2);
        grid.place(0, [0.5, 0.5, 0.0]);
        grid.place(0, [3.5, 3.5, 0.0]);
        grid.place(1, [0.5, 0.5, 0.0]);
        let mut seen = Vec::new();
        grid.near([3.5, 3.5], 1.0, |b, _| seen.push(b));
        assert_eq!(seen, vec![0]);
        assert_eq!(grid.cells.iter().map(Vec::len).sum::<usize>(), 2);
    }
}
