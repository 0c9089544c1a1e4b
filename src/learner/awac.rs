//! AWAC, advantage-weighted actor-critic (Nair et al. 2020), with CORL's
//! offline settings.
//!
//! One update on a batch `(s, a, r, s', not_done)` of normalised states:
//!
//! ```text
//! ã'  ~ clip(N(μ(s'), (M·σ)²), ±M)                            (a sample of π)
//! y   = r + γ · not_done · min(Q'_1(s', ã'), Q'_2(s', ã'))   (target critics, mean pass)
//! L_Q = mean w (Q_1(s,a) − y)² + mean w (Q_2(s,a) − y)²      (dropout on)
//! ã   ~ clip(N(μ(s), (M·σ)²), ±M)
//! A   = min(Q_1, Q_2)(s, a) − min(Q_1, Q_2)(s, ã)            (updated critics, mean pass)
//! L_π = mean min(exp(A / λ), exp_adv_max) · (−log π(a | s))  (A detached)
//! targets ← τ·online + (1 − τ)·targets                        (every step)
//! ```
//!
//! As CORL's `awac.py`: actor and critics 256-256-256 with ReLU, Adam 3e-4
//! for both, batch 256, γ = 0.99, τ = 0.005, `exp_adv_max` = 100; the
//! policy is a Gaussian with an unsquashed mean `μ(s)` and a learned
//! state-independent `log σ` clamped to `[−20, 2]` ([`super::gaussian`],
//! the density in normalised action units `a/M`), and it acts with its
//! mean. λ (`awac_lambda`) defaults to 1/3, the value CORL's configurations
//! give the Gym locomotion datasets (its script's own default is 1). The
//! critics' update comes first and the actor's advantages use the updated
//! critics, as CORL orders them.
//!
//! **Uncertainty.** AWAC's TD target samples `ã'` from the policy; UADA's
//! variance (Eq. 3) and UWAC's weights take `T` MC-dropout passes of the
//! target critics at the policy's mean action `μ(s')`, so that dropout is
//! the only source of spread, as for the other learners.

use super::common::Common;
use super::config::{check_value, Config};
use super::core::{core_accessors, BenchSpec, Core, Define, Learner, Parts, UpdateStats};
use super::gaussian::{log_std_net, sample_clipped, weighted_nll_step, Head};
use super::keys::OwnKeys;
use super::policy::Policy;
use super::snapshot::CriticSnapshot;
use super::specs::plain_spec;
use super::twin::{mean_weight, TwinCritic};
use super::uwac;
use crate::nn::concat_rows as concat;
use crate::nn::{Adam, Mlp};
use crate::replay::{Batch, Normalizer};

/// AWAC's own `[learner]` keys (defaults: CORL's locomotion settings).
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct AwacKeys {
    /// λ, the temperature of the advantage weights `exp(A / λ)`.
    pub awac_lambda: f64,
    /// Clip of the advantage weights.
    pub awac_exp_adv_max: f64,
}

impl Default for AwacKeys {
    fn default() -> Self {
        AwacKeys { awac_lambda: 1.0 / 3.0, awac_exp_adv_max: 100.0 }
    }
}

impl OwnKeys for AwacKeys {
    fn problems(&self, p: &mut Vec<String>) {
        check_value(p, "awac_lambda", self.awac_lambda, self.awac_lambda > 0.0, "must be > 0");
        check_value(p, "awac_exp_adv_max", self.awac_exp_adv_max, self.awac_exp_adv_max > 0.0, "must be > 0");
    }
}

/// AWAC hyperparameters.
#[derive(Debug, Clone, PartialEq)]
pub struct AwacParams {
    pub lambda: f64,
    pub exp_adv_max: f64,
    /// The keys every learner shares.
    pub common: Common,
}

impl AwacParams {
    /// AWAC's parameters from a `[learner]` table and its own keys.
    pub fn from_config(cfg: &Config, k: &AwacKeys) -> AwacParams {
        AwacParams { lambda: k.awac_lambda, exp_adv_max: k.awac_exp_adv_max, common: Common::from_config(cfg, &Define::defaults(&KIND)) }
    }
}

/// An AWAC agent.
#[derive(Debug, Clone)]
pub struct Awac {
    pub params: AwacParams,
    pub core: Core,
    /// The Gaussian's mean `μ(s)`.
    pub actor: Mlp,
    /// Its bias is the policy's `log σ`.
    pub log_std: Mlp,
    pub critics: TwinCritic,
    actor_opt: Adam,
    log_std_opt: Adam,
}

impl Awac {
    /// A fresh agent; all random draws derive from `seed`.
    pub fn new(params: AwacParams, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Self {
        let (h, act) = (&params.common.hidden, params.common.activation);
        let critic = params.common.critic_spec(obs_dim + act_dim);
        Awac {
            actor: Mlp::new(plain_spec(obs_dim, h, act_dim, act, None), seed.wrapping_add(1)),
            log_std: log_std_net(act_dim, act, seed.wrapping_add(4)),
            critics: TwinCritic::new(critic, [seed.wrapping_add(2), seed.wrapping_add(3)], params.common.critic_lr),
            actor_opt: Adam::new(params.common.actor_lr as f32),
            log_std_opt: Adam::new(params.common.actor_lr as f32),
            core: Core::new(obs_dim, act_dim, max_action, seed ^ 0xA3AC),
            params,
        }
    }

    /// `min(Q_1, Q_2)` of the online critics (mean pass) at `(s, a)`.
    fn min_q(&self, obs: &[f32], act: &[f32], n: usize) -> Vec<f32> {
        let x = concat(obs, self.core.obs_dim, act, self.core.act_dim, n);
        let (q1, q2) = self.critics.online_values(&x, n);
        q1.iter().zip(&q2).map(|(a, b)| a.min(*b)).collect()
    }
}

impl Learner for Awac {
    core_accessors!("awac");

    /// One AWAC update (critics, actor, targets), on whichever network
    /// backend is selected: every gradient goes through `Mlp::vjp_for`.
    fn update(&mut self, b: &Batch) -> UpdateStats {
        let (n, od, ad, m) = (b.n, self.core.obs_dim, self.core.act_dim, self.core.max_action);
        let snap = self.params.common.uwac.is_some().then(|| self.snapshot(0, Normalizer::identity(od)));
        let weights = uwac::weights(snap, b, self.params.common.uwac.as_ref(), &mut self.core.rng);
        let next_a = sample_clipped(&self.actor, &self.log_std, &b.next_obs, n, m, &mut self.core.rng);
        let xn = concat(&b.next_obs, od, &next_a, ad, n);
        let (tq1, tq2) = self.critics.target_values(&xn, n);
        let g = self.params.common.gamma as f32;
        let target: Vec<f32> = (0..n).map(|i| b.reward[i] + g * b.not_done[i] * tq1[i].min(tq2[i])).collect();
        let x = concat(&b.obs, od, &b.action, ad, n);
        let (critic_loss, q_sum) = self.critics.train_td(&x, n, &target, weights.as_deref(), &mut self.core.rng);
        self.core.steps += 1;
        let pi_a = sample_clipped(&self.actor, &self.log_std, &b.obs, n, m, &mut self.core.rng);
        let v = self.min_q(&b.obs, &pi_a, n);
        let q = self.min_q(&b.obs, &b.action, n);
        let (lambda, cap) = (self.params.lambda, self.params.exp_adv_max);
        let adv: Vec<f64> = q.iter().zip(&v).map(|(q, v)| (*q - *v) as f64).collect();
        let w: Vec<f32> = adv.iter().map(|a| (a / lambda).exp().min(cap) as f32).collect();
        let head =
            Head { mean: &mut self.actor, mean_opt: &mut self.actor_opt, log_std: &mut self.log_std, log_std_opt: &mut self.log_std_opt };
        let actor_loss = weighted_nll_step(head, &b.obs, &b.action, n, &w, m, false);
        self.critics.polyak(self.params.common.tau as f32);
        let adv_mean = adv.iter().sum::<f64>() / n.max(1) as f64;
        let w_mean = w.iter().map(|v| *v as f64).sum::<f64>() / n.max(1) as f64;
        UpdateStats {
            critic_loss,
            actor_loss: Some(actor_loss),
            q_mean: q_sum / n as f64,
            mean_weight: mean_weight(weights.as_deref()),
            extra: vec![("advantage", adv_mean), ("advantage_weight", w_mean)],
        }
    }

    /// The target critics for `Q'` and the policy's mean as `π'`.
    fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot {
        self.critics.snapshot(version, Policy::Deterministic(self.actor.clone()), normalizer, self.params.common.gamma)
    }

    /// The Gaussian's mean `μ(s)`, as CORL acts.
    fn policy(&self) -> Policy {
        Policy::Deterministic(self.actor.clone())
    }

    fn parts_mut(&mut self) -> Parts<'_> {
        self.critics.parts_after(
            vec![("actor", &mut self.actor), ("log_std", &mut self.log_std)],
            Vec::new(),
            vec![("actor", &mut self.actor_opt), ("log_std", &mut self.log_std_opt)],
        )
    }

    fn critic_hidden(&self) -> Vec<usize> {
        self.critics.hidden()
    }
}

/// `algo = "awac"`.
pub struct AwacKind;

/// The registry's entry for AWAC.
pub const KIND: AwacKind = AwacKind;

impl Define for AwacKind {
    type Keys = AwacKeys;
    const LABEL: &'static str = "AWAC";
    const BENCH: BenchSpec = BenchSpec {
        note: "twin critics and Gaussian actor, advantage weights through the updated critics",
        keys: "",
        jax: true,
        d3rlpy: true,
    };

    fn defaults(&self) -> Common {
        Common::defaults(3e-4, 3e-4, &[256, 256, 256])
    }

    fn build(&self, cfg: &Config, keys: AwacKeys, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner> {
        Box::new(Awac::new(AwacParams::from_config(cfg, &keys), obs_dim, act_dim, max_action, seed))
    }
}
