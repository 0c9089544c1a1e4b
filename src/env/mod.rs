//! Built-in environments for evaluation and data collection.
//!
//! Each matches its Gymnasium namesake in dynamics, reward, observation
//! layout, initial-state distribution and time limit. Random numbers come
//! from our own seeded generator, so the *distribution* of initial states is
//! Gymnasium's but the draws for a given seed are not numpy's.

pub mod mountain_car;
pub mod pendulum;

use crate::error::{Error, Result};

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

/// Names of the built-in environments.
pub const ENV_NAMES: &[&str] = &["Pendulum-v1", "MountainCarContinuous-v0"];

/// Builds a built-in environment by its Gymnasium id.
pub fn make(name: &str) -> Result<Box<dyn Env>> {
    match name {
        "Pendulum-v1" => Ok(Box::new(pendulum::Pendulum::new(0))),
        "MountainCarContinuous-v0" => Ok(Box::new(mountain_car::MountainCar::new(0))),
        other => Err(Error::config(format!(
            "unknown environment `{other}`; expected one of {}",
            ENV_NAMES.join(", ")
        ))),
    }
}

/// Return of one episode of `policy` from `env` reset with `seed`.
pub fn run_episode(env: &mut dyn Env, seed: u64, policy: &mut dyn FnMut(&[f32]) -> Vec<f32>) -> f64 {
    let mut obs = env.reset(Some(seed));
    let mut ret = 0.0;
    loop {
        let a = policy(&obs);
        let s = env.step(&a);
        ret += s.reward;
        obs = s.obs;
        if s.terminated || s.truncated {
            return ret;
        }
    }
}
