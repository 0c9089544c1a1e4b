//! What every learner is to the rest of the crate: the [`Learner`] trait,
//! the state every learner holds besides its networks ([`Core`]), its
//! checkpointed parts by name ([`Parts`]) and what an update reports
//! ([`UpdateStats`]).

use super::config::Config;
pub use super::parts::Parts;
use super::policy::Policy;
use super::snapshot::CriticSnapshot;
use super::twin::TwinCritic;
use crate::nn::MaskRng;
use crate::replay::{Batch, Normalizer};

/// Losses and statistics of one update.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UpdateStats {
    pub critic_loss: f64,
    /// Set on updates that also trained the actor.
    pub actor_loss: Option<f64>,
    pub q_mean: f64,
    /// Mean UWAC weight (1 when weighting is off).
    pub mean_weight: f64,
    /// Learner-specific values (temperature, CQL gap, MMD, VAE loss, …).
    pub extra: Vec<(&'static str, f64)>,
}

/// What every learner holds besides its networks: the shapes it acts on,
/// its generator (dropout masks, policy noise, sampled actions) and its
/// update count.
#[derive(Debug, Clone)]
pub struct Core {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub max_action: f32,
    pub rng: MaskRng,
    pub steps: u64,
}

impl Core {
    /// A learner at step 0 whose generator starts from `seed`.
    pub fn new(obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Self {
        Core { obs_dim, act_dim, max_action, rng: MaskRng::new(seed), steps: 0 }
    }
}

/// An offline learner: updates on normalised batches, publishes its critics
/// for the augmenter, acts, and exposes its state for checkpoints.
pub trait Learner: std::fmt::Debug + Send + Sync + CloneLearner {
    /// The learner's name as pipeline files spell it (`algo = "…"`).
    fn name(&self) -> &'static str;
    fn core(&self) -> &Core;
    fn core_mut(&mut self) -> &mut Core;
    /// One update on a normalised batch.
    fn update(&mut self, b: &Batch) -> UpdateStats;
    /// The networks the augmenter needs, stamped with `version`.
    fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot;
    /// The policy evaluation runs.
    fn policy(&self) -> Policy;
    /// Every network, learned scalar and optimiser by checkpoint name.
    fn parts_mut(&mut self) -> Parts<'_>;
    /// The twin critics (their hidden widths go into checkpoint metadata).
    fn critics(&self) -> &TwinCritic;

    /// Updates done so far.
    fn steps(&self) -> u64 {
        self.core().steps
    }
}

/// A boxed copy of a learner (an `Agent` is cloned to write its
/// checkpoint); every `Clone` learner has it.
pub trait CloneLearner {
    fn clone_box(&self) -> Box<dyn Learner>;
}

impl<T: Learner + Clone + 'static> CloneLearner for T {
    fn clone_box(&self) -> Box<dyn Learner> {
        Box::new(self.clone())
    }
}

/// A learner as the `[learner]` table names it: how it is built from the
/// table, its own keys' checks, its defaults and its name in tables. One
/// per learner file; [`super::kind`] maps each [`super::algo::Algo`] to its own.
pub trait Kind: Sync {
    /// The name papers and the results tables use (`TD3+BC`).
    fn label(&self) -> &'static str;
    /// `(actor_lr, critic_lr, hidden)` where the table leaves them unset.
    fn defaults(&self) -> (f64, f64, Vec<usize>);
    /// Every out-of-range value of this learner's own keys, each naming its key.
    fn problems(&self, cfg: &Config, p: &mut Vec<String>);
    /// Rows per batch where `[learner] batch_size` is unset.
    fn batch_size(&self) -> usize {
        256
    }
    /// Whether the loss needs each row's next dataset action `a'`
    /// ([`crate::replay::Batch::next_action`]).
    fn needs_next_action(&self) -> bool {
        false
    }
    /// A fresh learner; every random draw derives from `seed`.
    fn build(&self, cfg: &Config, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner>;
}
