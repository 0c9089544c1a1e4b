//! The state normaliser: per-dimension mean and std of the originals' states.

use crate::data::schema::Transitions;

/// Per-dimension state normalisation from the originals (TD3+BC style).
#[derive(Debug, Clone, PartialEq)]
pub struct Normalizer {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

/// Lower bound on a dimension's std.
pub const STD_FLOOR: f32 = 1e-3;

impl Normalizer {
    /// Mean and std (floored at [`STD_FLOOR`]) of `obs` over the rows of `t`.
    pub fn fit(t: &Transitions) -> Self {
        let d = t.obs_dim;
        let n = t.len().max(1) as f64;
        let mut mean = vec![0f64; d];
        for i in 0..t.len() {
            for (k, v) in t.obs_row(i).iter().enumerate() {
                mean[k] += *v as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0f64; d];
        for i in 0..t.len() {
            for (k, v) in t.obs_row(i).iter().enumerate() {
                var[k] += (*v as f64 - mean[k]).powi(2);
            }
        }
        Normalizer {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std: var.iter().map(|&v| ((v / n).sqrt() as f32).max(STD_FLOOR)).collect(),
        }
    }

    /// Identity normalisation.
    pub fn identity(dim: usize) -> Self {
        Normalizer { mean: vec![0.0; dim], std: vec![1.0; dim] }
    }

    /// `‖(a − b)/std‖₂`: the distance of two raw states in normalised units.
    pub fn distance(&self, a: &[f32], b: &[f32]) -> f64 {
        a.iter().zip(b).zip(&self.std).map(|((x, y), s)| ((x - y) as f64 / *s as f64).powi(2)).sum::<f64>().sqrt()
    }

    /// Normalises rows in place (`(x − mean)/std`).
    pub fn normalize(&self, rows: &mut [f32]) {
        let d = self.mean.len();
        for (k, v) in rows.iter_mut().enumerate() {
            let j = k % d;
            *v = (*v - self.mean[j]) / self.std[j];
        }
    }

    /// Maps normalised rows back to raw units in place.
    pub fn denormalize(&self, rows: &mut [f32]) {
        let d = self.mean.len();
        for (k, v) in rows.iter_mut().enumerate() {
            let j = k % d;
            *v = *v * self.std[j] + self.mean[j];
        }
    }
}
