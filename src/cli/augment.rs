//! `uada augment`: offline augmentation of a whole file with a trained critic.

use std::path::PathBuf;

/// Augment a whole dataset offline with a trained critic (writes the augmented copies with provenance).
#[derive(clap::Args)]
pub struct AugmentArgs {
    pub input: PathBuf,
    #[arg(long)]
    pub checkpoint: PathBuf,
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    #[arg(long, value_enum, default_value_t = CliMethod::Uada)]
    pub method: CliMethod,
    /// T, stochastic passes per transition.
    #[arg(long, default_value_t = 100)]
    pub mc_samples: usize,
    #[arg(long, default_value_t = 1e-4)]
    pub lambda: f64,
    #[arg(long, default_value_t = 1e-3)]
    pub epsilon_max: f64,
    #[arg(long, default_value_t = 1e-2)]
    pub var_floor: f64,
    #[arg(long, value_enum, default_value_t = CliDirection::Gradient)]
    pub direction: CliDirection,
    /// Augmented copies of every row.
    #[arg(long, default_value_t = 1)]
    pub copies: usize,
    /// Threads of the augmenter's pool (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Only shard I of N (0-based): a contiguous range of the input's row
    /// groups. The N outputs concatenated in order are the unsharded output.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    #[arg(long)]
    pub quiet: bool,
}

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
        } = self;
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
