//! Figures in the chapter's style, each written as PNG and SVG.
//!
//! Text is drawn with DejaVu Sans shipped in the workspace's `assets/fonts/` (with its
//! licence) and registered once, so figures look the same on every machine
//! and need no system font lookup.

use std::path::Path;
use std::sync::Once;

use anyhow::{Context, Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;

static FONT: &[u8] = include_bytes!("../../../../assets/fonts/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// The font family every figure uses.
const FAMILY: &str = "sans-serif";

fn register_font() {
    REGISTER.call_once(|| {
        // The font is compiled in; failing to parse it is a build defect.
        if plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_err() {
            panic!("the bundled DejaVu Sans font does not parse");
        }
    });
}

/// A figure that can draw itself on any plotters backend.
pub trait Figure {
    /// Draws the figure on `area`.
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()>;
}

/// Draws one figure twice, into `<stem>.png` and `<stem>.svg`, atomically.
pub fn save(stem: &Path, size: (u32, u32), figure: &impl Figure) -> Result<()> {
    register_font();
    let mut pixels = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let area = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        area.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        figure.draw(&area)?;
        area.present().map_err(|e| anyhow!("{e}"))?;
    }
    let image = image::RgbImage::from_raw(size.0, size.1, pixels).expect("buffer matches size");
    write_png(&stem.with_extension("png"), &image)?;
    let mut svg = String::new();
    {
        let area = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        area.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        figure.draw(&area)?;
        area.present().map_err(|e| anyhow!("{e}"))?;
    }
    dataset::write_atomic(&stem.with_extension("svg"), svg.as_bytes())?;
    Ok(())
}

/// Encodes an RGB image as PNG and writes it atomically.
pub fn write_png(path: &Path, image: &image::RgbImage) -> Result<()> {
    let mut png = Vec::new();
    image::DynamicImage::ImageRgb8(image.clone())
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .with_context(|| format!("encoding {}", path.display()))?;
    dataset::write_atomic(path, &png)?;
    Ok(())
}

/// A colour per series, readable on white and in grey print.
pub fn series_colour(index: usize) -> RGBColor {
    // Okabe and Ito's colour-blind-safe colours first (without the yellow,
    // faint on white), then darker ones, so that the eleven measures of the
    // default list and a reference line all differ.
    const PALETTE: [RGBColor; 12] = [
        RGBColor(0, 0, 0),
        RGBColor(213, 94, 0),
        RGBColor(0, 114, 178),
        RGBColor(0, 158, 115),
        RGBColor(204, 121, 167),
        RGBColor(230, 159, 0),
        RGBColor(86, 180, 233),
        RGBColor(120, 120, 120),
        RGBColor(140, 81, 10),
        RGBColor(0, 60, 120),
        RGBColor(120, 120, 0),
        RGBColor(170, 0, 60),
    ];
    PALETTE[index % PALETTE.len()]
}

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing: {e}")
}

/// Draws the legend of a chart's labelled series, in the figures' style.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    position: SeriesLabelPosition,
) -> Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FAMILY, 13))
        .draw()
        .map_err(err)
}

/// A chart over `[0, x_max] × [0, y_max]` with the caption, axis labels
/// and light grid every line figure uses.
fn axes<'a, DB: DrawingBackend + 'a>(
    area: &'a DrawingArea<DB, Shift>,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    x_max: f64,
    y_max: f64,
) -> Result<
    ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FAMILY, 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..x_max, 0.0..y_max)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style((FAMILY, 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    Ok(chart)
}

/// Draws each curve, clipped to `[0, x_max] × [0, y_max]`, in its series
/// colour with a legend entry, and a dot at each point if `markers`.
fn draw_curves<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    curves: &[Curve],
    x_max: f64,
    y_max: f64,
    markers: bool,
) -> Result<()> {
    for curve in curves {
        let colour = series_colour(curve.series);
        let points = clip_polyline(&curve.points, x_max, y_max);
        chart
            .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
            .map_err(err)?
            .label(curve.label.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2)));
        if markers {
            chart
                .draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(err)?;
        }
    }
    Ok(())
}

/// A named curve of (x, y) points.
pub struct Curve {
    /// The legend entry.
    pub label: String,
    /// The points, in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Its colour, as a [`series_colour`] index: a measure's index in the
    /// configuration, so that it has one colour in every figure.
    pub series: usize,
}

/// The colour index of a reference line (the diagonal of a calibrated
/// measure): after every measure of the default list.
pub const REFERENCE_SERIES: usize = 11;

/// ROC curves (Fig. 4.5, 4.6): false-alarm rate on x, recall on y, clipped
/// to `[0, x_max] × [0, y_max]`.
pub struct RocFigure<'a> {
    /// The caption.
    pub title: &'a str,
    /// One curve per measure.
    pub curves: &'a [Curve],
    /// Right end of the false-alarm axis.
    pub x_max: f64,
    /// Top of the recall axis.
    pub y_max: f64,
}

impl Figure for RocFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()> {
        let RocFigure {
            title,
            curves,
            x_max,
            y_max,
        } = *self;
        let mut chart = axes(area, title, "false-alarm rate", "recall", x_max, y_max)?;
        draw_curves(&mut chart, curves, x_max, y_max, false)?;
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        Ok(())
    }
}

/// Curves with markers over `[0, x_max] × [0, y_max]`, with axis labels.
pub struct LineFigure<'a> {
    /// The caption.
    pub title: &'a str,
    /// The x axis' label.
    pub x_desc: &'a str,
    /// The y axis' label.
    pub y_desc: &'a str,
    /// The curves, one colour each.
    pub curves: &'a [Curve],
    /// Right end of the x axis.
    pub x_max: f64,
    /// Top of the y axis.
    pub y_max: f64,
}

impl Figure for LineFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()> {
        let mut chart = axes(
            area,
            self.title,
            self.x_desc,
            self.y_desc,
            self.x_max,
            self.y_max,
        )?;
        draw_curves(&mut chart, self.curves, self.x_max, self.y_max, true)?;
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    }
}

/// Cuts a polyline at the box `[0, x_max] × [0, y_max]`, interpolating the
/// point where it leaves, so zoomed curves end at the border.
fn clip_polyline(points: &[(f64, f64)], x_max: f64, y_max: f64) -> Vec<(f64, f64)> {
    let inside = |p: &(f64, f64)| p.0 <= x_max && p.1 <= y_max;
    let mut out = Vec::new();
    for (k, p) in points.iter().enumerate() {
        if inside(p) {
            out.push(*p);
            continue;
        }
        if let Some(prev) = k.checked_sub(1).map(|j| points[j]).filter(inside) {
            let tx = if p.0 > x_max {
                (x_max - prev.0) / (p.0 - prev.0)
            } else {
                1.0
            };
            let ty = if p.1 > y_max {
                (y_max - prev.1) / (p.1 - prev.1)
            } else {
                1.0
            };
            let t = tx.min(ty).clamp(0.0, 1.0);
            out.push((prev.0 + t * (p.0 - prev.0), prev.1 + t * (p.1 - prev.1)));
        }
        break;
    }
    out
}

/// A link of a connectivity graph between two image positions (already
/// placed in figure coordinates), with an intensity in `[0, 1]`.
pub struct Link {
    /// Start point, metres in figure coordinates.
    pub from: (f64, f64),
    /// End point.
    pub to: (f64, f64),
    /// Drawing intensity (1 = darkest).
    pub intensity: f64,
    /// Whether the link joins two homes (drawn in red).
    pub cross_home: bool,
}

/// A connectivity graph (Fig. 4.2–4.4): every image position as a grey dot,
/// the top links as lines whose darkness grows with the similarity, links
/// between homes in red.
pub struct ConnectivityFigure<'a> {
    /// The caption.
    pub title: &'a str,
    /// Every image's position, figure coordinates.
    pub positions: &'a [(f64, f64)],
    /// The links to draw.
    pub links: &'a [Link],
}

impl Figure for ConnectivityFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()> {
        let ConnectivityFigure {
            title,
            positions,
            links,
        } = *self;
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, y) in positions {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if positions.is_empty() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        let pad = 0.5;
        let mut chart = ChartBuilder::on(area)
            .caption(title, (FAMILY, 20))
            .margin(12)
            .build_cartesian_2d((x0 - pad)..(x1 + pad), (y0 - pad)..(y1 + pad))
            .map_err(err)?;
        chart
            .draw_series(
                positions
                    .iter()
                    .map(|&p| Circle::new(p, 1, RGBColor(170, 170, 170).filled())),
            )
            .map_err(err)?;
        // Weak links first, so strong ones stay on top.
        let mut order: Vec<&Link> = links.iter().filter(|l| !l.cross_home).collect();
        order.sort_by(|a, b| a.intensity.total_cmp(&b.intensity));
        for link in order {
            let shade = (200.0 * (1.0 - link.intensity.clamp(0.0, 1.0))) as u8;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    [link.from, link.to],
                    RGBColor(shade, shade, shade).stroke_width(1),
                )))
                .map_err(err)?;
        }
        for link in links.iter().filter(|l| l.cross_home) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    [link.from, link.to],
                    RGBColor(220, 30, 30).stroke_width(1),
                )))
                .map_err(err)?;
        }
        Ok(())
    }
}

/// Histograms of counts per bin for several groups (features per image
/// per home), drawn as step lines.
pub struct HistogramFigure<'a> {
    /// The caption.
    pub title: &'a str,
    /// The x axis' description.
    pub x_desc: &'a str,
    /// (legend entry, counts per bin) per group.
    pub groups: &'a [(String, Vec<u64>)],
    /// Width of a bin in x units.
    pub bin_width: f64,
}

impl Figure for HistogramFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()> {
        let HistogramFigure {
            title,
            x_desc,
            groups,
            bin_width,
        } = *self;
        let bins = groups
            .iter()
            .map(|(_, h)| h.len())
            .max()
            .unwrap_or(1)
            .max(1);
        let y_max = groups
            .iter()
            .flat_map(|(_, h)| h.iter())
            .copied()
            .max()
            .unwrap_or(1)
            .max(1);
        let mut chart = ChartBuilder::on(area)
            .caption(title, (FAMILY, 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..(bins as f64 * bin_width), 0.0..(y_max as f64 * 1.05))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc("images")
            .label_style((FAMILY, 13))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(err)?;
        for (k, (label, counts)) in groups.iter().enumerate() {
            let colour = series_colour(k);
            let mut steps = Vec::with_capacity(2 * counts.len() + 2);
            steps.push((0.0, 0.0));
            for (b, &c) in counts.iter().enumerate() {
                steps.push((b as f64 * bin_width, c as f64));
                steps.push(((b + 1) as f64 * bin_width, c as f64));
            }
            steps.push((counts.len() as f64 * bin_width, 0.0));
            chart
                .draw_series(LineSeries::new(steps, colour.stroke_width(2)))
                .map_err(err)?
                .label(label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2))
                });
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    }
}

/// A heat map of an N × N grid of values (row-major, `values[row * n + col]`
/// with rows = θ bins and columns = φ bins, both over `[-π, π)`), with one
/// point marked (the ground truth).
pub struct HeatMapFigure<'a> {
    /// The caption.
    pub title: &'a str,
    /// The N × N values.
    pub values: &'a [f64],
    /// N.
    pub n: usize,
    /// (θ, φ) to mark, radians.
    pub mark_theta_phi: Option<(f64, f64)>,
}

impl Figure for HeatMapFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()> {
        let HeatMapFigure {
            title,
            values,
            n,
            mark_theta_phi,
        } = *self;
        use std::f64::consts::PI;
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let span = if hi > lo { hi - lo } else { 1.0 };
        let mut chart = ChartBuilder::on(area)
            .caption(title, (FAMILY, 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(-PI..PI, -PI..PI)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("φ (rad)")
            .y_desc("θ (rad)")
            .label_style((FAMILY, 13))
            .draw()
            .map_err(err)?;
        let w = 2.0 * PI / n as f64;
        chart
            .draw_series((0..n * n).map(|k| {
                let (row, col) = (k / n, k % n);
                let t = (values[k] - lo) / span;
                let colour = viridis(t);
                let (x, y) = (-PI + col as f64 * w, -PI + row as f64 * w);
                Rectangle::new([(x, y), (x + w, y + w)], colour.filled())
            }))
            .map_err(err)?;
        if let Some((theta, phi)) = mark_theta_phi {
            chart
                .draw_series(std::iter::once(Cross::new(
                    (phi, theta),
                    8,
                    RED.stroke_width(2),
                )))
                .map_err(err)?;
        }
        Ok(())
    }
}

/// A perceptually ordered dark-blue → green → yellow colour for `t` in
/// `[0, 1]` (five stops of the viridis map, linearly interpolated).
fn viridis(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let x = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let k = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - k as f64;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    let mix = |u: f64, v: f64| (u + f * (v - u)).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipping_ends_on_the_border() {
        let points = [(0.0, 0.0), (0.5, 0.5), (1.5, 1.0)];
        let clipped = clip_polyline(&points, 1.0, 1.0);
        assert_eq!(clipped.len(), 3);
        assert!((clipped[2].0 - 1.0).abs() < 1e-12);
        assert!((clipped[2].1 - 0.75).abs() < 1e-12);
        assert_eq!(clip_polyline(&points, 2.0, 2.0), points.to_vec());
    }

    #[test]
    fn a_figure_renders_text_without_system_fonts() {
        let dir = tempfile::tempdir().expect("tempdir");
        let stem = dir.path().join("roc");
        let curves = vec![Curve {
            label: "RANSAC".into(),
            points: vec![(0.0, 0.0), (1.0, 1.0)],
            series: 1,
        }];
        let figure = RocFigure {
            title: "ROC",
            curves: &curves,
            x_max: 1.0,
            y_max: 1.0,
        };
        save(&stem, (400, 300), &figure).expect("draws");
        let png = image::open(stem.with_extension("png"))
            .expect("png")
            .to_rgb8();
        // Some pixels are neither white nor the curve's black: anti-aliased text.
        assert!(png.pixels().any(|p| p.0[0] > 30 && p.0[0] < 220));
        let svg = std::fs::read_to_string(stem.with_extension("svg")).expect("svg");
        assert!(svg.contains("RANSAC"));
    }
}
