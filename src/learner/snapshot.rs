//! Critic snapshots and their MC-dropout uncertainty.
//!
//! A learner publishes a [`CriticSnapshot`] (its critics, target critics and
//! the policy of the TD target) for the augmenter; [`uncertainty`] is Eq. 3
//! over `T` stochastic passes of such a snapshot, used by UADA's step size
//! and by UWAC's loss weights alike, which is why it lives with the
//! learners rather than with the augmenters.

use crate::error::Result;
use crate::nn::{concat_rows, MaskRng, Mlp, Pass, Repeat};
use crate::replay::{Batch, Normalizer};

use super::policy::Policy;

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

/// The networks an augmenter uses, published by the learner.
#[derive(Debug, Clone)]
pub struct CriticSnapshot {
    /// Increases with every publication (1 for the first).
    pub version: u64,
    pub critic1: Mlp,
    pub critic2: Mlp,
    pub target_critic1: Mlp,
    pub target_critic2: Mlp,
    /// `π'(s')` of the TD target (the learner's target or acting policy).
    pub next_policy: Policy,
    /// A learner whose TD target is `r + γ·V(s')` (IQL) publishes its value
    /// network here: the target's MC-dropout variance is then that of `V`
    /// on `s'`, and `next_policy` and the target critics are not used for it.
    pub target_value: Option<Mlp>,
    pub normalizer: Normalizer,
    pub gamma: f64,
}

impl CriticSnapshot {
    fn nets_mut(&mut self) -> Vec<(&'static str, &mut Mlp)> {
        let mut v: Vec<(&'static str, &mut Mlp)> = vec![
            ("critic1", &mut self.critic1),
            ("critic2", &mut self.critic2),
            ("target_critic1", &mut self.target_critic1),
            ("target_critic2", &mut self.target_critic2),
        ];
        v.extend(self.next_policy.nets_mut());
        if let Some(value) = &mut self.target_value {
            v.push(("target_value", value));
        }
        v
    }

    /// Every network of the snapshot and its version as safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut me = self.clone();
        let mut ck = crate::nn::Checkpoint::new();
        for (name, net) in me.nets_mut() {
            ck.push_net(name, net);
        }
        ck.metadata.insert("version".into(), self.version.to_string());
        ck.to_bytes(std::path::Path::new("snapshot"))
    }

    /// A snapshot saved by [`CriticSnapshot::to_bytes`], rebuilt on
    /// `template` (a snapshot of the same learner, which supplies the
    /// structure, normaliser and γ); `origin` names the file in errors.
    pub fn from_bytes(mut template: CriticSnapshot, bytes: &[u8], origin: &std::path::Path) -> Result<CriticSnapshot> {
        let ck = crate::nn::Checkpoint::from_bytes(bytes, origin)?;
        for (name, net) in template.nets_mut() {
            net.load_named(name, &ck)?;
        }
        template.version = ck.meta_parse("version")?;
        Ok(template)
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

/// UWAC's weighting (Wu et al. 2021): `T` passes of the TD target and the
/// clamp of `β / Var`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UwacSpec {
    pub mc_samples: usize,
    pub beta: f64,
    pub w_max: f64,
}

/// UWAC weights `clamp(β / Var, 0, w_max)` for a batch, with `Var` the
/// MC-dropout variance of the TD target of `snap` (its normaliser is not
/// used: the batch's states are normalised already).
pub fn uwac_weights(snap: &CriticSnapshot, b: &Batch, spec: &UwacSpec, rng: &mut MaskRng) -> Vec<f32> {
    uwac_weights_and_vars(snap, b, spec, rng).0
}

/// [`uwac_weights`] and the variances they came from.
pub fn uwac_weights_and_vars(snap: &CriticSnapshot, b: &Batch, spec: &UwacSpec, rng: &mut MaskRng) -> (Vec<f32>, Vec<f64>) {
    let vars = uncertainty(snap, &McSpec::target(spec.mc_samples), TdRows::of(b), rng);
    let w = vars.iter().map(|&v| uwac_weight(v, spec.beta, spec.w_max) as f32).collect();
    (w, vars)
}

/// UWAC weight `clamp(β / Var, 0, w_max)`.
pub fn uwac_weight(var: f64, beta: f64, w_max: f64) -> f64 {
    if var <= 0.0 {
        w_max
    } else {
        (beta / var).clamp(0.0, w_max)
    }
}
