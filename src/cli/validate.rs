//! `uada validate`: checks a pipeline file, its dataset and environment.

use std::path::PathBuf;

use anyhow::Context;

use uada::pipeline::{self, config::PipelineConfig};

/// Check a pipeline file and its dataset without running anything.
#[derive(clap::Args)]
#[command(after_long_help = EXAMPLES)]
pub struct ValidateArgs {
    /// Pipeline file (TOML). Every problem is printed on a line of its own,
    /// naming its key; the exit status is 1 when there is any.
    pub pipeline: PathBuf,
}

const EXAMPLES: &str = "Examples:
  # check the quickstart pipeline and its dataset
  uada validate pipelines/quickstart.toml

  # check a MuJoCo pipeline (its environment is made through the bridge)
  UADA_PYTHON=target/pyenv/bin/python uada validate pipelines/hopper-medium-td3bc.toml";

impl ValidateArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let ValidateArgs { pipeline: path } = self;
        let cfg = PipelineConfig::load(&path)?;
        let (meta, env) = pipeline::check(&cfg).with_context(|| format!("validating {}", path.display()))?;
        let (od, ad, env) = (env.obs_dim, env.act_dim, env.id);
        println!(
            "{}: valid ({} on {}, obs {od}, act {ad}, learner {:?}, augment {:?}, {} steps)",
            path.display(),
            if meta.dataset.is_empty() { "dataset" } else { &meta.dataset },
            env,
            cfg.learner.algo,
            cfg.augment.method,
            cfg.learner.steps
        );
        Ok(())
    }
}
