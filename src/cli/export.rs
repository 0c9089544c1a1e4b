//! `uada export`: a transition file out as a Minari dataset or a D4RL HDF5 file.

use std::path::{Path, PathBuf};

use anyhow::Context;
use uada::data::export::{self, ExportFormat, ExportOptions, MinariStorage};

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
fn export_folder(input: &Path, output: &Path, opts: &ExportOptions, force: bool) -> anyhow::Result<export::ExportReport> {
    if !output.exists() {
        uada::lock::check_writable_folder(output.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")))?;
        return Ok(export::export(input, output, opts)?);
    }
    if !force {
        anyhow::bail!("{}: exists; pass --force to replace it (it is replaced only once the new dataset is complete)", output.display());
    }
    let name = output.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let fresh = output.with_file_name(format!(".{name}.new-{}", std::process::id()));
    let old = output.with_file_name(format!(".{name}.old-{}", std::process::id()));
    let r = export::export(input, &fresh, opts).inspect_err(|_| {
        let _ = std::fs::remove_dir_all(&fresh);
    })?;
    std::fs::rename(output, &old).with_context(|| format!("moving {} aside", output.display()))?;
    std::fs::rename(&fresh, output).with_context(|| format!("renaming {} to {}", fresh.display(), output.display()))?;
    std::fs::remove_dir_all(&old).with_context(|| format!("removing the replaced {}", old.display()))?;
    Ok(r)
}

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
        let _lock = uada::lock::FileLock::acquire(&self.output)?;
        let t0 = std::time::Instant::now();
        let r = match format {
            ExportFormat::D4rl => {
                uada::lock::check_output_file(&self.output, self.force)?;
                export::export(&self.input, &self.output, &opts)?
            }
            ExportFormat::Minari => export_folder(&self.input, &self.output, &opts, self.force)?,
        };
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
