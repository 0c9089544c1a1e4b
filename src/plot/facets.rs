//! Faceted line charts: a grid of panels of at most [`MAX_LINES`] lines
//! each, one legend for the whole figure in a strip below the panels (so
//! it never covers data), and every label fitted inside the image.
//!
//! The experiments draw their learning curves, sweeps and step-length
//! plots with it: a figure that would hold more lines is split into
//! panels by [`facet`] (one per group, such as an augmenter, with the
//! baseline repeated in each), and a column keeps its colour in every
//! figure of an experiment because the caller gives each line its colour
//! index. A swept value or a step length goes on a log axis ticked in its
//! own units (`1e-4`, not `-4`).
//!
//! [`facet_chart`] returns the [`Layout`] it drew, measured by the backend
//! (plot areas, the legend box, the box of every piece of text), so the
//! rules can be checked by a test rather than by eye.

use std::ops::Range;
use std::path::Path;

use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::style::{colour, dashed, draw_err, encode_png, fit, fitted, register_font, text_size, tick, Band, FAMILY};
use crate::error::{Error, Result};

/// The most lines one panel holds.
pub const MAX_LINES: usize = 6;

/// One line of a panel: its legend label, its colour index (the same
/// label should get the same index in every figure) and its points.
#[derive(Debug, Clone)]
pub struct Line {
    pub label: String,
    pub colour: usize,
    pub points: Band,
}

/// One panel: a caption and up to [`MAX_LINES`] lines.
#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub lines: Vec<Line>,
}

/// A figure of panels sharing axes' meaning.
#[derive(Debug, Clone)]
pub struct Facets {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// A log x axis (every x must be positive), ticked in the values' units.
    pub x_log: bool,
    pub panels: Vec<Panel>,
}

/// A pixel box `(x0, y0, x1, y1)`, `x1`/`y1` exclusive.
pub type Rect = (i32, i32, i32, i32);

/// What was drawn where, as the backend measured it.
#[derive(Debug, Clone, Default)]
pub struct Layout {
    pub size: (u32, u32),
    /// Each panel's plotting (data) area.
    pub plots: Vec<Rect>,
    /// The legend strip's box.
    pub legend: Rect,
    /// The box of every text drawn (titles, axis labels, legend entries).
    pub texts: Vec<(String, Rect)>,
}

/// Whether two boxes share a pixel.
pub fn overlaps(a: Rect, b: Rect) -> bool {
    a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3
}

/// Groups `items` into panels of at most [`MAX_LINES`]: all in one panel
/// when they fit; else one panel per group (`group_of`, in order of first
/// appearance) with the `baseline` items added to every panel (unless
/// there are six or more of them: then they are a group of their own), a
/// group too large for one panel split in order (its panels numbered).
/// Returns `(group name, item indices)`; every item is in some panel.
pub fn facet<T>(items: &[T], group_of: impl Fn(&T) -> String, is_baseline: impl Fn(&T) -> bool) -> Vec<(String, Vec<usize>)> {
    if items.len() <= MAX_LINES {
        return vec![(String::new(), (0..items.len()).collect())];
    }
    let mut base: Vec<usize> = (0..items.len()).filter(|&i| is_baseline(&items[i])).collect();
    if base.len() >= MAX_LINES {
        base.clear();
    }
    let mut groups: Vec<(String, Vec<usize>)> = Vec::new();
    for (i, it) in items.iter().enumerate().filter(|(i, _)| !base.contains(i)) {
        let g = group_of(it);
        match groups.iter_mut().find(|(n, _)| *n == g) {
            Some((_, v)) => v.push(i),
            None => groups.push((g, vec![i])),
        }
    }
    let room = MAX_LINES - base.len();
    let mut out = Vec::new();
    for (g, members) in groups {
        let parts = members.len().div_ceil(room);
        for (k, chunk) in members.chunks(room).enumerate() {
            let name = if parts > 1 { format!("{g} ({}/{parts})", k + 1) } else { g.clone() };
            out.push((name, base.iter().copied().chain(chunk.iter().copied()).collect()));
        }
    }
    out
}

const PANEL_W: u32 = 450;
const PANEL_H: u32 = 340;
const TITLE_H: u32 = 44;
const ROW_H: i32 = 22;

/// The image size for `f`: panels of [`PANEL_W`] × [`PANEL_H`] in up to
/// two columns (one panel spans 900), the title, and the legend strip.
fn grid(f: &Facets) -> (u32, u32, usize) {
    let n = f.panels.len().max(1);
    let cols = if n == 1 { 1 } else { 2 };
    let rows = n.div_ceil(cols) as u32;
    let width = if n == 1 { 2 * PANEL_W } else { cols as u32 * PANEL_W };
    (width, TITLE_H + rows * PANEL_H, cols)
}

/// The distinct `(label, colour)` pairs of every panel, in order.
fn legend_entries(f: &Facets) -> Vec<(String, usize)> {
    let mut out: Vec<(String, usize)> = Vec::new();
    for l in f.panels.iter().flat_map(|p| &p.lines) {
        if !l.label.is_empty() && !out.iter().any(|(n, c)| *n == l.label && *c == l.colour) {
            out.push((l.label.clone(), l.colour));
        }
    }
    out
}

/// Draws `f` to `path` (`.png` or `.svg`) and returns its [`Layout`].
pub fn facet_chart(path: &Path, f: &Facets) -> Result<Layout> {
    if let Some(p) = f.panels.iter().find(|p| p.lines.len() > MAX_LINES) {
        return Err(Error::Other(format!("panel {:?} has {} lines; at most {MAX_LINES} (split it with facet)", p.title, p.lines.len())));
    }
    register_font();
    let (w, body_h, _) = grid(f);
    // the legend strip's height depends on text widths: measure on a scratch canvas
    let mut scratch = vec![255u8; 3 * 16];
    let probe = BitMapBackend::with_buffer(&mut scratch, (4, 4)).into_drawing_area();
    let entries = legend_entries(f);
    let widest = entries.iter().map(|(n, _)| text_size(&probe, n, 14.0).0 + 44).max().unwrap_or(0);
    let cols = ((w.saturating_sub(40)) / widest.max(1)).clamp(1, 4) as usize;
    let legend_h = if entries.is_empty() { 0 } else { entries.len().div_ceil(cols) as u32 * ROW_H as u32 + 20 };
    let size = (w, body_h + legend_h);
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let mut layout = Layout { size, ..Layout::default() };
    match ext.as_str() {
        "png" => {
            let mut rgb = vec![255u8; (size.0 * size.1 * 3) as usize];
            {
                let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
                draw(root, f, &entries, cols, legend_h, &mut layout)?;
            }
            crate::data::io::write_atomic(path, &encode_png(&rgb, size.0, size.1)?)?;
        }
        "svg" => {
            let mut svg = String::new();
            {
                let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
                draw(root, f, &entries, cols, legend_h, &mut layout)?;
            }
            crate::data::io::write_atomic(path, svg.as_bytes())?;
        }
        _ => return Err(Error::Other(format!("{}: charts are written as .png or .svg", path.display()))),
    }
    Ok(layout)
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    f: &Facets,
    entries: &[(String, usize)],
    legend_cols: usize,
    legend_h: u32,
    layout: &mut Layout,
) -> Result<()> {
    root.fill(&WHITE).map_err(draw_err)?;
    let (w, h) = root.dim_in_pixel();
    let (title, ts) = fitted(&root, &f.title, 20.0, w - 24);
    let (tw, th) = text_size(&root, &title, ts);
    let tx = (w as i32 - tw as i32) / 2;
    root.draw(&Text::new(title.clone(), (tx, 12), (FAMILY, ts).into_font())).map_err(draw_err)?;
    layout.texts.push((title, (tx, 12, tx + tw as i32, 12 + th as i32)));
    let (body, legend) = root.split_vertically(h - legend_h);
    let (_, body) = body.split_vertically(TITLE_H);
    let (_, _, cols) = grid(f);
    let rows = f.panels.len().max(1).div_ceil(cols);
    let areas = body.split_evenly((rows, cols));
    for (panel, area) in f.panels.iter().zip(areas) {
        draw_panel(&area, f, panel, layout)?;
    }
    let (lx, ly) = legend.get_base_pixel();
    layout.legend = (lx, ly, lx + w as i32, ly + legend_h as i32);
    let col_w = (w as i32 - 40) / legend_cols.max(1) as i32;
    for (k, (name, c)) in entries.iter().enumerate() {
        let (x, y) = (20 + (k % legend_cols) as i32 * col_w, 14 + (k / legend_cols) as i32 * ROW_H);
        let style = colour(*c).stroke_width(3);
        let marks: &[(i32, i32)] = if dashed(*c) { &[(0, 10), (14, 24)] } else { &[(0, 24)] };
        for &(a, b) in marks {
            legend.draw(&PathElement::new(vec![(x + a, y), (x + b, y)], style)).map_err(draw_err)?;
        }
        let (text, s) = fitted(&legend, name, 14.0, (col_w - 40).max(20) as u32);
        let (tw, th) = text_size(&legend, &text, s);
        legend.draw(&Text::new(text.clone(), (x + 32, y - 8), (FAMILY, s).into_font())).map_err(draw_err)?;
        layout.texts.push((text, (lx + x + 32, ly + y - 8, lx + x + 32 + tw as i32, ly + y - 8 + th as i32)));
    }
    root.present().map_err(draw_err)
}

/// The panel's axis ranges: x padded (on a log axis, in `log10` units),
/// y fitted to the bands.
///
/// A log range that holds fewer than two of its ticks (every decade and
/// half decade) is widened to the nearest until two are on it; then it is
/// padded by 4% of its width on each side, so that no point sits on the
/// frame.
fn ranges(f: &Facets, p: &Panel) -> (Range<f64>, Range<f64>) {
    let xs = p.lines.iter().flat_map(|l| l.points.iter().map(|q| q.0));
    let xr = if f.x_log {
        let mut r = fit(xs.filter(|x| *x > 0.0).map(f64::log10));
        let (half_down, half_up) = (|v: f64| (v * 2.0).floor() / 2.0, |v: f64| (v * 2.0).ceil() / 2.0);
        while half_down(r.end) - half_up(r.start) < 0.5 - 1e-9 {
            if r.start - half_down(r.start) <= half_up(r.end) - r.end {
                r.start = half_down(r.start) - 1e-9;
            } else {
                r.end = half_up(r.end) + 1e-9;
            }
        }
        let pad = 0.04 * (r.end - r.start);
        r.start - pad..r.end + pad
    } else {
        fit(xs)
    };
    let yr = fit(p.lines.iter().flat_map(|l| l.points.iter().flat_map(|q| [q.1 - q.2, q.1 + q.2])));
    (xr, yr)
}

/// Panel `p` with its x values as `log10` (points at x ≤ 0 dropped).
fn log_panel(p: &Panel) -> Panel {
    let lines = p
        .lines
        .iter()
        .map(|l| Line { points: l.points.iter().filter(|q| q.0 > 0.0).map(|q| (q.0.log10(), q.1, q.2)).collect(), ..l.clone() })
        .collect();
    Panel { title: p.title.clone(), lines }
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, f: &Facets, p: &Panel, layout: &mut Layout) -> Result<()> {
    let (pw, ph) = area.dim_in_pixel();
    let (caption, cs) = fitted(area, &p.title, 16.0, pw - 20);
    let (x_label, xs) = fitted(area, &f.x_label, 14.0, pw - 90);
    let (y_label, ys) = fitted(area, &f.y_label, 14.0, ph - 110);
    let (xr, yr) = ranges(f, p);
    let mut b = ChartBuilder::on(area);
    b.margin(10).margin_right(20).x_label_area_size(48).y_label_area_size(66);
    if !caption.is_empty() {
        b.caption(caption.clone(), (FAMILY, cs));
    }
    let (bx, by) = area.get_base_pixel();
    let text_box = |t: &str, s: f64, x: i32, y: i32, rotated: bool| {
        let (w, h) = text_size(area, t, s);
        let (w, h) = if rotated { (h, w) } else { (w, h) };
        (x - w as i32 / 2, y - h as i32 / 2, x + w as i32 / 2 + 1, y + h as i32 / 2 + 1)
    };
    if !caption.is_empty() {
        layout.texts.push((caption.clone(), text_box(&caption, cs, bx + pw as i32 / 2, by + 10 + cs as i32 / 2, false)));
    }
    let labels = (x_label.as_str(), y_label.as_str(), xs.min(ys));
    let plot = if f.x_log {
        let chart = b.build_cartesian_2d(super::log_axis::HalfDecades(xr), yr).map_err(draw_err)?;
        mesh_and_lines(chart, &log_panel(p), labels, &|v: &f64| super::log_axis::label(*v))?
    } else {
        let chart = b.build_cartesian_2d(xr, yr).map_err(draw_err)?;
        mesh_and_lines(chart, p, labels, &|v: &f64| tick(*v))?
    };
    let rect = (plot.0.start, plot.1.start, plot.0.end, plot.1.end);
    layout.plots.push(rect);
    let s = xs.min(ys);
    layout.texts.push((x_label.clone(), text_box(&x_label, s, (rect.0 + rect.2) / 2, by + ph as i32 - 10 - 12, false)));
    layout.texts.push((y_label.clone(), text_box(&y_label, s, bx + 10 + 10, (rect.1 + rect.3) / 2, true)));
    Ok(())
}

/// The mesh with `(x label, y label, label size)` and x ticks by `x_fmt`,
/// then panel `p`'s lines; returns the plotting area's pixel ranges.
fn mesh_and_lines<DB: DrawingBackend, X: Ranged<ValueType = f64> + ValueFormatter<f64>>(
    mut chart: ChartContext<'_, DB, Cartesian2d<X, plotters::coord::types::RangedCoordf64>>,
    p: &Panel,
    (x_label, y_label, size): (&str, &str, f64),
    x_fmt: &dyn Fn(&f64) -> String,
) -> Result<(Range<i32>, Range<i32>)> {
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_labels(6)
        .x_label_formatter(x_fmt)
        .y_label_formatter(&|v: &f64| tick(*v))
        .label_style((FAMILY, 12))
        .axis_desc_style((FAMILY, size))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(draw_err)?;
    lines_on(&mut chart, p)?;
    Ok(chart.plotting_area().get_pixel_range())
}

/// The bands, then the lines with their points, of panel `p`.
fn lines_on<DB: DrawingBackend, X: Ranged<ValueType = f64>>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, plotters::coord::types::RangedCoordf64>>,
    p: &Panel,
) -> Result<()> {
    for l in &p.lines {
        if let [(x, m, sd)] = l.points[..] {
            // a band needs two points: a lone point's spread is an error bar
            if sd > 0.0 {
                let bar = PathElement::new(vec![(x, m - sd), (x, m + sd)], colour(l.colour).stroke_width(2));
                chart.draw_series(std::iter::once(bar)).map_err(draw_err)?;
            }
        } else if l.points.iter().any(|q| q.2 > 0.0) {
            let mut poly: Vec<(f64, f64)> = l.points.iter().map(|q| (q.0, q.1 + q.2)).collect();
            poly.extend(l.points.iter().rev().map(|q| (q.0, q.1 - q.2)));
            chart.draw_series(std::iter::once(Polygon::new(poly, colour(l.colour).mix(0.16).filled()))).map_err(draw_err)?;
        }
    }
    for l in &p.lines {
        let c = colour(l.colour);
        let pts = l.points.iter().map(|q| (q.0, q.1));
        if dashed(l.colour) {
            chart.draw_series(DashedLineSeries::new(pts, 8, 5, c.stroke_width(2))).map_err(draw_err)?;
        } else {
            chart.draw_series(LineSeries::new(pts, c.stroke_width(2))).map_err(draw_err)?;
        }
        chart.draw_series(l.points.iter().map(|q| Circle::new((q.0, q.1), 3, c.filled()))).map_err(draw_err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fifteen() -> Vec<(String, String)> {
        // (augmenter, label): three baselines and four augmenters of three settings each
        let mut v: Vec<(String, String)> = (0..3).map(|s| ("none".to_string(), format!("td3bc none dropout={s}"))).collect();
        for a in ["gaussian", "adversarial", "uada", "uada-T"] {
            for k in 0..3 {
                v.push((a.to_string(), format!("td3bc {a} setting={k}e-3")));
            }
        }
        v
    }

    #[test]
    fn facets_hold_at_most_six_lines_each_with_the_baselines_in_every_panel() {
        let items = fifteen();
        let panels = facet(&items, |x| x.0.clone(), |x| x.0 == "none");
        assert_eq!(panels.len(), 4);
        for (name, members) in &panels {
            assert!(members.len() <= MAX_LINES, "{name}: {members:?}");
            assert!([0, 1, 2].iter().all(|b| members.contains(b)), "baselines in {name}");
            assert!(members[3..].iter().all(|&i| items[i].0 == *name));
        }
        // a group larger than a panel is split
        let many: Vec<(String, String)> = (0..9).map(|k| ("uada".to_string(), k.to_string())).collect();
        let p = facet(&many, |x| x.0.clone(), |_| false);
        assert_eq!(p.iter().map(|(n, m)| (n.as_str(), m.len())).collect::<Vec<_>>(), vec![("uada (1/2)", 6), ("uada (2/2)", 3)]);
        // seven baselines alone are not cut to fit: they are a group of their own
        let base: Vec<(String, String)> = (0..7).map(|k| ("none".to_string(), k.to_string())).collect();
        let p = facet(&base, |x| x.0.clone(), |x| x.0 == "none");
        assert_eq!(p.iter().map(|(_, m)| m.len()).sum::<usize>(), 7);
        // six or fewer: one panel
        assert_eq!(facet(&items[..6], |x| x.0.clone(), |x| x.0 == "none").len(), 1);
    }

    #[test]
    fn a_fifteen_series_figure_keeps_its_legend_off_the_data_and_its_text_inside() {
        let items = fifteen();
        let groups = facet(&items, |x| x.0.clone(), |x| x.0 == "none");
        let panels = groups
            .iter()
            .map(|(g, members)| Panel {
                title: format!("{g} against no augmentation"),
                lines: members
                    .iter()
                    .map(|&i| Line {
                        label: items[i].1.clone(),
                        colour: i,
                        points: (0..6).map(|s| (s as f64 * 1e4, (i * 3 + s) as f64, 1.5)).collect(),
                    })
                    .collect(),
            })
            .collect();
        let f = Facets {
            title: "hopper-medium-v0: normalised score (0 = random, 100 = expert), mean ± std over 3 seeds".into(),
            x_label: "learner step (updates)".into(),
            y_label: "normalised score (0 = random, 100 = expert)".into(),
            x_log: false,
            panels,
        };
        let dir = std::env::temp_dir().join(format!("uada-facets-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in ["f.png", "f.svg"] {
            let layout = facet_chart(&dir.join(name), &f).unwrap();
            let (w, h) = layout.size;
            assert_eq!(layout.plots.len(), 4);
            for p in &layout.plots {
                assert!(!overlaps(*p, layout.legend), "{name}: legend {:?} over plot {p:?}", layout.legend);
            }
            // every legend label once, each text inside the image and off the data
            let legend_texts = layout.texts.iter().filter(|(_, r)| overlaps(*r, layout.legend)).count();
            assert_eq!(legend_texts, 15, "{name}");
            for (t, r) in &layout.texts {
                assert!(r.0 >= 0 && r.1 >= 0 && r.2 <= w as i32 && r.3 <= h as i32, "{name}: {t:?} at {r:?} outside {w}×{h}");
                for p in &layout.plots {
                    assert!(!overlaps(*r, *p), "{name}: {t:?} at {r:?} over the data area {p:?}");
                }
            }
            // the long y label was fitted, not cut by the image edge
            assert!(layout.texts.iter().any(|(t, _)| t.starts_with("normalised score")));
        }
        let bytes = std::fs::read(dir.join("f.png")).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert_eq!(u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]), 900, "two panels a row of 450 px");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_log_axis_is_ticked_in_the_values_units() {
        let f = Facets {
            title: "sweep".into(),
            x_label: "augment.lambda".into(),
            y_label: "final score".into(),
            x_log: true,
            panels: vec![Panel {
                title: String::new(),
                lines: vec![Line { label: "uada".into(), colour: 0, points: vec![(1e-4, 1.0, 0.1), (1e-3, 2.0, 0.1), (1e-2, 1.5, 0.1)] }],
            }],
        };
        let dir = std::env::temp_dir().join(format!("uada-facets-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        facet_chart(&dir.join("s.svg"), &f).unwrap();
        let svg = std::fs::read_to_string(dir.join("s.svg")).unwrap();
        let texts: Vec<&str> = svg.lines().map(str::trim).collect();
        for decade in ["1e-4", "1e-3", "1e-2"] {
            assert!(texts.contains(&decade), "a tick {decade} in the values' units");
        }
        assert!(!texts.contains(&"-3") && !texts.contains(&"-3.0"), "no log10 ticks");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_log_axis_within_half_a_decade_has_two_labelled_ticks_and_no_point_on_the_frame() {
        let line = |label: &str, colour, x| Line { label: label.into(), colour, points: vec![(x, 19.3, 0.5)] };
        let dir = std::env::temp_dir().join(format!("uada-facets-decade-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // (the two step lengths, the range's ends in log10 or None where padding sets it, the ticks)
        let cases =
            [((5.77e-2, 8.74e-2), (Some(-1.5), Some(-1.0)), ["3.2e-2", "1e-1"]), ((2.0e-2, 1.6e-1), (None, None), ["3.2e-2", "1e-1"])];
        for ((a, b), (lo, hi), ticks) in cases {
            let f = Facets {
                title: "steps".into(),
                x_label: "median step".into(),
                y_label: "final score".into(),
                x_log: true,
                panels: vec![Panel { title: String::new(), lines: vec![line("uada", 0, a), line("s4rl-n", 1, b)] }],
            };
            let (xr, _) = ranges(&f, &f.panels[0]);
            // the ends sit 4% of the width beyond the snapped ends
            let w = (xr.end - xr.start) / 1.08;
            let near = |v: f64, e: f64| (v - e).abs() < 0.04 * w + 1e-6;
            assert!(lo.is_none_or(|e| near(xr.start, e)) && hi.is_none_or(|e| near(xr.end, e)), "{a}, {b}: {xr:?}");
            assert!(xr.start < a.log10() && xr.end > b.log10(), "{a}, {b}: the points inside {xr:?}, off the frame");
            facet_chart(&dir.join("s.svg"), &f).unwrap();
            let svg = std::fs::read_to_string(dir.join("s.svg")).unwrap();
            let texts: Vec<&str> = svg.lines().map(str::trim).collect();
            for t in ticks {
                assert!(texts.contains(&t), "{a}, {b}: a tick {t}");
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
