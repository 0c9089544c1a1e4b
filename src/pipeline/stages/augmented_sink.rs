//! Augmented sink: writes every augmented record to the replay parts, in
//! insertion order.
//!
//! - receives: augmented blocks (after the store inserted them);
//! - sends: at a checkpoint barrier, the completed cut (with every closed
//!   part) to the learner;
//! - checkpoints: closes the part being written, so a checkpoint lists
//!   exactly the parts that hold every record inserted before it (with
//!   `compact`, only the store's region of them: [`crate::pipeline::parts::compact`]);
//! - finishes: returns every part and the metadata of `augmented.parquet`.

use std::path::PathBuf;

use crossbeam_channel::Receiver;

use crate::data::schema::DatasetMeta;
use crate::pipeline::control::{Control, Stage, StageResult};
use crate::pipeline::messages::{AugMsg, Barrier};
use crate::pipeline::parts::{self, PartInfo, PartWriter};

/// Writes augmented records to the replay parts, closing one per barrier.
pub struct AugmentedSink {
    pub run_dir: PathBuf,
    pub meta: DatasetMeta,
    /// Parts of the checkpoint a resumed run continues from.
    pub parts: Vec<PartInfo>,
    /// Keep only the store's region at each checkpoint (`write_augmented =
    /// false`: no `augmented.parquet` needs the older records).
    pub compact: bool,
    pub sink_rx: Receiver<AugMsg>,
}

impl Stage for AugmentedSink {
    const NAME: &'static str = "augmented-sink";
    type Output = (Vec<PartInfo>, DatasetMeta);

    fn run(self, ctl: &Control) -> StageResult<Self::Output> {
        let AugmentedSink { run_dir, meta, mut parts, compact, sink_rx } = self;
        let mut next = parts.last().map(|p| p.first + p.rows).unwrap_or(0);
        let mut writer: Option<PartWriter> = None;
        while let Some(msg) = ctl.recv(&sink_rx)? {
            match msg {
                AugMsg::Block(block) => {
                    if block.is_empty() {
                        continue;
                    }
                    if writer.is_none() {
                        writer = Some(PartWriter::create(&run_dir, next, &meta, block.obs_dim, block.act_dim)?);
                    }
                    writer.as_mut().expect("opened above").write(&block)?;
                    next += block.len() as u64;
                }
                AugMsg::Skipped => {}
                AugMsg::Barrier(mut b) => {
                    if let Some(w) = writer.take() {
                        parts.push(w.close()?);
                    }
                    if compact {
                        parts = parts::compact(&run_dir, parts, b.cut.held, &meta)?;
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
    }
}
