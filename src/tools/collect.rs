//! `uada collect`: D4RL-style datasets from scripted behaviour policies.
//!
//! Behaviours, in rising quality:
//! - `random`: uniform actions in the bounds;
//! - `medium`: the expert degraded — with probability [`MEDIUM_RANDOM_PROB`]
//!   a uniform action, otherwise the expert's plus Gaussian noise
//!   ([`MEDIUM_NOISE`]) — scoring roughly 40–60 normalised;
//! - `medium-replay`: a replay-buffer-like mixture whose episodes rise in
//!   quality linearly from `random` to `medium`;
//! - `medium-expert`: alternating `medium` and `expert` episodes (half each);
//! - `expert`: the scripted controller.
//!
//! Reference scores: `ref_min` is the mean return of the uniform random
//! policy and `ref_max` that of the expert, each over [`REF_EPISODES`]
//! episodes from seeds derived from the collection seed, measured here and
//! stored in the file's metadata.

use crate::env::{self, mountain_car, pendulum, Env};
use crate::error::{Error, Result};
use crate::nn::MaskRng;
use crate::data::schema::{DatasetMeta, Transitions};

/// Probability of a uniform action in the `medium` behaviour.
pub const MEDIUM_RANDOM_PROB: f64 = 0.6;
/// Std of the Gaussian noise added to the expert's torque in `medium`.
pub const MEDIUM_NOISE: f64 = 1.0;
/// MountainCar's energy pumping survives random actions, so its `medium`
/// (and the noisy episodes of `medium-replay`) also negate the expert's push
/// with this probability.
pub const MOUNTAIN_CAR_MEDIUM_FLIP: f64 = 0.31;
/// Episodes used to measure each reference score.
pub const REF_EPISODES: u64 = 200;

/// A behaviour policy for `uada collect`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Behavior {
    Random,
    Expert,
    Medium,
    MediumReplay,
    MediumExpert,
}

impl Behavior {
    /// D4RL-style suffix (`medium-replay`).
    pub fn name(self) -> &'static str {
        match self {
            Behavior::Random => "random",
            Behavior::Expert => "expert",
            Behavior::Medium => "medium",
            Behavior::MediumReplay => "medium-replay",
            Behavior::MediumExpert => "medium-expert",
        }
    }
}

/// How noisy one episode's actor is: `(random-action probability, noise std)`.
fn episode_quality(b: Behavior, episode: u64, episodes: u64) -> (f64, f64) {
    match b {
        Behavior::Random => (1.0, 0.0),
        Behavior::Expert => (0.0, 0.0),
        Behavior::Medium => (MEDIUM_RANDOM_PROB, MEDIUM_NOISE),
        Behavior::MediumReplay => {
            let q = if episodes <= 1 {
                1.0
            } else {
                episode as f64 / (episodes - 1) as f64
            };
            (
                1.0 + q * (MEDIUM_RANDOM_PROB - 1.0),
                MEDIUM_NOISE + (1.0 - q) * 1.0,
            )
        }
        Behavior::MediumExpert => {
            if episode % 2 == 0 {
                (MEDIUM_RANDOM_PROB, MEDIUM_NOISE)
            } else {
                (0.0, 0.0)
            }
        }
    }
}

fn flip_prob(env_name: &str, random_prob: f64) -> f64 {
    if env_name == "MountainCarContinuous-v0" && random_prob > 0.0 && random_prob < 1.0 {
        MOUNTAIN_CAR_MEDIUM_FLIP
    } else {
        0.0
    }
}

/// The scripted expert of a built-in environment.
pub fn expert_action(env_name: &str, obs: &[f32]) -> Result<Vec<f32>> {
    match env_name {
        "Pendulum-v1" => Ok(vec![pendulum::expert_action(obs)]),
        "MountainCarContinuous-v0" => Ok(vec![mountain_car::expert_action(obs)]),
        other => Err(Error::config(format!("no scripted expert for environment `{other}`"))),
    }
}

struct Actor<'a> {
    env_name: &'a str,
    /// Probability of negating the expert's action (0 draws nothing).
    flip_prob: f64,
    low: Vec<f32>,
    high: Vec<f32>,
    random_prob: f64,
    noise: f64,
    rng: MaskRng,
}

impl Actor<'_> {
    fn act(&mut self, obs: &[f32]) -> Vec<f32> {
        if self.random_prob >= 1.0 || self.rng.uniform() < self.random_prob {
            return self
                .low
                .iter()
                .zip(&self.high)
                .map(|(&l, &h)| l + (h - l) * self.rng.uniform() as f32)
                .collect();
        }
        let mut a = expert_action(self.env_name, obs).expect("expert exists for a built-in env");
        if self.flip_prob > 0.0 && self.rng.uniform() < self.flip_prob {
            a.iter_mut().for_each(|v| *v = -*v);
        }
        for (k, v) in a.iter_mut().enumerate() {
            *v = (*v + (self.noise * self.rng.normal()) as f32).clamp(self.low[k], self.high[k]);
        }
        a
    }
}

/// Mean return of a behaviour (random or expert) over `episodes` seeded episodes.
pub fn mean_return(env_name: &str, behavior: Behavior, episodes: u64, seed: u64) -> Result<f64> {
    let mut e = env::make(env_name)?;
    let (low, high) = e.action_bounds();
    let (random_prob, noise) = episode_quality(behavior, 0, 1);
    let mut actor = Actor {
        env_name,
        flip_prob: flip_prob(env_name, random_prob),
        low,
        high,
        random_prob,
        noise,
        rng: MaskRng::new(seed ^ 0x5EED),
    };
    let mut total = 0.0;
    for k in 0..episodes {
        total += env::run_episode(e.as_mut(), seed.wrapping_add(k), &mut |o| actor.act(o));
    }
    Ok(total / episodes as f64)
}

/// Collects `transitions` rows from `behavior` in `env_name`.
pub fn collect(
    env_name: &str,
    behavior: Behavior,
    transitions: usize,
    seed: u64,
) -> Result<(Transitions, DatasetMeta)> {
    if transitions == 0 {
        return Err(Error::config("--transitions must be at least 1"));
    }
    let mut e: Box<dyn Env> = env::make(env_name)?;
    expert_action(env_name, &e.reset(Some(0)))?;
    let (low, high) = e.action_bounds();
    let horizon = e.max_episode_steps();
    let episodes = transitions.div_ceil(horizon) as u64;
    let mut data = Transitions::with_capacity(e.obs_dim(), e.act_dim(), transitions);
    let mut episode = 0u64;
    while data.len() < transitions {
        let (random_prob, noise) = episode_quality(behavior, episode, episodes);
        let mut actor = Actor {
            env_name,
            flip_prob: flip_prob(env_name, random_prob),
            low: low.clone(),
            high: high.clone(),
            random_prob,
            noise,
            rng: MaskRng::new(seed.wrapping_mul(1_000_003).wrapping_add(episode)),
        };
        let mut obs = e.reset(Some(seed.wrapping_mul(7_919).wrapping_add(episode)));
        let mut step = 0u32;
        loop {
            let a = actor.act(&obs);
            let s = e.step(&a);
            let last_row = data.len() + 1 == transitions;
            let timeout = s.truncated || (last_row && !s.terminated);
            data.push_dataset_row(&obs, &a, s.reward as f32, &s.obs, s.terminated, timeout, episode, step);
            step += 1;
            obs = s.obs;
            if s.terminated || s.truncated || data.len() >= transitions {
                break;
            }
        }
        episode += 1;
    }
    let ref_seed = seed.wrapping_add(1 << 32);
    let ref_min = mean_return(env_name, Behavior::Random, REF_EPISODES, ref_seed)?;
    let ref_max = mean_return(env_name, Behavior::Expert, REF_EPISODES, ref_seed)?;
    let short = match env_name {
        "MountainCarContinuous-v0" => "mountaincar".to_string(),
        _ => env_name.split('-').next().unwrap_or(env_name).to_lowercase(),
    };
    let meta = DatasetMeta {
        env: env_name.to_string(),
        dataset: format!("{short}-{}-v0", behavior.name()),
        behavior: behavior.name().to_string(),
        ref_min_score: Some(ref_min),
        ref_max_score: Some(ref_max),
        extra: [
            ("uada.collect_seed".to_string(), seed.to_string()),
            ("uada.episodes".to_string(), episode.to_string()),
        ]
        .into_iter()
        .collect(),
    };
    Ok((data, meta))
}

/// Per-episode returns of a dataset (episodes in row order).
pub fn episode_returns(t: &Transitions) -> Vec<f64> {
    let mut out = Vec::new();
    let mut cur: Option<(u64, f64)> = None;
    for i in 0..t.len() {
        match &mut cur {
            Some((ep, r)) if *ep == t.episode[i] => *r += t.reward[i] as f64,
            _ => {
                if let Some((_, r)) = cur.take() {
                    out.push(r);
                }
                cur = Some((t.episode[i], t.reward[i] as f64));
            }
        }
    }
    if let Some((_, r)) = cur {
        out.push(r);
    }
    out
}
