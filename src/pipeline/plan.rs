//! What a run settles before its stages start, and how it ends: the
//! options outside the pipeline file, the checks of the dataset and the
//! environment, the run folder and the checkpoint to resume from, the
//! stages' state restored from that checkpoint, and the outputs put in
//! place when every stage succeeded.

use std::path::{Path, PathBuf};

use super::config::PipelineConfig;
use super::mode::Mode;
use super::resume::{self, PartInfo, Resumed};
use super::stages::learner::LearnerRestore;
use super::stages::store::StoreRestore;

use crate::augment::config::Schedule;
use crate::augment::Method;
use crate::data::io::{TempPath, TransitionReader, TransitionWriter, WriteOptions};
use crate::data::schema::DatasetMeta;
use crate::error::{Error, Result};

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
    /// The most threads either pool gets: a cell's share of the cores where
    /// a grid runs several at once (the learner takes the augmenter's
    /// threads too under the every-batch schedule or with nothing to
    /// augment, but never past this). `None`: no cap.
    pub cores: Option<usize>,
    /// Draw a progress bar (or plain progress lines when stderr is not a terminal).
    pub progress: bool,
    /// Stop training after this many seconds of learning (the run then ends
    /// normally: final evaluation, checkpoint, outputs), whatever `steps` says.
    pub max_seconds: Option<f64>,
    /// Continue from the run folder's newest complete checkpoint (start at
    /// step 0 when it has none); on a finished run, return its summary and
    /// change nothing.
    pub resume: bool,
    /// Replace a run already in the folder: its files are moved to
    /// `X.old-N` first ([`super::folder`]). Without this or `resume`, a
    /// folder holding a run is refused.
    pub overwrite: bool,
    /// Take the run folder's lock ([`crate::lock::FolderLock`]) for the
    /// run's life; off only where the caller holds it already (an
    /// experiment's cell).
    pub lock: bool,
    /// Single-threaded, synchronous stages: the learner waits for each
    /// sampled batch and each augmentation, so a run (interrupted and
    /// resumed or not) is a pure function of the pipeline and the seed.
    pub deterministic: bool,
    /// A counter the run keeps at its learner step (set within 50 ms of
    /// the start, a resumed run's checkpoint step, and every 50 ms after),
    /// for a caller's own progress display: an experiment's line over its
    /// running cells.
    pub steps: Option<std::sync::Arc<std::sync::atomic::AtomicU64>>,
}

impl Default for RunOptions {
    fn default() -> Self {
        let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        RunOptions {
            out: None,
            seed: None,
            learner_threads: 1,
            augment_threads: cpus.saturating_sub(1).max(1),
            cores: None,
            progress: false,
            max_seconds: None,
            resume: false,
            overwrite: false,
            lock: true,
            deterministic: false,
            steps: None,
        }
    }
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
            message: format!("obs/act widths {od}/{ad} do not match environment {env_name} ({}/{})", env.obs_dim, env.act_dim),
        });
    }
    Ok((meta, env))
}

/// What a run settles before any stage starts: the dataset and environment
/// checked, the run folder prepared, the checkpoint to resume from.
pub struct Plan {
    pub meta: DatasetMeta,
    pub env_name: String,
    pub seed: u64,
    pub run_dir: PathBuf,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub max_action: f32,
    pub fingerprint: serde_json::Value,
    pub resumed: Option<Resumed>,
    /// Learner keys the file left unset that the run fills from its
    /// dataset: IQL's `reward_scale`, ReBRAC's `actor_beta` and
    /// `critic_beta` ([`resolve_learner_keys`]).
    pub resolved: Vec<ResolvedKey>,
    /// How the stages hand work to each other ([`Mode`]).
    pub mode: Mode,
    /// Threads of the learner's and the augmenter's pools ([`Mode::threads`]).
    pub threads: (usize, usize),
    /// The run folder's lock, held as long as the plan (the whole run).
    _lock: Option<crate::lock::FolderLock>,
}

pub use crate::learner::ResolvedKey;

/// The learner keys this run fills from its dataset where the file leaves
/// them unset, as the learner says ([`crate::learner::Define::resolve`]:
/// IQL's reward scale, ReBRAC's β₁, β₂ by the dataset's name, which is the
/// `uada.dataset` metadata, else the file's name).
pub fn resolve_learner_keys(cfg: &PipelineConfig, meta: &DatasetMeta) -> Result<Vec<ResolvedKey>> {
    let path = &cfg.dataset.path;
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = if meta.dataset.is_empty() { stem } else { meta.dataset.clone() };
    let data = crate::learner::DatasetRef { path, name: &name };
    crate::learner::kind(cfg.learner.algo).resolve(&cfg.learner, data)
}

/// The run folder: `--out`, else `[output] dir`, else `runs/<name>`.
pub fn run_dir(cfg: &PipelineConfig, opts: &RunOptions) -> PathBuf {
    opts.out.clone().or_else(|| cfg.output.dir.clone()).unwrap_or_else(|| Path::new("runs").join(cfg.name()))
}

impl Plan {
    pub fn new(cfg: &PipelineConfig, opts: &RunOptions) -> Result<Plan> {
        // the values, then the folder: a bad file makes nothing, and an
        // unwritable or busy folder fails before the dataset is read
        cfg.validate()?;
        crate::nn::cpu::choose(cfg.runtime.kernel).map_err(|e| Error::config(format!("runtime.kernel: {e}")))?;
        let run_dir = run_dir(cfg, opts);
        let lock = if opts.lock { Some(crate::lock::FolderLock::acquire(&run_dir)?) } else { None };
        super::folder::claim(&run_dir, opts.resume, opts.overwrite)?;
        let (meta, env) = check(cfg)?;
        let env_name = env.id.clone();
        let rows = TransitionReader::open(&cfg.dataset.path)?.total_rows();
        let seed = opts.seed.unwrap_or(cfg.seed);
        if cfg.output.tensorboard {
            super::tensorboard::check_writable(&run_dir.join("tb"))?;
        }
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
        let resolved = resolve_learner_keys(cfg, &meta)?;
        if opts.progress {
            for r in &resolved {
                eprintln!("learner.{} = {}: {}", r.key, r.value, r.why);
            }
        }
        let augments = cfg.augment.method != Method::None;
        let every_batch = cfg.augment.schedule == Schedule::EveryBatch && augments;
        let mode = Mode::new(every_batch, opts.deterministic);
        let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        let threads = mode.threads(opts.learner_threads, opts.augment_threads, augments, opts.cores, cpus);
        Ok(Plan { meta, env_name, seed, run_dir, obs_dim, act_dim, max_action, fingerprint, resumed, resolved, mode, threads, _lock: lock })
    }

    /// Metadata saved with `checkpoint.safetensors`.
    pub fn save_extra(&self) -> Vec<(&'static str, String)> {
        let mut extra = vec![("env", self.env_name.clone()), ("dataset", self.meta.dataset.clone()), ("seed", self.seed.to_string())];
        let refs = [("ref_min_score", self.meta.ref_min_score), ("ref_max_score", self.meta.ref_max_score)];
        extra.extend(refs.into_iter().filter_map(|(k, v)| v.map(|v| (k, v.to_string()))));
        extra
    }

    /// Metadata of `augmented.parquet`.
    pub fn augmented_meta(&self, cfg: &PipelineConfig) -> DatasetMeta {
        let name = if self.meta.dataset.is_empty() { cfg.name() } else { &self.meta.dataset };
        DatasetMeta { dataset: format!("{name}-augmented"), ..self.meta.clone() }
    }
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
pub fn commit_outputs(cfg: &PipelineConfig, plan: &Plan, metrics: TempPath, parts: &[PartInfo], aug_meta: &DatasetMeta) -> Result<()> {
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
