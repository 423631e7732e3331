//! The broad phase: uniform grids that hand a query only what lies near it, so that its
//! cost grows with its neighbours, not with the map or the fleet.
//!
//! Every grid files by one [`Lattice`] (one cell index, the cell sizes [`CELL`] and
//! [`FLEET_CELL`], the limits [`MAX_CELLS`] and [`MAX_CELLS_SEARCHED`]); they differ only
//! in how they store what they file: static boxes in compressed rows, at most
//! [`MAX_LISTED`] entries ([`BoxGrid`], the map's obstacles), items in occupied cells only ([`SparseGrid`], a batch's robots) and
//! bodies moved between cells in place ([`BodyGrid`], the load generator's). The service's
//! fleet table files its entries by the same lattice in a concurrent map of its own.

mod bodies;
mod boxes;
mod lattice;
mod sparse;

pub use bodies::{BodyGrid, Placed};
pub use boxes::{Aabb, BoxGrid, MAX_LISTED};
pub use lattice::{
    Cell, CellRange, Lattice, Search, CELL, FLEET_CELL, MAX_CELLS, MAX_CELLS_SEARCHED,
};
pub use sparse::SparseGrid;
