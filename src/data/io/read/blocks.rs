//! Whole files decoded row group by row group in parallel, in file order
//! (straight from the pages when the file is in the writer's own layout).

use std::path::Path;

use super::reader::{guard_panics, open_serialized, TransitionReader};
use crate::data::pages::Direct;
use crate::data::schema::{self, Transitions};
use crate::error::{Error, Result};

/// Decodes a file's row groups `threads` at a time on the current rayon
/// pool and hands the blocks to `each` in file order. Memory in flight is
/// bounded by `threads` row groups; results and errors are those of the
/// sequential reader (row numbers included).
pub fn for_each_block_parallel(path: &Path, batch_rows: usize, threads: usize, each: impl FnMut(Transitions) -> Result<()>) -> Result<()> {
    for_each_block_recycling(path, batch_rows, threads, || None, each)
}

/// [`for_each_block_parallel`] that decodes into blocks `spare` hands back
/// (ones `each` is done with), so a long read stops allocating (and
/// faulting in) fresh memory for every row group.
///
/// Row groups in the writer's own layout are decoded straight from their
/// pages ([`crate::data::pages`]) and come as one block each; others go through
/// the Arrow reader in blocks of `batch_rows`.
pub fn for_each_block_recycling(
    path: &Path,
    batch_rows: usize,
    threads: usize,
    spare: impl Fn() -> Option<Transitions> + Sync,
    each: impl FnMut(Transitions) -> Result<()>,
) -> Result<()> {
    let direct = direct_reader(path)?;
    blocks_in_parallel(path, batch_rows, threads, direct, spare, each)
}

/// [`for_each_block_parallel`] with every row group through the Arrow
/// reader: the baseline the benchmarks compare page decoding with.
pub fn for_each_block_via_arrow(path: &Path, batch_rows: usize, threads: usize, each: impl FnMut(Transitions) -> Result<()>) -> Result<()> {
    blocks_in_parallel(path, batch_rows, threads, None, || None, each)
}

pub(super) fn blocks_in_parallel(
    path: &Path,
    batch_rows: usize,
    threads: usize,
    direct: Option<Direct>,
    spare: impl Fn() -> Option<Transitions> + Sync,
    mut each: impl FnMut(Transitions) -> Result<()>,
) -> Result<()> {
    use rayon::prelude::*;
    let counts = TransitionReader::row_group_rows(path)?;
    let starts: Vec<u64> = counts
        .iter()
        .scan(0u64, |acc, &c| {
            let s = *acc;
            *acc += c;
            Some(s)
        })
        .collect();
    let arrow = |g: usize| TransitionReader::open_groups(path, batch_rows, Some(&[g]))?.collect::<Result<Vec<_>>>();
    let decode = |g: usize| -> Result<Vec<Transitions>> {
        if let Some(shape) = direct {
            // A reader of its own per task: readers over one `File` share
            // its seek position.
            let block =
                guard_panics(path, || crate::data::pages::decode_row_group(path, &open_serialized(path)?, (g, starts[g]), shape, spare()))?;
            if let Some(t) = block {
                return Ok(vec![t]);
            }
        }
        arrow(g)
    };
    let window = threads.max(1);
    let mut start = 0usize;
    while start < counts.len() {
        let end = (start + window).min(counts.len());
        let decoded: Vec<Result<Vec<Transitions>>> = (start..end).into_par_iter().map(decode).collect();
        for blocks in decoded {
            for b in blocks? {
                each(b)?;
            }
        }
        start = end;
    }
    Ok(())
}

/// A reader for [`crate::data::pages`] and the file's widths, when the file is
/// in the writer's own layout (dataset columns only, exactly our Arrow
/// types), with the file's length; `None` sends every row group through
/// the Arrow reader.
pub(super) fn direct_reader(path: &Path) -> Result<Option<Direct>> {
    let probe = TransitionReader::open(path)?;
    let (od, ad) = (probe.obs_dim, probe.act_dim);
    if od == 0 || ad == 0 {
        return Ok(None);
    }
    // Exactly the dataset columns (no provenance) with our types.
    let want = schema::transition_schema(od, ad, false);
    let got = arrow::record_batch::RecordBatchReader::schema(&probe.reader);
    let same = got.fields().len() == want.fields().len()
        && got.fields().iter().zip(want.fields()).all(|(a, b)| a.name() == b.name() && a.data_type() == b.data_type() && !a.is_nullable());
    if !same {
        return Ok(None);
    }
    let reader = guard_panics(path, || open_serialized(path))?;
    let file_len = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len() as usize;
    Ok(crate::data::pages::layout_matches(&reader).then_some(Direct { obs_dim: od, act_dim: ad, file_len }))
}
