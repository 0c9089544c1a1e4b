//! TD3's delayed, smoothed deterministic actor step (Fujimoto et al. 2018),
//! shared by TD3+BC and ReBRAC: the target actor's action with clipped
//! Gaussian noise in the TD target, and the actor and targets trained once
//! every `policy_delay` critic updates.

use super::config::Config;
use crate::nn::{MaskRng, Mlp, Pass};
use crate::replay::Batch;

/// The delayed actor step's settings (`policy_noise`, `noise_clip`,
/// `policy_delay`; TD3's 0.2, 0.5, 2 by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayedActor {
    /// Target smoothing noise, as a share of the action bound.
    pub policy_noise: f64,
    /// Its clip, as a share of the action bound.
    pub noise_clip: f64,
    /// Critic updates per actor and target update.
    pub policy_delay: u64,
}

impl Default for DelayedActor {
    fn default() -> Self {
        DelayedActor { policy_noise: 0.2, noise_clip: 0.5, policy_delay: 2 }
    }
}

impl DelayedActor {
    /// The `[learner]` table's settings.
    pub fn from_config(cfg: &Config) -> DelayedActor {
        DelayedActor { policy_noise: cfg.policy_noise, noise_clip: cfg.noise_clip, policy_delay: cfg.policy_delay }
    }

    /// Whether the update that brought the learner to `step` trains the
    /// actor and moves the targets.
    pub fn trains_actor(&self, step: u64) -> bool {
        step.is_multiple_of(self.policy_delay)
    }
}

/// `ã = clip(π'(s') + M·clip(N(0, policy_noise²), ±noise_clip), ±M)` for a
/// batch's next states (mean pass; one normal draw per element, in order).
pub fn smoothed_target_actions(actor_target: &Mlp, b: &Batch, d: &DelayedActor, max_action: f32, rng: &mut MaskRng) -> Vec<f32> {
    let mut next_a = actor_target.forward(&b.next_obs, b.n, Pass::Mean);
    for v in next_a.iter_mut() {
        let m = max_action as f64;
        let noise = m * (d.policy_noise * rng.normal()).clamp(-d.noise_clip, d.noise_clip);
        *v = (*v + noise as f32).clamp(-max_action, max_action);
    }
    next_a
}
