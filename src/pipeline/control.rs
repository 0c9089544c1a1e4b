//! What every stage shares: the stop flag, the first error, the live
//! counters the progress bar reads, and blocking sends and receives that
//! give up promptly once the run is stopping.
//!
//! Every blocking send or receive polls the stop flag every [`POLL`]. The
//! first stage to fail records its error and raises the flag; every other
//! stage then returns [`Halt::Stopped`] within one poll, so a failure stops
//! the whole pipeline in tens of milliseconds and no thread is left waiting.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{Receiver, RecvTimeoutError, SendTimeoutError, Sender};

use crate::error::Error;
use crate::pipeline::resume::{AugSums, RunState};

/// How often a blocked send or receive looks at the stop flag.
pub const POLL: Duration = Duration::from_millis(20);

/// Why a stage stopped without finishing its work.
pub enum Halt {
    /// Another stage failed or a peer hung up; not this stage's error.
    Stopped,
    Failed(Error),
}

impl From<Error> for Halt {
    fn from(e: Error) -> Self {
        Halt::Failed(e)
    }
}

/// What a stage's `run` returns.
pub type StageResult<T> = std::result::Result<T, Halt>;

/// A pipeline stage: a struct holding its parameters and channel ends,
/// consumed by [`Stage::run`] on a thread of its own.
pub trait Stage: Send + 'static {
    /// The thread's name (`uada-NAME`) and the stage named in errors.
    const NAME: &'static str;
    /// What the stage hands back when it finishes.
    type Output: Send + 'static;
    /// Does the stage's work until its inputs end or the run stops.
    fn run(self, ctl: &Control) -> StageResult<Self::Output>;
}

/// State shared by every stage. Each slot has one writer (the stage named
/// on it); the pipeline's diagram ([`crate::pipeline`]) lists its readers.
#[derive(Default)]
pub struct Control {
    stop: AtomicBool,
    error: Mutex<Option<(String, Error)>>,
    /// Learner steps done (written by the learner).
    pub steps: AtomicU64,
    /// Records in the replay store (the store stage).
    pub store_len: AtomicU64,
    /// Augmented records inserted so far (the store stage).
    pub augmented: AtomicU64,
    /// Augmentation ticks the learner could not hand over, augmenter busy
    /// (the learner).
    pub ticks_dropped: AtomicU64,
    /// Critic snapshots published (the learner).
    pub snapshots: AtomicU64,
    /// The latest normalised score (the evaluator).
    last_score_bits: AtomicU64,
    has_score: AtomicBool,
    /// The augmenter's `λ` in force, none before it has augmented (the augmenter).
    lambda: Mutex<Option<f64>>,
    /// Var and ε sums and distributions (the store stage), ‖δ‖'s (the
    /// augmenter); the learner takes the log window.
    aug_stats: Mutex<AugSums>,
}

impl Control {
    /// Counters carried on from a checkpoint's state (zero for a fresh run).
    pub fn resuming(state: Option<&RunState>) -> Control {
        let ctl = Control::default();
        if let Some(st) = state {
            ctl.steps.store(st.step, Ordering::Relaxed);
            ctl.augmented.store(st.augmented, Ordering::Relaxed);
            ctl.ticks_dropped.store(st.ticks_dropped, Ordering::Relaxed);
            ctl.snapshots.store(st.snapshot_version, Ordering::Relaxed);
            *ctl.aug_stats() = st.aug_sums;
            if let Some((_, l)) = st.augmenter_scale {
                ctl.set_effective_lambda(Some(l));
            }
        }
        ctl
    }

    /// Records the augmenter's `λ` in force (relative mode: its last `λ_eff`).
    pub fn set_effective_lambda(&self, l: Option<f64>) {
        *self.lambda.lock().unwrap_or_else(|e| e.into_inner()) = l;
    }

    /// The augmenter's `λ` in force, once it has augmented.
    pub fn effective_lambda(&self) -> Option<f64> {
        *self.lambda.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Whether the run is stopping.
    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Records the first failure and stops every stage.
    pub fn fail(&self, stage: &str, e: Error) {
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some((stage.to_string(), e));
        }
        self.stop.store(true, Ordering::SeqCst);
    }

    /// The first failure, with the stage it happened in.
    pub fn take_error(&self) -> Option<(String, Error)> {
        self.error.lock().unwrap_or_else(|p| p.into_inner()).take()
    }

    /// The sums behind the mean uncertainty and ε (log window and totals).
    pub fn aug_stats(&self) -> MutexGuard<'_, AugSums> {
        self.aug_stats.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Records the latest normalised score for the progress bar.
    pub fn set_score(&self, score: f64) {
        self.last_score_bits.store(score.to_bits(), Ordering::Relaxed);
        self.has_score.store(true, Ordering::Relaxed);
    }

    /// The latest normalised score, once there is one.
    pub fn score(&self) -> Option<f64> {
        self.has_score.load(Ordering::Relaxed).then(|| f64::from_bits(self.last_score_bits.load(Ordering::Relaxed)))
    }

    /// Sends `v`, waiting while the channel is full; [`Halt::Stopped`] when
    /// the run stops or the receiver is gone.
    pub fn send<T>(&self, tx: &Sender<T>, mut v: T) -> StageResult<()> {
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

    /// The next message; `Ok(None)` when every sender is gone (normal end
    /// of stream).
    pub fn recv<T>(&self, rx: &Receiver<T>) -> StageResult<Option<T>> {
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

/// Runs `stage` on a thread of its own. The handle yields the stage's
/// output, or `None` when it stopped or failed (its error, or a panic's
/// message, is then recorded in `ctl` and every other stage stops).
pub fn spawn<S: Stage>(ctl: &Arc<Control>, stage: S) -> crate::error::Result<JoinHandle<Option<S::Output>>> {
    let ctl = ctl.clone();
    std::thread::Builder::new()
        .name(format!("uada-{}", S::NAME))
        .spawn(move || {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| stage.run(&ctl)));
            match r {
                Ok(Ok(v)) => Some(v),
                Ok(Err(Halt::Stopped)) => None,
                Ok(Err(Halt::Failed(e))) => {
                    ctl.fail(S::NAME, e);
                    None
                }
                Err(panic) => {
                    let msg = crate::error::panic_message(panic.as_ref());
                    ctl.fail(S::NAME, Error::Other(format!("internal error (panic): {msg}")));
                    None
                }
            }
        })
        .map_err(|e| Error::Other(format!("cannot start stage {}: {e}", S::NAME)))
}

/// A rayon pool of `threads` named `uada-PREFIX-i`, owned by stage `name`.
pub fn stage_pool(name: &str, prefix: &str, threads: usize) -> StageResult<rayon::ThreadPool> {
    let prefix = format!("uada-{prefix}");
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(move |i| format!("{prefix}-{i}"))
        .build()
        .map_err(|e| Halt::Failed(Error::Other(format!("{name} thread pool: {e}"))))
}

/// Waits while any handle's thread runs and the run is not stopping,
/// calling `tick` every 50 ms (the progress bar).
pub fn supervise(ctl: &Control, running: impl Fn() -> bool, mut tick: impl FnMut()) {
    while running() && !ctl.stopped() {
        tick();
        std::thread::sleep(Duration::from_millis(50));
    }
}
