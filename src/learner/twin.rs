//! The twin critics every learner trains: two MC-dropout critics on
//! `[s, a]`, their Polyak-averaged targets, one Adam each, and the
//! squared TD error they are trained on.
//!
//! Every learner holds one [`TwinCritic`];
//! what differs between them is the TD target they compute (a target actor
//! with smoothing noise, a policy sample, soft clipped double Q over
//! candidates, IQL's value network, ReBRAC's penalised target) and what
//! else the critic loss adds (CQL's conservative term), so those
//! stay with the learner while training, averaging, checkpoint names and
//! the critic snapshot live here.

use super::parts::Parts;
use super::policy::Policy;
use super::snapshot::CriticSnapshot;
use crate::nn::{Adam, MaskRng, Mlp, MlpSpec, Needs, Pass};
use crate::replay::{Batch, Normalizer};

/// A part of a learner's state with its checkpoint name.
pub type Named<'a, T> = (&'static str, &'a mut T);

/// Two critics, their targets and their optimisers.
#[derive(Debug, Clone)]
pub struct TwinCritic {
    pub critic1: Mlp,
    pub critic2: Mlp,
    pub target1: Mlp,
    pub target2: Mlp,
    opt1: Adam,
    opt2: Adam,
}

impl TwinCritic {
    /// Two critics of `spec` initialised from `seeds`, targets equal to
    /// them, Adam at `lr` for each.
    pub fn new(spec: MlpSpec, seeds: [u64; 2], lr: f64) -> Self {
        let critic1 = Mlp::new(spec.clone(), seeds[0]);
        let critic2 = Mlp::new(spec, seeds[1]);
        TwinCritic {
            target1: critic1.clone(),
            target2: critic2.clone(),
            critic1,
            critic2,
            opt1: Adam::new(lr as f32),
            opt2: Adam::new(lr as f32),
        }
    }

    /// The four networks by checkpoint name (online, then targets) and the
    /// two optimisers by the name of the critic each trains.
    pub fn parts_mut(&mut self) -> ([Named<'_, Mlp>; 4], [Named<'_, Adam>; 2]) {
        (
            [
                ("critic1", &mut self.critic1),
                ("critic2", &mut self.critic2),
                ("target_critic1", &mut self.target1),
                ("target_critic2", &mut self.target2),
            ],
            [("critic1", &mut self.opt1), ("critic2", &mut self.opt2)],
        )
    }

    /// A learner's [`Parts`]: its own networks, scalars and optimisers
    /// first, then these critics' (networks: online, then targets).
    pub fn parts_after<'a>(
        &'a mut self,
        nets: Vec<Named<'a, Mlp>>,
        scalars: Vec<Named<'a, f32>>,
        optimizers: Vec<Named<'a, Adam>>,
    ) -> Parts<'a> {
        let (critic_nets, critic_opts) = self.parts_mut();
        let mut p = Parts { nets, scalars, optimizers };
        p.nets.extend(critic_nets);
        p.optimizers.extend(critic_opts);
        p
    }

    /// The critics' hidden widths.
    pub fn hidden(&self) -> Vec<usize> {
        self.critic1.spec().hidden.clone()
    }

    /// Critic `j` (0 or 1) with its optimiser.
    pub fn pair_mut(&mut self, j: usize) -> (&mut Mlp, &mut Adam) {
        if j == 0 {
            (&mut self.critic1, &mut self.opt1)
        } else {
            (&mut self.critic2, &mut self.opt2)
        }
    }

    /// `targets ← τ·online + (1 − τ)·targets`.
    pub fn polyak(&mut self, tau: f32) {
        self.target1.polyak_from(&self.critic1, tau);
        self.target2.polyak_from(&self.critic2, tau);
    }

    /// Both target critics' mean passes on `x` (`n` rows), at once.
    pub fn target_values(&self, x: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let (c1, c2) = (&self.target1, &self.target2);
        crate::nn::join(|| c1.forward(x, n, Pass::Mean), || c2.forward(x, n, Pass::Mean))
    }

    /// Both online critics' mean passes on `x` (`n` rows), at once.
    pub fn online_values(&self, x: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let (c1, c2) = (&self.critic1, &self.critic2);
        crate::nn::join(|| c1.forward(x, n, Pass::Mean), || c2.forward(x, n, Pass::Mean))
    }

    /// The networks an augmenter needs, with the TD target's policy.
    pub fn snapshot(&self, version: u64, next_policy: Policy, normalizer: Normalizer, gamma: f64) -> CriticSnapshot {
        CriticSnapshot {
            version,
            critic1: self.critic1.clone(),
            critic2: self.critic2.clone(),
            target_critic1: self.target1.clone(),
            target_critic2: self.target2.clone(),
            next_policy,
            target_value: None,
            normalizer,
            gamma,
        }
    }

    /// One TD step of both critics with dropout on: `L = mean w (Q_j(s, a) − y)²`
    /// for each, each with its own Adam. Returns the summed loss and `Σ_i Q_1(s_i, a_i)`.
    pub fn train_td(&mut self, x: &[f32], n: usize, target: &[f32], weights: Option<&[f32]>, rng: &mut MaskRng) -> (f64, f64) {
        let ((l1, q1), (l2, _)) = self.for_both(rng, |_, net, opt, r| {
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
    pub fn for_both<R: Send>(&mut self, rng: &mut MaskRng, train: impl Fn(usize, &mut Mlp, &mut Adam, &mut MaskRng) -> R + Sync) -> (R, R) {
        let (c1, o1, c2, o2) = (&mut self.critic1, &mut self.opt1, &mut self.critic2, &mut self.opt2);
        if rayon::current_num_threads() > 1 && crate::nn::backend() == crate::nn::Backend::Fast {
            let mut r1 = rng.clone();
            let mut r2 = rng.clone();
            r2.discard(c1.mask_draws());
            let both = crate::nn::join(|| train(0, c1, o1, &mut r1), || train(1, c2, o2, &mut r2));
            *rng = r2;
            both
        } else {
            let first = train(0, c1, o1, rng);
            (first, train(1, c2, o2, rng))
        }
    }

    /// `∂/∂a` of `−mean_i w_i min_j Q_j(s_i, a_i)` through both critics' mean
    /// passes (the subgradient goes to the smaller critic), for rows `x = [s, a]`
    /// with `od` state columns; also returns `min_j Q_j` per row.
    pub fn min_q_action_grad(&self, x: &[f32], n: usize, od: usize, weights: Option<&[f32]>) -> (Vec<f32>, Vec<f32>) {
        let w = |i: usize| weights.map_or(1.0, |w| w[i]);
        let q2 = self.critic2.forward(x, n, Pass::Mean);
        let mut q1 = Vec::new();
        let v1 = self.critic1.vjp_for(Needs::Input, x, n, Pass::Mean, |out| {
            q1 = out.to_vec();
            (0..n).map(|i| if out[i] <= q2[i] { -w(i) / n as f32 } else { 0.0 }).collect()
        });
        let v2 = self
            .critic2
            .vjp_for(Needs::Input, x, n, Pass::Mean, |out| (0..n).map(|i| if out[i] < q1[i] { -w(i) / n as f32 } else { 0.0 }).collect());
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
}

/// `y_i = r_i + γ · not_done_i · min(q1_i, q2_i)`: the clipped double-Q target.
pub fn clipped_target(q1: &[f32], q2: &[f32], gamma: f64, b: &Batch) -> Vec<f32> {
    (0..b.n).map(|i| (b.reward[i] as f64 + gamma * b.not_done[i] as f64 * q1[i].min(q2[i]) as f64) as f32).collect()
}

/// `0.75·min + 0.25·max` of two critics' values (BCQ's and BEAR's soft clipped double Q), for `λ = mix`.
pub fn soft_min(q1: f32, q2: f32, mix: f64) -> f64 {
    let (lo, hi) = if q1 < q2 { (q1, q2) } else { (q2, q1) };
    mix * lo as f64 + (1.0 - mix) * hi as f64
}

/// BCQ's and BEAR's target: `y_i = r_i + γ · not_done_i · max_k soft_min(Q'_1, Q'_2)`
/// over `k` candidates per state (rows `i·k + j`).
pub fn soft_clipped_target(tq1: &[f32], tq2: &[f32], k: usize, mix: f64, gamma: f64, b: &Batch) -> Vec<f32> {
    (0..b.n)
        .map(|i| {
            let best = (0..k).map(|j| soft_min(tq1[i * k + j], tq2[i * k + j], mix)).fold(f64::MIN, f64::max);
            (b.reward[i] as f64 + gamma * b.not_done[i] as f64 * best) as f32
        })
        .collect()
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

/// Mean of the UWAC weights (1 when weighting is off).
pub fn mean_weight(weights: Option<&[f32]>) -> f64 {
    weights.map_or(1.0, |w| w.iter().map(|&v| v as f64).sum::<f64>() / w.len().max(1) as f64)
}
