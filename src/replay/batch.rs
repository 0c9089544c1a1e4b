//! A learner minibatch: normalised states, f32 flags, in the layout the
//! networks read.

use crate::data::schema::Transitions;

use super::normalizer::Normalizer;

/// A minibatch as learners see it: normalised states, `not_done = 1 − terminal`.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    pub n: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub obs: Vec<f32>,
    pub action: Vec<f32>,
    pub reward: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub not_done: Vec<f32>,
    /// The dataset's next action `a'` of each row (`n × act_dim`), for
    /// learners that need it ([`crate::learner::Kind::needs_next_action`];
    /// empty otherwise).
    pub next_action: Vec<f32>,
    /// How many rows came from the augmented region.
    pub augmented_rows: usize,
    /// The sampled rows in raw units and their store ids, kept when the
    /// every-batch schedule will augment this minibatch.
    pub source: Option<Box<(Transitions, Vec<u64>)>>,
}

impl Batch {
    /// Builds a learner batch from sampled transitions.
    pub fn from_transitions(t: &Transitions, norm: &Normalizer) -> Self {
        let mut obs = t.obs.clone();
        let mut next_obs = t.next_obs.clone();
        norm.normalize(&mut obs);
        norm.normalize(&mut next_obs);
        Batch {
            n: t.len(),
            obs_dim: t.obs_dim,
            act_dim: t.act_dim,
            obs,
            action: t.action.clone(),
            reward: t.reward.clone(),
            next_obs,
            not_done: t.terminal.iter().map(|&d| if d { 0.0 } else { 1.0 }).collect(),
            next_action: Vec::new(),
            augmented_rows: t.generation.iter().filter(|&&g| g > 0).count(),
            source: None,
        }
    }
}
