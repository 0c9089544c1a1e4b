//! `[learner]` of a pipeline file: which learner, and its hyperparameters.

use serde::Deserialize;

use crate::nn::Activation;

use super::bcq::BcqParams;
use super::bear::BearParams;
use super::core::Kind;
use super::cql::CqlParams;
use super::mmd::Kernel;
use super::td3bc::Td3BcParams;

/// Declares [`Algo`] from one line per learner: its variant (the `algo`
/// name pipeline files spell, lowercase) and its [`Kind`]. This is the one
/// place learners are named; each learner's file holds the rest (its type,
/// its parameters from the `[learner]` table, their checks, its defaults).
macro_rules! learners {
    ($($variant:ident => $kind:path),* $(,)?) => {
        /// Learner algorithm.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
        #[serde(rename_all = "lowercase")]
        pub enum Algo {
            $($variant),*
        }

        impl Algo {
            /// Every learner, in the order `--help` and errors list them.
            pub const ALL: &'static [Algo] = &[$(Algo::$variant),*];

            /// The learner's kind: how it is built and checked.
            pub fn kind(self) -> &'static dyn Kind {
                match self {
                    $(Algo::$variant => &$kind),*
                }
            }
        }
    };
}

learners! {
    Td3bc => super::td3bc::Td3BcKind,
    Cql => super::cql::CqlKind,
    Bcq => super::bcq::BcqKind,
    Bear => super::bear::BearKind,
}

impl Algo {
    /// Every learner name pipeline files accept.
    pub fn names() -> Vec<&'static str> {
        Algo::ALL.iter().map(|a| a.name()).collect()
    }

    /// The name pipeline files use.
    pub fn name(self) -> &'static str {
        self.kind().name()
    }

    /// The learner with `algo` name `name`.
    pub fn from_name(name: &str) -> Option<Algo> {
        Algo::ALL.iter().copied().find(|a| a.name() == name)
    }
}

/// `[learner]`: which learner and its hyperparameters (CORL's settings by default).
///
/// Keys shared by all learners come first. `actor_lr`, `critic_lr` and
/// `hidden` default per learner: TD3+BC 3e-4/3e-4, 256-256 (CORL); CQL
/// 1e-4/3e-4, 256-256-256 (CORL); BCQ 1e-3/1e-3, 400-300 (Fujimoto et al.);
/// BEAR 1e-4/3e-4, 400-300 (Kumar et al.). Keys of other learners are
/// accepted and ignored, so one file can switch `algo`.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(default = "default_algo")]
    pub algo: Algo,
    /// Learner updates in the run.
    #[serde(default = "default_steps")]
    pub steps: u64,
    #[serde(default = "default_batch_size")]
    pub batch_size: usize,
    /// Publish a critic snapshot to the augmenter every this many steps.
    #[serde(default = "default_snapshot_every")]
    pub snapshot_every: u64,
    /// Write a `train` line to metrics.jsonl every this many steps.
    #[serde(default = "default_log_every")]
    pub log_every: u64,
    #[serde(default = "d_alpha")]
    pub alpha: f64,
    /// TD3+BC's behaviour-cloning term; `false` is plain TD3 (actor loss
    /// `−mean Q`, no λ), which `uada train-online` uses.
    #[serde(default = "yes")]
    pub behavior_cloning: bool,
    #[serde(default = "d_gamma")]
    pub gamma: f64,
    #[serde(default = "d_tau")]
    pub tau: f64,
    #[serde(default = "d_policy_noise")]
    pub policy_noise: f64,
    #[serde(default = "d_noise_clip")]
    pub noise_clip: f64,
    #[serde(default = "d_policy_delay")]
    pub policy_delay: u64,
    /// Actor / policy learning rate (default per learner).
    #[serde(default)]
    pub actor_lr: Option<f64>,
    /// Critic learning rate (default per learner).
    #[serde(default)]
    pub critic_lr: Option<f64>,
    /// Hidden widths of actor and critics (default per learner).
    #[serde(default)]
    pub hidden: Option<Vec<usize>>,
    #[serde(default = "d_activation")]
    pub activation: Activation,
    /// MC-dropout rate of the critics. Unset: in a pipeline, 0.1 when
    /// something needs MC dropout (the UADA augmenter, UWAC weighting) and
    /// 0 otherwise, as the baselines' authors train them
    /// ([`Config::resolve_dropout`]); on its own, 0.1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dropout: Option<f64>,
    #[serde(default)]
    pub dropout_on_input: bool,
    /// UWAC: weight losses by `clamp(β / Var, 0, w_max)`.
    #[serde(default)]
    pub uncertainty_weighting: bool,
    #[serde(default = "d_beta")]
    pub uwac_beta: f64,
    #[serde(default = "d_w_max")]
    pub uwac_w_max: f64,
    #[serde(default = "d_uwac_t")]
    pub uwac_mc_samples: usize,

    // CQL
    /// Weight of the conservative term.
    #[serde(default = "d_cql_alpha")]
    pub cql_alpha: f64,
    /// Sampled actions of each kind per state.
    #[serde(default = "d_ten")]
    pub cql_n_actions: usize,
    #[serde(default = "d_one_f")]
    pub cql_temperature: f64,
    /// Lagrange variant: tune α' towards `cql_target_action_gap`.
    #[serde(default)]
    pub cql_lagrange: bool,
    #[serde(default = "d_gap")]
    pub cql_target_action_gap: f64,
    /// Automatic entropy tuning (target entropy −act_dim).
    #[serde(default = "yes")]
    pub auto_entropy: bool,
    /// SAC temperature when `auto_entropy = false`.
    #[serde(default)]
    pub sac_alpha: f64,

    // BCQ and BEAR
    /// Hidden widths of the behaviour VAE.
    #[serde(default = "d_vae_hidden")]
    pub vae_hidden: Vec<usize>,
    #[serde(default = "d_vae_lr")]
    pub vae_lr: f64,
    /// VAE latent width (default 2·act_dim).
    #[serde(default)]
    pub latent_dim: Option<usize>,
    /// λ of the soft clipped double-Q target `λ min + (1 − λ) max`.
    #[serde(default = "d_target_lambda")]
    pub target_lambda: f64,
    /// Sampled next actions in the target (and MMD samples for BEAR).
    #[serde(default = "d_ten")]
    pub n_samples: usize,
    /// BCQ perturbation bound φ (share of the action bound).
    #[serde(default = "d_phi")]
    pub bcq_phi: f64,
    /// BCQ candidates decoded when acting.
    #[serde(default = "d_ten")]
    pub eval_candidates: usize,
    /// BEAR MMD kernel: `laplacian` or `gaussian`.
    #[serde(default = "d_kernel")]
    pub mmd_kernel: Kernel,
    /// BEAR kernel width σ.
    #[serde(default = "d_sigma")]
    pub mmd_sigma: f64,
    /// BEAR MMD threshold ε.
    #[serde(default = "d_threshold")]
    pub mmd_threshold: f64,
    #[serde(default = "d_lagrange_lr")]
    pub lagrange_lr: f64,
    /// BEAR updates that train the actor on the MMD term alone.
    #[serde(default = "d_warmup")]
    pub warmup_steps: u64,
}

fn d_cql_alpha() -> f64 {
    CqlParams::default().cql_alpha
}
fn d_ten() -> usize {
    10
}
fn d_one_f() -> f64 {
    1.0
}
fn d_gap() -> f64 {
    CqlParams::default().target_action_gap
}
fn d_vae_hidden() -> Vec<usize> {
    BcqParams::default().vae_hidden
}
fn d_vae_lr() -> f64 {
    BcqParams::default().vae_lr
}
fn d_target_lambda() -> f64 {
    BcqParams::default().lmbda
}
fn d_phi() -> f64 {
    BcqParams::default().phi
}
fn d_kernel() -> Kernel {
    BearParams::default().kernel
}
fn d_sigma() -> f64 {
    BearParams::default().kernel_sigma
}
fn d_threshold() -> f64 {
    BearParams::default().mmd_threshold
}
fn d_lagrange_lr() -> f64 {
    BearParams::default().lagrange_lr
}
fn d_warmup() -> u64 {
    BearParams::default().warmup_steps
}

fn default_algo() -> Algo {
    Algo::Td3bc
}
fn default_batch_size() -> usize {
    256
}
fn default_steps() -> u64 {
    100_000
}
fn default_snapshot_every() -> u64 {
    100
}
fn default_log_every() -> u64 {
    100
}
fn d_alpha() -> f64 {
    Td3BcParams::default().alpha
}
fn d_gamma() -> f64 {
    Td3BcParams::default().gamma
}
fn d_tau() -> f64 {
    Td3BcParams::default().tau
}
fn d_policy_noise() -> f64 {
    Td3BcParams::default().policy_noise
}
fn d_noise_clip() -> f64 {
    Td3BcParams::default().noise_clip
}
fn d_policy_delay() -> u64 {
    Td3BcParams::default().policy_delay
}
fn d_activation() -> Activation {
    Activation::Relu
}
/// The critics' dropout where nothing decided it.
pub const MC_DROPOUT: f64 = 0.1;
fn d_beta() -> f64 {
    Td3BcParams::default().uwac_beta
}
fn d_w_max() -> f64 {
    Td3BcParams::default().uwac_w_max
}
fn d_uwac_t() -> usize {
    Td3BcParams::default().uwac_mc_samples
}

impl Default for Config {
    fn default() -> Self {
        toml::from_str("").expect("all learner fields have defaults")
    }
}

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

    /// `(actor_lr, critic_lr, hidden)` with the learner's defaults filled in.
    pub fn resolved_shared(&self) -> (f64, f64, Vec<usize>) {
        let (a, c, h) = self.algo.kind().defaults();
        (self.actor_lr.unwrap_or(a), self.critic_lr.unwrap_or(c), self.hidden.clone().unwrap_or(h))
    }

    /// Every out-of-range learner value, each naming its `learner.` key.
    pub fn problems(&self) -> Vec<String> {
        // The shared keys are checked through TD3+BC's rules whatever the algo.
        let mut p = self.td3bc_params().problems("learner");
        self.algo.kind().problems(self, &mut p);
        let positive: [(&str, u64); 4] = [
            ("steps", self.steps),
            ("batch_size", self.batch_size as u64),
            ("snapshot_every", self.snapshot_every),
            ("log_every", self.log_every),
        ];
        for (key, v) in positive {
            if v == 0 {
                p.push(format!("learner.{key}: must be at least 1, got 0"));
            }
        }
        p
    }
}

fn yes() -> bool {
    true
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
