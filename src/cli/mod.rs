//! The `uada` command line: one file per subcommand, its clap arguments
//! next to its handler.

mod augment;
mod bench;
mod choices;
mod collect;
mod convert;
mod docs;
mod eval;
mod experiment;
mod export;
mod inspect;
mod report;
mod run;
mod train_online;
mod validate;

use clap::{CommandFactory, Parser, Subcommand};

/// Uncertainty-aware data augmentation for offline reinforcement learning:
/// a streaming pipeline that augments Parquet transitions with an MC-dropout
/// critic's uncertainty and trains an offline learner on them.
#[derive(Parser)]
#[command(name = "uada", version, after_long_help = EXAMPLES)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

const EXAMPLES: &str = "Examples:
  uada run pipelines/quickstart.toml
  uada validate pipelines/quickstart.toml
  uada experiment pipelines/experiments/pendulum-every-batch.toml -j 2
  uada <COMMAND> --help   (each command's options and examples)";

/// The subcommands; each one's description is its Args struct's doc comment.
#[derive(Subcommand)]
pub enum Command {
    Run(run::RunArgs),
    Experiment(experiment::ExperimentArgs),
    Report(report::ReportArgs),
    Validate(validate::ValidateArgs),
    Eval(eval::EvalArgs),
    Convert(convert::ConvertArgs),
    Export(export::ExportArgs),
    Inspect(inspect::InspectArgs),
    Augment(augment::AugmentArgs),
    Bench(bench::BenchArgs),
    Soak(bench::SoakArgs),
    Collect(collect::CollectArgs),
    TrainOnline(train_online::TrainOnlineArgs),
    Completions(docs::CompletionsArgs),
    Man(docs::ManArgs),
}

impl Command {
    /// Runs the subcommand.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Command::Run(a) => a.run(),
            Command::Experiment(a) => a.run(),
            Command::Report(a) => a.run(),
            Command::Validate(a) => a.run(),
            Command::Eval(a) => a.run(),
            Command::Convert(a) => a.run(),
            Command::Export(a) => a.run(),
            Command::Inspect(a) => a.run(),
            Command::Augment(a) => a.run(),
            Command::Bench(a) => a.run(),
            Command::Soak(a) => a.run(),
            Command::Collect(a) => a.run(),
            Command::TrainOnline(a) => a.run(),
            Command::Completions(a) => a.run(Cli::command()),
            Command::Man(a) => a.run(Cli::command()),
        }
    }
}
