//! `uada report`: aggregate statistics over experiment folders.

use std::path::PathBuf;

use uada::tools::report::{write_report, ReportOptions};

/// Aggregate statistics over experiment folders: IQM, mean, median and optimality gap with bootstrap intervals, P(X > Y), profiles, stability.
#[derive(clap::Args)]
#[command(after_long_help = EXAMPLES)]
pub struct ReportArgs {
    /// Experiment folders (each with the results.csv `uada experiment` writes).
    #[arg(required = true, value_name = "RESULTS")]
    pub folders: Vec<PathBuf>,
    /// Folder for report.md, report.json and the charts.
    #[arg(short = 'o', long, value_name = "DIR", default_value = "results/report")]
    pub out: PathBuf,
    /// Bootstrap replicates of every interval.
    #[arg(long, default_value_t = 50_000)]
    pub reps: usize,
    /// Seed of the bootstrap draws (the same seed gives the same intervals).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

const EXAMPLES: &str = "Examples:
  # TD3+BC over the Hopper, HalfCheetah and Walker2d grids
  uada report results/hopper-grid results/halfcheetah-grid results/walker2d-grid -o results/report

  # a quick look with fewer bootstrap replicates
  uada report results/hopper-grid/iql --reps 2000 -o /tmp/iql-report";

impl ReportArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let opts = ReportOptions { reps: self.reps.max(1), seed: self.seed, out: self.out.clone() };
        let r = write_report(&self.folders, &opts)?;
        for l in &r.learners {
            println!("{}: {} tasks, {} methods on every task", l.learner, l.tasks.len(), l.aggregates.len());
            for a in &l.aggregates {
                println!("  {}: IQM {:.1} [{:.1}, {:.1}] over {} runs", a.method, a.iqm.point, a.iqm.lo, a.iqm.hi, a.runs);
            }
        }
        println!("wrote {}", self.out.join("report.md").display());
        Ok(())
    }
}
