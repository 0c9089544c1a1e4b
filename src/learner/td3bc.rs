//! TD3+BC (Fujimoto & Gu 2021) with the CORL settings, MC-dropout critics
//! and optional UWAC weighting.
//!
//! One update on a batch `(s, a, r, s', not_done)` of normalised states:
//!
//! ```text
//! ã   = clip(π'(s') + M·clip(N(0, policy_noise²), ±noise_clip), ±M)   (M = max_action)
//! y   = r + γ · not_done · min(Q'_1(s', ã), Q'_2(s', ã))        (mean pass)
//! L_Q = mean w (Q_1(s,a) − y)² + mean w (Q_2(s,a) − y)²          (dropout on)
//! every policy_delay updates:
//!   λ   = α / mean|Q_1(s, π(s))|                                 (detached)
//!   L_π = −λ · mean w Q_1(s, π(s)) + mean ((π(s) − a)/M)²        (mean pass)
//!   targets ← τ·online + (1 − τ)·targets
//! ```
//!
//! The BC term and the target noise are in normalised action units (`a/M`),
//! as the reference code (Fujimoto et al.'s, CORL's) means them: its
//! `policy_noise` and `noise_clip` are multiplied by `max_action`, and its
//! BC term is the same on any range once actions are scaled to ±1 (d3rlpy's
//! `MinMaxActionScaler`). On a ±1 range (MuJoCo) nothing changes; on
//! Pendulum's ±2 the raw-unit BC term would be 4× stronger (α ÷ 4 in effect).
//!
//! With `behavior_cloning = false` the actor loss is plain TD3's,
//! `L_π = −mean w Q_1(s, π(s))` (no λ, no BC term).
//!
//! `w = 1` unless `uncertainty_weighting` is on; then
//! `w = clamp(β / Var, 0, w_max)` with `Var` the MC-dropout variance of the
//! TD target (Eq. 3, `uwac_mc_samples` passes of the target critics).
//! The critics train with dropout, as MC dropout requires; targets and the
//! actor's `Q_1` use the mean pass.

use std::path::Path;

use super::config::Config;
use super::core::{Core, Kind, Learner, Parts, UpdateStats};
use super::policy::Policy;
use super::snapshot::{uwac_weights_and_vars, CriticSnapshot, UwacSpec};
use super::specs::dropout_critic_spec;
use super::twin::{clipped_target, mean_weight, TwinCritic};
use crate::error::{Error, Result};
use crate::nn::concat_rows as concat;
use crate::nn::{Activation, Adam, Checkpoint, MaskRng, Mlp, MlpSpec, Needs, Pass};
use crate::replay::{Batch, Normalizer};

/// TD3+BC hyperparameters (defaults: CORL).
#[derive(Debug, Clone, PartialEq)]
pub struct Td3BcParams {
    pub alpha: f64,
    /// The BC term and λ; `false` is plain TD3 (online training).
    pub behavior_cloning: bool,
    pub gamma: f64,
    pub tau: f64,
    pub policy_noise: f64,
    pub noise_clip: f64,
    pub policy_delay: u64,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub hidden: Vec<usize>,
    pub activation: Activation,
    pub dropout: f64,
    pub dropout_on_input: bool,
    pub uncertainty_weighting: bool,
    pub uwac_beta: f64,
    pub uwac_w_max: f64,
    pub uwac_mc_samples: usize,
}

impl Default for Td3BcParams {
    fn default() -> Self {
        Td3BcParams {
            alpha: 2.5,
            behavior_cloning: true,
            gamma: 0.99,
            tau: 0.005,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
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

impl Td3BcParams {
    /// Every out-of-range value, each naming its key.
    pub fn problems(&self, prefix: &str) -> Vec<String> {
        let mut p = Vec::new();
        let mut check = |key: &str, v: f64, ok: bool, why: &str| {
            if !v.is_finite() || !ok {
                p.push(format!("{prefix}.{key}: {why}, got {v}"));
            }
        };
        check("alpha", self.alpha, self.alpha >= 0.0, "must be ≥ 0");
        check("gamma", self.gamma, (0.0..=1.0).contains(&self.gamma), "must be in [0, 1]");
        check("tau", self.tau, self.tau > 0.0 && self.tau <= 1.0, "must be in (0, 1]");
        check("policy_noise", self.policy_noise, self.policy_noise >= 0.0, "must be ≥ 0");
        check("noise_clip", self.noise_clip, self.noise_clip >= 0.0, "must be ≥ 0");
        check("actor_lr", self.actor_lr, self.actor_lr > 0.0, "must be > 0");
        check("critic_lr", self.critic_lr, self.critic_lr > 0.0, "must be > 0");
        check("dropout", self.dropout, (0.0..1.0).contains(&self.dropout), "must be in [0, 1)");
        check("uwac_beta", self.uwac_beta, self.uwac_beta > 0.0, "must be > 0");
        check("uwac_w_max", self.uwac_w_max, self.uwac_w_max > 0.0, "must be > 0");
        if self.policy_delay == 0 {
            p.push(format!("{prefix}.policy_delay: must be at least 1, got 0"));
        }
        if self.uwac_mc_samples == 0 {
            p.push(format!("{prefix}.uwac_mc_samples: must be at least 1, got 0"));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            p.push(format!("{prefix}.hidden: must list at least one positive width, got {:?}", self.hidden));
        }
        p
    }
}

/// TD3's smoothed target actions `clip(π'(s') + M·clip(N(0, policy_noise²),
/// ±noise_clip), ±M)` for a batch's next states (mean pass; one normal
/// draw per element, in order). TD3+BC and ReBRAC both use it.
pub fn smoothed_target_actions(actor_target: &Mlp, b: &Batch, p: &Td3BcParams, max_action: f32, rng: &mut MaskRng) -> Vec<f32> {
    let mut next_a = actor_target.forward(&b.next_obs, b.n, Pass::Mean);
    for v in next_a.iter_mut() {
        let m = max_action as f64;
        let noise = m * (p.policy_noise * rng.normal()).clamp(-p.noise_clip, p.noise_clip);
        *v = (*v + noise as f32).clamp(-max_action, max_action);
    }
    next_a
}

/// A TD3+BC agent.
#[derive(Debug, Clone)]
pub struct Td3Bc {
    pub params: Td3BcParams,
    pub core: Core,
    pub actor: Mlp,
    pub actor_target: Mlp,
    pub critics: TwinCritic,
    actor_opt: Adam,
}

/// Actor network shape (no dropout) for the given dims.
pub fn actor_spec(params: &Td3BcParams, obs_dim: usize, act_dim: usize, max_action: f32) -> MlpSpec {
    MlpSpec {
        input: obs_dim,
        hidden: params.hidden.clone(),
        output: act_dim,
        activation: params.activation,
        tanh_output_scale: Some(max_action),
        dropout: 0.0,
        dropout_on_input: false,
        layer_norm: false,
    }
}

/// Critic network shape (MC dropout) for the given dims.
pub fn critic_spec(params: &Td3BcParams, obs_dim: usize, act_dim: usize) -> MlpSpec {
    dropout_critic_spec(obs_dim + act_dim, &params.hidden, params.activation, params.dropout, params.dropout_on_input)
}

impl Td3Bc {
    /// A fresh agent; all random draws derive from `seed`.
    pub fn new(params: Td3BcParams, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Self {
        let a_spec = actor_spec(&params, obs_dim, act_dim, max_action);
        let c_spec = critic_spec(&params, obs_dim, act_dim);
        let actor = Mlp::new(a_spec, seed.wrapping_add(1));
        Td3Bc {
            actor_opt: Adam::new(params.actor_lr as f32),
            actor_target: actor.clone(),
            actor,
            critics: TwinCritic::new(c_spec, [seed.wrapping_add(2), seed.wrapping_add(3)], params.critic_lr),
            params,
            core: Core::new(obs_dim, act_dim, max_action, seed ^ 0xA11CE),
        }
    }

    /// UWAC weights `clamp(β / Var, 0, w_max)` for a batch, and the variances.
    pub fn uwac_weights(&mut self, b: &Batch) -> (Vec<f32>, Vec<f64>) {
        let snap = self.snapshot(0, Normalizer::identity(self.core.obs_dim));
        let spec = UwacSpec { mc_samples: self.params.uwac_mc_samples, beta: self.params.uwac_beta, w_max: self.params.uwac_w_max };
        uwac_weights_and_vars(&snap, b, &spec, &mut self.core.rng)
    }

    /// The TD target with policy smoothing (mean passes), shared by both paths.
    fn td_target(&mut self, b: &Batch) -> Vec<f32> {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        let p = &self.params;
        let next_a = smoothed_target_actions(&self.actor_target, b, p, self.core.max_action, &mut self.core.rng);
        let xn = concat(&b.next_obs, od, &next_a, ad, n);
        let (tq1, tq2) = self.critics.target_values(&xn, n);
        clipped_target(&tq1, &tq2, p.gamma, b)
    }

    /// The update through [`Mlp::vjp`]: hand-derived loss gradients, one
    /// forward and one backward per network.
    fn update_fast(&mut self, b: &Batch) -> UpdateStats {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        let p = self.params.clone();
        let weights = if p.uncertainty_weighting { Some(self.uwac_weights(b).0) } else { None };
        let target = self.td_target(b);
        let x = concat(&b.obs, od, &b.action, ad, n);
        let (critic_loss, q_sum) = self.critics.train_td(&x, n, &target, weights.as_deref(), &mut self.core.rng);

        let mut actor_loss = None;
        self.core.steps += 1;
        if self.core.steps.is_multiple_of(p.policy_delay) {
            let critic1 = &self.critics.critic1;
            let max_action = self.core.max_action;
            let w_ref = weights.as_deref();
            let mut loss = 0.0f64;
            let v = self.actor.vjp_for(Needs::Params, &b.obs, n, Pass::Mean, |pi| {
                let xa = concat(&b.obs, od, pi, ad, n);
                let mut lmbda = 1.0f64;
                let q = critic1.vjp_for(Needs::Input, &xa, n, Pass::Mean, |qv| {
                    if p.behavior_cloning {
                        let mean_abs = qv.iter().map(|v| v.abs() as f64).sum::<f64>() / n as f64;
                        lmbda = p.alpha / mean_abs.max(1e-8);
                    }
                    let wq: f64 =
                        qv.iter().enumerate().map(|(i, &v)| w_ref.map_or(1.0, |w| w[i]) as f64 * v as f64).sum::<f64>() / n as f64;
                    loss = -lmbda * wq;
                    (0..n).map(|i| (-lmbda * w_ref.map_or(1.0, |w| w[i]) as f64 / n as f64) as f32).collect()
                });
                // (π − a)²/M²: normalised action units.
                let m2 = max_action * max_action;
                let scale = if p.behavior_cloning { 2.0 / ((n * ad) as f32 * m2) } else { 0.0 };
                let mut bc = 0.0f64;
                let g: Vec<f32> = (0..n * ad)
                    .map(|e| {
                        let (i, d) = (e / ad, e % ad);
                        let diff = pi[e] - b.action[e];
                        bc += (diff * diff) as f64;
                        q.input_grad[i * (od + ad) + od + d] + scale * diff
                    })
                    .collect();
                if p.behavior_cloning {
                    loss += bc / ((n * ad) as f64 * m2 as f64);
                }
                g
            });
            actor_loss = Some(loss);
            self.actor_opt.step_grads(&mut self.actor, &v.param_grads);
            let tau = p.tau as f32;
            self.actor_target.polyak_from(&self.actor, tau);
            self.critics.polyak(tau);
        }
        UpdateStats { critic_loss, actor_loss, q_mean: q_sum / n as f64, mean_weight: mean_weight(weights.as_deref()), extra: Vec::new() }
    }

    /// The update on dfdx's tape (the reference path).
    fn update_graph(&mut self, b: &Batch) -> UpdateStats {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        let p = self.params.clone();
        let weights = if p.uncertainty_weighting { Some(self.uwac_weights(b).0) } else { None };

        // Target with policy smoothing, mean pass.
        let target = self.td_target(b);

        // Critics, trained with dropout; their parameters are disjoint, so
        // each gets its own backward pass.
        let x = concat(&b.obs, od, &b.action, ad, n);
        let mut critic_loss = 0.0;
        let mut q_sum = 0.0;
        for which in 0..2 {
            let (net, opt) = self.critics.pair_mut(which);
            let g = net.graph_input(&x, n, od + ad);
            let q = net.forward_graph(g, Pass::Stochastic(&mut self.core.rng));
            if which == 0 {
                q_sum = q.values().iter().map(|&v| v as f64).sum::<f64>();
            }
            let loss = q.weighted_mse(&target, weights.as_deref());
            critic_loss += loss.values()[0] as f64;
            let grads = loss.backward();
            opt.step(net, &grads);
        }

        let mut actor_loss = None;
        self.core.steps += 1;
        if self.core.steps.is_multiple_of(p.policy_delay) {
            let s = self.actor.graph_input(&b.obs, n, od);
            let pi = self.actor.forward_graph(s, Pass::Mean);
            let m2 = self.core.max_action * self.core.max_action;
            let bc = pi.branch().weighted_mse(&b.action, None).scale(1.0 / m2);
            let s2 = self.actor.graph_input(&b.obs, n, od);
            let q = self.critics.critic1.forward_graph(s2.concat(pi), Pass::Mean);
            let qv = q.values();
            let mean_abs = qv.iter().map(|v| v.abs() as f64).sum::<f64>() / n as f64;
            let loss = if p.behavior_cloning {
                let lmbda = p.alpha / mean_abs.max(1e-8);
                q.weighted_mean(weights.as_deref()).scale(-lmbda as f32) + bc
            } else {
                q.weighted_mean(weights.as_deref()).scale(-1.0)
            };
            actor_loss = Some(loss.values()[0] as f64);
            let grads = loss.backward();
            self.actor_opt.step(&mut self.actor, &grads);

            let tau = p.tau as f32;
            self.actor_target.polyak_from(&self.actor, tau);
            self.critics.polyak(tau);
        }
        UpdateStats { critic_loss, actor_loss, q_mean: q_sum / n as f64, mean_weight: mean_weight(weights.as_deref()), extra: Vec::new() }
    }

    /// Saves all networks, the normalisation and the metadata needed to rebuild them.
    pub fn save(&self, path: &Path, normalizer: &Normalizer, extra: &[(&str, String)]) -> Result<()> {
        let mut ck = Checkpoint::new();
        let c = &self.critics;
        let od = self.core.obs_dim;
        ck.push_net("actor", &self.actor);
        ck.push_net("critic1", &c.critic1);
        ck.push_net("critic2", &c.critic2);
        ck.push_net("target_actor", &self.actor_target);
        ck.push_net("target_critic1", &c.target1);
        ck.push_net("target_critic2", &c.target2);
        ck.push("obs_mean", vec![od], normalizer.mean.clone());
        ck.push("obs_std", vec![od], normalizer.std.clone());
        let hidden = self.params.hidden.iter().map(|h| h.to_string()).collect::<Vec<_>>().join(",");
        let md = &mut ck.metadata;
        md.insert("learner".into(), "td3bc".into());
        md.insert("activation".into(), self.params.activation.name().into());
        md.insert("dropout".into(), self.params.dropout.to_string());
        md.insert("dropout_on_input".into(), self.params.dropout_on_input.to_string());
        md.insert("obs_dim".into(), od.to_string());
        md.insert("act_dim".into(), self.core.act_dim.to_string());
        md.insert("hidden".into(), hidden);
        md.insert("max_action".into(), self.core.max_action.to_string());
        md.insert("gamma".into(), self.params.gamma.to_string());
        md.insert("learner_steps".into(), self.core.steps.to_string());
        md.insert("uada.schema_version".into(), crate::data::schema::SCHEMA_VERSION.to_string());
        for (k, v) in extra {
            md.insert((*k).to_string(), v.clone());
        }
        ck.save(path)
    }

    /// Loads an agent saved by [`Td3Bc::save`] (optimiser state starts fresh).
    pub fn load(path: &Path) -> Result<(Td3Bc, Normalizer, Checkpoint)> {
        let ck = Checkpoint::load(path)?;
        let learner = ck.meta("learner")?;
        if learner != "td3bc" {
            return Err(Error::Checkpoint { path: path.to_path_buf(), message: format!("learner is `{learner}`; expected `td3bc`") });
        }
        let obs_dim: usize = ck.meta_parse("obs_dim")?;
        let act_dim: usize = ck.meta_parse("act_dim")?;
        let max_action: f32 = ck.meta_parse("max_action")?;
        let hidden: Vec<usize> = ck
            .meta("hidden")?
            .split(',')
            .map(|h| h.trim().parse::<usize>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| Error::Checkpoint { path: path.to_path_buf(), message: "metadata `hidden` is not a list of widths".into() })?;
        let activation = match ck.meta("activation")? {
            "relu" => Activation::Relu,
            "tanh" => Activation::Tanh,
            other => {
                return Err(Error::Checkpoint { path: path.to_path_buf(), message: format!("activation `{other}`; expected relu or tanh") })
            }
        };
        let params = Td3BcParams {
            hidden,
            activation,
            dropout: ck.meta_parse("dropout")?,
            dropout_on_input: ck.meta_parse("dropout_on_input")?,
            gamma: ck.meta_parse("gamma")?,
            ..Td3BcParams::default()
        };
        let mut agent = Td3Bc::new(params, obs_dim, act_dim, max_action, 0);
        agent.actor.load_named("actor", &ck)?;
        agent.actor_target.load_named("target_actor", &ck)?;
        for (name, net) in agent.critics.parts_mut().0 {
            net.load_named(name, &ck)?;
        }
        agent.core.steps = ck.meta_parse("learner_steps").unwrap_or(0);
        let normalizer = Normalizer { mean: ck.tensor("obs_mean", &[obs_dim])?, std: ck.tensor("obs_std", &[obs_dim])? };
        Ok((agent, normalizer, ck))
    }
}

impl Learner for Td3Bc {
    fn name(&self) -> &'static str {
        "td3bc"
    }

    fn core(&self) -> &Core {
        &self.core
    }

    fn core_mut(&mut self) -> &mut Core {
        &mut self.core
    }

    /// One TD3+BC update (on the fast network path unless the dfdx backend
    /// is selected, which runs the same update on dfdx's tape).
    fn update(&mut self, b: &Batch) -> UpdateStats {
        match crate::nn::backend() {
            crate::nn::Backend::Fast => self.update_fast(b),
            crate::nn::Backend::Dfdx => self.update_graph(b),
        }
    }

    /// `π'(s')` of the TD target is the target actor (no smoothing noise).
    fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot {
        let next = Policy::Deterministic(self.actor_target.clone());
        self.critics.snapshot(version, next, normalizer, self.params.gamma)
    }

    fn policy(&self) -> Policy {
        Policy::Deterministic(self.actor.clone())
    }

    fn parts_mut(&mut self) -> Parts<'_> {
        let (nets, opts) = self.critics.parts_mut();
        let mut p = Parts {
            nets: vec![("actor", &mut self.actor), ("target_actor", &mut self.actor_target)],
            scalars: Vec::new(),
            optimizers: vec![("actor", &mut self.actor_opt)],
        };
        p.nets.extend(nets);
        p.optimizers.extend(opts);
        p
    }

    fn critics(&self) -> &TwinCritic {
        &self.critics
    }
}

/// The `[learner]` table's TD3+BC (Td3Bc's parameters from it).
impl Config {
    /// TD3+BC hyperparameters.
    pub fn td3bc_params(&self) -> Td3BcParams {
        let d = Td3BcParams::default();
        let (actor_lr, critic_lr, hidden) = self.shared_or(d.actor_lr, d.critic_lr, d.hidden);
        Td3BcParams {
            alpha: self.alpha,
            behavior_cloning: self.behavior_cloning,
            gamma: self.gamma,
            tau: self.tau,
            policy_noise: self.policy_noise,
            noise_clip: self.noise_clip,
            policy_delay: self.policy_delay,
            actor_lr,
            critic_lr,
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

/// `algo = "td3bc"`.
pub struct Td3BcKind;

impl Kind for Td3BcKind {
    fn label(&self) -> &'static str {
        "TD3+BC"
    }

    fn defaults(&self) -> (f64, f64, Vec<usize>) {
        let d = Td3BcParams::default();
        (d.actor_lr, d.critic_lr, d.hidden)
    }

    fn problems(&self, cfg: &Config, p: &mut Vec<String>) {
        let _ = (cfg, p); // TD3+BC has no keys of its own beyond the shared ones
    }

    fn build(&self, cfg: &Config, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner> {
        Box::new(Td3Bc::new(cfg.td3bc_params(), obs_dim, act_dim, max_action, seed))
    }
}
