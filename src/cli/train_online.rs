//! `uada train-online`: online TD3 through an environment (the Gymnasium
//! bridge for MuJoCo tasks), saving behaviour policies and the replay buffer.

use std::path::PathBuf;

use uada::tools::online::{self, OnlineConfig};

/// Train TD3 online (Fujimoto et al. settings) to make behaviour policies.
#[derive(clap::Args)]
#[command(after_long_help = EXAMPLES)]
pub struct TrainOnlineArgs {
    /// Environment id (built in, or any Gymnasium id such as Hopper-v5).
    #[arg(long)]
    pub env: String,
    /// Environment steps.
    #[arg(long)]
    pub steps: u64,
    /// Output folder (policy_<step>.safetensors, replay.parquet, curve.csv/png).
    #[arg(short = 'o', long, value_name = "DIR")]
    pub out: PathBuf,
    /// Seed of the networks, the exploration noise and the environment.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Evaluate and save a policy every this many steps.
    #[arg(long, default_value_t = 10_000)]
    pub save_every: u64,
    /// Episodes of each evaluation.
    #[arg(long, default_value_t = 10)]
    pub eval_episodes: usize,
    /// Uniform-action steps before learning starts.
    #[arg(long, default_value_t = 25_000)]
    pub start_steps: u64,
    /// Exploration noise std as a fraction of the largest action.
    #[arg(long, default_value_t = 0.1)]
    pub expl_noise: f64,
    /// Transitions per TD3 update.
    #[arg(long, default_value_t = 256)]
    pub batch_size: usize,
    /// Python interpreter for a Gymnasium environment (default
    /// `$UADA_PYTHON`, else `python3`).
    #[arg(long)]
    pub python: Option<String>,
    /// Continue the run saved in --out from its last save.
    #[arg(long)]
    pub resume: bool,
    /// No progress bar.
    #[arg(short, long)]
    pub quiet: bool,
}

const EXAMPLES: &str = "Examples:
  # TD3 on the built-in Pendulum for 50k steps, a policy saved every 10k
  uada train-online --env Pendulum-v1 --steps 50000 -o runs/td3-pendulum

  # Hopper through the Gymnasium bridge, continuing an earlier run
  UADA_PYTHON=target/pyenv/bin/python uada train-online --env Hopper-v5 --steps 1000000 -o runs/td3-hopper --resume";

impl TrainOnlineArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let mut cfg = OnlineConfig::new(&self.env, self.steps, self.out);
        cfg.seed = self.seed;
        cfg.save_every = self.save_every;
        cfg.eval_episodes = self.eval_episodes;
        cfg.start_steps = self.start_steps;
        cfg.expl_noise = self.expl_noise;
        cfg.batch_size = self.batch_size;
        cfg.python = self.python;
        cfg.resume = self.resume;
        cfg.progress = !self.quiet;
        let s = online::train(&cfg)?;
        let best = s.points.iter().max_by(|a, b| a.mean_return.total_cmp(&b.mean_return));
        println!(
            "{} env steps ({} episodes) in {:.0} s; {} policies saved in {}",
            s.transitions,
            s.episodes,
            s.seconds,
            s.points.len(),
            cfg.out.display()
        );
        if let Some(b) = best {
            println!("best: {} (eval return {:.1} ± {:.1})", b.checkpoint, b.mean_return, b.std_return);
        }
        Ok(())
    }
}
