//! `uada experiment`: runs (or resumes) a grid of pipeline runs.

use std::path::PathBuf;

/// Run a grid of datasets × learners × augmenters × seeds (resumable) and
/// write results.csv, results.md and PNG plots.
#[derive(clap::Args)]
#[command(after_long_help = EXAMPLES)]
pub struct ExperimentArgs {
    /// Experiment spec (TOML).
    pub spec: PathBuf,
    /// Output folder (default: the spec's `out`, else runs/experiments/<name>).
    #[arg(short = 'o', long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Cells run at once (default: the spec's `jobs`).
    #[arg(short, long)]
    pub jobs: Option<usize>,
    /// Stop after running this many cells (the rest resume later).
    #[arg(long)]
    pub max_cells: Option<usize>,
    /// Replace cells whose folders hold runs of other settings than the
    /// spec's (their files are moved to `<cell>.old-N`); without it such a
    /// grid is refused before any cell runs.
    #[arg(long)]
    pub overwrite: bool,
    /// Build and check every cell, print the grid and exit.
    #[arg(long)]
    pub dry_run: bool,
    /// Print every cell with its index (for `--cell`) and whether it is finished, then exit.
    #[arg(long, conflicts_with_all = ["dry_run", "cell"])]
    pub list: bool,
    /// Print the files that carry each unfinished cell to another machine
    /// or a fresh clone (its newest checkpoint folder and the replay parts
    /// it lists, one path a line, for `git add -f` or a copy), then exit;
    /// each cell's step and size go to stderr.
    #[arg(long, conflicts_with_all = ["dry_run", "cell", "list"])]
    pub carry: bool,
    /// Run only the cell with this index (`--list` numbers them; a Slurm
    /// array task passes `$SLURM_ARRAY_TASK_ID`); a finished cell is left as it is.
    #[arg(long)]
    pub cell: Option<usize>,
    /// Run the unfinished cells as tasks on the Ray cluster at this address
    /// (`auto`: `RAY_ADDRESS` or a local `ray start`), through the Python
    /// package's `uada.ray.run_experiment`.
    #[arg(long, value_name = "ADDRESS", conflicts_with_all = ["cell", "list", "dry_run", "jobs", "carry"])]
    pub ray: Option<String>,
    /// CPUs each cell asks Ray for (default: the spec's `cpus_per_cell`, else 2).
    #[arg(long, requires = "ray")]
    pub cpus_per_cell: Option<usize>,
    /// Times Ray reruns a cell whose worker or node was lost.
    #[arg(long, requires = "ray", default_value_t = 3)]
    pub max_retries: u32,
    /// A folder every node sees: cells run and checkpoint there, so a lost
    /// cell resumes from its checkpoint (default: none, files come back to the driver).
    #[arg(long, requires = "ray")]
    pub storage: Option<PathBuf>,
    /// The Python with the `uada` package and `ray` (default: `$UADA_RAY_PYTHON`, else python3).
    #[arg(long, requires = "ray")]
    pub python: Option<PathBuf>,
    /// No progress lines (cells done, time left, cells running) on stderr.
    #[arg(short, long)]
    pub quiet: bool,
    /// Seconds between progress lines where stderr is not a terminal (a
    /// log file, CI); a terminal gets one line redrawn in place.
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0, value_parser = positive_seconds)]
    pub progress_every: f64,
}

const EXAMPLES: &str = "Examples:
  # the Pendulum grid, two cells at a time (run it again to resume)
  uada experiment pipelines/experiments/pendulum-every-batch.toml -j 2

  # every cell with its index and state, then only cell 3 (a Slurm array task)
  uada experiment pipelines/experiments/hopper-grid.toml --list
  uada experiment pipelines/experiments/hopper-grid.toml --cell 3

  # the unfinished cells on a local Ray cluster
  uada experiment pipelines/experiments/pendulum-grid.toml --ray auto --python target/pyenv-uada/bin/python";

/// A positive number of seconds, for `--progress-every`.
fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(v),
        _ => Err(format!("expected a positive number of seconds, got `{s}`")),
    }
}

impl ExperimentArgs {
    pub fn run(self) -> anyhow::Result<()> {
        if let Some(address) = &self.ray {
            return self.run_on_ray(address);
        }
        let ExperimentArgs { spec, out, jobs, max_cells, dry_run, list, carry, cell, quiet, progress_every, overwrite, .. } = self;
        let mut exp = uada::tools::experiment::Experiment::load(&spec, out.as_deref(), jobs)?;
        exp.quiet = quiet;
        exp.overwrite = overwrite;
        exp.progress_every = std::time::Duration::from_secs_f64(progress_every);
        // tab-separated, nothing else: for scripts
        if list {
            for (i, c) in exp.cells.iter().enumerate() {
                let state = if uada::tools::experiment::finished(c).is_some() { "finished" } else { "to run" };
                println!("{i}\t{}\t{state}", c.id);
            }
            return Ok(());
        }
        if carry {
            return print_carry(&exp);
        }
        let done = exp.cells.iter().filter(|c| uada::tools::experiment::finished(c).is_some()).count();
        println!("{}: {} cells ({} finished earlier), {} at a time, into {}", exp.name, exp.cells.len(), done, exp.jobs, exp.out.display());
        if dry_run {
            for c in &exp.cells {
                println!("  {}", c.id);
            }
            return Ok(());
        }
        // Ctrl-C or SIGTERM: running cells write a checkpoint and stop, no
        // new cell starts, and the same command continues later.
        uada::pipeline::signal::install().map_err(|e| anyhow::anyhow!("installing the SIGINT/SIGTERM handlers: {e}"))?;
        let only = cell.map(|i| vec![i]);
        let r = uada::tools::experiment::run_cells(&exp, only.as_deref(), max_cells)?;
        println!(
            "ran {} cells, skipped {} finished ones, in {:.1} s; results in {}/results.md",
            r.ran,
            r.skipped,
            r.wall_s,
            r.out.display()
        );
        if r.rows.len() < exp.cells.len() && cell.is_none() {
            println!("{} cells remain; run the same command again to continue", exp.cells.len() - r.rows.len());
        }
        Ok(())
    }
}

/// `--carry`: the paths that carry the unfinished cells, on stdout.
fn print_carry(exp: &uada::tools::experiment::Experiment) -> anyhow::Result<()> {
    for c in exp.cells.iter().filter(|c| uada::tools::experiment::finished(c).is_none()) {
        let Some((step, files)) = uada::pipeline::resume::carry_files(&c.dir)? else { continue };
        let bytes: u64 = files.iter().map(|f| du(f)).sum();
        eprintln!("{}: step {step}, {:.1} MB in {} paths", c.id, bytes as f64 / 1e6, files.len());
        for f in files {
            println!("{}", f.display());
        }
    }
    Ok(())
}

/// Bytes of a file, or of the files in a folder.
fn du(path: &std::path::Path) -> u64 {
    match std::fs::read_dir(path) {
        Ok(rd) => rd.filter_map(|e| e.ok()?.metadata().ok()).map(|m| m.len()).sum(),
        Err(_) => std::fs::metadata(path).map(|m| m.len()).unwrap_or(0),
    }
}

impl ExperimentArgs {
    /// `--ray`: the Python driver (`python -m uada.ray_grid`) with this
    /// command's options; its exit status is ours. Ctrl-C reaches it too
    /// (one process group): it cancels the running cells and exits, and
    /// this process waits for it.
    fn run_on_ray(&self, address: &str) -> anyhow::Result<()> {
        let python =
            self.python.clone().or_else(|| std::env::var_os("UADA_RAY_PYTHON").map(PathBuf::from)).unwrap_or_else(|| "python3".into());
        let mut cmd = std::process::Command::new(&python);
        cmd.args(["-m", "uada.ray_grid"]).arg(&self.spec).args(["--address", address, "--max-retries", &self.max_retries.to_string()]);
        if let Some(o) = &self.out {
            cmd.arg("--out").arg(o);
        }
        if let Some(c) = self.cpus_per_cell {
            cmd.args(["--cpus-per-cell", &c.to_string()]);
        }
        if let Some(s) = &self.storage {
            cmd.arg("--storage").arg(s);
        }
        if let Some(m) = self.max_cells {
            anyhow::bail!("--max-cells {m} with --ray: a Ray run submits every unfinished cell; run without --ray to limit them");
        }
        uada::pipeline::signal::install().map_err(|e| anyhow::anyhow!("installing the SIGINT/SIGTERM handlers: {e}"))?;
        let status = cmd.status().map_err(|e| {
            anyhow::anyhow!(
                "starting {} for the Ray driver: {e} (set --python or UADA_RAY_PYTHON to a Python with `uada` and `ray`)",
                python.display()
            )
        })?;
        match status.code() {
            Some(0) => Ok(()),
            Some(c) => anyhow::bail!("the Ray driver ({} -m uada.ray_grid) exited with status {c}", python.display()),
            None => anyhow::bail!("the Ray driver ({} -m uada.ray_grid) was killed by a signal", python.display()),
        }
    }
}
