//! Learner stage: trains the agent on the sampler's batches and drives the
//! rest of the pipeline.
//!
//! - receives: the state normaliser (once), then one batch per update; in
//!   deterministic mode an acknowledgement from the store per tick;
//! - sends: a critic snapshot every `snapshot_every` steps (into the shared
//!   slot), a tick to the augmenter every `augment_every` steps (dropped and
//!   counted when the augmenter is busy, unless deterministic); under the
//!   every-batch schedule a snapshot and its minibatch after every update,
//!   waiting for the store's acknowledgement; a `train`
//!   line every `log_every` steps, and the actor to the evaluator every
//!   `eval.every` steps and at the end; in deterministic mode and under the
//!   every-batch schedule a request per batch to the sampler (so that each
//!   batch is drawn after the previous one's augmented rows are stored);
//! - checkpoints: starts them, every `checkpoint_every` steps and on a
//!   signal ([`crate::pipeline::barrier`]);
//! - finishes: saves `checkpoint.safetensors` (unless interrupted) and
//!   reports its step count and timings.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError};

use crate::learner::{Agent, CriticSnapshot};
use crate::pipeline::barrier::{write_run_checkpoint, LearnerProgress};
use crate::pipeline::control::{stage_pool, Control, Halt, Stage, StageResult};
use crate::pipeline::messages::{EvalMsg, EvalRequest, MetricEvent, Tick};
use crate::pipeline::mode::Mode;
use crate::pipeline::resume::TrainSums;
use crate::replay::{Batch, Normalizer};

pub use crate::pipeline::barrier::CheckpointCtx;

/// What a resumed learner continues from.
pub struct LearnerRestore {
    /// The checkpoint folder (named in errors).
    pub dir: PathBuf,
    pub agent: Vec<u8>,
    pub snapshot: Option<Vec<u8>>,
    pub step: u64,
    pub snapshot_version: u64,
    pub window: TrainSums,
    pub extra_sums: Vec<(String, f64)>,
    pub learner_s: f64,
    pub wait_s: f64,
}

/// What the learner reports when it finishes.
pub struct LearnerReport {
    pub steps: u64,
    pub learner_s: f64,
    pub wait_s: f64,
    /// Waiting for every-batch augmentation (this process's part of the run).
    pub augment_wait_s: f64,
    /// A signal stopped it (a checkpoint was written instead of outputs).
    pub interrupted: bool,
}

/// What the learner stage is told before it starts: its `[learner]`
/// table, the run's shapes and seed, its cadences and its checkpointing.
pub struct LearnerSetup {
    pub cfg: crate::learner::Config,
    pub act_dim: usize,
    pub max_action: f32,
    pub seed: u64,
    /// Learner steps between evaluations (0: only at the end).
    pub eval_every: u64,
    pub augment_every: u64,
    /// Whether an augmenter runs (snapshots and ticks are sent).
    pub augmenting: bool,
    /// How batches, ticks and augmentations are handed over; under the
    /// every-batch schedule, after each update a snapshot, then this
    /// minibatch augmented and in the store before the next update.
    pub mode: Mode,
    pub threads: usize,
    pub max_seconds: Option<f64>,
    pub checkpoint_every: u64,
    /// `checkpoint.safetensors` and the metadata saved with it.
    pub save_path: PathBuf,
    pub save_extra: Vec<(&'static str, String)>,
    pub cx: CheckpointCtx,
    pub restore: Option<LearnerRestore>,
}

/// Trains the agent and drives snapshots, ticks, evaluations and
/// checkpoints.
pub struct LearnerStage {
    pub setup: LearnerSetup,
    pub ends: LearnerEnds,
}

/// The learner's channel ends: the normaliser and batches in, batch
/// requests out, the store's acknowledgements in, ticks to the augmenter,
/// actors to the evaluator, `train` lines to the metrics sink.
pub struct LearnerEnds {
    pub norm_rx: Receiver<Normalizer>,
    pub batch_rx: Receiver<Batch>,
    pub want_tx: Sender<()>,
    pub ack_rx: Receiver<()>,
    pub tick_tx: Sender<Tick>,
    pub eval_tx: Sender<EvalMsg>,
    pub metric_tx: Sender<MetricEvent>,
}

/// Sums over the steps since the last `train` line.
struct Window {
    /// Critic loss, actor loss, actor updates, mean Q.
    sums: TrainSums,
    /// Learner-specific values (CQL's α, BEAR's MMD, …).
    extra: Vec<(String, f64)>,
    last: Instant,
}

impl Stage for LearnerStage {
    const NAME: &'static str = "learner";
    type Output = LearnerReport;

    fn run(mut self, ctl: &Control) -> StageResult<LearnerReport> {
        let pool = stage_pool(Self::NAME, "learner", self.setup.threads)?;
        let Some(norm) = ctl.recv(&self.ends.norm_rx)? else {
            return Err(Halt::Stopped);
        };
        let od = norm.mean.len();
        let lc = self.setup.cfg.clone();
        let mut agent = Agent::new(&lc, od, self.setup.act_dim, self.setup.max_action, self.setup.seed);
        let mut win = Window { sums: TrainSums::default(), extra: Vec::new(), last: Instant::now() };
        let mut version = 0u64;
        let mut first_step = 1u64;
        let (mut learner_s0, mut wait_s0) = (0.0, 0.0);
        if let Some(r) = self.setup.restore.take() {
            agent.restore_state(&r.agent, &r.dir.join("agent.safetensors"))?;
            if let Some(bytes) = r.snapshot {
                let snap = CriticSnapshot::from_bytes(agent.snapshot(0, norm.clone()), &bytes, &r.dir.join("snapshot.safetensors"))?;
                *self.setup.cx.snapshot.lock() = Some(Arc::new(snap));
            }
            first_step = r.step + 1;
            version = r.snapshot_version;
            win.sums = r.window;
            win.extra = r.extra_sums;
            learner_s0 = r.learner_s;
            wait_s0 = r.wait_s;
        }
        let mut wait = Duration::ZERO;
        // Time spent waiting for the every-batch augmentation.
        let mut augment_wait = Duration::ZERO;
        let t0 = Instant::now();
        win.last = Instant::now();
        let mut steps_done = first_step - 1;
        let mut interrupted = false;
        for step in first_step..=lc.steps {
            let w0 = Instant::now();
            if self.setup.mode.on_request() {
                ctl.send(&self.ends.want_tx, ())?;
            }
            let Some(mut b) = ctl.recv(&self.ends.batch_rx)? else {
                return Err(Halt::Stopped);
            };
            wait += w0.elapsed();
            let stats = pool.install(|| agent.update(&b));
            diverged(&stats, step, &lc)?;
            win.sums.critic_loss += stats.critic_loss;
            win.sums.q += stats.q_mean;
            if let Some(a) = stats.actor_loss {
                win.sums.actor_loss += a;
                win.sums.actor_updates += 1;
            }
            for (k, v) in &stats.extra {
                match win.extra.iter_mut().find(|(name, _)| name == k) {
                    Some(e) => e.1 += v,
                    None => win.extra.push((k.to_string(), *v)),
                }
            }
            ctl.steps.store(step, Ordering::Relaxed);
            let snapshot_now = self.setup.mode.every_batch() || step % lc.snapshot_every == 0;
            if self.setup.augmenting && snapshot_now {
                version += 1;
                let snap = Arc::new(pool.install(|| agent.snapshot(version, norm.clone())));
                *self.setup.cx.snapshot.lock() = Some(snap);
                ctl.snapshots.store(version, Ordering::Relaxed);
            }
            if self.setup.augmenting && self.setup.mode.every_batch() {
                let rows = b.source.take().expect("the sampler keeps the rows under the every-batch schedule");
                let w0 = Instant::now();
                ctl.send(&self.ends.tick_tx, Tick::AugmentRows(rows))?;
                ctl.recv(&self.ends.ack_rx)?.ok_or(Halt::Stopped)?;
                augment_wait += w0.elapsed();
            } else if self.setup.augmenting && version > 0 && step % self.setup.augment_every == 0 {
                self.tick(ctl)?;
            }
            if step % lc.log_every == 0 {
                let elapsed = learner_s0 + t0.elapsed().as_secs_f64();
                let line = train_line(ctl, &mut win, step, lc.log_every, version, &b, elapsed);
                ctl.send(&self.ends.metric_tx, MetricEvent::Train(line))?;
            }
            steps_done = step;
            let time_up = self.setup.max_seconds.is_some_and(|m| t0.elapsed().as_secs_f64() >= m);
            if (self.setup.eval_every > 0 && step % self.setup.eval_every == 0) || step == lc.steps || time_up {
                let req = EvalRequest { step, policy: agent.policy(), normalizer: norm.clone() };
                ctl.send(&self.ends.eval_tx, EvalMsg::Eval(req))?;
            }
            interrupted = crate::pipeline::signal::interrupted() && step < lc.steps && !time_up;
            let ck = self.setup.checkpoint_every;
            if interrupted || (ck > 0 && step % ck == 0 && step < lc.steps && !time_up) {
                let progress = LearnerProgress {
                    step,
                    version,
                    window: win.sums,
                    extra_sums: &win.extra,
                    learner_s: learner_s0 + t0.elapsed().as_secs_f64(),
                    wait_s: wait_s0 + wait.as_secs_f64(),
                };
                let dir = write_run_checkpoint(ctl, &self.setup.cx, &self.ends.tick_tx, &self.ends.eval_tx, &agent, progress)?;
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
            agent.save(&self.setup.save_path, &lc, &norm, &self.setup.save_extra)?;
        }
        Ok(LearnerReport {
            steps: steps_done,
            learner_s,
            wait_s: wait_s0 + wait.as_secs_f64(),
            augment_wait_s: augment_wait.as_secs_f64(),
            interrupted,
        })
    }
}

impl LearnerStage {
    /// Asks the augmenter for a batch: in deterministic mode waits until it
    /// is in the store; otherwise drops (and counts) the tick when the
    /// augmenter is still busy.
    fn tick(&self, ctl: &Control) -> StageResult<()> {
        if self.setup.mode.deterministic() {
            ctl.send(&self.ends.tick_tx, Tick::Augment)?;
            ctl.recv(&self.ends.ack_rx)?.ok_or(Halt::Stopped)?;
            return Ok(());
        }
        match self.ends.tick_tx.try_send(Tick::Augment) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => {
                ctl.ticks_dropped.fetch_add(1, Ordering::Relaxed);
                Ok(())
            }
            Err(TrySendError::Disconnected(_)) => Err(Halt::Stopped),
        }
    }
}

/// The `train` line of `metrics.jsonl` for the window ending at `step`;
/// empties the window and the store's augmentation window.
fn train_line(ctl: &Control, win: &mut Window, step: u64, log_every: u64, version: u64, b: &Batch, elapsed_s: f64) -> serde_json::Value {
    let k = log_every as f64;
    let (mu, me, hists) = {
        let mut st = ctl.aug_stats();
        let r = if st.window_n > 0 {
            (Some(st.window_var / st.window_n as f64), Some(st.window_eps / st.window_n as f64))
        } else {
            (None, None)
        };
        st.window_eps = 0.0;
        st.window_var = 0.0;
        st.window_n = 0;
        (r.0, r.1, std::mem::take(&mut st.window_hists))
    };
    let dt = win.last.elapsed().as_secs_f64().max(1e-9);
    win.last = Instant::now();
    let w = win.sums;
    let mut line = serde_json::json!({
        "kind": "train",
        "step": step,
        "critic_loss": w.critic_loss / k,
        "actor_loss": if w.actor_updates > 0 { Some(w.actor_loss / w.actor_updates as f64) } else { None },
        "q_mean": w.q / k,
        "mean_uncertainty": mu,
        "mean_epsilon": me,
        "store_size": ctl.store_len.load(Ordering::Relaxed),
        "augmented_total": ctl.augmented.load(Ordering::Relaxed),
        "critic_version": version,
        "updates_per_s": k / dt,
        "augmented_fraction_in_batch": b.augmented_rows as f64 / b.n.max(1) as f64,
        "effective_lambda": ctl.effective_lambda(),
        "elapsed_s": elapsed_s,
    });
    for (name, sum) in win.extra.drain(..) {
        line[name.as_str()] = serde_json::json!(sum / k);
    }
    // The window's distributions: medians as scalars, and the half-decade
    // bin counts that TensorBoard shows as histograms.
    let named = hists.named();
    if named.iter().any(|(_, h)| h.total() > 0) {
        for (name, h) in named {
            line[format!("median_{name}").as_str()] = serde_json::json!(h.quantile(0.5));
        }
        line["histograms"] = named.iter().map(|(n, h)| (n.to_string(), serde_json::json!(h.counts.to_vec()))).collect();
    }
    win.sums = TrainSums::default();
    line
}

/// An error when an update's losses are no longer numbers: the run has
/// diverged, and every later step would train on NaN. It names the step
/// and the learning rates, the usual cause.
fn diverged(stats: &crate::learner::UpdateStats, step: u64, lc: &crate::learner::Config) -> Result<(), Halt> {
    let bad =
        [("critic", Some(stats.critic_loss)), ("actor", stats.actor_loss)].into_iter().find(|(_, v)| v.is_some_and(|v| !v.is_finite()));
    match bad {
        Some((what, Some(v))) => {
            let (actor_lr, critic_lr, _) = lc.resolved_shared();
            Err(Halt::Failed(crate::error::Error::Other(format!(
                "learner: the {what} loss is {v} at step {step}: training diverged (learner.actor_lr = {actor_lr}, learner.critic_lr = {critic_lr}; lower them, or check the dataset's rewards)"
            ))))
        }
        _ => Ok(()),
    }
}
