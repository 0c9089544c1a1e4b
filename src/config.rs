//! Pipeline files: a TOML description of the dataflow.
//!
//! Every table denies unknown keys, every field has a named default, and
//! [`PipelineConfig::validate`] reports every bad value at once (each naming
//! its key) before any thread starts. How many threads stages use is a CLI
//! flag, not part of the file, so the same file runs on any machine.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::augment::{AugmentParams, Direction, Method, UncertaintyOf};
use crate::error::{Error, Result};
use crate::learner::{BcqParams, BearParams, CqlParams, Kernel, Td3BcParams};
use crate::nn::Activation;

/// A whole pipeline file.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// Run name (default: the file's stem).
    #[serde(default)]
    pub name: Option<String>,
    /// Seed of every random draw (overridden by `--seed`).
    #[serde(default)]
    pub seed: u64,
    pub dataset: DatasetConfig,
    #[serde(default)]
    pub store: StoreConfig,
    #[serde(default)]
    pub augment: AugmentConfig,
    #[serde(default)]
    pub learner: LearnerConfig,
    #[serde(default)]
    pub eval: EvalConfig,
    #[serde(default)]
    pub output: OutputConfig,
}

/// `[dataset]`: the source stage.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    /// Parquet transition file; relative paths are relative to the working directory.
    pub path: PathBuf,
    /// Environment for evaluation (default: the file's `uada.env`).
    #[serde(default)]
    pub env: Option<String>,
    /// Rows per record batch read through the Arrow reader (row groups in
    /// the writer's own layout are decoded from their pages as one block each).
    #[serde(default = "default_batch_rows")]
    pub batch_rows: usize,
}

fn default_batch_rows() -> usize {
    crate::io::DEFAULT_BATCH_ROWS
}

/// `[store]`: the replay store.
#[derive(Debug, Clone, Deserialize, Default, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct StoreConfig {
    /// Augmented records kept (default: the number of originals).
    #[serde(default)]
    pub augmented_capacity: Option<usize>,
    /// Fixed share of augmented rows in each learner batch (default: uniform over the store).
    #[serde(default)]
    pub augmented_fraction: Option<f64>,
}

/// `[augment]`: the augmenter stage (DESIGN §2).
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct AugmentConfig {
    #[serde(default = "default_method")]
    pub method: Method,
    /// `T`, stochastic passes per transition.
    #[serde(default = "default_mc_samples", alias = "T")]
    pub mc_samples: usize,
    #[serde(default = "default_lambda")]
    pub lambda: f64,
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

impl Default for AugmentConfig {
    fn default() -> Self {
        toml::from_str("").expect("all augment fields have defaults")
    }
}

impl AugmentConfig {
    /// The numeric parameters of the augmenter.
    pub fn params(&self) -> AugmentParams {
        AugmentParams {
            method: self.method,
            mc_samples: self.mc_samples,
            lambda: self.lambda,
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
}

/// Learner algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    Td3bc,
    Cql,
    Bcq,
    Bear,
}

impl Algo {
    /// Every learner name pipeline files accept.
    pub const NAMES: [&'static str; 4] = ["td3bc", "cql", "bcq", "bear"];

    /// The name pipeline files use.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Td3bc => "td3bc",
            Algo::Cql => "cql",
            Algo::Bcq => "bcq",
            Algo::Bear => "bear",
        }
    }
}

/// `[learner]`: which learner and its hyperparameters (DESIGN §5).
///
/// Keys shared by all learners come first. `actor_lr`, `critic_lr` and
/// `hidden` default per learner: TD3+BC 3e-4/3e-4, 256-256 (CORL); CQL
/// 1e-4/3e-4, 256-256-256 (CORL); BCQ 1e-3/1e-3, 400-300 (Fujimoto et al.);
/// BEAR 1e-4/3e-4, 400-300 (Kumar et al.). Keys of other learners are
/// accepted and ignored, so one file can switch `algo`.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerConfig {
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
    /// MC-dropout rate of the critics.
    #[serde(default = "d_dropout")]
    pub dropout: f64,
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
fn d_dropout() -> f64 {
    Td3BcParams::default().dropout
}
fn d_beta() -> f64 {
    Td3BcParams::default().uwac_beta
}
fn d_w_max() -> f64 {
    Td3BcParams::default().uwac_w_max
}
fn d_uwac_t() -> usize {
    Td3BcParams::default().uwac_mc_samples
}

impl Default for LearnerConfig {
    fn default() -> Self {
        toml::from_str("").expect("all learner fields have defaults")
    }
}

impl LearnerConfig {
    /// `(actor_lr, critic_lr, hidden)` with the learner's defaults filled in.
    pub fn resolved_shared(&self) -> (f64, f64, Vec<usize>) {
        let (a, c, h) = match self.algo {
            Algo::Td3bc => {
                let d = Td3BcParams::default();
                (d.actor_lr, d.critic_lr, d.hidden)
            }
            Algo::Cql => {
                let d = CqlParams::default();
                (d.actor_lr, d.critic_lr, d.hidden)
            }
            Algo::Bcq => {
                let d = BcqParams::default();
                (d.actor_lr, d.critic_lr, d.hidden)
            }
            Algo::Bear => {
                let d = BearParams::default();
                (d.actor_lr, d.critic_lr, d.hidden)
            }
        };
        (
            self.actor_lr.unwrap_or(a),
            self.critic_lr.unwrap_or(c),
            self.hidden.clone().unwrap_or(h),
        )
    }

    /// CQL hyperparameters.
    pub fn cql_params(&self) -> CqlParams {
        let (actor_lr, critic_lr, hidden) = self.resolved_shared();
        CqlParams {
            gamma: self.gamma,
            tau: self.tau,
            actor_lr,
            critic_lr,
            hidden,
            activation: self.activation,
            dropout: self.dropout,
            dropout_on_input: self.dropout_on_input,
            cql_alpha: self.cql_alpha,
            n_actions: self.cql_n_actions,
            temperature: self.cql_temperature,
            lagrange: self.cql_lagrange,
            target_action_gap: self.cql_target_action_gap,
            auto_entropy: self.auto_entropy,
            fixed_alpha: self.sac_alpha,
            uncertainty_weighting: self.uncertainty_weighting,
            uwac_beta: self.uwac_beta,
            uwac_w_max: self.uwac_w_max,
            uwac_mc_samples: self.uwac_mc_samples,
        }
    }

    /// BCQ hyperparameters.
    pub fn bcq_params(&self) -> BcqParams {
        let (actor_lr, critic_lr, hidden) = self.resolved_shared();
        BcqParams {
            gamma: self.gamma,
            tau: self.tau,
            actor_lr,
            critic_lr,
            vae_lr: self.vae_lr,
            hidden,
            vae_hidden: self.vae_hidden.clone(),
            latent_dim: self.latent_dim,
            activation: self.activation,
            dropout: self.dropout,
            dropout_on_input: self.dropout_on_input,
            phi: self.bcq_phi,
            lmbda: self.target_lambda,
            n_samples: self.n_samples,
            eval_candidates: self.eval_candidates,
            uncertainty_weighting: self.uncertainty_weighting,
            uwac_beta: self.uwac_beta,
            uwac_w_max: self.uwac_w_max,
            uwac_mc_samples: self.uwac_mc_samples,
        }
    }

    /// BEAR hyperparameters.
    pub fn bear_params(&self) -> BearParams {
        let (actor_lr, critic_lr, hidden) = self.resolved_shared();
        BearParams {
            gamma: self.gamma,
            tau: self.tau,
            actor_lr,
            critic_lr,
            vae_lr: self.vae_lr,
            lagrange_lr: self.lagrange_lr,
            hidden,
            vae_hidden: self.vae_hidden.clone(),
            latent_dim: self.latent_dim,
            activation: self.activation,
            dropout: self.dropout,
            dropout_on_input: self.dropout_on_input,
            lmbda: self.target_lambda,
            n_samples: self.n_samples,
            kernel: self.mmd_kernel,
            kernel_sigma: self.mmd_sigma,
            mmd_threshold: self.mmd_threshold,
            warmup_steps: self.warmup_steps,
            uncertainty_weighting: self.uncertainty_weighting,
            uwac_beta: self.uwac_beta,
            uwac_w_max: self.uwac_w_max,
            uwac_mc_samples: self.uwac_mc_samples,
        }
    }

    /// Every out-of-range learner value, each naming its `learner.` key.
    pub fn problems(&self) -> Vec<String> {
        // The shared keys are checked through TD3+BC's rules whatever the algo.
        let mut p = self.td3bc_params().problems("learner");
        let mut check = |key: &str, v: f64, ok: bool, why: &str| {
            if !v.is_finite() || !ok {
                p.push(format!("learner.{key}: {why}, got {v}"));
            }
        };
        match self.algo {
            Algo::Td3bc => {}
            Algo::Cql => {
                check("cql_alpha", self.cql_alpha, self.cql_alpha >= 0.0, "must be ≥ 0");
                check("cql_temperature", self.cql_temperature, self.cql_temperature > 0.0, "must be > 0");
                check("cql_target_action_gap", self.cql_target_action_gap, true, "must be finite");
                check("sac_alpha", self.sac_alpha, self.sac_alpha >= 0.0, "must be ≥ 0");
            }
            Algo::Bcq | Algo::Bear => {
                check("vae_lr", self.vae_lr, self.vae_lr > 0.0, "must be > 0");
                check(
                    "target_lambda",
                    self.target_lambda,
                    (0.0..=1.0).contains(&self.target_lambda),
                    "must be in [0, 1]",
                );
                if self.algo == Algo::Bcq {
                    check("bcq_phi", self.bcq_phi, self.bcq_phi > 0.0 && self.bcq_phi <= 1.0, "must be in (0, 1]");
                } else {
                    check("mmd_sigma", self.mmd_sigma, self.mmd_sigma > 0.0, "kernel σ must be > 0");
                    check("mmd_threshold", self.mmd_threshold, self.mmd_threshold >= 0.0, "must be ≥ 0");
                    check("lagrange_lr", self.lagrange_lr, self.lagrange_lr > 0.0, "must be > 0");
                }
            }
        }
        let counts: [(&str, usize, bool); 5] = [
            ("cql_n_actions", self.cql_n_actions, self.algo == Algo::Cql),
            ("n_samples", self.n_samples, matches!(self.algo, Algo::Bcq | Algo::Bear)),
            ("eval_candidates", self.eval_candidates, self.algo == Algo::Bcq),
            ("latent_dim", self.latent_dim.unwrap_or(1), matches!(self.algo, Algo::Bcq | Algo::Bear)),
            ("vae_hidden", self.vae_hidden.iter().copied().min().unwrap_or(0), matches!(self.algo, Algo::Bcq | Algo::Bear)),
        ];
        for (key, v, applies) in counts {
            if applies && v == 0 {
                p.push(format!("learner.{key}: must be at least 1 (every width positive), got 0"));
            }
        }
        p
    }

    /// TD3+BC hyperparameters.
    pub fn td3bc_params(&self) -> Td3BcParams {
        let (actor_lr, critic_lr, hidden) = self.resolved_shared();
        Td3BcParams {
            alpha: self.alpha,
            gamma: self.gamma,
            tau: self.tau,
            policy_noise: self.policy_noise,
            noise_clip: self.noise_clip,
            policy_delay: self.policy_delay,
            actor_lr,
            critic_lr,
            hidden,
            activation: self.activation,
            dropout: self.dropout,
            dropout_on_input: self.dropout_on_input,
            uncertainty_weighting: self.uncertainty_weighting,
            uwac_beta: self.uwac_beta,
            uwac_w_max: self.uwac_w_max,
            uwac_mc_samples: self.uwac_mc_samples,
        }
    }
}

/// `[eval]`: periodic evaluation in the environment.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Evaluate every this many learner steps (0: only at the end).
    #[serde(default = "default_eval_every")]
    pub every: u64,
    #[serde(default = "default_eval_episodes")]
    pub episodes: usize,
}

fn default_eval_every() -> u64 {
    5_000
}
fn default_eval_episodes() -> usize {
    10
}

impl Default for EvalConfig {
    fn default() -> Self {
        toml::from_str("").expect("all eval fields have defaults")
    }
}

/// `[output]`: what the run folder receives.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// Run folder (default `runs/<name>`; `--out` overrides).
    #[serde(default)]
    pub dir: Option<PathBuf>,
    /// Write `augmented.parquet`.
    #[serde(default = "yes")]
    pub write_augmented: bool,
    /// Write a resumable checkpoint every this many learner steps (0: never;
    /// Ctrl-C still writes one). See `uada run --resume`.
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: u64,
    /// Complete checkpoints kept (older ones are removed; at least 1).
    #[serde(default = "default_checkpoint_keep")]
    pub checkpoint_keep: usize,
}

fn default_checkpoint_every() -> u64 {
    10_000
}
fn default_checkpoint_keep() -> usize {
    2
}

fn yes() -> bool {
    true
}

impl Default for OutputConfig {
    fn default() -> Self {
        toml::from_str("").expect("all output fields have defaults")
    }
}

impl PipelineConfig {
    /// Parses a pipeline file (unknown keys are errors naming the key).
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self> {
        let mut cfg: PipelineConfig = toml::from_str(text).map_err(|e| {
            Error::config(format!("{}: {}", origin.display(), e.to_string().trim_end()))
        })?;
        if cfg.name.is_none() {
            cfg.name = origin.file_stem().map(|s| s.to_string_lossy().into_owned());
        }
        Ok(cfg)
    }

    /// Reads and parses a pipeline file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// The run name.
    pub fn name(&self) -> &str {
        self.name.as_deref().unwrap_or("run")
    }

    /// Every out-of-range value, each naming its key; empty when the file is valid.
    pub fn problems(&self) -> Vec<String> {
        let mut p = self.augment.params().problems("augment");
        if self.augment.batch_size == 0 {
            p.push("augment.batch_size: must be at least 1, got 0".into());
        }
        if self.augment.augment_every == 0 {
            p.push("augment.augment_every: must be at least 1, got 0".into());
        }
        p.extend(self.learner.problems());
        if self.learner.steps == 0 {
            p.push("learner.steps: must be at least 1, got 0".into());
        }
        if self.learner.batch_size == 0 {
            p.push("learner.batch_size: must be at least 1, got 0".into());
        }
        if self.learner.snapshot_every == 0 {
            p.push("learner.snapshot_every: must be at least 1, got 0".into());
        }
        if self.learner.log_every == 0 {
            p.push("learner.log_every: must be at least 1, got 0".into());
        }
        if self.output.checkpoint_keep == 0 {
            p.push("output.checkpoint_keep: must be at least 1, got 0".into());
        }
        if self.eval.episodes == 0 {
            p.push("eval.episodes: must be at least 1, got 0".into());
        }
        if let Some(f) = self.store.augmented_fraction {
            if !(0.0..=1.0).contains(&f) {
                p.push(format!("store.augmented_fraction: must be in [0, 1], got {f}"));
            }
        }
        if self.dataset.batch_rows == 0 {
            p.push("dataset.batch_rows: must be at least 1, got 0".into());
        }
        if let Some(env) = &self.dataset.env {
            if !crate::env::ENV_NAMES.contains(&env.as_str()) {
                p.push(format!(
                    "dataset.env: unknown environment `{env}`; expected one of {}",
                    crate::env::ENV_NAMES.join(", ")
                ));
            }
        }
        p
    }

    /// Fails with every problem listed, or succeeds.
    pub fn validate(&self) -> Result<()> {
        let problems = self.problems();
        if problems.is_empty() {
            Ok(())
        } else {
            Err(Error::Config { problems })
        }
    }
}
