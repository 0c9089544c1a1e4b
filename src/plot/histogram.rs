//! Distributions on log-scaled x axes with marked bounds (UADA's
//! uncertainty and step lengths), in panels two to a row. Each panel's
//! legend sits in a strip below its plot, so it covers no bar, with each
//! entry fitted to the panel's width.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::style::{colour, draw_err, fit, fitted, render_sized, FAMILY};
use crate::error::Result;

/// One panel of [`histogram_panels`]: samples per series on a log-scaled x
/// axis, with labelled vertical markers (bounds of the quantity).
pub struct Histogram<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub series: Vec<(&'a str, Vec<f64>)>,
    /// `(label, x)`: a dashed vertical line at `x`.
    pub markers: Vec<(String, f64)>,
    /// Each series' colour index (the same column the same colour in every
    /// figure); empty: by position.
    pub colours: Vec<usize>,
}

/// Panels side by side, each the distributions of its series as share of
/// samples per log-spaced bin (outlined steps, one colour per series).
/// Non-positive and non-finite samples cannot be placed on a log axis and
/// are left out (their count is in the legend).
pub fn histogram_panels(path: &Path, title: &str, panels: &[Histogram<'_>]) -> Result<()> {
    let rows = panels.len().max(1).div_ceil(2) as u32;
    let size = (900, 40 + rows * 540);
    render_sized(path, size, |root| draw_histograms(root, title, panels), |root| draw_histograms(root, title, panels))
}

/// Bins of equal width in log₁₀ space.
const BINS: usize = 40;

fn draw_histograms<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, title: &str, panels: &[Histogram<'_>]) -> Result<()> {
    root.fill(&WHITE).map_err(draw_err)?;
    let root = root.titled(title, (FAMILY, 22)).map_err(draw_err)?;
    let cols = panels.len().clamp(1, 2);
    let areas = root.split_evenly((panels.len().max(1).div_ceil(cols), cols));
    for (panel, whole) in panels.iter().zip(areas) {
        // (label, colour or None for a marker): the legend strip below the plot
        let mut entries: Vec<(String, Option<RGBColor>)> = Vec::new();
        let (_, ph) = whole.dim_in_pixel();
        let rows = (panel.series.len() + panel.markers.len()) as u32;
        let (area, legend) = whole.split_vertically(ph.saturating_sub(rows * 18 + 12));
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
            let c = colour(panel.colours.get(i).copied().unwrap_or(i));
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
            chart.draw_series(LineSeries::new(steps, c.stroke_width(2))).map_err(draw_err)?;
            entries.push((label, Some(c)));
        }
        for (label, x) in panel.markers.iter().filter(|m| positive(&m.1)) {
            let x = *x;
            let dashes: Vec<PathElement<(f64, f64)>> = (0..40)
                .filter(|j| j % 2 == 0)
                .map(|j| PathElement::new(vec![(x, ymax * j as f64 / 40.0), (x, ymax * (j + 1) as f64 / 40.0)], BLACK.stroke_width(1)))
                .collect();
            chart.draw_series(dashes).map_err(draw_err)?;
            entries.push((label.clone(), None));
        }
        for (k, (label, c)) in entries.iter().enumerate() {
            let (x, y) = (16, 10 + k as i32 * 18);
            match c {
                Some(c) => legend.draw(&PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3))),
                None => legend.draw(&PathElement::new(vec![(x + 8, y - 6), (x + 8, y + 6)], BLACK.stroke_width(1))),
            }
            .map_err(draw_err)?;
            let (pw, _) = legend.dim_in_pixel();
            let (text, size) = fitted(&legend, label, 12.0, pw.saturating_sub(x as u32 + 40));
            legend.draw(&Text::new(text, (x + 32, y - 7), (FAMILY, size).into_font())).map_err(draw_err)?;
        }
    }
    root.present().map_err(draw_err)
}
