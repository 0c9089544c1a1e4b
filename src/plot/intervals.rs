//! Interval estimates as rliable draws them: one row per method, one panel
//! per metric, each row a bar from the interval's low to its high end with
//! the point estimate marked; and performance profiles, a line per method
//! inside its shaded interval band.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::style::{colour, draw_err, render_sized, FAMILY};
use crate::error::Result;

/// `(label, low, point, high)` of one row.
pub type Row = (String, f64, f64, f64);

/// One panel: its title and its rows (the same methods, in the same order, in every panel).
pub type IntervalPanel = (String, Vec<Row>);

/// A padded range over the rows' ends, so no bar touches the frame.
fn padded(rows: &[Row]) -> std::ops::Range<f64> {
    let lo = rows.iter().map(|r| r.1.min(r.2)).fold(f64::INFINITY, f64::min);
    let hi = rows.iter().map(|r| r.3.max(r.2)).fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if lo.is_finite() && hi.is_finite() { (lo, hi) } else { (0.0, 1.0) };
    let pad = ((hi - lo) * 0.12).max(1e-3 * hi.abs().max(1.0));
    (lo - pad)..(hi + pad)
}

/// Panels side by side, the row labels left of the first, written to `path` (`.png` or `.svg`).
pub fn interval_panels(path: &std::path::Path, title: &str, panels: &[IntervalPanel]) -> Result<()> {
    let rows = panels.first().map_or(0, |p| p.1.len());
    let size = (320 * panels.len().max(1) as u32 + 260, 120 + 46 * rows.max(1) as u32);
    render_sized(path, size, |root| draw_panels(root, title, panels), |root| draw_panels(root, title, panels))
}

fn draw_panels<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, title: &str, panels: &[IntervalPanel]) -> Result<()> {
    root.fill(&WHITE).map_err(draw_err)?;
    let root = root.titled(title, (FAMILY, 20)).map_err(draw_err)?;
    let (w, _) = root.dim_in_pixel();
    let label_w = 260.min(w / 3);
    let (labels_area, rest) = root.split_horizontally(label_w);
    let areas = rest.split_evenly((1, panels.len().max(1)));
    let n = panels.first().map_or(0, |p| p.1.len());
    for ((name, rows), area) in panels.iter().zip(areas.iter()) {
        let mut chart = ChartBuilder::on(area)
            .caption(name, (FAMILY, 16))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(4)
            .build_cartesian_2d(padded(rows), -0.5f64..(n as f64 - 0.5))
            .map_err(draw_err)?;
        chart.configure_mesh().disable_y_mesh().y_labels(0).x_labels(5).label_style((FAMILY, 13)).draw().map_err(draw_err)?;
        for (i, (_, lo, point, hi)) in rows.iter().enumerate() {
            let y = (n - 1 - i) as f64;
            let c = colour(i);
            chart
                .draw_series(std::iter::once(Rectangle::new([(*lo, y - 0.28), (*hi, y + 0.28)], c.mix(0.35).filled())))
                .map_err(draw_err)?;
            chart
                .draw_series(std::iter::once(PathElement::new(vec![(*point, y - 0.34), (*point, y + 0.34)], c.stroke_width(3))))
                .map_err(draw_err)?;
        }
    }
    // labels, aligned with the rows of the first panel's plot area
    let (_, h) = labels_area.dim_in_pixel();
    let (top, bottom) = (24 + 8 + 20, 8 + 36);
    let row_h = (h as f64 - (top + bottom) as f64) / n.max(1) as f64;
    for (i, (label, ..)) in panels.first().map(|p| p.1.as_slice()).unwrap_or_default().iter().enumerate() {
        let y = top as f64 + row_h * (i as f64 + 0.5);
        let c = colour(i);
        let style = TextStyle::from((FAMILY, 14).into_font()).color(&c).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Right,
            plotters::style::text_anchor::VPos::Center,
        ));
        labels_area.draw_text(label, &style, (label_w as i32 - 10, y as i32)).map_err(draw_err)?;
    }
    root.present().map_err(draw_err)
}

/// `(label, [(τ, low, point, high)])` of one method's profile.
pub type Profile = (String, Vec<(f64, f64, f64, f64)>);

/// Performance profiles: the fraction of runs above τ, a line per method in
/// its shaded band, the legend in the upper right corner (where the
/// profiles fall to zero).
pub fn profile_chart(path: &std::path::Path, title: &str, x_label: &str, profiles: &[Profile]) -> Result<()> {
    render_sized(
        path,
        (900, 560 + 22 * profiles.len() as u32),
        |r| draw_profiles(r, title, x_label, profiles),
        |r| draw_profiles(r, title, x_label, profiles),
    )
}

fn draw_profiles<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, title: &str, x_label: &str, profiles: &[Profile]) -> Result<()> {
    root.fill(&WHITE).map_err(draw_err)?;
    let x_max = profiles.iter().flat_map(|p| p.1.iter().map(|q| q.0)).fold(1.0f64, f64::max);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FAMILY, 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(-0.02 * x_max..x_max * 1.02, -0.04f64..1.04)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc("fraction of runs with score > τ")
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 15))
        .draw()
        .map_err(draw_err)?;
    for (i, (label, pts)) in profiles.iter().enumerate() {
        let c = colour(i);
        let mut band: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.3)).collect();
        band.extend(pts.iter().rev().map(|p| (p.0, p.1)));
        chart.draw_series(std::iter::once(Polygon::new(band, c.mix(0.18).filled()))).map_err(draw_err)?;
        chart
            .draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.2)), c.stroke_width(2)))
            .map_err(draw_err)?
            .label(label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font((FAMILY, 13))
        .draw()
        .map_err(draw_err)?;
    root.present().map_err(draw_err)
}
