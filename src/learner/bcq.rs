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

use crate::nn::concat_rows as concat;
use super::snapshot::CriticSnapshot;
use crate::nn::{Activation, Adam, MaskRng, Mlp, Needs, Pass};
use crate::replay::{Batch, Normalizer};

use super::common::{
    mean_weight, plain_spec, repeat_each, soft_clipped_target, train_critics, uwac_weights, Policy, Vae,
};
use super::UpdateStats;

/// BCQ hyperparameters (defaults: Fujimoto et al. 2019).
#[derive(Debug, Clone, PartialEq)]
pub struct BcqParams {
    pub gamma: f64,
    pub tau: f64,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub vae_lr: f64,
    pub hidden: Vec<usize>,
    pub vae_hidden: Vec<usize>,
    /// Latent width (default `2·act_dim`).
    pub latent_dim: Option<usize>,
    pub activation: Activation,
    pub dropout: f64,
    pub dropout_on_input: bool,
    /// Perturbation bound `φ` (a share of `M`).
    pub phi: f64,
    /// `λ` of the soft clipped double-Q target.
    pub lmbda: f64,
    /// Decoded candidates per next state in the target.
    pub n_samples: usize,
    /// Decoded candidates when acting.
    pub eval_candidates: usize,
    pub uncertainty_weighting: bool,
    pub uwac_beta: f64,
    pub uwac_w_max: f64,
    pub uwac_mc_samples: usize,
}

impl Default for BcqParams {
    fn default() -> Self {
        BcqParams {
            gamma: 0.99,
            tau: 0.005,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            vae_lr: 1e-3,
            hidden: vec![400, 300],
            vae_hidden: vec![750, 750],
            latent_dim: None,
            activation: Activation::Relu,
            dropout: 0.1,
            dropout_on_input: false,
            phi: 0.05,
            lmbda: 0.75,
            n_samples: 10,
            eval_candidates: 10,
            uncertainty_weighting: false,
            uwac_beta: 1.0,
            uwac_w_max: 1.5,
            uwac_mc_samples: 10,
        }
    }
}

/// A BCQ agent.
#[derive(Debug, Clone)]
pub struct Bcq {
    pub params: BcqParams,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub max_action: f32,
    /// Perturbation network `ξ` on `[s, a]`, output `φ·M·tanh(·)`.
    pub actor: Mlp,
    pub actor_target: Mlp,
    pub critic1: Mlp,
    pub critic2: Mlp,
    pub critic1_target: Mlp,
    pub critic2_target: Mlp,
    pub vae: Vae,
    actor_opt: Adam,
    critic1_opt: Adam,
    critic2_opt: Adam,
    rng: MaskRng,
    steps: u64,
}

impl Bcq {
    /// A fresh agent; all random draws derive from `seed`.
    pub fn new(params: BcqParams, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Self {
        let latent = params.latent_dim.unwrap_or(2 * act_dim);
        let actor = Mlp::new(
            plain_spec(
                obs_dim + act_dim,
                &params.hidden,
                act_dim,
                params.activation,
                Some((params.phi as f32) * max_action),
            ),
            seed.wrapping_add(1),
        );
        let c_spec = super::common::dropout_critic_spec(
            obs_dim + act_dim,
            &params.hidden,
            params.activation,
            params.dropout,
            params.dropout_on_input,
        );
        let critic1 = Mlp::new(c_spec.clone(), seed.wrapping_add(2));
        let critic2 = Mlp::new(c_spec, seed.wrapping_add(3));
        let vae = Vae::new(
            obs_dim,
            act_dim,
            latent,
            &params.vae_hidden,
            params.activation,
            max_action,
            params.vae_lr,
            seed.wrapping_add(4),
        );
        Bcq {
            actor_opt: Adam::new(params.actor_lr as f32),
            critic1_opt: Adam::new(params.critic_lr as f32),
            critic2_opt: Adam::new(params.critic_lr as f32),
            actor_target: actor.clone(),
            critic1_target: critic1.clone(),
            critic2_target: critic2.clone(),
            actor,
            critic1,
            critic2,
            vae,
            params,
            obs_dim,
            act_dim,
            max_action,
            rng: MaskRng::new(seed ^ 0xBC0),
            steps: 0,
        }
    }

    /// Updates done so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    pub(crate) fn set_steps(&mut self, steps: u64) {
        self.steps = steps;
    }

    /// Every optimiser with the name of what it trains (for checkpoints).
    pub(crate) fn optimizers_mut(&mut self) -> Vec<(&'static str, &mut Adam)> {
        let [enc, dec] = self.vae.optimizers_mut();
        vec![
            ("actor", &mut self.actor_opt),
            ("critic1", &mut self.critic1_opt),
            ("critic2", &mut self.critic2_opt),
            ("vae.encoder", enc),
            ("vae.decoder", dec),
        ]
    }

    /// The agent's generator (for checkpoints).
    pub(crate) fn rng_mut(&mut self) -> &mut MaskRng {
        &mut self.rng
    }

    fn policy_with(&self, actor: &Mlp, candidates: usize) -> Policy {
        Policy::Bcq {
            decoder: self.vae.decoder.clone(),
            actor: actor.clone(),
            critic: self.critic1.clone(),
            latent: self.vae.latent,
            act_dim: self.act_dim,
            candidates,
            max_action: self.max_action,
        }
    }

    /// The acting policy.
    pub fn policy(&self) -> Policy {
        self.policy_with(&self.actor, self.params.eval_candidates)
    }

    /// The networks the augmenter needs; `π'(s')` is the BCQ policy with the target perturbation.
    pub fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot {
        CriticSnapshot {
            version,
            critic1: self.critic1.clone(),
            critic2: self.critic2.clone(),
            target_critic1: self.critic1_target.clone(),
            target_critic2: self.critic2_target.clone(),
            next_policy: self.policy_with(&self.actor_target, self.params.eval_candidates),
            normalizer,
            gamma: self.params.gamma,
        }
    }

    /// One BCQ update.
    pub fn update(&mut self, b: &Batch) -> UpdateStats {
        let (n, od, ad) = (b.n, self.obs_dim, self.act_dim);
        let p = self.params.clone();
        let m = self.max_action;
        let weights = if p.uncertainty_weighting {
            let policy = self.policy_with(&self.actor_target, p.eval_candidates);
            Some(uwac_weights(
                [&self.critic1, &self.critic2, &self.critic1_target, &self.critic2_target],
                policy,
                p.gamma,
                b,
                p.uwac_mc_samples,
                p.uwac_beta,
                p.uwac_w_max,
                &mut self.rng,
            ))
        } else {
            None
        };
        let vae_loss = self.vae.train(&b.obs, &b.action, n, &mut self.rng);

        // Target: K decoded, perturbed candidates per next state.
        let k = p.n_samples;
        let rep = repeat_each(&b.next_obs, od, n, k);
        let dec = self.vae.sample(&rep, n * k, &mut self.rng);
        let xi = self.actor_target.forward(&concat(&rep, od, &dec, ad, n * k), n * k, Pass::Mean);
        let a_next: Vec<f32> = dec.iter().zip(&xi).map(|(&a, &x)| (a + x).clamp(-m, m)).collect();
        let xn = concat(&rep, od, &a_next, ad, n * k);
        let (c1, c2) = (&self.critic1_target, &self.critic2_target);
        let (tq1, tq2) = crate::nn::join(|| c1.forward(&xn, n * k, Pass::Mean), || c2.forward(&xn, n * k, Pass::Mean));
        let target = soft_clipped_target(&tq1, &tq2, k, p.lmbda, p.gamma, b);

        let x = concat(&b.obs, od, &b.action, ad, n);
        let (critic_loss, q_sum) = train_critics(
            [&mut self.critic1, &mut self.critic2],
            [&mut self.critic1_opt, &mut self.critic2_opt],
            &x,
            n,
            &target,
            weights.as_deref(),
            &mut self.rng,
        );

        // Perturbation model: maximise Q_1 of the perturbed decoded action.
        let sampled = self.vae.sample(&b.obs, n, &mut self.rng);
        let xa = concat(&b.obs, od, &sampled, ad, n);
        let critic1 = &self.critic1;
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
                actor_loss = -q
                    .iter()
                    .enumerate()
                    .map(|(i, &v)| (w_ref.map_or(1.0, |w| w[i]) * v) as f64)
                    .sum::<f64>()
                    / n as f64;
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

        let tau = p.tau as f32;
        self.actor_target.polyak_from(&self.actor, tau);
        self.critic1_target.polyak_from(&self.critic1, tau);
        self.critic2_target.polyak_from(&self.critic2, tau);
        self.steps += 1;
        UpdateStats {
            critic_loss,
            actor_loss: Some(actor_loss),
            q_mean: q_sum / n as f64,
            mean_weight: mean_weight(weights.as_deref()),
            extra: vec![("vae_loss", vae_loss)],
        }
    }
}
