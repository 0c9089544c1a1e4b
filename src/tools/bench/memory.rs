//! The peak-memory row: a whole `uada run` in a child process.

use std::path::Path;

use super::row::{row, BenchRow};
use crate::data::io::{self, WriteOptions};
use crate::error::Result;

/// Peak RSS of a whole `uada run` over an `n`-row Pendulum dataset with
/// `augmented_capacity = n`, against the bytes of the stored columns. The
/// run uses the Gaussian augmenter with large batches so the augmented region
/// fills (and turns over) within a short run; memory depends on the region's
/// size, not on the method.
pub(super) fn peak_memory_row(exe: &Path, scratch: &Path, n: usize) -> Result<BenchRow> {
    let data = scratch.join(format!("memory-{n}.parquet"));
    if !data.exists() {
        let (t, meta) = crate::tools::collect::collect("Pendulum-v1", crate::tools::collect::Behavior::Medium, n, 5)?;
        io::write_transitions(&data, &t, &meta, WriteOptions::default())?;
    }
    let steps = (3 * n).div_ceil(8192).max(10);
    let cfg = format!(
        "name = \"bench-memory\"\n[dataset]\npath = \"{}\"\n[store]\naugmented_capacity = {n}\n[augment]\nmethod = \"gaussian\"\nbatch_size = 8192\n[learner]\nsteps = {steps}\nhidden = [64, 64]\nsnapshot_every = 1\n[eval]\nevery = 0\nepisodes = 2\n[output]\nwrite_augmented = false\n",
        data.display()
    );
    let cfg_path = scratch.join("memory.toml");
    std::fs::write(&cfg_path, cfg).map_err(|e| crate::Error::io(&cfg_path, e))?;
    let out = scratch.join("memory-run");
    let status = std::process::Command::new(exe)
        .args(["run", &cfg_path.display().to_string(), "--out", &out.display().to_string(), "--quiet"])
        .stdout(std::process::Stdio::null())
        .status()
        .map_err(|e| crate::Error::io(exe, e))?;
    if !status.success() {
        return Err(crate::Error::Other(format!("the memory run failed ({status})")));
    }
    let summary_path = out.join("summary.json");
    let text = std::fs::read(&summary_path).map_err(|e| crate::Error::io(&summary_path, e))?;
    let s: crate::pipeline::RunSummary = serde_json::from_slice(&text).map_err(|e| crate::Error::Other(e.to_string()))?;
    let (peak, cols) = (s.peak_rss_bytes.unwrap_or(0) as f64, s.store_column_bytes.unwrap_or(1) as f64);
    let mut r = row(format!("peak RSS / stored column bytes ({n} rows, capacity {n})"), peak / cols, "ratio");
    r.note = format!(
        "peak {:.0} MiB, columns {:.0} MiB, {} augmented held of {} made",
        peak / 1048576.0,
        cols / 1048576.0,
        s.augmented_held,
        s.augmented_total
    );
    Ok(r)
}
