//! Augmented sink: writes every augmented record to the replay parts, in
//! insertion order.
//!
//! - receives: augmented blocks (after the store inserted them);
//! - sends: at a checkpoint barrier, the completed cut (with every closed
//!   part) to the learner;
//! - writes parts of at most `[output] part_rows` records (about 10 MiB
//!   unset), so no file of a checkpoint outgrows what a repository takes;
//! - checkpoints: closes the part being written, so a checkpoint lists
//!   exactly the parts that hold every record inserted before it (with
//!   `compact`, only the store's region of them: [`crate::pipeline::parts::compact`]);
//! - finishes: returns every part and the metadata of `augmented.parquet`.

use std::path::PathBuf;

use crossbeam_channel::Receiver;

use crate::data::schema::DatasetMeta;
use crate::pipeline::control::{Control, Stage, StageResult};
use crate::pipeline::messages::{AugMsg, Barrier};
use crate::pipeline::parts::{self, PartInfo, PartRoller};

/// Writes augmented records to the replay parts, closing one per barrier.
pub struct AugmentedSink {
    pub run_dir: PathBuf,
    pub meta: DatasetMeta,
    /// Parts of the checkpoint a resumed run continues from.
    pub parts: Vec<PartInfo>,
    /// Keep only the store's region at each checkpoint (`write_augmented =
    /// false`: no `augmented.parquet` needs the older records).
    pub compact: bool,
    /// Most records a part holds (`[output] part_rows`; unset: about 10 MiB,
    /// [`crate::pipeline::parts::default_part_rows`]).
    pub part_rows: Option<u64>,
    pub sink_rx: Receiver<AugMsg>,
}

impl Stage for AugmentedSink {
    const NAME: &'static str = "augmented-sink";
    type Output = (Vec<PartInfo>, DatasetMeta);

    fn run(self, ctl: &Control) -> StageResult<Self::Output> {
        let AugmentedSink { run_dir, meta, mut parts, compact, part_rows, sink_rx } = self;
        let next = parts.last().map(|p| p.first + p.rows).unwrap_or(0);
        let mut roller = PartRoller::new(&run_dir, &meta, next, part_rows);
        while let Some(msg) = ctl.recv(&sink_rx)? {
            match msg {
                AugMsg::Block(block) => roller.write(&block)?,
                AugMsg::Skipped => {}
                AugMsg::Barrier(mut b) => {
                    parts.extend(roller.close()?);
                    if compact {
                        parts = parts::compact(&run_dir, parts, b.cut.held, &meta, part_rows)?;
                    }
                    b.cut.parts = parts.clone();
                    let Barrier { cut, reply } = *b;
                    ctl.send(&reply, cut)?;
                }
            }
        }
        parts.extend(roller.close()?);
        Ok((parts, meta))
    }
}
