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
/// BEAR 1e-4/3e-4, 400-300 (Kumar et al.); IQL 3e-4/3e-4, 256-256 (CORL);
/// ReBRAC 1e-3/1e-3, 256-256-256 (Tarasov et al.). `batch_size` defaults
/// the same way.
/// A key only other learners read ([`OWN_KEYS`]) is refused by name
/// ([`foreign_keys`]): it would have no effect.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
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

    // ReBRAC
    /// β₁, the weight of the actor's behaviour-cloning penalty. Unset: the
    /// ReBRAC paper's value for the dataset's name, else 0.001
    /// (`rebrac::betas_for`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actor_beta: Option<f64>,
    /// β₂, the weight of the penalty in the critic's TD target (same defaults).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critic_beta: Option<f64>,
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

/// The `[learner]` keys only some learners read, with those learners;
/// every other key is shared.
pub const OWN_KEYS: [(&str, &[Algo]); 32] = [
    ("alpha", &[Algo::Td3bc]),
    ("behavior_cloning", &[Algo::Td3bc]),
    ("policy_noise", &[Algo::Td3bc, Algo::Rebrac]),
    ("noise_clip", &[Algo::Td3bc, Algo::Rebrac]),
    ("policy_delay", &[Algo::Td3bc, Algo::Rebrac]),
    ("cql_alpha", &[Algo::Cql]),
    ("cql_n_actions", &[Algo::Cql]),
    ("cql_temperature", &[Algo::Cql]),
    ("cql_lagrange", &[Algo::Cql]),
    ("cql_target_action_gap", &[Algo::Cql]),
    ("auto_entropy", &[Algo::Cql]),
    ("sac_alpha", &[Algo::Cql]),
    ("vae_hidden", &[Algo::Bcq, Algo::Bear]),
    ("vae_lr", &[Algo::Bcq, Algo::Bear]),
    ("latent_dim", &[Algo::Bcq, Algo::Bear]),
    ("target_lambda", &[Algo::Bcq, Algo::Bear]),
    ("n_samples", &[Algo::Bcq, Algo::Bear]),
    ("bcq_phi", &[Algo::Bcq]),
    ("eval_candidates", &[Algo::Bcq]),
    ("mmd_kernel", &[Algo::Bear]),
    ("mmd_sigma", &[Algo::Bear]),
    ("mmd_threshold", &[Algo::Bear]),
    ("lagrange_lr", &[Algo::Bear]),
    ("warmup_steps", &[Algo::Bear]),
    ("iql_expectile", &[Algo::Iql]),
    ("iql_temperature", &[Algo::Iql]),
    ("iql_exp_adv_max", &[Algo::Iql]),
    ("iql_deterministic", &[Algo::Iql]),
    ("value_lr", &[Algo::Iql]),
    ("reward_scale", &[Algo::Iql]),
    ("actor_beta", &[Algo::Rebrac]),
    ("critic_beta", &[Algo::Rebrac]),
];

/// One problem per key in `keys` (the keys a `[learner]` table sets) that
/// `algo` does not read because it belongs to other learners, naming them.
pub fn foreign_keys<'a>(algo: Algo, keys: impl IntoIterator<Item = &'a str>) -> Vec<String> {
    let mut p = Vec::new();
    for key in keys {
        let owners: &[Algo] = OWN_KEYS.iter().find(|(name, _)| *name == key).map_or(&[], |(_, o)| *o);
        if !owners.is_empty() && !owners.contains(&algo) {
            let names: Vec<&str> = owners.iter().map(|a| a.name()).collect();
            p.push(format!(
                "learner.{key}: a key of {}, and learner.algo is \"{}\", which does not read it; remove it or set algo to {}",
                names.join(" / "),
                algo.name(),
                names.iter().map(|n| format!("\"{n}\"")).collect::<Vec<_>>().join(" or ")
            ));
        }
    }
    p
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
