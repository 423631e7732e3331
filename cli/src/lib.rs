//! The `polycbf` command line: signed distance, scenario runs and their plots, and the
//! load generator that drives a fleet of robots through [`polycbf_client::Client`].
#![warn(missing_docs)]

pub mod cli;
pub mod embedded;
pub mod loadgen;
mod loopback;
pub mod plot;
pub mod scenario;
pub mod space_scenario;
