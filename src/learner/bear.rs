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

use crate::nn::concat_rows as concat;
use super::snapshot::CriticSnapshot;
use crate::nn::{Activation, Adam, MaskRng, Mlp, Needs, Pass};
use crate::replay::{Batch, Normalizer};

use super::common::{
    mean_weight, min_q_action_grad, mmd, plain_spec, repeat_each, soft_clipped_target, tanh_gaussian_sample,
    train_critics, uwac_weights, Kernel, Policy, Vae,
};
use super::UpdateStats;

/// BEAR hyperparameters (defaults: Kumar et al. 2019's code).
#[derive(Debug, Clone, PartialEq)]
pub struct BearParams {
    pub gamma: f64,
    pub tau: f64,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub vae_lr: f64,
    pub lagrange_lr: f64,
    pub hidden: Vec<usize>,
    pub vae_hidden: Vec<usize>,
    pub latent_dim: Option<usize>,
    pub activation: Activation,
    pub dropout: f64,
    pub dropout_on_input: bool,
    pub lmbda: f64,
    /// `K`: sampled actions for the target and for the MMD.
    pub n_samples: usize,
    pub kernel: Kernel,
    pub kernel_sigma: f64,
    /// `ε`: the MMD threshold the dual enforces.
    pub mmd_threshold: f64,
    /// Updates during which the actor minimises only the MMD term.
    pub warmup_steps: u64,
    pub uncertainty_weighting: bool,
    pub uwac_beta: f64,
    pub uwac_w_max: f64,
    pub uwac_mc_samples: usize,
}

impl Default for BearParams {
    fn default() -> Self {
        BearParams {
            gamma: 0.99,
            tau: 0.005,
            actor_lr: 1e-4,
            critic_lr: 3e-4,
            vae_lr: 1e-3,
            lagrange_lr: 1e-3,
            hidden: vec![400, 300],
            vae_hidden: vec![750, 750],
            latent_dim: None,
            activation: Activation::Relu,
            dropout: 0.1,
            dropout_on_input: false,
            lmbda: 0.75,
            n_samples: 10,
            kernel: Kernel::Laplacian,
            kernel_sigma: 20.0,
            mmd_threshold: 0.05,
            warmup_steps: 20_000,
            uncertainty_weighting: false,
            uwac_beta: 1.0,
            uwac_w_max: 1.5,
            uwac_mc_samples: 10,
        }
    }
}

/// A BEAR (or UWAC) agent.
#[derive(Debug, Clone)]
pub struct Bear {
    pub params: BearParams,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub max_action: f32,
    /// Tanh-Gaussian policy: outputs `[μ | raw log σ]`.
    pub actor: Mlp,
    pub actor_target: Mlp,
    pub critic1: Mlp,
    pub critic2: Mlp,
    pub critic1_target: Mlp,
    pub critic2_target: Mlp,
    pub vae: Vae,
    pub log_lagrange: f32,
    actor_opt: Adam,
    critic1_opt: Adam,
    critic2_opt: Adam,
    lagrange_opt: Adam,
    rng: MaskRng,
    steps: u64,
}

impl Bear {
    /// A fresh agent; all random draws derive from `seed`.
    pub fn new(params: BearParams, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Self {
        let latent = params.latent_dim.unwrap_or(2 * act_dim);
        let actor = Mlp::new(
            plain_spec(obs_dim, &params.hidden, 2 * act_dim, params.activation, None),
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
        Bear {
            actor_opt: Adam::new(params.actor_lr as f32),
            critic1_opt: Adam::new(params.critic_lr as f32),
            critic2_opt: Adam::new(params.critic_lr as f32),
            lagrange_opt: Adam::new(params.lagrange_lr as f32),
            actor_target: actor.clone(),
            critic1_target: critic1.clone(),
            critic2_target: critic2.clone(),
            actor,
            critic1,
            critic2,
            vae,
            log_lagrange: 0.0,
            params,
            obs_dim,
            act_dim,
            max_action,
            rng: MaskRng::new(seed ^ 0xBEA),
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
            ("log_lagrange", &mut self.lagrange_opt),
            ("vae.encoder", enc),
            ("vae.decoder", dec),
        ]
    }

    /// The agent's generator (for checkpoints).
    pub(crate) fn rng_mut(&mut self) -> &mut MaskRng {
        &mut self.rng
    }

    fn policy_of(&self, net: &Mlp) -> Policy {
        Policy::TanhGaussian {
            net: net.clone(),
            act_dim: self.act_dim,
            max_action: self.max_action,
        }
    }

    /// The acting policy (mean action).
    pub fn policy(&self) -> Policy {
        self.policy_of(&self.actor)
    }

    /// The networks the augmenter needs; `π'(s')` is the target policy's mean action.
    pub fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot {
        CriticSnapshot {
            version,
            critic1: self.critic1.clone(),
            critic2: self.critic2.clone(),
            target_critic1: self.critic1_target.clone(),
            target_critic2: self.critic2_target.clone(),
            next_policy: self.policy_of(&self.actor_target),
            normalizer,
            gamma: self.params.gamma,
        }
    }

    /// One BEAR update.
    pub fn update(&mut self, b: &Batch) -> UpdateStats {
        let (n, od, ad) = (b.n, self.obs_dim, self.act_dim);
        let p = self.params.clone();
        let m = self.max_action;
        let k = p.n_samples;
        let weights = if p.uncertainty_weighting {
            let policy = self.policy_of(&self.actor_target);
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

        // Target: K samples of π' per next state, soft clipped double Q, max over samples.
        let raw_t = self.actor_target.forward(&b.next_obs, n, Pass::Mean);
        let nxt = tanh_gaussian_sample(&raw_t, n, ad, k, m, &mut self.rng);
        let rep = repeat_each(&b.next_obs, od, n, k);
        let xn = concat(&rep, od, &nxt.action, ad, n * k);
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

        // Actor: Q of one sample plus the Lagrange-weighted MMD to the behaviour model.
        let rep_s = repeat_each(&b.obs, od, n, k);
        let behaviour: Vec<f32> = self.vae.sample(&rep_s, n * k, &mut self.rng).iter().map(|a| a / m).collect();
        let lagrange = self.log_lagrange.exp();
        let use_q = self.steps >= p.warmup_steps;
        let (critic1, critic2, rng) = (&self.critic1, &self.critic2, &mut self.rng);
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
                let first: Vec<f32> = (0..n)
                    .flat_map(|i| s.action[i * k * ad..i * k * ad + ad].iter().copied())
                    .collect();
                let xq = concat(&b.obs, od, &first, ad, n);
                let (g, qmin) = min_q_action_grad([critic1, critic2], &xq, n, od, w_ref);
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
            extra: vec![
                ("vae_loss", vae_loss),
                ("mmd", mmd_mean),
                ("lagrange", lagrange as f64),
            ],
        }
    }
}
