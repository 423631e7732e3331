//! What the run's plots and the paper's figure both draw from a trace: robot parts placed
//! in the world frame, and obstacles by their scenario names.

use polycbf_core::sim::SimConfig;
use polycbf_core::{ConvexPolygon, PlacedRobot};

/// A robot part's vertices in the world frame at state `x`.
pub(super) fn world_polygon(
    shape: &ConvexPolygon,
    x: &[f64],
    config: &SimConfig,
) -> Vec<(f64, f64)> {
    let pose = config.model.pose(x);
    PlacedRobot::new(shape, pose)
        .vertices()
        .iter()
        .map(|v| (v.x, v.y))
        .collect()
}

/// The scenario's name for obstacle `k`, or `O{k+1}` where it has none.
pub(super) fn obstacle_name(names: &[String], k: usize) -> String {
    names
        .get(k)
        .cloned()
        .unwrap_or_else(|| format!("O{}", k + 1))
}
