//! The acting policies: what evaluation runs and what `π'(s')` is in the
//! TD target whose MC-dropout variance UADA and UWAC measure.

use super::vae::{decode, perturb};
use crate::nn::{concat_rows, repeat_each, MaskRng, Mlp, Pass};

/// How a trained agent picks actions (evaluation, and `π'(s')` in the UADA
/// target uncertainty). Every variant sees normalised states.
// BCQ's variant holds three networks' handles; a policy is built once per
// evaluation or snapshot, so its size does not matter and boxing would only
// add an indirection to every match.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Policy {
    /// `a = π(s)` (TD3+BC's actor).
    Deterministic(Mlp),
    /// The mean action `M·tanh(μ(s))` of a tanh-Gaussian policy (CQL, BEAR).
    TanhGaussian { net: Mlp, act_dim: usize, max_action: f32 },
    /// BCQ: decode `candidates` actions from the VAE (`z ~ N(0, 1)` clipped to
    /// ±0.5), perturb each, keep the one with the highest `Q_1`.
    Bcq { decoder: Mlp, actor: Mlp, critic: Mlp, latent: usize, act_dim: usize, candidates: usize, max_action: f32 },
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
            Policy::Bcq { decoder, actor, critic, latent, act_dim, candidates, max_action } => {
                let (ad, c) = (*act_dim, *candidates);
                let od = obs_n.len() / n.max(1);
                let rep = repeat_each(obs_n, od, n, c);
                let dec = decode(decoder, &rep, od, *latent, n * c, rng);
                let a = perturb(actor, &rep, od, &dec, ad, n * c, *max_action);
                let q = critic.forward(&concat_rows(&rep, od, &a, ad, n * c), n * c, Pass::Mean);
                let mut out = Vec::with_capacity(n * ad);
                for i in 0..n {
                    let best = (0..c).max_by(|&x, &y| q[i * c + x].total_cmp(&q[i * c + y])).unwrap_or(0);
                    let r = i * c + best;
                    out.extend_from_slice(&a[r * ad..(r + 1) * ad]);
                }
                out
            }
        }
    }
}
