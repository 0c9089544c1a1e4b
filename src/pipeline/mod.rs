//! The dataflow pipeline: stages on their own threads joined by bounded
//! channels.
//!
//! ```text
//! source ──► store ◄────────────── augmenter ◄── ticks, snapshots ── learner
//!              │  └──► augmented sink                                  ▲  │
//!              └──► sampler ──► batches ──────────────────────────────┘  ├──► evaluator ──► metrics sink
//!                                                                         └──► metrics sink
//!
//! shared state (besides channels), writer ──► readers:
//!   SharedStore     store ──► sampler, augmenter
//!   SnapshotSlot    learner ──► augmenter, learner's checkpoints
//!   SharedRng       sampler ──► learner's checkpoints
//!   Control         counters: learner (steps, ticks_dropped, snapshots),
//!                   store (store_len, augmented) ──► progress bar, train lines, summary;
//!                   evaluator (score) ──► progress bar; augmenter (λ in force) ──► train lines, summary
//!   AugSums         store (Var, ε sums; WindowHists.uncertainty, .epsilon),
//!                   augmenter (WindowHists.delta, delta_hist) ──► learner's train line
//!                   (takes the window), summary (totals), checkpoints
//! ```
//!
//! - **source** streams record batches of the dataset to the store stage;
//! - **store** owns ingestion: it builds the [`ReplayStore`] when the
//!   originals are in (fitting the state normaliser), then inserts augmented
//!   records as they arrive and forwards them to the augmented sink;
//! - **sampler** draws learner minibatches from the store;
//! - **learner** updates the learner the file names, publishes a critic snapshot every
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
//! Layout: [`run`] here is the wiring only (make the channels, have
//! [`build`] build each stage from the file and the plan, spawn, supervise,
//! join); what a run settles before it starts and how its outputs are
//! committed is in [`plan`], its summary in [`summary`],
//! what the stages share besides channels in [`shared`], how they hand work
//! over in [`mode`]. Each stage is a type in [`stages`], saying what it
//! receives, what it sends and what it does at a checkpoint barrier; the
//! messages are in [`messages`], the shared stop flag and counters in
//! [`control`], the checkpoint barrier in [`barrier`], and what a checkpoint
//! holds and how a run resumes in [`resume`] (folder format: [`checkpoint`]).

pub mod barrier;
pub mod build;
pub mod checkpoint;
pub mod config;
pub mod control;
pub mod folder;
pub mod messages;
pub mod mode;
pub mod parts;
pub mod plan;
pub mod progress;
pub mod resume;
pub mod shared;
pub mod signal;
pub mod stages;
pub mod summary;
pub mod tensorboard;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

use crossbeam_channel::bounded;

use crate::data::schema::{DatasetMeta, Transitions};
use crate::error::{Error, Result};
use crate::nn::MaskRng;
use crate::replay::{Batch, Normalizer};

use config::PipelineConfig;
use control::{spawn, Control};
use messages::{AugMsg, EvalMsg, MetricEvent, Tick};
use plan::Plan;
use progress::Progress;
use resume::PartInfo;
use shared::{SharedRng, SharedStore, SnapshotSlot};
use stages::augmenter::AugmenterEnds;
use stages::learner::LearnerEnds;
use stages::sampler::SamplerEnds;
use stages::source::SourceEnds;
use stages::store::StoreEnds;
use stages::LearnerReport;
use summary::Finished;

pub use plan::{check, RunOptions};
pub use summary::{peak_rss_bytes, EvalPoint, RunSummary};

/// Runs a pipeline to completion, or until a signal stops it (see
/// [`signal`]): then a checkpoint is written, no output is committed and
/// the summary's `interrupted_at` is set.
///
/// Checkpoints (`[output] checkpoint_every`) and resume are described in
/// [`resume`].
pub fn run(cfg: &PipelineConfig, opts: &RunOptions) -> Result<RunSummary> {
    let started = Instant::now();
    if opts.resume {
        let dir = plan::run_dir(cfg, opts);
        if let Some(done) = folder::finished_run(&dir).and_then(|v| serde_json::from_value::<RunSummary>(v).ok()) {
            if done.steps < cfg.learner.steps {
                return Err(Error::config(format!(
                    "{}: holds a finished run of {} steps, and learner.steps is {}: a finished run keeps no checkpoint to \
                     continue from; run without --resume and with --overwrite to train anew (its files are moved aside)",
                    dir.display(),
                    done.steps,
                    cfg.learner.steps
                )));
            }
            eprintln!("{}: the run is finished ({} steps); nothing to resume, nothing changed", dir.display(), done.steps);
            return Ok(done);
        }
    }
    let plan = Plan::new(cfg, opts)?;
    let seed = plan.seed;
    let mode = plan.mode;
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
    // Drawn on request (lock step, every batch): one batch at a time.
    let (batch_tx, batch_rx) = bounded::<Batch>(if mode.on_request() { 1 } else { 8 });
    let (tick_tx, tick_rx) = bounded::<Tick>(2);
    let (eval_tx, eval_rx) = bounded::<EvalMsg>(2);
    let (metric_tx, metric_rx) = bounded::<MetricEvent>(256);
    // The learner's requests for batches and the store's acknowledgements.
    let (want_tx, want_rx) = bounded::<()>(1);
    let (ack_tx, ack_rx) = bounded::<()>(1);

    let mut handles = vec![
        spawn(&ctl, plan.source(cfg, SourceEnds { tx: src_tx, spare: spare_rx }))?,
        spawn(
            &ctl,
            plan.store(
                cfg,
                &store,
                StoreEnds { src_rx, spare_tx, aug_rx, sink_tx, norm_txs: vec![norm_sampler_tx, norm_learner_tx], ack_tx },
            ),
        )?,
        spawn(&ctl, plan.sampler(cfg, &store, &sampler_rng, SamplerEnds { norm_rx: norm_sampler_rx, want_rx, batch_tx }))?,
    ];
    let cx = plan.checkpoint_ctx(cfg, sampler_rng, snapshot.clone());
    let ends = LearnerEnds { norm_rx: norm_learner_rx, batch_rx, want_tx, ack_rx, tick_tx, eval_tx, metric_tx: metric_tx.clone() };
    let learner = spawn(&ctl, plan.learner(cfg, opts, cx, ends))?;
    handles.push(spawn(&ctl, plan.augmenter(cfg, &store, &snapshot, AugmenterEnds { tick_rx, aug_tx })?)?);
    handles.push(spawn(&ctl, plan.evaluator(cfg, eval_rx, metric_tx))?);
    let metrics = spawn(&ctl, plan.metrics_sink(cfg, metric_rx))?;
    let sink = spawn(&ctl, plan.augmented_sink(cfg, sink_rx))?;

    let running = Running { others: handles, learner, metrics, sink };
    let bar = opts.progress.then(|| Progress::new(cfg.learner.steps, started));
    let finished = running.supervise(&ctl, bar, opts.steps.as_deref())?;
    summary::finish(cfg, &plan, &ctl, &store, finished, started)
}

/// The spawned stages: the four whose outputs the run needs, and the rest.
struct Running {
    others: Vec<JoinHandle<Option<()>>>,
    learner: JoinHandle<Option<LearnerReport>>,
    metrics: JoinHandle<Option<<stages::MetricsSink as control::Stage>::Output>>,
    sink: JoinHandle<Option<(Vec<PartInfo>, DatasetMeta)>>,
}

impl Running {
    /// Draws progress until every stage has finished or one failed (then
    /// every other stage stops within a poll), joins them all and returns
    /// their outputs or the first error.
    /// `steps` is kept at the learner's step.
    fn supervise(self, ctl: &Control, mut bar: Option<Progress>, steps: Option<&AtomicU64>) -> Result<Finished> {
        let Running { others, learner, metrics, sink } = self;
        let running = || !(others.iter().all(|h| h.is_finished()) && learner.is_finished() && metrics.is_finished() && sink.is_finished());
        control::supervise(ctl, running, || {
            if let Some(s) = steps {
                s.store(ctl.steps.load(Ordering::Relaxed), Ordering::Relaxed);
            }
            bar.iter_mut().for_each(|b| b.update(ctl));
        });
        let mut all_ok = true;
        for h in others {
            all_ok &= h.join().ok().flatten().is_some();
        }
        let (report, metrics, sink) = (learner.join().ok().flatten(), metrics.join().ok().flatten(), sink.join().ok().flatten());
        if let Some(bar) = &bar {
            bar.finish();
        }
        if let Some((stage, e)) = ctl.take_error() {
            return Err(Error::Stage { stage, cause: Box::new(e) });
        }
        match (report, metrics, sink, all_ok) {
            (Some(report), Some((metrics, evals, tensorboard)), Some((parts, aug_meta)), true) => {
                Ok(Finished { report, metrics, evals, tensorboard, parts, aug_meta })
            }
            _ => Err(Error::Other("the pipeline stopped before finishing".into())),
        }
    }
}
