//! The subcommands of the `polycbf` binary.

pub mod demo;
pub mod loadgen;
mod progress;
pub mod router;
pub mod sdf;
pub mod sim;
pub mod status;
