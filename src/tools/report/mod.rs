//! `uada report`: the aggregate statistics researchers trust, over any set
//! of experiment folders.
//!
//! Runs are read from each folder's `results.csv` (one row per cell) and
//! their evaluations from the cells' `summary.json`. A *task* is a dataset;
//! a *method* is a learner with an augmenter and its swept settings (a
//! column of results.md). Per learner, every method present on every task
//! of that learner is aggregated over the tasks ([`stats`]): IQM, mean,
//! median and optimality gap (γ = 100, the expert's normalised score) with
//! stratified bootstrap 95% intervals, the probability of improvement of
//! every augmenter over the learner alone and over each other, performance
//! profiles, and stability — per run, the standard deviation of its last
//! five evaluations and the drop from its best evaluation to its final
//! one, aggregated as a mean over tasks with the same intervals. Methods
//! found on only some tasks get the per-task table alone.
//!
//! Writes `report.md`, `report.json` (every number and the score matrices
//! they come from) and, per learner, `intervals_<learner>`,
//! `improvement_<learner>` and `profiles_<learner>` charts as PNG and SVG.

mod charts;
mod load;
mod model;
pub mod stats;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use crate::error::{Error, Result};
pub use load::{load_runs, load_scores, Method, Run};
pub use model::{Aggregate, Improvement, LearnerReport, Report};
use stats::{Estimate, Matrix};

/// `uada report`'s settings.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// Bootstrap replicates of every interval (rliable's examples: 50,000).
    pub reps: usize,
    /// Seed of the bootstrap draws.
    pub seed: u64,
    /// Where report.md, report.json and the charts go.
    pub out: PathBuf,
}

/// The score matrix (tasks × runs) of `method` on `tasks`, by `value`.
fn matrix(runs: &[Run], method: &Method, tasks: &[String], value: impl Fn(&Run) -> Option<f64>) -> Matrix {
    tasks.iter().map(|t| runs.iter().filter(|r| &r.dataset == t && &r.method == method).filter_map(&value).collect()).collect()
}

/// Reads the folders and computes every learner's aggregates.
pub fn report(folders: &[PathBuf], opts: &ReportOptions) -> Result<Report> {
    let runs = load_runs(folders)?;
    if runs.is_empty() {
        return Err(Error::config(format!(
            "no finished runs in {}: each folder must hold an experiment's results.csv",
            folders.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", ")
        )));
    }
    let mut learners: Vec<String> = runs.iter().map(|r| r.method.learner.clone()).collect();
    learners.sort();
    learners.dedup();
    let learners = learners.iter().map(|l| learner_report(&runs, l, opts)).collect();
    Ok(Report { folders: folders.to_vec(), reps: opts.reps, seed: opts.seed, learners })
}

fn learner_report(runs: &[Run], learner: &str, opts: &ReportOptions) -> LearnerReport {
    let mine: Vec<Run> = runs.iter().filter(|r| r.method.learner == learner).cloned().collect();
    let mut tasks: Vec<String> = mine.iter().map(|r| r.dataset.clone()).collect();
    tasks.sort();
    tasks.dedup();
    let mut methods: Vec<Method> = mine.iter().map(|r| r.method.clone()).collect();
    methods.sort();
    methods.dedup();
    let everywhere: Vec<Method> =
        methods.iter().filter(|m| tasks.iter().all(|t| mine.iter().any(|r| &r.dataset == t && &r.method == *m))).cloned().collect();
    let (reps, seed) = (opts.reps, opts.seed);
    // each method's final scores, once: the aggregates, the improvements and the profiles read them
    let finals: Vec<Matrix> = everywhere.iter().map(|m| matrix(&mine, m, &tasks, |r| Some(r.final_score))).collect();
    let aggregates = everywhere
        .iter()
        .zip(&finals)
        .map(|(m, s)| Aggregate {
            method: m.label(),
            runs: s.iter().map(Vec::len).sum(),
            iqm: stats::estimate(s, stats::iqm, reps, seed),
            mean: stats::estimate(s, stats::mean_of_means, reps, seed),
            median: stats::estimate(s, stats::median_of_means, reps, seed),
            optimality_gap: stats::estimate(s, |x| stats::optimality_gap(x, 100.0), reps, seed),
            last_five_std: stats::estimate(&matrix(&mine, m, &tasks, Run::last_five_std), stats::mean_of_means, reps, seed),
            best_to_final_drop: stats::estimate(&matrix(&mine, m, &tasks, Run::drop), stats::mean_of_means, reps, seed),
        })
        .collect();
    let mut improvements = Vec::new();
    for i in 0..everywhere.len() {
        for j in i + 1..everywhere.len() {
            // the augmenters over the learner alone, and each pair of augmenters both ways round
            let (x, y) = if everywhere[i].is_alone() { (j, i) } else { (i, j) };
            let (mx, my) = (&everywhere[x], &everywhere[y]);
            let (sx, sy) = (&finals[x], &finals[y]);
            improvements.push(Improvement { x: mx.label(), y: my.label(), probability: stats::improvement(sx, sy, reps, seed) });
            if !my.is_alone() {
                improvements.push(Improvement { x: my.label(), y: mx.label(), probability: stats::improvement(sy, sx, reps, seed) });
            }
        }
    }
    let top = mine.iter().map(|r| r.final_score).fold(0.0f64, f64::max);
    let taus: Vec<f64> = (0..=40).map(|i| top * 1.05 * i as f64 / 40.0).collect();
    let profiles = everywhere.iter().zip(&finals).map(|(m, s)| (m.label(), stats::profile(s, &taus, reps.min(5_000), seed))).collect();
    let scores = tasks
        .iter()
        .map(|t| {
            let per: BTreeMap<String, Vec<f64>> = methods
                .iter()
                .map(|m| (m.label(), mine.iter().filter(|r| &r.dataset == t && &r.method == m).map(|r| r.final_score).collect::<Vec<_>>()))
                .filter(|(_, v)| !v.is_empty())
                .collect();
            (t.clone(), per)
        })
        .collect();
    let label = crate::tools::labels::column_label(learner, "none");
    LearnerReport { learner: learner.to_string(), label, tasks, aggregates, improvements, taus, profiles, scores }
}

fn est(e: &Estimate) -> String {
    format!("{:.1} [{:.1}, {:.1}]", e.point, e.lo, e.hi)
}

/// report.md: the aggregates, improvements and stability per learner,
/// then every method per task.
pub fn to_markdown(r: &Report) -> String {
    let mut md = String::from("# Aggregate report\n\n");
    let _ = writeln!(
        md,
        "Normalised final scores (100 = expert, 0 = random). Tasks are datasets, runs are seeds. Point estimates \
         with stratified bootstrap 95% percentile intervals ({} replicates, seed {}), as Agarwal et al. (2021) and \
         `rliable` define them: IQM is the mean of the middle half of all runs, mean and median are over the \
         task means, the optimality gap is 100 minus the mean of min(score, 100). Folders: {}.\n",
        r.reps,
        r.seed,
        r.folders.iter().map(|f| format!("`{}`", f.display())).collect::<Vec<_>>().join(", ")
    );
    for l in &r.learners {
        let _ = writeln!(md, "## {}\n\nTasks ({}): {}.\n", l.label, l.tasks.len(), l.tasks.join(", "));
        if !l.aggregates.is_empty() {
            md.push_str("| method | runs | IQM | mean | median | optimality gap | std of last 5 evals | best − final |\n|---|---|---|---|---|---|---|---|\n");
            for a in &l.aggregates {
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {} | {} | {} | {} |",
                    a.method,
                    a.runs,
                    est(&a.iqm),
                    est(&a.mean),
                    est(&a.median),
                    est(&a.optimality_gap),
                    est(&a.last_five_std),
                    est(&a.best_to_final_drop)
                );
            }
            md.push('\n');
        }
        if !l.improvements.is_empty() {
            md.push_str("| P(X > Y) | X | Y |\n|---|---|---|\n");
            for i in &l.improvements {
                let p = &i.probability;
                let _ = writeln!(md, "| {:.2} [{:.2}, {:.2}] | {} | {} |", p.point, p.lo, p.hi, i.x, i.y);
            }
            md.push('\n');
        }
        md.push_str("Per task: mean ± std (runs).\n\n| task | method | score |\n|---|---|---|\n");
        for (task, per) in &l.scores {
            for (method, v) in per {
                let m = v.iter().sum::<f64>() / v.len() as f64;
                let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
                let _ = writeln!(md, "| {task} | {method} | {m:.1} ± {s:.1} ({}) |", v.len());
            }
        }
        md.push('\n');
    }
    md
}

/// Computes the report and writes report.md, report.json and the charts
/// into `opts.out`; returns the report.
pub fn write_report(folders: &[PathBuf], opts: &ReportOptions) -> Result<Report> {
    let r = report(folders, opts)?;
    crate::lock::check_writable_folder(&opts.out)?;
    crate::data::io::write_atomic(opts.out.join("report.md"), to_markdown(&r).as_bytes())?;
    let json = serde_json::to_vec_pretty(&r).map_err(|e| Error::Other(format!("report.json: {e}")))?;
    crate::data::io::write_atomic(opts.out.join("report.json"), &json)?;
    for l in &r.learners {
        if !l.aggregates.is_empty() {
            charts::write_charts(&opts.out, l)?;
        }
    }
    Ok(r)
}
