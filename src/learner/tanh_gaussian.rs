//! The tanh-Gaussian policy head of CQL and BEAR (CORL's): reparameterised
//! samples, their log-densities and the hand-derived backward pass.

use crate::nn::MaskRng;

/// CORL's tanh-Gaussian head: `log σ = clamp(raw − 1, −20, 2)`.
pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;
pub const LOG_STD_OFFSET: f32 = -1.0;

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
