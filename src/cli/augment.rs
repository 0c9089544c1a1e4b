//! `uada augment`: offline augmentation of a whole file with a trained critic.

use std::path::PathBuf;

/// Augment a whole dataset offline with a trained critic (writes the augmented copies with provenance).
#[derive(clap::Args)]
#[command(after_long_help = EXAMPLES)]
pub struct AugmentArgs {
    /// A uada transition file (Parquet) to augment.
    pub input: PathBuf,
    /// A run's checkpoint.safetensors, whose critics give the uncertainty
    /// (UADA needs critics trained with dropout).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// The Parquet file to write: the originals' augmented copies, each with
    /// the row it came from, its ε and its uncertainty.
    #[arg(short = 'o', long = "out", alias = "output", value_name = "FILE")]
    pub output: PathBuf,
    /// How copies are made: UADA's uncertainty-scaled step, S4RL's Gaussian
    /// noise or S4RL's fixed-size adversarial step.
    #[arg(long, value_enum, default_value_t = CliMethod::Uada)]
    pub method: CliMethod,
    /// T, stochastic passes per transition.
    #[arg(long, default_value_t = 100)]
    pub mc_samples: usize,
    /// λ of ε = clamp(λ / max(Var, var_floor), 0, ε_max) (absolute mode).
    #[arg(long, default_value_t = 1e-4)]
    pub lambda: f64,
    /// ε_max, the largest step (normalised state units).
    #[arg(long, default_value_t = 1e-3)]
    pub epsilon_max: f64,
    /// The smallest variance ε divides by, so near-certain states do not get
    /// ε_max by default.
    #[arg(long, default_value_t = 1e-2)]
    pub var_floor: f64,
    /// Direction of the step along ∇ₛ(−Q₁(s, a)): the gradient as it is,
    /// normalised to unit L2 length, or its sign (FGSM).
    #[arg(long, value_enum, default_value_t = CliDirection::Gradient)]
    pub direction: CliDirection,
    /// Augmented copies of every row.
    #[arg(long, default_value_t = 1)]
    pub copies: usize,
    /// Threads of the augmenter's pool (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Seed of the dropout masks and noise (the same seed gives the same file).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Only shard I of N (0-based): a contiguous range of the input's row
    /// groups. The N outputs concatenated in order are the unsharded output.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// No progress display.
    #[arg(short, long)]
    pub quiet: bool,
    /// Replace the output if it exists (only once the new one is complete).
    #[arg(long)]
    pub force: bool,
}

const EXAMPLES: &str = "Examples:
  # UADA copies of every row, with the critics of a finished run
  uada augment data/pendulum-medium-v0.parquet --checkpoint runs/quickstart/checkpoint.safetensors -o augmented.parquet

  # S4RL's Gaussian noise, three copies a row, on 2 threads
  uada augment data/pendulum-medium-v0.parquet --checkpoint runs/quickstart/checkpoint.safetensors --method gaussian --copies 3 --threads 2 -o noisy.parquet

  # the second of four shards (concatenated in order they are the whole output)
  uada augment data/pendulum-medium-v0.parquet --checkpoint runs/quickstart/checkpoint.safetensors --shard 1/4 -o part-1.parquet";

/// Augmentation methods offered by `uada augment`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum CliMethod {
    Uada,
    Gaussian,
    Adversarial,
}

/// Step directions offered by `uada augment`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum CliDirection {
    Gradient,
    L2,
    Sign,
}

impl AugmentArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let AugmentArgs {
            input,
            checkpoint,
            output,
            method,
            mc_samples,
            lambda,
            epsilon_max,
            var_floor,
            direction,
            copies,
            threads,
            seed,
            shard,
            quiet,
            force,
        } = self;
        uada::lock::check_output_file(&output, force)?;
        let _lock = uada::lock::FileLock::acquire(&output)?;
        let shard = shard.as_deref().map(uada::tools::offline::Shard::parse).transpose()?;
        use uada::augment::{AugmentParams, Direction, Method};
        let defaults = uada::tools::offline::OfflineOptions::default();
        let opts = uada::tools::offline::OfflineOptions {
            params: AugmentParams {
                method: match method {
                    CliMethod::Uada => Method::Uada,
                    CliMethod::Gaussian => Method::Gaussian,
                    CliMethod::Adversarial => Method::Adversarial,
                },
                mc_samples,
                lambda,
                epsilon_max,
                var_floor,
                direction: match direction {
                    CliDirection::Gradient => Direction::Gradient,
                    CliDirection::L2 => Direction::L2,
                    CliDirection::Sign => Direction::Sign,
                },
                ..AugmentParams::default()
            },
            copies,
            threads: threads.unwrap_or(defaults.threads),
            seed,
            progress: !quiet,
            shard,
            ..defaults
        };
        let r = uada::tools::offline::augment_file(&checkpoint, &input, &output, &opts)?;
        println!(
            "augmented {} rows × {copies} → {} records in {:.1} s ({:.0} transitions/s); mean uncertainty {:.4}, mean epsilon {:.3e}",
            r.rows_in, r.rows_out, r.seconds, r.transitions_per_s, r.mean_uncertainty, r.mean_epsilon
        );
        if let Some(sh) = shard {
            println!("shard {}/{}: rows {} of the input", sh.index, sh.count, r.rows_in);
        }
        println!("wrote {}", output.display());
        Ok(())
    }
}
