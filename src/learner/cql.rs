//! CQL (Kumar et al. 2020), SAC-based, continuous actions, with the CORL
//! settings and MC-dropout critics.
//!
//! One update on `(s, a, r, s', not_done)` (normalised states):
//!
//! ```text
//! a_π, log π ~ π(·|s)                               (reparameterised, 1 sample)
//! α   = exp(log α);  L_α = −log α · mean(log π + H̄)   (H̄ = −act_dim, if auto)
//! L_π = mean w (α log π − min_j Q_j(s, a_π))          (critics' mean pass)
//! y   = r + γ · not_done · min_j Q'_j(s', a'),  a' ~ π(·|s')
//! for each critic j (dropout on):
//!   L_TD   = mean w (Q_j(s, a) − y)²
//!   ood_i  = τ·logsumexp_k([Q_j(s, a_rand) − log U, Q_j(s, a_s') − log π(a_s'|s'),
//!                           Q_j(s, a_s) − log π(a_s|s)]_k / τ)   (K samples each)
//!   L_cql  = α_cql · mean_i (ood_i − Q_j(s_i, a_i))     (Lagrange: α' · α_cql · (… − gap))
//! critics ← Adam(L_TD + L_cql); targets ← τ_polyak online + (1 − τ_polyak) targets
//! ```
//!
//! As in CORL, the OOD actions and their log-densities are constants for the
//! critic loss, there is no entropy term in the backup, and the policy's mean
//! action `M·tanh(μ(s))` is what evaluation runs. `w = 1` unless UWAC weighting
//! is on.

use super::common::Common;
use super::config::{check_count, check_value, Config};
use super::core::{core_accessors, BenchSpec, Core, Define, Learner, Parts, UpdateStats};
use super::keys::OwnKeys;
use super::policy::Policy;
use super::snapshot::CriticSnapshot;
use super::specs::plain_spec;
use super::tanh_gaussian::tanh_gaussian_sample;
use super::twin::{clipped_target, mean_weight, td_grad, TwinCritic};
use super::uwac;
use crate::nn::concat_rows as concat;
use crate::nn::{repeat_each, Adam, MaskRng, Mlp, Needs, Pass};
use crate::replay::{Batch, Normalizer};

/// CQL hyperparameters (defaults: CORL).
#[derive(Debug, Clone, PartialEq)]
pub struct CqlParams {
    /// The keys every learner shares.
    pub common: Common,
    /// Weight of the conservative term.
    pub cql_alpha: f64,
    /// `K`: sampled actions of each kind per state.
    pub n_actions: usize,
    pub temperature: f64,
    /// Tune `α'` so the conservative gap approaches `target_action_gap`.
    pub lagrange: bool,
    pub target_action_gap: f64,
    /// Automatic entropy tuning (target entropy `−act_dim`); otherwise α = `fixed_alpha`.
    pub auto_entropy: bool,
    pub fixed_alpha: f64,
}

impl Default for CqlParams {
    fn default() -> Self {
        CqlParams {
            common: Common::defaults(1e-4, 3e-4, &[256, 256, 256]),
            cql_alpha: 10.0,
            n_actions: 10,
            temperature: 1.0,
            lagrange: false,
            target_action_gap: 5.0,
            auto_entropy: true,
            fixed_alpha: 0.0,
        }
    }
}

/// A CQL agent.
#[derive(Debug, Clone)]
pub struct Cql {
    pub params: CqlParams,
    pub core: Core,
    /// Tanh-Gaussian policy: outputs `[μ | raw log σ]`.
    pub actor: Mlp,
    pub critics: TwinCritic,
    pub log_alpha: f32,
    pub log_alpha_prime: f32,
    actor_opt: Adam,
    alpha_opt: Adam,
    alpha_prime_opt: Adam,
}

impl Cql {
    /// A fresh agent; all random draws derive from `seed`.
    pub fn new(params: CqlParams, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Self {
        let actor = Mlp::new(plain_spec(obs_dim, &params.common.hidden, 2 * act_dim, params.common.activation, None), seed.wrapping_add(1));
        let c_spec = params.common.critic_spec(obs_dim + act_dim);
        Cql {
            actor_opt: Adam::new(params.common.actor_lr as f32),
            alpha_opt: Adam::new(params.common.actor_lr as f32),
            alpha_prime_opt: Adam::new(params.common.critic_lr as f32),
            critics: TwinCritic::new(c_spec, [seed.wrapping_add(2), seed.wrapping_add(3)], params.common.critic_lr),
            actor,
            log_alpha: 0.0,
            log_alpha_prime: 0.0,
            params,
            core: Core::new(obs_dim, act_dim, max_action, seed ^ 0xC01),
        }
    }

    /// The conservative gap `mean_i (ood_i − Q(s_i, a_i))` of `critic` on a
    /// batch, with `K` fresh OOD samples of each kind (the quantity `L_cql` pushes down).
    pub fn conservative_gap(&mut self, critic_index: usize, b: &Batch) -> f64 {
        let x = self.critic_input(b);
        let net = if critic_index == 0 { &self.critics.critic1 } else { &self.critics.critic2 };
        let q = net.forward(&x.rows, x.total, Pass::Mean);
        let (gap, _) = cql_term(&q, &x.log_density, b.n, self.params.n_actions, self.params.temperature);
        gap
    }

    /// The stacked critic input `[data; random; π(s); π(s')]` (all at `s`) and
    /// the log-density subtracted from each OOD row.
    fn critic_input(&mut self, b: &Batch) -> CriticRows {
        let (n, od, ad, k, m) = (b.n, self.core.obs_dim, self.core.act_dim, self.params.n_actions, self.core.max_action);
        let rep = repeat_each(&b.obs, od, n, k);
        let rand: Vec<f32> = (0..n * k * ad).map(|_| ((2.0 * self.core.rng.uniform() - 1.0) as f32) * m).collect();
        let log_u = -(ad as f32) * (2.0 * m).ln();
        let raw_s = self.actor.forward(&b.obs, n, Pass::Mean);
        let cur = tanh_gaussian_sample(&raw_s, n, ad, k, m, &mut self.core.rng);
        let raw_next = self.actor.forward(&b.next_obs, n, Pass::Mean);
        let nxt = tanh_gaussian_sample(&raw_next, n, ad, k, m, &mut self.core.rng);
        let mut rows = concat(&b.obs, od, &b.action, ad, n);
        rows.extend(concat(&rep, od, &rand, ad, n * k));
        rows.extend(concat(&rep, od, &cur.action, ad, n * k));
        rows.extend(concat(&rep, od, &nxt.action, ad, n * k));
        let mut log_density = vec![log_u; n * k];
        log_density.extend(&cur.log_prob);
        log_density.extend(&nxt.log_prob);
        CriticRows { rows, total: n + 3 * n * k, log_density }
    }

    /// One CQL update.
    fn update_cql(&mut self, b: &Batch) -> UpdateStats {
        let (n, od, ad) = (b.n, self.core.obs_dim, self.core.act_dim);
        let p = self.params.clone();
        let m = self.core.max_action;
        let snap = p.common.uwac.is_some().then(|| self.snapshot(0, Normalizer::identity(od)));
        let weights = uwac::weights(snap, b, p.common.uwac.as_ref(), &mut self.core.rng);
        let alpha = if p.auto_entropy { self.log_alpha.exp() } else { p.fixed_alpha as f32 };

        // Policy and temperature.
        let (critics, rng) = (&self.critics, &mut self.core.rng);
        let mut actor_loss = 0.0f64;
        let mut mean_logp = 0.0f64;
        let w_ref = weights.as_deref();
        let actor_vjp = self.actor.vjp_for(Needs::Params, &b.obs, n, Pass::Mean, |raw| {
            let s = tanh_gaussian_sample(raw, n, ad, 1, m, rng);
            let x = concat(&b.obs, od, &s.action, ad, n);
            let (dl_da, qmin) = critics.min_q_action_grad(&x, n, od, w_ref);
            let mut dl_dlogp = vec![0f32; n];
            for i in 0..n {
                let w = w_ref.map_or(1.0, |w| w[i]);
                dl_dlogp[i] = alpha * w / n as f32;
                actor_loss += (w * (alpha * s.log_prob[i] - qmin[i])) as f64;
                mean_logp += s.log_prob[i] as f64;
            }
            actor_loss /= n as f64;
            mean_logp /= n as f64;
            s.backward(&dl_da, Some(&dl_dlogp))
        });
        if p.auto_entropy {
            let target_entropy = -(ad as f64);
            let g = -(mean_logp + target_entropy) as f32;
            let mut la = [vec![self.log_alpha]];
            self.alpha_opt.step_slices(&mut la, &[vec![g]]);
            self.log_alpha = la[0][0];
        }

        // TD target from one policy sample at s'.
        let raw_next = self.actor.forward(&b.next_obs, n, Pass::Mean);
        let nxt = tanh_gaussian_sample(&raw_next, n, ad, 1, m, &mut self.core.rng);
        let xn = concat(&b.next_obs, od, &nxt.action, ad, n);
        let tq1 = self.critics.target1.forward(&xn, n, Pass::Mean);
        let tq2 = self.critics.target2.forward(&xn, n, Pass::Mean);
        let target = clipped_target(&tq1, &tq2, p.common.gamma, b);

        // Critics: TD + conservative term, trained with dropout.
        let rows = self.critic_input(b);
        let alpha_prime = if p.lagrange { self.log_alpha_prime.exp().clamp(0.0, 1e6) as f64 } else { 1.0 };
        let w_ref = weights.as_deref();
        let coef = (p.cql_alpha * alpha_prime) as f32;
        let train = |_: usize, net: &mut Mlp, opt: &mut Adam, rng: &mut MaskRng| {
            let (mut loss, mut qs, mut gap) = (0.0, 0.0, 0.0);
            let v = net.vjp_for(Needs::Params, &rows.rows, rows.total, Pass::Stochastic(rng), |q| {
                let (td, mut g) = td_grad(&q[..n], &target, w_ref);
                let (gp, cg) = cql_term(q, &rows.log_density, n, p.n_actions, p.temperature);
                g.resize(q.len(), 0.0);
                for (gi, ci) in g.iter_mut().zip(&cg) {
                    *gi += coef * ci;
                }
                gap = gp;
                let cql = if p.lagrange { alpha_prime * p.cql_alpha * (gp - p.target_action_gap) } else { p.cql_alpha * gp };
                loss = td + cql;
                qs = q[..n].iter().map(|&v| v as f64).sum();
                g
            });
            opt.step_grads(net, &v.param_grads);
            (loss, qs, gap)
        };
        let ((l1, q_sum, g1), (l2, _, g2)) = self.critics.for_both(&mut self.core.rng, train);
        let critic_loss = l1 + l2;
        let gaps = [g1, g2];
        if p.lagrange {
            // L_α' = −½ Σ_j α' · α_cql · (gap_j − target_gap); ∂/∂log α' = that loss (α' = exp).
            let g = -0.5 * alpha_prime * p.cql_alpha * ((gaps[0] - p.target_action_gap) + (gaps[1] - p.target_action_gap));
            let mut la = [vec![self.log_alpha_prime]];
            self.alpha_prime_opt.step_slices(&mut la, &[vec![g as f32]]);
            self.log_alpha_prime = la[0][0];
        }
        self.actor_opt.step_grads(&mut self.actor, &actor_vjp.param_grads);
        self.critics.polyak(p.common.tau as f32);
        self.core.steps += 1;
        UpdateStats {
            critic_loss,
            actor_loss: Some(actor_loss),
            q_mean: q_sum / n as f64,
            mean_weight: mean_weight(weights.as_deref()),
            extra: vec![("alpha", alpha as f64), ("cql_gap", 0.5 * (gaps[0] + gaps[1])), ("alpha_prime", alpha_prime)],
        }
    }
}

impl Learner for Cql {
    core_accessors!("cql");

    fn update(&mut self, b: &Batch) -> UpdateStats {
        self.update_cql(b)
    }

    /// `π'(s')` of the TD target is the acting policy's mean action.
    fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot {
        self.critics.snapshot(version, self.policy(), normalizer, self.params.common.gamma)
    }

    /// The mean action `M·tanh(μ(s))`.
    fn policy(&self) -> Policy {
        Policy::TanhGaussian { net: self.actor.clone(), act_dim: self.core.act_dim, max_action: self.core.max_action }
    }

    fn parts_mut(&mut self) -> Parts<'_> {
        let mut p = self.critics.parts_after(
            vec![("actor", &mut self.actor)],
            vec![("log_alpha", &mut self.log_alpha), ("log_alpha_prime", &mut self.log_alpha_prime)],
            vec![("actor", &mut self.actor_opt)],
        );
        p.optimizers.push(("log_alpha", &mut self.alpha_opt));
        p.optimizers.push(("log_alpha_prime", &mut self.alpha_prime_opt));
        p
    }

    fn critic_hidden(&self) -> Vec<usize> {
        self.critics.hidden()
    }
}

struct CriticRows {
    rows: Vec<f32>,
    total: usize,
    log_density: Vec<f32>,
}

/// `mean_i (τ·logsumexp_k(x_ik/τ) − q_i)` and its gradient with respect to
/// every critic output, for outputs laid out `[data (n); three blocks of n·K]`
/// and `x = q_ood − log_density`.
pub fn cql_term(q: &[f32], log_density: &[f32], n: usize, k: usize, temperature: f64) -> (f64, Vec<f32>) {
    let mut g = vec![0f32; q.len()];
    let mut gap = 0.0;
    let mut vals = vec![0f64; 3 * k];
    for i in 0..n {
        for block in 0..3 {
            for j in 0..k {
                let r = block * n * k + i * k + j;
                vals[block * k + j] = (q[n + r] - log_density[r]) as f64 / temperature;
            }
        }
        let mx = vals.iter().cloned().fold(f64::MIN, f64::max);
        let sum: f64 = vals.iter().map(|v| (v - mx).exp()).sum();
        let lse = temperature * (mx + sum.ln());
        gap += lse - q[i] as f64;
        g[i] -= 1.0 / n as f32;
        for block in 0..3 {
            for j in 0..k {
                let r = block * n * k + i * k + j;
                let soft = (vals[block * k + j] - mx).exp() / sum;
                g[n + r] += (soft / n as f64) as f32;
            }
        }
    }
    (gap / n as f64, g)
}

/// CQL's own `[learner]` keys (defaults: CORL's).
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct CqlKeys {
    /// Weight of the conservative term.
    pub cql_alpha: f64,
    /// Sampled actions of each kind per state.
    pub cql_n_actions: usize,
    pub cql_temperature: f64,
    /// Lagrange variant: tune α' towards `cql_target_action_gap`.
    pub cql_lagrange: bool,
    pub cql_target_action_gap: f64,
    /// Automatic entropy tuning (target entropy −act_dim).
    pub auto_entropy: bool,
    /// SAC temperature when `auto_entropy = false`.
    pub sac_alpha: f64,
}

impl Default for CqlKeys {
    fn default() -> Self {
        let d = CqlParams::default();
        CqlKeys {
            cql_alpha: d.cql_alpha,
            cql_n_actions: d.n_actions,
            cql_temperature: d.temperature,
            cql_lagrange: d.lagrange,
            cql_target_action_gap: d.target_action_gap,
            auto_entropy: d.auto_entropy,
            sac_alpha: d.fixed_alpha,
        }
    }
}

impl OwnKeys for CqlKeys {
    fn problems(&self, p: &mut Vec<String>) {
        check_value(p, "cql_alpha", self.cql_alpha, self.cql_alpha >= 0.0, "must be ≥ 0");
        check_value(p, "cql_temperature", self.cql_temperature, self.cql_temperature > 0.0, "must be > 0");
        check_value(p, "cql_target_action_gap", self.cql_target_action_gap, true, "must be finite");
        check_value(p, "sac_alpha", self.sac_alpha, self.sac_alpha >= 0.0, "must be ≥ 0");
        check_count(p, "cql_n_actions", self.cql_n_actions);
    }
}

impl CqlParams {
    /// CQL's parameters from a `[learner]` table and its own keys.
    pub fn from_config(cfg: &Config, k: &CqlKeys) -> CqlParams {
        let d = CqlParams::default();
        CqlParams {
            common: Common::from_config(cfg, &d.common),
            cql_alpha: k.cql_alpha,
            n_actions: k.cql_n_actions,
            temperature: k.cql_temperature,
            lagrange: k.cql_lagrange,
            target_action_gap: k.cql_target_action_gap,
            auto_entropy: k.auto_entropy,
            fixed_alpha: k.sac_alpha,
        }
    }
}

/// `algo = "cql"`.
pub struct CqlKind;

/// The registry's entry for CQL.
pub const KIND: CqlKind = CqlKind;

impl Define for CqlKind {
    type Keys = CqlKeys;
    const LABEL: &'static str = "CQL";
    const SMALL: &'static str = "cql_n_actions = 3";
    const BENCH: BenchSpec =
        BenchSpec {
            note: "critics see 31 rows per transition (10 random, 10 π(s), 10 π(s') actions)", keys: "", jax: true, d3rlpy: true
        };

    fn defaults(&self) -> Common {
        CqlParams::default().common
    }

    fn build(&self, cfg: &Config, keys: CqlKeys, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner> {
        Box::new(Cql::new(CqlParams::from_config(cfg, &keys), obs_dim, act_dim, max_action, seed))
    }
}
