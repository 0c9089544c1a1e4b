//! What a pipeline checkpoint holds and how a run resumes from one.
//!
//! A run folder being trained holds:
//!
//! ```text
//! RUN/replay/part-<first record>.parquet …  augmented records, in insertion order
//! RUN/checkpoints/step-000000010000/ agent.safetensors  (networks, targets, optimisers, generator, step)
//!                                    snapshot.safetensors (the critic snapshot the augmenter uses)
//!                                    state.json          (RNG states, counters, the parts below)
//!                                    metrics.jsonl       (the metrics written up to the step)
//!                                    pipeline.json       (the resolved pipeline, for the mismatch check)
//!                                    manifest.json       (written last: names, sizes, CRC-32s)
//! ```
//!
//! The replay parts are the augmented region of the store as Parquet
//! segments: the augmented sink closes the part it is writing at every
//! checkpoint, so a checkpoint lists the parts (with sizes and checksums)
//! that hold every record inserted before it. The store's region is the
//! newest `held` of those records; record `q` sits in slot `q % capacity`,
//! so it is rebuilt exactly. Parts are immutable once renamed into place;
//! on resume, parts not listed by the chosen checkpoint (written after it,
//! or left half-written by a kill) are removed. When the run finishes, the
//! parts become `augmented.parquet` and the checkpoints are removed: they
//! exist to finish an unfinished run. With `write_augmented = false` each
//! checkpoint's parts are compacted to the region itself
//! ([`crate::pipeline::parts`]), so a checkpoint folder and its parts are
//! small enough to commit and carry to another machine.
//!
//! A checkpoint is refused for a different pipeline: every key of the
//! resolved file must match except `name`, `dataset.path`,
//! `dataset.batch_rows`, `learner.steps` (a run may be extended),
//! `eval.*`, `runtime.*` (a run may resume on another CPU), `output.dir`, `output.tensorboard` (a resumed run rewrites its
//! event file from the checkpoint's metrics lines) and the checkpoint
//! cadence, none of which change what is learned; the dataset's widths and row count, and the seed in
//! effect, must match too. The learner's keys are compared with every
//! default filled in; a learner key present on one side only is one the
//! current learner does not read (a checkpoint of an older build lists
//! every learner's keys) and is not compared.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{Error, Result};
use crate::pipeline::checkpoint::{self, Manifest};
use crate::pipeline::config::PipelineConfig;
pub use crate::pipeline::parts::{clean_parts, merge_parts, parts_dir, read_tail, PartInfo, PartWriter, PART_ROW_GROUP_ROWS};

/// Sums behind the mean uncertainty and ε of the summary and the log window,
/// and the run's distributions of Var, ε and the step length ‖δ‖.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct AugSums {
    pub window_eps: f64,
    pub window_var: f64,
    pub window_n: u64,
    pub total_eps: f64,
    pub total_var: f64,
    pub total_n: u64,
    #[serde(default)]
    pub var_hist: LogHist,
    #[serde(default)]
    pub eps_hist: LogHist,
    /// ‖T(s) − s‖ in normalised state units.
    #[serde(default)]
    pub delta_hist: LogHist,
    /// Var, ε and ‖δ‖ since the last `train` line (its medians and histograms).
    #[serde(default)]
    pub window_hists: WindowHists,
}

/// The distributions of the log window, by name: the store stage adds each
/// inserted record's Var and ε, the augmenter its step length ‖δ‖, and the
/// learner's `train` line takes and empties them. Checkpoints keep them as
/// the array `[uncertainty, epsilon, delta]`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(from = "[LogHist; 3]", into = "[LogHist; 3]")]
pub struct WindowHists {
    pub uncertainty: LogHist,
    pub epsilon: LogHist,
    pub delta: LogHist,
}

impl WindowHists {
    /// Each distribution with the name `metrics.jsonl` gives it
    /// (`median_NAME`, `histograms.NAME`).
    pub fn named(&self) -> [(&'static str, &LogHist); 3] {
        [("uncertainty", &self.uncertainty), ("epsilon", &self.epsilon), ("delta", &self.delta)]
    }
}

impl From<[LogHist; 3]> for WindowHists {
    fn from([uncertainty, epsilon, delta]: [LogHist; 3]) -> Self {
        WindowHists { uncertainty, epsilon, delta }
    }
}

impl From<WindowHists> for [LogHist; 3] {
    fn from(h: WindowHists) -> Self {
        [h.uncertainty, h.epsilon, h.delta]
    }
}

/// The learner's open log window: sums since the last `train` line.
/// Checkpoints keep it as the array `[critic_loss, actor_loss,
/// actor_updates, q]`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(from = "(f64, f64, u64, f64)", into = "(f64, f64, u64, f64)")]
pub struct TrainSums {
    /// Sum of the critic losses of every update.
    pub critic_loss: f64,
    /// Sum of the actor losses of the updates that trained the actor.
    pub actor_loss: f64,
    /// Updates that trained the actor.
    pub actor_updates: u64,
    /// Sum of the batches' mean Q.
    pub q: f64,
}

impl From<(f64, f64, u64, f64)> for TrainSums {
    fn from((critic_loss, actor_loss, actor_updates, q): (f64, f64, u64, f64)) -> Self {
        TrainSums { critic_loss, actor_loss, actor_updates, q }
    }
}

impl From<TrainSums> for (f64, f64, u64, f64) {
    fn from(w: TrainSums) -> Self {
        (w.critic_loss, w.actor_loss, w.actor_updates, w.q)
    }
}

/// Counts of values in half-decade bins from 1e-10 to 1e6 (the first bin
/// also holds everything smaller, zero included; the last everything
/// larger): the distributions of every augmented record, kept in a few
/// hundred bytes however many records a run makes (an every-batch run
/// makes 256 per learner step).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LogHist {
    pub counts: [u64; LogHist::BINS],
}

impl LogHist {
    pub const BINS: usize = 32;
    /// `log10` of the first bin's upper edge is `LOWEST + 0.5`.
    pub const LOWEST: f64 = -10.0;

    /// Counts `v`.
    pub fn add(&mut self, v: f64) {
        let b = if v > 0.0 { ((v.log10() - Self::LOWEST) * 2.0).floor() } else { 0.0 };
        self.counts[(b.max(0.0) as usize).min(Self::BINS - 1)] += 1;
    }

    /// The first bin's upper edge: a quantile at or below it is a value
    /// counted in the lowest bin (zero included).
    pub fn first_edge() -> f64 {
        10f64.powf(Self::LOWEST + 0.5)
    }

    /// The geometric centre of bin `i`.
    pub fn centre(i: usize) -> f64 {
        10f64.powf(Self::LOWEST + (i as f64 + 0.5) / 2.0)
    }

    /// The number of values counted.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// The `q`-quantile (`0 ≤ q ≤ 1`), interpolated log-linearly inside
    /// its bin (a value in the first or last bin is that bin's edge);
    /// `None` when nothing was counted.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        let total = self.total();
        if total == 0 {
            return None;
        }
        let target = q.clamp(0.0, 1.0) * total as f64;
        let mut below = 0u64;
        for (i, &c) in self.counts.iter().enumerate() {
            if c > 0 && (below + c) as f64 >= target {
                let within = ((target - below as f64) / c as f64).clamp(0.0, 1.0);
                let lo = Self::LOWEST + i as f64 / 2.0;
                let log = match i {
                    0 => lo + 0.5,
                    _ if i == Self::BINS - 1 => lo,
                    _ => lo + within / 2.0,
                };
                return Some(10f64.powf(log));
            }
            below += c;
        }
        Some(10f64.powf(Self::LOWEST + Self::BINS as f64 / 2.0))
    }
}

/// `state.json`: everything but the networks and the metrics.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunState {
    pub step: u64,
    /// Version of the latest critic snapshot (0: none yet).
    pub snapshot_version: u64,
    pub sampler_rng: [u64; 4],
    pub augmenter_rng: [u64; 4],
    pub augmenter_batches: u64,
    /// The relative step size's calibration (absent: none yet, or absolute mode).
    #[serde(default)]
    pub augmenter_scale: Option<(u64, f64)>,
    pub store_inserted: u64,
    pub store_evicted: u64,
    pub store_held: u64,
    /// Augmented records produced (the summary's total).
    pub augmented: u64,
    pub parts: Vec<PartInfo>,
    pub aug_sums: AugSums,
    pub ticks_dropped: u64,
    /// Learner seconds and seconds waited before this checkpoint.
    pub learner_s: f64,
    pub wait_s: f64,
    /// The learner's log window and the learner-specific sums since the
    /// last `train` line.
    pub window: TrainSums,
    pub extra_sums: Vec<(String, f64)>,
}

/// A checkpoint chosen to resume from.
pub struct Resumed {
    pub dir: PathBuf,
    /// Newer checkpoint folders passed over, each with the reason.
    pub skipped: Vec<String>,
    pub state: RunState,
    pub agent: Vec<u8>,
    pub snapshot: Option<Vec<u8>>,
    pub metrics: String,
}

/// The resolved pipeline as compared on resume (see the module docs).
pub fn fingerprint(cfg: &PipelineConfig, seed: u64, obs_dim: usize, act_dim: usize, rows: u64) -> Value {
    let mut v = serde_json::to_value(cfg).unwrap_or(Value::Null);
    if let Value::Object(m) = &mut v {
        m.insert("learner".into(), cfg.learner.resolved_json());
        m.insert("seed".into(), Value::from(seed));
        if let Some(Value::Object(d)) = m.get_mut("dataset") {
            d.insert("obs_dim".into(), Value::from(obs_dim));
            d.insert("act_dim".into(), Value::from(act_dim));
            d.insert("rows".into(), Value::from(rows));
        }
    }
    v
}

fn flatten(prefix: &str, v: &Value, out: &mut BTreeMap<String, Value>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&key, x, out);
            }
        }
        other => {
            out.insert(prefix.to_string(), other.clone());
        }
    }
}

fn may_differ(key: &str) -> bool {
    matches!(
        key,
        "name"
            | "dataset.path"
            | "dataset.batch_rows"
            | "learner.steps"
            | "output.dir"
            | "output.checkpoint_every"
            | "output.checkpoint_keep"
            | "output.tensorboard"
            | "output.part_rows"
    ) || key.starts_with("eval.")
        || key.starts_with("runtime.")
}

/// The first key (in sorted order) whose value differs between a
/// checkpoint's pipeline and this one, with both values.
pub fn first_difference(saved: &Value, now: &Value) -> Option<(String, String, String)> {
    let (mut a, mut b) = (BTreeMap::new(), BTreeMap::new());
    flatten("", saved, &mut a);
    flatten("", now, &mut b);
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    let show = |v: Option<&Value>| v.map(|v| v.to_string()).unwrap_or_else(|| "(absent)".into());
    // A learner key on one side only is one this build's learner does not
    // read: older checkpoints list every learner's keys.
    let one_sided = |k: &str| k.starts_with("learner.") && (!a.contains_key(k) || !b.contains_key(k));
    let found = keys
        .into_iter()
        .filter(|k| !may_differ(k) && !one_sided(k))
        .find(|k| a.get(*k) != b.get(*k))
        .map(|k| (k.clone(), show(a.get(k)), show(b.get(k))));
    found
}

fn read_in(dir: &Path, name: &str) -> Result<Vec<u8>> {
    let path = dir.join(name);
    std::fs::read(&path).map_err(|e| Error::io(&path, e))
}

pub(crate) fn parse_state(dir: &Path) -> Result<RunState> {
    let path = dir.join("state.json");
    let bytes = read_in(dir, "state.json")?;
    serde_json::from_slice(&bytes).map_err(|e| Error::Checkpoint { path, message: format!("not a valid run state: {e}") })
}

/// Checks the replay parts a checkpoint lists against their sizes and checksums.
fn verify_parts(run_dir: &Path, state: &RunState, all: bool) -> Result<()> {
    let total = state.parts.last().map(|p| p.first + p.rows).unwrap_or(0);
    let start = total.saturating_sub(state.store_held);
    for p in state.parts.iter().filter(|p| all || p.first + p.rows > start) {
        let path = parts_dir(run_dir).join(&p.name);
        let (bytes, crc) = crate::data::io::file_crc32(&path).map_err(|_| Error::Checkpoint {
            path: path.clone(),
            message: "replay part listed by the checkpoint is missing or unreadable".into(),
        })?;
        if bytes != p.bytes {
            return Err(Error::Checkpoint { path, message: format!("{bytes} bytes; the checkpoint says {}", p.bytes) });
        }
        if crc != p.crc32 {
            return Err(Error::Checkpoint { path, message: format!("checksum {crc:08x} does not match the checkpoint's {:08x}", p.crc32) });
        }
    }
    Ok(())
}

/// The newest usable checkpoint of `run_dir`, checked against the pipeline
/// `now` (its [`fingerprint`]). `Ok(None)` when the folder has none.
pub fn load(run_dir: &Path, now: &Value) -> Result<Option<Resumed>> {
    // Every part is needed when they become augmented.parquet at the end.
    let all = now.pointer("/output/write_augmented").and_then(Value::as_bool).unwrap_or(true);
    let check = |dir: &Path, _: &Manifest| -> Result<()> {
        let state = parse_state(dir)?;
        verify_parts(run_dir, &state, all)
    };
    let Some(found) = checkpoint::latest_where(run_dir, check)? else {
        return Ok(None);
    };
    let dir = found.dir;
    let saved_path = dir.join("pipeline.json");
    let saved: Value = serde_json::from_slice(&read_in(&dir, "pipeline.json")?)
        .map_err(|e| Error::Checkpoint { path: saved_path.clone(), message: format!("not valid JSON: {e}") })?;
    if let Some((key, was, is)) = first_difference(&saved, now) {
        return Err(Error::Checkpoint {
            path: dir.clone(),
            message: format!(
                "this checkpoint is of a different pipeline: `{key}` was {was} there and is {is} now; \
                 resume with the pipeline file it was written by, or use another --out folder"
            ),
        });
    }
    let state = parse_state(&dir)?;
    let agent = read_in(&dir, "agent.safetensors")?;
    let snapshot = if found.manifest.files.iter().any(|f| f.name == "snapshot.safetensors") {
        Some(read_in(&dir, "snapshot.safetensors")?)
    } else {
        None
    };
    let metrics_bytes = read_in(&dir, "metrics.jsonl")?;
    let metrics = String::from_utf8(metrics_bytes)
        .map_err(|_| Error::Checkpoint { path: dir.join("metrics.jsonl"), message: "not UTF-8 text".into() })?;
    Ok(Some(Resumed { dir, skipped: found.skipped, state, agent, snapshot, metrics }))
}

/// With `write_augmented = false`: removes every closed part that no
/// complete checkpoint lists (parts a checkpoint's compaction replaced,
/// parts of checkpoints removed since). The part being written has a hidden
/// temporary name and is left alone.
pub fn prune_parts(run_dir: &Path) -> Result<()> {
    let mut listed = std::collections::BTreeSet::new();
    for (_, dir) in checkpoint::folders(run_dir)? {
        if !dir.join(checkpoint::MANIFEST).exists() {
            continue;
        }
        // a state that cannot be read keeps every part: nothing is removed on a guess
        let Ok(state) = parse_state(&dir) else { return Ok(()) };
        listed.extend(state.parts.into_iter().map(|p| p.name));
    }
    let closed_unlisted = |name: &str| name.starts_with("part-") && name.ends_with(".parquet") && !listed.contains(name);
    crate::pipeline::parts::remove_where(run_dir, closed_unlisted)
}

/// What carries an unfinished run to another machine: its newest
/// complete checkpoint's folder (step and path) and the replay parts that
/// checkpoint lists, each checked against the checkpoint's sizes and
/// checksums. `Ok(None)` when the folder has no complete checkpoint.
pub fn carry_files(run_dir: &Path) -> Result<Option<(u64, Vec<PathBuf>)>> {
    let check = |dir: &Path, _: &Manifest| -> Result<()> { verify_parts(run_dir, &parse_state(dir)?, true) };
    let Some(found) = checkpoint::latest_where(run_dir, check)? else {
        return Ok(None);
    };
    let state = parse_state(&found.dir)?;
    let mut files = vec![found.dir.clone()];
    files.extend(state.parts.iter().map(|p| parts_dir(run_dir).join(&p.name)));
    Ok(Some((state.step, files)))
}

/// Prepares the run folder: picks the checkpoint to resume from, or makes
/// sure a fresh run does not silently discard an unfinished one.
pub fn prepare_run_dir(run_dir: &Path, resume_requested: bool, fingerprint: &serde_json::Value, verbose: bool) -> Result<Option<Resumed>> {
    let ckpt_root = run_dir.join("checkpoints");
    if resume_requested {
        match load(run_dir, fingerprint)? {
            Some(r) => {
                for s in &r.skipped {
                    eprintln!("passed over checkpoint {s}");
                }
                eprintln!("resuming from {} (step {})", r.dir.display(), r.state.step);
                clean_parts(run_dir, &r.state.parts)?;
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
    clean_parts(run_dir, &[])?;
    Ok(None)
}
