//! Source stage: streams the dataset's record batches to the store stage.
//!
//! - receives: blocks the store has copied, back for reuse (`spare`);
//! - sends: `Some(block)` per row group or record batch, then `None` at the
//!   end of the file (a source that hangs up without it failed);
//! - checkpoints: none (it finishes before learning starts).
//!
//! Row groups decode in parallel on all cores: nothing else computes until
//! the store holds the originals.

use std::path::PathBuf;

use crossbeam_channel::{Receiver, Sender};

use crate::data::schema::Transitions;
use crate::error::Error;
use crate::pipeline::control::{stage_pool, Control, Stage, StageResult};

/// Streams the dataset's blocks to the store stage (see the module doc for
/// its channels).
pub struct Source {
    pub path: PathBuf,
    /// Rows per record batch on the Arrow path.
    pub batch_rows: usize,
    pub ends: SourceEnds,
}

/// The source's channel ends: record blocks out (`None` ends the
/// dataset), spent blocks back from the store.
pub struct SourceEnds {
    pub tx: Sender<Option<Transitions>>,
    pub spare: Receiver<Transitions>,
}

impl Stage for Source {
    const NAME: &'static str = "source";
    type Output = ();

    fn run(self, ctl: &Control) -> StageResult<()> {
        let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        let pool = stage_pool(Self::NAME, "source", threads)?;
        let mut halted = None;
        let r = pool.install(|| {
            let spare = || self.ends.spare.try_recv().ok();
            crate::data::io::for_each_block_recycling(&self.path, self.batch_rows, threads, spare, |block| {
                match ctl.send(&self.ends.tx, Some(block)) {
                    Ok(()) => Ok(()),
                    Err(h) => {
                        halted = Some(h);
                        Err(Error::Other("stopped".into()))
                    }
                }
            })
        });
        if let Some(h) = halted {
            return Err(h);
        }
        r?;
        ctl.send(&self.ends.tx, None)?;
        Ok(())
    }
}
