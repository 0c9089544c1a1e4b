//! The dataflow pipeline: stages on their own threads joined by bounded
//! channels.
//!
//! ```text
//! source ──► store ◄────────────── augmenter ◄── ticks, snapshots ── learner
//!              │  └──► augmented sink                                  ▲  │
//!              └──► sampler ──► batches ──────────────────────────────┘  ├──► evaluator ──► metrics sink
//!                                                                         └──► metrics sink
//! ```
//!
//! - **source** streams record batches of the dataset to the store stage;
//! - **store** owns ingestion: it builds the [`ReplayStore`] when the
//!   originals are in (fitting the state normaliser), then inserts augmented
//!   records as they arrive and forwards them to the augmented sink;
//! - **sampler** draws learner minibatches from the store;
//! - **learner** updates TD3+BC, publishes a critic snapshot every
//!   `snapshot_every` steps, sends the augmenter one tick every
//!   `augment_every` steps and the evaluator the actor every `eval.every`;
//! - **augmenter** samples a batch per tick and augments it with the latest
//!   snapshot on its own rayon pool;
//! - **evaluator** scores actors in the environment; **metrics** writes
//!   `metrics.jsonl`; the **augmented sink** writes `augmented.parquet`.
//!
//! Ticks are sent with `try_send` into a 2-slot channel: when the augmenter
//! is slower than the learner, ticks are dropped (counted as
//! `ticks_dropped`) rather than stalling the learner, so augmentation runs
//! as fast as the machine allows up to one batch per `augment_every` steps.
//!
//! Checkpoints (`[output] checkpoint_every`, and on Ctrl-C): the learner
//! sends a barrier behind its last tick (augmenter → store → augmented sink,
//! each adding its state after all earlier work) and behind its last
//! evaluation request (evaluator → metrics), waits for both, and writes the
//! checkpoint described in [`crate::pipeline::resume`]. `RunOptions::deterministic`
//! puts the stages in lock step: the sampler draws a batch only when the
//! learner asks (as it always does under the every-batch schedule), ticks are never dropped, the learner waits until each
//! augmented block is in the store, and every pool has one thread, so the
//! run is a function of the pipeline and the seed alone.
//!
//! Failure: every blocking send/receive polls a shared stop flag every
//! 20 ms ([`control`]). The first stage to fail records its error and raises
//! the flag; every other stage returns within one poll, [`run`] joins them
//! all and returns that error. Output files are written under temporary
//! names and renamed only when the whole run succeeded.
//!
//! Layout: [`run`] here is the wiring only (make the channels, build each
//! stage from the pipeline's config, spawn, supervise, join, commit the
//! outputs); each stage is a type in [`stages`], saying what it receives,
//! what it sends and what it does at a checkpoint barrier; the messages are
//! in [`messages`], the shared stop flag and counters in [`control`], the
//! checkpoint barrier in [`barrier`], and what a checkpoint holds and how a
//! run resumes in [`resume`] (folder format: [`checkpoint`]).

pub mod barrier;
pub mod checkpoint;
pub mod config;
pub mod control;
pub mod messages;
pub mod progress;
pub mod resume;
pub mod signal;
pub mod stages;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

use crossbeam_channel::bounded;
use serde::{Deserialize, Serialize};

use crate::augment::{Augmenter, Method};
use crate::data::io::{TempPath, TransitionReader, TransitionWriter, WriteOptions};
use crate::data::schema::{DatasetMeta, Transitions};
use crate::error::{Error, Result};
use crate::nn::MaskRng;
use crate::replay::{Batch, Normalizer};

use config::PipelineConfig;
use control::{spawn, Control};
use messages::{AugMsg, EvalMsg, MetricEvent, Tick};
use progress::Progress;
use resume::{PartInfo, Resumed};
use stages::learner::LearnerRestore;
use stages::store::StoreRestore;
use stages::{
    AugmentedSink, AugmenterStage, CheckpointCtx, Evaluator, LearnerReport, LearnerStage, MetricsSink, Sampler, SharedRng,
    SharedStore, SnapshotSlot, Source, StoreStage,
};

/// Options that are not part of the pipeline file.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Run folder (overrides `[output] dir`).
    pub out: Option<PathBuf>,
    /// Seed (overrides the file's `seed`).
    pub seed: Option<u64>,
    /// Threads of the learner's rayon pool.
    pub learner_threads: usize,
    /// Threads of the augmenter's rayon pool.
    pub augment_threads: usize,
    /// Draw a progress bar (or plain progress lines when stderr is not a terminal).
    pub progress: bool,
    /// Stop training after this many seconds of learning (the run then ends
    /// normally: final evaluation, checkpoint, outputs), whatever `steps` says.
    pub max_seconds: Option<f64>,
    /// Continue from the run folder's newest complete checkpoint (start at
    /// step 0 when it has none).
    pub resume: bool,
    /// Single-threaded, synchronous stages: the learner waits for each
    /// sampled batch and each augmentation, so a run (interrupted and
    /// resumed or not) is a pure function of the pipeline and the seed.
    pub deterministic: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        RunOptions {
            out: None,
            seed: None,
            learner_threads: 1,
            augment_threads: cpus.saturating_sub(1).max(1),
            progress: false,
            max_seconds: None,
            resume: false,
            deterministic: false,
        }
    }
}

/// One evaluation point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalPoint {
    pub step: u64,
    pub mean_return: f64,
    pub std_return: f64,
    pub normalized_score: Option<f64>,
}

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
    /// Bytes of the stored columns (DESIGN §3 schema with provenance) for the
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

/// Checks a pipeline without running it: every value, the dataset's schema
/// and metadata, and the environment. Returns the opened dataset's facts.
pub fn check(cfg: &PipelineConfig) -> Result<(DatasetMeta, crate::env::EnvSpec)> {
    cfg.validate()?;
    let reader = TransitionReader::open(&cfg.dataset.path)?;
    let meta = reader.meta().clone();
    let env_name = match (&cfg.dataset.env, meta.env.is_empty()) {
        (Some(e), _) => e.clone(),
        (None, false) => meta.env.clone(),
        (None, true) => {
            return Err(Error::config(format!(
                "dataset.env: not set, and {} has no `uada.env` metadata; expected an environment name",
                cfg.dataset.path.display()
            )))
        }
    };
    let env = crate::env::spec(&env_name, cfg.eval.python.as_deref())?;
    let (od, ad) = (reader.obs_dim(), reader.act_dim());
    if (od != 0 && od != env.obs_dim) || (ad != 0 && ad != env.act_dim) {
        return Err(Error::Dataset {
            path: cfg.dataset.path.clone(),
            message: format!(
                "obs/act widths {od}/{ad} do not match environment {env_name} ({}/{})",
                env.obs_dim, env.act_dim
            ),
        });
    }
    Ok((meta, env))
}

/// Runs a pipeline to completion, or until a signal stops it (see
/// [`signal`]): then a checkpoint is written, no output is committed and
/// the summary's `interrupted_at` is set.
///
/// Checkpoints (`[output] checkpoint_every`) and resume are described in
/// [`resume`].
pub fn run(cfg: &PipelineConfig, opts: &RunOptions) -> Result<RunSummary> {
    let started = Instant::now();
    let plan = Plan::new(cfg, opts)?;
    let (det, seed, run_dir) = (opts.deterministic, plan.seed, plan.run_dir.clone());
    let every_batch = cfg.augment.schedule == crate::augment::config::Schedule::EveryBatch && cfg.augment.method != Method::None;
    let resumed = plan.resumed.as_ref();
    let ctl = Arc::new(Control::resuming(resumed.map(|r| &r.state)));
    let store = SharedStore::default();
    let snapshot = SnapshotSlot::default();
    let sampler_rng = SharedRng::new(match resumed {
        Some(r) => MaskRng::from_state(r.state.sampler_rng),
        None => MaskRng::new(seed.wrapping_add(11)),
    });

    // `None` marks the end of the dataset: a source that hangs up without it failed.
    let (src_tx, src_rx) = bounded::<Option<Transitions>>(4);
    // Blocks the store has copied go back to the source for the next row groups.
    let (spare_tx, spare_rx) = bounded::<Transitions>(2);
    let (aug_tx, aug_rx) = bounded::<AugMsg>(4);
    let (sink_tx, sink_rx) = bounded::<AugMsg>(8);
    let (norm_sampler_tx, norm_sampler_rx) = bounded::<Normalizer>(1);
    let (norm_learner_tx, norm_learner_rx) = bounded::<Normalizer>(1);
    // Under the every-batch schedule each batch is drawn on request, after
    // the previous batch's augmented rows are in the store.
    let on_request = det || every_batch;
    let (batch_tx, batch_rx) = bounded::<Batch>(if on_request { 1 } else { 8 });
    let (tick_tx, tick_rx) = bounded::<Tick>(2);
    let (eval_tx, eval_rx) = bounded::<EvalMsg>(2);
    let (metric_tx, metric_rx) = bounded::<MetricEvent>(256);
    // Deterministic mode and the every-batch schedule: the learner asks for
    // each batch, and the store acknowledges each augmentation once it is
    // inserted.
    let (want_tx, want_rx) = bounded::<()>(1);
    let (ack_tx, ack_rx) = bounded::<()>(1);

    let path = cfg.dataset.path.clone();
    let mut handles = vec![
        spawn(&ctl, Source { path: path.clone(), batch_rows: cfg.dataset.batch_rows, tx: src_tx, spare: spare_rx })?,
        spawn(&ctl, StoreStage {
            store: store.clone(),
            path,
            capacity: cfg.store.augmented_capacity,
            run_dir: run_dir.clone(),
            restore: resumed.map(StoreRestore::from),
            acknowledge: det || every_batch,
            src_rx,
            spare_tx,
            aug_rx,
            sink_tx,
            norm_txs: vec![norm_sampler_tx, norm_learner_tx],
            ack_tx,
        })?,
        spawn(&ctl, Sampler {
            store: store.clone(),
            rng: sampler_rng.clone(),
            batch: cfg.learner.batch_size,
            fraction: cfg.store.augmented_fraction,
            on_request,
            keep_source: every_batch,
            norm_rx: norm_sampler_rx,
            want_rx,
            batch_tx,
        })?,
    ];
    let learner = spawn(&ctl, LearnerStage {
        cfg: cfg.learner.clone(),
        act_dim: plan.act_dim,
        max_action: plan.max_action,
        seed,
        eval_every: cfg.eval.every,
        augment_every: cfg.augment.augment_every,
        augmenting: cfg.augment.method != Method::None,
        every_batch,
        threads: if det { 1 } else { opts.learner_threads.max(1) },
        max_seconds: opts.max_seconds,
        checkpoint_every: cfg.output.checkpoint_every,
        save_path: run_dir.join("checkpoint.safetensors"),
        save_extra: plan.save_extra(),
        cx: plan.checkpoint_ctx(cfg, sampler_rng, snapshot.clone()),
        restore: resumed.map(LearnerRestore::from),
        deterministic: det,
        on_request,
        norm_rx: norm_learner_rx,
        batch_rx,
        want_tx,
        ack_rx,
        tick_tx,
        eval_tx,
        metric_tx: metric_tx.clone(),
    })?;
    let (augmenter, aug_rng) = augmenter_for(cfg, seed, resumed)?;
    handles.push(spawn(&ctl, AugmenterStage {
        augmenter,
        rng: aug_rng,
        store: store.clone(),
        snapshot,
        batch: cfg.augment.batch_size,
        // Under the every-batch schedule the learner idles while the
        // augmenter runs, so the augmenter takes its threads too.
        threads: if det {
            1
        } else if every_batch {
            opts.augment_threads.max(1) + opts.learner_threads.max(1)
        } else {
            opts.augment_threads.max(1)
        },
        tick_rx,
        aug_tx,
    })?);
    handles.push(spawn(&ctl, Evaluator {
        env_name: plan.env_name.clone(),
        python: cfg.eval.python.clone(),
        episodes: cfg.eval.episodes,
        seed: 1_000_000u64.wrapping_add(seed.wrapping_mul(1_000)),
        meta: plan.meta.clone(),
        eval_rx,
        metric_tx,
    })?);
    let metrics = spawn(&ctl, MetricsSink {
        path: run_dir.join("metrics.jsonl"),
        earlier: resumed.map(|r| r.metrics.clone()).unwrap_or_default(),
        metric_rx,
    })?;
    let sink = spawn(&ctl, AugmentedSink {
        run_dir: run_dir.clone(),
        meta: plan.augmented_meta(cfg),
        parts: resumed.map(|r| r.state.parts.clone()).unwrap_or_default(),
        sink_rx,
    })?;

    let running = Running { others: handles, learner, metrics, sink };
    let bar = opts.progress.then(|| Progress::new(cfg.learner.steps, started));
    let Finished { report, metrics, evals, parts, aug_meta } = running.supervise(&ctl, bar)?;
    if !report.interrupted {
        commit_outputs(cfg, &plan, metrics, &parts, &aug_meta)?;
    }
    let summary = summarize(cfg, &plan, &ctl, &store, &report, evals, started);
    if !report.interrupted {
        write_summary(&summary)?;
    }
    Ok(summary)
}

/// `summary.json` and `learning_curve.svg` of a finished run.
fn write_summary(summary: &RunSummary) -> Result<()> {
    let json = serde_json::to_vec_pretty(summary).map_err(|e| Error::Other(e.to_string()))?;
    crate::data::io::write_atomic(summary.run_dir.join("summary.json"), &json)?;
    let curve: Vec<(f64, Option<f64>, f64)> =
        summary.evals.iter().map(|p| (p.step as f64, p.normalized_score, p.mean_return)).collect();
    let label = format!("{} ({:?}, seed {})", summary.name, summary.method, summary.seed);
    crate::plot::write_learning_curve(&summary.run_dir.join("learning_curve.svg"), &summary.name, &label, &curve)
}

/// The spawned stages: the four whose outputs the run needs, and the rest.
struct Running {
    others: Vec<JoinHandle<Option<()>>>,
    learner: JoinHandle<Option<LearnerReport>>,
    metrics: JoinHandle<Option<(TempPath, Vec<EvalPoint>)>>,
    sink: JoinHandle<Option<(Vec<PartInfo>, DatasetMeta)>>,
}

/// What the stages hand back when every one of them finished.
struct Finished {
    report: LearnerReport,
    /// `metrics.jsonl` under its temporary name.
    metrics: TempPath,
    evals: Vec<EvalPoint>,
    parts: Vec<PartInfo>,
    aug_meta: DatasetMeta,
}

impl Running {
    /// Draws progress until every stage has finished or one failed (then
    /// every other stage stops within a poll), joins them all and returns
    /// their outputs or the first error.
    fn supervise(self, ctl: &Control, mut bar: Option<Progress>) -> Result<Finished> {
        let Running { others, learner, metrics, sink } = self;
        let running = || !(others.iter().all(|h| h.is_finished()) && learner.is_finished() && metrics.is_finished() && sink.is_finished());
        control::supervise(ctl, running, || bar.iter_mut().for_each(|b| b.update(ctl)));
        let mut all_ok = true;
        for h in others {
            all_ok &= h.join().ok().flatten().is_some();
        }
        let (report, metrics, sink) = (learner.join().ok().flatten(), metrics.join().ok().flatten(), sink.join().ok().flatten());
        if let Some(bar) = &bar {
            bar.finish();
        }
        if let Some((stage, e)) = ctl.take_error() {
            return Err(Error::Stage { stage, source: Box::new(e) });
        }
        match (report, metrics, sink, all_ok) {
            (Some(report), Some((metrics, evals)), Some((parts, aug_meta)), true) => Ok(Finished { report, metrics, evals, parts, aug_meta }),
            _ => Err(Error::Other("the pipeline stopped before finishing".into())),
        }
    }
}

/// What a run settles before any stage starts: the dataset and environment
/// checked, the run folder prepared, the checkpoint to resume from.
struct Plan {
    meta: DatasetMeta,
    env_name: String,
    seed: u64,
    run_dir: PathBuf,
    obs_dim: usize,
    act_dim: usize,
    max_action: f32,
    fingerprint: serde_json::Value,
    resumed: Option<Resumed>,
}

impl Plan {
    fn new(cfg: &PipelineConfig, opts: &RunOptions) -> Result<Plan> {
        let (meta, env) = check(cfg)?;
        let env_name = env.id.clone();
        let rows = TransitionReader::open(&cfg.dataset.path)?.total_rows();
        let seed = opts.seed.unwrap_or(cfg.seed);
        let run_dir = opts
            .out
            .clone()
            .or_else(|| cfg.output.dir.clone())
            .unwrap_or_else(|| Path::new("runs").join(cfg.name()));
        std::fs::create_dir_all(&run_dir).map_err(|e| Error::io(&run_dir, e))?;
        let (obs_dim, act_dim) = (env.obs_dim, env.act_dim);
        let max_action = env.max_action();
        let fingerprint = resume::fingerprint(cfg, seed, obs_dim, act_dim, rows);
        let resumed = resume::prepare_run_dir(&run_dir, opts.resume, &fingerprint, opts.progress)?;
        if let Some(r) = &resumed {
            if r.state.step >= cfg.learner.steps {
                return Err(Error::Checkpoint {
                    path: r.dir.clone(),
                    message: format!(
                        "is at step {}, and learner.steps is {}: nothing is left to run (raise learner.steps to train longer)",
                        r.state.step, cfg.learner.steps
                    ),
                });
            }
        }
        Ok(Plan { meta, env_name, seed, run_dir, obs_dim, act_dim, max_action, fingerprint, resumed })
    }

    /// What the learner needs to write checkpoints into the run folder.
    fn checkpoint_ctx(&self, cfg: &PipelineConfig, sampler_rng: SharedRng, snapshot: SnapshotSlot) -> CheckpointCtx {
        CheckpointCtx {
            run_dir: self.run_dir.clone(),
            keep: cfg.output.checkpoint_keep.max(1),
            write_augmented: cfg.output.write_augmented,
            fingerprint: self.fingerprint.clone(),
            sampler_rng,
            snapshot,
        }
    }

    /// Metadata saved with `checkpoint.safetensors`.
    fn save_extra(&self) -> Vec<(&'static str, String)> {
        let mut extra = vec![("env", self.env_name.clone()), ("dataset", self.meta.dataset.clone()), ("seed", self.seed.to_string())];
        let refs = [("ref_min_score", self.meta.ref_min_score), ("ref_max_score", self.meta.ref_max_score)];
        extra.extend(refs.into_iter().filter_map(|(k, v)| v.map(|v| (k, v.to_string()))));
        extra
    }

    /// Metadata of `augmented.parquet`.
    fn augmented_meta(&self, cfg: &PipelineConfig) -> DatasetMeta {
        let name = if self.meta.dataset.is_empty() { cfg.name() } else { &self.meta.dataset };
        DatasetMeta { dataset: format!("{name}-augmented"), ..self.meta.clone() }
    }
}

/// The augmenter and its sampling generator, at the checkpoint's state
/// when resuming.
fn augmenter_for(cfg: &PipelineConfig, seed: u64, resumed: Option<&Resumed>) -> Result<(Augmenter, MaskRng)> {
    let mut augmenter = Augmenter::new(cfg.augment.params(), seed.wrapping_add(23))?;
    let mut rng = MaskRng::new(seed.wrapping_add(37));
    if let Some(r) = resumed {
        augmenter.set_batches(r.state.augmenter_batches);
        augmenter.set_scale(r.state.augmenter_scale);
        rng = MaskRng::from_state(r.state.augmenter_rng);
    }
    Ok((augmenter, rng))
}

impl From<&Resumed> for StoreRestore {
    fn from(r: &Resumed) -> Self {
        StoreRestore {
            dir: r.dir.clone(),
            parts: r.state.parts.clone(),
            held: r.state.store_held,
            inserted: r.state.store_inserted,
            evicted: r.state.store_evicted,
        }
    }
}

impl From<&Resumed> for LearnerRestore {
    fn from(r: &Resumed) -> Self {
        LearnerRestore {
            dir: r.dir.clone(),
            agent: r.agent.clone(),
            snapshot: r.snapshot.clone(),
            step: r.state.step,
            snapshot_version: r.state.snapshot_version,
            window: r.state.window,
            extra_sums: r.state.extra_sums.clone(),
            learner_s: r.state.learner_s,
            wait_s: r.state.wait_s,
        }
    }
}

/// Everything succeeded: puts the outputs in place; the checkpoints and
/// replay parts of an unfinished run are no longer needed.
fn commit_outputs(cfg: &PipelineConfig, plan: &Plan, metrics: TempPath, parts: &[PartInfo], aug_meta: &DatasetMeta) -> Result<()> {
    let run_dir = &plan.run_dir;
    let (od, ad) = (plan.obs_dim, plan.act_dim);
    metrics.commit()?;
    let aug_path = run_dir.join("augmented.parquet");
    if cfg.output.write_augmented {
        if parts.is_empty() {
            let opts = WriteOptions { provenance: true, ..WriteOptions::default() };
            TransitionWriter::create(&aug_path, aug_meta, od, ad, opts)?.finish()?;
        } else {
            resume::merge_parts(run_dir, parts, &aug_path, aug_meta, od, ad)?;
        }
    }
    for dir in [resume::parts_dir(run_dir), run_dir.join("checkpoints")] {
        match std::fs::remove_dir_all(&dir) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(Error::io(&dir, e)),
        }
    }
    Ok(())
}

/// The run's summary from the stages' reports and the store's counters.
fn summarize(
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
    let best = evals
        .iter()
        .filter_map(|p| p.normalized_score)
        .fold(None, |b: Option<f64>, s| Some(b.map_or(s, |b| b.max(s))));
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
        store_column_bytes: Some(column_bytes),
        resumed_from: plan.resumed.as_ref().map(|r| r.state.step),
        interrupted_at: report.interrupted.then_some(report.steps),
        evals,
    }
}

/// The process's peak resident set size (`VmHWM` in `/proc/self/status`), where available.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}
