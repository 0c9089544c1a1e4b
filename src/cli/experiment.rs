//! `uada experiment`: runs (or resumes) a grid of pipeline runs.

use std::path::PathBuf;

/// Run a grid of datasets × learners × augmenters × seeds (resumable) and
/// write results.csv, results.md and PNG plots.
#[derive(clap::Args)]
pub struct ExperimentArgs {
    /// Experiment spec (TOML).
    pub spec: PathBuf,
    /// Output folder (default: the spec's `out`, else runs/experiments/<name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Cells run at once (default: the spec's `jobs`).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Stop after running this many cells (the rest resume later).
    #[arg(long)]
    pub max_cells: Option<usize>,
    /// Build and check every cell, print the grid and exit.
    #[arg(long)]
    pub dry_run: bool,
    /// Print every cell with its index (for `--cell`) and whether it is finished, then exit.
    #[arg(long, conflicts_with_all = ["dry_run", "cell"])]
    pub list: bool,
    /// Run only the cell with this index (`--list` numbers them; a Slurm
    /// array task passes `$SLURM_ARRAY_TASK_ID`); a finished cell is left as it is.
    #[arg(long)]
    pub cell: Option<usize>,
}

impl ExperimentArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let ExperimentArgs { spec, out, jobs, max_cells, dry_run, list, cell } = self;
        let exp = uada::tools::experiment::Experiment::load(&spec, out.as_deref(), jobs)?;
        // tab-separated, nothing else: for scripts
        if list {
            for (i, c) in exp.cells.iter().enumerate() {
                let state = if uada::tools::experiment::finished(c).is_some() { "finished" } else { "to run" };
                println!("{i}\t{}\t{state}", c.id);
            }
            return Ok(());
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
