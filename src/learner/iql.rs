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
//! The policy is CORL's Gaussian one: mean `M·tanh(μ(s))`, a learned
//! state-independent `log σ` clamped to `[−20, 2]`, the density taken in
//! normalised action units (`a/M`, as TD3+BC's BC term is); with
//! `iql_deterministic` it is `π(s)` and `−log π` becomes `‖(π(s) − a)/M‖²`.
//! The actor's learning rate decays by a cosine to 0 over `learner.steps`
//! updates (CORL's `CosineAnnealingLR`). The log-std vector is the bias of
//! a zero-input linear layer (`log_std`), so it is checkpointed and
//! optimised as the networks are, and its weight stays 0. CORL averages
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

use super::config::{check_value, Config};
use super::core::{Core, Kind, Learner, Parts, UpdateStats};
use super::policy::Policy;
use super::snapshot::{uwac_weights_and_vars, CriticSnapshot, UwacSpec};
use super::specs::dropout_critic_spec;
use super::twin::{mean_weight, TwinCritic};
use crate::nn::concat_rows as concat;
use crate::nn::{Activation, Adam, Mlp, MlpSpec, Needs, Pass};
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
    pub gamma: f64,
    pub tau: f64,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub value_lr: f64,
    /// Updates over which the actor's learning rate decays to 0.
    pub max_steps: u64,
    /// `c` of the TD target `c·r + γ V(s')`.
    pub reward_scale: f64,
    pub hidden: Vec<usize>,
    pub activation: Activation,
    pub dropout: f64,
    pub dropout_on_input: bool,
    pub uncertainty_weighting: bool,
    pub uwac_beta: f64,
    pub uwac_w_max: f64,
    pub uwac_mc_samples: usize,
}

impl Default for IqlParams {
    fn default() -> Self {
        IqlParams {
            expectile: 0.7,
            temperature: 3.0,
            exp_adv_max: 100.0,
            deterministic: false,
            gamma: 0.99,
            tau: 0.005,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            value_lr: 3e-4,
            max_steps: 1_000_000,
            reward_scale: 1.0,
            hidden: vec![256, 256],
            activation: Activation::Relu,
            dropout: 0.1,
            dropout_on_input: false,
            uncertainty_weighting: false,
            uwac_beta: 1.0,
            uwac_w_max: 1.5,
            uwac_mc_samples: 10,
        }
    }
}

/// CORL's bounds on the Gaussian policy's `log σ`.
const LOG_STD_MIN: f32 = -20.0;
const LOG_STD_MAX: f32 = 2.0;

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
        let (h, act) = (&params.hidden, params.activation);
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
        let ls_spec = MlpSpec {
            input: 1,
            hidden: Vec::new(),
            output: act_dim,
            activation: act,
            tanh_output_scale: None,
            dropout: 0.0,
            dropout_on_input: false,
            layer_norm: false,
        };
        let mut log_std = Mlp::new(ls_spec, seed.wrapping_add(4));
        log_std.set_params(&[vec![0.0; act_dim], vec![0.0; act_dim]]);
        let value_spec = dropout_critic_spec(obs_dim, h, act, params.dropout, params.dropout_on_input);
        let critic_spec = dropout_critic_spec(obs_dim + act_dim, h, act, params.dropout, params.dropout_on_input);
        Iql {
            actor: Mlp::new(actor_spec, seed.wrapping_add(1)),
            log_std,
            value: Mlp::new(value_spec, seed.wrapping_add(5)),
            critics: TwinCritic::new(critic_spec, [seed.wrapping_add(2), seed.wrapping_add(3)], params.critic_lr),
            actor_opt: Adam::new(params.actor_lr as f32),
            log_std_opt: Adam::new(params.actor_lr as f32),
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
        self.params.actor_lr * 0.5 * (1.0 + (std::f64::consts::PI * frac).cos())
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
        let (n, ad) = (b.n, self.core.act_dim);
        let m = self.core.max_action;
        let lr = self.actor_lr_at(self.core.steps - 1) as f32;
        self.actor_opt.lr = lr;
        self.log_std_opt.lr = lr;
        let raw_ls = self.log_std.forward(&[0.0], 1, Pass::Mean);
        let ls: Vec<f32> = raw_ls.iter().map(|v| v.clamp(LOG_STD_MIN, LOG_STD_MAX)).collect();
        let mut ls_grad = vec![0.0f32; ad];
        let mut loss = 0.0f64;
        let det = self.params.deterministic;
        let half_ln_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        let v = self.actor.vjp_for(Needs::Params, &b.obs, n, Pass::Mean, |pi| {
            let mut g = vec![0.0f32; n * ad];
            for (i, &ea) in exp_adv.iter().enumerate().take(n) {
                let w = ea as f64 / n as f64;
                for d in 0..ad {
                    let e = i * ad + d;
                    let diff = ((b.action[e] - pi[e]) / m) as f64;
                    if det {
                        loss += w * diff * diff;
                        g[e] = (-2.0 * w * diff / m as f64) as f32;
                    } else {
                        let var = (2.0 * ls[d] as f64).exp();
                        loss += w * (diff * diff / (2.0 * var) + ls[d] as f64 + half_ln_2pi);
                        g[e] = (-w * diff / var / m as f64) as f32;
                        ls_grad[d] += (w * (1.0 - diff * diff / var)) as f32;
                    }
                }
            }
            g
        });
        self.actor_opt.step_grads(&mut self.actor, &v.param_grads);
        if !det {
            for (d, g) in ls_grad.iter_mut().enumerate() {
                if !(LOG_STD_MIN..=LOG_STD_MAX).contains(&raw_ls[d]) {
                    *g = 0.0;
                }
            }
            self.log_std_opt.step_grads(&mut self.log_std, &[vec![0.0; ad], ls_grad]);
        }
        loss
    }
}

impl Learner for Iql {
    fn name(&self) -> &'static str {
        "iql"
    }

    fn core(&self) -> &Core {
        &self.core
    }

    fn core_mut(&mut self) -> &mut Core {
        &mut self.core
    }

    /// One IQL update (value, critics, actor, targets), on whichever network
    /// backend is selected: every gradient goes through [`Mlp::vjp_for`].
    fn update(&mut self, b: &Batch) -> UpdateStats {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        let p = self.params.clone();
        let weights = if p.uncertainty_weighting {
            let snap = self.snapshot(0, Normalizer::identity(od));
            let spec = UwacSpec { mc_samples: p.uwac_mc_samples, beta: p.uwac_beta, w_max: p.uwac_w_max };
            Some(uwac_weights_and_vars(&snap, b, &spec, &mut self.core.rng).0)
        } else {
            None
        };
        let x = concat(&b.obs, od, &b.action, ad, n);
        let (tq1, tq2) = self.critics.target_values(&x, n);
        let q_hat: Vec<f32> = tq1.iter().zip(&tq2).map(|(a, b)| a.min(*b)).collect();
        let next_v = self.value.forward(&b.next_obs, n, Pass::Mean);
        let (value_loss, adv) = self.update_value(&b.obs, n, &q_hat);
        let (c, g) = (p.reward_scale as f32, p.gamma as f32);
        let target: Vec<f32> = (0..n).map(|i| c * b.reward[i] + g * b.not_done[i] * next_v[i]).collect();
        let (critic_loss, q_sum) = self.critics.train_td(&x, n, &target, weights.as_deref(), &mut self.core.rng);
        self.core.steps += 1;
        let beta = p.temperature as f32;
        let cap = p.exp_adv_max as f32;
        let exp_adv: Vec<f32> = adv.iter().map(|&u| (beta * u).exp().min(cap)).collect();
        let actor_loss = self.update_actor(b, &exp_adv);
        self.critics.polyak(p.tau as f32);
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
        let mut s = self.critics.snapshot(version, Policy::Deterministic(self.actor.clone()), normalizer, self.params.gamma);
        s.target_value = Some(self.value.clone());
        s
    }

    /// The Gaussian's mean, `M·tanh(μ(s))`.
    fn policy(&self) -> Policy {
        Policy::Deterministic(self.actor.clone())
    }

    fn parts_mut(&mut self) -> Parts<'_> {
        let (nets, opts) = self.critics.parts_mut();
        let mut p = Parts {
            nets: vec![("actor", &mut self.actor), ("log_std", &mut self.log_std), ("value", &mut self.value)],
            scalars: Vec::new(),
            optimizers: vec![("actor", &mut self.actor_opt), ("log_std", &mut self.log_std_opt), ("value", &mut self.value_opt)],
        };
        p.nets.extend(nets);
        p.optimizers.extend(opts);
        p
    }

    fn critics(&self) -> &TwinCritic {
        &self.critics
    }
}

/// The `[learner]` table's IQL (Iql's parameters from it).
impl Config {
    /// IQL hyperparameters.
    pub fn iql_params(&self) -> IqlParams {
        let d = IqlParams::default();
        let (actor_lr, critic_lr, hidden) = self.shared_or(d.actor_lr, d.critic_lr, d.hidden);
        IqlParams {
            expectile: self.iql_expectile,
            temperature: self.iql_temperature,
            exp_adv_max: self.iql_exp_adv_max,
            deterministic: self.iql_deterministic,
            gamma: self.gamma,
            tau: self.tau,
            actor_lr,
            critic_lr,
            value_lr: self.value_lr,
            max_steps: self.steps,
            reward_scale: self.reward_scale.unwrap_or(1.0),
            hidden,
            activation: self.activation,
            dropout: self.dropout(),
            dropout_on_input: self.dropout_on_input,
            uncertainty_weighting: self.uncertainty_weighting,
            uwac_beta: self.uwac_beta,
            uwac_w_max: self.uwac_w_max,
            uwac_mc_samples: self.uwac_mc_samples,
        }
    }
}

/// `algo = "iql"`.
pub struct IqlKind;

impl Kind for IqlKind {
    fn label(&self) -> &'static str {
        "IQL"
    }

    fn defaults(&self) -> (f64, f64, Vec<usize>) {
        let d = IqlParams::default();
        (d.actor_lr, d.critic_lr, d.hidden)
    }

    fn problems(&self, cfg: &Config, p: &mut Vec<String>) {
        check_value(p, "iql_expectile", cfg.iql_expectile, cfg.iql_expectile > 0.0 && cfg.iql_expectile < 1.0, "must be in (0, 1)");
        check_value(p, "iql_temperature", cfg.iql_temperature, cfg.iql_temperature >= 0.0, "must be ≥ 0");
        check_value(p, "iql_exp_adv_max", cfg.iql_exp_adv_max, cfg.iql_exp_adv_max > 0.0, "must be > 0");
        check_value(p, "value_lr", cfg.value_lr, cfg.value_lr > 0.0, "must be > 0");
        if let Some(c) = cfg.reward_scale {
            check_value(p, "reward_scale", c, c > 0.0, "must be > 0");
        }
    }

    fn build(&self, cfg: &Config, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner> {
        Box::new(Iql::new(cfg.iql_params(), obs_dim, act_dim, max_action, seed))
    }
}
