//! `uada run`: runs a pipeline file and prints its summary.

use std::path::PathBuf;

use anyhow::Context;

use uada::pipeline::config::PipelineConfig;
use uada::pipeline::{self, RunOptions};

/// Run a pipeline file: augment, train and evaluate, writing a run folder.
#[derive(clap::Args)]
#[command(after_long_help = EXAMPLES)]
pub struct RunArgs {
    /// Pipeline file (TOML).
    pub pipeline: PathBuf,
    /// Run folder (default: `[output] dir`, else runs/<name>).
    #[arg(short = 'o', long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seed of every random draw (default: the file's `seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Threads of the learner's pool (under the every-batch schedule the
    /// learner and the augmenter take turns, and each pool gets both counts;
    /// with `method = "none"` the learner also gets the augmenter's; threads
    /// taken over that way stop at the cores the process may use).
    #[arg(long, default_value_t = 1)]
    pub learner_threads: usize,
    /// Threads of the augmenter's pool (default: cores − 1, at least 1).
    #[arg(long)]
    pub augment_threads: Option<usize>,
    /// Do not draw a progress bar.
    #[arg(short, long)]
    pub quiet: bool,
    /// Stop learning after this many seconds (then evaluate and write outputs as usual).
    #[arg(long)]
    pub max_seconds: Option<f64>,
    /// Continue the run in the folder from its newest complete checkpoint
    /// (from step 0 if it has none; a finished run is left as it is).
    #[arg(long, conflicts_with = "overwrite")]
    pub resume: bool,
    /// Replace the run already in the folder: its files are first moved to
    /// the sibling folder `<DIR>.old-N`, so nothing is deleted.
    #[arg(long)]
    pub overwrite: bool,
    /// Single-threaded, synchronous stages: the same seed gives the same
    /// weights bit for bit, whether or not the run was interrupted and resumed.
    #[arg(long)]
    pub deterministic: bool,
    /// Matrix kernel: auto, avx512, avx2, gemm or dfdx (default: the file's
    /// `[runtime] kernel`, else auto, the fastest this CPU runs).
    #[arg(long, value_name = "KERNEL")]
    pub kernel: Option<uada::nn::cpu::KernelChoice>,
}

const EXAMPLES: &str = "Examples:
  # TD3+BC with UADA on the shipped Pendulum data, into runs/quickstart
  uada run pipelines/quickstart.toml

  # another seed, into a folder of its own, without a progress bar
  uada run pipelines/quickstart.toml --seed 1 -o runs/quickstart-s1 -q

  # continue an interrupted run from its newest checkpoint
  uada run pipelines/quickstart.toml -o runs/quickstart-s1 --seed 1 --resume

  # run again into a folder that holds a run: the old one goes to runs/quickstart.old-1
  uada run pipelines/quickstart.toml --overwrite

  # the same run on the AVX2 kernel (summary.json's `kernel` says which ran)
  uada run pipelines/quickstart.toml -o runs/quickstart-avx2 --kernel avx2";

impl RunArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let RunArgs {
            pipeline: path,
            out,
            seed,
            learner_threads,
            augment_threads,
            quiet,
            max_seconds,
            resume,
            overwrite,
            deterministic,
            kernel,
        } = self;
        let mut cfg = PipelineConfig::load(&path)?;
        if let Some(k) = kernel {
            cfg.runtime.kernel = k;
        }
        uada::pipeline::signal::install().map_err(|e| anyhow::anyhow!("installing the SIGINT/SIGTERM handlers: {e}"))?;
        let defaults = RunOptions::default();
        let opts = RunOptions {
            out,
            seed,
            learner_threads,
            augment_threads: augment_threads.unwrap_or(defaults.augment_threads),
            cores: None,
            progress: !quiet,
            max_seconds,
            resume,
            overwrite,
            lock: true,
            deterministic,
            steps: None,
        };
        let s = pipeline::run(&cfg, &opts).with_context(|| format!("running {}", path.display()))?;
        if let Some(step) = s.interrupted_at {
            let mut cmd = format!("uada run {} --out {} --resume", path.display(), s.run_dir.display());
            if let Some(seed) = seed {
                cmd.push_str(&format!(" --seed {seed}"));
            }
            if deterministic {
                cmd.push_str(" --deterministic");
            }
            if let Some(k) = kernel {
                cmd.push_str(&format!(" --kernel {}", k.name()));
            }
            println!("interrupted after step {step}; no outputs were written yet. To continue:\n  {cmd}");
            return Ok(());
        }
        println!("run folder: {}", s.run_dir.display());
        if let Some(step) = s.resumed_from {
            println!("resumed from the checkpoint at step {step}");
        }
        println!(
            "steps {} in {:.1} s ({:.1} updates/s, learner waited {:.1}% of its time)",
            s.steps,
            s.wall_s,
            s.updates_per_s,
            100.0 * s.learner_wait_fraction
        );
        println!(
            "augmented {} records ({:.0}/s), store holds {} originals + {} augmented",
            s.augmented_total, s.augmented_per_s, s.originals, s.augmented_held
        );
        if let (Some(u), Some(e)) = (s.mean_uncertainty, s.mean_epsilon) {
            println!("mean uncertainty {u:.4}, mean epsilon {e:.3e}");
        }
        match (s.final_score, s.final_return) {
            (Some(sc), Some(r)) => println!("final normalised score {sc:.1} (return {r:.1}), best {:.1}", s.best_score.unwrap_or(sc)),
            (None, Some(r)) => println!("final return {r:.1}"),
            _ => {}
        }
        Ok(())
    }
}
