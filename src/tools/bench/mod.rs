//! `uada bench`: throughput of every stage, each beside a same-run baseline.
//!
//! Every figure is measured in this process, in this run: the network paths
//! are reported as achieved GFLOP/s next to a large-gemm ceiling measured
//! first, and the pipeline's learner rate with augmentation on is reported as
//! a ratio to the rate with it off. Data is synthetic of D4RL shape
//! (obs 17, act 6) unless a row says otherwise; `--quick` shrinks every size.

//!
//! One file per section of the report: [`gemm`] (the ceilings),
//! [`parquet`], [`store`], [`augmenter`], [`every_batch`], [`learner`], [`pipeline`],
//! [`offline`], [`memory`] and [`bridge`] (the Gymnasium bridge); [`row`]
//! (the row type, timing and thread pools), [`reference`] (the peers' scripts
//! and the comparison rows) and [`report`] (the header and the text table).

mod augmenter;
pub mod bridge;
mod every_batch;
mod gemm;
mod learner;
mod memory;
mod offline;
mod parquet;
mod pipeline;
mod reference;
pub mod report;
pub mod row;
mod store;

use std::path::Path;

use crate::error::Result;

pub use report::{machine, to_text};
use row::Pools;
pub use row::{synthetic, BenchRow};

/// Runs the whole table. `scratch` holds temporary files. With `uada_exe`
/// (the `uada` binary), the peak-memory row runs a pipeline in a child
/// process, so its peak RSS is the run's alone.
///
/// The Gymnasium bridge rows run when `gym` names a Python with
/// `gymnasium[mujoco]` and an environment id (Hopper-v5 by default).
/// `(quick, progress, only)`: the short table, a line on stderr as each
/// section ends, and `only`, which names one of [`SECTIONS`] to run alone (after the
/// matrix-multiply rows, which every run has: they set the ceilings and
/// the peak the other rows are read against); what it needs from the
/// sections before it is built without their rows.
pub fn run_all(
    (quick, progress, only): (bool, bool, Option<&str>),
    scratch: &Path,
    dataset: &Path,
    uada_exe: Option<&Path>,
    reference: Option<&Path>,
    jax: Option<&Path>,
    gym: Option<(&str, &str)>,
) -> Result<Vec<BenchRow>> {
    std::fs::create_dir_all(scratch).map_err(|e| crate::Error::io(scratch, e))?;
    if let Some(o) = only {
        if !SECTIONS.contains(&o) {
            return Err(crate::Error::config(format!("--only: unknown section `{o}`; expected one of {}", SECTIONS.join(", "))));
        }
    }
    let want = |name: &str| only.is_none_or(|o| o == name);
    let pools = Pools::new();
    let mut rows = Vec::new();
    // rows of a section run only for what a later one needs
    let mut unused = Vec::new();
    let total = 1 + SECTIONS.iter().filter(|s| want(s)).count()
        - usize::from(uada_exe.is_none() && want("memory"))
        - usize::from(gym.is_none() && want("bridge"));
    let mut sec = Sections::new(total, progress);
    let limits = gemm::gemm_rows(&pools, quick, &mut rows);
    sec.done("matrix multiply");
    let data = if want("parquet") {
        let d = parquet::parquet_rows(&pools, quick, scratch, reference, &mut rows);
        sec.done("Parquet");
        d
    } else {
        parquet::bench_data(quick)
    };
    let store = store::store_rows(quick, &data, if want("store") { &mut rows } else { &mut unused });
    if want("store") {
        sec.done("store");
    }
    let mut peers = reference::Peers { cpus: pools.cpus, reference, jax: jax.or(reference), done: Vec::new() };
    let norm = if want("augmenter") {
        let n = augmenter::augmenter_rows(&pools, quick, &data, limits, &mut peers, &mut rows)?;
        sec.done("augmenter");
        n
    } else {
        crate::replay::Normalizer::fit(&data)
    };
    if want("every-batch") {
        every_batch::every_batch_rows(&pools, quick, limits, &mut peers, &mut rows)?;
        sec.done("every-batch step");
    }
    if want("learners") {
        learner::learner_rows(&pools, quick, &store, &norm, limits, peers, &mut rows);
        sec.done("learners");
    } else {
        reference::beside_rows(peers.done, &mut rows);
    }
    // the offline rows read the checkpoint the pipeline rows write
    if want("pipeline") || want("offline") {
        pipeline::pipeline_rows(quick, scratch, dataset, if want("pipeline") { &mut rows } else { &mut unused })?;
        if want("pipeline") {
            sec.done("pipeline");
        }
    }
    if want("offline") {
        offline::offline_rows(&pools, quick, scratch, dataset, &mut rows)?;
        sec.done("offline augmentation");
    }
    if let (Some(exe), true) = (uada_exe, want("memory")) {
        rows.push(memory::peak_memory_row(exe, scratch, if quick { 50_000 } else { 1_000_000 })?);
        sec.done("peak memory");
    }
    if let (Some((python, id)), true) = (gym, want("bridge")) {
        bridge::bridge_rows(quick, python, id, &mut rows)?;
        sec.done("Gymnasium bridge");
    }
    Ok(rows)
}

/// The sections `--only` can name, in the order they run.
pub const SECTIONS: &[&str] = &["parquet", "store", "augmenter", "every-batch", "learners", "pipeline", "offline", "memory", "bridge"];

/// A line on stderr as each section of the bench ends: sections done,
/// elapsed, and the time left at the mean section time so far (sections
/// differ, so this is a rough guide).
struct Sections {
    total: usize,
    done: usize,
    started: std::time::Instant,
    show: bool,
}

impl Sections {
    fn new(total: usize, show: bool) -> Sections {
        Sections { total, done: 0, started: std::time::Instant::now(), show }
    }

    fn done(&mut self, name: &str) {
        self.done += 1;
        if self.show {
            let secs = self.started.elapsed().as_secs_f64();
            let left = secs / self.done as f64 * self.total.saturating_sub(self.done) as f64;
            eprintln!(
                "bench: {}/{} sections ({name} done) | elapsed {} | ETA {} at the mean section time",
                self.done,
                self.total,
                crate::progress::hms(secs),
                crate::progress::hms(left)
            );
        }
    }
}
