//! The load generator's plot: every robot's trajectory over the map.

use std::path::Path;

use anyhow::anyhow;
use plotters::prelude::*;
use polycbf_core::{ConvexPolygon, PlacedRobot};

use super::chart::{bounds, Chart};

/// One robot's path for [`fleet`]: `[t, x, y, theta]` samples.
#[derive(Debug, Clone, Copy)]
pub struct Track<'a> {
    /// The samples.
    pub samples: &'a [[f64; 4]],
    /// Whether the robot ever collided (drawn in red).
    pub collided: bool,
    /// Whether the robot was held at the end (its outline drawn in black).
    pub blocked: bool,
}

/// Writes an SVG of every robot's trajectory over the map's obstacles, with the robots'
/// outlines at the end (edged in black where the robot is held).
pub fn fleet(
    path: &Path,
    title: &str,
    obstacles: &[(String, Vec<[f64; 2]>)],
    shape: &ConvexPolygon,
    tracks: &[Track<'_>],
) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| anyhow!("creating {}: {e}", dir.display()))?;
    }
    let pts = obstacles
        .iter()
        .flat_map(|(_, v)| v.iter().map(|p| (p[0], p[1])))
        .chain(
            tracks
                .iter()
                .flat_map(|t| t.samples.iter().map(|s| (s[1], s[2]))),
        );
    let (x, y) = bounds(pts, 0.5);
    Chart::new(title)
        .size((1200, 860))
        .x(x, "x [m]")
        .y(y, "y [m]")
        .no_grid()
        .render(path, |plot| {
            for (_, v) in obstacles {
                let v: Vec<(f64, f64)> = v.iter().map(|p| (p[0], p[1])).collect();
                plot.fill(&v, BLACK.mix(0.25))?;
                plot.outline(&v, BLACK.mix(0.6))?;
            }
            let n = tracks.len().max(1);
            for (k, track) in tracks.iter().enumerate() {
                let color = if track.collided {
                    RED.to_rgba()
                } else {
                    HSLColor(k as f64 / n as f64 * 0.8, 0.7, 0.45).to_rgba()
                };
                let path = track.samples.iter().map(|s| (s[1], s[2]));
                plot.line(path, color.mix(0.55).stroke_width(1))?;
                if let Some(last) = track.samples.last() {
                    let pose = polycbf_core::Pose::new(last[1], last[2], last[3]);
                    let outline: Vec<(f64, f64)> = PlacedRobot::new(shape, pose)
                        .vertices()
                        .iter()
                        .map(|v| (v.x, v.y))
                        .collect();
                    plot.fill(&outline, color.mix(0.9))?;
                    if track.blocked {
                        plot.outline(&outline, BLACK.stroke_width(2))?;
                    }
                }
            }
            Ok(())
        })
}
