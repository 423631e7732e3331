//! The subcommands of the `polycbf` binary.

pub mod loadgen;
pub mod sdf;
pub mod sim;
