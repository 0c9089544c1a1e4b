//! `uada bench`: the throughput table (with the PyTorch and JAX references beside it) or the memory soak.

use std::path::PathBuf;

use anyhow::Context;

/// Throughput of every stage (and, with --reference, the PyTorch figures of the same run).
#[derive(clap::Args)]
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
    /// Instead of the table: run the UADA pipeline for this many minutes
    /// and record resident memory every 2 s (soak.json, soak_rss.png).
    #[arg(long)]
    pub soak: Option<f64>,
    /// Augmented region of the soak run (default: a tenth of the originals).
    #[arg(long)]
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
    /// Folder for the soak's outputs.
    #[arg(long, default_value = "runs/soak")]
    pub soak_out: PathBuf,
    /// No progress lines (sections done, elapsed, time left) on stderr.
    #[arg(long)]
    pub quiet: bool,
}

impl BenchArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let BenchArgs { json, quick, reference, jax, dataset, python, gym_env, bridge_only, soak, soak_capacity, soak_out, quiet } = self;
        if let Some(minutes) = soak {
            let r = uada::tools::soak::soak(minutes, &dataset, soak_capacity, &soak_out)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                print!("{}", uada::tools::soak::to_text(&r));
            }
            if r.second_half_growth > 0.05 {
                anyhow::bail!("memory grew {:.2}% over the second half (target ≤ 5%)", 100.0 * r.second_half_growth);
            }
            return Ok(());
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
        let rows =
            uada::tools::bench::run_all((quick, !quiet), &scratch, &dataset, exe.as_deref(), reference.as_deref(), jax.as_deref(), gym);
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
