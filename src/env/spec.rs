//! What the environments are to the rest of the crate: one environment
//! ([`Env`]), a batch stepped together ([`VecEnv`]), what a step returns and
//! an environment's shape ([`EnvSpec`]).

use crate::error::Result;

/// What one step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub obs: Vec<f32>,
    pub reward: f64,
    /// The episode ended in a terminal state (no bootstrap).
    pub terminated: bool,
    /// The time limit cut the episode (bootstrap).
    pub truncated: bool,
}

/// A continuous-control environment.
pub trait Env: Send {
    /// Gymnasium id, e.g. `Pendulum-v1`.
    fn name(&self) -> &'static str;
    fn obs_dim(&self) -> usize;
    fn act_dim(&self) -> usize;
    /// Per-dimension action bounds `(low, high)`.
    fn action_bounds(&self) -> (Vec<f32>, Vec<f32>);
    /// Episode length at which the time limit truncates.
    fn max_episode_steps(&self) -> usize;
    /// Starts an episode; `Some(seed)` reseeds the generator first.
    fn reset(&mut self, seed: Option<u64>) -> Vec<f32>;
    /// Applies an action (clipped to the bounds, as Gymnasium does).
    fn step(&mut self, action: &[f32]) -> Step;
}

/// What an environment is: dims, bounds and time limit.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EnvSpec {
    /// The id as the user wrote it (`Hopper-v5`, `gymnasium:Pendulum-v1`).
    pub id: String,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Observation bounds (±inf where unbounded).
    pub obs_low: Vec<f64>,
    pub obs_high: Vec<f64>,
    pub act_low: Vec<f32>,
    pub act_high: Vec<f32>,
    pub max_episode_steps: usize,
}

impl EnvSpec {
    /// The largest action magnitude, the scale of a tanh actor.
    pub fn max_action(&self) -> f32 {
        self.act_low.iter().chain(&self.act_high).fold(0.0f32, |m, v| m.max(v.abs()))
    }

    /// Uniform random actions in the bounds for `n` environments.
    pub fn random_actions(&self, n: usize, rng: &mut crate::nn::MaskRng) -> Vec<f32> {
        let mut a = Vec::with_capacity(n * self.act_dim);
        for _ in 0..n {
            for (&l, &h) in self.act_low.iter().zip(&self.act_high) {
                a.push(l + (h - l) * rng.uniform() as f32);
            }
        }
        a
    }
}

/// A batch of K environments of one id, stepped together.
///
/// `idx` names which of the K take part in a call, so finished episodes
/// drop out of a lock-step evaluation.
pub trait VecEnv: Send {
    fn spec(&self) -> &EnvSpec;
    /// K, the number of environments held.
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Resets environments `idx[j]` with `seeds[j]`; their observations, row-major.
    fn reset(&mut self, idx: &[usize], seeds: &[u64]) -> Result<Vec<f32>>;
    /// Steps environments `idx[j]` with action row `j` of `actions`.
    fn step(&mut self, idx: &[usize], actions: &[f32]) -> Result<Vec<Step>>;
}

/// Names of the built-in environments.
pub const ENV_NAMES: &[&str] = &["Pendulum-v1", "MountainCarContinuous-v0"];
