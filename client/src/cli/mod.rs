//! The subcommands of the `polycbf` binary.

pub mod sdf;
pub mod sim;
