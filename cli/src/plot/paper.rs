//! One run in the arrangement of the paper's Figs. 2 and 3, in one image: (a) the robot in
//! the workspace at a few instants, with the obstacles and the path; (b) the configuration
//! obstacles `CO_i = O_i ⊕ (−R(q))` around the origin of M_D-space at the same instants;
//! (c) `h_i(t)` for every obstacle against `h = 0`, where the signed distance is `d_safe`.
//!
//! One colour per instant across the panels: the robot drawn in (a) at time `t` is, in (b),
//! the origin against the COs of that colour (inside one exactly when the robot overlaps
//! that obstacle, Lemma 1), and, in (c), the dashed line at `t`. Written as SVG and, drawn
//! again on a bitmap, as PNG.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::Context;
use plotters::coord::Shift;
use plotters::prelude::*;
use polycbf_core::sim::{SimConfig, SimResult};
use polycbf_core::{ConfigurationObstacle, PlacedRobot};

use super::chart::{bounds, err, register_font, Chart, Key};
use super::scene::{obstacle_name, world_polygon};

/// Instants the figure shows, the first and the last tick of the run included.
const INSTANTS: usize = 6;

/// Size of the whole figure, pixels: (a) and (b) side by side above (c).
const SIZE: (u32, u32) = (1500, 1150);

/// Share of the height that (a) and (b) take; (c) has the rest.
const TOP: f64 = 0.64;

/// The colours of `h_i` in (c), obstacle by obstacle: dark and warm, apart from the
/// instants' violet to green.
const OBSTACLE_COLOURS: [RGBColor; 6] = [
    RGBColor(214, 39, 40),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(90, 90, 90),
    RGBColor(188, 189, 34),
];

/// A vertex list in the plane, counter-clockwise.
type Outline = Vec<(f64, f64)>;

/// One instant of the run as the figure draws it.
struct Instant {
    /// Time, seconds.
    t: f64,
    /// The robot's parts, world frame.
    robot: Vec<Outline>,
    /// The CO of every (robot part, obstacle) pair, in M_D-space, with the obstacle's index.
    cos: Vec<(usize, Outline)>,
}

/// What the figure shows, taken from a run.
struct Figure<'a> {
    config: &'a SimConfig,
    names: &'a [String],
    result: &'a SimResult,
    instants: Vec<Instant>,
}

/// Trace rows `round(k (n − 1) / (count − 1))`, `k = 0..count`: evenly spaced, the first
/// and the last included, none twice when the run is shorter than `count` ticks.
fn instant_rows(n: usize, count: usize) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    let gaps = count.max(2) - 1;
    let mut rows: Vec<usize> = (0..=gaps)
        .map(|k| (k * (n - 1) + gaps / 2) / gaps)
        .collect();
    rows.dedup();
    rows
}

impl<'a> Figure<'a> {
    fn new(config: &'a SimConfig, names: &'a [String], result: &'a SimResult) -> Self {
        let instants = instant_rows(result.trace.len(), INSTANTS)
            .into_iter()
            .map(|row| {
                let r = &result.trace[row];
                let pose = config.model.pose(&r.x);
                let mut cos = Vec::new();
                for part in &config.robot {
                    let placed = PlacedRobot::new(part, pose);
                    for (k, o) in config.obstacles.iter().enumerate() {
                        let co = ConfigurationObstacle::new(&placed, o);
                        let v = co.vertices();
                        cos.push((k, v.iter().map(|v| (v.point.x, v.point.y)).collect()));
                    }
                }
                Instant {
                    t: r.t,
                    robot: config
                        .robot
                        .iter()
                        .map(|part| world_polygon(part, &r.x, config))
                        .collect(),
                    cos,
                }
            })
            .collect();
        Self {
            config,
            names,
            result,
            instants,
        }
    }

    /// The colour of instant `j`: hue from violet (start) through blue to green (end),
    /// away from the obstacles' red.
    fn colour(&self, j: usize) -> RGBAColor {
        let last = self.instants.len().saturating_sub(1).max(1);
        let hue = 0.78 - 0.45 * j as f64 / last as f64;
        HSLColor(hue, 0.8, 0.4).to_rgba()
    }

    fn label(&self, j: usize) -> String {
        format!("t = {:.2} s", self.instants[j].t)
    }

    /// Everything on `root`: a title, then the three panels.
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        title: &str,
    ) -> anyhow::Result<()> {
        register_font()?;
        root.fill(&WHITE).map_err(err)?;
        let body = root.titled(title, ("sans-serif", 26)).map_err(err)?;
        let (w, h) = body.dim_in_pixel();
        let (top, bottom) = body.split_vertically((f64::from(h) * TOP) as u32);
        let (left, right) = top.split_horizontally(w / 2);
        self.workspace(&left)?;
        self.md_space(&right)?;
        self.barriers(&bottom)
    }

    /// (a): obstacles, path, goal, and the robot at every instant.
    fn workspace<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> anyhow::Result<()> {
        let config = self.config;
        let trace = &self.result.trace;
        let mut pts: Vec<(f64, f64)> = config
            .obstacles
            .iter()
            .flat_map(|o| o.vertices().iter().map(|v| (v.x, v.y)))
            .collect();
        pts.extend(trace.iter().map(|r| (r.x[0], r.x[1])));
        pts.extend(
            self.instants
                .iter()
                .flat_map(|i| i.robot.iter().flatten().copied()),
        );
        pts.push((config.goal[0], config.goal[1]));
        let (x, y) = bounds(pts.into_iter(), 0.3);
        Chart::new("(a) workspace W: the robot at the instants")
            .x(x, "x [m]")
            .y(y, "y [m]")
            .equal_aspect()
            .draw_on(area, |plot| {
                for (k, o) in config.obstacles.iter().enumerate() {
                    let v: Outline = o.vertices().iter().map(|v| (v.x, v.y)).collect();
                    plot.fill(&v, RED.mix(0.3))?;
                    plot.outline(&v, RED)?;
                    let c = o.centroid();
                    plot.text(obstacle_name(self.names, k), (c.x, c.y))?;
                }
                let path = GREEN.mix(0.9).stroke_width(2);
                plot.line(trace.iter().map(|r| (r.x[0], r.x[1])), path)?
                    .key("path", Key::Line(path));
                for (j, instant) in self.instants.iter().enumerate() {
                    let colour = self.colour(j);
                    for (p, part) in instant.robot.iter().enumerate() {
                        plot.fill(part, colour.mix(0.25))?;
                        let outline = plot.outline(part, colour.stroke_width(2))?;
                        if p == 0 {
                            outline.key(self.label(j), Key::Swatch(colour));
                        }
                    }
                }
                plot.cross((config.goal[0], config.goal[1]), BLACK.stroke_width(2))?
                    .key("goal", Key::Cross(BLACK.into()));
                Ok(())
            })
    }

    /// (b): the COs at every instant, and the origin, where the robot is.
    fn md_space<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> anyhow::Result<()> {
        let pts = self
            .instants
            .iter()
            .flat_map(|i| i.cos.iter().flat_map(|(_, v)| v.iter().copied()))
            .chain(std::iter::once((0.0, 0.0)));
        let (x, y) = bounds(pts, 0.3);
        Chart::new("(b) M_D-space: CO_i = O_i ⊕ (−R(q)) at the instants")
            .x(x, "z_x [m]")
            .y(y, "z_y [m]")
            .equal_aspect()
            .draw_on(area, |plot| {
                for (j, instant) in self.instants.iter().enumerate() {
                    let colour = self.colour(j);
                    for (k, co) in &instant.cos {
                        let outline = plot.outline(co, colour.stroke_width(2))?;
                        if *k == 0 {
                            outline.key(self.label(j), Key::Line(colour.stroke_width(2)));
                        }
                    }
                }
                // Each CO named once, at the first instant, at its vertices' mean.
                if let Some(first) = self.instants.first() {
                    for (k, co) in &first.cos {
                        let n = co.len().max(1) as f64;
                        let (sx, sy) = co.iter().fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
                        plot.text(
                            format!("CO_{}", obstacle_name(self.names, *k)),
                            (sx / n, sy / n),
                        )?;
                    }
                }
                plot.cross((0.0, 0.0), BLACK.stroke_width(2))?
                    .key("origin (the robot)", Key::Cross(BLACK.into()));
                Ok(())
            })
    }

    /// (c): `h_i(t)` of every obstacle, the line `h = 0`, and the instants.
    fn barriers<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> anyhow::Result<()> {
        let config = self.config;
        let trace = &self.result.trace;
        let d = config.cbf.d_safe;
        let values = trace
            .iter()
            .flat_map(|r| r.h.iter().map(move |&h| (r.t, h)));
        let (_, (mut y0, mut y1)) = bounds(values.chain(std::iter::once((0.0, 0.0))), 0.1);
        // Far obstacles would flatten the band near h = 0, where the barriers act.
        y1 = y1.min(y0.max(0.0) + 4.0).max(0.5);
        y0 = y0.min(-0.05 * y1);
        let t1 = trace.last().map_or(1.0, |r| r.t).max(1e-3);
        Chart::new("(c) h_i(t) = sd_i(t) − d_safe per obstacle")
            .x((0.0, t1), "t [s]")
            .y((y0, y1), "h_i [m]")
            .draw_on(area, |plot| {
                for (j, instant) in self.instants.iter().enumerate() {
                    plot.dashed(
                        [(instant.t, y0), (instant.t, y1)],
                        self.colour(j).stroke_width(1),
                    )?;
                }
                for k in 0..config.obstacles.len() {
                    let style = OBSTACLE_COLOURS[k % OBSTACLE_COLOURS.len()].stroke_width(2);
                    let points: Vec<(f64, f64)> = trace.iter().map(|r| (r.t, r.h[k])).collect();
                    // Only where h is in range: a line beyond the top would be drawn along it.
                    let mut runs = points.split(|p| p.1 > y1).filter(|run| !run.is_empty());
                    let key = format!("h_{}", obstacle_name(self.names, k));
                    match runs.next() {
                        Some(run) => plot
                            .line(run.iter().copied(), style)?
                            .key(key, Key::Line(style)),
                        None => {
                            plot.legend_entry(format!("{key} (above {y1:.1} m)"), Key::Line(style))?
                        }
                    }
                    for run in runs {
                        plot.line(run.iter().copied(), style)?;
                    }
                }
                let zero = BLACK.stroke_width(2);
                plot.dashed([(0.0, 0.0), (t1, 0.0)], zero)?
                    .key(format!("h = 0 (sd = d_safe = {d} m)"), Key::Line(zero));
                Ok(())
            })
    }
}

/// Writes the figure into `dir` twice, `paper.svg` and `paper.png`; returns their paths.
pub(super) fn write(
    config: &SimConfig,
    names: &[String],
    title: &str,
    result: &SimResult,
    dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let figure = Figure::new(config, names, result);
    let svg = dir.join("paper.svg");
    {
        let root = SVGBackend::new(&svg, SIZE).into_drawing_area();
        figure.draw(&root, title)?;
        root.present().map_err(err)?;
    }
    let mut rgb = vec![0u8; 3 * SIZE.0 as usize * SIZE.1 as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
        figure.draw(&root, title)?;
        root.present().map_err(err)?;
    }
    let png = dir.join("paper.png");
    write_png(&png, SIZE, &rgb).with_context(|| format!("writing {}", png.display()))?;
    Ok(vec![svg, png])
}

/// An 8-bit RGB image, rows top to bottom, as a PNG file.
pub(super) fn write_png(path: &Path, (w, h): (u32, u32), rgb: &[u8]) -> anyhow::Result<()> {
    let file = BufWriter::new(File::create(path)?);
    let mut encoder = png::Encoder::new(file, w, h);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    #[test]
    fn instant_rows_are_evenly_spaced_from_the_first_tick_to_the_last() {
        assert_eq!(instant_rows(0, 6), Vec::<usize>::new());
        assert_eq!(instant_rows(1, 6), vec![0]);
        assert_eq!(instant_rows(3, 6), vec![0, 1, 2]);
        assert_eq!(instant_rows(11, 6), vec![0, 2, 4, 6, 8, 10]);
        assert_eq!(instant_rows(1000, 6), vec![0, 200, 400, 599, 799, 999]);
    }

    /// Whether the origin is inside a counter-clockwise polygon, by the sign of every
    /// edge's cross product with the origin: the vertices the figure draws, tested apart
    /// from the CO's own facets.
    fn contains_origin(v: &[(f64, f64)]) -> bool {
        (0..v.len()).all(|k| {
            let (a, b) = (v[k], v[(k + 1) % v.len()]);
            (b.0 - a.0) * (0.0 - a.1) - (b.1 - a.1) * (0.0 - a.0) > 0.0
        })
    }

    /// Case II.1 starts in collision and leaves it: at every instant (b) holds one CO per
    /// obstacle, and the origin is inside the CO exactly when the trace's
    /// `sd = h + d_safe` is negative (Lemma 1), so (b) and (c) tell the same story.
    #[test]
    fn one_co_per_obstacle_at_every_instant_holding_the_origin_exactly_in_collision() {
        let (config, result) = short_run("case2_1_start_in_collision.json", 3.0);
        let names = Vec::new();
        let figure = Figure::new(&config, &names, &result);
        assert_eq!(figure.instants.len(), INSTANTS);
        let parts = config.robot.len();
        let (mut inside, mut outside) = (0, 0);
        for instant in &figure.instants {
            assert_eq!(instant.cos.len(), parts * config.obstacles.len());
            let row = result.trace.iter().find(|r| r.t == instant.t).unwrap();
            for (k, co) in &instant.cos {
                let sd = row.h[*k] + config.cbf.d_safe;
                // Within 1e-9 m of contact the sign is the solver's rounding, not geometry.
                if sd.abs() > 1e-9 {
                    assert_eq!(
                        contains_origin(co),
                        sd < 0.0,
                        "t = {}, sd = {sd}",
                        instant.t
                    );
                    if sd < 0.0 {
                        inside += 1
                    } else {
                        outside += 1
                    }
                }
            }
        }
        assert!(
            inside > 0 && outside > 0,
            "{inside} inside, {outside} outside"
        );
    }

    /// The SVG holds the three panels, every instant's label twice (the legends of (a)
    /// and (b)), and, in every instant's colour and 2 px wide, the robot's outline in (a),
    /// one closed CO outline per obstacle in (b) and that legend's line.
    #[test]
    fn the_svg_has_three_panels_and_at_every_instant_one_co_outline_per_obstacle() {
        let (config, result) = short_run("case2_2_passage_hocbf.json", 20.0);
        let dir = tempfile::tempdir().unwrap();
        let files = write(&config, &[], "case", &result, dir.path()).unwrap();
        let svg = std::fs::read_to_string(&files[0]).unwrap();
        let lines: Vec<&str> = svg.lines().map(str::trim).collect();
        for panel in ["(a) workspace", "(b) M_D-space", "(c) h_i(t)"] {
            let found = lines.iter().filter(|l| l.starts_with(panel)).count();
            assert_eq!(found, 1, "{panel}");
        }
        let figure = Figure::new(&config, &[], &result);
        let (parts, obstacles) = (config.robot.len(), config.obstacles.len());
        for j in 0..figure.instants.len() {
            let label = figure.label(j);
            assert_eq!(lines.iter().filter(|l| **l == label).count(), 2, "{label}");
            let c = figure.colour(j);
            let stroke = format!(
                "stroke=\"#{:02X}{:02X}{:02X}\" stroke-width=\"2\"",
                c.0, c.1, c.2
            );
            let outlines = svg
                .matches(&format!("<polyline fill=\"none\" opacity=\"1\" {stroke}"))
                .count();
            assert_eq!(outlines, parts + parts * obstacles + 1, "{label}");
        }
        assert!(files[1].ends_with("paper.png") && std::fs::metadata(&files[1]).unwrap().len() > 0);
    }

    /// A paper scenario, cut to `t_max` seconds, and its run.
    fn short_run(file: &str, t_max: f64) -> (SimConfig, SimResult) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../scenarios/paper")
            .join(file);
        let mut config = Scenario::load(&path).unwrap().to_config().unwrap();
        config.t_max = config.t_max.min(t_max);
        let result = polycbf_core::sim::simulate(&config).unwrap();
        (config, result)
    }
}
