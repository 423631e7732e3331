//! SVG plots (plotters): a simulation run's four, its figure in the paper's arrangement,
//! a run in space, and the load generator's fleet, all drawn with one chart builder (`chart.rs`).

mod chart;
mod fleet;
mod paper;
mod run;
mod scene;
mod space;

pub use fleet::{fleet, Track};
pub use run::plot_run;
pub use space::{SpaceFigure, SpaceTrack};
