//! Augmenter stage: one augmented batch per tick.
//!
//! - receives: ticks from the learner, each asking for a batch sampled here
//!   or (every-batch schedule) carrying the learner's minibatch;
//! - sends: per tick, the augmented block of `batch` sampled rows or of the
//!   learner's rows, augmented with the latest critic snapshot on its own
//!   rayon pool (or `Skipped` when no snapshot exists yet), to the store stage;
//! - checkpoints: adds its generator state and batch counter to the
//!   barrier's cut and passes it on.

use crossbeam_channel::{Receiver, Sender};

use crate::augment::Augmenter;
use crate::nn::MaskRng;
use crate::pipeline::control::{stage_pool, Control, Stage, StageResult};
use crate::pipeline::messages::{AugMsg, Tick};

use crate::pipeline::shared::{SharedStore, SnapshotSlot};

/// Publishes the λ in force and counts each new record's step length
/// `‖T(s) − s‖` in normalised state units (before the block goes on, so a
/// checkpoint barrier behind it finds it counted).
fn record(
    ctl: &Control,
    augmenter: &Augmenter,
    snap: &crate::learner::CriticSnapshot,
    src: &crate::data::schema::Transitions,
    out: &crate::data::schema::Transitions,
) {
    ctl.set_effective_lambda(augmenter.effective_lambda());
    if out.is_empty() {
        return;
    }
    let mut st = ctl.aug_stats();
    for i in 0..out.len() {
        let d = snap.normalizer.distance(out.obs_row(i), src.obs_row(i));
        st.delta_hist.add(d);
        st.window_hists.delta.add(d);
    }
}

/// Augments one sampled batch per learner tick with the latest snapshot.
pub struct AugmenterStage {
    pub augmenter: Augmenter,
    /// Draws the rows of each batch from the store.
    pub rng: MaskRng,
    pub store: SharedStore,
    pub snapshot: SnapshotSlot,
    /// Rows per augmented batch.
    pub batch: usize,
    pub threads: usize,
    pub ends: AugmenterEnds,
}

/// The augmenter's channel ends: the learner's ticks in, augmented blocks
/// (and barriers) out to the store.
pub struct AugmenterEnds {
    pub tick_rx: Receiver<Tick>,
    pub aug_tx: Sender<AugMsg>,
}

impl Stage for AugmenterStage {
    const NAME: &'static str = "augmenter";
    type Output = ();

    fn run(mut self, ctl: &Control) -> StageResult<()> {
        let pool = stage_pool(Self::NAME, "augment", self.threads)?;
        while let Some(tick) = ctl.recv(&self.ends.tick_rx)? {
            match tick {
                Tick::Barrier(mut b) => {
                    b.cut.aug_rng = self.rng.state();
                    b.cut.aug_batches = self.augmenter.batches();
                    b.cut.aug_scale = self.augmenter.scale();
                    ctl.send(&self.ends.aug_tx, AugMsg::Barrier(b))?;
                }
                Tick::Augment => {
                    let Some(snap) = self.snapshot.lock().clone() else {
                        ctl.send(&self.ends.aug_tx, AugMsg::Skipped)?;
                        continue;
                    };
                    let (src, ids) = {
                        let guard = self.store.read();
                        let s = guard.as_ref().expect("store built before augmentation");
                        s.sample(self.batch, &mut self.rng, None)
                    };
                    let out = pool.install(|| self.augmenter.augment(&snap, &src, &ids));
                    record(ctl, &self.augmenter, &snap, &src, &out);
                    ctl.send(&self.ends.aug_tx, AugMsg::Block(out))?;
                }
                Tick::AugmentRows(rows) => {
                    let Some(snap) = self.snapshot.lock().clone() else {
                        ctl.send(&self.ends.aug_tx, AugMsg::Skipped)?;
                        continue;
                    };
                    let (src, ids) = *rows;
                    let out = pool.install(|| self.augmenter.augment(&snap, &src, &ids));
                    record(ctl, &self.augmenter, &snap, &src, &out);
                    ctl.send(&self.ends.aug_tx, AugMsg::Block(out))?;
                }
            }
        }
        Ok(())
    }
}
