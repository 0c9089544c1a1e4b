//! BEAR (Kumar et al. 2019) with MC-dropout critics; with
//! `uncertainty_weighting = true` it is UWAC (Wu et al. 2021).
//!
//! One update on `(s, a, r, s', not_done)` (normalised states):
//!
//! ```text
//! VAE  ← Adam(recon MSE + 0.5·KL) on (s, a)              (behaviour model)
//! y    = r + γ · not_done · max_k [λ min_j Q'_j(s', a'_k) + (1 − λ) max_j Q'_j(s', a'_k)],
//!        a'_k ~ π'(·|s'), k = 1..K
//! L_Q  = Σ_j mean w (Q_j(s, a) − y)²                       (dropout on)
//! x_k ~ π(·|s) (reparameterised), y_k = G(s)  (K each)
//! MMD  = sqrt(K_xx + K_yy − 2K_xy + 1e-6) on actions / M
//! L_π  = mean_i [w_i (−min_j Q_j(s_i, x_i1)) · [step ≥ warmup] + exp(log λ) · MMD_i]
//! log λ ← Adam(−exp(log λ) · mean(MMD − ε)), clamped to [−5, 10]
//! targets (critics and π) ← τ online + (1 − τ) targets
//! ```
//!
//! Choices: the MMD compares actions scaled into `[−1, 1]` (the reference
//! code compares pre-tanh values; for `M = 1` environments the two differ
//! only by the squashing), the ensemble-std penalty of the reference code's
//! variants is left out, `log λ` starts at 0, and acting uses the policy's
//! mean action `M·tanh(μ(s))`.

use rayon::prelude::*;

use super::common::Common;
use super::config::{check_value, Config, VAE_KEYS};
use super::core::{core_accessors, BenchSpec, Core, Define, Learner, Parts, UpdateStats};
use super::keys::OwnKeys;
use super::mmd::{mmd, Kernel};
use super::policy::Policy;
use super::snapshot::CriticSnapshot;
use super::specs::plain_spec;
use super::tanh_gaussian::tanh_gaussian_sample;
use super::twin::{mean_weight, soft_clipped_target, TwinCritic};
use super::uwac;
use super::vae::{BehaviourVae, Vae};
use crate::nn::concat_rows as concat;
use crate::nn::{repeat_each, Adam, Mlp, Needs, Pass};
use crate::replay::{Batch, Normalizer};

/// BEAR hyperparameters (defaults: Kumar et al. 2019's code).
#[derive(Debug, Clone, PartialEq)]
pub struct BearParams {
    /// The keys every learner shares.
    pub common: Common,
    /// The behaviour VAE and the target; its `n_samples` is `K`, the
    /// sampled actions for the target and for the MMD.
    pub behaviour: BehaviourVae,
    pub lagrange_lr: f64,
    pub kernel: Kernel,
    pub kernel_sigma: f64,
    /// `ε`: the MMD threshold the dual enforces.
    pub mmd_threshold: f64,
    /// Updates during which the actor minimises only the MMD term.
    pub warmup_steps: u64,
}

impl Default for BearParams {
    fn default() -> Self {
        BearParams {
            common: Common::defaults(1e-4, 3e-4, &[400, 300]),
            behaviour: BehaviourVae::default(),
            lagrange_lr: 1e-3,
            kernel: Kernel::Laplacian,
            kernel_sigma: 20.0,
            mmd_threshold: 0.05,
            warmup_steps: 20_000,
        }
    }
}

/// A BEAR (or UWAC) agent.
#[derive(Debug, Clone)]
pub struct Bear {
    pub params: BearParams,
    pub core: Core,
    /// Tanh-Gaussian policy: outputs `[μ | raw log σ]`.
    pub actor: Mlp,
    pub actor_target: Mlp,
    pub critics: TwinCritic,
    pub vae: Vae,
    pub log_lagrange: f32,
    actor_opt: Adam,
    lagrange_opt: Adam,
}

impl Bear {
    /// A fresh agent; all random draws derive from `seed`.
    pub fn new(params: BearParams, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Self {
        let actor = Mlp::new(plain_spec(obs_dim, &params.common.hidden, 2 * act_dim, params.common.activation, None), seed.wrapping_add(1));
        let c_spec = params.common.critic_spec(obs_dim + act_dim);
        let critics = TwinCritic::new(c_spec, [seed.wrapping_add(2), seed.wrapping_add(3)], params.common.critic_lr);
        let vae = params.behaviour.build(obs_dim, act_dim, params.common.activation, max_action, seed.wrapping_add(4));
        Bear {
            actor_opt: Adam::new(params.common.actor_lr as f32),
            lagrange_opt: Adam::new(params.lagrange_lr as f32),
            actor_target: actor.clone(),
            actor,
            critics,
            vae,
            log_lagrange: 0.0,
            params,
            core: Core::new(obs_dim, act_dim, max_action, seed ^ 0xBEA),
        }
    }

    fn policy_of(&self, net: &Mlp) -> Policy {
        Policy::TanhGaussian { net: net.clone(), act_dim: self.core.act_dim, max_action: self.core.max_action }
    }

    /// One BEAR update.
    fn update_bear(&mut self, b: &Batch) -> UpdateStats {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        let p = self.params.clone();
        let m = self.core.max_action;
        let k = p.behaviour.n_samples;
        let snap = p
            .common
            .uwac
            .is_some()
            .then(|| self.critics.snapshot(0, self.policy_of(&self.actor_target), Normalizer::identity(od), p.common.gamma));
        let weights = uwac::weights(snap, b, p.common.uwac.as_ref(), &mut self.core.rng);
        let vae_loss = self.vae.train(&b.obs, &b.action, n, &mut self.core.rng);

        // Target: K samples of π' per next state, soft clipped double Q, max over samples.
        let raw_t = self.actor_target.forward(&b.next_obs, n, Pass::Mean);
        let nxt = tanh_gaussian_sample(&raw_t, n, ad, k, m, &mut self.core.rng);
        let rep = repeat_each(&b.next_obs, od, n, k);
        let xn = concat(&rep, od, &nxt.action, ad, n * k);
        let (tq1, tq2) = self.critics.target_values(&xn, n * k);
        let target = soft_clipped_target(&tq1, &tq2, k, p.behaviour.target_lambda, p.common.gamma, b);

        let x = concat(&b.obs, od, &b.action, ad, n);
        let (critic_loss, q_sum) = self.critics.train_td(&x, n, &target, weights.as_deref(), &mut self.core.rng);

        // Actor: Q of one sample plus the Lagrange-weighted MMD to the behaviour model.
        let rep_s = repeat_each(&b.obs, od, n, k);
        let behaviour: Vec<f32> = self.vae.sample(&rep_s, n * k, &mut self.core.rng).iter().map(|a| a / m).collect();
        let lagrange = self.log_lagrange.exp();
        let use_q = self.core.steps >= p.warmup_steps;
        let (critics, rng) = (&self.critics, &mut self.core.rng);
        let w_ref = weights.as_deref();
        let mut actor_loss = 0.0f64;
        let mut mmd_mean = 0.0f64;
        let v = self.actor.vjp_for(Needs::Params, &b.obs, n, Pass::Mean, |raw| {
            let s = tanh_gaussian_sample(raw, n, ad, k, m, rng);
            let mut dl_da = vec![0f32; n * k * ad];
            // MMD per state, on actions scaled into [−1, 1]; states in
            // parallel, summed in order.
            let per_state: Vec<(f64, Vec<f32>)> = (0..n)
                .into_par_iter()
                .map(|i| {
                    let xs: Vec<f32> = s.action[i * k * ad..(i + 1) * k * ad].iter().map(|a| a / m).collect();
                    let ys = &behaviour[i * k * ad..(i + 1) * k * ad];
                    mmd(&xs, ys, k, k, ad, p.kernel, p.kernel_sigma)
                })
                .collect();
            for (i, (value, g)) in per_state.into_iter().enumerate() {
                mmd_mean += value;
                actor_loss += lagrange as f64 * value / n as f64;
                for (e, gv) in g.iter().enumerate() {
                    dl_da[i * k * ad + e] += lagrange * gv / (m * n as f32);
                }
            }
            mmd_mean /= n as f64;
            if use_q {
                let first: Vec<f32> = (0..n).flat_map(|i| s.action[i * k * ad..i * k * ad + ad].iter().copied()).collect();
                let xq = concat(&b.obs, od, &first, ad, n);
                let (g, qmin) = critics.min_q_action_grad(&xq, n, od, w_ref);
                for i in 0..n {
                    let w = w_ref.map_or(1.0, |w| w[i]) as f64;
                    actor_loss -= w * qmin[i] as f64 / n as f64;
                    for d in 0..ad {
                        dl_da[i * k * ad + d] += g[i * ad + d];
                    }
                }
            }
            s.backward(&dl_da, None)
        });
        self.actor_opt.step_grads(&mut self.actor, &v.param_grads);

        // Dual ascent on λ: L = −λ·mean(MMD − ε), ∂L/∂log λ = −λ·mean(MMD − ε).
        let g = -(lagrange as f64) * (mmd_mean - p.mmd_threshold);
        let mut ll = [vec![self.log_lagrange]];
        self.lagrange_opt.step_slices(&mut ll, &[vec![g as f32]]);
        self.log_lagrange = ll[0][0].clamp(-5.0, 10.0);

        let tau = p.common.tau as f32;
        self.actor_target.polyak_from(&self.actor, tau);
        self.critics.polyak(tau);
        self.core.steps += 1;
        UpdateStats {
            critic_loss,
            actor_loss: Some(actor_loss),
            q_mean: q_sum / n as f64,
            mean_weight: mean_weight(weights.as_deref()),
            extra: vec![("vae_loss", vae_loss), ("mmd", mmd_mean), ("lagrange", lagrange as f64)],
        }
    }
}

impl Learner for Bear {
    core_accessors!("bear");

    fn update(&mut self, b: &Batch) -> UpdateStats {
        self.update_bear(b)
    }

    /// `π'(s')` is the target policy's mean action.
    fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot {
        self.critics.snapshot(version, self.policy_of(&self.actor_target), normalizer, self.params.common.gamma)
    }

    /// The mean action `M·tanh(μ(s))`.
    fn policy(&self) -> Policy {
        self.policy_of(&self.actor)
    }

    fn parts_mut(&mut self) -> Parts<'_> {
        let mut p = self.critics.parts_after(
            vec![("actor", &mut self.actor), ("target_actor", &mut self.actor_target)],
            vec![("log_lagrange", &mut self.log_lagrange)],
            vec![("actor", &mut self.actor_opt)],
        );
        p.optimizers.push(("log_lagrange", &mut self.lagrange_opt));
        self.vae.push_parts(&mut p);
        p
    }

    fn critic_hidden(&self) -> Vec<usize> {
        self.critics.hidden()
    }
}

/// BEAR's own `[learner]` keys (defaults: Kumar et al.'s code).
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct BearKeys {
    /// MMD kernel: `laplacian` or `gaussian`.
    pub mmd_kernel: Kernel,
    /// Kernel width σ.
    pub mmd_sigma: f64,
    /// MMD threshold ε.
    pub mmd_threshold: f64,
    pub lagrange_lr: f64,
    /// Updates that train the actor on the MMD term alone.
    pub warmup_steps: u64,
}

impl Default for BearKeys {
    fn default() -> Self {
        let d = BearParams::default();
        BearKeys {
            mmd_kernel: d.kernel,
            mmd_sigma: d.kernel_sigma,
            mmd_threshold: d.mmd_threshold,
            lagrange_lr: d.lagrange_lr,
            warmup_steps: d.warmup_steps,
        }
    }
}

impl OwnKeys for BearKeys {
    fn problems(&self, p: &mut Vec<String>) {
        check_value(p, "mmd_sigma", self.mmd_sigma, self.mmd_sigma > 0.0, "kernel σ must be > 0");
        check_value(p, "mmd_threshold", self.mmd_threshold, self.mmd_threshold >= 0.0, "must be ≥ 0");
        check_value(p, "lagrange_lr", self.lagrange_lr, self.lagrange_lr > 0.0, "must be > 0");
    }
}

impl BearParams {
    /// BEAR's parameters from a `[learner]` table and its own keys.
    pub fn from_config(cfg: &Config, k: &BearKeys) -> BearParams {
        let d = BearParams::default();
        BearParams {
            common: Common::from_config(cfg, &d.common),
            lagrange_lr: k.lagrange_lr,
            behaviour: BehaviourVae::from_config(cfg),
            kernel: k.mmd_kernel,
            kernel_sigma: k.mmd_sigma,
            mmd_threshold: k.mmd_threshold,
            warmup_steps: k.warmup_steps,
        }
    }
}

/// `algo = "bear"`.
pub struct BearKind;

/// The registry's entry for BEAR.
pub const KIND: BearKind = BearKind;

impl Define for BearKind {
    type Keys = BearKeys;
    const LABEL: &'static str = "BEAR";
    const READS: &'static [&'static str] = VAE_KEYS;
    const SMALL: &'static str = "vae_hidden = [16, 16]\nn_samples = 3\nwarmup_steps = 2";
    const BENCH: BenchSpec =
        BenchSpec { note: "VAE [750, 750], 10 sampled actions per state", keys: "warmup_steps = 0", jax: false, d3rlpy: false };

    fn defaults(&self) -> Common {
        BearParams::default().common
    }

    fn shared_problems(&self, cfg: &Config, p: &mut Vec<String>) {
        cfg.vae_problems(p);
    }

    fn build(&self, cfg: &Config, keys: BearKeys, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner> {
        Box::new(Bear::new(BearParams::from_config(cfg, &keys), obs_dim, act_dim, max_action, seed))
    }
}
