//! The one chart every plot is drawn on: a captioned plane with labelled axes, series
//! helpers that may carry a legend key, and the legend drawn when the plot is done.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::anyhow;
use plotters::chart::SeriesAnno;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::{Drawable, PointCollection};
use plotters::prelude::*;

/// Size of a run's plots, pixels.
pub(super) const SIZE: (u32, u32) = (900, 720);

/// Pixels the caption, labels and margins take from the width and the height of a chart;
/// what is left is the plotting area that [`Chart::equal_aspect`] fills.
const FRAME: (u32, u32) = (80, 100);

/// Font of text drawn among the series.
const TEXT: (&str, u32) = ("sans-serif", 14);

/// Registers DejaVu Sans, which the `dejavu` crate carries, as the `sans-serif` every
/// chart names: the bitmap backend draws text with it, and the SVG's legend boxes are sized
/// by its glyph widths. No system font is read. Once per process; call before any text.
pub(super) fn register_font() -> anyhow::Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .is_ok()
    });
    ok.then_some(())
        .ok_or_else(|| anyhow!("plotting: the embedded DejaVu Sans did not parse"))
}

/// Every plotting error, with where it came from.
pub(super) fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plotting: {e}")
}

/// An axis range, low to high.
pub(super) type Range = (f64, f64);

/// Bounding box of points, padded by 5 % of the longer side (and at least `min_pad`);
/// non-finite points are skipped, and no finite point gives `[-1, 1]²`.
pub(super) fn bounds(points: impl Iterator<Item = (f64, f64)>, min_pad: f64) -> (Range, Range) {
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

/// Equal axis scales on a chart of `size` pixels: grows the shorter range, about its
/// middle, to the plotting area's aspect ratio.
fn equal_aspect((x0, x1): Range, (y0, y1): Range, size: (u32, u32)) -> (Range, Range) {
    let aspect = f64::from(size.0 - FRAME.0) / f64::from(size.1 - FRAME.1);
    let (w, h) = (x1 - x0, y1 - y0);
    if w / h < aspect {
        let extra = (h * aspect - w) / 2.0;
        ((x0 - extra, x1 + extra), (y0, y1))
    } else {
        let extra = (w / aspect - h) / 2.0;
        ((x0, x1), (y0 - extra, y1 + extra))
    }
}

/// The points of a polygon with the first repeated at the end, to stroke it closed.
fn closed(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut v = points.to_vec();
    if let Some(&first) = points.first() {
        v.push(first);
    }
    v
}

/// What a chart shows: caption, axes, size; [`Chart::render`] draws it into an SVG,
/// [`Chart::draw_on`] onto an area of any backend.
#[derive(Debug, Clone)]
pub(super) struct Chart {
    caption: String,
    size: (u32, u32),
    x: Range,
    y: Range,
    x_desc: String,
    y_desc: String,
    y_label_area: u32,
    equal_aspect: bool,
    grid: bool,
}

impl Chart {
    /// A [`SIZE`] chart with a grid, unit axes and no axis labels.
    pub(super) fn new(caption: impl Into<String>) -> Self {
        Self {
            caption: caption.into(),
            size: SIZE,
            x: (0.0, 1.0),
            y: (0.0, 1.0),
            x_desc: String::new(),
            y_desc: String::new(),
            y_label_area: 50,
            equal_aspect: false,
            grid: true,
        }
    }

    /// The image's size, pixels.
    pub(super) fn size(mut self, size: (u32, u32)) -> Self {
        self.size = size;
        self
    }

    /// The horizontal axis: its range and its label.
    pub(super) fn x(mut self, range: Range, desc: impl Into<String>) -> Self {
        self.x = range;
        self.x_desc = desc.into();
        self
    }

    /// The vertical axis: its range and its label.
    pub(super) fn y(mut self, range: Range, desc: impl Into<String>) -> Self {
        self.y = range;
        self.y_desc = desc.into();
        self
    }

    /// Pixels left of the plot for the vertical axis's numbers and label (default 50).
    pub(super) fn y_label_area(mut self, pixels: u32) -> Self {
        self.y_label_area = pixels;
        self
    }

    /// One metre as long on both axes: the shorter range grows to fit the image.
    pub(super) fn equal_aspect(mut self) -> Self {
        self.equal_aspect = true;
        self
    }

    /// Axes and their numbers, but no grid lines.
    pub(super) fn no_grid(mut self) -> Self {
        self.grid = false;
        self
    }

    /// Draws the chart into an SVG at `path`: background, caption, axes, then what `draw`
    /// adds, then the legend of the keyed series (if any).
    pub(super) fn render(
        self,
        path: &Path,
        draw: impl FnOnce(&mut Plot<'_, SVGBackend<'_>>) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        let root = SVGBackend::new(path, self.size).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        self.draw_on(&root, draw)?;
        root.present().map_err(err)
    }

    /// Draws the chart on `area`, a whole image or one panel of a figure, of any backend;
    /// [`Chart::equal_aspect`] fills the area's size, not the chart's.
    pub(super) fn draw_on<DB: DrawingBackend>(
        self,
        area: &DrawingArea<DB, Shift>,
        draw: impl FnOnce(&mut Plot<'_, DB>) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        register_font()?;
        let size = area.dim_in_pixel();
        let ((x0, x1), (y0, y1)) = if self.equal_aspect {
            equal_aspect(self.x, self.y, size)
        } else {
            (self.x, self.y)
        };
        let mut chart = ChartBuilder::on(area)
            .caption(&self.caption, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(self.y_label_area)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(&self.x_desc).y_desc(&self.y_desc);
        if !self.grid {
            mesh.disable_mesh();
        }
        mesh.draw().map_err(err)?;
        let mut plot = Plot {
            chart,
            keyed: false,
        };
        draw(&mut plot)?;
        if plot.keyed {
            plot.chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(err)?;
        }
        Ok(())
    }
}

/// The glyph beside a series' label in the legend.
#[derive(Debug, Clone, Copy)]
pub(super) enum Key {
    /// A filled rectangle, for areas.
    Swatch(RGBAColor),
    /// A short line, for paths and outlines.
    Line(ShapeStyle),
    /// A small cross, for marked points.
    Cross(ShapeStyle),
}

/// The plane being drawn on, in the axes' units.
pub(super) struct Plot<'a, DB: DrawingBackend + 'a> {
    chart: ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    /// Whether any series has a legend key.
    keyed: bool,
}

/// A series just drawn; [`Series::key`] gives it a line in the legend.
pub(super) struct Series<'p, 'a, DB: DrawingBackend + 'a> {
    anno: &'p mut SeriesAnno<'a, DB>,
    keyed: &'p mut bool,
}

impl<'a, DB: DrawingBackend + 'a> Series<'_, 'a, DB> {
    /// Lists the series in the legend as `label`, beside `key`.
    pub(super) fn key(self, label: impl Into<String>, key: Key) {
        // Each glyph with its left end at `(x, y)`, pixels. (A glyph boxed as one
        // `DynElement` would have to be `'static`, and so would the backend.)
        let anno = self.anno.label(label);
        match key {
            Key::Swatch(color) => anno.legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled())
            }),
            Key::Line(style) => {
                anno.legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], style))
            }
            Key::Cross(style) => anno.legend(move |(x, y)| Cross::new((x + 7, y), 5, style)),
        };
        *self.keyed = true;
    }
}

impl<'a, DB: DrawingBackend + 'a> Plot<'a, DB> {
    /// Draws the elements as one series.
    fn series<S, E>(&mut self, elements: S) -> anyhow::Result<Series<'_, 'a, DB>>
    where
        S: IntoIterator<Item = E>,
        for<'e> &'e E: PointCollection<'e, (f64, f64)>,
        E: Drawable<DB>,
    {
        let anno = self.chart.draw_series(elements).map_err(err)?;
        Ok(Series {
            anno,
            keyed: &mut self.keyed,
        })
    }

    /// A filled polygon.
    pub(super) fn fill(
        &mut self,
        points: &[(f64, f64)],
        style: impl Into<ShapeStyle>,
    ) -> anyhow::Result<Series<'_, 'a, DB>> {
        self.series(std::iter::once(Polygon::new(points.to_vec(), style)))
    }

    /// A polygon's outline, stroked closed.
    pub(super) fn outline(
        &mut self,
        points: &[(f64, f64)],
        style: impl Into<ShapeStyle>,
    ) -> anyhow::Result<Series<'_, 'a, DB>> {
        self.series(std::iter::once(PathElement::new(closed(points), style)))
    }

    /// A polyline through the points, in order.
    pub(super) fn line(
        &mut self,
        points: impl IntoIterator<Item = (f64, f64)>,
        style: impl Into<ShapeStyle>,
    ) -> anyhow::Result<Series<'_, 'a, DB>> {
        let points: Vec<_> = points.into_iter().collect();
        self.series(std::iter::once(PathElement::new(points, style)))
    }

    /// A dashed polyline through the points: 6 px dashes, 4 px gaps.
    pub(super) fn dashed(
        &mut self,
        points: impl IntoIterator<Item = (f64, f64)>,
        style: impl Into<ShapeStyle>,
    ) -> anyhow::Result<Series<'_, 'a, DB>> {
        let points: Vec<_> = points.into_iter().collect();
        self.series(DashedLineSeries::new(points, 6, 4, style.into()))
    }

    /// A cross marking a point.
    pub(super) fn cross(
        &mut self,
        at: (f64, f64),
        style: impl Into<ShapeStyle>,
    ) -> anyhow::Result<Series<'_, 'a, DB>> {
        self.series(std::iter::once(Cross::new(at, 8, style)))
    }

    /// Text anchored at `at`, in the plot's text font.
    pub(super) fn text(&mut self, text: impl Into<String>, at: (f64, f64)) -> anyhow::Result<()> {
        self.series(std::iter::once(Text::new(text.into(), at, TEXT)))?;
        Ok(())
    }

    /// A legend line that stands for no one series (nothing is drawn on the plane).
    pub(super) fn legend_entry(
        &mut self,
        label: impl Into<String>,
        key: Key,
    ) -> anyhow::Result<()> {
        self.series(std::iter::empty::<PathElement<(f64, f64)>>())?
            .key(label, key);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A few roundings of numbers of order 10.
    const TOL: f64 = 1e-12;

    #[test]
    fn bounds_pad_by_five_percent_of_the_longer_side_and_skip_non_finite_points() {
        let points = [
            (0.0, 0.0),
            (10.0, 2.0),
            (f64::NAN, 50.0),
            (f64::INFINITY, 0.0),
        ];
        let ((x0, x1), (y0, y1)) = bounds(points.into_iter(), 0.1);
        for (got, want) in [(x0, -0.5), (x1, 10.5), (y0, -0.5), (y1, 2.5)] {
            assert!((got - want).abs() < TOL, "{got} != {want}");
        }
        assert_eq!(bounds(std::iter::empty(), 0.1), ((-1.0, 1.0), (-1.0, 1.0)));
    }

    #[test]
    fn equal_aspect_grows_the_shorter_range_about_its_middle() {
        let aspect = f64::from(SIZE.0 - FRAME.0) / f64::from(SIZE.1 - FRAME.1);
        for (x, y) in [((0.0, 1.0), (0.0, 10.0)), ((-5.0, 5.0), (2.0, 3.0))] {
            let ((x0, x1), (y0, y1)) = equal_aspect(x, y, SIZE);
            assert!(((x1 - x0) / (y1 - y0) - aspect).abs() < TOL);
            assert!(((x0 + x1) - (x.0 + x.1)).abs() < TOL);
            assert!(((y0 + y1) - (y.0 + y.1)).abs() < TOL);
            assert!(x0 <= x.0 && x1 >= x.1 && y0 <= y.0 && y1 >= y.1);
        }
    }
}
