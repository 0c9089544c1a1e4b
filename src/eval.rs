//! Policy evaluation in an environment (built in, or Gymnasium's).
//!
//! The `K` episodes run in lockstep so each step is one batched forward pass
//! of the actor. Episode `k` resets with `seed + k`, so an evaluation is
//! reproducible and the same seeds score every checkpoint of a run.

use crate::data::schema::DatasetMeta;
use crate::env;
use crate::error::Result;
use crate::learner::Policy;
use crate::nn::MaskRng;
use crate::replay::Normalizer;
use serde::Deserialize;

/// Returns of one evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalResult {
    pub returns: Vec<f64>,
    pub mean_return: f64,
    pub std_return: f64,
    /// Normalised score of the mean return, when reference scores are known.
    pub normalized_score: Option<f64>,
}

/// Runs `episodes` episodes of `policy` (which sees normalised states) in
/// `episodes` fresh environments `env_name` (a Gymnasium id runs through
/// the bridge with interpreter `python`, see [`env::python_interpreter`]).
pub fn evaluate(
    policy: &Policy,
    norm: &Normalizer,
    env_name: &str,
    python: Option<&str>,
    episodes: usize,
    seed: u64,
    meta: &DatasetMeta,
) -> Result<EvalResult> {
    let mut envs = env::make_vec(env_name, episodes, python)?;
    evaluate_in(envs.as_mut(), policy, norm, seed, meta)
}

/// Runs one episode per environment of `envs`, in lock step. Episode `k`
/// resets with `seed + k`. Policies that draw (BCQ's candidates) use a
/// generator seeded from `seed`, so evaluations stay reproducible.
pub fn evaluate_in(envs: &mut dyn env::VecEnv, policy: &Policy, norm: &Normalizer, seed: u64, meta: &DatasetMeta) -> Result<EvalResult> {
    let episodes = envs.len();
    let spec = envs.spec();
    let od = spec.obs_dim;
    if norm.mean.len() != od || policy.act_dim() != spec.act_dim {
        return Err(crate::error::Error::Env {
            env: spec.id.clone(),
            message: format!(
                "the policy takes {}-dimensional observations and gives {}-dimensional actions; \
                 the environment's are {od} and {}",
                norm.mean.len(),
                policy.act_dim(),
                spec.act_dim
            ),
        });
    }
    let all: Vec<usize> = (0..episodes).collect();
    let seeds: Vec<u64> = (0..episodes as u64).map(|k| seed.wrapping_add(k)).collect();
    let first = envs.reset(&all, &seeds)?;
    let mut obs: Vec<Vec<f32>> = first.chunks(od.max(1)).map(<[f32]>::to_vec).collect();
    let mut rng = MaskRng::new(seed ^ 0xE7A1);
    let mut returns = vec![0.0; episodes];
    let mut active: Vec<bool> = vec![true; episodes];
    while active.iter().any(|&a| a) {
        let idx: Vec<usize> = (0..episodes).filter(|&k| active[k]).collect();
        let mut x = Vec::with_capacity(idx.len() * od);
        for &k in &idx {
            x.extend_from_slice(&obs[k]);
        }
        norm.normalize(&mut x);
        let acts = policy.act(&x, idx.len(), &mut rng);
        for (s, &k) in envs.step(&idx, &acts)?.into_iter().zip(&idx) {
            returns[k] += s.reward;
            obs[k] = s.obs;
            if s.terminated || s.truncated {
                active[k] = false;
            }
        }
    }
    let n = episodes.max(1) as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    Ok(EvalResult { normalized_score: meta.normalized_score(mean), returns, mean_return: mean, std_return: std })
}

/// `[eval]`: periodic evaluation in the environment.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Evaluate every this many learner steps (0: only at the end).
    #[serde(default = "default_eval_every")]
    pub every: u64,
    #[serde(default = "default_eval_episodes")]
    pub episodes: usize,
    /// Python interpreter for Gymnasium environments (default
    /// `$UADA_PYTHON`, else `python3`).
    #[serde(default)]
    pub python: Option<String>,
}

fn default_eval_every() -> u64 {
    5_000
}
fn default_eval_episodes() -> usize {
    10
}

impl Default for Config {
    fn default() -> Self {
        toml::from_str("").expect("all eval fields have defaults")
    }
}

impl Config {
    /// Every out-of-range value, each naming its `eval.` key.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if self.episodes == 0 {
            p.push("eval.episodes: must be at least 1, got 0".into());
        }
        p
    }
}
