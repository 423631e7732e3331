//! The `polycbf` command line and, over Zenoh, the client of the polycbf safety service.
#![warn(missing_docs)]

pub mod cli;
pub mod plot;
pub mod scenario;
