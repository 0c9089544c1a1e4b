//! `uada collect`: a dataset from a behaviour policy (scripted, random, a
//! saved checkpoint, or a recorded replay buffer's prefix).

use std::path::PathBuf;

use super::choices::CliCodec;
use uada::data::io::{self, WriteOptions};
use uada::tools::collect::{self, Behavior, Source, SourceOptions};

/// Collect a dataset from a behaviour policy: scripted, random, a saved checkpoint or a recorded buffer.
#[derive(clap::Args)]
#[command(after_long_help = EXAMPLES)]
pub struct CollectArgs {
    /// Environment id (built in, or any Gymnasium id such as Hopper-v5).
    #[arg(long)]
    pub env: String,
    /// Behaviour: a scripted one of a built-in environment (expert, medium,
    /// medium-replay, medium-expert), `random`, `checkpoint:PATH` (repeat to
    /// take turns by episode) or `replay:PATH` (the first --transitions rows
    /// of a recorded buffer).
    #[arg(long, required = true)]
    pub policy: Vec<String>,
    /// Transitions to collect (whole episodes are kept; the last one is cut).
    #[arg(long)]
    pub transitions: usize,
    /// Seed of the environment resets, the policy's noise and `random`'s actions.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Gaussian noise std (action units) added to checkpoint actions.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Dataset name stored in the metadata (e.g. hopper-medium-v2).
    #[arg(long)]
    pub name: Option<String>,
    /// With `replay:PATH`: thin the buffer's first this many rows to
    /// --transitions rows by keeping whole episodes evenly spread over them
    /// (medium-replay when the buffer up to the medium point is too big for
    /// one file), instead of taking the first --transitions rows.
    #[arg(long)]
    pub replay_upto: Option<usize>,
    /// Python interpreter for a Gymnasium environment (default
    /// `$UADA_PYTHON`, else `python3`).
    #[arg(long)]
    pub python: Option<String>,
    /// The uada Parquet file to write.
    #[arg(short = 'o', long = "out", alias = "output", value_name = "FILE")]
    pub output: PathBuf,
    /// Parquet codec of the written file.
    #[arg(long, value_enum, default_value_t = CliCodec::Zstd)]
    pub compression: CliCodec,
    /// No progress display (elapsed time and time left) for policy and random collection.
    #[arg(short, long)]
    pub quiet: bool,
    /// Replace the output if it exists (only once the new one is complete).
    #[arg(long)]
    pub force: bool,
}

const EXAMPLES: &str = "Examples:
  # 100k transitions of the scripted medium Pendulum policy
  uada collect --env Pendulum-v1 --policy medium --transitions 100000 -o pendulum-medium.parquet

  # a Hopper dataset from a policy saved by `uada train-online`, with action noise
  UADA_PYTHON=target/pyenv/bin/python uada collect --env Hopper-v5 --policy checkpoint:runs/td3-hopper/policy_100000.safetensors --noise 0.1 --transitions 200000 --name hopper-medium-v0 -o hopper-medium.parquet";

/// A scripted behaviour's name (`random` counts for built-in environments).
fn behavior(name: &str) -> Option<Behavior> {
    Behavior::from_name(name)
}

fn scripted(name: &str) -> Option<Behavior> {
    behavior(name).filter(|b| *b != Behavior::Random)
}

impl CollectArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let CollectArgs { env, policy, transitions, seed, noise, name, replay_upto, python, output, compression, quiet, force } = self;
        uada::lock::check_output_file(&output, force)?;
        let _lock = uada::lock::FileLock::acquire(&output)?;
        let (data, mut meta) = match policy.as_slice() {
            [one] if behavior(one).is_some() && !uada::env::is_bridged(&env) => {
                collect::collect(&env, behavior(one).expect("checked"), transitions, seed)?
            }
            _ => {
                if let Some(p) = policy.iter().find(|p| scripted(p).is_some()) {
                    anyhow::bail!(
                        "--policy {p}: scripted behaviours exist for the built-in environments ({}) only, one at a time; \
                         for {env} use random, checkpoint:PATH or replay:PATH",
                        uada::env::ENV_NAMES.join(", ")
                    );
                }
                let sources = policy
                    .iter()
                    .map(|p| p.parse::<Source>().map_err(|e| anyhow::anyhow!("--policy {e}")))
                    .collect::<anyhow::Result<Vec<_>>>()?;
                collect::collect_from(
                    &env,
                    &sources,
                    transitions,
                    seed,
                    &SourceOptions { python, noise, name: name.clone(), replay_upto, progress: !quiet },
                )?
            }
        };
        if let Some(n) = name {
            meta.dataset = n;
        }
        let rows = io::write_transitions(&output, &data, &meta, WriteOptions { codec: compression.into(), ..WriteOptions::default() })?;
        let returns = collect::episode_returns(&data);
        let mean = returns.iter().sum::<f64>() / returns.len().max(1) as f64;
        println!("wrote {rows} transitions ({} episodes) to {}", returns.len(), output.display());
        match meta.normalized_score(mean) {
            Some(s) => println!(
                "behaviour mean return {mean:.1} (normalised {s:.1}); ref_min {:.1}, ref_max {:.1}",
                meta.ref_min_score.unwrap_or(f64::NAN),
                meta.ref_max_score.unwrap_or(f64::NAN)
            ),
            None => println!("behaviour mean return {mean:.1} (no reference scores for {env})"),
        }
        Ok(())
    }
}
