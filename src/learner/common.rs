//! Pieces the learners share: the acting policies, the tanh-Gaussian
//! policy head (CQL, BEAR), the behaviour VAE (BCQ, BEAR), the MMD estimate
//! (BEAR) and UWAC weights.
//!
//! Losses that are plain functions of network outputs are differentiated by
//! hand here and pushed through the networks with [`Mlp::vjp`].

use crate::nn::concat_rows;
use super::snapshot::{self, CriticSnapshot, McSpec};
use crate::nn::{Activation, Adam, MaskRng, Mlp, MlpSpec, Needs, Pass};
use crate::replay::{Batch, Normalizer};

/// CORL's tanh-Gaussian head: `log σ = clamp(raw − 1, −20, 2)`.
pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;
pub const LOG_STD_OFFSET: f32 = -1.0;

/// How a trained agent picks actions (evaluation, and `π'(s')` in the UADA
/// target uncertainty). Every variant sees normalised states.
#[derive(Debug, Clone)]
pub enum Policy {
    /// `a = π(s)` (TD3+BC's actor).
    Deterministic(Mlp),
    /// The mean action `M·tanh(μ(s))` of a tanh-Gaussian policy (CQL, BEAR).
    TanhGaussian { net: Mlp, act_dim: usize, max_action: f32 },
    /// BCQ: decode `candidates` actions from the VAE (`z ~ N(0, 1)` clipped to
    /// ±0.5), perturb each, keep the one with the highest `Q_1`.
    Bcq {
        decoder: Mlp,
        actor: Mlp,
        critic: Mlp,
        latent: usize,
        act_dim: usize,
        candidates: usize,
        max_action: f32,
    },
}

impl Policy {
    /// The policy's networks by name (checkpointing a critic snapshot).
    pub fn nets_mut(&mut self) -> Vec<(&'static str, &mut Mlp)> {
        match self {
            Policy::Deterministic(net) => vec![("policy", net)],
            Policy::TanhGaussian { net, .. } => vec![("policy", net)],
            Policy::Bcq { decoder, actor, critic, .. } => {
                vec![("policy.decoder", decoder), ("policy.actor", actor), ("policy.critic", critic)]
            }
        }
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        match self {
            Policy::Deterministic(net) => net.spec().output,
            Policy::TanhGaussian { act_dim, .. } | Policy::Bcq { act_dim, .. } => *act_dim,
        }
    }

    /// Actions for `n` normalised states. Only BCQ draws from `rng`.
    pub fn act(&self, obs_n: &[f32], n: usize, rng: &mut MaskRng) -> Vec<f32> {
        match self {
            Policy::Deterministic(net) => net.forward(obs_n, n, Pass::Mean),
            Policy::TanhGaussian { net, act_dim, max_action } => {
                let raw = net.forward(obs_n, n, Pass::Mean);
                let ad = *act_dim;
                let mut out = Vec::with_capacity(n * ad);
                for i in 0..n {
                    out.extend(raw[i * 2 * ad..i * 2 * ad + ad].iter().map(|&m| max_action * m.tanh()));
                }
                out
            }
            Policy::Bcq {
                decoder,
                actor,
                critic,
                latent,
                act_dim,
                candidates,
                max_action,
            } => {
                let (ad, c) = (*act_dim, *candidates);
                let od = obs_n.len() / n.max(1);
                let rep = repeat_each(obs_n, od, n, c);
                let dec = decode(decoder, &rep, od, *latent, n * c, rng);
                let a = perturb(actor, &rep, od, &dec, ad, n * c, *max_action);
                let q = critic.forward(&concat_rows(&rep, od, &a, ad, n * c), n * c, Pass::Mean);
                let mut out = Vec::with_capacity(n * ad);
                for i in 0..n {
                    let best = (0..c)
                        .max_by(|&x, &y| q[i * c + x].total_cmp(&q[i * c + y]))
                        .unwrap_or(0);
                    let r = i * c + best;
                    out.extend_from_slice(&a[r * ad..(r + 1) * ad]);
                }
                out
            }
        }
    }
}

/// Each of `n` rows of width `d` repeated `k` times in place (`row0, row0, …, row1, …`).
pub fn repeat_each(x: &[f32], d: usize, n: usize, k: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n * k * d);
    for i in 0..n {
        for _ in 0..k {
            out.extend_from_slice(&x[i * d..(i + 1) * d]);
        }
    }
    out
}

/// The VAE decoder's action for each row: `z ~ N(0, 1)` clipped to ±0.5, as BCQ samples.
pub fn decode(decoder: &Mlp, obs_n: &[f32], od: usize, latent: usize, n: usize, rng: &mut MaskRng) -> Vec<f32> {
    let z: Vec<f32> = (0..n * latent)
        .map(|_| (rng.normal() as f32).clamp(-0.5, 0.5))
        .collect();
    decoder.forward(&concat_rows(obs_n, od, &z, latent, n), n, Pass::Mean)
}

/// BCQ's perturbation: `clamp(a + ξ(s, a), ±M)`, where the actor's output is
/// already `φ·M·tanh(·)`.
pub fn perturb(actor: &Mlp, obs_n: &[f32], od: usize, a: &[f32], ad: usize, n: usize, max_action: f32) -> Vec<f32> {
    let xi = actor.forward(&concat_rows(obs_n, od, a, ad, n), n, Pass::Mean);
    a.iter()
        .zip(&xi)
        .map(|(&a, &x)| (a + x).clamp(-max_action, max_action))
        .collect()
}

/// A plain MLP spec (no dropout).
pub fn plain_spec(input: usize, hidden: &[usize], output: usize, activation: Activation, tanh: Option<f32>) -> MlpSpec {
    MlpSpec {
        input,
        hidden: hidden.to_vec(),
        output,
        activation,
        tanh_output_scale: tanh,
        dropout: 0.0,
        dropout_on_input: false,
    }
}

/// An MC-dropout critic on `[s, a]` with one output (every learner's critics).
pub fn dropout_critic_spec(input: usize, hidden: &[usize], activation: Activation, dropout: f64, on_input: bool) -> MlpSpec {
    MlpSpec {
        input,
        hidden: hidden.to_vec(),
        output: 1,
        activation,
        tanh_output_scale: None,
        dropout: dropout as f32,
        dropout_on_input: on_input,
    }
}

/// Reparameterised samples of a tanh-Gaussian policy, `k` per state.
///
/// Sample `r = i·k + j` of state `i`: `u = μ_i + σ_i ξ_r`, `a = M·tanh(u)` and
/// `log π = Σ (−ξ²/2 − log σ − log √(2π) − log(1 − tanh²u))`, the last term
/// computed as `2(log 2 − u − softplus(−2u))` (stable for large `|u|`). The
/// `M` scale's constant Jacobian is left out, as CORL does.
#[derive(Debug, Clone)]
pub struct TanhSample {
    pub n: usize,
    pub k: usize,
    pub act_dim: usize,
    pub max_action: f32,
    pub action: Vec<f32>,
    pub log_prob: Vec<f32>,
    tanh_u: Vec<f32>,
    sigma_xi: Vec<f32>,
    /// Per state and dimension: whether `log σ` was inside its clamp range.
    ls_free: Vec<bool>,
}

fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

/// Draws `k` samples per state from raw head outputs (`n × 2A`: means, then raw log-stds).
pub fn tanh_gaussian_sample(raw: &[f32], n: usize, ad: usize, k: usize, max_action: f32, rng: &mut MaskRng) -> TanhSample {
    let half_ln_2pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
    let ln2 = std::f32::consts::LN_2;
    let mut s = TanhSample {
        n,
        k,
        act_dim: ad,
        max_action,
        action: Vec::with_capacity(n * k * ad),
        log_prob: Vec::with_capacity(n * k),
        tanh_u: Vec::with_capacity(n * k * ad),
        sigma_xi: Vec::with_capacity(n * k * ad),
        ls_free: Vec::with_capacity(n * ad),
    };
    for i in 0..n {
        let row = &raw[i * 2 * ad..(i + 1) * 2 * ad];
        let mut ls = vec![0f32; ad];
        for d in 0..ad {
            let v = row[ad + d] + LOG_STD_OFFSET;
            s.ls_free.push((LOG_STD_MIN..=LOG_STD_MAX).contains(&v));
            ls[d] = v.clamp(LOG_STD_MIN, LOG_STD_MAX);
        }
        for _ in 0..k {
            let mut lp = 0f32;
            for d in 0..ad {
                let xi = rng.normal() as f32;
                let sigma = ls[d].exp();
                let u = row[d] + sigma * xi;
                let t = u.tanh();
                let log_1m_t2 = 2.0 * (ln2 - u - softplus(-2.0 * u));
                lp += -0.5 * xi * xi - ls[d] - half_ln_2pi - log_1m_t2;
                s.action.push(max_action * t);
                s.tanh_u.push(t);
                s.sigma_xi.push(sigma * xi);
            }
            s.log_prob.push(lp);
        }
    }
    s
}

impl TanhSample {
    /// `∂L/∂raw` (`n × 2A`) from `∂L/∂action` (`n·k × A`) and `∂L/∂log π` (`n·k`).
    pub fn backward(&self, dl_da: &[f32], dl_dlogp: Option<&[f32]>) -> Vec<f32> {
        let ad = self.act_dim;
        let mut g = vec![0f32; self.n * 2 * ad];
        for i in 0..self.n {
            for j in 0..self.k {
                let r = i * self.k + j;
                let dlp = dl_dlogp.map(|v| v[r]).unwrap_or(0.0);
                for d in 0..ad {
                    let e = r * ad + d;
                    let t = self.tanh_u[e];
                    // ∂a/∂u = M(1 − t²); ∂log π/∂u = 2t (from −log(1 − tanh²u)).
                    let dl_du = dl_da[e] * self.max_action * (1.0 - t * t) + dlp * 2.0 * t;
                    g[i * 2 * ad + d] += dl_du;
                    if self.ls_free[i * ad + d] {
                        // u depends on log σ through σξ; log π has −log σ directly.
                        g[i * 2 * ad + ad + d] += dl_du * self.sigma_xi[e] - dlp;
                    }
                }
            }
        }
        g
    }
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

impl Vae {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        latent: usize,
        hidden: &[usize],
        activation: Activation,
        max_action: f32,
        lr: f64,
        seed: u64,
    ) -> Self {
        Vae {
            encoder: Mlp::new(plain_spec(obs_dim + act_dim, hidden, 2 * latent, activation, None), seed),
            decoder: Mlp::new(
                plain_spec(obs_dim + latent, hidden, act_dim, activation, Some(max_action)),
                seed.wrapping_add(1),
            ),
            latent,
            obs_dim,
            act_dim,
            enc_opt: Adam::new(lr as f32),
            dec_opt: Adam::new(lr as f32),
        }
    }

    /// The encoder's and decoder's optimisers (for checkpoints).
    pub(crate) fn optimizers_mut(&mut self) -> [&mut Adam; 2] {
        [&mut self.enc_opt, &mut self.dec_opt]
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

/// MMD kernel of BEAR.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Kernel {
    /// `exp(−‖x − y‖₁ / (2σ))`
    Laplacian,
    /// `exp(−‖x − y‖₂² / (2σ))`
    Gaussian,
}

fn kernel_and_grad(x: &[f32], y: &[f32], kernel: Kernel, sigma: f64, grad: Option<&mut [f64]>) -> f64 {
    let dist: f64 = match kernel {
        Kernel::Laplacian => x.iter().zip(y).map(|(a, b)| (a - b).abs() as f64).sum(),
        Kernel::Gaussian => x.iter().zip(y).map(|(a, b)| ((a - b) as f64).powi(2)).sum(),
    };
    let k = (-dist / (2.0 * sigma)).exp();
    if let Some(g) = grad {
        for d in 0..x.len() {
            let diff = (x[d] - y[d]) as f64;
            let ddist = match kernel {
                Kernel::Laplacian => diff.signum() * (diff != 0.0) as i32 as f64,
                Kernel::Gaussian => 2.0 * diff,
            };
            g[d] += -k * ddist / (2.0 * sigma);
        }
    }
    k
}

/// BEAR's MMD between `x` (`kx × d`, the policy's samples) and `y`
/// (`ky × d`, the behaviour model's), `sqrt(K_xx + K_yy − 2K_xy + 1e-6)`
/// with means over all pairs; also returns `∂MMD/∂x`.
pub fn mmd(x: &[f32], y: &[f32], kx: usize, ky: usize, d: usize, kernel: Kernel, sigma: f64) -> (f64, Vec<f32>) {
    let mut gxx = vec![0f64; kx * d];
    let mut gxy = vec![0f64; kx * d];
    let mut kxx = 0.0;
    for j in 0..kx {
        for l in 0..kx {
            let (xj, xl) = (&x[j * d..(j + 1) * d], &x[l * d..(l + 1) * d]);
            // ∂k(x_j, x_l)/∂x_j; the pair (l, j) contributes the same again.
            kxx += kernel_and_grad(xj, xl, kernel, sigma, Some(&mut gxx[j * d..(j + 1) * d]));
        }
    }
    let mut kyy = 0.0;
    for j in 0..ky {
        for l in 0..ky {
            kyy += kernel_and_grad(&y[j * d..(j + 1) * d], &y[l * d..(l + 1) * d], kernel, sigma, None);
        }
    }
    let mut kxy = 0.0;
    for j in 0..kx {
        for l in 0..ky {
            kxy += kernel_and_grad(
                &x[j * d..(j + 1) * d],
                &y[l * d..(l + 1) * d],
                kernel,
                sigma,
                Some(&mut gxy[j * d..(j + 1) * d]),
            );
        }
    }
    let (nxx, nyy, nxy) = ((kx * kx) as f64, (ky * ky) as f64, (kx * ky) as f64);
    let sq = kxx / nxx + kyy / nyy - 2.0 * kxy / nxy;
    let value = (sq + 1e-6).max(1e-12).sqrt();
    let grad = (0..kx * d)
        .map(|e| ((2.0 * gxx[e] / nxx - 2.0 * gxy[e] / nxy) / (2.0 * value)) as f32)
        .collect();
    (value, grad)
}

/// `0.75·min + 0.25·max` of two critics' values (BCQ's and BEAR's soft clipped double Q), for `λ = mix`.
pub fn soft_min(q1: f32, q2: f32, mix: f64) -> f64 {
    let (lo, hi) = if q1 < q2 { (q1, q2) } else { (q2, q1) };
    mix * lo as f64 + (1.0 - mix) * hi as f64
}

/// UWAC weights `clamp(β / Var, 0, w_max)` for a batch, with `Var` the
/// MC-dropout variance of the TD target under `next_policy`.
#[allow(clippy::too_many_arguments)]
pub fn uwac_weights(
    critics: [&Mlp; 4],
    next_policy: Policy,
    gamma: f64,
    b: &Batch,
    mc_samples: usize,
    beta: f64,
    w_max: f64,
    rng: &mut MaskRng,
) -> Vec<f32> {
    let od = b.obs.len() / b.n.max(1);
    let snap = CriticSnapshot {
        version: 0,
        critic1: critics[0].clone(),
        critic2: critics[1].clone(),
        target_critic1: critics[2].clone(),
        target_critic2: critics[3].clone(),
        next_policy,
        normalizer: Normalizer::identity(od),
        gamma,
    };
    let p = McSpec::target(mc_samples);
    let vars = snapshot::uncertainty(&snap, &p, &b.obs, &b.action, &b.reward, &b.next_obs, &b.not_done, b.n, rng);
    vars.iter().map(|&v| uwac_weight(v, beta, w_max) as f32).collect()
}

/// UWAC weight `clamp(β / Var, 0, w_max)`.
pub fn uwac_weight(var: f64, beta: f64, w_max: f64) -> f64 {
    if var <= 0.0 {
        w_max
    } else {
        (beta / var).clamp(0.0, w_max)
    }
}

/// Squared-error loss gradient `∂/∂q mean_i w_i (q_i − y_i)²` and the loss.
pub fn td_grad(q: &[f32], target: &[f32], weights: Option<&[f32]>) -> (f64, Vec<f32>) {
    let n = q.len() as f32;
    let mut loss = 0.0;
    let g = q
        .iter()
        .zip(target)
        .enumerate()
        .map(|(i, (&q, &y))| {
            let w = weights.map(|w| w[i]).unwrap_or(1.0);
            loss += (w * (q - y) * (q - y)) as f64;
            2.0 * w * (q - y) / n
        })
        .collect();
    (loss / n as f64, g)
}

/// One TD step of both critics with dropout on: `L = mean w (Q_j(s, a) − y)²`
/// for each, each with its own Adam. Returns the summed loss and `Σ_i Q_1(s_i, a_i)`.
#[allow(clippy::too_many_arguments)]
pub fn train_critics(
    critics: [&mut Mlp; 2],
    opts: [&mut Adam; 2],
    x: &[f32],
    n: usize,
    target: &[f32],
    weights: Option<&[f32]>,
    rng: &mut MaskRng,
) -> (f64, f64) {
    let ((l1, q1), (l2, _)) = for_both_critics(critics, opts, rng, |_, net, opt, r| {
        let mut loss = 0.0;
        let v = net.vjp_for(Needs::Params, x, n, Pass::Stochastic(r), |q| {
            let (l, g) = td_grad(q, target, weights);
            loss = l;
            g
        });
        opt.step_grads(net, &v.param_grads);
        (loss, v.out)
    });
    (l1 + l2, q1.iter().map(|&q| q as f64).sum::<f64>())
}

/// Runs `train(j, critic_j, optimiser_j, generator)` for both critics, where
/// `train` makes exactly one stochastic pass of its critic and draws nothing
/// else. With a pool of two or more threads on the fast path they run at
/// once, each on its own generator: the second starts where the first one's
/// mask key ends, so the draws (and results) are those of running them one
/// after the other, which is what happens otherwise. Each half keeps its
/// multiplies serial: the halves already keep both cores busy, and every
/// other step of a critic update (activations, masks, gradients of the
/// loss, Adam) is split with them.
pub fn for_both_critics<R: Send>(
    critics: [&mut Mlp; 2],
    opts: [&mut Adam; 2],
    rng: &mut MaskRng,
    train: impl Fn(usize, &mut Mlp, &mut Adam, &mut MaskRng) -> R + Sync,
) -> (R, R) {
    let [c1, c2] = critics;
    let [o1, o2] = opts;
    if rayon::current_num_threads() > 1 && crate::nn::backend() == crate::nn::Backend::Fast {
        let mut r1 = rng.clone();
        let mut r2 = rng.clone();
        r2.discard(c1.mask_draws(0));
        let both = crate::nn::join(|| train(0, c1, o1, &mut r1), || train(1, c2, o2, &mut r2));
        *rng = r2;
        both
    } else {
        let first = train(0, c1, o1, rng);
        (first, train(1, c2, o2, rng))
    }
}

/// BCQ's and BEAR's target: `y_i = r_i + γ · not_done_i · max_k soft_min(Q'_1, Q'_2)`
/// over `k` candidates per state (rows `i·k + j`).
pub fn soft_clipped_target(tq1: &[f32], tq2: &[f32], k: usize, mix: f64, gamma: f64, b: &Batch) -> Vec<f32> {
    (0..b.n)
        .map(|i| {
            let best = (0..k)
                .map(|j| soft_min(tq1[i * k + j], tq2[i * k + j], mix))
                .fold(f64::MIN, f64::max);
            (b.reward[i] as f64 + gamma * b.not_done[i] as f64 * best) as f32
        })
        .collect()
}

/// `∂/∂a` of `−mean_i w_i min_j Q_j(s_i, a_i)` through both critics' mean
/// passes (the subgradient goes to the smaller critic), for rows `x = [s, a]`
/// with `od` state columns; also returns `min_j Q_j` per row.
pub fn min_q_action_grad(critics: [&Mlp; 2], x: &[f32], n: usize, od: usize, weights: Option<&[f32]>) -> (Vec<f32>, Vec<f32>) {
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let q2 = critics[1].forward(x, n, Pass::Mean);
    let mut q1 = Vec::new();
    let v1 = critics[0].vjp_for(Needs::Input, x, n, Pass::Mean, |out| {
        q1 = out.to_vec();
        (0..n).map(|i| if out[i] <= q2[i] { -w(i) / n as f32 } else { 0.0 }).collect()
    });
    let v2 = critics[1].vjp_for(Needs::Input, x, n, Pass::Mean, |out| {
        (0..n).map(|i| if out[i] < q1[i] { -w(i) / n as f32 } else { 0.0 }).collect()
    });
    let width = x.len() / n.max(1);
    let ad = width - od;
    let mut grad = vec![0f32; n * ad];
    for i in 0..n {
        for d in 0..ad {
            let e = i * width + od + d;
            grad[i * ad + d] = v1.input_grad[e] + v2.input_grad[e];
        }
    }
    let qmin = q1.iter().zip(&q2).map(|(a, b)| a.min(*b)).collect();
    (grad, qmin)
}

/// Mean of the UWAC weights (1 when weighting is off).
pub fn mean_weight(weights: Option<&[f32]>) -> f64 {
    weights.map_or(1.0, |w| w.iter().map(|&v| v as f64).sum::<f64>() / w.len().max(1) as f64)
}
