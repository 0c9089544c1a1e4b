//! `[augment]` of a pipeline file: the augmenter and its schedule.

use serde::Deserialize;

use super::params::{AugmentParams, Direction, LambdaMode, Method, UncertaintyOf};

/// `[augment]`: the augmenter stage (UADA's Algorithm 1 and the S4RL baselines).
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(default = "default_method")]
    pub method: Method,
    /// `T`, stochastic passes per transition.
    #[serde(default = "default_mc_samples", alias = "T")]
    pub mc_samples: usize,
    #[serde(default = "default_lambda")]
    pub lambda: f64,
    /// `absolute` (Eq. 4 as written) or `relative` (`lambda` is the median
    /// ε wanted): see [`super::params::LambdaMode`].
    #[serde(default)]
    pub lambda_mode: LambdaMode,
    #[serde(default = "default_epsilon_max")]
    pub epsilon_max: f64,
    #[serde(default = "default_var_floor")]
    pub var_floor: f64,
    /// σ² of Eq. 3.
    #[serde(default)]
    pub sigma2: f64,
    #[serde(default = "default_uncertainty_of")]
    pub uncertainty_of: UncertaintyOf,
    #[serde(default = "default_direction")]
    pub direction: Direction,
    #[serde(default = "default_gaussian_std")]
    pub gaussian_std: f64,
    #[serde(default = "default_adversarial_epsilon")]
    pub adversarial_epsilon: f64,
    /// Rows sampled from the store per augmented batch.
    #[serde(default = "default_batch_size")]
    pub batch_size: usize,
    /// One augmented batch per this many learner steps.
    #[serde(default = "one")]
    pub augment_every: u64,
    /// Rows per parallel chunk inside a batch.
    #[serde(default = "default_chunk_rows")]
    pub chunk_rows: usize,
    /// When batches are augmented: `async` (default) or `every_batch`.
    #[serde(default)]
    pub schedule: Schedule,
}

/// When the augmenter runs ([`Config::schedule`]).
///
/// - `async`: the augmenter samples its own batches of `batch_size` rows
///   from the store, one per `augment_every` learner steps at most, on its
///   own threads; when it is slower than the learner, ticks are dropped and
///   the learner never waits.
/// - `every_batch`: the paper's Algorithm 1 (steps 6–8). After each update
///   the learner's own minibatch is augmented with the critics of that
///   update (a snapshot every step, whatever `snapshot_every` says), the new
///   records go into the store for future training, and the learner waits
///   until they are in before its next update. `batch_size` and
///   `augment_every` do not apply; the augmenter runs on the learner's and
///   its own threads together, since the learner is idle meanwhile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    #[default]
    Async,
    EveryBatch,
}

fn default_method() -> Method {
    Method::Uada
}
fn default_mc_samples() -> usize {
    AugmentParams::default().mc_samples
}
fn default_lambda() -> f64 {
    AugmentParams::default().lambda
}
fn default_epsilon_max() -> f64 {
    AugmentParams::default().epsilon_max
}
fn default_var_floor() -> f64 {
    AugmentParams::default().var_floor
}
fn default_uncertainty_of() -> UncertaintyOf {
    UncertaintyOf::Target
}
fn default_direction() -> Direction {
    Direction::Gradient
}
fn default_gaussian_std() -> f64 {
    AugmentParams::default().gaussian_std
}
fn default_adversarial_epsilon() -> f64 {
    AugmentParams::default().adversarial_epsilon
}
fn default_batch_size() -> usize {
    256
}
fn default_chunk_rows() -> usize {
    AugmentParams::default().chunk_rows
}
fn one() -> u64 {
    1
}

impl Default for Config {
    fn default() -> Self {
        toml::from_str("").expect("all augment fields have defaults")
    }
}

impl Config {
    /// The numeric parameters of the augmenter.
    pub fn params(&self) -> AugmentParams {
        AugmentParams {
            method: self.method,
            mc_samples: self.mc_samples,
            lambda: self.lambda,
            lambda_mode: self.lambda_mode,
            epsilon_max: self.epsilon_max,
            var_floor: self.var_floor,
            sigma2: self.sigma2,
            uncertainty_of: self.uncertainty_of,
            direction: self.direction,
            gaussian_std: self.gaussian_std,
            adversarial_epsilon: self.adversarial_epsilon,
            chunk_rows: self.chunk_rows,
        }
    }

    /// Every out-of-range value, each naming its `augment.` key.
    pub fn problems(&self) -> Vec<String> {
        let mut p = self.params().problems("augment");
        if self.batch_size == 0 {
            p.push("augment.batch_size: must be at least 1, got 0".into());
        }
        if self.augment_every == 0 {
            p.push("augment.augment_every: must be at least 1, got 0".into());
        }
        p
    }
}
