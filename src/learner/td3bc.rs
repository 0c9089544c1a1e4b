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

use super::common::Common;
use super::config::{check_value, Config, DELAYED_ACTOR_KEYS};
use super::core::{core_accessors, BenchSpec, Core, Define, Learner, Parts, UpdateStats};
use super::delayed::{smoothed_target_actions, DelayedActor};
use super::keys::OwnKeys;
use super::policy::Policy;
use super::snapshot::CriticSnapshot;
use super::specs::plain_spec;
use super::twin::{clipped_target, mean_weight, TwinCritic};
use super::uwac;
use crate::nn::concat_rows as concat;
use crate::nn::{Adam, Mlp, MlpSpec, Needs, Pass};
use crate::replay::{Batch, Normalizer};

/// TD3+BC hyperparameters (defaults: CORL).
#[derive(Debug, Clone, PartialEq)]
pub struct Td3BcParams {
    pub alpha: f64,
    /// The BC term and λ; `false` is plain TD3 (online training).
    pub behavior_cloning: bool,
    /// The keys every learner shares.
    pub common: Common,
    /// TD3's delayed, smoothed actor step.
    pub delayed: DelayedActor,
}

impl Default for Td3BcParams {
    fn default() -> Self {
        Td3BcParams {
            alpha: 2.5,
            behavior_cloning: true,
            common: Common::defaults(3e-4, 3e-4, &[256, 256]),
            delayed: DelayedActor::default(),
        }
    }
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
    plain_spec(obs_dim, &params.common.hidden, act_dim, params.common.activation, Some(max_action))
}

/// Critic network shape (MC dropout) for the given dims.
pub fn critic_spec(params: &Td3BcParams, obs_dim: usize, act_dim: usize) -> MlpSpec {
    params.common.critic_spec(obs_dim + act_dim)
}

impl Td3Bc {
    /// A fresh agent; all random draws derive from `seed`.
    pub fn new(params: Td3BcParams, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Self {
        let a_spec = actor_spec(&params, obs_dim, act_dim, max_action);
        let c_spec = critic_spec(&params, obs_dim, act_dim);
        let actor = Mlp::new(a_spec, seed.wrapping_add(1));
        Td3Bc {
            actor_opt: Adam::new(params.common.actor_lr as f32),
            actor_target: actor.clone(),
            actor,
            critics: TwinCritic::new(c_spec, [seed.wrapping_add(2), seed.wrapping_add(3)], params.common.critic_lr),
            params,
            core: Core::new(obs_dim, act_dim, max_action, seed ^ 0xA11CE),
        }
    }

    /// UWAC weights `clamp(β / Var, 0, w_max)` for a batch, and the
    /// variances, at the learner's UWAC settings (the shared keys' defaults
    /// when weighting is off).
    pub fn uwac_weights(&mut self, b: &Batch) -> (Vec<f32>, Vec<f64>) {
        let snap = self.snapshot(0, Normalizer::identity(self.core.obs_dim));
        let spec = self.params.common.uwac.unwrap_or_default();
        uwac::uwac_weights_and_vars(&snap, b, &spec, &mut self.core.rng)
    }

    /// The TD target with policy smoothing (mean passes), shared by both paths.
    fn td_target(&mut self, b: &Batch) -> Vec<f32> {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        let p = &self.params;
        let next_a = smoothed_target_actions(&self.actor_target, b, &p.delayed, self.core.max_action, &mut self.core.rng);
        let xn = concat(&b.next_obs, od, &next_a, ad, n);
        let (tq1, tq2) = self.critics.target_values(&xn, n);
        clipped_target(&tq1, &tq2, p.common.gamma, b)
    }

    /// The update through [`Mlp::vjp_for`]: hand-derived loss gradients,
    /// one forward and one backward per network, on whichever network
    /// backend is selected (dfdx's tape included).
    fn update_once(&mut self, b: &Batch) -> UpdateStats {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        let p = self.params.clone();
        let weights = if p.common.uwac.is_some() { Some(self.uwac_weights(b).0) } else { None };
        let target = self.td_target(b);
        let x = concat(&b.obs, od, &b.action, ad, n);
        let (critic_loss, q_sum) = self.critics.train_td(&x, n, &target, weights.as_deref(), &mut self.core.rng);

        let mut actor_loss = None;
        self.core.steps += 1;
        if p.delayed.trains_actor(self.core.steps) {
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
            let tau = p.common.tau as f32;
            self.actor_target.polyak_from(&self.actor, tau);
            self.critics.polyak(tau);
        }
        UpdateStats { critic_loss, actor_loss, q_mean: q_sum / n as f64, mean_weight: mean_weight(weights.as_deref()), extra: Vec::new() }
    }
}

impl Learner for Td3Bc {
    core_accessors!("td3bc");

    /// One TD3+BC update, on whichever network backend is selected: every
    /// gradient goes through [`Mlp::vjp_for`].
    fn update(&mut self, b: &Batch) -> UpdateStats {
        self.update_once(b)
    }

    /// `π'(s')` of the TD target is the target actor (no smoothing noise).
    fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot {
        let next = Policy::Deterministic(self.actor_target.clone());
        self.critics.snapshot(version, next, normalizer, self.params.common.gamma)
    }

    fn policy(&self) -> Policy {
        Policy::Deterministic(self.actor.clone())
    }

    fn parts_mut(&mut self) -> Parts<'_> {
        self.critics.parts_after(
            vec![("actor", &mut self.actor), ("target_actor", &mut self.actor_target)],
            Vec::new(),
            vec![("actor", &mut self.actor_opt)],
        )
    }

    fn critic_hidden(&self) -> Vec<usize> {
        self.critics.hidden()
    }
}

/// The `[learner]` table's TD3+BC (Td3Bc's parameters from it).
/// TD3+BC's own `[learner]` keys.
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Td3BcKeys {
    /// α of `λ = α / mean|Q|` (2.5, CORL's).
    pub alpha: f64,
    /// The behaviour-cloning term; `false` is plain TD3 (actor loss
    /// `−mean Q`, no λ), which `uada train-online` uses.
    pub behavior_cloning: bool,
}

impl Default for Td3BcKeys {
    fn default() -> Self {
        let d = Td3BcParams::default();
        Td3BcKeys { alpha: d.alpha, behavior_cloning: d.behavior_cloning }
    }
}

impl OwnKeys for Td3BcKeys {
    fn problems(&self, p: &mut Vec<String>) {
        check_value(p, "alpha", self.alpha, self.alpha >= 0.0, "must be ≥ 0");
    }
}

impl Td3BcParams {
    /// TD3+BC's parameters from a `[learner]` table and its own keys.
    pub fn from_config(cfg: &Config, keys: &Td3BcKeys) -> Td3BcParams {
        let d = Td3BcParams::default();
        Td3BcParams {
            alpha: keys.alpha,
            behavior_cloning: keys.behavior_cloning,
            common: Common::from_config(cfg, &d.common),
            delayed: DelayedActor::from_config(cfg),
        }
    }
}

/// `algo = "td3bc"`.
pub struct Td3BcKind;

/// The registry's entry for TD3+BC.
pub const KIND: Td3BcKind = Td3BcKind;

impl Define for Td3BcKind {
    type Keys = Td3BcKeys;
    const LABEL: &'static str = "TD3+BC";
    const READS: &'static [&'static str] = DELAYED_ACTOR_KEYS;
    const BENCH: BenchSpec = BenchSpec { note: "twin critics, delayed actor with the BC term", keys: "", jax: true, d3rlpy: true };

    fn defaults(&self) -> Common {
        Td3BcParams::default().common
    }

    fn shared_problems(&self, cfg: &Config, p: &mut Vec<String>) {
        cfg.delayed_actor_problems(p);
    }

    fn build(&self, cfg: &Config, keys: Td3BcKeys, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner> {
        Box::new(Td3Bc::new(Td3BcParams::from_config(cfg, &keys), obs_dim, act_dim, max_action, seed))
    }
}
