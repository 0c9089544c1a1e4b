//! Charts of a run's numbers, drawn with `plotters`.
//!
//! Every chart is written as PNG or SVG, chosen by the file's extension,
//! under a temporary name and renamed when complete. Text is rendered from
//! DejaVu Sans, which is embedded in the binary (`src/plot/fonts/`, with its
//! licence), so no system font library is needed; PNGs are encoded with the
//! `png` crate from plotters' RGB buffer (`style.rs` holds what every chart
//! shares).
//!
//! - [`facet_chart`] ([`facets`]): panels of at most six lines with one
//!   legend below them all, text fitted inside the image, log axes ticked
//!   in their own units; the experiments' figures and a run's learning
//!   curve;
//! - [`band_chart`]: lines of means with shaded `mean ± spread` bands in one
//!   panel, the legend in a corner measured free or below (benches, the
//!   soak's RSS, `train-online`'s curve);
//! - [`interval_panels`] and [`profile_chart`]: interval estimates a row
//!   per method and a panel per metric, and performance profiles in their
//!   bands (`uada report`);
//! - [`histogram_panels`]: distributions on log-scaled x axes with marked
//!   bounds, two panels a row, each legend below its panel (UADA's
//!   uncertainty and step lengths).

use std::ops::Range;
use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::{Error, Result};

pub mod facets;
mod histogram;
mod intervals;
mod log_axis;
mod style;
pub use facets::{facet, facet_chart, Facets, Layout, Line, Panel};
pub use histogram::{histogram_panels, Histogram};
pub use intervals::{interval_panels, profile_chart, IntervalPanel, Profile};
use style::{colour, dashed, draw_err, fit, render, tick, FAMILY};
pub use style::{Band, SIZE};

/// A `(x, mean, spread)` series and its legend entry.
pub type BandSeries<'a> = (&'a str, Band);

/// Lines of means with shaded `mean ± spread` bands, a legend and labelled
/// axes, written to `path` (`.png` or `.svg`). The legend sits in the corner
/// of the plot that hides the fewest points of the lines, or below the plot
/// when there are more than five named series; past the palette's eight
/// colours the lines are dashed.
pub fn band_chart(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[BandSeries<'_>]) -> Result<()> {
    render(path, |root| draw_bands(root, title, x_label, y_label, series), |root| draw_bands(root, title, x_label, y_label, series))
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

/// Normalised score (or return, when no reference scores) against learner
/// step, from `(step, normalised score, mean return)` evaluation points.
pub fn write_learning_curve(path: &Path, run_name: &str, label: &str, evals: &[(f64, Option<f64>, f64)]) -> Result<()> {
    let scored = evals.iter().all(|p| p.1.is_some());
    let pts: Vec<(f64, f64, f64)> =
        evals.iter().map(|&(step, score, ret)| (step, if scored { score.unwrap_or(0.0) } else { ret }, 0.0)).collect();
    let f = Facets {
        title: if scored {
            format!("Learning curve: {run_name} (normalised score: 0 = random, 100 = expert)")
        } else {
            format!("Learning curve: {run_name}")
        },
        x_label: "learner step (updates)".into(),
        y_label: if scored { "normalised score" } else { "mean episode return" }.into(),
        x_log: false,
        panels: vec![Panel { title: String::new(), lines: vec![Line { label: label.to_string(), colour: 0, points: pts }] }],
    };
    facet_chart(path, &f).map(|_| ())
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
