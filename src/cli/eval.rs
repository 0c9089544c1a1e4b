//! `uada eval`: scores a saved policy in an environment.

use std::path::PathBuf;

use anyhow::Context;

use uada::data::io;

/// Evaluate a saved policy in an environment, built in or Gymnasium's (`--json` for scripts).
#[derive(clap::Args)]
#[command(after_long_help = EXAMPLES)]
pub struct EvalArgs {
    /// A run's checkpoint.safetensors (any learner's).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Environment (default: the checkpoint's).
    #[arg(long)]
    pub env: Option<String>,
    /// Episodes, run in lock step; episode k is reset with seed `--seed` + k.
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Python interpreter for a Gymnasium environment (default
    /// `$UADA_PYTHON`, else `python3`).
    #[arg(long)]
    pub python: Option<String>,
    /// Seed of the first episode's reset.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Dataset whose reference scores normalise the return (default: the
    /// checkpoint's, else D4RL's for Hopper, HalfCheetah and Walker2d).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Print JSON (`env`, `episodes`, `seed`, `returns`, `mean_return`,
    /// `std_return`, `normalized_score`) instead of text, for scripts.
    #[arg(long)]
    pub json: bool,
}

const EXAMPLES: &str = "Examples:
  # 10 episodes of the quickstart's policy in its own environment
  uada eval --checkpoint runs/quickstart/checkpoint.safetensors

  # 100 episodes from seed 1000, as JSON
  uada eval --checkpoint runs/quickstart/checkpoint.safetensors --episodes 100 --seed 1000 --json";

impl EvalArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let EvalArgs { checkpoint, env, episodes, python, seed, dataset, json } = self;
        let (agent, norm, ck) = uada::learner::Agent::load(&checkpoint)?;
        let env = match env {
            Some(e) => e,
            None => ck.meta("env").map(str::to_string).context("the checkpoint names no environment; pass --env")?,
        };
        let meta = match dataset {
            Some(d) => io::TransitionReader::open(&d)?.meta().clone(),
            None => {
                let mut m = uada::data::schema::DatasetMeta {
                    env: env.clone(),
                    ref_min_score: ck.meta_parse("ref_min_score").ok(),
                    ref_max_score: ck.meta_parse("ref_max_score").ok(),
                    ..Default::default()
                };
                m.fill_d4rl_reference();
                m
            }
        };
        if episodes == 0 {
            anyhow::bail!("--episodes must be at least 1");
        }
        let r = uada::eval::evaluate(&agent.policy(), &norm, &env, python.as_deref(), episodes, seed, &meta)?;
        if json {
            let out = serde_json::json!({
                "env": env,
                "episodes": episodes,
                "seed": seed,
                "returns": r.returns,
                "mean_return": r.mean_return,
                "std_return": r.std_return,
                "normalized_score": r.normalized_score,
            });
            println!("{}", serde_json::to_string_pretty(&out)?);
            return Ok(());
        }
        println!("{env}: {episodes} episodes, mean return {:.1} ± {:.1}", r.mean_return, r.std_return);
        if let Some(s) = r.normalized_score {
            println!("normalised score {s:.1}");
        }
        Ok(())
    }
}
