//! The replay parts: the augmented region of the store as Parquet
//! segments, in insertion order (see [`crate::pipeline::resume`] for what a
//! checkpoint holds).
//!
//! The augmented sink writes every augmented record to parts of at most
//! `[output] part_rows` records ([`default_part_rows`]: about 10 MiB) and
//! closes the one it has open at every checkpoint. With `write_augmented =
//! true` the parts are kept whole, since they become `augmented.parquet`
//! at the end. With `write_augmented = false` only the store's region
//! matters (its newest `held` records), so at every checkpoint the sink
//! [`compact`]s the parts to that region and
//! [`crate::pipeline::resume::prune_parts`] removes what no kept checkpoint
//! lists. An every-batch cell on hopper-medium (batch 1024, a 200k-record
//! region) then carries the region's 200k records (about 21 MB, in parts
//! of at most 7 MB) instead of the 5M records made since the last
//! checkpoint (about 760 MB at 27.7k steps uncompacted), so an unfinished
//! augmenting grid cell can be committed with its checkpoint and continues
//! on a fresh clone. The size cap matters there: one 200k-record part would
//! be about 21 MB, over the 20 MiB a file may have in this repository.
//! The rewrite decodes only the row groups that hold the region (16k rows
//! each): a few seconds a checkpoint.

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

/// What [`default_part_rows`] sizes a replay part to: half of the 20 MiB
/// a file may have in this repository (and under the limits of the common
/// git hosts), so a checkpoint's files can be committed with room to spare.
pub const PART_TARGET_BYTES: u64 = 10 * 1024 * 1024;

/// Records per replay part unless `[output] part_rows` says otherwise: as
/// many whole row groups as fit in [`PART_TARGET_BYTES`] at the
/// uncompressed width of a record (observation and next observation,
/// action, reward, and 44 bytes of flags and provenance), an upper bound on
/// its width in the file (hopper: 148 bytes uncompressed, 107 written), so
/// 65,536 records a part on hopper (7 MB), 49,152 on halfcheetah.
pub fn default_part_rows(obs_dim: usize, act_dim: usize) -> u64 {
    let group = PART_ROW_GROUP_ROWS as u64;
    (PART_TARGET_BYTES / record_bytes(obs_dim, act_dim) / group).max(1) * group
}

/// A record's uncompressed width in bytes (see [`default_part_rows`]).
fn record_bytes(obs_dim: usize, act_dim: usize) -> u64 {
    4 * (2 * obs_dim + act_dim + 1) as u64 + 44
}

/// Records written as consecutive parts of at most `part_rows` records
/// each, every part named by its first record; the augmented sink writes
/// through one between checkpoints, and [`compact`] rewrites through one.
pub struct PartRoller {
    run_dir: PathBuf,
    meta: DatasetMeta,
    part_rows: Option<u64>,
    next: u64,
    open: Option<PartWriter>,
    closed: Vec<PartInfo>,
}

impl PartRoller {
    /// Parts from insertion index `first` on (`part_rows` unset: [`default_part_rows`]).
    pub fn new(run_dir: &Path, meta: &DatasetMeta, first: u64, part_rows: Option<u64>) -> Self {
        PartRoller { run_dir: run_dir.to_path_buf(), meta: meta.clone(), part_rows, next: first, open: None, closed: Vec::new() }
    }

    /// Insertion index of the next record written.
    pub fn next(&self) -> u64 {
        self.next
    }

    /// Appends records, closing a part whenever it holds `part_rows`.
    pub fn write(&mut self, t: &Transitions) -> Result<()> {
        let max = self.part_rows.unwrap_or_else(|| default_part_rows(t.obs_dim, t.act_dim)).max(1);
        let mut from = 0;
        while from < t.len() {
            if self.open.is_none() {
                self.open = Some(PartWriter::create(&self.run_dir, self.next, &self.meta, t.obs_dim, t.act_dim)?);
            }
            let w = self.open.as_mut().expect("opened above");
            let n = (max.saturating_sub(w.rows()) as usize).clamp(1, t.len() - from);
            if n == t.len() {
                w.write(t)?;
            } else {
                w.write(&rows_of(t, from, n))?;
            }
            from += n;
            self.next += n as u64;
            if w.rows() >= max {
                let full = self.open.take().expect("written above");
                self.closed.push(full.close()?);
            }
        }
        Ok(())
    }

    /// Closes the part being written; returns every part closed since the last call.
    pub fn close(&mut self) -> Result<Vec<PartInfo>> {
        if let Some(w) = self.open.take() {
            self.closed.push(w.close()?);
        }
        Ok(std::mem::take(&mut self.closed))
    }
}

/// Rows `from..from + n` of a block, as a block.
fn rows_of(t: &Transitions, from: usize, n: usize) -> Transitions {
    let mut out = Transitions::with_capacity(t.obs_dim, t.act_dim, n);
    (from..from + n).for_each(|i| out.push_from(t, i));
    out
}

/// The parts reduced to the newest `held` records: parts wholly older are
/// dropped from the list, and the part the region starts inside is
/// rewritten from the region's first record on (as new parts of at most
/// `part_rows` records, the first named by that record; the old file stays
/// for the checkpoints that list it until
/// [`crate::pipeline::resume::prune_parts`]). Records and their order are
/// unchanged, so the store rebuilt from the result is the same.
pub fn compact(run_dir: &Path, parts: Vec<PartInfo>, held: u64, meta: &DatasetMeta, part_rows: Option<u64>) -> Result<Vec<PartInfo>> {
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
        out.extend(rewrite_from(run_dir, &p, start, meta, part_rows)?);
    }
    Ok(out)
}

/// Writes the records of part `p` from insertion index `start` on as new parts.
fn rewrite_from(run_dir: &Path, p: &PartInfo, start: u64, meta: &DatasetMeta, part_rows: Option<u64>) -> Result<Vec<PartInfo>> {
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
    let mut roller = PartRoller::new(run_dir, meta, start, part_rows);
    for block in reader {
        let block = block?;
        let from = (skip as usize).min(block.len());
        skip -= from as u64;
        if from == 0 {
            roller.write(&block)?;
        } else if from < block.len() {
            roller.write(&rows_of(&block, from, block.len() - from))?;
        }
    }
    let written = roller.close()?;
    if roller.next() != p.first + p.rows {
        return Err(Error::Checkpoint {
            path,
            message: format!(
                "compacting it from record {start} wrote {} records; expected {}",
                roller.next() - start,
                p.first + p.rows - start
            ),
        });
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_parts_are_whole_row_groups_under_the_target_size() {
        // hopper (11, 3) and halfcheetah (17, 6): 148 and 208 bytes a record uncompressed.
        assert_eq!((record_bytes(11, 3), record_bytes(17, 6)), (148, 208));
        assert_eq!(default_part_rows(11, 3), 65_536);
        assert_eq!(default_part_rows(17, 6), 49_152);
        for (o, a) in [(3, 1), (11, 3), (17, 6), (376, 17), (10_000, 100)] {
            let rows = default_part_rows(o, a);
            assert_eq!(rows % PART_ROW_GROUP_ROWS as u64, 0);
            assert!(rows == PART_ROW_GROUP_ROWS as u64 || rows * record_bytes(o, a) <= PART_TARGET_BYTES, "{o} {a}: {rows}");
        }
    }
}
