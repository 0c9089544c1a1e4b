//! The Gaussian policy head IQL and AWAC train: a mean network and a
//! learned, state-independent `log σ` clamped to CORL's `[−20, 2]`, the
//! density taken in normalised action units (`a/M`), and the
//! advantage-weighted negative log-likelihood step both use.
//!
//! The `log σ` vector is the bias of a zero-input linear layer, so it is
//! checkpointed and optimised as the networks are, and its weight stays 0.

use crate::nn::{Activation, Adam, MaskRng, Mlp, MlpSpec, Needs, Pass};

/// CORL's bounds on the Gaussian policy's `log σ`.
pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;

/// The `log σ` layer: input width 1 (always 0), `act_dim` outputs, all zero.
pub fn log_std_net(act_dim: usize, activation: Activation, seed: u64) -> Mlp {
    let spec = MlpSpec {
        input: 1,
        hidden: Vec::new(),
        output: act_dim,
        activation,
        tanh_output_scale: None,
        dropout: 0.0,
        dropout_on_input: false,
        layer_norm: false,
    };
    let mut net = Mlp::new(spec, seed);
    net.set_params(&[vec![0.0; act_dim], vec![0.0; act_dim]]);
    net
}

/// `(raw, clamped)` `log σ` of the layer.
pub fn log_std_of(log_std: &Mlp) -> (Vec<f32>, Vec<f32>) {
    let raw = log_std.forward(&[0.0], 1, Pass::Mean);
    let clamped = raw.iter().map(|v| v.clamp(LOG_STD_MIN, LOG_STD_MAX)).collect();
    (raw, clamped)
}

/// Actions drawn from `N(μ(s), (M·σ)²)` and clipped to `±M`, for `n` rows
/// of `obs` (μ's mean pass).
pub fn sample_clipped(mean: &Mlp, log_std: &Mlp, obs: &[f32], n: usize, max_action: f32, rng: &mut MaskRng) -> Vec<f32> {
    let ad = mean.spec().output;
    let (_, ls) = log_std_of(log_std);
    let mut a = mean.forward(obs, n, Pass::Mean);
    for (e, v) in a.iter_mut().enumerate() {
        let noise = max_action as f64 * (ls[e % ad] as f64).exp() * rng.normal();
        *v = (*v + noise as f32).clamp(-max_action, max_action);
    }
    a
}

/// The head and its optimisers, as a learner lends them to one step.
pub struct Head<'a> {
    pub mean: &'a mut Mlp,
    pub mean_opt: &'a mut Adam,
    pub log_std: &'a mut Mlp,
    pub log_std_opt: &'a mut Adam,
}

/// One Adam step on `mean_i w_i · (−log π(a_i | s_i))` with `w` given
/// per row (advantage weights); with `deterministic` the loss is
/// `mean_i w_i ‖(π(s_i) − a_i)/M‖²` and `log σ` does not move. Returns
/// the loss.
pub fn weighted_nll_step(head: Head<'_>, obs: &[f32], action: &[f32], n: usize, w_rows: &[f32], m: f32, deterministic: bool) -> f64 {
    let ad = head.mean.spec().output;
    let (raw_ls, ls) = log_std_of(head.log_std);
    let mut ls_grad = vec![0.0f32; ad];
    let mut loss = 0.0f64;
    let half_ln_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let v = head.mean.vjp_for(Needs::Params, obs, n, Pass::Mean, |pi| {
        let mut g = vec![0.0f32; n * ad];
        for (i, &ea) in w_rows.iter().enumerate().take(n) {
            let w = ea as f64 / n as f64;
            for d in 0..ad {
                let e = i * ad + d;
                let diff = ((action[e] - pi[e]) / m) as f64;
                if deterministic {
                    loss += w * diff * diff;
                    g[e] = (-2.0 * w * diff / m as f64) as f32;
                } else {
                    let var = (2.0 * ls[d] as f64).exp();
                    loss += w * (diff * diff / (2.0 * var) + ls[d] as f64 + half_ln_2pi);
                    g[e] = (-w * diff / var / m as f64) as f32;
                    ls_grad[d] += (w * (1.0 - diff * diff / var)) as f32;
                }
            }
        }
        g
    });
    head.mean_opt.step_grads(head.mean, &v.param_grads);
    if !deterministic {
        for (d, g) in ls_grad.iter_mut().enumerate() {
            if !(LOG_STD_MIN..=LOG_STD_MAX).contains(&raw_ls[d]) {
                *g = 0.0;
            }
        }
        head.log_std_opt.step_grads(head.log_std, &[vec![0.0; ad], ls_grad]);
    }
    loss
}
