//! UWAC's loss weighting (Wu et al. 2021), shared by every learner:
//! `w = clamp(β / Var, 0, w_max)` with `Var` the MC-dropout variance of the
//! TD target (Eq. 3, [`crate::augment::uncertainty`]) over the batch.

use crate::augment::uncertainty::{uncertainty, McSpec, TdRows};
use crate::nn::MaskRng;
use crate::replay::Batch;

use super::config::Config;
use super::snapshot::CriticSnapshot;

/// UWAC's weighting: `T` passes of the TD target and the clamp of `β / Var`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UwacSpec {
    pub mc_samples: usize,
    pub beta: f64,
    pub w_max: f64,
}

/// The shared keys' defaults: 10 passes, β = 1, `w_max` = 1.5.
impl Default for UwacSpec {
    fn default() -> Self {
        UwacSpec { mc_samples: 10, beta: 1.0, w_max: 1.5 }
    }
}

impl UwacSpec {
    /// The `[learner]` table's UWAC keys (`uwac_mc_samples`, `uwac_beta`,
    /// `uwac_w_max`); `None` unless `uncertainty_weighting` is on.
    pub fn from_config(cfg: &Config) -> Option<UwacSpec> {
        cfg.uncertainty_weighting.then_some(UwacSpec { mc_samples: cfg.uwac_mc_samples, beta: cfg.uwac_beta, w_max: cfg.uwac_w_max })
    }
}

/// A learner's UWAC weights for batch `b`: `None` when weighting is off
/// (`spec` or `snap` is `None`), else the weights from the snapshot the
/// learner made of itself (critics and TD-target policy as it publishes
/// them, identity normaliser: the batch is normalised already).
pub fn weights(snap: Option<CriticSnapshot>, b: &Batch, spec: Option<&UwacSpec>, rng: &mut MaskRng) -> Option<Vec<f32>> {
    snap.zip(spec).map(|(snap, spec)| uwac_weights_and_vars(&snap, b, spec, rng).0)
}

/// UWAC weights `clamp(β / Var, 0, w_max)` for a batch, with `Var` the
/// MC-dropout variance of the TD target of `snap` (its normaliser is not
/// used: the batch's states are normalised already).
pub fn uwac_weights(snap: &CriticSnapshot, b: &Batch, spec: &UwacSpec, rng: &mut MaskRng) -> Vec<f32> {
    uwac_weights_and_vars(snap, b, spec, rng).0
}

/// [`uwac_weights`] and the variances they came from.
pub fn uwac_weights_and_vars(snap: &CriticSnapshot, b: &Batch, spec: &UwacSpec, rng: &mut MaskRng) -> (Vec<f32>, Vec<f64>) {
    let vars = uncertainty(snap, &McSpec::target(spec.mc_samples), TdRows::of(b), rng);
    let w = vars.iter().map(|&v| uwac_weight(v, spec.beta, spec.w_max) as f32).collect();
    (w, vars)
}

/// UWAC weight `clamp(β / Var, 0, w_max)`.
pub fn uwac_weight(var: f64, beta: f64, w_max: f64) -> f64 {
    if var <= 0.0 {
        w_max
    } else {
        (beta / var).clamp(0.0, w_max)
    }
}
