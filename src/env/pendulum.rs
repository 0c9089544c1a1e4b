//! `Pendulum-v1`, as Gymnasium defines it.
//!
//! State `(θ, θ̇)` with θ = 0 upright. One step with torque
//! `u = clip(a, −2, 2)`:
//!
//! ```text
//! cost  = angle_normalize(θ)² + 0.1·θ̇² + 0.001·u²
//! θ̇'    = clip(θ̇ + (3g/(2l)·sin θ + 3/(m l²)·u)·dt, −8, 8)
//! θ'    = θ + θ̇'·dt
//! ```
//!
//! with g = 10, m = 1, l = 1, dt = 0.05, reward `−cost`, observation
//! `[cos θ, sin θ, θ̇]`, reset `θ ~ U(−π, π)`, `θ̇ ~ U(−1, 1)`, and a 200-step
//! time limit (truncation; Pendulum never terminates). Dynamics run in f64
//! like numpy; observations are f32.

use rand::{Rng, SeedableRng};

use super::spec::{Env, Step};

pub const MAX_SPEED: f64 = 8.0;
pub const MAX_TORQUE: f64 = 2.0;
pub const DT: f64 = 0.05;
pub const G: f64 = 10.0;
pub const M: f64 = 1.0;
pub const L: f64 = 1.0;
pub const MAX_EPISODE_STEPS: usize = 200;

/// Wraps an angle into [−π, π).
pub fn angle_normalize(x: f64) -> f64 {
    (x + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

/// The pendulum swing-up task.
#[derive(Debug, Clone)]
pub struct Pendulum {
    pub theta: f64,
    pub theta_dot: f64,
    steps: usize,
    rng: rand::rngs::StdRng,
}

impl Pendulum {
    /// A pendulum whose generator starts from `seed`.
    pub fn new(seed: u64) -> Self {
        Pendulum { theta: 0.0, theta_dot: 0.0, steps: 0, rng: rand::rngs::StdRng::seed_from_u64(seed) }
    }

    /// Puts the pendulum in a given state (for tests and scripted starts).
    pub fn set_state(&mut self, theta: f64, theta_dot: f64) {
        self.theta = theta;
        self.theta_dot = theta_dot;
        self.steps = 0;
    }

    /// The observation `[cos θ, sin θ, θ̇]`.
    pub fn observation(&self) -> Vec<f32> {
        vec![self.theta.cos() as f32, self.theta.sin() as f32, self.theta_dot as f32]
    }
}

impl Env for Pendulum {
    fn name(&self) -> &'static str {
        "Pendulum-v1"
    }
    fn obs_dim(&self) -> usize {
        3
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn action_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        (vec![-MAX_TORQUE as f32], vec![MAX_TORQUE as f32])
    }
    fn max_episode_steps(&self) -> usize {
        MAX_EPISODE_STEPS
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
        if let Some(s) = seed {
            self.rng = rand::rngs::StdRng::seed_from_u64(s);
        }
        self.theta = self.rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
        self.theta_dot = self.rng.gen_range(-1.0..1.0);
        self.steps = 0;
        self.observation()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let u = (action[0] as f64).clamp(-MAX_TORQUE, MAX_TORQUE);
        let (th, thdot) = (self.theta, self.theta_dot);
        let cost = angle_normalize(th).powi(2) + 0.1 * thdot.powi(2) + 0.001 * u.powi(2);
        let new_thdot = (thdot + (3.0 * G / (2.0 * L) * th.sin() + 3.0 / (M * L * L) * u) * DT).clamp(-MAX_SPEED, MAX_SPEED);
        let new_th = th + new_thdot * DT;
        self.theta = new_th;
        self.theta_dot = new_thdot;
        self.steps += 1;
        Step { obs: self.observation(), reward: -cost, terminated: false, truncated: self.steps >= MAX_EPISODE_STEPS }
    }
}

/// A strong scripted swing-up controller: energy pumping far from the top,
/// a PD law near it. Returns a torque in [−2, 2].
pub fn expert_action(obs: &[f32]) -> f32 {
    let (c, s, thdot) = (obs[0] as f64, obs[1] as f64, obs[2] as f64);
    let th = s.atan2(c);
    // Energy of θ̈ = 15 sin θ + 3u, zero velocity at the top gives E* = 15.
    let energy = 0.5 * thdot * thdot + 15.0 * c;
    let u = if c > 0.85 && energy < 19.0 {
        -(10.0 * th + 2.0 * thdot)
    } else {
        let e_err = 15.0 - energy;
        let dir = if thdot.abs() < 1e-3 { 1.0 } else { thdot.signum() };
        (0.5 * e_err * dir).clamp(-MAX_TORQUE, MAX_TORQUE)
    };
    u.clamp(-MAX_TORQUE, MAX_TORQUE) as f32
}
