//! The `uada` command line: one file per subcommand, its clap arguments
//! next to its handler.

mod augment;
mod bench;
mod choices;
mod collect;
mod convert;
mod eval;
mod experiment;
mod export;
mod inspect;
mod run;
mod train_online;
mod validate;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "uada", version, about = "Uncertainty-aware data augmentation for offline RL")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Run a pipeline file: augment, train and evaluate, writing a run folder.
    Run(run::RunArgs),
    /// Run a grid of datasets × learners × augmenters × seeds (resumable) and
    /// write results.csv, results.md and PNG plots.
    Experiment(experiment::ExperimentArgs),
    /// Check a pipeline file and its dataset without running anything.
    Validate(validate::ValidateArgs),
    /// Evaluate a saved policy in an environment (built in, or any Gymnasium id).
    Eval(eval::EvalArgs),
    /// Convert a D4RL HDF5 file, a Minari dataset, a NumPy .npz, CSV or flat Parquet dataset to uada Parquet.
    Convert(convert::ConvertArgs),
    /// Write a transition file as a Minari dataset (HDF5, Arrow or Parquet storage) or a D4RL HDF5 file.
    Export(export::ExportArgs),
    /// Describe a transition file: rows, episodes, returns, per-dimension statistics, metadata.
    Inspect(inspect::InspectArgs),
    /// Augment a whole dataset offline with a trained critic (writes the augmented copies with provenance).
    Augment(augment::AugmentArgs),
    /// Throughput of every stage (and, with --reference, the PyTorch figures of the same run).
    Bench(bench::BenchArgs),
    /// Collect a dataset from a behaviour policy: scripted, random or a saved checkpoint.
    Collect(collect::CollectArgs),
    /// Train TD3 online in an environment, saving behaviour policies and the replay buffer.
    TrainOnline(train_online::TrainOnlineArgs),
}

impl Command {
    /// Runs the subcommand.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Command::Run(a) => a.run(),
            Command::Experiment(a) => a.run(),
            Command::Validate(a) => a.run(),
            Command::Eval(a) => a.run(),
            Command::Convert(a) => a.run(),
            Command::Export(a) => a.run(),
            Command::Inspect(a) => a.run(),
            Command::Augment(a) => a.run(),
            Command::Bench(a) => a.run(),
            Command::Collect(a) => a.run(),
            Command::TrainOnline(a) => a.run(),
        }
    }
}
