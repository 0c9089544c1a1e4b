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
//! episodes from seeds derived from the collection seed, measured at
//! collection and stored in the file's metadata.
//!
//! Any environment, Gymnasium's included ([`collect_from`]):
//! - `random`: uniform actions in the action space's bounds;
//! - `checkpoint:PATH`: a saved actor (`uada run`, `uada train-online`),
//!   deterministic, plus `N(0, σ²)` per action dimension with `--noise σ`
//!   (in action units), clipped to the bounds; several `--policy` values
//!   take turns by episode (a `medium-expert` mix);
//! - `replay:PATH`: the first `--transitions` rows of a recorded replay
//!   buffer (`uada train-online`'s `replay.parquet`), D4RL's
//!   `medium-replay` construction; a cut episode's last row becomes a
//!   timeout.
//!
//! Their reference scores are D4RL's for Hopper, HalfCheetah and Walker2d,
//! the measured ones for the built-in environments, and absent otherwise.

use crate::data::schema::DatasetRow;
use crate::data::schema::{DatasetMeta, Transitions};
use crate::env::{self, mountain_car, pendulum, Env};
use crate::error::{Error, Result};
use crate::nn::MaskRng;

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
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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

    /// The behaviour named `name` ([`Behavior::name`]'s spelling).
    pub fn from_name(name: &str) -> Option<Behavior> {
        [Behavior::Random, Behavior::Expert, Behavior::Medium, Behavior::MediumReplay, Behavior::MediumExpert]
            .into_iter()
            .find(|b| b.name() == name)
    }
}

/// How noisy one episode's actor is: `(random-action probability, noise std)`.
fn episode_quality(b: Behavior, episode: u64, episodes: u64) -> (f64, f64) {
    match b {
        Behavior::Random => (1.0, 0.0),
        Behavior::Expert => (0.0, 0.0),
        Behavior::Medium => (MEDIUM_RANDOM_PROB, MEDIUM_NOISE),
        Behavior::MediumReplay => {
            let q = if episodes <= 1 { 1.0 } else { episode as f64 / (episodes - 1) as f64 };
            (1.0 + q * (MEDIUM_RANDOM_PROB - 1.0), MEDIUM_NOISE + (1.0 - q) * 1.0)
        }
        Behavior::MediumExpert => {
            if episode.is_multiple_of(2) {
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
            return self.low.iter().zip(&self.high).map(|(&l, &h)| l + (h - l) * self.rng.uniform() as f32).collect();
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
    let mut actor =
        Actor { env_name, flip_prob: flip_prob(env_name, random_prob), low, high, random_prob, noise, rng: MaskRng::new(seed ^ 0x5EED) };
    let mut total = 0.0;
    for k in 0..episodes {
        total += env::run_episode(e.as_mut(), seed.wrapping_add(k), &mut |o| actor.act(o));
    }
    Ok(total / episodes as f64)
}

/// Collects `transitions` rows from `behavior` in `env_name`.
pub fn collect(env_name: &str, behavior: Behavior, transitions: usize, seed: u64) -> Result<(Transitions, DatasetMeta)> {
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
        let obs = e.reset(Some(seed.wrapping_mul(7_919).wrapping_add(episode)));
        record_episode(&mut data, transitions, episode, obs, |o| actor.act(o), |a| Ok(e.step(a)))?;
        episode += 1;
    }
    let ref_seed = seed.wrapping_add(1 << 32);
    let ref_min = mean_return(env_name, Behavior::Random, REF_EPISODES, ref_seed)?;
    let ref_max = mean_return(env_name, Behavior::Expert, REF_EPISODES, ref_seed)?;
    let short = task_short(env_name);
    let dataset = format!("{short}-{}-v0", behavior.name());
    let meta = collection_meta(env_name, dataset, behavior.name().to_string(), (Some(ref_min), Some(ref_max)), seed, episode);
    Ok((data, meta))
}

/// The metadata of a collected dataset.
fn collection_meta(
    env_name: &str,
    dataset: String,
    behavior: String,
    (ref_min_score, ref_max_score): (Option<f64>, Option<f64>),
    seed: u64,
    episodes: u64,
) -> DatasetMeta {
    DatasetMeta {
        env: env_name.to_string(),
        dataset,
        behavior,
        ref_min_score,
        ref_max_score,
        extra: [("uada.collect_seed".to_string(), seed.to_string()), ("uada.episodes".to_string(), episodes.to_string())]
            .into_iter()
            .collect(),
    }
}

/// Appends one episode from `obs` to `data`, stopping at `transitions`
/// rows: `act` picks each action, `step` applies it. A time-limit cut, or
/// the cut at the last row, is a timeout.
fn record_episode(
    data: &mut Transitions,
    transitions: usize,
    episode: u64,
    mut obs: Vec<f32>,
    mut act: impl FnMut(&[f32]) -> Vec<f32>,
    mut step: impl FnMut(&[f32]) -> Result<env::Step>,
) -> Result<()> {
    let mut t = 0u32;
    loop {
        let a = act(&obs);
        let s = step(&a)?;
        let last_row = data.len() + 1 == transitions;
        let timeout = s.truncated || (last_row && !s.terminated);
        data.push_dataset_row(DatasetRow {
            obs: &obs,
            action: &a,
            reward: s.reward as f32,
            next_obs: &s.obs,
            terminal: s.terminated,
            timeout,
            episode,
            step: t,
        });
        t += 1;
        obs = s.obs;
        if s.terminated || s.truncated || data.len() >= transitions {
            return Ok(());
        }
    }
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

/// A behaviour for [`collect_from`]: `random`, `checkpoint:PATH` or `replay:PATH`.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    Random,
    Checkpoint(std::path::PathBuf),
    Replay(std::path::PathBuf),
}

impl std::str::FromStr for Source {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        if s == "random" {
            Ok(Source::Random)
        } else if let Some(p) = s.strip_prefix("checkpoint:") {
            Ok(Source::Checkpoint(p.into()))
        } else if let Some(p) = s.strip_prefix("replay:") {
            Ok(Source::Replay(p.into()))
        } else {
            Err(format!("`{s}`: expected random, expert, medium, medium-replay, medium-expert, checkpoint:PATH or replay:PATH"))
        }
    }
}

impl Source {
    fn label(&self, noise: f64) -> String {
        match self {
            Source::Random => "random".into(),
            Source::Checkpoint(p) => {
                let name = p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned());
                if noise > 0.0 {
                    format!("checkpoint:{name}+noise{noise}")
                } else {
                    format!("checkpoint:{name}")
                }
            }
            Source::Replay(p) => format!("replay:{}", p.display()),
        }
    }
}

/// How [`collect_from`] collects.
#[derive(Debug, Clone)]
pub struct SourceOptions {
    /// Interpreter for a Gymnasium environment.
    pub python: Option<String>,
    /// Gaussian action noise (action units) for checkpoint policies.
    pub noise: f64,
    /// The dataset name stored in the metadata (default `<task>-<behaviour>-v0`).
    pub name: Option<String>,
    /// `replay:PATH` only: thin the first this many rows by whole episodes
    /// ([`thin_episodes`]) instead of taking the first `transitions`.
    pub replay_upto: Option<usize>,
    /// Show elapsed time and time left ([`crate::progress::Ticker`]).
    pub progress: bool,
}

/// The task's short name in dataset names: `hopper` for `Hopper-v5` (and
/// `gymnasium:Hopper-v5`), `mountaincar` for MountainCarContinuous-v0.
pub fn task_short(env_name: &str) -> String {
    match env_name {
        "MountainCarContinuous-v0" => "mountaincar".to_string(),
        _ => env_name.trim_start_matches(env::GYMNASIUM_PREFIX).split('-').next().unwrap_or(env_name).to_lowercase(),
    }
}

/// Reference scores for a dataset of `env_name`: D4RL's when it is one of
/// its tasks, the measured random/expert returns of a built-in one.
fn reference_scores(env_name: &str, seed: u64) -> Result<(Option<f64>, Option<f64>)> {
    if let Some((lo, hi)) = crate::data::schema::d4rl_reference(env_name) {
        return Ok((Some(lo), Some(hi)));
    }
    if env::is_bridged(env_name) {
        return Ok((None, None));
    }
    let ref_seed = seed.wrapping_add(1 << 32);
    Ok((
        Some(mean_return(env_name, Behavior::Random, REF_EPISODES, ref_seed)?),
        Some(mean_return(env_name, Behavior::Expert, REF_EPISODES, ref_seed)?),
    ))
}

/// Collects `transitions` rows in `env_name` (built in or Gymnasium) from
/// `sources`, which take turns by episode (episode `e` resets with seed
/// `seed·7919 + e`).
pub fn collect_from(
    env_name: &str,
    sources: &[Source],
    transitions: usize,
    seed: u64,
    opts: &SourceOptions,
) -> Result<(Transitions, DatasetMeta)> {
    if transitions == 0 {
        return Err(Error::config("--transitions must be at least 1"));
    }
    if sources.is_empty() {
        return Err(Error::config("--policy: name at least one behaviour"));
    }
    if let [Source::Replay(path)] = sources {
        return replay_prefix(env_name, path, transitions, opts);
    }
    if sources.iter().any(|s| matches!(s, Source::Replay(_))) {
        return Err(Error::config("--policy replay:PATH cannot be mixed with other policies"));
    }
    if !(opts.noise >= 0.0 && opts.noise.is_finite()) {
        return Err(Error::config(format!("--noise: must be a finite value ≥ 0, got {}", opts.noise)));
    }
    let mut envs = env::make_vec(env_name, 1, opts.python.as_deref())?;
    let spec = envs.spec().clone();
    let mut actors = Vec::new();
    for s in sources {
        actors.push(match s {
            Source::Checkpoint(p) => {
                let (agent, norm, _) = crate::learner::Agent::load(p)?;
                if norm.mean.len() != spec.obs_dim || agent.policy().act_dim() != spec.act_dim {
                    return Err(Error::Checkpoint {
                        path: p.clone(),
                        message: format!(
                            "its actor takes {}-dimensional observations and gives {}-dimensional actions; {env_name}'s are {} and {}",
                            norm.mean.len(),
                            agent.policy().act_dim(),
                            spec.obs_dim,
                            spec.act_dim
                        ),
                    });
                }
                Some((agent.policy(), norm))
            }
            _ => None,
        });
    }
    let mut data = Transitions::with_capacity(spec.obs_dim, spec.act_dim, transitions);
    let mut rng = MaskRng::new(seed ^ 0x0C01_1EC7);
    let mut episode = 0u64;
    let mut ticker = crate::progress::Ticker::new("transitions", transitions as u64, opts.progress);
    while data.len() < transitions {
        ticker.set(data.len() as u64);
        let actor = &actors[episode as usize % actors.len()];
        let obs = envs.reset(&[0], &[seed.wrapping_mul(7_919).wrapping_add(episode)])?;
        let act = |obs: &[f32]| match actor {
            None => spec.random_actions(1, &mut rng),
            Some((policy, norm)) => {
                let mut x = obs.to_vec();
                norm.normalize(&mut x);
                let mut a = policy.act(&x, 1, &mut rng);
                for (k, v) in a.iter_mut().enumerate() {
                    let noisy = *v + (opts.noise * rng.normal()) as f32;
                    *v = noisy.clamp(spec.act_low[k], spec.act_high[k]);
                }
                a
            }
        };
        record_episode(&mut data, transitions, episode, obs, act, |a| Ok(envs.step(&[0], a)?.remove(0)))?;
        episode += 1;
    }
    ticker.finish();
    let behavior: Vec<String> = sources.iter().map(|s| s.label(opts.noise)).collect();
    let kind = if sources.iter().all(|s| *s == Source::Random) { "random" } else { "policy" };
    let (ref_min_score, ref_max_score) = reference_scores(env_name, seed)?;
    let dataset = opts.name.clone().unwrap_or_else(|| format!("{}-{kind}-v0", task_short(env_name)));
    let meta = collection_meta(env_name, dataset, behavior.join(","), (ref_min_score, ref_max_score), seed, episode);
    Ok((data, meta))
}

/// The first `transitions` rows of a recorded buffer.
fn replay_prefix(env_name: &str, path: &std::path::Path, transitions: usize, opts: &SourceOptions) -> Result<(Transitions, DatasetMeta)> {
    let (all, mut meta) = crate::data::io::read_transitions(path)?;
    if !meta.env.is_empty() && meta.env != env_name {
        return Err(Error::Dataset { path: path.to_path_buf(), message: format!("was recorded in {}, not --env {env_name}", meta.env) });
    }
    let upto = opts.replay_upto.unwrap_or(transitions).max(transitions);
    if all.len() < upto {
        return Err(Error::Dataset {
            path: path.to_path_buf(),
            message: format!("holds {} transitions; --transitions / --replay-upto ask for {upto}", all.len()),
        });
    }
    let rows = thin_episodes(&all.episode[..upto], transitions);
    let mut data = Transitions::with_capacity(all.obs_dim, all.act_dim, transitions);
    for &i in &rows {
        data.push_from(&all, i);
    }
    let last = transitions - 1;
    if !data.terminal[last] {
        data.timeout[last] = true;
    }
    meta.env = env_name.to_string();
    meta.behavior = if upto > transitions {
        format!("replay:{} ({transitions} rows in whole episodes evenly spread over its first {upto})", path.display())
    } else {
        format!("replay:{} (first {transitions} rows)", path.display())
    };
    meta.dataset = opts.name.clone().unwrap_or_else(|| format!("{}-medium-replay-v0", task_short(env_name)));
    meta.fill_d4rl_reference();
    let mut episodes = data.episode.clone();
    episodes.dedup();
    meta.extra.insert("uada.episodes".into(), episodes.len().to_string());
    Ok((data, meta))
}

/// Rows of `want` transitions from a buffer whose rows belong to the
/// episodes `episode` (in order): every row when `want` covers them, else
/// whole episodes kept wherever the rows kept so far fall behind the share
/// `want / len` of the rows seen, so the kept episodes spread evenly over
/// the buffer (early, poor ones as well as late ones), the last one cut at
/// `want` rows.
pub fn thin_episodes(episode: &[u64], want: usize) -> Vec<usize> {
    let n = episode.len();
    if want >= n {
        return (0..n).collect();
    }
    let mut out = Vec::with_capacity(want);
    let mut start = 0;
    while start < n && out.len() < want {
        let end = (start..n).find(|&i| episode[i] != episode[start]).unwrap_or(n);
        // keep this episode if, with it, the kept share stays at or below the target share
        if (out.len() as f64) < want as f64 * end as f64 / n as f64 {
            out.extend((start..end).take(want - out.len()));
        }
        start = end;
    }
    out
}
