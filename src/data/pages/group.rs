//! A row group decoded column by column into a block.

use std::fs::File;
use std::path::Path;

use parquet::basic::{Encoding, Type as Physical};
use parquet::column::page::{Page, PageReader};
use parquet::file::reader::{FileReader, SerializedFileReader};

use super::levels::{check_levels, copy_plain, hybrid, take_prefixed, unpack, Levels, Run};
use super::location::{parquet_err, Where};
use crate::data::schema::{self, Transitions};
use crate::error::Result;

/// The eight dataset columns, in file order, as the writer lays them out:
/// (name, physical type, list column).
const LAYOUT: [(&str, Physical, bool); 8] = [
    (schema::OBS, Physical::FLOAT, true),
    (schema::ACTION, Physical::FLOAT, true),
    (schema::REWARD, Physical::FLOAT, false),
    (schema::NEXT_OBS, Physical::FLOAT, true),
    (schema::TERMINAL, Physical::BOOLEAN, false),
    (schema::TIMEOUT, Physical::BOOLEAN, false),
    (schema::EPISODE, Physical::INT64, false),
    (schema::STEP, Physical::INT32, false),
];

/// Whether the file's columns are exactly [`LAYOUT`] (required, lists
/// with one repetition and one definition level), so that its row groups
/// may be decoded here. The Arrow schema has already been checked by the
/// caller (widths, unsigned episode/step).
pub fn layout_matches(reader: &SerializedFileReader<File>) -> bool {
    let descr = reader.metadata().file_metadata().schema_descr();
    let cols = descr.columns();
    cols.len() == LAYOUT.len()
        && cols.iter().zip(LAYOUT).all(|(c, (name, ty, list))| {
            let path = c.path().parts();
            path.first().map(String::as_str) == Some(name)
                && c.physical_type() == ty
                && (c.max_rep_level(), c.max_def_level()) == if list { (1, 1) } else { (0, 0) }
        })
}

/// A file whose row groups this module decodes: its widths and its length
/// in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Direct {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub file_len: usize,
}

/// Decodes row group `g` (rows `row0..`) of a file of `shape.file_len` bytes
/// into a block (`into`, reused when given, or a new one), or `Ok(None)`
/// when the row group is laid out in a way this module leaves to the Arrow
/// reader.
pub fn decode_row_group(
    path: &Path,
    reader: &SerializedFileReader<File>,
    (g, row0): (usize, u64),
    shape: Direct,
    into: Option<Transitions>,
) -> Result<Option<Transitions>> {
    let Direct { obs_dim, act_dim, file_len } = shape;
    let rg = reader.get_row_group(g).map_err(|e| parquet_err(path, e))?;
    let rows = rg.metadata().num_rows().max(0) as usize;
    // The block is sized from the footer before any page is read. A row
    // count far beyond what the file's bytes could plausibly hold (float
    // data compresses a few times, not a hundred) goes to the Arrow reader,
    // which allocates batch by batch: a damaged or forged footer then costs
    // an error, not a huge allocation.
    let row_bytes = 4 * (2 * obs_dim + act_dim + 1) + 14;
    if rows.saturating_mul(row_bytes) > file_len.saturating_mul(64).saturating_add(64 << 20) {
        return Ok(None);
    }
    let mut t = match into {
        Some(t) => resized(t, obs_dim, act_dim, rows),
        None => Transitions::zeroed(obs_dim, act_dim, rows),
    };
    for (c, (name, _, _)) in LAYOUT.iter().enumerate() {
        let mut pages = rg.get_column_page_reader(c).map_err(|e| parquet_err(path, e))?;
        let at = Where { path, column: name, group: g, row0 };
        let p = pages.as_mut();
        let done = match c {
            0 => floats(&at, p, obs_dim, true, &mut t.obs)?,
            1 => floats(&at, p, act_dim, true, &mut t.action)?,
            2 => floats(&at, p, 1, false, &mut t.reward)?,
            3 => floats(&at, p, obs_dim, true, &mut t.next_obs)?,
            4 => bools(&at, p, &mut t.terminal)?,
            5 => bools(&at, p, &mut t.timeout)?,
            // UInt64 and UInt32 are stored as the bits of INT64 and INT32.
            6 => column(&at, p, 1, false, &mut t.episode, |b| u64::from_le_bytes(b.try_into().expect("8 bytes")))?,
            _ => column(&at, p, 1, false, &mut t.step, |b| u32::from_le_bytes(b.try_into().expect("4 bytes")))?,
        };
        if !done {
            return Ok(None);
        }
    }
    for (name, values, width) in [
        (schema::OBS, &t.obs, obs_dim),
        (schema::ACTION, &t.action, act_dim),
        (schema::REWARD, &t.reward, 1),
        (schema::NEXT_OBS, &t.next_obs, obs_dim),
    ] {
        schema::check_finite(path, name, values, width, row0)?;
    }
    for (i, p) in t.parent.iter_mut().enumerate() {
        *p = row0 + i as u64;
    }
    Ok(Some(t))
}

/// `t` holding `rows` rows of the given widths: every column is
/// overwritten by the decoder except the provenance ones, which are reset
/// to a dataset row's.
fn resized(mut t: Transitions, od: usize, ad: usize, rows: usize) -> Transitions {
    t.obs_dim = od;
    t.act_dim = ad;
    t.obs.resize(rows * od, 0.0);
    t.action.resize(rows * ad, 0.0);
    t.reward.resize(rows, 0.0);
    t.next_obs.resize(rows * od, 0.0);
    t.terminal.resize(rows, false);
    t.timeout.resize(rows, false);
    t.episode.resize(rows, 0);
    t.step.resize(rows, 0);
    t.origin.clear();
    t.origin.resize(rows, schema::Origin::Dataset);
    t.parent.resize(rows, 0);
    for v in [&mut t.uncertainty, &mut t.epsilon] {
        v.clear();
        v.resize(rows, 0.0);
    }
    t.generation.clear();
    t.generation.resize(rows, 0);
    t.critic_version.clear();
    t.critic_version.resize(rows, 0);
    t
}

fn floats(at: &Where, pages: &mut dyn PageReader, width: usize, list: bool, out: &mut [f32]) -> Result<bool> {
    column(at, pages, width, list, out, |b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
}

/// Decodes one column chunk of a fixed-width physical type into `out`
/// (`rows × width` values); a `list` column's pages carry levels.
fn column<T: Copy>(
    at: &Where,
    pages: &mut dyn PageReader,
    width: usize,
    list: bool,
    out: &mut [T],
    read: impl Fn(&[u8]) -> T,
) -> Result<bool> {
    let size = std::mem::size_of::<T>();
    let mut dict: Vec<T> = Vec::new();
    let mut filled = 0usize;
    while let Some(page) = pages.get_next_page().map_err(|e| at.err(e))? {
        match page {
            Page::DictionaryPage { buf, num_values, encoding, .. } => {
                if !matches!(encoding, Encoding::PLAIN | Encoding::PLAIN_DICTIONARY) {
                    return Ok(false);
                }
                let n = num_values as usize;
                if buf.len() < n * size {
                    return Err(at.err(format!("dictionary page holds {} bytes for {n} values", buf.len())));
                }
                dict = buf[..n * size].chunks_exact(size).map(&read).collect();
            }
            Page::DataPage { buf, num_values, encoding, def_level_encoding, rep_level_encoding, .. } => {
                let n = num_values as usize;
                if filled + n > out.len() {
                    return Err(at.err(format!("pages hold more than the {} values of {} rows", out.len(), out.len() / width)));
                }
                let mut data: &[u8] = &buf;
                if list {
                    if rep_level_encoding != Encoding::RLE || def_level_encoding != Encoding::RLE {
                        return Ok(false);
                    }
                    let rep = take_prefixed(at, &mut data)?;
                    check_levels(at, rep, n, filled, width, Levels::Repetition)?;
                    let def = take_prefixed(at, &mut data)?;
                    check_levels(at, def, n, filled, width, Levels::Definition)?;
                }
                let dst = &mut out[filled..filled + n];
                match encoding {
                    Encoding::PLAIN => {
                        if data.len() < n * size {
                            return Err(at.err(format!("data page holds {} bytes for {n} values", data.len())));
                        }
                        copy_plain(dst, &data[..n * size], &read);
                    }
                    Encoding::RLE_DICTIONARY | Encoding::PLAIN_DICTIONARY => {
                        let (&bw, rest) = data.split_first().ok_or_else(|| at.err("dictionary data page is empty"))?;
                        let mut k = 0usize;
                        let mut unpacked = Vec::new();
                        let entries = dict.len() as u64;
                        let out_of_range = |idx: u64| at.err(format!("dictionary index {idx} out of {entries} entries"));
                        hybrid(at, rest, bw, n, |run| {
                            match run {
                                Run::Repeat(v, len) => {
                                    if v >= entries {
                                        return Err(out_of_range(v));
                                    }
                                    dst[k..k + len].fill(dict[v as usize]);
                                    k += len;
                                }
                                Run::Packed(bytes, count) => {
                                    unpack(bytes, bw, count, &mut unpacked);
                                    if let Some(&v) = unpacked.iter().find(|&&v| v >= entries) {
                                        return Err(out_of_range(v));
                                    }
                                    for (d, &v) in dst[k..k + count].iter_mut().zip(&unpacked) {
                                        *d = dict[v as usize];
                                    }
                                    k += count;
                                }
                            }
                            Ok(())
                        })?;
                    }
                    _ => return Ok(false),
                }
                filled += n;
            }
            Page::DataPageV2 { .. } => return Ok(false),
        }
    }
    if filled != out.len() {
        return Err(at.err(format!("pages hold {filled} values; the row group's {} rows need {}", out.len() / width, out.len())));
    }
    Ok(true)
}

/// Booleans, PLAIN (one bit per value, least significant first).
fn bools(at: &Where, pages: &mut dyn PageReader, out: &mut [bool]) -> Result<bool> {
    let mut filled = 0usize;
    while let Some(page) = pages.get_next_page().map_err(|e| at.err(e))? {
        match page {
            Page::DataPage { buf, num_values, encoding: Encoding::PLAIN, .. } => {
                let n = num_values as usize;
                if filled + n > out.len() {
                    return Err(at.err(format!("pages hold more than the row group's {} values", out.len())));
                }
                if buf.len() < n.div_ceil(8) {
                    return Err(at.err(format!("data page holds {} bytes for {n} booleans", buf.len())));
                }
                for (i, d) in out[filled..filled + n].iter_mut().enumerate() {
                    *d = (buf[i / 8] >> (i % 8)) & 1 == 1;
                }
                filled += n;
            }
            _ => return Ok(false),
        }
    }
    if filled != out.len() {
        return Err(at.err(format!("pages hold {filled} values; the row group has {} rows", out.len())));
    }
    Ok(true)
}
