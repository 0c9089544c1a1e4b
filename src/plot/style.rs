//! What every chart shares: the embedded font, the size, the palette, the
//! canvas (PNG or SVG by extension, written atomically), axis-range and
//! tick helpers, and text measured to fit.

use std::ops::Range;
use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::{Error, Result};

/// The embedded font (DejaVu Sans, Bitstream Vera licence).
pub(super) static FONT: &[u8] = include_bytes!("fonts/DejaVuSans.ttf");
pub(super) const FAMILY: &str = "sans-serif";

/// Width and height of every chart, in pixels.
pub const SIZE: (u32, u32) = (900, 560);

/// Series colours (colour-blind safe, Okabe–Ito).
pub(super) const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(120, 120, 120),
    RGBColor(240, 228, 66),
];

pub(super) fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

pub(super) fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        if plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_err() {
            panic!("the embedded DejaVu Sans font does not parse");
        }
    });
}

pub(super) fn draw_err(e: impl std::fmt::Display) -> Error {
    Error::Other(format!("drawing a chart: {e}"))
}

/// Draws on a PNG or SVG canvas of [`SIZE`] by `path`'s extension and
/// writes the file atomically.
pub(super) fn render(
    path: &Path,
    draw: impl FnOnce(DrawingArea<BitMapBackend<'_>, Shift>) -> Result<()>,
    draw_svg: impl FnOnce(DrawingArea<SVGBackend<'_>, Shift>) -> Result<()>,
) -> Result<()> {
    render_sized(path, SIZE, draw, draw_svg)
}

/// [`render`] on a canvas of `(w, h)` pixels.
pub(super) fn render_sized(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(DrawingArea<BitMapBackend<'_>, Shift>) -> Result<()>,
    draw_svg: impl FnOnce(DrawingArea<SVGBackend<'_>, Shift>) -> Result<()>,
) -> Result<()> {
    register_font();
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

pub(super) fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>> {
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

/// A padded range covering `values` (a unit range around a single value).
pub(super) fn fit(values: impl Iterator<Item = f64>) -> Range<f64> {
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

/// A tick label on a fractional axis: three decimals at most, trailing
/// zeros dropped (a tick at -1.4 reads `-1.4`, not the float's
/// `-1.4000000000000001`); magnitudes below 0.01 in scientific notation,
/// below 1e-12 as 0.
pub(super) fn tick(v: f64) -> String {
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

/// Whether series `i` is drawn dashed: the colours repeat after the palette.
pub(super) fn dashed(i: usize) -> bool {
    i >= PALETTE.len()
}

/// A text's size in `size`-pixel DejaVu Sans.
pub(super) fn text_size<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, text: &str, size: f64) -> (u32, u32) {
    area.estimate_text_size(text, &TextStyle::from((FAMILY, size).into_font()))
        .unwrap_or((text.chars().count() as u32 * size as u32 / 2, size as u32))
}

/// The largest size from `size` down to 10 px at which `text` fits in
/// `room` pixels, and the text (shortened with `…` when even 10 px is too wide).
pub(super) fn fitted<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, text: &str, size: f64, room: u32) -> (String, f64) {
    let mut s = size;
    while s > 10.0 && text_size(area, text, s).0 > room {
        s -= 1.0;
    }
    let mut t = text.to_string();
    while text_size(area, &t, s).0 > room && t.chars().count() > 2 {
        t.pop();
        t.pop();
        t.push('…');
    }
    (t, s)
}
