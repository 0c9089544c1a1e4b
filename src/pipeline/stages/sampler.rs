//! Sampler stage: draws learner minibatches from the replay store.
//!
//! - receives: the state normaliser from the store stage (once); in
//!   deterministic mode and under the every-batch schedule one request per
//!   batch from the learner;
//! - sends: normalised [`Batch`]es to the learner, prefetching up to the
//!   channel's capacity when free-running (under the every-batch schedule
//!   on request, with their raw rows and ids: a prefetched batch would
//!   miss the augmented rows of the batches before it by a number of steps
//!   that depends on timing, and runs would not repeat);
//! - checkpoints: nothing to do; its generator is shared, and the learner
//!   records its state.
//!
//! It ends when the learner hangs up.

use crossbeam_channel::{Receiver, Sender};

use crate::data::schema::Transitions;
use crate::pipeline::control::{Control, Halt, Stage, StageResult};
use crate::replay::{Batch, Normalizer};

use crate::pipeline::mode::Mode;
use crate::pipeline::shared::{SharedRng, SharedStore};

/// Draws normalised learner batches from the store.
pub struct Sampler {
    pub store: SharedStore,
    pub rng: SharedRng,
    /// Rows per learner batch.
    pub batch: usize,
    /// Fixed share of augmented rows per batch (`None`: uniform).
    pub fraction: Option<f64>,
    /// Fill each batch's `next_action` (the learner's loss needs `a'`; the
    /// store tracks it).
    pub next_actions: bool,
    /// Draw a batch only when the learner asks for one (lock step, every
    /// batch); keep each batch's raw rows and ids (every batch).
    pub mode: Mode,
    pub ends: SamplerEnds,
}

/// The sampler's channel ends: the normaliser in, the learner's requests
/// in, batches out.
pub struct SamplerEnds {
    pub norm_rx: Receiver<Normalizer>,
    pub want_rx: Receiver<()>,
    pub batch_tx: Sender<Batch>,
}

impl Stage for Sampler {
    const NAME: &'static str = "sampler";
    type Output = ();

    fn run(self, ctl: &Control) -> StageResult<()> {
        let Some(norm) = ctl.recv(&self.ends.norm_rx)? else {
            return Err(Halt::Stopped);
        };
        let mut buf = Transitions::default();
        let mut ids = Vec::new();
        let mut next = Vec::new();
        loop {
            if self.mode.on_request() && ctl.recv(&self.ends.want_rx)?.is_none() {
                // the learner finished and hung up
                return Ok(());
            }
            {
                let guard = self.store.read();
                let s = guard.as_ref().expect("store built before sampling");
                let mut rng = self.rng.lock();
                s.sample_into(self.batch, &mut rng, self.fraction, &mut buf, &mut ids);
                if self.next_actions {
                    s.next_actions_into(&ids, &mut next);
                }
            }
            let mut b = Batch::from_transitions(&buf, &norm);
            if self.next_actions {
                b.next_action.clone_from(&next);
            }
            if self.mode.every_batch() {
                b.source = Some(Box::new((buf.clone(), ids.clone())));
            }
            match ctl.send(&self.ends.batch_tx, b) {
                Ok(()) => {}
                // the learner finished and hung up
                Err(Halt::Stopped) if !ctl.stopped() => return Ok(()),
                Err(h) => return Err(h),
            }
        }
    }
}
