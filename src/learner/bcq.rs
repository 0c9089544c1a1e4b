//! BCQ (Fujimoto, Meger & Precup 2019), continuous actions, with the
//! reference code's settings and MC-dropout critics.
//!
//! One update on `(s, a, r, s', not_done)` (normalised states):
//!
//! ```text
//! VAE   ← Adam(recon MSE + 0.5·KL) on (s, a)
//! a'_k  = clamp(G(s') + ξ'(s', G(s')), ±M)            k = 1..K decoded candidates
//! y     = r + γ · not_done · max_k [λ min_j Q'_j(s', a'_k) + (1 − λ) max_j Q'_j(s', a'_k)]
//! L_Q   = Σ_j mean w (Q_j(s, a) − y)²                  (dropout on)
//! L_ξ   = −mean w Q_1(s, clamp(G(s) + ξ(s, G(s)), ±M))  (mean pass)
//! targets (critics and ξ) ← τ online + (1 − τ) targets
//! ```
//!
//! `ξ(s, a) = φ·M·tanh(f(s, a))`, so a perturbed action is never more than
//! `φ·M` from the decoded one in any dimension. Acting decodes
//! `eval_candidates` actions, perturbs them and takes the best under `Q_1`.

use super::common::Common;
use super::config::{check_count, check_value, Config, VAE_KEYS};
use super::core::{core_accessors, BenchSpec, Core, Define, Learner, Parts, UpdateStats};
use super::keys::OwnKeys;
use super::policy::Policy;
use super::snapshot::CriticSnapshot;
use super::specs::plain_spec;
use super::twin::{mean_weight, soft_clipped_target, TwinCritic};
use super::uwac;
use super::vae::{BehaviourVae, Vae};
use crate::nn::concat_rows as concat;
use crate::nn::{repeat_each, Adam, Mlp, Needs, Pass};
use crate::replay::{Batch, Normalizer};

/// BCQ hyperparameters (defaults: Fujimoto et al. 2019).
#[derive(Debug, Clone, PartialEq)]
pub struct BcqParams {
    /// The keys every learner shares.
    pub common: Common,
    /// The behaviour VAE and the target over its decoded candidates.
    pub behaviour: BehaviourVae,
    /// Perturbation bound `φ` (a share of `M`).
    pub phi: f64,
    /// Decoded candidates when acting.
    pub eval_candidates: usize,
}

impl Default for BcqParams {
    fn default() -> Self {
        BcqParams { common: Common::defaults(1e-3, 1e-3, &[400, 300]), behaviour: BehaviourVae::default(), phi: 0.05, eval_candidates: 10 }
    }
}

/// A BCQ agent.
#[derive(Debug, Clone)]
pub struct Bcq {
    pub params: BcqParams,
    pub core: Core,
    /// Perturbation network `ξ` on `[s, a]`, output `φ·M·tanh(·)`.
    pub actor: Mlp,
    pub actor_target: Mlp,
    pub critics: TwinCritic,
    pub vae: Vae,
    actor_opt: Adam,
}

impl Bcq {
    /// A fresh agent; all random draws derive from `seed`.
    pub fn new(params: BcqParams, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Self {
        let actor = Mlp::new(
            plain_spec(obs_dim + act_dim, &params.common.hidden, act_dim, params.common.activation, Some((params.phi as f32) * max_action)),
            seed.wrapping_add(1),
        );
        let c_spec = params.common.critic_spec(obs_dim + act_dim);
        let critics = TwinCritic::new(c_spec, [seed.wrapping_add(2), seed.wrapping_add(3)], params.common.critic_lr);
        let vae = params.behaviour.build(obs_dim, act_dim, params.common.activation, max_action, seed.wrapping_add(4));
        Bcq {
            actor_opt: Adam::new(params.common.actor_lr as f32),
            actor_target: actor.clone(),
            actor,
            critics,
            vae,
            params,
            core: Core::new(obs_dim, act_dim, max_action, seed ^ 0xBC0),
        }
    }

    fn policy_with(&self, actor: &Mlp, candidates: usize) -> Policy {
        Policy::Bcq {
            decoder: self.vae.decoder.clone(),
            actor: actor.clone(),
            critic: self.critics.critic1.clone(),
            latent: self.vae.latent,
            act_dim: self.core.act_dim,
            candidates,
            max_action: self.core.max_action,
        }
    }

    /// One BCQ update.
    fn update_bcq(&mut self, b: &Batch) -> UpdateStats {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        let p = self.params.clone();
        let m = self.core.max_action;
        let snap = p.common.uwac.is_some().then(|| {
            let policy = self.policy_with(&self.actor_target, p.eval_candidates);
            self.critics.snapshot(0, policy, Normalizer::identity(od), p.common.gamma)
        });
        let weights = uwac::weights(snap, b, p.common.uwac.as_ref(), &mut self.core.rng);
        let vae_loss = self.vae.train(&b.obs, &b.action, n, &mut self.core.rng);

        // Target: K decoded, perturbed candidates per next state.
        let k = p.behaviour.n_samples;
        let rep = repeat_each(&b.next_obs, od, n, k);
        let dec = self.vae.sample(&rep, n * k, &mut self.core.rng);
        let xi = self.actor_target.forward(&concat(&rep, od, &dec, ad, n * k), n * k, Pass::Mean);
        let a_next: Vec<f32> = dec.iter().zip(&xi).map(|(&a, &x)| (a + x).clamp(-m, m)).collect();
        let xn = concat(&rep, od, &a_next, ad, n * k);
        let (tq1, tq2) = self.critics.target_values(&xn, n * k);
        let target = soft_clipped_target(&tq1, &tq2, k, p.behaviour.target_lambda, p.common.gamma, b);

        let x = concat(&b.obs, od, &b.action, ad, n);
        let (critic_loss, q_sum) = self.critics.train_td(&x, n, &target, weights.as_deref(), &mut self.core.rng);

        // Perturbation model: maximise Q_1 of the perturbed decoded action.
        let sampled = self.vae.sample(&b.obs, n, &mut self.core.rng);
        let xa = concat(&b.obs, od, &sampled, ad, n);
        let critic1 = &self.critics.critic1;
        let w_ref = weights.as_deref();
        let mut actor_loss = 0.0;
        let v = self.actor.vjp_for(Needs::Params, &xa, n, Pass::Mean, |xi| {
            let mut free = vec![true; n * ad];
            let a: Vec<f32> = sampled
                .iter()
                .zip(xi)
                .enumerate()
                .map(|(e, (&a, &x))| {
                    let v = a + x;
                    free[e] = v.abs() <= m;
                    v.clamp(-m, m)
                })
                .collect();
            let q = critic1.vjp_for(Needs::Input, &concat(&b.obs, od, &a, ad, n), n, Pass::Mean, |q| {
                actor_loss = -q.iter().enumerate().map(|(i, &v)| (w_ref.map_or(1.0, |w| w[i]) * v) as f64).sum::<f64>() / n as f64;
                (0..n).map(|i| -w_ref.map_or(1.0, |w| w[i]) / n as f32).collect()
            });
            (0..n * ad)
                .map(|e| {
                    let (i, d) = (e / ad, e % ad);
                    if free[e] {
                        q.input_grad[i * (od + ad) + od + d]
                    } else {
                        0.0
                    }
                })
                .collect()
        });
        self.actor_opt.step_grads(&mut self.actor, &v.param_grads);

        let tau = p.common.tau as f32;
        self.actor_target.polyak_from(&self.actor, tau);
        self.critics.polyak(tau);
        self.core.steps += 1;
        UpdateStats {
            critic_loss,
            actor_loss: Some(actor_loss),
            q_mean: q_sum / n as f64,
            mean_weight: mean_weight(weights.as_deref()),
            extra: vec![("vae_loss", vae_loss)],
        }
    }
}

impl Learner for Bcq {
    core_accessors!("bcq");

    fn update(&mut self, b: &Batch) -> UpdateStats {
        self.update_bcq(b)
    }

    /// `π'(s')` is the BCQ policy with the target perturbation.
    fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot {
        let next = self.policy_with(&self.actor_target, self.params.eval_candidates);
        self.critics.snapshot(version, next, normalizer, self.params.common.gamma)
    }

    /// Decodes `eval_candidates` actions, perturbs them and takes the best under `Q_1`.
    fn policy(&self) -> Policy {
        self.policy_with(&self.actor, self.params.eval_candidates)
    }

    fn parts_mut(&mut self) -> Parts<'_> {
        let mut p = self.critics.parts_after(
            vec![("actor", &mut self.actor), ("target_actor", &mut self.actor_target)],
            Vec::new(),
            vec![("actor", &mut self.actor_opt)],
        );
        self.vae.push_parts(&mut p);
        p
    }

    fn critic_hidden(&self) -> Vec<usize> {
        self.critics.hidden()
    }
}

/// BCQ's own `[learner]` keys (defaults: Fujimoto et al.'s code).
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct BcqKeys {
    /// Perturbation bound φ (share of the action bound).
    pub bcq_phi: f64,
    /// Candidates decoded when acting.
    pub eval_candidates: usize,
}

impl Default for BcqKeys {
    fn default() -> Self {
        let d = BcqParams::default();
        BcqKeys { bcq_phi: d.phi, eval_candidates: d.eval_candidates }
    }
}

impl OwnKeys for BcqKeys {
    fn problems(&self, p: &mut Vec<String>) {
        check_value(p, "bcq_phi", self.bcq_phi, self.bcq_phi > 0.0 && self.bcq_phi <= 1.0, "must be in (0, 1]");
        check_count(p, "eval_candidates", self.eval_candidates);
    }
}

impl BcqParams {
    /// BCQ's parameters from a `[learner]` table and its own keys.
    pub fn from_config(cfg: &Config, k: &BcqKeys) -> BcqParams {
        let d = BcqParams::default();
        BcqParams {
            common: Common::from_config(cfg, &d.common),
            behaviour: BehaviourVae::from_config(cfg),
            phi: k.bcq_phi,
            eval_candidates: k.eval_candidates,
        }
    }
}

/// `algo = "bcq"`.
pub struct BcqKind;

/// The registry's entry for BCQ.
pub const KIND: BcqKind = BcqKind;

impl Define for BcqKind {
    type Keys = BcqKeys;
    const LABEL: &'static str = "BCQ";
    const READS: &'static [&'static str] = VAE_KEYS;
    const SMALL: &'static str = "vae_hidden = [16, 16]\nn_samples = 3";
    const BENCH: BenchSpec = BenchSpec { note: "VAE [750, 750], 10 sampled actions per state", keys: "", jax: false, d3rlpy: false };

    fn defaults(&self) -> Common {
        BcqParams::default().common
    }

    fn shared_problems(&self, cfg: &Config, p: &mut Vec<String>) {
        cfg.vae_problems(p);
    }

    fn build(&self, cfg: &Config, keys: BcqKeys, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner> {
        Box::new(Bcq::new(BcqParams::from_config(cfg, &keys), obs_dim, act_dim, max_action, seed))
    }
}
