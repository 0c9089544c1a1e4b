//! The replay parts: the augmented region of the store as Parquet
//! segments, in insertion order (see [`crate::pipeline::resume`] for what a
//! checkpoint holds).
//!
//! The augmented sink writes every augmented record to the part it has
//! open and closes that part at every checkpoint. With `write_augmented =
//! true` the parts are kept whole, since they become `augmented.parquet`
//! at the end. With `write_augmented = false` only the store's region
//! matters (its newest `held` records), so at every checkpoint the sink
//! [`compact`]s the parts to that region and
//! [`crate::pipeline::resume::prune_parts`] removes what no kept checkpoint
//! lists. An every-batch cell on hopper-medium (batch 1024,
//! a 200k-record region) then carries one part of the region's 200k records
//! (about 20 MB) instead of the 5M records made since the last checkpoint
//! (about 760 MB at 27.7k steps before compaction), small enough to commit
//! with the checkpoint, so an unfinished augmenting grid cell continues on
//! a fresh clone. The rewrite decodes only the row groups that hold the
//! region (16k rows each): a few seconds a checkpoint.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::data::io::{TransitionReader, TransitionWriter, WriteOptions};
use crate::data::schema::{DatasetMeta, Transitions};
use crate::error::{Error, Result};

/// The replay parts' folder.
pub fn parts_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("replay")
}

/// Rows per row group of a replay part.
pub const PART_ROW_GROUP_ROWS: usize = 16 * 1024;

/// One closed replay part.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PartInfo {
    pub name: String,
    /// Insertion index of its first record.
    pub first: u64,
    pub rows: u64,
    pub bytes: u64,
    pub crc32: u32,
}

/// Removes every file in the parts folder that `keep` does not list
/// (parts written after the checkpoint resumed from, half-written parts).
pub fn clean_parts(run_dir: &Path, keep: &[PartInfo]) -> Result<()> {
    remove_where(run_dir, |name| !keep.iter().any(|p| p.name == name))
}

/// Removes the files of the parts folder whose names `remove` picks (no
/// folder: nothing to do; a file already gone is not an error).
pub(crate) fn remove_where(run_dir: &Path, remove: impl Fn(&str) -> bool) -> Result<()> {
    let dir = parts_dir(run_dir);
    let rd = match std::fs::read_dir(&dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(Error::io(&dir, e)),
    };
    for entry in rd {
        let entry = entry.map_err(|e| Error::io(&dir, e))?;
        if remove(&entry.file_name().to_string_lossy()) {
            let path = entry.path();
            match std::fs::remove_file(&path) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(Error::io(&path, e)),
            }
        }
    }
    Ok(())
}

/// The newest `held` records of the parts, oldest first.
pub fn read_tail(run_dir: &Path, parts: &[PartInfo], held: u64, obs_dim: usize, act_dim: usize) -> Result<Transitions> {
    let mut need = held;
    let mut from = parts.len();
    while need > 0 && from > 0 {
        from -= 1;
        need = need.saturating_sub(parts[from].rows);
    }
    let total: u64 = parts[from..].iter().map(|p| p.rows).sum();
    let skip = total.saturating_sub(held) as usize;
    let mut out = Transitions::with_capacity(obs_dim, act_dim, held as usize);
    let mut seen = 0usize;
    for p in &parts[from..] {
        let path = parts_dir(run_dir).join(&p.name);
        for block in TransitionReader::open(&path)? {
            let block = block?;
            for i in 0..block.len() {
                if seen >= skip {
                    out.push_from(&block, i);
                }
                seen += 1;
            }
        }
    }
    if out.len() as u64 != held {
        return Err(Error::Checkpoint {
            path: parts_dir(run_dir),
            message: format!("the replay parts hold {} of the {held} records the checkpoint needs", out.len()),
        });
    }
    Ok(out)
}

/// Joins the parts into one file at `out` (a rename when there is one part).
pub fn merge_parts(run_dir: &Path, parts: &[PartInfo], out: &Path, meta: &DatasetMeta, obs_dim: usize, act_dim: usize) -> Result<()> {
    let opts = WriteOptions { provenance: true, ..WriteOptions::default() };
    if parts.len() == 1 {
        let from = parts_dir(run_dir).join(&parts[0].name);
        return std::fs::rename(&from, out).map_err(|e| Error::io(out, e));
    }
    let mut w = TransitionWriter::create(out, meta, obs_dim, act_dim, opts)?;
    for p in parts {
        let path = parts_dir(run_dir).join(&p.name);
        for block in TransitionReader::open(&path)? {
            w.write(&block?)?;
        }
    }
    w.finish()?;
    Ok(())
}

/// A part being written: a hidden temporary file until [`PartWriter::close`].
pub struct PartWriter {
    writer: TransitionWriter,
    name: String,
    path: PathBuf,
    first: u64,
}

impl PartWriter {
    /// Starts the part whose first record has insertion index `first`
    /// (named by it, so a compacted part never takes an existing name).
    pub fn create(run_dir: &Path, first: u64, meta: &DatasetMeta, obs_dim: usize, act_dim: usize) -> Result<Self> {
        let dir = parts_dir(run_dir);
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        let name = format!("part-{first:015}.parquet");
        let path = dir.join(&name);
        // Small row groups: the writer buffers one row group in memory, and a
        // part stays open until the next checkpoint (a 128k-row group held
        // ~26 MB here and showed as growth in the soak).
        let opts = WriteOptions { provenance: true, row_group_rows: PART_ROW_GROUP_ROWS, ..WriteOptions::default() };
        let writer = TransitionWriter::create(&path, meta, obs_dim, act_dim, opts)?;
        Ok(PartWriter { writer, name, path, first })
    }

    /// Appends records.
    pub fn write(&mut self, t: &Transitions) -> Result<()> {
        self.writer.write(t)
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.writer.rows()
    }

    /// Closes, syncs and renames the part into place; returns what a checkpoint lists.
    pub fn close(self) -> Result<PartInfo> {
        let rows = self.writer.finish()?;
        let (bytes, crc32) = crate::data::io::file_crc32(&self.path)?;
        if let Ok(f) = std::fs::File::open(self.path.parent().unwrap_or(Path::new("."))) {
            let _ = f.sync_all();
        }
        Ok(PartInfo { name: self.name, first: self.first, rows, bytes, crc32 })
    }
}

/// The parts reduced to the newest `held` records: parts wholly older are
/// dropped from the list, and the part the region starts inside is
/// rewritten from the region's first record on (as a new part named by
/// that record; the old file stays for the checkpoints that list it until
/// [`crate::pipeline::resume::prune_parts`]). Records and their order are
/// unchanged, so the store rebuilt from the result is the same.
pub fn compact(run_dir: &Path, parts: Vec<PartInfo>, held: u64, meta: &DatasetMeta) -> Result<Vec<PartInfo>> {
    let total = parts.last().map(|p| p.first + p.rows).unwrap_or(0);
    let start = total.saturating_sub(held);
    let mut out = Vec::with_capacity(parts.len());
    for p in parts {
        if p.first + p.rows <= start || p.rows == 0 {
            continue;
        }
        if p.first >= start {
            out.push(p);
            continue;
        }
        out.push(rewrite_from(run_dir, &p, start, meta)?);
    }
    Ok(out)
}

/// Writes the records of part `p` from insertion index `start` on as a new part.
fn rewrite_from(run_dir: &Path, p: &PartInfo, start: u64, meta: &DatasetMeta) -> Result<PartInfo> {
    let path = parts_dir(run_dir).join(&p.name);
    let groups = TransitionReader::row_group_rows(&path)?;
    let mut skip = start - p.first;
    let mut first_group = 0;
    while first_group < groups.len() && groups[first_group] <= skip {
        skip -= groups[first_group];
        first_group += 1;
    }
    let wanted: Vec<usize> = (first_group..groups.len()).collect();
    let reader = TransitionReader::open_groups(&path, PART_ROW_GROUP_ROWS, Some(&wanted))?;
    let mut writer = PartWriter::create(run_dir, start, meta, reader.obs_dim(), reader.act_dim())?;
    for block in reader {
        let block = block?;
        let from = (skip as usize).min(block.len());
        skip -= from as u64;
        if from == 0 {
            writer.write(&block)?;
        } else if from < block.len() {
            let mut rest = Transitions::with_capacity(block.obs_dim, block.act_dim, block.len() - from);
            (from..block.len()).for_each(|i| rest.push_from(&block, i));
            writer.write(&rest)?;
        }
    }
    let info = writer.close()?;
    if info.first + info.rows != p.first + p.rows {
        return Err(Error::Checkpoint {
            path,
            message: format!("compacting it from record {start} wrote {} records; expected {}", info.rows, p.first + p.rows - start),
        });
    }
    Ok(info)
}
