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
//! checkpoint described in [`crate::resume`]. `RunOptions::deterministic`
//! puts the stages in lock step: the sampler draws a batch only when the
//! learner asks, ticks are never dropped, the learner waits until each
//! augmented block is in the store, and every pool has one thread, so the
//! run is a function of the pipeline and the seed alone.
//!
//! Failure: every blocking send/receive polls a shared stop flag every
//! 20 ms. The first stage to fail records its error and raises the flag;
//! every other stage returns within one poll, [`run`] joins them all and
//! returns that error. Output files are written under temporary names and
//! renamed only when the whole run succeeded.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, Receiver, RecvTimeoutError, SendTimeoutError, Sender, TrySendError};
use crate::checkpoint;
use serde::{Deserialize, Serialize};

use crate::augment::{Augmenter, CriticSnapshot, Method};
use crate::config::PipelineConfig;
use crate::error::{Error, Result};
use crate::eval;
use crate::io::{TempPath, TransitionReader, TransitionWriter, WriteOptions};
use crate::learner::{Agent, Policy};
use crate::nn::MaskRng;
use crate::resume::{self, AugSums, PartInfo, Resumed, RunState};
use crate::schema::{DatasetMeta, Transitions};
use crate::store::{Batch, Normalizer, ReplayStore};

const POLL: Duration = Duration::from_millis(20);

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
    pub snapshots: u64,
    pub mean_uncertainty: Option<f64>,
    pub mean_epsilon: Option<f64>,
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

/// Why a stage stopped without finishing its work.
enum Halt {
    /// Another stage failed or a peer hung up; not this stage's error.
    Stopped,
    Failed(Error),
}

impl From<Error> for Halt {
    fn from(e: Error) -> Self {
        Halt::Failed(e)
    }
}

type StageResult<T> = std::result::Result<T, Halt>;

type AugStats = AugSums;

/// State shared by every stage.
#[derive(Default)]
struct Control {
    stop: AtomicBool,
    error: Mutex<Option<(String, Error)>>,
    failed_at: Mutex<Option<Instant>>,
    steps: AtomicU64,
    store_len: AtomicU64,
    augmented: AtomicU64,
    ticks_dropped: AtomicU64,
    snapshots: AtomicU64,
    last_score_bits: AtomicU64,
    has_score: AtomicBool,
    aug_stats: Mutex<AugStats>,
}

impl Control {
    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    fn fail(&self, stage: &str, e: Error) {
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some((stage.to_string(), e));
            *self.failed_at.lock().unwrap_or_else(|p| p.into_inner()) = Some(Instant::now());
        }
        self.stop.store(true, Ordering::SeqCst);
    }

    fn send<T>(&self, tx: &Sender<T>, mut v: T) -> StageResult<()> {
        loop {
            if self.stopped() {
                return Err(Halt::Stopped);
            }
            match tx.send_timeout(v, POLL) {
                Ok(()) => return Ok(()),
                Err(SendTimeoutError::Timeout(back)) => v = back,
                Err(SendTimeoutError::Disconnected(_)) => return Err(Halt::Stopped),
            }
        }
    }

    /// `Ok(None)` when every sender is gone (normal end of stream).
    fn recv<T>(&self, rx: &Receiver<T>) -> StageResult<Option<T>> {
        loop {
            if self.stopped() {
                return Err(Halt::Stopped);
            }
            match rx.recv_timeout(POLL) {
                Ok(v) => return Ok(Some(v)),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return Ok(None),
            }
        }
    }
}

fn spawn_stage<T: Send + 'static>(
    ctl: &Arc<Control>,
    name: &'static str,
    f: impl FnOnce(&Control) -> StageResult<T> + Send + 'static,
) -> Result<JoinHandle<Option<T>>> {
    let ctl = ctl.clone();
    std::thread::Builder::new()
        .name(format!("uada-{name}"))
        .spawn(move || {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(&ctl)));
            match r {
                Ok(Ok(v)) => Some(v),
                Ok(Err(Halt::Stopped)) => None,
                Ok(Err(Halt::Failed(e))) => {
                    ctl.fail(name, e);
                    None
                }
                Err(panic) => {
                    let msg = crate::error::panic_message(panic.as_ref());
                    ctl.fail(name, Error::Other(format!("internal error (panic): {msg}")));
                    None
                }
            }
        })
        .map_err(|e| Error::Other(format!("cannot start stage {name}: {e}")))
}

enum MetricEvent {
    Train(serde_json::Value),
    Eval(EvalPoint),
    /// Reply with every line written so far.
    Barrier(Sender<String>),
}

/// What a checkpoint barrier collects as it passes augmenter → store → sink.
#[derive(Default)]
struct Cut {
    aug_rng: [u64; 4],
    aug_batches: u64,
    inserted: u64,
    evicted: u64,
    held: u64,
    augmented: u64,
    sums: AugSums,
    parts: Vec<PartInfo>,
}

/// A checkpoint barrier: it travels behind every earlier message of its
/// channel, so each stage's state is recorded after all work sent before it.
struct Barrier {
    cut: Cut,
    reply: Sender<Cut>,
}

enum Tick {
    Augment,
    Barrier(Box<Barrier>),
}

enum AugMsg {
    Block(Transitions),
    /// A tick that found no snapshot (acknowledged in deterministic mode).
    Skipped,
    Barrier(Box<Barrier>),
}

enum EvalMsg {
    Eval(EvalRequest),
    Barrier(Sender<String>),
}

struct EvalRequest {
    step: u64,
    policy: Policy,
    normalizer: Normalizer,
}

struct LearnerReport {
    steps: u64,
    learner_s: f64,
    wait_s: f64,
    interrupted: bool,
}

/// Checks a pipeline without running it: every value, the dataset's schema
/// and metadata, and the environment. Returns the opened dataset's facts.
pub fn check(cfg: &PipelineConfig) -> Result<(DatasetMeta, usize, usize, String)> {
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
    let env = crate::env::make(&env_name)?;
    let (od, ad) = (reader.obs_dim(), reader.act_dim());
    if (od != 0 && od != env.obs_dim()) || (ad != 0 && ad != env.act_dim()) {
        return Err(Error::Dataset {
            path: cfg.dataset.path.clone(),
            message: format!(
                "obs/act widths {od}/{ad} do not match environment {env_name} ({}/{})",
                env.obs_dim(),
                env.act_dim()
            ),
        });
    }
    Ok((meta, od, ad, env_name))
}

/// Prepares the run folder: picks the checkpoint to resume from, or makes
/// sure a fresh run does not silently discard an unfinished one.
fn prepare_run_dir(run_dir: &Path, resume_requested: bool, fingerprint: &serde_json::Value, verbose: bool) -> Result<Option<Resumed>> {
    let ckpt_root = run_dir.join("checkpoints");
    if resume_requested {
        match resume::load(run_dir, fingerprint)? {
            Some(r) => {
                for s in &r.skipped {
                    eprintln!("passed over checkpoint {s}");
                }
                eprintln!("resuming from {} (step {})", r.dir.display(), r.state.step);
                resume::clean_parts(run_dir, &r.state.parts)?;
                return Ok(Some(r));
            }
            None => {
                if checkpoint::any(run_dir)? {
                    // damaged checkpoints are worth a word even when quiet
                    eprintln!(
                        "no complete checkpoint under {} (every folder there is incomplete or damaged); starting at step 0",
                        ckpt_root.display()
                    );
                } else if verbose {
                    eprintln!("no checkpoint in {}; starting at step 0", run_dir.display());
                }
                if ckpt_root.exists() {
                    std::fs::remove_dir_all(&ckpt_root).map_err(|e| Error::io(&ckpt_root, e))?;
                }
            }
        }
    } else if checkpoint::any(run_dir)? {
        return Err(Error::Checkpoint {
            path: ckpt_root,
            message: "holds checkpoints of an unfinished run; pass --resume to continue it, or remove this folder to start over".into(),
        });
    }
    resume::clean_parts(run_dir, &[])?;
    Ok(None)
}

/// Everything the learner needs to write a checkpoint.
struct CheckpointCtx {
    run_dir: PathBuf,
    keep: usize,
    write_augmented: bool,
    fingerprint: serde_json::Value,
    sampler_rng: Arc<Mutex<MaskRng>>,
    snapshot: Arc<Mutex<Option<Arc<CriticSnapshot>>>>,
}

/// The learner's progress that a checkpoint saves besides the agent.
struct LearnerProgress<'a> {
    step: u64,
    version: u64,
    window: (f64, f64, u64, f64),
    extra_sums: &'a [(String, f64)],
    learner_s: f64,
    wait_s: f64,
}

/// Sends a barrier through augmenter → store → sink and evaluator →
/// metrics, waits until both come back, then writes the checkpoint.
fn write_run_checkpoint(
    ctl: &Control,
    cx: &CheckpointCtx,
    tick_tx: &Sender<Tick>,
    eval_tx: &Sender<EvalMsg>,
    agent: &Agent,
    p: LearnerProgress<'_>,
) -> StageResult<PathBuf> {
    let (cut_tx, cut_rx) = bounded::<Cut>(1);
    ctl.send(
        tick_tx,
        Tick::Barrier(Box::new(Barrier {
            cut: Cut::default(),
            reply: cut_tx,
        })),
    )?;
    let (m_tx, m_rx) = bounded::<String>(1);
    ctl.send(eval_tx, EvalMsg::Barrier(m_tx))?;
    let cut = ctl.recv(&cut_rx)?.ok_or(Halt::Stopped)?;
    let metrics = ctl.recv(&m_rx)?.ok_or(Halt::Stopped)?;
    let state = RunState {
        step: p.step,
        snapshot_version: p.version,
        sampler_rng: cx.sampler_rng.lock().unwrap_or_else(|e| e.into_inner()).state(),
        augmenter_rng: cut.aug_rng,
        augmenter_batches: cut.aug_batches,
        store_inserted: cut.inserted,
        store_evicted: cut.evicted,
        store_held: cut.held,
        augmented: cut.augmented,
        parts: cut.parts,
        aug_sums: cut.sums,
        ticks_dropped: ctl.ticks_dropped.load(Ordering::Relaxed),
        learner_s: p.learner_s,
        wait_s: p.wait_s,
        window: p.window,
        extra_sums: p.extra_sums.to_vec(),
    };
    let state_json = serde_json::to_vec_pretty(&state).map_err(|e| Error::Other(e.to_string()))?;
    let pipeline_json = serde_json::to_vec_pretty(&cx.fingerprint).map_err(|e| Error::Other(e.to_string()))?;
    let agent_bytes = agent.state_bytes()?;
    let snap = cx.snapshot.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let snap_bytes = match snap {
        Some(s) if p.version > 0 => Some(s.to_bytes()?),
        _ => None,
    };
    let mut files: Vec<(&str, &[u8])> = vec![
        ("agent.safetensors", &agent_bytes),
        ("state.json", &state_json),
        ("metrics.jsonl", metrics.as_bytes()),
        ("pipeline.json", &pipeline_json),
    ];
    if let Some(b) = &snap_bytes {
        files.push(("snapshot.safetensors", b));
    }
    let mut meta = std::collections::BTreeMap::new();
    meta.insert("learner".to_string(), agent.name().to_string());
    meta.insert("snapshot_version".to_string(), p.version.to_string());
    let dir = checkpoint::write(&cx.run_dir, p.step, &files, meta, cx.keep)?;
    if !cx.write_augmented {
        resume::prune_parts(&cx.run_dir)?;
    }
    Ok(dir)
}

/// Runs a pipeline to completion, or until a signal stops it (see
/// [`crate::signal`]): then a checkpoint is written, no output is
/// committed and the summary's `interrupted_at` is set.
///
/// Checkpoints (`[output] checkpoint_every`) and resume are described in
/// [`crate::resume`].
pub fn run(cfg: &PipelineConfig, opts: &RunOptions) -> Result<RunSummary> {
    let started = Instant::now();
    let (meta, _, _, env_name) = check(cfg)?;
    let rows = TransitionReader::open(&cfg.dataset.path)?.total_rows();
    let seed = opts.seed.unwrap_or(cfg.seed);
    let run_dir = opts
        .out
        .clone()
        .or_else(|| cfg.output.dir.clone())
        .unwrap_or_else(|| Path::new("runs").join(cfg.name()));
    std::fs::create_dir_all(&run_dir).map_err(|e| Error::io(&run_dir, e))?;
    let env = crate::env::make(&env_name)?;
    let (od, ad) = (env.obs_dim(), env.act_dim());
    let (low, high) = env.action_bounds();
    let max_action = low
        .iter()
        .chain(&high)
        .map(|v| v.abs())
        .fold(0.0f32, f32::max);
    let det = opts.deterministic;
    let fingerprint = resume::fingerprint(cfg, seed, od, ad, rows);
    let resumed = prepare_run_dir(&run_dir, opts.resume, &fingerprint, opts.progress)?;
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
    let resumed_from = resumed.as_ref().map(|r| r.state.step);

    let ctl = Arc::new(Control::default());
    if let Some(r) = &resumed {
        let st = &r.state;
        ctl.steps.store(st.step, Ordering::Relaxed);
        ctl.augmented.store(st.augmented, Ordering::Relaxed);
        ctl.ticks_dropped.store(st.ticks_dropped, Ordering::Relaxed);
        ctl.snapshots.store(st.snapshot_version, Ordering::Relaxed);
        *ctl.aug_stats.lock().unwrap_or_else(|p| p.into_inner()) = st.aug_sums;
    }
    let store: Arc<RwLock<Option<ReplayStore>>> = Arc::new(RwLock::new(None));
    let snapshot: Arc<Mutex<Option<Arc<CriticSnapshot>>>> = Arc::new(Mutex::new(None));
    let sampler_rng = Arc::new(Mutex::new(match &resumed {
        Some(r) => MaskRng::from_state(r.state.sampler_rng),
        None => MaskRng::new(seed.wrapping_add(11)),
    }));

    // `None` marks the end of the dataset: a source that hangs up without it failed.
    let (src_tx, src_rx) = bounded::<Option<Transitions>>(4);
    // Blocks the store has copied go back to the source for the next row
    // groups, so loading does not allocate memory per row group.
    let (spare_tx, spare_rx) = bounded::<Transitions>(2);
    let (aug_tx, aug_rx) = bounded::<AugMsg>(4);
    let (sink_tx, sink_rx) = bounded::<AugMsg>(8);
    let (norm_sampler_tx, norm_sampler_rx) = bounded::<Normalizer>(1);
    let (norm_learner_tx, norm_learner_rx) = bounded::<Normalizer>(1);
    let (batch_tx, batch_rx) = bounded::<Batch>(if det { 1 } else { 8 });
    let (tick_tx, tick_rx) = bounded::<Tick>(2);
    let (eval_tx, eval_rx) = bounded::<EvalMsg>(2);
    let (metric_tx, metric_rx) = bounded::<MetricEvent>(256);
    // Deterministic mode only: the learner asks for each batch, and the
    // store acknowledges each augmentation once it is inserted.
    let (want_tx, want_rx) = bounded::<()>(1);
    let (ack_tx, ack_rx) = bounded::<()>(1);

    let mut handles: Vec<(&'static str, JoinHandle<Option<()>>)> = Vec::new();

    // source
    {
        let path = cfg.dataset.path.clone();
        let rows = cfg.dataset.batch_rows;
        handles.push((
            "source",
            spawn_stage(&ctl, "source", move |ctl| {
                // Row groups decode in parallel on all cores: nothing else
                // computes until the store holds the originals.
                let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .thread_name(|i| format!("uada-source-{i}"))
                    .build()
                    .map_err(|e| Error::Other(format!("source thread pool: {e}")))?;
                let mut halted = None;
                let r = pool.install(|| {
                    let spare = || spare_rx.try_recv().ok();
                    crate::io::for_each_block_recycling(&path, rows, threads, spare, |block| match ctl.send(&src_tx, Some(block)) {
                        Ok(()) => Ok(()),
                        Err(h) => {
                            halted = Some(h);
                            Err(Error::Other("stopped".into()))
                        }
                    })
                });
                if let Some(h) = halted {
                    return Err(h);
                }
                r?;
                ctl.send(&src_tx, None)?;
                Ok(())
            })?,
        ));
    }

    // store
    {
        let store = store.clone();
        let path = cfg.dataset.path.clone();
        let capacity = cfg.store.augmented_capacity;
        let restore = resumed.as_ref().map(|r| {
            (
                r.dir.clone(),
                r.state.parts.clone(),
                r.state.store_held,
                r.state.store_inserted,
                r.state.store_evicted,
            )
        });
        let run_dir = run_dir.clone();
        handles.push((
            "store",
            spawn_stage(&ctl, "store", move |ctl| {
                // The file's row count sizes the originals once, so loading
                // never reallocates (peak memory stays at the data's size).
                let total = TransitionReader::open(&path).map(|r| r.total_rows() as usize).unwrap_or(0);
                let mut originals: Option<Transitions> = None;
                loop {
                    match ctl.recv(&src_rx)? {
                        Some(Some(block)) => match &mut originals {
                            None => {
                                let mut o = Transitions::with_capacity(block.obs_dim, block.act_dim, total.max(block.len()));
                                o.extend(&block);
                                originals = Some(o);
                                let _ = spare_tx.try_send(block);
                            }
                            Some(o) => {
                                o.extend(&block);
                                let _ = spare_tx.try_send(block);
                            }
                        },
                        Some(None) => break,
                        // the source hung up without finishing: it failed
                        None => return Err(Halt::Stopped),
                    }
                }
                let originals = match originals {
                    Some(o) if !o.is_empty() => o,
                    _ => {
                        return Err(Halt::Failed(Error::Dataset {
                            path: path.clone(),
                            message: "the dataset is empty; expected at least one transition".into(),
                        }))
                    }
                };
                let norm = Normalizer::fit(&originals);
                let cap = capacity.unwrap_or(originals.len());
                let (od, ad) = (originals.obs_dim, originals.act_dim);
                let mut s = ReplayStore::new(originals, cap);
                if let Some((dir, parts, held, inserted, evicted)) = &restore {
                    let records = resume::read_tail(&run_dir, parts, *held, od, ad)?;
                    s.restore_augmented(&records, *inserted, *evicted)
                        .map_err(|message| Error::Checkpoint { path: dir.clone(), message })?;
                }
                ctl.store_len.store(s.len() as u64, Ordering::Relaxed);
                *store.write().unwrap_or_else(|p| p.into_inner()) = Some(s);
                ctl.send(&norm_sampler_tx, norm.clone())?;
                ctl.send(&norm_learner_tx, norm)?;
                drop((norm_sampler_tx, norm_learner_tx));
                while let Some(msg) = ctl.recv(&aug_rx)? {
                    match msg {
                        AugMsg::Block(block) => {
                            {
                                let mut guard = store.write().unwrap_or_else(|p| p.into_inner());
                                let s = guard.as_mut().expect("store built before augmentation");
                                s.insert_augmented(&block);
                                ctl.store_len.store(s.len() as u64, Ordering::Relaxed);
                            }
                            ctl.augmented.fetch_add(block.len() as u64, Ordering::Relaxed);
                            {
                                let mut st = ctl.aug_stats.lock().unwrap_or_else(|p| p.into_inner());
                                let e: f64 = block.epsilon.iter().map(|&v| v as f64).sum();
                                let u: f64 = block.uncertainty.iter().map(|&v| v as f64).sum();
                                st.window_eps += e;
                                st.window_var += u;
                                st.window_n += block.len() as u64;
                                st.total_eps += e;
                                st.total_var += u;
                                st.total_n += block.len() as u64;
                            }
                            ctl.send(&sink_tx, AugMsg::Block(block))?;
                            if det {
                                ctl.send(&ack_tx, ())?;
                            }
                        }
                        AugMsg::Skipped => {
                            if det {
                                ctl.send(&ack_tx, ())?;
                            }
                        }
                        AugMsg::Barrier(mut b) => {
                            {
                                let guard = store.read().unwrap_or_else(|p| p.into_inner());
                                let s = guard.as_ref().expect("store built before a checkpoint");
                                b.cut.inserted = s.inserted();
                                b.cut.evicted = s.evicted();
                                b.cut.held = s.augmented_len() as u64;
                            }
                            b.cut.augmented = ctl.augmented.load(Ordering::Relaxed);
                            b.cut.sums = *ctl.aug_stats.lock().unwrap_or_else(|p| p.into_inner());
                            ctl.send(&sink_tx, AugMsg::Barrier(b))?;
                        }
                    }
                }
                Ok(())
            })?,
        ));
    }

    // sampler
    {
        let store = store.clone();
        let batch = cfg.learner.batch_size;
        let fraction = cfg.store.augmented_fraction;
        let rng = sampler_rng.clone();
        handles.push((
            "sampler",
            spawn_stage(&ctl, "sampler", move |ctl| {
                let Some(norm) = ctl.recv(&norm_sampler_rx)? else {
                    return Err(Halt::Stopped);
                };
                let mut buf = Transitions::default();
                let mut ids = Vec::new();
                loop {
                    if det && ctl.recv(&want_rx)?.is_none() {
                        // the learner finished and hung up
                        return Ok(());
                    }
                    {
                        let guard = store.read().unwrap_or_else(|p| p.into_inner());
                        let s = guard.as_ref().expect("store built before sampling");
                        let mut rng = rng.lock().unwrap_or_else(|p| p.into_inner());
                        s.sample_into(batch, &mut rng, fraction, &mut buf, &mut ids);
                    }
                    let b = Batch::from_transitions(&buf, &norm);
                    match ctl.send(&batch_tx, b) {
                        Ok(()) => {}
                        // the learner finished and hung up
                        Err(Halt::Stopped) if !ctl.stopped() => return Ok(()),
                        Err(h) => return Err(h),
                    }
                }
            })?,
        ));
    }

    // learner
    let learner_handle = {
        let lc = cfg.learner.clone();
        let eval_every = cfg.eval.every;
        let augment_every = cfg.augment.augment_every;
        let augmenting = cfg.augment.method != Method::None;
        let ckpt_path = run_dir.join("checkpoint.safetensors");
        let threads = if det { 1 } else { opts.learner_threads.max(1) };
        let max_seconds = opts.max_seconds;
        let dataset_name = meta.dataset.clone();
        let refs: Vec<(&'static str, String)> = [
            ("ref_min_score", meta.ref_min_score),
            ("ref_max_score", meta.ref_max_score),
        ]
        .into_iter()
        .filter_map(|(k, v)| v.map(|v| (k, v.to_string())))
        .collect();
        let env_for_ckpt = env_name.clone();
        let learner_metric_tx = metric_tx.clone();
        let ck_every = cfg.output.checkpoint_every;
        let cx = CheckpointCtx {
            run_dir: run_dir.clone(),
            keep: cfg.output.checkpoint_keep.max(1),
            write_augmented: cfg.output.write_augmented,
            fingerprint: fingerprint.clone(),
            sampler_rng: sampler_rng.clone(),
            snapshot: snapshot.clone(),
        };
        let restore = resumed.as_ref().map(|r| {
            (
                r.dir.clone(),
                r.agent.clone(),
                r.snapshot.clone(),
                r.state.step,
                r.state.snapshot_version,
                r.state.window,
                r.state.extra_sums.clone(),
                r.state.learner_s,
                r.state.wait_s,
            )
        });
        spawn_stage(&ctl, "learner", move |ctl| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .thread_name(|i| format!("uada-learner-{i}"))
                .build()
                .map_err(|e| Error::Other(format!("learner thread pool: {e}")))?;
            let Some(norm) = ctl.recv(&norm_learner_rx)? else {
                return Err(Halt::Stopped);
            };
            let od = norm.mean.len();
            let mut agent = Agent::new(&lc, od, ad, max_action, seed);
            let mut extra_sums: Vec<(String, f64)> = Vec::new();
            let mut version = 0u64;
            let mut window = (0.0f64, 0.0f64, 0u64, 0.0f64); // critic, actor, actor updates, q
            let mut first_step = 1u64;
            let (mut learner_s0, mut wait_s0) = (0.0, 0.0);
            if let Some((dir, agent_bytes, snap_bytes, step, v, w, sums, ls, ws)) = restore {
                agent.restore_state(&agent_bytes, &dir.join("agent.safetensors"))?;
                if let Some(bytes) = snap_bytes {
                    let snap = CriticSnapshot::from_bytes(agent.snapshot(0, norm.clone()), &bytes, &dir.join("snapshot.safetensors"))?;
                    *snapshot_slot(&cx.snapshot) = Some(Arc::new(snap));
                }
                first_step = step + 1;
                version = v;
                window = w;
                extra_sums = sums;
                learner_s0 = ls;
                wait_s0 = ws;
            }
            let mut wait = Duration::ZERO;
            let t0 = Instant::now();
            let mut last_log = Instant::now();
            let mut steps_done = first_step - 1;
            let mut interrupted = false;
            for step in first_step..=lc.steps {
                let w0 = Instant::now();
                if det {
                    ctl.send(&want_tx, ())?;
                }
                let Some(b) = ctl.recv(&batch_rx)? else {
                    return Err(Halt::Stopped);
                };
                wait += w0.elapsed();
                let stats = pool.install(|| agent.update(&b));
                window.0 += stats.critic_loss;
                window.3 += stats.q_mean;
                if let Some(a) = stats.actor_loss {
                    window.1 += a;
                    window.2 += 1;
                }
                for (k, v) in &stats.extra {
                    match extra_sums.iter_mut().find(|(name, _)| name == k) {
                        Some(e) => e.1 += v,
                        None => extra_sums.push((k.to_string(), *v)),
                    }
                }
                ctl.steps.store(step, Ordering::Relaxed);
                if augmenting && step % lc.snapshot_every == 0 {
                    version += 1;
                    let snap = Arc::new(pool.install(|| agent.snapshot(version, norm.clone())));
                    *snapshot_slot(&cx.snapshot) = Some(snap);
                    ctl.snapshots.store(version, Ordering::Relaxed);
                }
                if augmenting && version > 0 && step % augment_every == 0 {
                    if det {
                        // Synchronous: the augmentation is in the store before the next batch is drawn.
                        ctl.send(&tick_tx, Tick::Augment)?;
                        ctl.recv(&ack_rx)?.ok_or(Halt::Stopped)?;
                    } else {
                        match tick_tx.try_send(Tick::Augment) {
                            Ok(()) => {}
                            Err(TrySendError::Full(_)) => {
                                ctl.ticks_dropped.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(TrySendError::Disconnected(_)) => return Err(Halt::Stopped),
                        }
                    }
                }
                if step % lc.log_every == 0 {
                    let k = lc.log_every as f64;
                    let (mu, me) = {
                        let mut st = ctl.aug_stats.lock().unwrap_or_else(|p| p.into_inner());
                        let r = if st.window_n > 0 {
                            (
                                Some(st.window_var / st.window_n as f64),
                                Some(st.window_eps / st.window_n as f64),
                            )
                        } else {
                            (None, None)
                        };
                        st.window_eps = 0.0;
                        st.window_var = 0.0;
                        st.window_n = 0;
                        r
                    };
                    let dt = last_log.elapsed().as_secs_f64().max(1e-9);
                    last_log = Instant::now();
                    let mut line = serde_json::json!({
                        "kind": "train",
                        "step": step,
                        "critic_loss": window.0 / k,
                        "actor_loss": if window.2 > 0 { Some(window.1 / window.2 as f64) } else { None },
                        "q_mean": window.3 / k,
                        "mean_uncertainty": mu,
                        "mean_epsilon": me,
                        "store_size": ctl.store_len.load(Ordering::Relaxed),
                        "augmented_total": ctl.augmented.load(Ordering::Relaxed),
                        "critic_version": version,
                        "updates_per_s": k / dt,
                        "augmented_fraction_in_batch": b.augmented_rows as f64 / b.n.max(1) as f64,
                        "elapsed_s": learner_s0 + t0.elapsed().as_secs_f64(),
                    });
                    for (name, sum) in extra_sums.drain(..) {
                        line[name.as_str()] = serde_json::json!(sum / k);
                    }
                    window = (0.0, 0.0, 0, 0.0);
                    ctl.send(&learner_metric_tx, MetricEvent::Train(line))?;
                }
                steps_done = step;
                let time_up = max_seconds.is_some_and(|m| t0.elapsed().as_secs_f64() >= m);
                if (eval_every > 0 && step % eval_every == 0) || step == lc.steps || time_up {
                    ctl.send(
                        &eval_tx,
                        EvalMsg::Eval(EvalRequest {
                            step,
                            policy: agent.policy(),
                            normalizer: norm.clone(),
                        }),
                    )?;
                }
                interrupted = crate::signal::interrupted() && step < lc.steps && !time_up;
                if interrupted || (ck_every > 0 && step % ck_every == 0 && step < lc.steps && !time_up) {
                    let progress = LearnerProgress {
                        step,
                        version,
                        window,
                        extra_sums: &extra_sums,
                        learner_s: learner_s0 + t0.elapsed().as_secs_f64(),
                        wait_s: wait_s0 + wait.as_secs_f64(),
                    };
                    let dir = write_run_checkpoint(ctl, &cx, &tick_tx, &eval_tx, &agent, progress)?;
                    if interrupted {
                        eprintln!("stopped by a signal after step {step}; checkpoint written to {}", dir.display());
                    }
                }
                if interrupted || time_up {
                    break;
                }
            }
            let learner_s = learner_s0 + t0.elapsed().as_secs_f64();
            if !interrupted {
                let mut extra = vec![
                    ("env", env_for_ckpt.clone()),
                    ("dataset", dataset_name.clone()),
                    ("seed", seed.to_string()),
                ];
                extra.extend(refs.iter().cloned());
                agent.save(&ckpt_path, &lc, &norm, &extra)?;
            }
            Ok(LearnerReport {
                steps: steps_done,
                learner_s,
                wait_s: wait_s0 + wait.as_secs_f64(),
                interrupted,
            })
        })?
    };

    // augmenter
    {
        let store = store.clone();
        let snapshot = snapshot.clone();
        let mut augmenter = Augmenter::new(cfg.augment.params(), seed.wrapping_add(23))?;
        let mut rng = MaskRng::new(seed.wrapping_add(37));
        if let Some(r) = &resumed {
            augmenter.set_batches(r.state.augmenter_batches);
            rng = MaskRng::from_state(r.state.augmenter_rng);
        }
        let batch = cfg.augment.batch_size;
        let threads = if det { 1 } else { opts.augment_threads.max(1) };
        handles.push((
            "augmenter",
            spawn_stage(&ctl, "augmenter", move |ctl| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .thread_name(|i| format!("uada-augment-{i}"))
                    .build()
                    .map_err(|e| Error::Other(format!("augmenter thread pool: {e}")))?;
                while let Some(tick) = ctl.recv(&tick_rx)? {
                    match tick {
                        Tick::Barrier(mut b) => {
                            b.cut.aug_rng = rng.state();
                            b.cut.aug_batches = augmenter.batches();
                            ctl.send(&aug_tx, AugMsg::Barrier(b))?;
                        }
                        Tick::Augment => {
                            let Some(snap) = snapshot_slot(&snapshot).clone() else {
                                ctl.send(&aug_tx, AugMsg::Skipped)?;
                                continue;
                            };
                            let (src, ids) = {
                                let guard = store.read().unwrap_or_else(|p| p.into_inner());
                                let s = guard.as_ref().expect("store built before augmentation");
                                s.sample(batch, &mut rng, None)
                            };
                            let out = pool.install(|| augmenter.augment(&snap, &src, &ids));
                            ctl.send(&aug_tx, AugMsg::Block(out))?;
                        }
                    }
                }
                Ok(())
            })?,
        ));
    }

    // evaluator
    {
        let env_name = env_name.clone();
        let episodes = cfg.eval.episodes;
        let meta = meta.clone();
        let metric_tx = metric_tx.clone();
        let eval_seed = 1_000_000u64.wrapping_add(seed.wrapping_mul(1_000));
        handles.push((
            "evaluator",
            spawn_stage(&ctl, "evaluator", move |ctl| {
                while let Some(msg) = ctl.recv(&eval_rx)? {
                    let req = match msg {
                        EvalMsg::Eval(req) => req,
                        EvalMsg::Barrier(reply) => {
                            ctl.send(&metric_tx, MetricEvent::Barrier(reply))?;
                            continue;
                        }
                    };
                    let r = eval::evaluate(&req.policy, &req.normalizer, &env_name, episodes, eval_seed, &meta)?;
                    if let Some(s) = r.normalized_score {
                        ctl.last_score_bits.store(s.to_bits(), Ordering::Relaxed);
                        ctl.has_score.store(true, Ordering::Relaxed);
                    }
                    let point = EvalPoint {
                        step: req.step,
                        mean_return: r.mean_return,
                        std_return: r.std_return,
                        normalized_score: r.normalized_score,
                    };
                    ctl.send(&metric_tx, MetricEvent::Eval(point))?;
                }
                Ok(())
            })?,
        ));
    }
    drop(metric_tx);

    // metrics sink
    let metrics_handle = {
        let path = run_dir.join("metrics.jsonl");
        let earlier = resumed.as_ref().map(|r| r.metrics.clone()).unwrap_or_default();
        spawn_stage(&ctl, "metrics", move |ctl| {
            use std::io::Write;
            let tmp = TempPath::new(&path);
            let file = std::fs::File::create(tmp.path()).map_err(|e| Error::io(&path, e))?;
            let mut w = std::io::BufWriter::new(file);
            let mut evals = earlier_evals(&earlier);
            w.write_all(earlier.as_bytes()).map_err(|e| Error::io(&path, e))?;
            let mut content = earlier;
            while let Some(ev) = ctl.recv(&metric_rx)? {
                let line = match ev {
                    MetricEvent::Train(v) => v,
                    MetricEvent::Eval(p) => {
                        evals.push(p);
                        serde_json::json!({
                            "kind": "eval",
                            "step": p.step,
                            "mean_return": p.mean_return,
                            "std_return": p.std_return,
                            "normalized_score": p.normalized_score,
                        })
                    }
                    MetricEvent::Barrier(reply) => {
                        ctl.send(&reply, content.clone())?;
                        continue;
                    }
                };
                let text = format!("{line}\n");
                w.write_all(text.as_bytes()).map_err(|e| Error::io(&path, e))?;
                content.push_str(&text);
            }
            w.flush().map_err(|e| Error::io(&path, e))?;
            Ok((tmp, evals))
        })?
    };

    // augmented sink: every augmented record goes to the replay parts, in
    // insertion order; a checkpoint barrier closes the part being written.
    let sink_handle = {
        let run_dir = run_dir.clone();
        let meta = DatasetMeta {
            dataset: format!("{}-augmented", if meta.dataset.is_empty() { cfg.name() } else { &meta.dataset }),
            ..meta.clone()
        };
        let mut parts: Vec<PartInfo> = resumed.as_ref().map(|r| r.state.parts.clone()).unwrap_or_default();
        spawn_stage(&ctl, "augmented-sink", move |ctl| {
            let mut next = parts.last().map(|p| p.first + p.rows).unwrap_or(0);
            let mut writer: Option<resume::PartWriter> = None;
            while let Some(msg) = ctl.recv(&sink_rx)? {
                match msg {
                    AugMsg::Block(block) => {
                        if block.is_empty() {
                            continue;
                        }
                        if writer.is_none() {
                            writer = Some(resume::PartWriter::create(&run_dir, parts.len(), next, &meta, block.obs_dim, block.act_dim)?);
                        }
                        writer.as_mut().expect("opened above").write(&block)?;
                        next += block.len() as u64;
                    }
                    AugMsg::Skipped => {}
                    AugMsg::Barrier(mut b) => {
                        if let Some(w) = writer.take() {
                            parts.push(w.close()?);
                        }
                        b.cut.parts = parts.clone();
                        let Barrier { cut, reply } = *b;
                        ctl.send(&reply, cut)?;
                    }
                }
            }
            if let Some(w) = writer.take() {
                parts.push(w.close()?);
            }
            Ok((parts, meta))
        })?
    };

    // Supervise: draw progress, stop everything promptly on the first failure.
    let bar = opts.progress.then(|| progress_bar(cfg.learner.steps));
    let mut last_plain = Instant::now();
    loop {
        let all_done = handles.iter().all(|(_, h)| h.is_finished())
            && learner_handle.is_finished()
            && metrics_handle.is_finished()
            && sink_handle.is_finished();
        if all_done || ctl.stopped() {
            break;
        }
        if let Some(bar) = &bar {
            update_bar(bar, &ctl, started, &mut last_plain);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut results_ok = true;
    for (_, h) in handles {
        results_ok &= h.join().ok().flatten().is_some();
    }
    let report = learner_handle.join().ok().flatten();
    let metrics = metrics_handle.join().ok().flatten();
    let sink = sink_handle.join().ok().flatten();
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    if let Some((stage, e)) = ctl.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
        return Err(Error::Stage {
            stage,
            source: Box::new(e),
        });
    }
    let (Some(report), Some((metrics_tmp, evals)), Some((parts, aug_meta)), true) = (report, metrics, sink, results_ok) else {
        return Err(Error::Other("the pipeline stopped before finishing".into()));
    };

    if !report.interrupted {
        // Everything succeeded: put the outputs in place; the checkpoints and
        // replay parts of an unfinished run are no longer needed.
        metrics_tmp.commit()?;
        let aug_path = run_dir.join("augmented.parquet");
        if cfg.output.write_augmented {
            if parts.is_empty() {
                let opts = WriteOptions {
                    provenance: true,
                    ..WriteOptions::default()
                };
                TransitionWriter::create(&aug_path, &aug_meta, od, ad, opts)?.finish()?;
            } else {
                resume::merge_parts(&run_dir, &parts, &aug_path, &aug_meta, od, ad)?;
            }
        }
        for dir in [resume::parts_dir(&run_dir), run_dir.join("checkpoints")] {
            match std::fs::remove_dir_all(&dir) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(Error::io(&dir, e)),
            }
        }
    }
    let (aug_total, held, evicted, originals, column_bytes) = {
        let guard = store.read().unwrap_or_else(|p| p.into_inner());
        let s = guard.as_ref().expect("store built");
        (s.inserted(), s.augmented_len(), s.evicted(), s.originals_len(), s.column_bytes() as u64)
    };
    let st = *ctl.aug_stats.lock().unwrap_or_else(|p| p.into_inner());
    let last = evals.last().copied();
    let best = evals
        .iter()
        .filter_map(|p| p.normalized_score)
        .fold(None, |b: Option<f64>, s| Some(b.map_or(s, |b| b.max(s))));
    let summary = RunSummary {
        name: cfg.name().to_string(),
        run_dir: run_dir.clone(),
        seed,
        method: cfg.augment.method,
        steps: report.steps,
        wall_s: started.elapsed().as_secs_f64(),
        learner_s: report.learner_s,
        updates_per_s: report.steps as f64 / report.learner_s.max(1e-9),
        learner_wait_fraction: report.wait_s / report.learner_s.max(1e-9),
        originals,
        augmented_total: aug_total,
        augmented_held: held,
        augmented_evicted: evicted,
        augmented_per_s: aug_total as f64 / report.learner_s.max(1e-9),
        ticks_dropped: ctl.ticks_dropped.load(Ordering::Relaxed),
        snapshots: ctl.snapshots.load(Ordering::Relaxed),
        mean_uncertainty: (st.total_n > 0).then(|| st.total_var / st.total_n as f64),
        mean_epsilon: (st.total_n > 0).then(|| st.total_eps / st.total_n as f64),
        final_return: last.map(|p| p.mean_return),
        final_score: last.and_then(|p| p.normalized_score),
        best_score: best,
        peak_rss_bytes: peak_rss_bytes(),
        store_column_bytes: Some(column_bytes),
        resumed_from,
        interrupted_at: report.interrupted.then_some(report.steps),
        evals,
    };
    if report.interrupted {
        return Ok(summary);
    }
    let json = serde_json::to_vec_pretty(&summary).map_err(|e| Error::Other(e.to_string()))?;
    crate::io::write_atomic(run_dir.join("summary.json"), &json)?;
    crate::plot::write_learning_curve(&run_dir.join("learning_curve.svg"), &summary)?;
    Ok(summary)
}

fn snapshot_slot(slot: &Mutex<Option<Arc<CriticSnapshot>>>) -> std::sync::MutexGuard<'_, Option<Arc<CriticSnapshot>>> {
    slot.lock().unwrap_or_else(|p| p.into_inner())
}

/// The evaluation points recorded in earlier metrics lines.
fn earlier_evals(text: &str) -> Vec<EvalPoint> {
    text.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["kind"] == "eval")
        .filter_map(|v| {
            Some(EvalPoint {
                step: v["step"].as_u64()?,
                mean_return: v["mean_return"].as_f64()?,
                std_return: v["std_return"].as_f64()?,
                normalized_score: v["normalized_score"].as_f64(),
            })
        })
        .collect()
}

/// The process's peak resident set size (`VmHWM` in `/proc/self/status`), where available.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn progress_bar(steps: u64) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(steps);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} steps  {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar
}

fn update_bar(bar: &indicatif::ProgressBar, ctl: &Control, started: Instant, last_plain: &mut Instant) {
    let steps = ctl.steps.load(Ordering::Relaxed);
    let rate = steps as f64 / started.elapsed().as_secs_f64().max(1e-9);
    let score = if ctl.has_score.load(Ordering::Relaxed) {
        format!("{:.1}", f64::from_bits(ctl.last_score_bits.load(Ordering::Relaxed)))
    } else {
        "-".into()
    };
    let msg = format!(
        "{rate:.0} steps/s | store {} | augmented {} | score {score}",
        ctl.store_len.load(Ordering::Relaxed),
        ctl.augmented.load(Ordering::Relaxed),
    );
    bar.set_position(steps);
    if bar.is_hidden() {
        // Not a terminal: a plain line every 10 s instead of a bar.
        if last_plain.elapsed() >= Duration::from_secs(10) {
            eprintln!("step {steps}/{} | {msg}", bar.length().unwrap_or(0));
            *last_plain = Instant::now();
        }
    } else {
        bar.set_message(msg);
    }
}
