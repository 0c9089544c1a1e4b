//! `uada export`: a transition file out as a Minari dataset or a D4RL HDF5 file.

use std::path::PathBuf;

use uada::data::export::{ExportFormat, ExportOptions, MinariStorage};

/// `uada export --format`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum CliExportFormat {
    /// A Minari 0.5 dataset folder (`-o DIR`).
    Minari,
    /// One HDF5 file in D4RL's layout (`-o FILE.hdf5`).
    D4rl,
}

/// `uada export --storage`: Minari's storage.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum CliStorage {
    Hdf5,
    Arrow,
    Parquet,
}

/// Write a transition file as a Minari dataset (HDF5, Arrow or Parquet storage) or a D4RL HDF5 file.
#[derive(clap::Args)]
#[command(after_long_help = EXAMPLES)]
pub struct ExportArgs {
    /// A uada transition file (a converted or collected dataset, or a run's augmented.parquet).
    pub input: PathBuf,
    /// What to write: a Minari dataset folder or a D4RL HDF5 file.
    #[arg(long, value_enum)]
    pub format: CliExportFormat,
    /// The Minari dataset folder (must not exist) or the D4RL file to write.
    #[arg(short = 'o', long = "out", alias = "output", value_name = "PATH")]
    pub output: PathBuf,
    /// Minari's storage (Minari's default is hdf5).
    #[arg(long, value_enum, default_value_t = CliStorage::Hdf5)]
    pub storage: CliStorage,
    /// Minari's dataset id, `(namespace/)name-vN` (default: the file's dataset name).
    #[arg(long)]
    pub dataset_id: Option<String>,
    /// No progress display (elapsed time and time left over the episodes).
    #[arg(short, long)]
    pub quiet: bool,
    /// Replace the output if it exists (only once the new one is complete).
    #[arg(long)]
    pub force: bool,
}

const EXAMPLES: &str = "Examples:
  # a Minari dataset folder with Arrow storage
  uada export data/pendulum-medium-v0.parquet --format minari --storage arrow -o pendulum-medium-minari

  # one HDF5 file in D4RL's layout
  uada export data/mujoco/hopper-medium-v0.parquet --format d4rl -o hopper-medium-v0.hdf5";

/// A Minari dataset folder: refused when it exists unless `force`; then
/// written beside it and swapped in only once complete.
impl ExportArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let format = match self.format {
            CliExportFormat::Minari => ExportFormat::Minari,
            CliExportFormat::D4rl => ExportFormat::D4rl,
        };
        let storage = match self.storage {
            CliStorage::Hdf5 => MinariStorage::Hdf5,
            CliStorage::Arrow => MinariStorage::Arrow,
            CliStorage::Parquet => MinariStorage::Parquet,
        };
        let opts = ExportOptions { format, storage, dataset_id: self.dataset_id, progress: !self.quiet };
        let t0 = std::time::Instant::now();
        let r = uada::data::export_safe::export_to(&self.input, &self.output, &opts, self.force)?;
        let what = match (format, &r.dataset_id) {
            (ExportFormat::Minari, Some(id)) => format!("Minari dataset {id} ({} storage)", storage.name()),
            _ => "D4RL HDF5 file".to_string(),
        };
        println!(
            "exported {}: {} episodes, {} steps as a {what} in {:.2} s",
            self.input.display(),
            r.episodes,
            r.steps,
            t0.elapsed().as_secs_f64()
        );
        if r.augmented_left_out > 0 {
            println!("left out {} augmented records (only the environment's transitions are exported)", r.augmented_left_out);
        }
        if r.splits > 0 {
            println!(
                "{} episode(s) split where a row's flags or next_obs ended them inside one episode id; they are separate episodes in the output",
                r.splits
            );
        }
        if r.timeouts_added > 0 {
            println!("{} episode(s) ended with neither flag; their last row is marked as a timeout", r.timeouts_added);
        }
        println!("wrote {}", self.output.display());
        Ok(())
    }
}
