//! IQL, implicit Q-learning (Kostrikov et al. 2022), with the reference
//! implementation's locomotion settings as CORL runs them.
//!
//! One update on a batch `(s, a, r, s', not_done)` of normalised states,
//! rewards scaled by `c = reward_scale`:
//!
//! ```text
//! q̂    = min(Q'_1(s, a), Q'_2(s, a))                        (target critics, mean pass)
//! u    = q̂ − V(s)                                            (V with dropout)
//! L_V  = mean |τ − 1(u < 0)| · u²                            (expectile τ)
//! y    = c·r + γ · not_done · V(s')                          (V before this step, mean pass)
//! L_Q  = mean w (Q_1(s,a) − y)² + mean w (Q_2(s,a) − y)²     (dropout on)
//! L_π  = mean min(exp(β·u), exp_adv_max) · (−log π(a | s))  (u detached)
//! targets ← τ_p·online + (1 − τ_p)·targets                   (every step)
//! ```
//!
//! The policy is CORL's Gaussian one ([`super::gaussian`]): mean
//! `M·tanh(μ(s))`, a learned state-independent `log σ` clamped to
//! `[−20, 2]`, the density taken in normalised action units (`a/M`, as
//! TD3+BC's BC term is); with
//! `iql_deterministic` it is `π(s)` and `−log π` becomes `‖(π(s) − a)/M‖²`.
//! The actor's learning rate decays by a cosine to 0 over `learner.steps`
//! updates (CORL's `CosineAnnealingLR`). CORL averages
//! the two critics' losses where this sums them; each critic's gradient is
//! its own loss's either way, which Adam's step does not see.
//!
//! Rewards: the reference code scales them by `1000 / (max return − min
//! return)` over the dataset's episodes; a pipeline computes that from its
//! dataset file when `reward_scale` is unset (and says so in its log).
//!
//! **Uncertainty.** IQL's TD target is `c·r + γ·V(s')`: no target actor and
//! no min over critics. So the MC-dropout variance UADA's step size and
//! UWAC's weights use (Eq. 3) is that of `r + γ·not_done·V(s')` over `T`
//! stochastic passes of the value network ([`CriticSnapshot::target_value`]),
//! in the learner's scaled reward units; UADA's gradient direction is
//! `∇_s Q_1(s, a)`, as for every learner. `V` trains with the critics'
//! dropout rate so that its passes differ.

use super::common::Common;
use super::config::{check_value, Config};
use super::core::{core_accessors, BenchSpec, Core, DatasetRef, Define, Learner, Parts, ResolvedKey, UpdateStats};
use super::gaussian::{log_std_net, weighted_nll_step, Head};
use super::keys::OwnKeys;
use super::policy::Policy;
use super::snapshot::CriticSnapshot;
use super::twin::{mean_weight, TwinCritic};
use super::uwac;
use crate::error::Result;
use crate::nn::concat_rows as concat;
use crate::nn::{Adam, Mlp, MlpSpec, Needs, Pass};
use crate::replay::{Batch, Normalizer};

/// IQL hyperparameters (defaults: CORL's locomotion settings).
#[derive(Debug, Clone, PartialEq)]
pub struct IqlParams {
    /// Expectile τ of the value loss.
    pub expectile: f64,
    /// Inverse temperature β of the advantage weights.
    pub temperature: f64,
    /// Clip of `exp(β·u)`.
    pub exp_adv_max: f64,
    pub deterministic: bool,
    /// The keys every learner shares.
    pub common: Common,
    pub value_lr: f64,
    /// Updates over which the actor's learning rate decays to 0.
    pub max_steps: u64,
    /// `c` of the TD target `c·r + γ V(s')`.
    pub reward_scale: f64,
}

impl Default for IqlParams {
    fn default() -> Self {
        IqlParams {
            expectile: 0.7,
            temperature: 3.0,
            exp_adv_max: 100.0,
            deterministic: false,
            common: Common::defaults(3e-4, 3e-4, &[256, 256]),
            value_lr: 3e-4,
            max_steps: 1_000_000,
            reward_scale: 1.0,
        }
    }
}

/// An IQL agent.
#[derive(Debug, Clone)]
pub struct Iql {
    pub params: IqlParams,
    pub core: Core,
    pub actor: Mlp,
    /// Its bias is the policy's `log σ` (input always 0).
    pub log_std: Mlp,
    pub value: Mlp,
    pub critics: TwinCritic,
    actor_opt: Adam,
    log_std_opt: Adam,
    value_opt: Adam,
}

impl Iql {
    /// A fresh agent; all random draws derive from `seed`.
    pub fn new(params: IqlParams, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Self {
        let (h, act) = (&params.common.hidden, params.common.activation);
        let actor_spec = MlpSpec {
            input: obs_dim,
            hidden: h.clone(),
            output: act_dim,
            activation: act,
            tanh_output_scale: Some(max_action),
            dropout: 0.0,
            dropout_on_input: false,
            layer_norm: false,
        };
        let log_std = log_std_net(act_dim, act, seed.wrapping_add(4));
        let value_spec = params.common.critic_spec(obs_dim);
        let critic_spec = params.common.critic_spec(obs_dim + act_dim);
        Iql {
            actor: Mlp::new(actor_spec, seed.wrapping_add(1)),
            log_std,
            value: Mlp::new(value_spec, seed.wrapping_add(5)),
            critics: TwinCritic::new(critic_spec, [seed.wrapping_add(2), seed.wrapping_add(3)], params.common.critic_lr),
            actor_opt: Adam::new(params.common.actor_lr as f32),
            log_std_opt: Adam::new(params.common.actor_lr as f32),
            value_opt: Adam::new(params.value_lr as f32),
            params,
            core: Core::new(obs_dim, act_dim, max_action, seed ^ 0x1F1F),
        }
    }

    /// The actor's learning rate at actor update `k` (0-based): cosine decay
    /// from `actor_lr` to 0 over `max_steps`.
    pub fn actor_lr_at(&self, k: u64) -> f64 {
        let t = self.params.max_steps.max(1);
        let frac = k.min(t) as f64 / t as f64;
        self.params.common.actor_lr * 0.5 * (1.0 + (std::f64::consts::PI * frac).cos())
    }

    /// The value step: `L_V` and its gradient; returns the loss and the
    /// advantages `u = q̂ − V(s)` of its (stochastic) pass.
    fn update_value(&mut self, obs: &[f32], n: usize, q_hat: &[f32]) -> (f64, Vec<f32>) {
        let tau = self.params.expectile;
        let mut loss = 0.0f64;
        let mut adv = Vec::new();
        let v = self.value.vjp_for(Needs::Params, obs, n, Pass::Stochastic(&mut self.core.rng), |v| {
            adv = q_hat.iter().zip(v).map(|(q, v)| q - v).collect();
            adv.iter()
                .map(|&u| {
                    let w = if u < 0.0 { 1.0 - tau } else { tau };
                    loss += w * (u as f64).powi(2) / n as f64;
                    // ∂/∂V of w·(q̂ − V)²/n
                    (-2.0 * w * u as f64 / n as f64) as f32
                })
                .collect()
        });
        self.value_opt.step_grads(&mut self.value, &v.param_grads);
        (loss, adv)
    }

    /// The actor step on advantage weights `exp_adv`; returns the loss.
    fn update_actor(&mut self, b: &Batch, exp_adv: &[f32]) -> f64 {
        let lr = self.actor_lr_at(self.core.steps - 1) as f32;
        self.actor_opt.lr = lr;
        self.log_std_opt.lr = lr;
        let head =
            Head { mean: &mut self.actor, mean_opt: &mut self.actor_opt, log_std: &mut self.log_std, log_std_opt: &mut self.log_std_opt };
        weighted_nll_step(head, &b.obs, &b.action, b.n, exp_adv, self.core.max_action, self.params.deterministic)
    }
}

impl Learner for Iql {
    core_accessors!("iql");

    /// One IQL update (value, critics, actor, targets), on whichever network
    /// backend is selected: every gradient goes through [`Mlp::vjp_for`].
    fn update(&mut self, b: &Batch) -> UpdateStats {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        let p = self.params.clone();
        let snap = p.common.uwac.is_some().then(|| self.snapshot(0, Normalizer::identity(od)));
        let weights = uwac::weights(snap, b, p.common.uwac.as_ref(), &mut self.core.rng);
        let x = concat(&b.obs, od, &b.action, ad, n);
        let (tq1, tq2) = self.critics.target_values(&x, n);
        let q_hat: Vec<f32> = tq1.iter().zip(&tq2).map(|(a, b)| a.min(*b)).collect();
        let next_v = self.value.forward(&b.next_obs, n, Pass::Mean);
        let (value_loss, adv) = self.update_value(&b.obs, n, &q_hat);
        let (c, g) = (p.reward_scale as f32, p.common.gamma as f32);
        let target: Vec<f32> = (0..n).map(|i| c * b.reward[i] + g * b.not_done[i] * next_v[i]).collect();
        let (critic_loss, q_sum) = self.critics.train_td(&x, n, &target, weights.as_deref(), &mut self.core.rng);
        self.core.steps += 1;
        let beta = p.temperature as f32;
        let cap = p.exp_adv_max as f32;
        let exp_adv: Vec<f32> = adv.iter().map(|&u| (beta * u).exp().min(cap)).collect();
        let actor_loss = self.update_actor(b, &exp_adv);
        self.critics.polyak(p.common.tau as f32);
        let adv_mean = adv.iter().map(|&u| u as f64).sum::<f64>() / n as f64;
        UpdateStats {
            critic_loss,
            actor_loss: Some(actor_loss),
            q_mean: q_sum / n as f64,
            mean_weight: mean_weight(weights.as_deref()),
            extra: vec![("value_loss", value_loss), ("advantage", adv_mean), ("actor_lr", self.actor_opt.lr as f64)],
        }
    }

    /// The target critics for `Q'`, the value network for IQL's TD target,
    /// and the mean action as `π'`.
    fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot {
        let mut s = self.critics.snapshot(version, Policy::Deterministic(self.actor.clone()), normalizer, self.params.common.gamma);
        s.target_value = Some(self.value.clone());
        s
    }

    /// The Gaussian's mean, `M·tanh(μ(s))`.
    fn policy(&self) -> Policy {
        Policy::Deterministic(self.actor.clone())
    }

    fn parts_mut(&mut self) -> Parts<'_> {
        self.critics.parts_after(
            vec![("actor", &mut self.actor), ("log_std", &mut self.log_std), ("value", &mut self.value)],
            Vec::new(),
            vec![("actor", &mut self.actor_opt), ("log_std", &mut self.log_std_opt), ("value", &mut self.value_opt)],
        )
    }

    fn critic_hidden(&self) -> Vec<usize> {
        self.critics.hidden()
    }
}

/// IQL's own `[learner]` keys (defaults: CORL's locomotion settings).
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct IqlKeys {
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

impl Default for IqlKeys {
    fn default() -> Self {
        let d = IqlParams::default();
        IqlKeys {
            iql_expectile: d.expectile,
            iql_temperature: d.temperature,
            iql_exp_adv_max: d.exp_adv_max,
            iql_deterministic: d.deterministic,
            value_lr: d.value_lr,
            reward_scale: None,
        }
    }
}

impl OwnKeys for IqlKeys {
    fn problems(&self, p: &mut Vec<String>) {
        let k = self;
        check_value(p, "iql_expectile", k.iql_expectile, k.iql_expectile > 0.0 && k.iql_expectile < 1.0, "must be in (0, 1)");
        check_value(p, "iql_temperature", k.iql_temperature, k.iql_temperature >= 0.0, "must be ≥ 0");
        check_value(p, "iql_exp_adv_max", k.iql_exp_adv_max, k.iql_exp_adv_max > 0.0, "must be > 0");
        check_value(p, "value_lr", k.value_lr, k.value_lr > 0.0, "must be > 0");
        if let Some(c) = k.reward_scale {
            check_value(p, "reward_scale", c, c > 0.0, "must be > 0");
        }
    }
}

impl IqlParams {
    /// IQL's parameters from a `[learner]` table and its own keys.
    pub fn from_config(cfg: &Config, k: &IqlKeys) -> IqlParams {
        let d = IqlParams::default();
        IqlParams {
            expectile: k.iql_expectile,
            temperature: k.iql_temperature,
            exp_adv_max: k.iql_exp_adv_max,
            deterministic: k.iql_deterministic,
            common: Common::from_config(cfg, &d.common),
            value_lr: k.value_lr,
            max_steps: cfg.steps,
            reward_scale: k.reward_scale.unwrap_or(1.0),
        }
    }
}

/// IQL's reward scale from a dataset: `1000 / (max − min)` over its
/// episodes' returns (the reference code's; 1 when every episode returns
/// the same), with the min and max.
pub fn reward_scale_of(path: &std::path::Path) -> Result<(f64, f64, f64)> {
    let r = crate::data::inspect::inspect(path)?.episode_return;
    let span = r.max - r.min;
    Ok((if span.is_finite() && span > 0.0 { 1000.0 / span } else { 1.0 }, r.min, r.max))
}

/// `algo = "iql"`.
pub struct IqlKind;

/// The registry's entry for IQL.
pub const KIND: IqlKind = IqlKind;

impl Define for IqlKind {
    type Keys = IqlKeys;
    const LABEL: &'static str = "IQL";
    const BENCH: BenchSpec = BenchSpec { note: "value, twin critics and Gaussian actor, every update", keys: "", jax: true, d3rlpy: true };

    fn defaults(&self) -> Common {
        IqlParams::default().common
    }

    /// An unset `reward_scale` from the dataset's episode returns.
    fn resolve(&self, keys: &IqlKeys, data: DatasetRef<'_>) -> Result<Vec<ResolvedKey>> {
        if keys.reward_scale.is_some() {
            return Ok(Vec::new());
        }
        let (c, lo, hi) = reward_scale_of(data.path)?;
        let why = format!(
            "1000 / (max − min episode return) of {} ({hi:.1} − {lo:.1}), as IQL's reference code scales rewards",
            data.path.display()
        );
        Ok(vec![ResolvedKey { key: "reward_scale".into(), value: c, why }])
    }

    fn build(&self, cfg: &Config, keys: IqlKeys, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner> {
        Box::new(Iql::new(IqlParams::from_config(cfg, &keys), obs_dim, act_dim, max_action, seed))
    }
}
