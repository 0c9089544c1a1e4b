//! `MountainCarContinuous-v0`, as Gymnasium defines it.
//!
//! State `(position, velocity)`; one step with `force = clip(a, −1, 1)`:
//!
//! ```text
//! velocity' = clip(velocity + 0.0015·force − 0.0025·cos(3·position), ±0.07)
//! position' = clip(position + velocity', −1.2, 0.6)
//! velocity' = 0 if position' = −1.2 and velocity' < 0
//! terminated = position' ≥ 0.45 and velocity' ≥ 0
//! reward = 100·terminated − 0.1·a²        (a unclipped, as Gymnasium does)
//! ```
//!
//! The state is kept in f32 between steps, as Gymnasium stores it; reset
//! draws `position ~ U(−0.6, −0.4)`, `velocity = 0`; the time limit is 999
//! steps.

use rand::{Rng, SeedableRng};

use super::spec::{Env, Step};

pub const MIN_POSITION: f64 = -1.2;
pub const MAX_POSITION: f64 = 0.6;
pub const MAX_SPEED: f64 = 0.07;
pub const GOAL_POSITION: f64 = 0.45;
pub const GOAL_VELOCITY: f64 = 0.0;
pub const POWER: f64 = 0.0015;
pub const MAX_EPISODE_STEPS: usize = 999;

/// The continuous mountain car.
#[derive(Debug, Clone)]
pub struct MountainCar {
    pub position: f32,
    pub velocity: f32,
    steps: usize,
    rng: rand::rngs::StdRng,
}

impl MountainCar {
    /// A car whose generator starts from `seed`.
    pub fn new(seed: u64) -> Self {
        MountainCar { position: -0.5, velocity: 0.0, steps: 0, rng: rand::rngs::StdRng::seed_from_u64(seed) }
    }

    /// Puts the car in a given state.
    pub fn set_state(&mut self, position: f32, velocity: f32) {
        self.position = position;
        self.velocity = velocity;
        self.steps = 0;
    }
}

impl Env for MountainCar {
    fn name(&self) -> &'static str {
        "MountainCarContinuous-v0"
    }
    fn obs_dim(&self) -> usize {
        2
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn action_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        (vec![-1.0], vec![1.0])
    }
    fn max_episode_steps(&self) -> usize {
        MAX_EPISODE_STEPS
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
        if let Some(s) = seed {
            self.rng = rand::rngs::StdRng::seed_from_u64(s);
        }
        self.position = self.rng.gen_range(-0.6..-0.4) as f32;
        self.velocity = 0.0;
        self.steps = 0;
        vec![self.position, self.velocity]
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let a = action[0] as f64;
        let force = a.clamp(-1.0, 1.0);
        let mut position = self.position as f64;
        let mut velocity = self.velocity as f64;
        velocity += force * POWER - 0.0025 * (3.0 * position).cos();
        velocity = velocity.clamp(-MAX_SPEED, MAX_SPEED);
        position += velocity;
        position = position.clamp(MIN_POSITION, MAX_POSITION);
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        let terminated = position >= GOAL_POSITION && velocity >= GOAL_VELOCITY;
        let reward = if terminated { 100.0 } else { 0.0 } - a * a * 0.1;
        self.position = position as f32;
        self.velocity = velocity as f32;
        self.steps += 1;
        Step { obs: vec![self.position, self.velocity], reward, terminated, truncated: !terminated && self.steps >= MAX_EPISODE_STEPS }
    }
}

/// A strong scripted controller: push in the direction of motion (left
/// from rest), which pumps energy until the car crests the right hill.
pub fn expert_action(obs: &[f32]) -> f32 {
    if obs[1] > 0.0 {
        1.0
    } else {
        -1.0
    }
}
