//! Small SVG plots written beside a run's numbers.
//!
//! Hand-written SVG keeps plotting free of font and image dependencies; any
//! browser or image viewer shows the files.

use std::fmt::Write;
use std::path::Path;

use crate::error::Result;
use crate::pipeline::RunSummary;

/// A line chart of `(x, y)` series with axes, ticks and a legend.
pub fn line_chart(title: &str, x_label: &str, y_label: &str, series: &[(&str, Vec<(f64, f64)>)]) -> String {
    let banded: Vec<(&str, Vec<(f64, f64, f64)>)> = series
        .iter()
        .map(|(n, pts)| (*n, pts.iter().map(|&(x, y)| (x, y, 0.0)).collect()))
        .collect();
    band_chart(title, x_label, y_label, &banded)
}

/// A line chart of `(x, mean, spread)` series: each line is drawn with a
/// shaded band `mean ± spread` (e.g. the std over seeds).
pub fn band_chart(title: &str, x_label: &str, y_label: &str, series: &[(&str, Vec<(f64, f64, f64)>)]) -> String {
    let (w, h) = (720.0, 420.0);
    let (ml, mr, mt, mb) = (70.0, 20.0, 40.0, 50.0);
    let pts = series.iter().flat_map(|(_, s)| s.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y, d) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y - d);
        y1 = y1.max(y + d);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 - x0 < 1e-12 {
        x1 = x0 + 1.0;
    }
    if y1 - y0 < 1e-12 {
        y0 -= 1.0;
        y1 += 1.0;
    }
    let pad = (y1 - y0) * 0.05;
    let (y0, y1) = (y0 - pad, y1 + pad);
    let sx = |x: f64| ml + (x - x0) / (x1 - x0) * (w - ml - mr);
    let sy = |y: f64| h - mb - (y - y0) / (y1 - y0) * (h - mt - mb);
    let mut s = String::new();
    let _ = writeln!(s, r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#);
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(s, r#"<text x="{}" y="22" text-anchor="middle" font-size="15">{}</text>"#, w / 2.0, esc(title));
    let _ = writeln!(s, r#"<line x1="{ml}" y1="{}" x2="{}" y2="{}" stroke="black"/>"#, h - mb, w - mr, h - mb);
    let _ = writeln!(s, r#"<line x1="{ml}" y1="{mt}" x2="{ml}" y2="{}" stroke="black"/>"#, h - mb);
    for k in 0..=5 {
        let fx = x0 + (x1 - x0) * k as f64 / 5.0;
        let fy = y0 + (y1 - y0) * k as f64 / 5.0;
        let _ = writeln!(s, r#"<text x="{:.1}" y="{}" text-anchor="middle">{}</text>"#, sx(fx), h - mb + 18.0, fmt(fx));
        let _ = writeln!(s, r#"<text x="{}" y="{:.1}" text-anchor="end">{}</text>"#, ml - 6.0, sy(fy) + 4.0, fmt(fy));
        let _ = writeln!(s, r##"<line x1="{ml}" y1="{0:.1}" x2="{1}" y2="{0:.1}" stroke="#ddd"/>"##, sy(fy), w - mr);
    }
    let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#, (ml + w - mr) / 2.0, h - 10.0, esc(x_label));
    let _ = writeln!(s, r#"<text x="16" y="{}" text-anchor="middle" transform="rotate(-90 16 {})">{}</text>"#, (mt + h - mb) / 2.0, (mt + h - mb) / 2.0, esc(y_label));
    let colors = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b"];
    for (i, (name, pts)) in series.iter().enumerate() {
        let c = colors[i % colors.len()];
        if pts.iter().any(|p| p.2 > 0.0) {
            let upper = pts.iter().map(|&(x, y, d)| format!("{:.1},{:.1}", sx(x), sy(y + d)));
            let lower = pts.iter().rev().map(|&(x, y, d)| format!("{:.1},{:.1}", sx(x), sy(y - d)));
            let ring: Vec<String> = upper.chain(lower).collect();
            let _ = writeln!(s, r#"<polygon fill="{c}" fill-opacity="0.18" stroke="none" points="{}"/>"#, ring.join(" "));
        }
        let path: Vec<String> = pts.iter().map(|&(x, y, _)| format!("{:.1},{:.1}", sx(x), sy(y))).collect();
        let _ = writeln!(s, r#"<polyline fill="none" stroke="{c}" stroke-width="2" points="{}"/>"#, path.join(" "));
        for &(x, y, _) in pts {
            let _ = writeln!(s, r#"<circle cx="{:.1}" cy="{:.1}" r="3" fill="{c}"/>"#, sx(x), sy(y));
        }
        let ly = mt + 8.0 + 16.0 * i as f64;
        let _ = writeln!(s, r#"<rect x="{}" y="{}" width="12" height="3" fill="{c}"/><text x="{}" y="{}">{}</text>"#, ml + 10.0, ly, ml + 28.0, ly + 5.0, esc(name));
    }
    s.push_str("</svg>\n");
    s
}

fn fmt(v: f64) -> String {
    if v.abs() >= 1000.0 {
        format!("{v:.0}")
    } else if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn esc(t: &str) -> String {
    t.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// Normalised score (or return, when no reference scores) against learner step.
pub fn write_learning_curve(path: &Path, summary: &RunSummary) -> Result<()> {
    let scored = summary.evals.iter().all(|p| p.normalized_score.is_some());
    let pts: Vec<(f64, f64)> = summary
        .evals
        .iter()
        .map(|p| (p.step as f64, if scored { p.normalized_score.unwrap_or(0.0) } else { p.mean_return }))
        .collect();
    let label = format!("{} ({:?}, seed {})", summary.name, summary.method, summary.seed).to_lowercase();
    let svg = line_chart(
        &format!("Learning curve: {}", summary.name),
        "learner step",
        if scored { "normalised score" } else { "mean return" },
        &[(label.as_str(), pts)],
    );
    crate::io::write_atomic(path, svg.as_bytes())
}
