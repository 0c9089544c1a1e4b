//! Charts of a run's numbers, drawn with `plotters`.
//!
//! Every chart is written as PNG or SVG, chosen by the file's extension,
//! under a temporary name and renamed when complete. Text is rendered from
//! DejaVu Sans, which is embedded in the binary (`src/plot/fonts/`, with its
//! licence), so no system font library is needed; PNGs are encoded with the
//! `png` crate from plotters' RGB buffer.
//!
//! - [`band_chart`]: lines of means with shaded `mean ± spread` bands (the
//!   learning curves of runs, experiments and benches; the soak's RSS);
//! - [`histogram_panels`]: side-by-side distributions on log-scaled x axes
//!   with marked bounds (UADA's uncertainty and step lengths).

use std::ops::Range;
use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::{Error, Result};

/// The embedded font (DejaVu Sans, Bitstream Vera licence).
static FONT: &[u8] = include_bytes!("fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

/// Width and height of every chart, in pixels.
pub const SIZE: (u32, u32) = (900, 560);

/// Series colours (colour-blind safe, Okabe–Ito).
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(120, 120, 120),
    RGBColor(240, 228, 66),
];

fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        if plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_err() {
            panic!("the embedded DejaVu Sans font does not parse");
        }
    });
}

fn draw_err(e: impl std::fmt::Display) -> Error {
    Error::Other(format!("drawing a chart: {e}"))
}

/// Draws on a PNG or SVG canvas of [`SIZE`] by `path`'s extension and
/// writes the file atomically.
fn render(
    path: &Path,
    draw: impl FnOnce(DrawingArea<BitMapBackend<'_>, Shift>) -> Result<()>,
    draw_svg: impl FnOnce(DrawingArea<SVGBackend<'_>, Shift>) -> Result<()>,
) -> Result<()> {
    register_font();
    let (w, h) = SIZE;
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "png" => {
            let mut rgb = vec![255u8; (w * h * 3) as usize];
            {
                let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
                draw(root)?;
            }
            crate::data::io::write_atomic(path, &encode_png(&rgb, w, h)?)
        }
        "svg" => {
            let mut svg = String::new();
            {
                let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
                draw_svg(root)?;
            }
            crate::data::io::write_atomic(path, svg.as_bytes())
        }
        _ => Err(Error::Other(format!("{}: charts are written as .png or .svg", path.display()))),
    }
}

fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(draw_err)?;
    writer.write_image_data(rgb).map_err(draw_err)?;
    writer.finish().map_err(draw_err)?;
    Ok(out)
}

/// A band series' points: `(x, mean, spread)`.
pub type Band = Vec<(f64, f64, f64)>;

/// A `(x, mean, spread)` series and its legend entry.
pub type BandSeries<'a> = (&'a str, Band);

/// A padded range covering `values` (a unit range around a single value).
fn fit(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    if hi - lo < 1e-12 {
        let pad = if lo.abs() > 0.0 { lo.abs() * 0.1 } else { 1.0 };
        return lo - pad..hi + pad;
    }
    let pad = (hi - lo) * 0.05;
    lo - pad..hi + pad
}

/// Lines of means with shaded `mean ± spread` bands, a legend and labelled
/// axes, written to `path` (`.png` or `.svg`). The legend sits in the corner
/// of the plot that hides the fewest points of the lines, or below the plot
/// when there are more than five named series; past the palette's eight
/// colours the lines are dashed.
pub fn band_chart(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[BandSeries<'_>]) -> Result<()> {
    render(path, |root| draw_bands(root, title, x_label, y_label, series), |root| draw_bands(root, title, x_label, y_label, series))
}

/// A tick label on a fractional axis: three decimals at most, trailing
/// zeros dropped (a tick at -1.4 reads `-1.4`, not the float's
/// `-1.4000000000000001`); magnitudes below 0.01 in scientific notation,
/// below 1e-12 as 0.
fn tick(v: f64) -> String {
    if v.abs() < 1e-12 {
        // a zero tick that the axis arithmetic left as -2.7e-16
        return "0".into();
    }
    if v.abs() < 1e-2 {
        return format!("{v:.1e}");
    }
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// More named series than this and the legend goes below the plot area,
/// where it hides nothing.
const LEGEND_INSIDE_MAX: usize = 5;

fn draw_bands<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[BandSeries<'_>],
) -> Result<()> {
    root.fill(&WHITE).map_err(draw_err)?;
    let named: Vec<usize> = (0..series.len()).filter(|&i| !series[i].0.is_empty()).collect();
    // (plot area, legend area below it and its number of columns)
    let (area, below) = if named.len() > LEGEND_INSIDE_MAX {
        let cols = if named.iter().all(|&i| series[i].0.chars().count() <= 52) { 2 } else { 1 };
        let rows = named.len().div_ceil(cols) as u32;
        let (_, h) = root.dim_in_pixel();
        let (plot, legend) = root.split_vertically(h.saturating_sub(rows * 22 + 14));
        (plot, Some((legend, cols)))
    } else {
        (root.clone(), None)
    };
    let xs = fit(series.iter().flat_map(|(_, s)| s.iter().map(|p| p.0)));
    let ys = fit(series.iter().flat_map(|(_, s)| s.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2])));
    let legend_at = legend_corner(series, &xs, &ys);
    let mut chart = ChartBuilder::on(&area)
        .caption(title, (FAMILY, 22))
        .margin(16)
        .x_label_area_size(52)
        .y_label_area_size(72)
        .build_cartesian_2d(xs, ys)
        .map_err(draw_err)?;
    let integral_x = series.iter().all(|(_, s)| s.iter().all(|p| p.0.fract() == 0.0));
    // Whole numbers without decimals; a tick between integral data points
    // (e.g. log10 of a swept value) keeps two.
    let x_fmt = move |v: &f64| {
        if integral_x && v.fract() == 0.0 {
            format!("{v:.0}")
        } else if integral_x {
            format!("{v:.2}")
        } else {
            tick(*v)
        }
    };
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&x_fmt)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(draw_err)?;
    for (i, (_, pts)) in series.iter().enumerate() {
        if pts.iter().any(|p| p.2 > 0.0) {
            let mut poly: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1 + p.2)).collect();
            poly.extend(pts.iter().rev().map(|p| (p.0, p.1 - p.2)));
            chart.draw_series(std::iter::once(Polygon::new(poly, colour(i).mix(0.18).filled()))).map_err(draw_err)?;
        }
    }
    for (i, (name, pts)) in series.iter().enumerate() {
        let c = colour(i);
        let line = pts.iter().map(|p| (p.0, p.1));
        // past the palette's colours, the lines are dashed
        let drawn = if dashed(i) {
            chart.draw_series(DashedLineSeries::new(line, 8, 5, c.stroke_width(2)))
        } else {
            chart.draw_series(LineSeries::new(line, c.stroke_width(2)))
        };
        drawn.map_err(draw_err)?.label(*name).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3)));
        chart.draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 3, c.filled()))).map_err(draw_err)?;
    }
    if let Some((legend, cols)) = below {
        let (w, _) = legend.dim_in_pixel();
        let (left, col_w) = (90i32, (w as i32 - 90) / cols as i32);
        for (k, &i) in named.iter().enumerate() {
            let (x, y) = (left + (k % cols) as i32 * col_w, 12 + (k / cols) as i32 * 22);
            let c = colour(i).stroke_width(3);
            let marks: &[(i32, i32)] = if dashed(i) { &[(0, 10), (14, 24)] } else { &[(0, 24)] };
            for &(a, b) in marks {
                legend.draw(&PathElement::new(vec![(x + a, y), (x + b, y)], c)).map_err(draw_err)?;
            }
            legend.draw(&Text::new(series[i].0, (x + 32, y - 8), (FAMILY, 14).into_font())).map_err(draw_err)?;
        }
    } else if !named.is_empty() {
        chart
            .configure_series_labels()
            .label_font((FAMILY, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .position(legend_at)
            .draw()
            .map_err(draw_err)?;
    }
    root.present().map_err(draw_err)
}

/// Whether series `i` is drawn dashed: the colours repeat after the palette.
fn dashed(i: usize) -> bool {
    i >= PALETTE.len()
}

/// The corner of the plot area where the legend hides the fewest points
/// of the mean lines (sampled along each segment), lower right on a tie.
/// The legend is taken to span 45% of the width and 30 px a series (of a
/// plot area about 430 px high), at most the whole height.
fn legend_corner(series: &[BandSeries<'_>], xs: &Range<f64>, ys: &Range<f64>) -> SeriesLabelPosition {
    let named = series.iter().filter(|(n, _)| !n.is_empty()).count();
    let h = ((named as f64 * 30.0 + 12.0) / 430.0).min(1.0);
    let (w, xspan, yspan) = (0.45, (xs.end - xs.start).max(f64::MIN_POSITIVE), (ys.end - ys.start).max(f64::MIN_POSITIVE));
    let mut pts: Vec<(f64, f64)> = Vec::new();
    for (_, s) in series {
        for (i, p) in s.iter().enumerate() {
            pts.push(((p.0 - xs.start) / xspan, (p.1 - ys.start) / yspan));
            if let Some(q) = s.get(i + 1) {
                for k in 1..20 {
                    let t = k as f64 / 20.0;
                    pts.push((((p.0 + t * (q.0 - p.0)) - xs.start) / xspan, ((p.1 + t * (q.1 - p.1)) - ys.start) / yspan));
                }
            }
        }
    }
    // (corner, legend on the right, legend at the top)
    let corners = [
        (SeriesLabelPosition::LowerRight, true, false),
        (SeriesLabelPosition::UpperRight, true, true),
        (SeriesLabelPosition::UpperLeft, false, true),
        (SeriesLabelPosition::LowerLeft, false, false),
    ];
    let hidden = |right: bool, top: bool| {
        pts.iter().filter(|(x, y)| (if right { *x >= 1.0 - w } else { *x <= w }) && (if top { *y >= 1.0 - h } else { *y <= h })).count()
    };
    let mut best = (usize::MAX, SeriesLabelPosition::LowerRight);
    for (pos, right, top) in corners {
        let n = hidden(right, top);
        if n < best.0 {
            best = (n, pos);
        }
    }
    best.1
}

/// One panel of [`histogram_panels`]: samples per series on a log-scaled x
/// axis, with labelled vertical markers (bounds of the quantity).
pub struct Histogram<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub series: Vec<(&'a str, Vec<f64>)>,
    /// `(label, x)`: a dashed vertical line at `x`.
    pub markers: Vec<(String, f64)>,
}

/// Panels side by side, each the distributions of its series as share of
/// samples per log-spaced bin (outlined steps, one colour per series).
/// Non-positive and non-finite samples cannot be placed on a log axis and
/// are left out (their count is in the legend).
pub fn histogram_panels(path: &Path, title: &str, panels: &[Histogram<'_>]) -> Result<()> {
    render(path, |root| draw_histograms(root, title, panels), |root| draw_histograms(root, title, panels))
}

/// Bins of equal width in log₁₀ space.
const BINS: usize = 40;

fn draw_histograms<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, title: &str, panels: &[Histogram<'_>]) -> Result<()> {
    root.fill(&WHITE).map_err(draw_err)?;
    let root = root.titled(title, (FAMILY, 22)).map_err(draw_err)?;
    let areas = root.split_evenly((1, panels.len().max(1)));
    for (panel, area) in panels.iter().zip(areas) {
        let positive = |v: &f64| v.is_finite() && *v > 0.0;
        let logs = panel
            .series
            .iter()
            .flat_map(|(_, s)| s.iter().filter(|v| positive(v)).map(|v| v.log10()))
            .chain(panel.markers.iter().filter(|m| positive(&m.1)).map(|m| m.1.log10()));
        // Whole decades, at least two, so the axis is labelled at powers of ten.
        let r = fit(logs);
        let (lo, mut hi) = (r.start.floor(), r.end.ceil());
        if hi - lo < 2.0 {
            hi = lo + 2.0;
        }
        let width = (hi - lo) / BINS as f64;
        let mut hists = Vec::new();
        let mut top = 0.0f64;
        for (_, samples) in &panel.series {
            let mut counts = vec![0usize; BINS];
            let kept: Vec<f64> = samples.iter().copied().filter(positive).collect();
            for v in &kept {
                let b = (((v.log10() - lo) / width) as usize).min(BINS - 1);
                counts[b] += 1;
            }
            let share: Vec<f64> = counts.iter().map(|&c| c as f64 / kept.len().max(1) as f64).collect();
            top = share.iter().copied().fold(top, f64::max);
            hists.push((share, samples.len() - kept.len()));
        }
        let (x0, x1) = (10f64.powf(lo), 10f64.powf(hi));
        let ymax = (top * 1.1).max(1e-9);
        let mut chart = ChartBuilder::on(&area)
            .caption(panel.title, (FAMILY, 16))
            .margin(14)
            .x_label_area_size(52)
            .y_label_area_size(64)
            .build_cartesian_2d((x0..x1).log_scale(), 0.0..ymax)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc(panel.x_label)
            .y_desc("share of records per bin")
            .x_labels(6)
            .x_label_formatter(&|v| format!("{v:.0e}"))
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 15))
            .light_line_style(WHITE)
            .draw()
            .map_err(draw_err)?;
        for (i, ((name, samples), (share, dropped))) in panel.series.iter().zip(&hists).enumerate() {
            let c = colour(i);
            let mut steps = Vec::with_capacity(2 * BINS + 2);
            steps.push((x0, 0.0));
            for (b, &s) in share.iter().enumerate() {
                steps.push((10f64.powf(lo + b as f64 * width), s));
                steps.push((10f64.powf(lo + (b + 1) as f64 * width), s));
            }
            steps.push((x1, 0.0));
            let label = if *dropped > 0 {
                format!("{name} (n = {}, {dropped} ≤ 0 left out)", samples.len())
            } else {
                format!("{name} (n = {})", samples.len())
            };
            chart.draw_series(std::iter::once(Polygon::new(steps.clone(), c.mix(0.15).filled()))).map_err(draw_err)?;
            chart
                .draw_series(LineSeries::new(steps, c.stroke_width(2)))
                .map_err(draw_err)?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3)));
        }
        for (label, x) in panel.markers.iter().filter(|m| positive(&m.1)) {
            let x = *x;
            let dashes: Vec<PathElement<(f64, f64)>> = (0..40)
                .filter(|j| j % 2 == 0)
                .map(|j| PathElement::new(vec![(x, ymax * j as f64 / 40.0), (x, ymax * (j + 1) as f64 / 40.0)], BLACK.stroke_width(1)))
                .collect();
            chart
                .draw_series(dashes)
                .map_err(draw_err)?
                .label(label.as_str())
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 8, y)], BLACK.stroke_width(1)));
        }
        chart
            .configure_series_labels()
            .label_font((FAMILY, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(draw_err)?;
    }
    root.present().map_err(draw_err)
}

/// Normalised score (or return, when no reference scores) against learner
/// step, from `(step, normalised score, mean return)` evaluation points.
pub fn write_learning_curve(path: &Path, run_name: &str, label: &str, evals: &[(f64, Option<f64>, f64)]) -> Result<()> {
    let scored = evals.iter().all(|p| p.1.is_some());
    let pts: Vec<(f64, f64, f64)> =
        evals.iter().map(|&(step, score, ret)| (step, if scored { score.unwrap_or(0.0) } else { ret }, 0.0)).collect();
    band_chart(
        path,
        &format!("Learning curve: {run_name}"),
        "learner step (updates)",
        if scored { "normalised score (0 = random, 100 = expert)" } else { "mean episode return" },
        &[(label, pts)],
    )
}

/// `(width, height)` of a PNG file's bytes, after checking its signature
/// and header checksum (a format check for tests and users).
pub fn png_size(bytes: &[u8]) -> Result<(u32, u32)> {
    if bytes.len() < 33 || &bytes[..8] != b"\x89PNG\r\n\x1a\n" || &bytes[12..16] != b"IHDR" {
        return Err(Error::Other("not a PNG file".into()));
    }
    let crc = u32::from_be_bytes([bytes[29], bytes[30], bytes[31], bytes[32]]);
    if crc != crate::data::io::crc32(&bytes[12..29]) {
        return Err(Error::Other("PNG IHDR checksum mismatch".into()));
    }
    let w = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
    let h = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
    Ok((w, h))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fractional_ticks_read_as_short_decimals() {
        assert_eq!(tick(-1.4000000000000001), "-1.4");
        assert_eq!(tick(-2.0), "-2");
        assert_eq!(tick(0.25), "0.25");
        assert_eq!(tick(-0.0001), "-1.0e-4");
        assert_eq!(tick(0.0), "0");
        assert_eq!(tick(-2.7e-16), "0");
        assert_eq!(tick(1234.5678), "1234.568");
    }

    #[test]
    fn the_legend_takes_the_corner_the_lines_leave_free() {
        // a line along the bottom from left to right, then up the right edge
        let rising: Vec<(f64, f64, f64)> = vec![(0.0, 0.0, 0.0), (8.0, 0.0, 0.0), (10.0, 10.0, 0.0)];
        let series: Vec<BandSeries<'_>> = vec![("a", rising)];
        let (xs, ys) = (fit([0.0, 10.0].into_iter()), fit([0.0, 10.0].into_iter()));
        assert!(matches!(legend_corner(&series, &xs, &ys), SeriesLabelPosition::UpperLeft));
        // a falling line leaves the upper right and the lower left free; the upper right is tried first
        let falling: Vec<BandSeries<'_>> = vec![("b", vec![(0.0, 10.0, 0.0), (10.0, 0.0, 0.0)])];
        assert!(matches!(legend_corner(&falling, &xs, &ys), SeriesLabelPosition::UpperRight));
        // nothing free: the default
        let full: Vec<BandSeries<'_>> =
            vec![("c", vec![(0.0, 0.0, 0.0), (10.0, 0.0, 0.0)]), ("d", vec![(0.0, 10.0, 0.0), (10.0, 10.0, 0.0)])];
        assert!(matches!(legend_corner(&full, &xs, &ys), SeriesLabelPosition::LowerRight));
    }
}
