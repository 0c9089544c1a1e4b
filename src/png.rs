//! PNG charts without font or image dependencies.
//!
//! A small RGB canvas with lines, shaded polygons, dots and a built-in 5×7
//! pixel font (upper case, digits and the punctuation charts need; lower
//! case is drawn as upper case), encoded as PNG (zlib through `flate2`,
//! CRC-32 computed here). [`band_chart`] draws mean lines with ±spread bands
//! (learning curves over seeds); [`scatter_chart`] draws point clouds with
//! optional log axes (ε against uncertainty).

use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};

/// An RGB colour.
pub type Rgb = [u8; 3];

/// Line colours, in series order.
pub const PALETTE: [Rgb; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// A white canvas of `w × h` pixels.
#[derive(Debug, Clone)]
pub struct Canvas {
    pub w: usize,
    pub h: usize,
    px: Vec<Rgb>,
}

impl Canvas {
    pub fn new(w: usize, h: usize) -> Self {
        Canvas {
            w,
            h,
            px: vec![[255, 255, 255]; w * h],
        }
    }

    /// The colour at `(x, y)`.
    pub fn get(&self, x: usize, y: usize) -> Rgb {
        self.px[y * self.w + x]
    }

    /// Blends `c` over pixel `(x, y)` with opacity `alpha`.
    pub fn blend(&mut self, x: i64, y: i64, c: Rgb, alpha: f32) {
        if x < 0 || y < 0 || x >= self.w as i64 || y >= self.h as i64 {
            return;
        }
        let p = &mut self.px[y as usize * self.w + x as usize];
        for k in 0..3 {
            p[k] = (p[k] as f32 * (1.0 - alpha) + c[k] as f32 * alpha).round() as u8;
        }
    }

    /// A filled axis-aligned rectangle.
    pub fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb) {
        for y in y0.min(y1)..=y0.max(y1) {
            for x in x0.min(x1)..=x0.max(x1) {
                self.blend(x, y, c, 1.0);
            }
        }
    }

    /// A filled disc of radius `r`.
    pub fn dot(&mut self, cx: f64, cy: f64, r: f64, c: Rgb, alpha: f32) {
        let ri = r.ceil() as i64 + 1;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                let (x, y) = (cx.round() as i64 + dx, cy.round() as i64 + dy);
                let d = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
                if d <= r {
                    self.blend(x, y, c, alpha);
                }
            }
        }
    }

    /// A line of the given width (stamped discs along the segment).
    pub fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, width: f64, c: Rgb) {
        let len = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt();
        let steps = (len * 2.0).ceil().max(1.0) as usize;
        let r = (width / 2.0).max(0.5);
        let mut last = (i64::MIN, i64::MIN);
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
            let key = ((x * 2.0).round() as i64, (y * 2.0).round() as i64);
            if key != last {
                let ri = r.ceil() as i64;
                for dy in -ri..=ri {
                    for dx in -ri..=ri {
                        let (px, py) = (x.round() as i64 + dx, y.round() as i64 + dy);
                        if ((px as f64 - x).powi(2) + (py as f64 - y).powi(2)).sqrt() <= r {
                            self.blend(px, py, c, 1.0);
                        }
                    }
                }
                last = key;
            }
        }
    }

    /// Fills a polygon (even-odd rule) with opacity `alpha`.
    pub fn polygon(&mut self, pts: &[(f64, f64)], c: Rgb, alpha: f32) {
        if pts.len() < 3 {
            return;
        }
        let ymin = pts.iter().map(|p| p.1).fold(f64::MAX, f64::min).floor().max(0.0) as i64;
        let ymax = pts.iter().map(|p| p.1).fold(f64::MIN, f64::max).ceil().min(self.h as f64 - 1.0) as i64;
        for y in ymin..=ymax {
            let yc = y as f64 + 0.5;
            let mut xs = Vec::new();
            for i in 0..pts.len() {
                let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
                if (a.1 <= yc && b.1 > yc) || (b.1 <= yc && a.1 > yc) {
                    xs.push(a.0 + (yc - a.1) / (b.1 - a.1) * (b.0 - a.0));
                }
            }
            xs.sort_by(f64::total_cmp);
            for pair in xs.chunks_exact(2) {
                for x in pair[0].round() as i64..pair[1].round() as i64 {
                    self.blend(x, y, c, alpha);
                }
            }
        }
    }

    /// Text with its top-left corner at `(x, y)`, glyphs scaled by `scale`.
    pub fn text(&mut self, x: i64, y: i64, s: &str, scale: i64, c: Rgb) {
        let mut cx = x;
        for ch in s.chars() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        for sy in 0..scale {
                            for sx in 0..scale {
                                self.blend(cx + col * scale + sx, y + row as i64 * scale + sy, c, 1.0);
                            }
                        }
                    }
                }
            }
            cx += 6 * scale;
        }
    }

    /// Text turned 90° counter-clockwise, reading upwards, starting at `(x, y)` (its bottom end).
    pub fn text_vertical(&mut self, x: i64, y: i64, s: &str, scale: i64, c: Rgb) {
        let mut cy = y;
        for ch in s.chars() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        for sy in 0..scale {
                            for sx in 0..scale {
                                self.blend(x + row as i64 * scale + sx, cy - col * scale - sy, c, 1.0);
                            }
                        }
                    }
                }
            }
            cy -= 6 * scale;
        }
    }

    /// The PNG file's bytes (8-bit RGB, no interlace).
    pub fn encode(&self) -> Vec<u8> {
        let mut raw = Vec::with_capacity(self.h * (1 + 3 * self.w));
        for y in 0..self.h {
            raw.push(0); // filter: none
            for x in 0..self.w {
                raw.extend_from_slice(&self.px[y * self.w + x]);
            }
        }
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(&raw).expect("writing to memory");
        let idat = z.finish().expect("writing to memory");
        let mut out = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
        let mut ihdr = Vec::new();
        ihdr.extend_from_slice(&(self.w as u32).to_be_bytes());
        ihdr.extend_from_slice(&(self.h as u32).to_be_bytes());
        ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
        chunk(&mut out, b"IHDR", &ihdr);
        chunk(&mut out, b"IDAT", &idat);
        chunk(&mut out, b"IEND", &[]);
        out
    }

    /// Writes the PNG atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::io::write_atomic(path, &self.encode())
    }
}

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let start = out.len();
    out.extend_from_slice(kind);
    out.extend_from_slice(data);
    let crc = crate::io::crc32(&out[start..]);
    out.extend_from_slice(&crc.to_be_bytes());
}

/// Rows of a 5×7 glyph, bit 4 = leftmost column.
fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_uppercase() {
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1E],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x0A, 0x04, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        ' ' => [0; 7],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        '-' | '−' => [0, 0, 0, 0x1F, 0, 0, 0],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        '±' => [0x04, 0x04, 0x1F, 0x04, 0x04, 0, 0x1F],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '[' => [0x0E, 0x08, 0x08, 0x08, 0x08, 0x08, 0x0E],
        ']' => [0x0E, 0x02, 0x02, 0x02, 0x02, 0x02, 0x0E],
        '/' => [0, 0x01, 0x02, 0x04, 0x08, 0x10, 0],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '_' => [0, 0, 0, 0, 0, 0, 0x1F],
        '^' => [0x04, 0x0A, 0x11, 0, 0, 0, 0],
        '\'' => [0x04, 0x04, 0x08, 0, 0, 0, 0],
        'Ε' | 'ε' => [0, 0, 0x0F, 0x10, 0x0E, 0x10, 0x0F],
        _ => [0x0E, 0x11, 0x01, 0x02, 0x04, 0, 0x04],
    }
}

/// Axis mapping, optionally logarithmic (base 10).
#[derive(Debug, Clone, Copy)]
struct Axis {
    lo: f64,
    hi: f64,
    log: bool,
}

impl Axis {
    fn fit(vals: impl Iterator<Item = f64>, log: bool) -> Axis {
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for v in vals {
            let v = if log { v.max(1e-300).log10() } else { v };
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        if lo > hi {
            (lo, hi) = (0.0, 1.0);
        }
        if hi - lo < 1e-12 {
            lo -= 0.5;
            hi += 0.5;
        }
        let pad = (hi - lo) * 0.04;
        Axis {
            lo: lo - pad,
            hi: hi + pad,
            log,
        }
    }

    fn t(&self, v: f64) -> f64 {
        let v = if self.log { v.max(1e-300).log10() } else { v };
        (v - self.lo) / (self.hi - self.lo)
    }

    /// Tick positions (in data units) with labels.
    fn ticks(&self) -> Vec<(f64, String)> {
        if self.log {
            let (a, b) = (self.lo.ceil() as i64, self.hi.floor() as i64);
            if b - a < 2 {
                // a narrow range: 1, 2 and 5 of each decade
                let mut out = Vec::new();
                for e in (self.lo.floor() as i64)..=(self.hi.ceil() as i64) {
                    for m in [1.0, 2.0, 5.0] {
                        let v = m * 10f64.powi(e as i32);
                        if (self.lo..=self.hi).contains(&v.log10()) {
                            out.push((v, format!("{m:.0}E{e}")));
                        }
                    }
                }
                return out;
            }
            let stride = ((b - a) / 6).max(1);
            return (a..=b)
                .step_by(stride as usize)
                .map(|e| (10f64.powi(e as i32), format!("1E{e}")))
                .collect();
        }
        let span = self.hi - self.lo;
        let raw = span / 6.0;
        let mag = 10f64.powf(raw.log10().floor());
        let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| span / s <= 7.0).unwrap_or(10.0 * mag);
        let mut v = (self.lo / step).ceil() * step;
        let mut out = Vec::new();
        while v <= self.hi + 1e-9 * step {
            if v.abs() < 1e-9 * step {
                v = 0.0;
            }
            let label = if step >= 1.0 && v.abs() < 1e15 {
                format!("{v:.0}")
            } else {
                let decimals = (-step.log10().floor()).max(0.0) as usize;
                format!("{v:.decimals$}")
            };
            out.push((v, label));
            v += step;
        }
        out
    }
}

struct Frame {
    canvas: Canvas,
    x: Axis,
    y: Axis,
    left: f64,
    right: f64,
    top: f64,
    bottom: f64,
}

impl Frame {
    fn new(title: &str, x_label: &str, y_label: &str, x: Axis, y: Axis) -> Frame {
        let (w, h) = (900usize, 560usize);
        let mut f = Frame {
            canvas: Canvas::new(w, h),
            x,
            y,
            left: 90.0,
            right: w as f64 - 230.0,
            top: 50.0,
            bottom: h as f64 - 60.0,
        };
        let grey = [200, 200, 200];
        let ink = [40, 40, 40];
        for (v, label) in f.x.ticks() {
            let px = f.px(v);
            f.canvas.line(px, f.top, px, f.bottom, 1.0, grey);
            let lw = label.chars().count() as i64 * 12;
            f.canvas.text(px as i64 - lw / 2, f.bottom as i64 + 8, &label, 2, ink);
        }
        for (v, label) in f.y.ticks() {
            let py = f.py(v);
            f.canvas.line(f.left, py, f.right, py, 1.0, grey);
            let lw = label.chars().count() as i64 * 12;
            f.canvas.text(f.left as i64 - 8 - lw, py as i64 - 7, &label, 2, ink);
        }
        f.canvas.line(f.left, f.bottom, f.right, f.bottom, 2.0, ink);
        f.canvas.line(f.left, f.top, f.left, f.bottom, 2.0, ink);
        f.canvas.text(f.left as i64, 14, title, 2, ink);
        let xl = x_label.chars().count() as i64 * 12;
        f.canvas.text(((f.left + f.right) / 2.0) as i64 - xl / 2, h as i64 - 26, x_label, 2, ink);
        let yl = y_label.chars().count() as i64 * 12;
        f.canvas.text_vertical(8, ((f.top + f.bottom) / 2.0) as i64 + yl / 2, y_label, 2, ink);
        f
    }

    fn px(&self, v: f64) -> f64 {
        self.left + self.x.t(v) * (self.right - self.left)
    }

    fn py(&self, v: f64) -> f64 {
        self.bottom - self.y.t(v) * (self.bottom - self.top)
    }

    fn legend(&mut self, names: &[&str]) {
        let x = self.right as i64 + 16;
        for (i, name) in names.iter().enumerate() {
            let y = self.top as i64 + 4 + i as i64 * 22;
            let c = PALETTE[i % PALETTE.len()];
            self.canvas.rect(x, y + 3, x + 16, y + 9, c);
            let short: String = name.chars().take(16).collect();
            self.canvas.text(x + 22, y, &short, 2, [40, 40, 40]);
        }
    }
}

/// A `(x, mean, spread)` series.
pub type BandSeries<'a> = (&'a str, Vec<(f64, f64, f64)>);

/// Lines of means with shaded `mean ± spread` bands.
pub fn band_chart(title: &str, x_label: &str, y_label: &str, series: &[BandSeries<'_>]) -> Canvas {
    let xs = series.iter().flat_map(|(_, s)| s.iter().map(|p| p.0));
    let ys = series.iter().flat_map(|(_, s)| s.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2]));
    let mut f = Frame::new(title, x_label, y_label, Axis::fit(xs, false), Axis::fit(ys, false));
    for (i, (_, pts)) in series.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        if pts.iter().any(|p| p.2 > 0.0) {
            let mut poly: Vec<(f64, f64)> = pts.iter().map(|p| (f.px(p.0), f.py(p.1 + p.2))).collect();
            poly.extend(pts.iter().rev().map(|p| (f.px(p.0), f.py(p.1 - p.2))));
            f.canvas.polygon(&poly, c, 0.18);
        }
    }
    for (i, (_, pts)) in series.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        for w in pts.windows(2) {
            f.canvas.line(f.px(w[0].0), f.py(w[0].1), f.px(w[1].0), f.py(w[1].1), 2.5, c);
        }
        for p in pts {
            f.canvas.dot(f.px(p.0), f.py(p.1), 3.0, c, 1.0);
        }
    }
    let names: Vec<&str> = series.iter().map(|s| s.0).collect();
    f.legend(&names);
    f.canvas
}

/// Point clouds, one colour per series; `log_x`/`log_y` use base-10 axes
/// (non-positive values are left out of a log axis).
pub fn scatter_chart(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    log_x: bool,
    log_y: bool,
) -> Canvas {
    let ok = |v: f64, log: bool| v.is_finite() && (!log || v > 0.0);
    let xs = series.iter().flat_map(|(_, s)| s.iter().filter(|p| ok(p.0, log_x) && ok(p.1, log_y)).map(|p| p.0));
    let ys = series.iter().flat_map(|(_, s)| s.iter().filter(|p| ok(p.0, log_x) && ok(p.1, log_y)).map(|p| p.1));
    let mut f = Frame::new(title, x_label, y_label, Axis::fit(xs, log_x), Axis::fit(ys, log_y));
    for (i, (_, pts)) in series.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        for p in pts.iter().filter(|p| ok(p.0, log_x) && ok(p.1, log_y)) {
            f.canvas.dot(f.px(p.0), f.py(p.1), 2.0, c, 0.35);
        }
    }
    let names: Vec<&str> = series.iter().map(|s| s.0).collect();
    f.legend(&names);
    f.canvas
}

/// Reads back the size and pixel-data checksum of a PNG written by [`Canvas::encode`]
/// (a format check for tests and users): `(width, height)`.
pub fn png_size(bytes: &[u8]) -> Result<(u32, u32)> {
    if bytes.len() < 33 || &bytes[..8] != b"\x89PNG\r\n\x1a\n" || &bytes[12..16] != b"IHDR" {
        return Err(Error::Other("not a PNG file".into()));
    }
    let crc = u32::from_be_bytes([bytes[29], bytes[30], bytes[31], bytes[32]]);
    if crc != crate::io::crc32(&bytes[12..29]) {
        return Err(Error::Other("PNG IHDR checksum mismatch".into()));
    }
    let w = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
    let h = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
    Ok((w, h))
}
