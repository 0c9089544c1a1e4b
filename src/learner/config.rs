//! `[learner]` of a pipeline file: which learner, and its hyperparameters.

use serde::Deserialize;

use crate::nn::Activation;

pub use super::algo::Algo;
use super::mmd::Kernel;

/// `[learner]`: which learner and its hyperparameters (CORL's settings by default).
///
/// Keys shared by all learners come first. `actor_lr`, `critic_lr` and
/// `hidden` default per learner: TD3+BC 3e-4/3e-4, 256-256 (CORL); CQL
/// 1e-4/3e-4, 256-256-256 (CORL); BCQ 1e-3/1e-3, 400-300 (Fujimoto et al.);
/// BEAR 1e-4/3e-4, 400-300 (Kumar et al.); IQL 3e-4/3e-4, 256-256 (CORL).
/// Keys of other learners are
/// accepted and ignored, so one file can switch `algo`.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub algo: Algo,
    /// Learner updates in the run.
    pub steps: u64,
    pub batch_size: usize,
    /// Publish a critic snapshot to the augmenter every this many steps.
    pub snapshot_every: u64,
    /// Write a `train` line to metrics.jsonl every this many steps.
    pub log_every: u64,
    pub alpha: f64,
    /// TD3+BC's behaviour-cloning term; `false` is plain TD3 (actor loss
    /// `−mean Q`, no λ), which `uada train-online` uses.
    pub behavior_cloning: bool,
    pub gamma: f64,
    pub tau: f64,
    pub policy_noise: f64,
    pub noise_clip: f64,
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

    // CQL
    /// Weight of the conservative term.
    pub cql_alpha: f64,
    /// Sampled actions of each kind per state.
    pub cql_n_actions: usize,
    pub cql_temperature: f64,
    /// Lagrange variant: tune α' towards `cql_target_action_gap`.
    pub cql_lagrange: bool,
    pub cql_target_action_gap: f64,
    /// Automatic entropy tuning (target entropy −act_dim).
    pub auto_entropy: bool,
    /// SAC temperature when `auto_entropy = false`.
    pub sac_alpha: f64,

    // BCQ and BEAR
    /// Hidden widths of the behaviour VAE.
    pub vae_hidden: Vec<usize>,
    pub vae_lr: f64,
    /// VAE latent width (default 2·act_dim).
    pub latent_dim: Option<usize>,
    /// λ of the soft clipped double-Q target `λ min + (1 − λ) max`.
    pub target_lambda: f64,
    /// Sampled next actions in the target (and MMD samples for BEAR).
    pub n_samples: usize,
    /// BCQ perturbation bound φ (share of the action bound).
    pub bcq_phi: f64,
    /// BCQ candidates decoded when acting.
    pub eval_candidates: usize,
    /// BEAR MMD kernel: `laplacian` or `gaussian`.
    pub mmd_kernel: Kernel,
    /// BEAR kernel width σ.
    pub mmd_sigma: f64,
    /// BEAR MMD threshold ε.
    pub mmd_threshold: f64,
    pub lagrange_lr: f64,
    /// BEAR updates that train the actor on the MMD term alone.
    pub warmup_steps: u64,

    // IQL
    /// Expectile τ of the value loss.
    pub iql_expectile: f64,
    /// Inverse temperature β of the advantage weights `exp(β·u)`.
    pub iql_temperature: f64,
    /// Clip of the advantage weights.
    pub iql_exp_adv_max: f64,
    /// A deterministic policy with an MSE loss instead of CORL's Gaussian.
    pub iql_deterministic: bool,
    /// Learning rate of the value network.
    pub value_lr: f64,
    /// Rewards are multiplied by this in the TD target. Unset: a pipeline
    /// sets `1000 / (max − min episode return)` of its dataset (the
    /// reference code's scaling); elsewhere 1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reward_scale: Option<f64>,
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
