//! SVG plots of a simulation run (plotters): the workspace, M_D-space, `h(t)` and `u(t)`.

use std::path::{Path, PathBuf};

use anyhow::anyhow;
use plotters::prelude::*;
use polycbf_core::sim::{SimConfig, SimResult};
use polycbf_core::{ConfigurationObstacle, ConvexPolygon, PlacedRobot};

const SIZE: (u32, u32) = (900, 720);

type Area<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plotting: {e}")
}

/// Bounding box of points, padded by 5 % (and at least `min_pad`).
fn bounds(points: impl Iterator<Item = (f64, f64)>, min_pad: f64) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in points {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !x0.is_finite() {
        return ((-1.0, 1.0), (-1.0, 1.0));
    }
    let pad = (0.05 * (x1 - x0).max(y1 - y0)).max(min_pad);
    ((x0 - pad, x1 + pad), (y0 - pad, y1 + pad))
}

/// Equal axis scales: grows the shorter range to the plot's aspect ratio.
fn equal_aspect(((x0, x1), (y0, y1)): ((f64, f64), (f64, f64))) -> ((f64, f64), (f64, f64)) {
    let aspect = (SIZE.0 as f64 - 80.0) / (SIZE.1 as f64 - 100.0);
    let (w, h) = (x1 - x0, y1 - y0);
    if w / h < aspect {
        let extra = (h * aspect - w) / 2.0;
        ((x0 - extra, x1 + extra), (y0, y1))
    } else {
        let extra = (w / aspect - h) / 2.0;
        ((x0, x1), (y0 - extra, y1 + extra))
    }
}

type Plan<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// A chart of the plane in metres, `x` and `y` labelled, with or without the grid.
fn plan_chart<'a, 'b>(
    root: &'a Area<'b>,
    caption: &str,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    grid: bool,
) -> anyhow::Result<Plan<'a, 'b>> {
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    let mut mesh = chart.configure_mesh();
    mesh.x_desc("x [m]").y_desc("y [m]");
    if !grid {
        mesh.disable_mesh();
    }
    mesh.draw().map_err(err)?;
    Ok(chart)
}

fn closed(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut v = points.to_vec();
    if let Some(&first) = points.first() {
        v.push(first);
    }
    v
}

fn world_polygon(shape: &ConvexPolygon, x: &[f64], config: &SimConfig) -> Vec<(f64, f64)> {
    let pose = config.model.pose(x);
    PlacedRobot::new(shape, pose)
        .vertices()
        .iter()
        .map(|v| (v.x, v.y))
        .collect()
}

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

/// Writes `workspace.svg`, `md_space.svg`, `barriers.svg` and `inputs.svg` into `dir`;
/// returns their paths.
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
    workspace(
        config,
        names,
        title,
        result,
        &SVGBackend::new(&files[0], SIZE).into_drawing_area(),
    )?;
    md_space(
        config,
        title,
        result,
        &SVGBackend::new(&files[1], SIZE).into_drawing_area(),
    )?;
    barriers(
        config,
        names,
        title,
        result,
        &SVGBackend::new(&files[2], SIZE).into_drawing_area(),
    )?;
    inputs(
        config,
        title,
        result,
        &SVGBackend::new(&files[3], SIZE).into_drawing_area(),
    )?;
    Ok(files.to_vec())
}

fn workspace(
    config: &SimConfig,
    names: &[String],
    title: &str,
    result: &SimResult,
    root: &Area,
) -> anyhow::Result<()> {
    root.fill(&WHITE).map_err(err)?;
    let mut pts: Vec<(f64, f64)> = config
        .obstacles
        .iter()
        .flat_map(|o| o.vertices().iter().map(|v| (v.x, v.y)))
        .collect();
    pts.extend(result.trace.iter().map(|r| (r.x[0], r.x[1])));
    pts.push((config.goal[0], config.goal[1]));
    let r = config.robot.iter().map(|p| p.radius()).fold(0.0, f64::max);
    let ((x0, x1), (y0, y1)) = equal_aspect(bounds(pts.into_iter(), r));
    let mut chart = plan_chart(
        root,
        &format!("{title}: workspace"),
        (x0, x1),
        (y0, y1),
        true,
    )?;
    for (k, o) in config.obstacles.iter().enumerate() {
        let v: Vec<(f64, f64)> = o.vertices().iter().map(|v| (v.x, v.y)).collect();
        let series = chart
            .draw_series(std::iter::once(Polygon::new(v.clone(), RED.mix(0.35))))
            .map_err(err)?;
        if k == 0 {
            series.label("obstacles").legend(|(x, y)| {
                Rectangle::new([(x, y - 5), (x + 14, y + 5)], RED.mix(0.35).filled())
            });
        }
        chart
            .draw_series(std::iter::once(PathElement::new(closed(&v), RED)))
            .map_err(err)?;
        let c = o.centroid();
        let name = names
            .get(k)
            .cloned()
            .unwrap_or_else(|| format!("O{}", k + 1));
        chart
            .draw_series(std::iter::once(Text::new(
                name,
                (c.x, c.y),
                ("sans-serif", 14),
            )))
            .map_err(err)?;
    }
    for (j, row) in snapshot_rows(result, 10).into_iter().enumerate() {
        let x = &result.trace[row].x;
        for part in &config.robot {
            let v = world_polygon(part, x, config);
            let series = chart
                .draw_series(std::iter::once(PathElement::new(closed(&v), BLUE.mix(0.8))))
                .map_err(err)?;
            if j == 0 {
                series
                    .label("robot snapshots")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], BLUE));
            }
        }
    }
    chart
        .draw_series(LineSeries::new(
            result.trace.iter().map(|r| (r.x[0], r.x[1])),
            GREEN.stroke_width(2),
        ))
        .map_err(err)?
        .label("trajectory")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], GREEN.stroke_width(2)));
    chart
        .draw_series(std::iter::once(Cross::new(
            (config.goal[0], config.goal[1]),
            8,
            BLACK.stroke_width(2),
        )))
        .map_err(err)?
        .label("goal")
        .legend(|(x, y)| Cross::new((x + 7, y), 5, BLACK));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

fn md_space(
    config: &SimConfig,
    title: &str,
    result: &SimResult,
    root: &Area,
) -> anyhow::Result<()> {
    root.fill(&WHITE).map_err(err)?;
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
    let ((x0, x1), (y0, y1)) = equal_aspect(bounds(pts, 0.5));
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!("{title}: configuration obstacles in M_D-space"),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("z_x [m]")
        .y_desc("z_y [m]")
        .draw()
        .map_err(err)?;
    let last = rows.len().saturating_sub(1).max(1);
    for (j, poly) in &polys {
        // Light green early, dark green late.
        let shade = 0.15 + 0.85 * (*j as f64 / last as f64);
        let color = RGBColor(0, (200.0 - 120.0 * shade) as u8, 0);
        chart
            .draw_series(std::iter::once(PathElement::new(
                closed(poly),
                color.stroke_width(2),
            )))
            .map_err(err)?;
    }
    for (j, &row) in rows.iter().enumerate() {
        if j == 0 || j == rows.len() - 1 {
            if let Some((_, p)) = polys.iter().find(|(k, _)| *k == j) {
                let (cx, cy) = p.iter().fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
                let n = p.len() as f64;
                let label = format!("t = {:.2} s", result.trace[row].t);
                chart
                    .draw_series(std::iter::once(Text::new(
                        label,
                        (cx / n, cy / n),
                        ("sans-serif", 14),
                    )))
                    .map_err(err)?;
            }
        }
    }
    chart
        .draw_series(std::iter::once(Cross::new(
            (0.0, 0.0),
            8,
            BLACK.stroke_width(2),
        )))
        .map_err(err)?
        .label("origin 0_c (the robot)")
        .legend(|(x, y)| Cross::new((x + 7, y), 5, BLACK));
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(x0, y0), (x0, y0)],
            RGBColor(0, 80, 0),
        )))
        .map_err(err)?
        .label("CO = O ⊕ (−R(q)) over time (light → dark)")
        .legend(|(x, y)| {
            PathElement::new(
                vec![(x, y), (x + 14, y)],
                RGBColor(0, 80, 0).stroke_width(2),
            )
        });
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

fn time_range(result: &SimResult) -> (f64, f64) {
    let t1 = result.trace.last().map_or(1.0, |r| r.t).max(1e-3);
    (0.0, t1)
}

fn barriers(
    config: &SimConfig,
    names: &[String],
    title: &str,
    result: &SimResult,
    root: &Area,
) -> anyhow::Result<()> {
    root.fill(&WHITE).map_err(err)?;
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
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!("{title}: signed distance per obstacle"),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(t0..t1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc("sd_i(t) = h_i(t) + d_safe [m]")
        .draw()
        .map_err(err)?;
    for k in 0..config.obstacles.len() {
        let color = Palette99::pick(k).to_rgba();
        let name = names
            .get(k)
            .cloned()
            .unwrap_or_else(|| format!("O{}", k + 1));
        chart
            .draw_series(LineSeries::new(
                result.trace.iter().map(|r| (r.t, r.h[k] + d)),
                color.stroke_width(2),
            ))
            .map_err(err)?
            .label(format!("sd to {name}"))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 14, y)], color.stroke_width(2))
            });
    }
    chart
        .draw_series(DashedLineSeries::new(
            vec![(t0, d), (t1, d)],
            6,
            4,
            BLACK.stroke_width(1),
        ))
        .map_err(err)?
        .label(format!("d_safe = {d}"))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], BLACK));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

fn inputs(config: &SimConfig, title: &str, result: &SimResult, root: &Area) -> anyhow::Result<()> {
    root.fill(&WHITE).map_err(err)?;
    let (u_min, u_max) = config.cbf.bounds(config.model);
    let lo = u_min.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = u_max.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let pad = 0.08 * (hi - lo).max(1e-3);
    let (t0, t1) = time_range(result);
    let mut chart = ChartBuilder::on(root)
        .caption(format!("{title}: inputs"), ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(t0..t1, (lo - pad)..(hi + pad))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc("u")
        .draw()
        .map_err(err)?;
    let labels = match config.model {
        polycbf_core::model::Model::SingleIntegrator => ["u1 = vx [m/s]", "u2 = vy [m/s]"],
        polycbf_core::model::Model::Unicycle => ["u1 = ω [rad/s]", "u2 = a [m/s²]"],
        polycbf_core::model::Model::KinematicUnicycle => ["u1 = v [m/s]", "u2 = ω [rad/s]"],
    };
    for k in 0..config.model.input_dim() {
        let color = Palette99::pick(k).to_rgba();
        chart
            .draw_series(LineSeries::new(
                result.trace.iter().map(|r| (r.t, r.u[k])),
                color.stroke_width(2),
            ))
            .map_err(err)?
            .label(labels[k])
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 14, y)], color.stroke_width(2))
            });
        for bound in [u_min[k], u_max[k]] {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(t0, bound), (t1, bound)],
                    6,
                    4,
                    color.stroke_width(1),
                ))
                .map_err(err)?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

/// One robot's path for [`fleet`]: `[t, x, y, theta]` samples.
#[derive(Debug, Clone, Copy)]
pub struct Track<'a> {
    /// The samples.
    pub samples: &'a [[f64; 4]],
    /// Whether the robot ever collided (drawn in red).
    pub collided: bool,
}

/// Writes an SVG of every robot's trajectory over the map's obstacles, with the robots'
/// outlines at the end.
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
    let size = (1200, 860);
    let root = SVGBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let pts = obstacles
        .iter()
        .flat_map(|(_, v)| v.iter().map(|p| (p[0], p[1])))
        .chain(
            tracks
                .iter()
                .flat_map(|t| t.samples.iter().map(|s| (s[1], s[2]))),
        );
    let ((x0, x1), (y0, y1)) = bounds(pts, 0.5);
    let mut chart = plan_chart(&root, title, (x0, x1), (y0, y1), false)?;
    for (_, v) in obstacles {
        let v: Vec<(f64, f64)> = v.iter().map(|p| (p[0], p[1])).collect();
        chart
            .draw_series(std::iter::once(Polygon::new(v.clone(), BLACK.mix(0.25))))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                closed(&v),
                BLACK.mix(0.6),
            )))
            .map_err(err)?;
    }
    let n = tracks.len().max(1);
    for (k, track) in tracks.iter().enumerate() {
        let color = if track.collided {
            RED.to_rgba()
        } else {
            HSLColor(k as f64 / n as f64 * 0.8, 0.7, 0.45).to_rgba()
        };
        chart
            .draw_series(std::iter::once(PathElement::new(
                track
                    .samples
                    .iter()
                    .map(|s| (s[1], s[2]))
                    .collect::<Vec<_>>(),
                color.mix(0.55).stroke_width(1),
            )))
            .map_err(err)?;
        if let Some(last) = track.samples.last() {
            let outline: Vec<(f64, f64)> =
                PlacedRobot::new(shape, polycbf_core::Pose::new(last[1], last[2], last[3]))
                    .vertices()
                    .iter()
                    .map(|v| (v.x, v.y))
                    .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(outline, color.mix(0.9))))
                .map_err(err)?;
        }
    }
    root.present().map_err(err)
}
