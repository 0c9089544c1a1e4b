//! `uada train-online`: online TD3 (Fujimoto et al. 2018) to make behaviour
//! policies, the way D4RL made its datasets (D4RL used SAC).
//!
//! Settings (Fujimoto et al.'s, and their reference code's): actor and two
//! critics 256-256 ReLU, Adam 3e-4, batch 256, γ 0.99, τ 0.005, target
//! policy noise 0.2 clipped at 0.5, policy delay 2; the first
//! [`OnlineConfig::start_steps`] (25k) actions are uniform, later ones the
//! actor's plus `N(0, (0.1·max_action)²)`, clipped; one update per
//! environment step once the start steps are done. States are not
//! normalised (the identity normaliser is saved). Critics have no dropout.
//! A terminal transition stops bootstrapping; a time-limit cut does not.
//!
//! Every [`OnlineConfig::save_every`] steps the actor is evaluated
//! (deterministic, [`OnlineConfig::eval_episodes`] episodes with seeds
//! from [`EVAL_SEED`], in lock step) and saved as
//! `policy_<step>.safetensors` (the pipeline's checkpoint format, loadable
//! by `uada eval` and `uada collect --policy checkpoint:`) with its
//! evaluation in the metadata (`eval_return`, `eval_std`,
//! `eval_episodes`, `eval_seed`, `env_steps`). The replay buffer so far is
//! written as `replay.parquet` (every transition in the order it was
//! collected, with D4RL's reference scores when the task is one of its),
//! and `curve.csv` / `curve.png` and the TensorBoard events in `tb/` grow
//! by one point. Each file is replaced
//! atomically.
//!
//! Resume: `state.safetensors` (networks, optimisers, generator) and
//! `state.json` are written at each save; `--resume` continues from the last
//! save with the saved replay buffer. The environment's mid-episode state is
//! not saved: a resumed run starts a fresh episode.

use crate::data::schema::DatasetRow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::data::io::{self, WriteOptions};
use crate::data::schema::{DatasetMeta, Transitions};
use crate::env::{self, VecEnv};
use crate::error::{Error, Result};
use crate::learner::{self, Agent};
use crate::nn::MaskRng;
use crate::replay::{Batch, Normalizer};

/// Seed of the first evaluation episode (then `+1`, `+2`, …).
pub const EVAL_SEED: u64 = 10_000;

/// What `uada train-online` runs.
#[derive(Debug, Clone)]
pub struct OnlineConfig {
    pub env: String,
    pub python: Option<String>,
    /// Environment steps (= learner updates after the start steps).
    pub steps: u64,
    pub out: PathBuf,
    pub seed: u64,
    /// Uniform-action steps before learning starts.
    pub start_steps: u64,
    /// Exploration noise std, as a fraction of the largest action.
    pub expl_noise: f64,
    pub batch_size: usize,
    /// Evaluate and save every this many environment steps.
    pub save_every: u64,
    pub eval_episodes: usize,
    pub resume: bool,
    pub progress: bool,
}

impl OnlineConfig {
    /// Fujimoto et al.'s settings for `env`.
    pub fn new(env: &str, steps: u64, out: PathBuf) -> Self {
        OnlineConfig {
            env: env.to_string(),
            python: None,
            steps,
            out,
            seed: 0,
            start_steps: 25_000,
            expl_noise: 0.1,
            batch_size: 256,
            save_every: 10_000,
            eval_episodes: 10,
            resume: false,
            progress: true,
        }
    }

    /// The `[learner]` table of the agent: TD3 (no BC term, no dropout).
    pub fn learner_config(&self) -> learner::Config {
        learner::Config {
            algo: learner::Algo::Td3bc,
            own: toml::Table::from_iter([("behavior_cloning".to_string(), toml::Value::Boolean(false))]),
            dropout: Some(0.0),
            batch_size: Some(self.batch_size),
            hidden: Some(vec![256, 256]),
            actor_lr: Some(3e-4),
            critic_lr: Some(3e-4),
            steps: self.steps,
            ..learner::Config::default()
        }
    }

    fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if self.steps == 0 {
            p.push("--steps: must be at least 1".into());
        }
        if self.save_every == 0 {
            p.push("--save-every: must be at least 1".into());
        }
        if self.eval_episodes == 0 {
            p.push("--eval-episodes: must be at least 1".into());
        }
        if self.batch_size == 0 {
            p.push("--batch-size: must be at least 1".into());
        }
        if self.expl_noise.is_nan() || self.expl_noise < 0.0 {
            p.push(format!("--expl-noise: must be ≥ 0, got {}", self.expl_noise));
        }
        p
    }
}

/// One evaluation point of the run.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct OnlinePoint {
    pub step: u64,
    pub mean_return: f64,
    pub std_return: f64,
    pub normalized_score: Option<f64>,
    pub checkpoint: String,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct State {
    env: String,
    seed: u64,
    step: u64,
    episodes: u64,
    points: Vec<OnlinePoint>,
}

/// What a finished run produced.
#[derive(Debug, Clone)]
pub struct OnlineSummary {
    pub points: Vec<OnlinePoint>,
    pub transitions: usize,
    pub episodes: u64,
    pub seconds: f64,
}

fn meta_for(env: &str, seed: u64) -> DatasetMeta {
    let mut m = DatasetMeta {
        env: env.to_string(),
        dataset: format!("{}-online-replay", crate::tools::collect::task_short(env)),
        behavior: "td3-online".into(),
        ..Default::default()
    };
    m.fill_d4rl_reference();
    m.extra.insert("uada.collect_seed".into(), seed.to_string());
    m
}

/// Trains TD3 in `cfg.env`, writing checkpoints, the replay buffer and the curve.
pub fn train(cfg: &OnlineConfig) -> Result<OnlineSummary> {
    let problems = cfg.problems();
    if !problems.is_empty() {
        return Err(Error::Config { problems });
    }
    let _lock = crate::lock::FolderLock::acquire(&cfg.out)?; // for the whole run
    let mut envs = env::make_vec(&cfg.env, 1, cfg.python.as_deref())?;
    let mut eval_envs = env::make_vec(&cfg.env, cfg.eval_episodes, cfg.python.as_deref())?;
    let spec = envs.spec().clone();
    let (od, ad) = (spec.obs_dim, spec.act_dim);
    let max_action = spec.max_action();
    let lcfg = cfg.learner_config();
    let mut agent = Agent::new(&lcfg, od, ad, max_action, cfg.seed);
    let norm = Normalizer::identity(od);
    let meta = meta_for(&cfg.env, cfg.seed);
    let (mut state, mut replay) = restore(cfg, &mut agent, od, ad)?;

    let started = Instant::now();
    let first_step = state.step;
    let bar = progress_bar(cfg, first_step);
    // The generator of a resumed run is re-derived from the step, so a
    // resume is reproducible (but not the uninterrupted run's draws).
    let mut rng = MaskRng::new(cfg.seed.wrapping_mul(0x9E37_79B9).wrapping_add(state.step));
    let mut obs = envs.reset(&[0], &[cfg.seed.wrapping_mul(1_000_003).wrapping_add(state.episodes)])?;
    let mut ep_step = 0u32;
    let mut ep_return = 0.0f64;
    let mut last_return: Option<f64> = None;
    let mut sample = Transitions::with_capacity(od, ad, cfg.batch_size);
    let policy_noise = cfg.expl_noise * max_action as f64;
    while state.step < cfg.steps {
        let action = if state.step < cfg.start_steps {
            spec.random_actions(1, &mut rng)
        } else {
            let mut a = agent.policy().act(&obs, 1, &mut rng);
            for (k, v) in a.iter_mut().enumerate() {
                *v = (*v + (policy_noise * rng.normal()) as f32).clamp(spec.act_low[k], spec.act_high[k]);
            }
            a
        };
        let s = envs.step(&[0], &action)?.remove(0);
        ep_return += s.reward;
        replay.push_dataset_row(DatasetRow {
            obs: &obs,
            action: &action,
            reward: s.reward as f32,
            next_obs: &s.obs,
            terminal: s.terminated,
            timeout: s.truncated,
            episode: state.episodes,
            step: ep_step,
        });
        ep_step += 1;
        state.step += 1;
        obs = s.obs;
        if s.terminated || s.truncated {
            state.episodes += 1;
            last_return = Some(ep_return);
            ep_return = 0.0;
            ep_step = 0;
            obs = envs.reset(&[0], &[cfg.seed.wrapping_mul(1_000_003).wrapping_add(state.episodes)])?;
        }
        if state.step > cfg.start_steps {
            sample_rows(&replay, cfg.batch_size, &mut rng, &mut sample);
            agent.update(&Batch::from_transitions(&sample, &norm));
        }
        if state.step.is_multiple_of(cfg.save_every) || state.step == cfg.steps {
            // The episode in flight is cut here: its last row is saved as a
            // timeout so the file is a valid dataset (a resume starts anew),
            // and the flag is put back for the run that goes on.
            // The saved episode count includes the cut episode, so a resumed
            // run's fresh episode gets the next id, not the cut one's.
            let cut = ep_step > 0;
            if cut {
                *replay.timeout.last_mut().expect("a row was pushed this step") = true;
                state.episodes += 1;
            }
            let run = RunContext { cfg, lcfg: &lcfg, norm: &norm, meta: &meta };
            let saved = save_point(&run, &agent, eval_envs.as_mut(), &replay, &mut state);
            if cut {
                *replay.timeout.last_mut().expect("a row was pushed this step") = false;
                state.episodes -= 1;
            }
            let point = saved?;
            let rate = (state.step - first_step) as f64 / started.elapsed().as_secs_f64().max(1e-9);
            let eta = crate::pipeline::progress::hms(cfg.steps.saturating_sub(state.step) as f64 / rate.max(1e-9));
            let line = format!(
                "step {}/{}: eval return {:.1} ± {:.1}{} | {rate:.0} steps/s | ETA {eta}",
                point.step,
                cfg.steps,
                point.mean_return,
                point.std_return,
                point.normalized_score.map_or(String::new(), |s| format!(" (normalised {s:.1})"))
            );
            // Without a terminal the bar is hidden, and so is its println:
            // a log file still gets one line per save.
            if bar.is_hidden() && cfg.progress {
                eprintln!("{line}");
            } else {
                bar.println(line);
            }
        }
        if state.step.is_multiple_of(100) {
            bar.set_position(state.step);
            let rate = (state.step - first_step) as f64 / started.elapsed().as_secs_f64().max(1e-9);
            let eta = crate::pipeline::progress::hms(cfg.steps.saturating_sub(state.step) as f64 / rate.max(1e-9));
            bar.set_message(format!(
                "{rate:.0} steps/s | ETA {eta} | episodes {} | last episode {}",
                state.episodes,
                last_return.map_or("-".into(), |r| format!("{r:.1}"))
            ));
        }
    }
    bar.finish_and_clear();
    Ok(OnlineSummary {
        points: state.points,
        transitions: replay.len(),
        episodes: state.episodes,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// A fresh run's state and empty replay buffer, or (with `--resume` and a
/// saved run in `--out`) the saved ones, with the agent restored.
fn restore(cfg: &OnlineConfig, agent: &mut Agent, od: usize, ad: usize) -> Result<(State, Transitions)> {
    let mut replay = Transitions::with_capacity(od, ad, cfg.steps as usize);
    let mut state = State { env: cfg.env.clone(), seed: cfg.seed, step: 0, episodes: 0, points: Vec::new() };
    let state_json = cfg.out.join("state.json");
    if cfg.resume && state_json.exists() {
        let text = std::fs::read_to_string(&state_json).map_err(|e| Error::io(&state_json, e))?;
        state = serde_json::from_str(&text)
            .map_err(|e| Error::Checkpoint { path: state_json.clone(), message: format!("not a train-online state: {e}") })?;
        if state.env != cfg.env || state.seed != cfg.seed {
            return Err(Error::Checkpoint {
                path: state_json.clone(),
                message: format!(
                    "was written for --env {} --seed {}; this run is --env {} --seed {}",
                    state.env, state.seed, cfg.env, cfg.seed
                ),
            });
        }
        let sp = cfg.out.join("state.safetensors");
        let bytes = std::fs::read(&sp).map_err(|e| Error::io(&sp, e))?;
        agent.restore_state(&bytes, &sp)?;
        let rp = cfg.out.join("replay.parquet");
        replay = read_replay(&cfg.out, &rp, od, ad)?;
        if replay.len() as u64 != state.step {
            return Err(Error::Checkpoint {
                path: rp,
                message: format!("holds {} transitions; state.json is at step {}", replay.len(), state.step),
            });
        }
    } else if !cfg.resume && state_json.exists() {
        return Err(Error::Checkpoint {
            path: cfg.out.clone(),
            message: "holds an earlier train-online run; pass --resume to continue it or choose another --out".into(),
        });
    }
    Ok((state, replay))
}

/// The saved replay buffer: `replay.parquet`, or when it is absent its
/// parts `replay-part-0.parquet`, `replay-part-1.parquet`, … in order (a
/// buffer split to keep each committed file small).
fn read_replay(out: &Path, whole: &Path, od: usize, ad: usize) -> Result<Transitions> {
    if whole.exists() {
        return Ok(io::read_transitions(whole)?.0);
    }
    let mut all = Transitions::with_capacity(od, ad, 0);
    let mut k = 0;
    while out.join(format!("replay-part-{k}.parquet")).exists() {
        all.extend(&io::read_transitions(out.join(format!("replay-part-{k}.parquet")))?.0);
        k += 1;
    }
    if k == 0 {
        return Err(Error::Checkpoint { path: whole.to_path_buf(), message: "is missing, and so is replay-part-0.parquet".into() });
    }
    Ok(all)
}

fn progress_bar(cfg: &OnlineConfig, at: u64) -> indicatif::ProgressBar {
    let bar = if cfg.progress { indicatif::ProgressBar::new(cfg.steps) } else { indicatif::ProgressBar::hidden() };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} env steps  {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_position(at);
    bar
}

/// Uniform sample with replacement of `n` rows of `t` into `out` (cleared first).
fn sample_rows(t: &Transitions, n: usize, rng: &mut MaskRng, out: &mut Transitions) {
    out.clear(t.obs_dim, t.act_dim);
    for _ in 0..n {
        out.push_from(t, rng.below(t.len() as u64) as usize);
    }
}

/// What every save of a run shares: its options, the agent's `[learner]`
/// table, the (identity) normaliser and the dataset metadata.
struct RunContext<'a> {
    cfg: &'a OnlineConfig,
    lcfg: &'a learner::Config,
    norm: &'a Normalizer,
    meta: &'a DatasetMeta,
}

/// Evaluates the agent and writes the save point: the policy, the replay
/// buffer, the curve and the resume state.
fn save_point(
    run: &RunContext<'_>,
    agent: &Agent,
    eval_envs: &mut dyn VecEnv,
    replay: &Transitions,
    state: &mut State,
) -> Result<OnlinePoint> {
    let RunContext { cfg, lcfg, norm, meta } = *run;
    let r = crate::eval::evaluate_in(eval_envs, &agent.policy(), norm, EVAL_SEED, meta)?;
    let name = format!("policy_{}.safetensors", state.step);
    let extra = [
        ("env", cfg.env.clone()),
        ("dataset", meta.dataset.clone()),
        ("seed", cfg.seed.to_string()),
        ("env_steps", state.step.to_string()),
        ("eval_return", r.mean_return.to_string()),
        ("eval_std", r.std_return.to_string()),
        ("eval_episodes", cfg.eval_episodes.to_string()),
        ("eval_seed", EVAL_SEED.to_string()),
        ("ref_min_score", meta.ref_min_score.map_or(String::new(), |v| v.to_string())),
        ("ref_max_score", meta.ref_max_score.map_or(String::new(), |v| v.to_string())),
    ];
    let extra: Vec<(&str, String)> = extra.into_iter().filter(|(_, v)| !v.is_empty()).collect();
    agent.save(&cfg.out.join(&name), lcfg, norm, &extra)?;
    io::write_transitions(cfg.out.join("replay.parquet"), replay, meta, WriteOptions::default())?;
    let point = OnlinePoint {
        step: state.step,
        mean_return: r.mean_return,
        std_return: r.std_return,
        normalized_score: r.normalized_score,
        checkpoint: name,
    };
    state.points.push(point.clone());
    io::write_atomic(cfg.out.join("state.safetensors"), &agent.state_bytes()?)?;
    let json = serde_json::to_string_pretty(&*state).map_err(|e| Error::Other(format!("state.json: {e}")))?;
    io::write_atomic(cfg.out.join("state.json"), json.as_bytes())?;
    write_curve(&cfg.out, &cfg.env, &state.points)?;
    Ok(point)
}

/// `curve.csv` and `curve.png`: evaluation return against environment step
/// (and the TensorBoard events of the same points).
pub fn write_curve(dir: &Path, env_name: &str, points: &[OnlinePoint]) -> Result<()> {
    let mut csv = String::from("step,mean_return,std_return,normalized_score,checkpoint\n");
    for p in points {
        csv.push_str(&format!(
            "{},{},{},{},{}\n",
            p.step,
            p.mean_return,
            p.std_return,
            p.normalized_score.map_or(String::new(), |s| s.to_string()),
            p.checkpoint
        ));
    }
    io::write_atomic(dir.join("curve.csv"), csv.as_bytes())?;
    let pts: Vec<(f64, f64, f64)> = points.iter().map(|p| (p.step as f64, p.mean_return, p.std_return)).collect();
    let png = dir.join("curve.png");
    let tmp = dir.join(".curve.png.tmp.png");
    crate::plot::band_chart(
        &tmp,
        &format!("Online TD3 on {env_name}"),
        "environment step",
        "evaluation return (mean ± std)",
        &[("TD3", pts)],
    )?;
    std::fs::rename(&tmp, &png).map_err(|e| Error::io(&png, e))?;
    write_events(dir, points)
}

/// `tb/events.out.tfevents.uada`: the evaluations as TensorBoard scalars
/// (`eval/mean_return`, `eval/std_return`, `eval/normalized_score` at each
/// environment step), rewritten whole at every save so a resumed run's
/// file holds each evaluation once.
fn write_events(dir: &Path, points: &[OnlinePoint]) -> Result<()> {
    let mut w = crate::pipeline::tensorboard::EventWriter::create(&dir.join("tb"))?;
    for p in points {
        w.line(&serde_json::json!({
            "kind": "eval", "step": p.step, "mean_return": p.mean_return,
            "std_return": p.std_return, "normalized_score": p.normalized_score,
        }))?;
    }
    w.finish()?.commit()
}
