//! A run in space, in one image: (a) the scene seen obliquely from above, (b) from above
//! (x–y), (c) from the side (x–z) and (d) from the front (y–z), each with the obstacles,
//! every robot's path and its body at a few instants; (e) each robot's least `h(t)`
//! against `h = 0`. Written as SVG and, drawn again on a bitmap, as PNG.

use std::path::{Path, PathBuf};

use anyhow::Context;
use plotters::coord::Shift;
use plotters::prelude::*;
use polycbf_core::space::{ConvexPolyhedron, Pose};

use super::chart::{bounds, err, register_font, Chart, Key};
use super::paper::write_png;

/// Size of the whole figure, pixels: four views above (e).
const SIZE: (u32, u32) = (1500, 1500);

/// Share of the height the four views take; (e) has the rest.
const TOP: f64 = 0.72;

/// Bodies drawn along each path, the first and the last instant included.
const INSTANTS: usize = 5;

/// Azimuth and elevation of the oblique view, radians.
const VIEW: (f64, f64) = (-0.6, 0.45);

/// One robot's run as the figure draws it.
#[derive(Debug, Clone)]
pub struct SpaceTrack<'a> {
    /// Its name in the legend.
    pub name: String,
    /// Its shape, body frame.
    pub shape: &'a ConvexPolyhedron,
    /// Its pose at each tick, with the time.
    pub poses: Vec<(f64, Pose)>,
    /// Its least `h` at each tick, with the time.
    pub least_h: Vec<(f64, f64)>,
    /// Where it was going.
    pub goal: [f64; 3],
}

/// A run in space: the obstacles (world frame) and the robots' tracks.
#[derive(Debug, Clone)]
pub struct SpaceFigure<'a> {
    /// The figure's title.
    pub title: String,
    /// The obstacles.
    pub obstacles: &'a [ConvexPolyhedron],
    /// The robots.
    pub tracks: Vec<SpaceTrack<'a>>,
}

/// A map from world points to a view's plane.
type Projection = fn(&[f64; 3]) -> (f64, f64);

fn oblique(p: &[f64; 3]) -> (f64, f64) {
    let (az, el) = VIEW;
    let (s, c) = az.sin_cos();
    let x1 = p[0] * c + p[1] * s;
    let y1 = -p[0] * s + p[1] * c;
    (x1, p[2] * el.cos() + y1 * el.sin())
}

fn top(p: &[f64; 3]) -> (f64, f64) {
    (p[0], p[1])
}

fn side(p: &[f64; 3]) -> (f64, f64) {
    (p[0], p[2])
}

fn front(p: &[f64; 3]) -> (f64, f64) {
    (p[1], p[2])
}

/// The colour of robot `k` of `n`: hues from violet to green, away from the obstacles' red.
fn colour(k: usize, n: usize) -> RGBAColor {
    let hue = 0.78 - 0.45 * k as f64 / n.saturating_sub(1).max(1) as f64;
    HSLColor(hue, 0.8, 0.4).to_rgba()
}

/// The faces of a polyhedron placed at `pose` (or in the world, `None`), as point lists.
fn faces(shape: &ConvexPolyhedron, pose: Option<&Pose>) -> Vec<Vec<[f64; 3]>> {
    let world = pose.map(|p| shape.transformed(p));
    let body = world.as_ref().unwrap_or(shape);
    body.faces()
        .iter()
        .map(|f| {
            f.corners
                .iter()
                .map(|&c| {
                    let v = body.vertices()[c];
                    [v.x, v.y, v.z]
                })
                .collect()
        })
        .collect()
}

impl SpaceFigure<'_> {
    /// The ticks at which bodies are drawn, per track.
    fn instants(track: &SpaceTrack<'_>) -> Vec<usize> {
        let n = track.poses.len();
        if n == 0 {
            return Vec::new();
        }
        let mut rows: Vec<usize> = (0..INSTANTS)
            .map(|k| k * (n - 1) / (INSTANTS - 1))
            .collect();
        rows.dedup();
        rows
    }

    /// One view of the scene, through `project`.
    fn view<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        caption: &str,
        axes: (&str, &str),
        project: Projection,
    ) -> anyhow::Result<()> {
        let mut points: Vec<(f64, f64)> = Vec::new();
        for o in self.obstacles {
            points.extend(o.vertices().iter().map(|v| project(&[v.x, v.y, v.z])));
        }
        let mut radius: f64 = 0.0;
        for t in &self.tracks {
            points.extend(t.poses.iter().map(|(_, p)| project(&p.position.into())));
            points.push(project(&t.goal));
            radius = radius.max(t.shape.radius());
        }
        let (x, y) = bounds(points.into_iter(), radius);
        let n = self.tracks.len();
        Chart::new(caption)
            .x(x, axes.0)
            .y(y, axes.1)
            .equal_aspect()
            .draw_on(area, |plot| {
                let fill = RED.mix(0.12);
                for (k, o) in self.obstacles.iter().enumerate() {
                    for face in faces(o, None) {
                        let v: Vec<(f64, f64)> = face.iter().map(project).collect();
                        let series = plot.fill(&v, fill)?;
                        if k == 0 {
                            series.key("obstacles", Key::Swatch(RED.mix(0.35)));
                        }
                        plot.outline(&v, RED.mix(0.5))?;
                    }
                }
                for (k, t) in self.tracks.iter().enumerate() {
                    let c = colour(k, n);
                    for row in Self::instants(t) {
                        for face in faces(t.shape, Some(&t.poses[row].1)) {
                            let v: Vec<(f64, f64)> = face.iter().map(project).collect();
                            plot.outline(&v, c.mix(0.6))?;
                        }
                    }
                    let path = plot.line(
                        t.poses.iter().map(|(_, p)| project(&p.position.into())),
                        c.stroke_width(2),
                    )?;
                    if n <= 8 {
                        path.key(t.name.clone(), Key::Line(c.stroke_width(2)));
                    }
                    plot.cross(project(&t.goal), BLACK.stroke_width(2))?;
                }
                Ok(())
            })
    }

    /// (e): each robot's least h against time.
    fn barriers<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> anyhow::Result<()> {
        let all = self.tracks.iter().flat_map(|t| t.least_h.iter().copied());
        let ((t0, t1), (h0, h1)) = bounds(all.chain([(0.0, 0.0)]), 0.05);
        let n = self.tracks.len();
        Chart::new("(e) least h(t) of each robot")
            .x((t0.max(0.0), t1), "t [s]")
            .y((h0, h1), "h [m]")
            .draw_on(area, |plot| {
                for (k, t) in self.tracks.iter().enumerate() {
                    let c = colour(k, n);
                    plot.line(t.least_h.iter().copied(), c.stroke_width(2))?;
                }
                plot.dashed([(t0.max(0.0), 0.0), (t1, 0.0)], BLACK)?
                    .key("h = 0 (sd = d_safe)", Key::Line(BLACK.into()));
                Ok(())
            })
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()> {
        register_font()?;
        root.fill(&WHITE).map_err(err)?;
        let body = root.titled(&self.title, ("sans-serif", 26)).map_err(err)?;
        let (w, h) = body.dim_in_pixel();
        let (views, bottom) = body.split_vertically((f64::from(h) * TOP) as u32);
        let (upper, lower) = views.split_vertically((f64::from(h) * TOP / 2.0) as u32);
        let (a, b) = upper.split_horizontally(w / 2);
        let (c, d) = lower.split_horizontally(w / 2);
        self.view(&a, "(a) oblique view", ("", ""), oblique)?;
        self.view(&b, "(b) from above", ("x [m]", "y [m]"), top)?;
        self.view(&c, "(c) from the side", ("x [m]", "z [m]"), side)?;
        self.view(&d, "(d) from the front", ("y [m]", "z [m]"), front)?;
        self.barriers(&bottom)
    }

    /// Writes `space.svg` and `space.png` into `dir`; returns their paths.
    pub fn write(&self, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
        let svg = dir.join("space.svg");
        {
            let root = SVGBackend::new(&svg, SIZE).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(err)?;
        }
        let mut rgb = vec![0u8; 3 * SIZE.0 as usize * SIZE.1 as usize];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(err)?;
        }
        let png = dir.join("space.png");
        write_png(&png, SIZE, &rgb).with_context(|| format!("writing {}", png.display()))?;
        Ok(vec![svg, png])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_in_space_is_drawn_as_svg_and_png() {
        let wall = ConvexPolyhedron::cuboid(0.1, 2.0, 1.0).unwrap();
        let drone = ConvexPolyhedron::cuboid(0.3, 0.3, 0.05).unwrap();
        let poses: Vec<(f64, Pose)> = (0..50)
            .map(|k| {
                let t = k as f64 * 0.1;
                (t, Pose::from_yaw([-2.0 + 0.05 * t, 0.1 * t, 0.5], 0.2 * t))
            })
            .collect();
        let least_h = poses.iter().map(|(t, _)| (*t, 1.5 - 0.2 * t)).collect();
        let obstacles = [wall];
        let figure = SpaceFigure {
            title: "a drone before a wall".into(),
            obstacles: &obstacles,
            tracks: vec![SpaceTrack {
                name: "drone".into(),
                shape: &drone,
                poses,
                least_h,
                goal: [2.0, 0.0, 0.5],
            }],
        };
        let dir = std::env::temp_dir().join(format!("polycbf-space-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let files = figure.write(&dir).unwrap();
        let svg = std::fs::read_to_string(&files[0]).unwrap();
        assert!(svg.contains("(d) from the front") && svg.contains("<polygon"));
        let png = std::fs::read(&files[1]).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
