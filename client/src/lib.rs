//! The `polycbf` command line and, over Zenoh, the client of the polycbf safety service.
#![warn(missing_docs)]

pub mod cli;
pub mod client;
pub mod embedded;
pub mod loadgen;
mod loopback;
pub mod plot;
pub mod scenario;

pub use client::{Client, ClientError};
