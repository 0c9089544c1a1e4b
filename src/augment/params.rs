//! What an augmenter does: the method, the step's direction, how λ is
//! read, and every setting of Eq. 2–4 and the S4RL baselines
//! ([`AugmentParams`]), with their checks.

use super::uncertainty::McSpec;
pub use super::uncertainty::UncertaintyOf;
use crate::data::schema::Origin;

/// Which augmentation a stage applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    None,
    Uada,
    Gaussian,
    Adversarial,
}

impl Method {
    /// The provenance origin of records this method makes.
    pub fn origin(self) -> Origin {
        match self {
            Method::None => Origin::Dataset,
            Method::Uada => Origin::Uada,
            Method::Gaussian => Origin::Gaussian,
            Method::Adversarial => Origin::Adversarial,
        }
    }
}

/// Step direction from the gradient `g`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// `g` itself (the paper's isometrically scaled full gradient).
    Gradient,
    /// `g/‖g‖₂`: ε is a distance.
    L2,
    /// `sign(g)` (FGSM).
    Sign,
}

/// How `lambda` sets UADA's step size ([`AugmentParams::lambda_mode`]).
///
/// Eq. 4's `ε = λ / Var` ties ε to the scale of the TD targets' variance,
/// which differs by orders of magnitude between tasks (Pendulum's targets
/// are in the hundreds, Hopper's in the thousands), so one λ means a
/// different step on every task.
///
/// - `absolute` (default): Eq. 4 as written, `ε = clamp(λ / max(Var, floor), 0, ε_max)`.
/// - `relative`: `lambda` is the median step wanted. On the first batch
///   each critic snapshot augments, the augmenter sets
///   `λ_eff = lambda · median(max(Var, floor))` over that batch, so its
///   median ε is `lambda` (the middle row for odd sizes, the lower of the
///   two middle ε for even sizes; before the `ε_max` clamp), and uses
///   `λ_eff` in Eq. 4 for every batch until the next snapshot. Within a
///   batch ε stays ∝ 1/Var exactly as Eq. 4 says; only its scale adapts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LambdaMode {
    #[default]
    Absolute,
    Relative,
}

/// Numeric settings of an augmenter.
#[derive(Debug, Clone, PartialEq)]
pub struct AugmentParams {
    pub method: Method,
    /// `T`, stochastic passes per transition.
    pub mc_samples: usize,
    pub lambda: f64,
    pub lambda_mode: LambdaMode,
    pub epsilon_max: f64,
    pub var_floor: f64,
    /// Inherent data noise `σ²` of Eq. 3.
    pub sigma2: f64,
    pub uncertainty_of: UncertaintyOf,
    pub direction: Direction,
    /// Gaussian baseline std (normalised units).
    pub gaussian_std: f64,
    /// Adversarial baseline fixed ε.
    pub adversarial_epsilon: f64,
    /// Rows per parallel chunk.
    pub chunk_rows: usize,
}

impl Default for AugmentParams {
    fn default() -> Self {
        AugmentParams {
            method: Method::Uada,
            mc_samples: 100,
            lambda: 1e-4,
            lambda_mode: LambdaMode::Absolute,
            epsilon_max: 1e-3,
            var_floor: 1e-2,
            sigma2: 0.0,
            uncertainty_of: UncertaintyOf::Target,
            direction: Direction::Gradient,
            gaussian_std: 3e-4,
            adversarial_epsilon: 1e-4,
            chunk_rows: 32,
        }
    }
}

impl AugmentParams {
    /// Every out-of-range value, each naming its key.
    pub fn problems(&self, prefix: &str) -> Vec<String> {
        let mut p = Vec::new();
        if self.mc_samples == 0 {
            p.push(format!("{prefix}.mc_samples: must be at least 1, got 0"));
        }
        let checks: [(&str, f64, bool, &str); 6] = [
            ("lambda", self.lambda, self.lambda >= 0.0, "must be ≥ 0"),
            ("epsilon_max", self.epsilon_max, self.epsilon_max >= 0.0, "must be ≥ 0"),
            ("var_floor", self.var_floor, self.var_floor > 0.0, "must be > 0"),
            ("sigma2", self.sigma2, self.sigma2 >= 0.0, "must be ≥ 0"),
            ("gaussian_std", self.gaussian_std, self.gaussian_std >= 0.0, "must be ≥ 0"),
            ("adversarial_epsilon", self.adversarial_epsilon, self.adversarial_epsilon >= 0.0, "must be ≥ 0"),
        ];
        for (key, v, ok, why) in checks {
            if !v.is_finite() || !ok {
                p.push(format!("{prefix}.{key}: {why}, got {v}"));
            }
        }
        if self.chunk_rows == 0 {
            p.push(format!("{prefix}.chunk_rows: must be at least 1, got 0"));
        }
        p
    }

    /// The uncertainty estimate these settings ask for.
    pub fn mc_spec(&self) -> McSpec {
        McSpec { mc_samples: self.mc_samples, sigma2: self.sigma2, of: self.uncertainty_of }
    }

    /// Eq. 4: `clamp(λ / max(Var, var_floor), 0, ε_max)`.
    pub fn epsilon_for(&self, var: f64) -> f64 {
        self.epsilon_with(self.lambda, var)
    }

    /// Eq. 4 with a given `λ`.
    pub fn epsilon_with(&self, lambda: f64, var: f64) -> f64 {
        (lambda / var.max(self.var_floor)).clamp(0.0, self.epsilon_max)
    }

    /// The `λ` that makes the median ε of a batch with these variances
    /// equal `target` ([`LambdaMode::Relative`]): `target` times the
    /// `max(Var, floor)` of the row whose ε is the (lower) median.
    pub fn relative_lambda(&self, target: f64, vars: &[f64]) -> f64 {
        if vars.is_empty() {
            return target;
        }
        let mut v: Vec<f64> = vars.iter().map(|&x| x.max(self.var_floor)).collect();
        // ε ascending is Var descending: the lower median ε is the
        // ((n − 1)/2)-th largest variance.
        v.sort_by(|a, b| b.total_cmp(a));
        target * v[(v.len() - 1) / 2]
    }
}
