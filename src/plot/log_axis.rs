//! A log axis ticked at every decade and half decade ([`HalfDecades`]),
//! drawn in `log10` units and labelled in the values' units ([`label`]).
//! plotters' own log axis ticks the decades only, which leaves a range
//! of about one decade with a single labelled tick.

use std::ops::Range;

/// A log axis over a `log10` range, ticked at every decade and half decade in it.
#[derive(Clone)]
pub struct HalfDecades(pub Range<f64>);

impl plotters::coord::ranged1d::Ranged for HalfDecades {
    type FormatOption = plotters::coord::ranged1d::DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let r = &self.0;
        let t = (v - r.start) / (r.end - r.start);
        limit.0 + ((limit.1 - limit.0) as f64 * t).round() as i32
    }

    fn key_points<Hint: plotters::coord::ranged1d::KeyPointHint>(&self, _hint: Hint) -> Vec<f64> {
        let first = (self.0.start * 2.0).ceil() as i64;
        let last = (self.0.end * 2.0).floor() as i64;
        (first..=last).map(|k| k as f64 / 2.0).collect()
    }

    fn range(&self) -> Range<f64> {
        self.0.clone()
    }
}

/// A log axis's tick label, in the values' units: `1e-2` at a decade,
/// `3.2e-2` at a half decade.
pub fn label(v: f64) -> String {
    if (v - v.round()).abs() < 1e-6 {
        format!("{:.0e}", 10f64.powf(v.round()))
    } else {
        format!("{:.1e}", 10f64.powf(v))
    }
}
