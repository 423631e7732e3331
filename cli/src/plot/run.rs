//! The plots of one simulation run: the workspace, M_D-space, `h(t)` and `u(t)`.

use std::path::{Path, PathBuf};

use plotters::prelude::*;
use polycbf_core::sim::{SimConfig, SimResult};
use polycbf_core::{ConfigurationObstacle, PlacedRobot};

use super::chart::{bounds, Chart, Key};
use super::scene::{obstacle_name, world_polygon};

/// Rows of the trace at which to draw snapshots: about `count`, first and last included.
fn snapshot_rows(result: &SimResult, count: usize) -> Vec<usize> {
    let n = result.trace.len();
    if n == 0 {
        return Vec::new();
    }
    let every = (n / count.max(1)).max(1);
    let mut rows: Vec<usize> = (0..n).step_by(every).collect();
    if rows.last() != Some(&(n - 1)) {
        rows.push(n - 1);
    }
    rows
}

/// Writes `workspace.svg`, `md_space.svg`, `barriers.svg`, `inputs.svg` and the run in the
/// paper's arrangement, `paper.svg` and `paper.png`, into `dir`; returns their paths.
pub fn plot_run(
    config: &SimConfig,
    names: &[String],
    title: &str,
    result: &SimResult,
    dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let files = [
        dir.join("workspace.svg"),
        dir.join("md_space.svg"),
        dir.join("barriers.svg"),
        dir.join("inputs.svg"),
    ];
    workspace(config, names, title, result, &files[0])?;
    md_space(config, title, result, &files[1])?;
    barriers(config, names, title, result, &files[2])?;
    inputs(config, title, result, &files[3])?;
    let mut files = files.to_vec();
    files.extend(super::paper::write(config, names, title, result, dir)?);
    Ok(files)
}

/// The obstacles, robot snapshots, trajectory and goal in the plane.
fn workspace(
    config: &SimConfig,
    names: &[String],
    title: &str,
    result: &SimResult,
    path: &Path,
) -> anyhow::Result<()> {
    let mut pts: Vec<(f64, f64)> = config
        .obstacles
        .iter()
        .flat_map(|o| o.vertices().iter().map(|v| (v.x, v.y)))
        .collect();
    pts.extend(result.trace.iter().map(|r| (r.x[0], r.x[1])));
    pts.push((config.goal[0], config.goal[1]));
    let r = config.robot.iter().map(|p| p.radius()).fold(0.0, f64::max);
    let (x, y) = bounds(pts.into_iter(), r);
    Chart::new(format!("{title}: workspace"))
        .x(x, "x [m]")
        .y(y, "y [m]")
        .equal_aspect()
        .render(path, |plot| {
            let obstacle = RED.mix(0.35);
            for (k, o) in config.obstacles.iter().enumerate() {
                let v: Vec<(f64, f64)> = o.vertices().iter().map(|v| (v.x, v.y)).collect();
                let fill = plot.fill(&v, obstacle)?;
                if k == 0 {
                    fill.key("obstacles", Key::Swatch(obstacle));
                }
                plot.outline(&v, RED)?;
                let c = o.centroid();
                plot.text(obstacle_name(names, k), (c.x, c.y))?;
            }
            for (j, row) in snapshot_rows(result, 10).into_iter().enumerate() {
                for part in &config.robot {
                    let v = world_polygon(part, &result.trace[row].x, config);
                    let outline = plot.outline(&v, BLUE.mix(0.8))?;
                    if j == 0 {
                        outline.key("robot snapshots", Key::Line(BLUE.into()));
                    }
                }
            }
            let trajectory = GREEN.stroke_width(2);
            plot.line(result.trace.iter().map(|r| (r.x[0], r.x[1])), trajectory)?
                .key("trajectory", Key::Line(trajectory));
            plot.cross((config.goal[0], config.goal[1]), BLACK.stroke_width(2))?
                .key("goal", Key::Cross(BLACK.into()));
            Ok(())
        })
}

/// The configuration obstacles at snapshots of the run, around the origin (the robot).
fn md_space(
    config: &SimConfig,
    title: &str,
    result: &SimResult,
    path: &Path,
) -> anyhow::Result<()> {
    let rows = snapshot_rows(result, 8);
    let mut polys: Vec<(usize, Vec<(f64, f64)>)> = Vec::new();
    for (j, &row) in rows.iter().enumerate() {
        let x = &result.trace[row].x;
        for part in &config.robot {
            let placed = PlacedRobot::new(part, config.model.pose(x));
            for o in &config.obstacles {
                let co = ConfigurationObstacle::new(&placed, o);
                polys.push((
                    j,
                    co.vertices()
                        .iter()
                        .map(|v| (v.point.x, v.point.y))
                        .collect(),
                ));
            }
        }
    }
    let pts = polys
        .iter()
        .flat_map(|(_, p)| p.iter().copied())
        .chain(std::iter::once((0.0, 0.0)));
    let (x, y) = bounds(pts, 0.5);
    Chart::new(format!("{title}: configuration obstacles in M_D-space"))
        .x(x, "z_x [m]")
        .y(y, "z_y [m]")
        .equal_aspect()
        .render(path, |plot| {
            let last = rows.len().saturating_sub(1).max(1);
            for (j, poly) in &polys {
                // Light green early, dark green late.
                let shade = 0.15 + 0.85 * (*j as f64 / last as f64);
                let color = RGBColor(0, (200.0 - 120.0 * shade) as u8, 0);
                plot.outline(poly, color.stroke_width(2))?;
            }
            for (j, &row) in rows.iter().enumerate() {
                if j == 0 || j == rows.len() - 1 {
                    if let Some((_, p)) = polys.iter().find(|(k, _)| *k == j) {
                        let (cx, cy) = p.iter().fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
                        let n = p.len() as f64;
                        let label = format!("t = {:.2} s", result.trace[row].t);
                        plot.text(label, (cx / n, cy / n))?;
                    }
                }
            }
            plot.cross((0.0, 0.0), BLACK.stroke_width(2))?
                .key("origin 0_c (the robot)", Key::Cross(BLACK.into()));
            plot.legend_entry(
                "CO = O ⊕ (−R(q)) over time (light → dark)",
                Key::Line(RGBColor(0, 80, 0).stroke_width(2)),
            )
        })
}

fn time_range(result: &SimResult) -> (f64, f64) {
    let t1 = result.trace.last().map_or(1.0, |r| r.t).max(1e-3);
    (0.0, t1)
}

/// Each obstacle's signed distance over time, against `d_safe`.
fn barriers(
    config: &SimConfig,
    names: &[String],
    title: &str,
    result: &SimResult,
    path: &Path,
) -> anyhow::Result<()> {
    let d = config.cbf.d_safe;
    let values = result
        .trace
        .iter()
        .flat_map(|r| r.h.iter().map(move |h| (r.t, h + d)));
    let (_, (mut y0, mut y1)) = bounds(values.chain(std::iter::once((0.0, d))), 0.1);
    // Keep the interesting band near contact readable when obstacles are far apart.
    y1 = y1.min(y0.max(0.0) + 6.0).max(d + 0.5);
    y0 = y0.min(-0.1 * (y1 - d).abs().min(1.0));
    let (t0, t1) = time_range(result);
    Chart::new(format!("{title}: signed distance per obstacle"))
        .x((t0, t1), "t [s]")
        .y((y0, y1), "sd_i(t) = h_i(t) + d_safe [m]")
        .y_label_area(60)
        .render(path, |plot| {
            for k in 0..config.obstacles.len() {
                let style = Palette99::pick(k).to_rgba().stroke_width(2);
                let sd = result.trace.iter().map(|r| (r.t, r.h[k] + d));
                plot.line(sd, style)?.key(
                    format!("sd to {}", obstacle_name(names, k)),
                    Key::Line(style),
                );
            }
            let style = BLACK.stroke_width(1);
            plot.dashed([(t0, d), (t1, d)], style)?
                .key(format!("d_safe = {d}"), Key::Line(style));
            Ok(())
        })
}

/// Each input over time, between its bounds.
fn inputs(config: &SimConfig, title: &str, result: &SimResult, path: &Path) -> anyhow::Result<()> {
    let (u_min, u_max) = config.cbf.bounds(config.model);
    let lo = u_min.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = u_max.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let pad = 0.08 * (hi - lo).max(1e-3);
    let (t0, t1) = time_range(result);
    let labels = match config.model {
        polycbf_core::model::Model::SingleIntegrator => ["u1 = vx [m/s]", "u2 = vy [m/s]"],
        polycbf_core::model::Model::Unicycle => ["u1 = ω [rad/s]", "u2 = a [m/s²]"],
        polycbf_core::model::Model::KinematicUnicycle => ["u1 = v [m/s]", "u2 = ω [rad/s]"],
    };
    Chart::new(format!("{title}: inputs"))
        .x((t0, t1), "t [s]")
        .y((lo - pad, hi + pad), "u")
        .render(path, |plot| {
            for k in 0..config.model.input_dim() {
                let color = Palette99::pick(k).to_rgba();
                let style = color.stroke_width(2);
                plot.line(result.trace.iter().map(|r| (r.t, r.u[k])), style)?
                    .key(labels[k], Key::Line(style));
                for bound in [u_min[k], u_max[k]] {
                    plot.dashed([(t0, bound), (t1, bound)], color.stroke_width(1))?;
                }
            }
            Ok(())
        })
}
