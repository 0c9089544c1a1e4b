//! `uada inspect`: the dataset report.

use std::path::PathBuf;

/// Describe a transition file: rows, episodes, returns, per-dimension statistics, metadata.
#[derive(clap::Args)]
pub struct InspectArgs {
    pub dataset: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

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
