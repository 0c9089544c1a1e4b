//! `uada inspect`: the dataset report.

use std::path::PathBuf;

/// Describe a transition file: rows, episodes, returns, per-dimension statistics, metadata.
#[derive(clap::Args)]
#[command(after_long_help = EXAMPLES)]
pub struct InspectArgs {
    /// A uada transition file (Parquet).
    pub dataset: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

const EXAMPLES: &str = "Examples:
  # rows, episodes, returns and per-dimension statistics
  uada inspect data/pendulum-medium-v0.parquet

  # the same as JSON, for scripts
  uada inspect data/mujoco/hopper-medium-v0.parquet --json";

impl InspectArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let InspectArgs { dataset, json } = self;
        let report = uada::data::inspect::inspect(&dataset)?;
        if json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            print!("{}", report.to_text());
        }
        Ok(())
    }
}
