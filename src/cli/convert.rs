//! `uada convert`: turns D4RL, Minari, npz, CSV or flat Parquet data into the transition table.

use std::path::PathBuf;

use super::choices::{CliCodec, CliFormat};
use uada::data::convert::{self, ConvertOptions};

/// Convert a D4RL/Minari HDF5, NumPy .npz, CSV or flat Parquet dataset to uada Parquet.
#[derive(clap::Args)]
#[command(after_long_help = EXAMPLES)]
pub struct ConvertArgs {
    /// The dataset to convert: a D4RL or Minari HDF5 file, a Minari dataset
    /// folder, a NumPy .npz, a CSV or a flat Parquet file.
    pub input: PathBuf,
    /// The uada Parquet file to write.
    #[arg(short = 'o', long = "out", alias = "output", value_name = "FILE")]
    pub output: PathBuf,
    /// Input format (default: detected from the file).
    #[arg(long, value_enum)]
    pub format: Option<CliFormat>,
    /// Environment name to record in the metadata.
    #[arg(long)]
    pub env: Option<String>,
    /// Rows per Parquet row group (the unit a reader streams and decodes in parallel).
    #[arg(long, default_value_t = 131_072)]
    pub row_group_rows: usize,
    /// Parquet codec of the written file.
    #[arg(long, value_enum, default_value_t = CliCodec::Zstd)]
    pub compression: CliCodec,
    /// No progress display (elapsed time and time left).
    #[arg(short, long)]
    pub quiet: bool,
    /// Replace the output if it exists (only once the new one is complete).
    #[arg(long)]
    pub force: bool,
}

const EXAMPLES: &str = "Examples:
  # a D4RL HDF5 file (format detected from the file)
  uada convert hopper-medium-v2.hdf5 -o hopper-medium-v2.parquet --env Hopper-v5

  # a CSV with obs_*, action_*, reward, next_obs_*, terminal and timeout columns
  uada convert transitions.csv --format csv -o transitions.parquet --compression snappy";

impl ConvertArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let ConvertArgs { input, output, format, env, row_group_rows, compression, quiet, force } = self;
        uada::lock::check_output_file(&output, force)?;
        let _lock = uada::lock::FileLock::acquire(&output)?;
        let opts = ConvertOptions {
            format: format.map(Into::into),
            env,
            row_group_rows: row_group_rows.max(1),
            codec: compression.into(),
            progress: !quiet,
            ..ConvertOptions::default()
        };
        let t0 = std::time::Instant::now();
        let r = convert::convert(&input, &output, &opts)?;
        let secs = t0.elapsed().as_secs_f64();
        println!(
            "converted {} ({:?}): {} rows in, {} transitions out ({} episodes, obs {}, act {}) in {:.2} s ({:.0} rows/s)",
            input.display(),
            r.format,
            r.rows_in,
            r.rows_out,
            r.episodes,
            r.obs_dim,
            r.act_dim,
            secs,
            r.rows_in as f64 / secs.max(1e-9)
        );
        if r.derived_next_obs {
            println!(
                "next_observations absent: derived from the next row; dropped {} rows with no next observation (timeouts and the last row)",
                r.rows_dropped
            );
        }
        println!("wrote {}", output.display());
        Ok(())
    }
}
