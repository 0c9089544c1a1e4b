//! `uada bench`: the throughput table (with the PyTorch, d3rlpy and JAX
//! references beside it); `uada soak`: the memory soak.

use std::path::PathBuf;

use anyhow::Context;

/// Throughput of every stage, with PyTorch, d3rlpy and JAX figures of the same run beside ours.
#[derive(clap::Args)]
#[command(after_long_help = BENCH_EXAMPLES)]
pub struct BenchArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Smaller sizes, for a quick look.
    #[arg(long)]
    pub quick: bool,
    /// A Python interpreter with torch (and d3rlpy, for its rows): runs benches/reference/torch_ref.py (embedded in the binary) right before and after each compared figure.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// A Python interpreter with jax[cpu] and optax: runs benches/reference/jax_ref.py (embedded) right before and after each figure it has (default: the --reference interpreter).
    #[arg(long)]
    pub jax: Option<PathBuf>,
    /// Shipped dataset used by the pipeline and `uada augment` rows.
    #[arg(long, default_value = "data/pendulum-medium-v0.parquet")]
    pub dataset: PathBuf,
    /// `uada soak --minutes M` under its older spelling.
    #[arg(long, hide = true, value_name = "MINUTES")]
    pub soak: Option<f64>,
    /// `uada soak --capacity N` under its older spelling.
    #[arg(long, hide = true)]
    pub soak_capacity: Option<usize>,
    /// Python with gymnasium[mujoco] for the bridge rows (default
    /// `$UADA_PYTHON`; without either the bridge rows are skipped).
    #[arg(long)]
    pub python: Option<String>,
    /// Environment of the bridge rows.
    #[arg(long, default_value = "Hopper-v5")]
    pub gym_env: String,
    /// Only the Gymnasium bridge rows.
    #[arg(long)]
    pub bridge_only: bool,
    /// Only this section's rows (after the matrix-multiply rows, which set the ceilings and the peak every other row is read against).
    #[arg(long, value_name = "SECTION", value_parser = clap::builder::PossibleValuesParser::new(uada::tools::bench::SECTIONS))]
    pub only: Option<String>,
    /// `uada soak --out DIR` under its older spelling.
    #[arg(long, hide = true, default_value = "runs/soak")]
    pub soak_out: PathBuf,
    /// No progress lines (sections done, elapsed, time left) on stderr.
    #[arg(short, long)]
    pub quiet: bool,
}

const BENCH_EXAMPLES: &str = "Examples:
  # every row at full size (several minutes), as a table
  uada bench

  # a quick look, as JSON
  uada bench --quick --json

  # beside PyTorch, d3rlpy and JAX (interpreters with torch + d3rlpy, jax[cpu] + optax)
  uada bench --reference /opt/torch/bin/python --jax /opt/jax/bin/python

  # one section alone: the grids' every-batch step beside JAX
  uada bench --only every-batch --jax /opt/jax/bin/python";

/// Run the UADA pipeline for a while and record its resident memory (soak.json, soak_rss.png).
#[derive(clap::Args)]
#[command(after_long_help = SOAK_EXAMPLES)]
pub struct SoakArgs {
    /// Minutes to run; resident memory is sampled every 2 s.
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    /// Augmented region of the store (default: a tenth of the originals).
    #[arg(long)]
    pub capacity: Option<usize>,
    /// Shipped dataset the pipeline reads.
    #[arg(long, default_value = "data/pendulum-medium-v0.parquet")]
    pub dataset: PathBuf,
    /// Folder for soak.json and soak_rss.png.
    #[arg(short = 'o', long, value_name = "DIR", default_value = "runs/soak")]
    pub out: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

const SOAK_EXAMPLES: &str = "Examples:
  # ten minutes, outputs in runs/soak
  uada soak

  # an hour with a larger augmented region
  uada soak --minutes 60 --capacity 500000 -o runs/soak-1h";

impl SoakArgs {
    pub fn run(self) -> anyhow::Result<()> {
        soak(self.minutes, &self.dataset, self.capacity, &self.out, self.json)
    }
}

/// The soak run and its report; fails when memory grew more than 5% over the second half.
fn soak(minutes: f64, dataset: &std::path::Path, capacity: Option<usize>, out: &std::path::Path, json: bool) -> anyhow::Result<()> {
    let r = uada::tools::soak::soak(minutes, dataset, capacity, out)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print!("{}", uada::tools::soak::to_text(&r));
    }
    if r.second_half_growth > 0.05 {
        anyhow::bail!("memory grew {:.2}% over the second half (target ≤ 5%)", 100.0 * r.second_half_growth);
    }
    Ok(())
}

impl BenchArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let BenchArgs { json, quick, reference, jax, dataset, python, gym_env, bridge_only, only, soak, soak_capacity, soak_out, quiet } =
            self;
        if let Some(minutes) = soak {
            return self::soak(minutes, &dataset, soak_capacity, &soak_out, json);
        }
        let scratch = std::env::temp_dir().join(format!("uada-bench-{}", std::process::id()));
        let exe = std::env::current_exe().ok();
        let python = uada::env::configured_python(python.as_deref());
        if python.is_none() {
            eprintln!("bench: Gymnasium bridge rows skipped (no --python and no {})", uada::env::PYTHON_ENV_VAR);
        }
        let gym = python.as_deref().map(|p| (p, gym_env.as_str()));
        if bridge_only {
            let (p, id) = gym.context("--bridge-only needs --python or UADA_PYTHON")?;
            let mut rows = Vec::new();
            uada::tools::bench::bridge::bridge_rows(quick, p, id, &mut rows)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                print!("{}", uada::tools::bench::to_text(&rows));
            }
            return Ok(());
        }
        let rows = uada::tools::bench::run_all(
            (quick, !quiet, only.as_deref()),
            &scratch,
            &dataset,
            exe.as_deref(),
            reference.as_deref(),
            jax.as_deref(),
            gym,
        );
        let _ = std::fs::remove_dir_all(&scratch);
        let rows = rows?;
        if json {
            let (cpu, kernel) = uada::tools::bench::machine();
            println!("{}", serde_json::to_string_pretty(&serde_json::json!({"cpu": cpu, "kernel": kernel, "rows": rows}))?);
        } else {
            print!("{}", uada::tools::bench::to_text(&rows));
            if reference.is_none() && jax.is_none() {
                println!("PyTorch, d3rlpy and JAX rows skipped: no --reference or --jax interpreter given");
            }
        }
        Ok(())
    }
}
