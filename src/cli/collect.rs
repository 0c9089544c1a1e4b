//! `uada collect`: a dataset from a scripted behaviour policy.

use std::path::PathBuf;

use uada::data::io::{self, Codec, WriteOptions};
use uada::tools::collect::{self, Behavior};

/// Collect a dataset from a scripted behaviour policy.
#[derive(clap::Args)]
pub struct CollectArgs {
    #[arg(long)]
    pub env: String,
    #[arg(long, value_enum)]
    pub policy: Behavior,
    #[arg(long)]
    pub transitions: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    #[arg(long, value_enum, default_value_t = Codec::Zstd)]
    pub compression: Codec,
}

impl CollectArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let CollectArgs { env, policy, transitions, seed, output, compression } = self;
        let (data, meta) = collect::collect(&env, policy, transitions, seed)?;
        let rows = io::write_transitions(
            &output,
            &data,
            &meta,
            WriteOptions {
                codec: compression,
                ..WriteOptions::default()
            },
        )?;
        let returns = collect::episode_returns(&data);
        let mean = returns.iter().sum::<f64>() / returns.len().max(1) as f64;
        println!(
            "wrote {rows} transitions ({} episodes) to {}",
            returns.len(),
            output.display()
        );
        println!(
            "behaviour mean return {mean:.1} (normalised {:.1}); ref_min {:.1} (random), ref_max {:.1} (expert)",
            meta.normalized_score(mean).unwrap_or(f64::NAN),
            meta.ref_min_score.unwrap_or(f64::NAN),
            meta.ref_max_score.unwrap_or(f64::NAN)
        );
        Ok(())
    }
}
