//! Environments for evaluation and data collection: built-in ones and any
//! Gymnasium environment through a Python child ([`gym`]).
//!
//! The built-in environments match their Gymnasium namesakes in dynamics,
//! reward, observation layout, initial-state distribution and time limit.
//! Random numbers come from our own seeded generator, so the *distribution*
//! of initial states is Gymnasium's but the draws for a given seed are not
//! numpy's. An id that is not built in, or any id written
//! `gymnasium:ID` (e.g. `gymnasium:Pendulum-v1`), runs in Gymnasium itself,
//! with Gymnasium's seeding.
//!
//! Everything that steps environments does it through [`VecEnv`], a batch
//! of K environments of one id stepped together, so K lock-step episodes
//! cost one round trip to the Python child per step.

pub mod gym;
pub mod mountain_car;
pub mod pendulum;
pub mod spec;

pub use spec::{Env, EnvSpec, Step, VecEnv, ENV_NAMES};

use crate::error::{Error, Result};

/// K built-in environments as a [`VecEnv`].
pub struct Local {
    spec: EnvSpec,
    envs: Vec<Box<dyn Env>>,
}

impl Local {
    pub fn new(name: &str, k: usize) -> Result<Local> {
        let envs: Vec<Box<dyn Env>> = (0..k.max(1)).map(|_| make(name)).collect::<Result<_>>()?;
        let e = &envs[0];
        let (act_low, act_high) = e.action_bounds();
        let (obs_low, obs_high) = builtin_obs_bounds(name);
        let spec = EnvSpec {
            id: name.to_string(),
            obs_dim: e.obs_dim(),
            act_dim: e.act_dim(),
            obs_low,
            obs_high,
            act_low,
            act_high,
            max_episode_steps: e.max_episode_steps(),
        };
        Ok(Local { spec, envs })
    }
}

fn builtin_obs_bounds(name: &str) -> (Vec<f64>, Vec<f64>) {
    match name {
        "Pendulum-v1" => (vec![-1.0, -1.0, -pendulum::MAX_SPEED], vec![1.0, 1.0, pendulum::MAX_SPEED]),
        _ => (vec![mountain_car::MIN_POSITION, -mountain_car::MAX_SPEED], vec![mountain_car::MAX_POSITION, mountain_car::MAX_SPEED]),
    }
}

impl VecEnv for Local {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn len(&self) -> usize {
        self.envs.len()
    }
    fn reset(&mut self, idx: &[usize], seeds: &[u64]) -> Result<Vec<f32>> {
        let mut out = Vec::with_capacity(idx.len() * self.spec.obs_dim);
        for (&i, &s) in idx.iter().zip(seeds) {
            out.extend(self.envs[i].reset(Some(s)));
        }
        Ok(out)
    }
    fn step(&mut self, idx: &[usize], actions: &[f32]) -> Result<Vec<Step>> {
        let ad = self.spec.act_dim;
        Ok(idx.iter().enumerate().map(|(j, &i)| self.envs[i].step(&actions[j * ad..(j + 1) * ad])).collect())
    }
}

/// Prefix that forces an id through Gymnasium even when it is built in.
pub const GYMNASIUM_PREFIX: &str = "gymnasium:";

/// Environment variable naming the bridge's Python interpreter.
pub const PYTHON_ENV_VAR: &str = "UADA_PYTHON";

/// The interpreter the user named: `explicit` (`--python`, `[eval]
/// python`), else a non-empty `$UADA_PYTHON`.
pub fn configured_python(explicit: Option<&str>) -> Option<String> {
    explicit.map(str::to_string).or_else(|| std::env::var(PYTHON_ENV_VAR).ok().filter(|s| !s.is_empty()))
}

/// The interpreter for the bridge: [`configured_python`], else `python3`.
pub fn python_interpreter(explicit: Option<&str>) -> String {
    configured_python(explicit).unwrap_or_else(|| "python3".into())
}

/// Whether `id` runs in a Python child rather than built in.
pub fn is_bridged(id: &str) -> bool {
    id.starts_with(GYMNASIUM_PREFIX) || !ENV_NAMES.contains(&id)
}

/// K environments of `id`: built in, or Gymnasium in one child of `python`
/// (see [`python_interpreter`]).
pub fn make_vec(id: &str, k: usize, python: Option<&str>) -> Result<Box<dyn VecEnv>> {
    if !is_bridged(id) {
        return Ok(Box::new(Local::new(id, k)?));
    }
    let gym_id = id.strip_prefix(GYMNASIUM_PREFIX).unwrap_or(id);
    let mut b = gym::GymBridge::spawn(gym_id, k, &python_interpreter(python))?;
    b.set_id(id);
    Ok(Box::new(b))
}

/// The spec of `id` (starts and stops a bridge child for Gymnasium ids).
pub fn spec(id: &str, python: Option<&str>) -> Result<EnvSpec> {
    Ok(make_vec(id, 1, python)?.spec().clone())
}

/// Builds a built-in environment by its Gymnasium id.
pub fn make(name: &str) -> Result<Box<dyn Env>> {
    match name {
        "Pendulum-v1" => Ok(Box::new(pendulum::Pendulum::new(0))),
        "MountainCarContinuous-v0" => Ok(Box::new(mountain_car::MountainCar::new(0))),
        other => Err(Error::config(format!("unknown environment `{other}`; expected one of {}", ENV_NAMES.join(", ")))),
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
