//! The typed async client of the polycbf safety service, over Zenoh.
#![warn(missing_docs)]

pub mod client;

pub use client::{Client, ClientError};
