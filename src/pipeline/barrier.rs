//! Taking a checkpoint in a running pipeline.
//!
//! The learner sends a [`Barrier`] behind its last tick (augmenter → store →
//! augmented sink, each adding its state to the cut after all the work sent
//! before it) and another behind its last evaluation request (evaluator →
//! metrics sink, which replies with the lines so far), waits for both, and
//! writes the checkpoint folder described in [`crate::pipeline::resume`]
//! through [`crate::pipeline::checkpoint::write`].

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::Ordering;

use crossbeam_channel::{bounded, Sender};

use crate::error::Error;
use crate::learner::Agent;
use crate::pipeline::checkpoint;
use crate::pipeline::control::{Control, Halt, StageResult};
use crate::pipeline::messages::{Barrier, Cut, EvalMsg, Tick};
use crate::pipeline::resume::{self, RunState};
use crate::pipeline::shared::{SharedRng, SnapshotSlot};

/// Everything the learner needs to write a checkpoint besides its own state.
pub struct CheckpointCtx {
    pub run_dir: PathBuf,
    /// Complete checkpoints kept.
    pub keep: usize,
    /// Whether the run keeps its replay parts for `augmented.parquet`.
    pub write_augmented: bool,
    /// The resolved pipeline (`pipeline.json`).
    pub fingerprint: serde_json::Value,
    pub sampler_rng: SharedRng,
    pub snapshot: SnapshotSlot,
}

/// The learner's progress that a checkpoint saves besides the agent.
pub struct LearnerProgress<'a> {
    pub step: u64,
    /// Version of the latest critic snapshot.
    pub version: u64,
    /// The open log window.
    pub window: crate::pipeline::resume::TrainSums,
    pub extra_sums: &'a [(String, f64)],
    pub learner_s: f64,
    pub wait_s: f64,
}

/// Sends a barrier through augmenter → store → sink and evaluator →
/// metrics, waits until both come back, then writes the checkpoint.
pub fn write_run_checkpoint(
    ctl: &Control,
    cx: &CheckpointCtx,
    tick_tx: &Sender<Tick>,
    eval_tx: &Sender<EvalMsg>,
    agent: &Agent,
    p: LearnerProgress<'_>,
) -> StageResult<PathBuf> {
    let (cut_tx, cut_rx) = bounded::<Cut>(1);
    ctl.send(tick_tx, Tick::Barrier(Box::new(Barrier { cut: Cut::default(), reply: cut_tx })))?;
    let (m_tx, m_rx) = bounded::<String>(1);
    ctl.send(eval_tx, EvalMsg::Barrier(m_tx))?;
    let cut = ctl.recv(&cut_rx)?.ok_or(Halt::Stopped)?;
    let metrics = ctl.recv(&m_rx)?.ok_or(Halt::Stopped)?;
    let state = RunState {
        step: p.step,
        snapshot_version: p.version,
        sampler_rng: cx.sampler_rng.lock().state(),
        augmenter_rng: cut.aug_rng,
        augmenter_batches: cut.aug_batches,
        augmenter_scale: cut.aug_scale,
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
    let snap = cx.snapshot.lock().clone();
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
    let mut meta = BTreeMap::new();
    meta.insert("learner".to_string(), agent.name().to_string());
    meta.insert("snapshot_version".to_string(), p.version.to_string());
    let dir = checkpoint::write(&cx.run_dir, p.step, &files, meta, cx.keep)?;
    if !cx.write_augmented {
        resume::prune_parts(&cx.run_dir)?;
    }
    Ok(dir)
}
