//! The behaviour model of BCQ and BEAR, a conditional VAE on `(s, a)`, and
//! BCQ's decode-then-perturb candidate actions.

use super::config::Config;
use super::parts::Parts;
use super::specs::plain_spec;
use crate::nn::{concat_rows, Activation, Adam, MaskRng, Mlp, Needs, Pass};

/// The VAE decoder's action for each row: `z ~ N(0, 1)` clipped to ±0.5, as BCQ samples.
pub fn decode(decoder: &Mlp, obs_n: &[f32], od: usize, latent: usize, n: usize, rng: &mut MaskRng) -> Vec<f32> {
    let z: Vec<f32> = (0..n * latent).map(|_| (rng.normal() as f32).clamp(-0.5, 0.5)).collect();
    decoder.forward(&concat_rows(obs_n, od, &z, latent, n), n, Pass::Mean)
}

/// BCQ's perturbation: `clamp(a + ξ(s, a), ±M)`, where the actor's output is
/// already `φ·M·tanh(·)`.
pub fn perturb(actor: &Mlp, obs_n: &[f32], od: usize, a: &[f32], ad: usize, n: usize, max_action: f32) -> Vec<f32> {
    let xi = actor.forward(&concat_rows(obs_n, od, a, ad, n), n, Pass::Mean);
    a.iter().zip(&xi).map(|(&a, &x)| (a + x).clamp(-max_action, max_action)).collect()
}

/// The behaviour model of BCQ and BEAR: a conditional VAE on `(s, a)`.
///
/// Encoder `[s, a] → (μ_z, log σ_z)` with `log σ_z` clamped to `[−4, 15]`,
/// decoder `[s, z] → M·tanh(·)`, loss `recon MSE + 0.5·KL` (Fujimoto et al. 2019).
#[derive(Debug, Clone)]
pub struct Vae {
    pub encoder: Mlp,
    pub decoder: Mlp,
    pub latent: usize,
    obs_dim: usize,
    act_dim: usize,
    enc_opt: Adam,
    dec_opt: Adam,
}

/// The behaviour VAE's `[learner]` keys ([`super::config::VAE_KEYS`]),
/// shared by BCQ and BEAR: the VAE's widths, step size and latent width,
/// and the soft clipped double-Q target over the actions it proposes
/// (defaults: Fujimoto et al. 2019's code).
#[derive(Debug, Clone, PartialEq)]
pub struct BehaviourVae {
    /// `vae_lr`.
    pub lr: f64,
    /// `vae_hidden`.
    pub hidden: Vec<usize>,
    /// `latent_dim` (default `2·act_dim`).
    pub latent_dim: Option<usize>,
    /// `target_lambda`: `λ` of the soft clipped double-Q target.
    pub target_lambda: f64,
    /// `n_samples`: sampled actions per next state in the target.
    pub n_samples: usize,
}

impl Default for BehaviourVae {
    fn default() -> Self {
        BehaviourVae { lr: 1e-3, hidden: vec![750, 750], latent_dim: None, target_lambda: 0.75, n_samples: 10 }
    }
}

impl BehaviourVae {
    /// The VAE keys of a `[learner]` table.
    pub fn from_config(cfg: &Config) -> BehaviourVae {
        BehaviourVae {
            lr: cfg.vae_lr,
            hidden: cfg.vae_hidden.clone(),
            latent_dim: cfg.latent_dim,
            target_lambda: cfg.target_lambda,
            n_samples: cfg.n_samples,
        }
    }

    /// A fresh VAE of these settings for `obs_dim` states and `act_dim`
    /// actions bounded by `max_action`, seeded from `seed`.
    pub fn build(&self, obs_dim: usize, act_dim: usize, activation: Activation, max_action: f32, seed: u64) -> Vae {
        let latent = self.latent_dim.unwrap_or(2 * act_dim);
        Vae::new(&VaeSpec { obs_dim, act_dim, latent, hidden: self.hidden.clone(), activation, max_action, lr: self.lr }, seed)
    }
}

/// The shape and step size of a [`Vae`].
#[derive(Debug, Clone, PartialEq)]
pub struct VaeSpec {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub latent: usize,
    pub hidden: Vec<usize>,
    pub activation: Activation,
    pub max_action: f32,
    pub lr: f64,
}

impl Vae {
    /// A fresh VAE; its networks are seeded from `seed`.
    pub fn new(spec: &VaeSpec, seed: u64) -> Self {
        let VaeSpec { obs_dim, act_dim, latent, ref hidden, activation, max_action, lr } = *spec;
        Vae {
            encoder: Mlp::new(plain_spec(obs_dim + act_dim, hidden, 2 * latent, activation, None), seed),
            decoder: Mlp::new(plain_spec(obs_dim + latent, hidden, act_dim, activation, Some(max_action)), seed.wrapping_add(1)),
            latent,
            obs_dim,
            act_dim,
            enc_opt: Adam::new(lr as f32),
            dec_opt: Adam::new(lr as f32),
        }
    }

    /// Adds the encoder and the decoder (`vae.encoder`, `vae.decoder`) and
    /// their optimisers to a learner's checkpointed parts.
    pub(crate) fn push_parts<'a>(&'a mut self, p: &mut Parts<'a>) {
        p.nets.push(("vae.encoder", &mut self.encoder));
        p.nets.push(("vae.decoder", &mut self.decoder));
        p.optimizers.push(("vae.encoder", &mut self.enc_opt));
        p.optimizers.push(("vae.decoder", &mut self.dec_opt));
    }

    /// One training step on `n` rows; returns the loss.
    pub fn train(&mut self, obs_n: &[f32], action: &[f32], n: usize, rng: &mut MaskRng) -> f64 {
        let (od, ad, l) = (self.obs_dim, self.act_dim, self.latent);
        let x = concat_rows(obs_n, od, action, ad, n);
        let decoder = &self.decoder;
        let mut dec_grads = Vec::new();
        let mut loss = 0.0f64;
        let enc = self.encoder.vjp_for(Needs::Params, &x, n, Pass::Mean, |raw| {
            let mut z = vec![0f32; n * l];
            let mut sigma_xi = vec![0f32; n * l];
            let mut sigma = vec![0f32; n * l];
            let mut free = vec![false; n * l];
            let mut kl = 0f64;
            for i in 0..n {
                for d in 0..l {
                    let mu = raw[i * 2 * l + d];
                    let ls_raw = raw[i * 2 * l + l + d];
                    free[i * l + d] = (-4.0..=15.0).contains(&ls_raw);
                    let ls = ls_raw.clamp(-4.0, 15.0);
                    let s = ls.exp();
                    let xi = rng.normal() as f32;
                    z[i * l + d] = mu + s * xi;
                    sigma_xi[i * l + d] = s * xi;
                    sigma[i * l + d] = s;
                    kl += -0.5 * (1.0 + 2.0 * ls as f64 - (mu as f64).powi(2) - (s as f64).powi(2));
                }
            }
            kl /= (n * l) as f64;
            let dx = concat_rows(obs_n, od, &z, l, n);
            let mut recon = 0f64;
            let dec = decoder.vjp(&dx, n, Pass::Mean, |a_hat| {
                let scale = 2.0 / (n * ad) as f32;
                a_hat
                    .iter()
                    .zip(action)
                    .map(|(&p, &t)| {
                        recon += ((p - t) as f64).powi(2);
                        scale * (p - t)
                    })
                    .collect()
            });
            recon /= (n * ad) as f64;
            loss = recon + 0.5 * kl;
            dec_grads = dec.param_grads;
            let m = (n * l) as f32;
            let mut g = vec![0f32; n * 2 * l];
            for i in 0..n {
                for d in 0..l {
                    let dz = dec.input_grad[i * (od + l) + od + d];
                    let mu = raw[i * 2 * l + d];
                    g[i * 2 * l + d] = dz + 0.5 * mu / m;
                    if free[i * l + d] {
                        let s = sigma[i * l + d];
                        g[i * 2 * l + l + d] = dz * sigma_xi[i * l + d] - 0.5 * (1.0 - s * s) / m;
                    }
                }
            }
            g
        });
        self.enc_opt.step_grads(&mut self.encoder, &enc.param_grads);
        self.dec_opt.step_grads(&mut self.decoder, &dec_grads);
        loss
    }

    /// Decoded actions for `n` states (one each), BCQ's clipped latent draw.
    pub fn sample(&self, obs_n: &[f32], n: usize, rng: &mut MaskRng) -> Vec<f32> {
        decode(&self.decoder, obs_n, self.obs_dim, self.latent, n, rng)
    }
}
