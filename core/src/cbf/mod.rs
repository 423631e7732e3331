//! Control barrier functions `h_i(x) = sd(R(x), O_i) − d_safe` (paper eq. 14) and their
//! constraints `L_f h + L_g h u + γ h >= ε` (eq. 3, 18), one per (robot part, obstacle
//! part) pair (Remarks 1–2).
//!
//! [`barriers`] and [`barriers_among`] (obstacles and moving bodies) are the front door.
//! They are in `assemble`; behind them: `params` (the settings), `pair` (a pair's signed distance and
//! derivatives), `barrier` (a barrier's constraint rows), `support` (the support barriers
//! at sd's kink), `cull` (which pairs provably cannot constrain) and [`mover`] (barriers
//! against peers and agents, shared or whole).

mod assemble;
mod barrier;
mod cull;
pub mod mover;
mod pair;
mod params;
mod reach;
pub mod share;
mod support;

pub use assemble::{barriers, barriers_among, barriers_at};
pub use barrier::{Against, Barrier, BarrierError};
pub use mover::{Mover, MoverKind, MoverSkip, Scene};
pub use pair::PairSd;
pub use params::{CbfOrder, CbfParams, CheckedParams, Geometry, ParamError};
pub use reach::{obstacle_reach, obstacle_reach_at};
pub use share::{Rank, ShareRule};
