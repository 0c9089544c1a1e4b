//! `[learner]` of a pipeline file: which learner, and its hyperparameters.

use serde::Deserialize;

use crate::nn::Activation;

pub use super::algo::Algo;

/// `[learner]`: which learner and its hyperparameters (CORL's settings by default).
///
/// Keys shared by all learners come first. `actor_lr`, `critic_lr` and
/// `hidden` default per learner: TD3+BC 3e-4/3e-4, 256-256 (CORL); CQL
/// 1e-4/3e-4, 256-256-256 (CORL); BCQ 1e-3/1e-3, 400-300 (Fujimoto et al.);
/// BEAR 1e-4/3e-4, 400-300 (Kumar et al.); IQL 3e-4/3e-4, 256-256 (CORL);
/// ReBRAC 1e-3/1e-3, 256-256-256 (Tarasov et al.). `batch_size` defaults
/// the same way.
/// The fields here are the shared keys ([`SHARED_KEYS`]); those that only
/// some learners read ([`RESTRICTED_KEYS`], each learner's
/// [`super::core::Define::READS`]) and every learner's own keys (in
/// [`Config::own`]) are refused by name for a learner that does not read
/// them ([`key_problems`]): they would have no effect.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(default)]
pub struct Config {
    pub algo: Algo,
    /// Learner updates in the run.
    pub steps: u64,
    /// Rows per learner batch (default per learner: 1024 for ReBRAC, as
    /// its authors train it, 256 for the others).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub batch_size: Option<usize>,
    /// Publish a critic snapshot to the augmenter every this many steps.
    pub snapshot_every: u64,
    /// Write a `train` line to metrics.jsonl every this many steps.
    pub log_every: u64,
    pub gamma: f64,
    pub tau: f64,
    /// TD3's target smoothing noise (share of the action bound), and its
    /// clip, for the learners with a delayed deterministic actor.
    pub policy_noise: f64,
    pub noise_clip: f64,
    /// Critic updates per actor and target update.
    pub policy_delay: u64,
    /// Actor / policy learning rate (default per learner).
    pub actor_lr: Option<f64>,
    /// Critic learning rate (default per learner).
    pub critic_lr: Option<f64>,
    /// Hidden widths of actor and critics (default per learner).
    pub hidden: Option<Vec<usize>>,
    pub activation: Activation,
    /// MC-dropout rate of the critics. Unset: in a pipeline, 0.1 when
    /// something needs MC dropout (the UADA augmenter, UWAC weighting) and
    /// 0 otherwise, as the baselines' authors train them
    /// ([`Config::resolve_dropout`]); on its own, 0.1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dropout: Option<f64>,
    pub dropout_on_input: bool,
    /// UWAC: weight losses by `clamp(β / Var, 0, w_max)`.
    pub uncertainty_weighting: bool,
    pub uwac_beta: f64,
    pub uwac_w_max: f64,
    pub uwac_mc_samples: usize,

    // Shared by BCQ and BEAR (their behaviour VAE)
    /// Hidden widths of the behaviour VAE.
    pub vae_hidden: Vec<usize>,
    pub vae_lr: f64,
    /// VAE latent width (default 2·act_dim).
    pub latent_dim: Option<usize>,
    /// λ of the soft clipped double-Q target `λ min + (1 − λ) max`.
    pub target_lambda: f64,
    /// Sampled next actions in the target (and MMD samples for BEAR).
    pub n_samples: usize,
    /// Every other key: the learner's own ([`super::keys::OwnKeys`]),
    /// each parsed and checked by the learner that reads it.
    #[serde(flatten)]
    pub own: toml::Table,
}

/// The critics' dropout where nothing decided it.
pub const MC_DROPOUT: f64 = 0.1;

impl Config {
    /// The critics' dropout in force: as set, or [`MC_DROPOUT`].
    pub fn dropout(&self) -> f64 {
        self.dropout.unwrap_or(MC_DROPOUT)
    }

    /// Fills an unset `dropout`: [`MC_DROPOUT`] when MC dropout is needed
    /// (`mc_needed`: the UADA augmenter) or UWAC weighting is on, else 0.
    pub fn resolve_dropout(&mut self, mc_needed: bool) {
        if self.dropout.is_none() {
            self.dropout = Some(if mc_needed || self.uncertainty_weighting { MC_DROPOUT } else { 0.0 });
        }
    }

    /// `(actor_lr, critic_lr, hidden)` as set, each falling back to the
    /// given learner default.
    pub fn shared_or(&self, actor_lr: f64, critic_lr: f64, hidden: Vec<usize>) -> (f64, f64, Vec<usize>) {
        (self.actor_lr.unwrap_or(actor_lr), self.critic_lr.unwrap_or(critic_lr), self.hidden.clone().unwrap_or(hidden))
    }
}

/// The keys that are fields of [`Config`] (a test checks the list against
/// the struct): every learner reads them, except [`RESTRICTED_KEYS`].
pub const SHARED_KEYS: &[&str] = &[
    "algo",
    "steps",
    "batch_size",
    "snapshot_every",
    "log_every",
    "gamma",
    "tau",
    "policy_noise",
    "noise_clip",
    "policy_delay",
    "actor_lr",
    "critic_lr",
    "hidden",
    "activation",
    "dropout",
    "dropout_on_input",
    "uncertainty_weighting",
    "uwac_beta",
    "uwac_w_max",
    "uwac_mc_samples",
    "vae_hidden",
    "vae_lr",
    "latent_dim",
    "target_lambda",
    "n_samples",
];

/// The delayed, smoothed actor step's keys (TD3's), shared by the
/// learners that name them in their `READS`.
pub const DELAYED_ACTOR_KEYS: &[&str] = &["policy_noise", "noise_clip", "policy_delay"];

/// The behaviour VAE's keys, shared by the learners that train one.
pub const VAE_KEYS: &[&str] = &["vae_hidden", "vae_lr", "latent_dim", "target_lambda", "n_samples"];

/// The shared keys only the learners that name them in
/// [`super::core::Define::READS`] read: TD3's delayed, smoothed actor step
/// and the behaviour VAE's settings.
pub const RESTRICTED_KEYS: &[&str] =
    &["policy_noise", "noise_clip", "policy_delay", "vae_hidden", "vae_lr", "latent_dim", "target_lambda", "n_samples"];

/// Adds `learner.KEY: WHY, got V` when `v` is not finite or not `ok`.
pub(crate) fn check_value(p: &mut Vec<String>, key: &str, v: f64, ok: bool, why: &str) {
    if !v.is_finite() || !ok {
        p.push(format!("learner.{key}: {why}, got {v}"));
    }
}

/// Adds `learner.KEY: must be at least 1 …` when a count or width is 0.
pub(crate) fn check_count(p: &mut Vec<String>, key: &str, v: usize) {
    if v == 0 {
        p.push(format!("learner.{key}: must be at least 1 (every width positive), got 0"));
    }
}
