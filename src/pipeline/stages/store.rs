//! Store stage: owns ingestion into the replay store.
//!
//! - receives: the source's blocks until its `None`, then the augmenter's
//!   messages;
//! - sends: each copied source block back to the source for reuse; the
//!   state normaliser (fitted on the originals) to the sampler and the
//!   learner once the store is built; every augmented block, after
//!   inserting it, to the augmented sink; in deterministic mode and under
//!   the every-batch schedule an acknowledgement per augmenter message;
//! - checkpoints: adds the store's counters, the augmented total and the
//!   augmentation sums to the barrier's cut and passes it to the sink.
//!
//! On resume the augmented region is rebuilt from the checkpoint's replay
//! parts before the normaliser goes out, so nothing samples a partial store.

use std::path::PathBuf;
use std::sync::atomic::Ordering;

use crossbeam_channel::{Receiver, Sender};

use crate::data::io::TransitionReader;
use crate::data::schema::Transitions;
use crate::error::Error;
use crate::pipeline::control::{Control, Halt, Stage, StageResult};
use crate::pipeline::messages::AugMsg;
use crate::pipeline::resume::{self, PartInfo};
use crate::replay::{Normalizer, ReplayStore};

use crate::pipeline::mode::Mode;
use crate::pipeline::shared::SharedStore;

/// What a resumed run restores into the augmented region.
pub struct StoreRestore {
    /// The checkpoint folder (named in errors).
    pub dir: PathBuf,
    pub parts: Vec<PartInfo>,
    pub held: u64,
    pub inserted: u64,
    pub evicted: u64,
}

/// Builds the replay store from the source's blocks, then inserts the
/// augmenter's blocks and forwards them to the augmented sink.
pub struct StoreStage {
    pub store: SharedStore,
    /// The dataset (its row count sizes the originals once).
    pub path: PathBuf,
    /// Augmented records kept (default: the number of originals).
    pub capacity: Option<usize>,
    /// Track each record's next action (the learner needs `a'`).
    pub next_actions: bool,
    pub run_dir: PathBuf,
    pub restore: Option<StoreRestore>,
    /// Acknowledge each augmenter message once inserted (lock step and
    /// the every-batch schedule, where the learner waits for it).
    pub mode: Mode,
    pub ends: StoreEnds,
}

/// The store stage's channel ends: record blocks in from the source and
/// spent ones back, augmented blocks in and on to the augmented sink, the
/// normaliser out (sampler, learner), acknowledgements to the learner.
pub struct StoreEnds {
    pub src_rx: Receiver<Option<Transitions>>,
    pub spare_tx: Sender<Transitions>,
    pub aug_rx: Receiver<AugMsg>,
    pub sink_tx: Sender<AugMsg>,
    pub norm_txs: Vec<Sender<Normalizer>>,
    pub ack_tx: Sender<()>,
}

impl Stage for StoreStage {
    const NAME: &'static str = "store";
    type Output = ();

    fn run(self, ctl: &Control) -> StageResult<()> {
        let originals = self.load_originals(ctl)?;
        let norm = Normalizer::fit(&originals);
        let cap = self.capacity.unwrap_or(originals.len());
        let (od, ad) = (originals.obs_dim, originals.act_dim);
        let mut s = ReplayStore::new(originals, cap);
        if self.next_actions {
            s.track_next_actions();
        }
        if let Some(r) = &self.restore {
            let records = resume::read_tail(&self.run_dir, &r.parts, r.held, od, ad)?;
            s.restore_augmented(&records, r.inserted, r.evicted).map_err(|message| Error::Checkpoint { path: r.dir.clone(), message })?;
        }
        ctl.store_len.store(s.len() as u64, Ordering::Relaxed);
        *self.store.write() = Some(s);
        for tx in &self.ends.norm_txs {
            ctl.send(tx, norm.clone())?;
        }
        let StoreStage { store, mode, ends: StoreEnds { aug_rx, sink_tx, ack_tx, norm_txs, .. }, .. } = self;
        drop(norm_txs);
        while let Some(msg) = ctl.recv(&aug_rx)? {
            match msg {
                AugMsg::Block(block) => {
                    insert(ctl, &store, &block);
                    ctl.send(&sink_tx, AugMsg::Block(block))?;
                    if mode.acknowledge() {
                        ctl.send(&ack_tx, ())?;
                    }
                }
                AugMsg::Skipped => {
                    if mode.acknowledge() {
                        ctl.send(&ack_tx, ())?;
                    }
                }
                AugMsg::Barrier(mut b) => {
                    {
                        let guard = store.read();
                        let s = guard.as_ref().expect("store built before a checkpoint");
                        b.cut.inserted = s.inserted();
                        b.cut.evicted = s.evicted();
                        b.cut.held = s.augmented_len() as u64;
                    }
                    b.cut.augmented = ctl.augmented.load(Ordering::Relaxed);
                    b.cut.sums = *ctl.aug_stats();
                    ctl.send(&sink_tx, AugMsg::Barrier(b))?;
                }
            }
        }
        Ok(())
    }
}

impl StoreStage {
    /// Copies the source's blocks into one table sized from the file's row
    /// count, so loading never reallocates (peak memory stays at the data's size).
    fn load_originals(&self, ctl: &Control) -> StageResult<Transitions> {
        let total = TransitionReader::open(&self.path).map(|r| r.total_rows() as usize).unwrap_or(0);
        let mut originals: Option<Transitions> = None;
        loop {
            match ctl.recv(&self.ends.src_rx)? {
                Some(Some(block)) => {
                    let o =
                        originals.get_or_insert_with(|| Transitions::with_capacity(block.obs_dim, block.act_dim, total.max(block.len())));
                    o.extend(&block);
                    let _ = self.ends.spare_tx.try_send(block);
                }
                Some(None) => break,
                // the source hung up without finishing: it failed
                None => return Err(Halt::Stopped),
            }
        }
        match originals {
            Some(o) if !o.is_empty() => Ok(o),
            _ => Err(Halt::Failed(Error::Dataset {
                path: self.path.clone(),
                message: "the dataset is empty; expected at least one transition".into(),
            })),
        }
    }
}

/// Inserts an augmented block and adds it to the counters and sums.
fn insert(ctl: &Control, store: &SharedStore, block: &Transitions) {
    {
        let mut guard = store.write();
        let s = guard.as_mut().expect("store built before augmentation");
        s.insert_augmented(block);
        ctl.store_len.store(s.len() as u64, Ordering::Relaxed);
    }
    ctl.augmented.fetch_add(block.len() as u64, Ordering::Relaxed);
    let mut st = ctl.aug_stats();
    let e: f64 = block.epsilon.iter().map(|&v| v as f64).sum();
    let u: f64 = block.uncertainty.iter().map(|&v| v as f64).sum();
    st.window_eps += e;
    st.window_var += u;
    st.window_n += block.len() as u64;
    st.total_eps += e;
    st.total_var += u;
    st.total_n += block.len() as u64;
    for (&v, &eps) in block.uncertainty.iter().zip(&block.epsilon) {
        st.var_hist.add(v as f64);
        st.eps_hist.add(eps as f64);
        st.window_hists.uncertainty.add(v as f64);
        st.window_hists.epsilon.add(eps as f64);
    }
}
