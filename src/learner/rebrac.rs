//! ReBRAC (Tarasov et al. 2023): TD3+BC with LayerNorm critics, deeper
//! networks, larger batches and the behaviour-cloning penalty in the
//! critic's target as well as in the actor's loss.
//!
//! One update on a batch `(s, a, r, s', a', not_done)` of normalised
//! states, where `a'` is the dataset's next action
//! ([`crate::replay::Batch::next_action`]; the store finds it by episode
//! and step):
//!
//! ```text
//! ã   = clip(π'(s') + M·clip(N(0, policy_noise²), ±noise_clip), ±M)
//! y   = r + γ · not_done · (min(Q'_1(s', ã), Q'_2(s', ã)) − β₂ ‖(ã − a')/M‖²)
//! L_Q = mean w (Q_1(s,a) − y)² + mean w (Q_2(s,a) − y)²          (dropout on)
//! every policy_delay updates:
//!   q   = min(Q_1(s, π(s)), Q_2(s, π(s)))                         (mean passes)
//!   λ   = 1 / mean|q|                                             (detached)
//!   L_π = β₁ · mean ‖(π(s) − a)/M‖² − λ · mean w q
//!   targets ← τ·online + (1 − τ)·targets
//! ```
//!
//! As the reference code (its JAX implementation, which CORL runs): the
//! critics are `Dense → ReLU → LayerNorm` per hidden layer (the actor has
//! no LayerNorm), 3 × 256 both, Adam 1e-3 for both, batch 1024, policy
//! noise 0.2 clipped at 0.5, actor delay 2, τ = 0.005, γ = 0.99; the
//! penalties are summed over action dimensions and taken in normalised
//! action units, as TD3+BC's BC term is here. The actor's `q` is the
//! minimum of both critics, where TD3+BC uses `Q_1`.
//!
//! **β₁, β₂** (`actor_beta`, `critic_beta`): where the `[learner]` table
//! leaves them unset, a pipeline takes the ReBRAC paper's tuned pair for
//! the dataset's name ([`betas_for`]: its D4RL locomotion table, which
//! d3rlpy's reproduction script also carries), and for any other name
//! ReBRAC's defaults β₁ = 0.001, β₂ = 0.01 (d3rlpy's `ReBRACConfig`'s); the
//! run's log and `summary.json` say which pair it used and why.
//!
//! **Uncertainty.** ReBRAC's TD target is TD3's, less a penalty that
//! depends only on `ã` and `a'`: no dropout reaches it, so it is the same
//! in every MC-dropout pass and leaves Eq. 3's variance unchanged. UADA's
//! step size and UWAC's weights therefore use the variance of `r + γ ·
//! not_done · min(Q'_1, Q'_2)(s', π'(s'))` over `T` stochastic passes of
//! the LayerNorm target critics, with the target actor as `π'`, exactly as
//! for TD3+BC; the gradient direction is `∇_s Q_1(s, a)`.

use super::common::Common;
use super::config::{check_value, Config, DELAYED_ACTOR_KEYS};
use super::core::{core_accessors, BenchSpec, Core, DatasetRef, Define, Learner, Parts, ResolvedKey, UpdateStats};
use super::delayed::{smoothed_target_actions, DelayedActor};
use super::keys::OwnKeys;
use super::policy::Policy;
use super::snapshot::CriticSnapshot;
use super::specs::plain_spec;
use super::twin::{mean_weight, TwinCritic};
use super::uwac;
use crate::error::Result;
use crate::nn::concat_rows as concat;
use crate::nn::{Adam, Mlp, MlpSpec, Needs, Pass};
use crate::replay::{Batch, Normalizer};

/// ReBRAC's defaults for datasets its paper did not tune (d3rlpy's `ReBRACConfig`).
pub const DEFAULT_BETAS: (f64, f64) = (0.001, 0.01);

/// The ReBRAC paper's `(β₁, β₂)` for the D4RL locomotion datasets, by
/// dataset name without its version.
pub const PAPER_BETAS: [(&str, f64, f64); 17] = [
    ("halfcheetah-random", 0.001, 0.1),
    ("halfcheetah-medium", 0.001, 0.01),
    ("halfcheetah-expert", 0.01, 0.01),
    ("halfcheetah-medium-replay", 0.01, 0.001),
    ("halfcheetah-full-replay", 0.001, 0.1),
    ("hopper-random", 0.001, 0.01),
    ("hopper-medium", 0.01, 0.001),
    ("hopper-expert", 0.1, 0.001),
    ("hopper-medium-expert", 0.1, 0.01),
    ("hopper-medium-replay", 0.05, 0.5),
    ("hopper-full-replay", 0.01, 0.01),
    ("walker2d-random", 0.01, 0.0),
    ("walker2d-medium", 0.05, 0.1),
    ("walker2d-expert", 0.01, 0.5),
    ("walker2d-medium-expert", 0.01, 0.01),
    ("walker2d-medium-replay", 0.05, 0.01),
    ("walker2d-full-replay", 0.01, 0.01),
];

/// `(β₁, β₂, why)` for a dataset name such as `hopper-medium-v0`: the
/// paper's pair for its name without the `-vN` suffix (matched whole and
/// case-insensitively), else [`DEFAULT_BETAS`].
pub fn betas_for(dataset: &str) -> (f64, f64, String) {
    let lower = dataset.to_ascii_lowercase();
    let base = match lower.rsplit_once("-v") {
        Some((head, v)) if !v.is_empty() && v.chars().all(|c| c.is_ascii_digit()) => head,
        _ => lower.as_str(),
    };
    match PAPER_BETAS.iter().find(|(name, _, _)| *name == base) {
        Some(&(name, b1, b2)) => (b1, b2, format!("the ReBRAC paper's values for {name}")),
        None => {
            let (b1, b2) = DEFAULT_BETAS;
            (b1, b2, format!("ReBRAC's defaults: the paper's table has no entry for `{dataset}`"))
        }
    }
}

/// ReBRAC hyperparameters (defaults: the reference code's locomotion settings).
#[derive(Debug, Clone, PartialEq)]
pub struct RebracParams {
    /// β₁ of the actor's BC penalty.
    pub actor_beta: f64,
    /// β₂ of the critic target's BC penalty.
    pub critic_beta: f64,
    /// TD3's delayed, smoothed actor step.
    pub delayed: DelayedActor,
    /// The keys every learner shares.
    pub common: Common,
}

impl Default for RebracParams {
    fn default() -> Self {
        RebracParams {
            actor_beta: DEFAULT_BETAS.0,
            critic_beta: DEFAULT_BETAS.1,
            delayed: DelayedActor::default(),
            common: Common::defaults(1e-3, 1e-3, &[256, 256, 256]),
        }
    }
}

/// A ReBRAC agent.
#[derive(Debug, Clone)]
pub struct Rebrac {
    pub params: RebracParams,
    pub core: Core,
    pub actor: Mlp,
    pub actor_target: Mlp,
    pub critics: TwinCritic,
    actor_opt: Adam,
}

impl Rebrac {
    /// A fresh agent; all random draws derive from `seed`.
    pub fn new(params: RebracParams, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Self {
        let p = &params;
        let a_spec = plain_spec(obs_dim, &p.common.hidden, act_dim, p.common.activation, Some(max_action));
        let c_spec = MlpSpec { layer_norm: true, ..p.common.critic_spec(obs_dim + act_dim) };
        let actor = Mlp::new(a_spec, seed.wrapping_add(1));
        Rebrac {
            actor_opt: Adam::new(p.common.actor_lr as f32),
            actor_target: actor.clone(),
            actor,
            critics: TwinCritic::new(c_spec, [seed.wrapping_add(2), seed.wrapping_add(3)], p.common.critic_lr),
            core: Core::new(obs_dim, act_dim, max_action, seed ^ 0x2EB2AC),
            params,
        }
    }

    /// The TD target with policy smoothing and the critic's BC penalty
    /// (mean passes); also the batch's mean penalty `‖(ã − a')/M‖²`.
    fn td_target(&mut self, b: &Batch) -> (Vec<f32>, f64) {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        assert_eq!(b.next_action.len(), n * ad, "ReBRAC needs each row's next action: the batch must carry `next_action`");
        let p = &self.params;
        let m = self.core.max_action;
        let next_a = smoothed_target_actions(&self.actor_target, b, &p.delayed, m, &mut self.core.rng);
        let penalty: Vec<f64> =
            (0..n).map(|i| (0..ad).map(|d| (((next_a[i * ad + d] - b.next_action[i * ad + d]) / m) as f64).powi(2)).sum()).collect();
        let xn = concat(&b.next_obs, od, &next_a, ad, n);
        let (tq1, tq2) = self.critics.target_values(&xn, n);
        let beta2 = self.params.critic_beta;
        let y = (0..n)
            .map(|i| {
                let next = tq1[i].min(tq2[i]) as f64 - beta2 * penalty[i];
                (b.reward[i] as f64 + p.common.gamma * b.not_done[i] as f64 * next) as f32
            })
            .collect();
        (y, penalty.iter().sum::<f64>() / n.max(1) as f64)
    }

    /// The actor step: `L_π`, its gradient through both critics' mean
    /// passes, Adam; returns the loss and the mean BC penalty.
    fn update_actor(&mut self, b: &Batch, weights: Option<&[f32]>) -> (f64, f64) {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        let m = self.core.max_action;
        let beta1 = self.params.actor_beta;
        let critics = &self.critics;
        let (mut loss, mut bc_mean) = (0.0f64, 0.0f64);
        let v = self.actor.vjp_for(Needs::Params, &b.obs, n, Pass::Mean, |pi| {
            let xa = concat(&b.obs, od, pi, ad, n);
            // ∂(−mean w q)/∂a and q = min(Q_1, Q_2) per row.
            let (q_grad, q) = critics.min_q_action_grad(&xa, n, od, weights);
            let mean_abs = q.iter().map(|v| v.abs() as f64).sum::<f64>() / n as f64;
            let lmbda = 1.0 / mean_abs.max(1e-8);
            let wq = q.iter().enumerate().map(|(i, &v)| weights.map_or(1.0, |w| w[i]) as f64 * v as f64).sum::<f64>() / n as f64;
            let mut bc = 0.0f64;
            let g = (0..n * ad)
                .map(|e| {
                    let diff = (pi[e] - b.action[e]) / m;
                    bc += (diff * diff) as f64;
                    (lmbda * q_grad[e] as f64 + 2.0 * beta1 * diff as f64 / (m as f64 * n as f64)) as f32
                })
                .collect();
            bc_mean = bc / n as f64;
            loss = beta1 * bc_mean - lmbda * wq;
            g
        });
        self.actor_opt.step_grads(&mut self.actor, &v.param_grads);
        (loss, bc_mean)
    }
}

impl Learner for Rebrac {
    core_accessors!("rebrac");

    /// One ReBRAC update, on whichever network backend is selected: every
    /// gradient goes through [`Mlp::vjp_for`].
    fn update(&mut self, b: &Batch) -> UpdateStats {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        let p = self.params.clone();
        let snap = p.common.uwac.is_some().then(|| self.snapshot(0, Normalizer::identity(od)));
        let weights = uwac::weights(snap, b, p.common.uwac.as_ref(), &mut self.core.rng);
        let (target, critic_penalty) = self.td_target(b);
        let x = concat(&b.obs, od, &b.action, ad, n);
        let (critic_loss, q_sum) = self.critics.train_td(&x, n, &target, weights.as_deref(), &mut self.core.rng);
        self.core.steps += 1;
        let mut extra = vec![("critic_bc_penalty", critic_penalty)];
        let mut actor_loss = None;
        if p.delayed.trains_actor(self.core.steps) {
            let (loss, bc) = self.update_actor(b, weights.as_deref());
            actor_loss = Some(loss);
            extra.push(("actor_bc_penalty", bc));
            let tau = p.common.tau as f32;
            self.actor_target.polyak_from(&self.actor, tau);
            self.critics.polyak(tau);
        }
        UpdateStats { critic_loss, actor_loss, q_mean: q_sum / n as f64, mean_weight: mean_weight(weights.as_deref()), extra }
    }

    /// `π'(s')` of the TD target is the target actor (no smoothing noise).
    fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot {
        self.critics.snapshot(version, Policy::Deterministic(self.actor_target.clone()), normalizer, self.params.common.gamma)
    }

    fn policy(&self) -> Policy {
        Policy::Deterministic(self.actor.clone())
    }

    fn parts_mut(&mut self) -> Parts<'_> {
        self.critics.parts_after(
            vec![("actor", &mut self.actor), ("target_actor", &mut self.actor_target)],
            Vec::new(),
            vec![("actor", &mut self.actor_opt)],
        )
    }

    fn critic_hidden(&self) -> Vec<usize> {
        self.critics.hidden()
    }
}

/// ReBRAC's own `[learner]` keys.
#[derive(Debug, Clone, Default, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct RebracKeys {
    /// β₁, the weight of the actor's behaviour-cloning penalty. Unset: the
    /// ReBRAC paper's value for the dataset's name, else 0.001 ([`betas_for`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actor_beta: Option<f64>,
    /// β₂, the weight of the penalty in the critic's TD target (same defaults).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critic_beta: Option<f64>,
}

impl OwnKeys for RebracKeys {
    fn problems(&self, p: &mut Vec<String>) {
        for (key, v) in [("actor_beta", self.actor_beta), ("critic_beta", self.critic_beta)] {
            if let Some(v) = v {
                check_value(p, key, v, v >= 0.0, "must be ≥ 0 (the ReBRAC paper's values are in [0, 0.5])");
            }
        }
    }
}

impl RebracParams {
    /// ReBRAC's parameters from a `[learner]` table and its own keys
    /// (unset βs: [`DEFAULT_BETAS`]; a pipeline fills them from the
    /// dataset's name first).
    pub fn from_config(cfg: &Config, k: &RebracKeys) -> RebracParams {
        let d = RebracParams::default();
        RebracParams {
            actor_beta: k.actor_beta.unwrap_or(d.actor_beta),
            critic_beta: k.critic_beta.unwrap_or(d.critic_beta),
            delayed: DelayedActor::from_config(cfg),
            common: Common::from_config(cfg, &d.common),
        }
    }
}

/// `algo = "rebrac"`.
pub struct RebracKind;

/// The registry's entry for ReBRAC.
pub const KIND: RebracKind = RebracKind;

impl Define for RebracKind {
    type Keys = RebracKeys;
    const LABEL: &'static str = "ReBRAC";
    const READS: &'static [&'static str] = DELAYED_ACTOR_KEYS;
    const BENCH: BenchSpec =
        BenchSpec { note: "LayerNorm critics with dropout 0.1, BC penalties in actor and target", keys: "", jax: true, d3rlpy: true };

    fn defaults(&self) -> Common {
        RebracParams::default().common
    }

    fn batch_size(&self) -> usize {
        1024
    }

    fn needs_next_action(&self) -> bool {
        true
    }

    fn shared_problems(&self, cfg: &Config, p: &mut Vec<String>) {
        cfg.delayed_actor_problems(p);
    }

    /// Unset βs from the paper's table by the dataset's name.
    fn resolve(&self, keys: &RebracKeys, data: DatasetRef<'_>) -> Result<Vec<ResolvedKey>> {
        let (b1, b2, why) = betas_for(data.name);
        let why = format!("{why} (dataset `{}`)", data.name);
        let mut out = Vec::new();
        if keys.actor_beta.is_none() {
            out.push(ResolvedKey { key: "actor_beta".into(), value: b1, why: why.clone() });
        }
        if keys.critic_beta.is_none() {
            out.push(ResolvedKey { key: "critic_beta".into(), value: b2, why });
        }
        Ok(out)
    }

    fn build(&self, cfg: &Config, keys: RebracKeys, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner> {
        Box::new(Rebrac::new(RebracParams::from_config(cfg, &keys), obs_dim, act_dim, max_action, seed))
    }
}
