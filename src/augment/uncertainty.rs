//! UADA's uncertainty (Eq. 3 of the paper): the MC-dropout variance of
//! the TD target over `T` stochastic passes of a learner's
//! [`CriticSnapshot`], plus the data noise `σ²`. UADA's step size uses it,
//! and so do UWAC's loss weights ([`crate::learner::uwac`]).

use crate::learner::snapshot::CriticSnapshot;
use crate::nn::{concat_rows, MaskRng, Mlp, Pass, Repeat};
use crate::replay::Batch;

/// What the MC-dropout variance measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum UncertaintyOf {
    /// The TD target under dropout of the target critics (Algorithm 1 step 6).
    Target,
    /// `min_j Q_j(s, a)` under dropout of the online critics.
    Q,
}

/// How an MC-dropout variance is estimated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct McSpec {
    /// `T`, stochastic passes per row.
    pub mc_samples: usize,
    /// Inherent data noise `σ²` of Eq. 3.
    pub sigma2: f64,
    pub of: UncertaintyOf,
}

impl McSpec {
    /// The TD target's variance over `mc_samples` passes, `σ² = 0` (UWAC's weights).
    pub fn target(mc_samples: usize) -> McSpec {
        McSpec { mc_samples, sigma2: 0.0, of: UncertaintyOf::Target }
    }
}

/// The rows an MC-dropout variance is estimated on: `n` transitions with
/// normalised states.
#[derive(Debug, Clone, Copy)]
pub struct TdRows<'a> {
    pub obs: &'a [f32],
    pub action: &'a [f32],
    pub reward: &'a [f32],
    pub next_obs: &'a [f32],
    pub not_done: &'a [f32],
    pub n: usize,
}

impl<'a> TdRows<'a> {
    /// Every row of a learner batch.
    pub fn of(b: &'a Batch) -> Self {
        TdRows { obs: &b.obs, action: &b.action, reward: &b.reward, next_obs: &b.next_obs, not_done: &b.not_done, n: b.n }
    }
}

/// Per-row results of the uncertainty estimate.
pub fn mc_variance(samples: &[f64], t: usize, rows: usize, sigma2: f64) -> Vec<f64> {
    // samples laid out [t][row]
    (0..rows)
        .map(|i| {
            let mean = (0..t).map(|k| samples[k * rows + i]).sum::<f64>() / t as f64;
            let msd = (0..t).map(|k| (samples[k * rows + i] - mean).powi(2)).sum::<f64>() / t as f64;
            sigma2 + msd
        })
        .collect()
}

/// `Var` of Eq. 3 for `rows`, with `T = spec.mc_samples` passes.
pub fn uncertainty(snap: &CriticSnapshot, spec: &McSpec, rows: TdRows, rng: &mut MaskRng) -> Vec<f64> {
    let n = rows.n;
    let t = spec.mc_samples;
    if let (UncertaintyOf::Target, Some(value)) = (spec.of, &snap.target_value) {
        let v = value.forward_repeated(rows.next_obs, n, t, Repeat::Blocks, Pass::Stochastic(rng));
        let samples: Vec<f64> = (0..n * t).map(|k| value_sample(snap.gamma, v[k], rows.reward[k % n], rows.not_done[k % n])).collect();
        return mc_variance(&samples, t, n, spec.sigma2);
    }
    let (x, c1, c2) = mc_input(snap, spec, rows, rng);
    let q1 = c1.forward_repeated(&x, n, t, Repeat::Blocks, Pass::Stochastic(rng));
    let q2 = c2.forward_repeated(&x, n, t, Repeat::Blocks, Pass::Stochastic(rng));
    // laid out [t][row]
    let samples: Vec<f64> =
        (0..n * t).map(|k| td_sample(spec, snap.gamma, q1[k], q2[k], rows.reward[k % n], rows.not_done[k % n])).collect();
    mc_variance(&samples, t, n, spec.sigma2)
}

/// [`uncertainty`] with every draw a function of the key and the row's
/// index alone, so a row's `Var` does not depend on the rows estimated with
/// it: rows `0..n` here are rows `row0..row0 + n` of a block keyed by `key`.
/// The `T` passes of a row are consecutive rows of the stacked matrix (row
/// `(row0 + i)·T + t` of the block's), and each critic's masks are those of
/// its own key at those rows ([`Pass::Keyed`]). The offline augmenter
/// relies on this: any split of a file into batches, shards or Ray blocks
/// gives the records of one unsharded run. (BCQ's policy samples its
/// candidate actions from a generator seeded by `key` and `row0`, so only
/// BCQ's rows depend on how they were batched.)
pub fn uncertainty_keyed(snap: &CriticSnapshot, spec: &McSpec, rows: TdRows, key: u64, row0: usize) -> Vec<f64> {
    let n = rows.n;
    let t = spec.mc_samples;
    let keyed = |salt: u64| Pass::Keyed { key: crate::nn::split_key(key, salt), row0: row0 * t };
    // [row][t] here; mc_variance takes [t][row]
    let reorder = |sample: &dyn Fn(usize, usize) -> f64| -> Vec<f64> { (0..n * t).map(|k| sample(k % n, (k % n) * t + k / n)).collect() };
    if let (UncertaintyOf::Target, Some(value)) = (spec.of, &snap.target_value) {
        let v = value.forward_repeated(rows.next_obs, n, t, Repeat::Each, keyed(1));
        let samples = reorder(&|i, j| value_sample(snap.gamma, v[j], rows.reward[i], rows.not_done[i]));
        return mc_variance(&samples, t, n, spec.sigma2);
    }
    let mut rng = MaskRng::new(key ^ (row0 as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93));
    let (x, c1, c2) = mc_input(snap, spec, rows, &mut rng);
    let q1 = c1.forward_repeated(&x, n, t, Repeat::Each, keyed(1));
    let q2 = c2.forward_repeated(&x, n, t, Repeat::Each, keyed(2));
    let samples = reorder(&|i, j| td_sample(spec, snap.gamma, q1[j], q2[j], rows.reward[i], rows.not_done[i]));
    mc_variance(&samples, t, n, spec.sigma2)
}

/// One MC sample of a value-based TD target, `r + γ·not_done·V(s')`.
fn value_sample(gamma: f64, v: f32, reward: f32, not_done: f32) -> f64 {
    reward as f64 + gamma * not_done as f64 * v as f64
}

/// The critics' input rows and the two critics Eq. 3 passes them through.
fn mc_input<'a>(snap: &'a CriticSnapshot, spec: &McSpec, rows: TdRows, rng: &mut MaskRng) -> (Vec<f32>, &'a Mlp, &'a Mlp) {
    let (n, od) = (rows.n, snap.normalizer.mean.len());
    let ad = snap.next_policy.act_dim();
    match spec.of {
        UncertaintyOf::Target => {
            let next_a = snap.next_policy.act(rows.next_obs, n, rng);
            (concat_rows(rows.next_obs, od, &next_a, ad, n), &snap.target_critic1, &snap.target_critic2)
        }
        UncertaintyOf::Q => (concat_rows(rows.obs, od, rows.action, ad, n), &snap.critic1, &snap.critic2),
    }
}

/// One MC sample of Eq. 3: the TD target (or `min Q`) of a stochastic pass.
fn td_sample(spec: &McSpec, gamma: f64, q1: f32, q2: f32, reward: f32, not_done: f32) -> f64 {
    let q = q1.min(q2) as f64;
    match spec.of {
        UncertaintyOf::Target => reward as f64 + gamma * not_done as f64 * q,
        UncertaintyOf::Q => q,
    }
}
