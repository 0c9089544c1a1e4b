//! What a finished run reports: `summary.json` (and its learning curve),
//! built from the stages' reports and the store's counters.

use std::path::PathBuf;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::config::PipelineConfig;
use super::control::Control;
use super::plan::{commit_outputs, Plan};
use super::resume;
use super::resume::PartInfo;
use super::shared::SharedStore;
use super::stages::learner::LearnerReport;
use crate::augment::Method;
use crate::data::io::TempPath;
use crate::data::schema::DatasetMeta;
use crate::error::{Error, Result};

pub use super::messages::EvalPoint;

/// What a finished run reports (also written to `summary.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunSummary {
    pub name: String,
    pub run_dir: PathBuf,
    pub seed: u64,
    pub method: Method,
    pub steps: u64,
    pub wall_s: f64,
    pub learner_s: f64,
    pub updates_per_s: f64,
    /// Share of the learner's time spent waiting on its batch channel.
    pub learner_wait_fraction: f64,
    pub originals: usize,
    pub augmented_total: u64,
    pub augmented_held: usize,
    pub augmented_evicted: u64,
    pub augmented_per_s: f64,
    pub ticks_dropped: u64,
    /// Augmented records per learner step (this process's steps, from
    /// `resumed_from` on).
    #[serde(default)]
    pub augmented_per_step: f64,
    /// Time the learner spent waiting for the every-batch augmentation
    /// since the run started or resumed, over its total time.
    #[serde(default)]
    pub augment_wait_fraction: f64,
    pub snapshots: u64,
    /// The UADA `λ` in force at the end (`lambda_mode = "relative"`: the
    /// last `λ_eff`; absent before any UADA batch).
    #[serde(default)]
    pub effective_lambda: Option<f64>,
    pub mean_uncertainty: Option<f64>,
    pub mean_epsilon: Option<f64>,
    /// Every augmented record's Var, ε and step length ‖δ‖ (normalised
    /// state units), counted in half-decade bins ([`resume::LogHist`]).
    #[serde(default)]
    pub var_hist: resume::LogHist,
    #[serde(default)]
    pub eps_hist: resume::LogHist,
    #[serde(default)]
    pub delta_hist: resume::LogHist,
    pub final_return: Option<f64>,
    pub final_score: Option<f64>,
    pub best_score: Option<f64>,
    /// Peak resident memory of the process at the end of the run (Linux `VmHWM`).
    #[serde(default)]
    pub peak_rss_bytes: Option<u64>,
    /// The matrix kernel the run's networks used: `avx512`, `avx2`,
    /// `gemm-crate` or `dfdx` ([`crate::nn::cpu::in_force`]).
    #[serde(default)]
    pub kernel: Option<String>,
    /// Threads of the learner's pool (under the every-batch schedule the
    /// learner and the augmenter take turns, so each pool has both counts;
    /// `--deterministic`: one each).
    #[serde(default)]
    pub learner_threads: Option<usize>,
    /// Threads of the augmenter's pool.
    #[serde(default)]
    pub augment_threads: Option<usize>,
    /// `[learner]` keys the file left unset that the run filled from its
    /// dataset, with the value and why (IQL's reward scale, ReBRAC's βs).
    #[serde(default)]
    pub learner_resolved: Vec<super::plan::ResolvedKey>,
    /// Bytes of the stored columns (the transition columns plus `origin`, `source_id` and `epsilon`) for the
    /// originals plus the augmented capacity.
    #[serde(default)]
    pub store_column_bytes: Option<u64>,
    /// Step of the checkpoint this run resumed from.
    #[serde(default)]
    pub resumed_from: Option<u64>,
    /// Set when a signal stopped the run: the step of the checkpoint written
    /// (no outputs were committed; `--resume` continues).
    #[serde(default)]
    pub interrupted_at: Option<u64>,
    pub evals: Vec<EvalPoint>,
}

/// What the stages hand back when every one of them finished.
pub struct Finished {
    pub report: LearnerReport,
    /// `metrics.jsonl` under its temporary name.
    pub metrics: TempPath,
    /// The TensorBoard events, committed with the other outputs.
    pub tensorboard: Option<super::tensorboard::EventFile>,
    pub evals: Vec<EvalPoint>,
    pub parts: Vec<PartInfo>,
    pub aug_meta: DatasetMeta,
}

/// Ends a run whose stages all finished: unless a signal stopped it, puts
/// the outputs in place and writes `summary.json`; returns the summary.
pub fn finish(
    cfg: &PipelineConfig,
    plan: &Plan,
    ctl: &Control,
    store: &SharedStore,
    finished: Finished,
    started: Instant,
) -> Result<RunSummary> {
    let Finished { report, metrics, evals, tensorboard, parts, aug_meta } = finished;
    if !report.interrupted {
        commit_outputs(cfg, plan, metrics, &parts, &aug_meta)?;
        if let Some(t) = tensorboard {
            t.commit()?;
        }
    }
    let summary = summarize(cfg, plan, ctl, store, &report, evals, started);
    if !report.interrupted {
        write_summary(&summary)?;
    }
    Ok(summary)
}

/// `summary.json` and the learning curve (`learning_curve.svg`, and as
/// `learning_curve.png` for image viewers and notebooks) of a finished run.
pub fn write_summary(summary: &RunSummary) -> Result<()> {
    let json = serde_json::to_vec_pretty(summary).map_err(|e| Error::Other(e.to_string()))?;
    crate::data::io::write_atomic(summary.run_dir.join("summary.json"), &json)?;
    let curve: Vec<(f64, Option<f64>, f64)> = summary.evals.iter().map(|p| (p.step as f64, p.normalized_score, p.mean_return)).collect();
    let label = format!("{} ({:?}, seed {})", summary.name, summary.method, summary.seed);
    for name in ["learning_curve.svg", "learning_curve.png"] {
        crate::plot::write_learning_curve(&summary.run_dir.join(name), &summary.name, &label, &curve)?;
    }
    Ok(())
}

/// The run's summary from the stages' reports and the store's counters.
pub fn summarize(
    cfg: &PipelineConfig,
    plan: &Plan,
    ctl: &Control,
    store: &SharedStore,
    report: &LearnerReport,
    evals: Vec<EvalPoint>,
    started: Instant,
) -> RunSummary {
    use std::sync::atomic::Ordering;
    let (aug_total, held, evicted, originals, column_bytes) = {
        let guard = store.read();
        let s = guard.as_ref().expect("store built");
        (s.inserted(), s.augmented_len(), s.evicted(), s.originals_len(), s.column_bytes() as u64)
    };
    let st = *ctl.aug_stats();
    let last = evals.last().copied();
    let best = evals.iter().filter_map(|p| p.normalized_score).fold(None, |b: Option<f64>, s| Some(b.map_or(s, |b| b.max(s))));
    let learner_s = report.learner_s.max(1e-9);
    RunSummary {
        name: cfg.name().to_string(),
        run_dir: plan.run_dir.clone(),
        seed: plan.seed,
        method: cfg.augment.method,
        steps: report.steps,
        wall_s: started.elapsed().as_secs_f64(),
        learner_s: report.learner_s,
        updates_per_s: report.steps as f64 / learner_s,
        learner_wait_fraction: report.wait_s / learner_s,
        originals,
        augmented_total: aug_total,
        augmented_held: held,
        augmented_evicted: evicted,
        augmented_per_s: aug_total as f64 / learner_s,
        ticks_dropped: ctl.ticks_dropped.load(Ordering::Relaxed),
        augmented_per_step: {
            let first = plan.resumed.as_ref().map_or(0, |r| r.state.step);
            let before = plan.resumed.as_ref().map_or(0, |r| r.state.store_inserted);
            (aug_total - before.min(aug_total)) as f64 / (report.steps.saturating_sub(first)).max(1) as f64
        },
        augment_wait_fraction: report.augment_wait_s / learner_s,
        snapshots: ctl.snapshots.load(Ordering::Relaxed),
        effective_lambda: if cfg.augment.method == Method::Uada { ctl.effective_lambda() } else { None },
        mean_uncertainty: (st.total_n > 0).then(|| st.total_var / st.total_n as f64),
        mean_epsilon: (st.total_n > 0).then(|| st.total_eps / st.total_n as f64),
        var_hist: st.var_hist,
        eps_hist: st.eps_hist,
        delta_hist: st.delta_hist,
        final_return: last.map(|p| p.mean_return),
        final_score: last.and_then(|p| p.normalized_score),
        best_score: best,
        peak_rss_bytes: peak_rss_bytes(),
        kernel: Some(crate::nn::cpu::in_force().to_string()),
        learner_threads: Some(plan.threads.0),
        augment_threads: Some(plan.threads.1),
        learner_resolved: plan.resolved.clone(),
        store_column_bytes: Some(column_bytes),
        resumed_from: plan.resumed.as_ref().map(|r| r.state.step),
        interrupted_at: report.interrupted.then_some(report.steps),
        evals,
    }
}

/// The process's peak resident set size: `VmHWM` from `/proc/self/status`
/// (the high-water mark of this program's own memory), else `getrusage`'s
/// `ru_maxrss`. Not `ru_maxrss` first: Linux carries it across `execve`, so a
/// run started by a large process (`uada bench`'s memory row, a Python
/// caller) reported its parent's peak as its own (1.4 GiB for a 181 MiB run
/// under `uada bench`).
pub fn peak_rss_bytes() -> Option<u64> {
    proc_status_bytes("VmHWM").or_else(max_rss_bytes)
}

/// A memory figure of `/proc/self/status` (`VmRSS`, `VmHWM`, …; the file
/// gives kB), where the system has that file.
pub fn proc_status_bytes(key: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.split(':').next() == Some(key))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// `getrusage`'s `ru_maxrss` (Linux reports it in KiB).
fn max_rss_bytes() -> Option<u64> {
    let mut usage = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: `getrusage` writes a whole `rusage` into the pointer it is given.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, usage.as_mut_ptr()) };
    if rc != 0 {
        return None;
    }
    // SAFETY: the call succeeded, so the struct is initialised.
    let kib = unsafe { usage.assume_init() }.ru_maxrss;
    u64::try_from(kib).ok().map(|k| k * 1024)
}
