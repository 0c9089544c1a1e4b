//! Direct page decoding of transition files in uada's own layout.
//!
//! The Arrow reader turns each `FixedSizeList<Float32>` column into
//! repetition/definition levels, offsets and a values buffer, then checks
//! and copies them into list arrays, and we copy again into
//! [`Transitions`]; for a D4RL-shaped file that is most of the read time.
//! For row groups whose columns are laid out the way [`crate::data::io`]'s
//! writer lays them out (the eight dataset columns, required, data pages
//! v1, values PLAIN or dictionary-encoded, levels RLE), this module reads
//! the decompressed pages itself and writes the values straight into a
//! block's columns, checking as it goes every level against the fixed list
//! width, so a file the Arrow path would reject is rejected here too.
//!
//! Anything else (other encodings, data pages v2, optional columns, the
//! provenance columns) makes [`decode_row_group`] return `Ok(None)` and
//! the caller decodes that row group through the Arrow reader instead.
//! Errors name the file, column, row group and, for values, the row.

use std::fs::File;
use std::path::Path;

use parquet::basic::{Encoding, Type as Physical};
use parquet::column::page::{Page, PageReader};
use parquet::file::reader::{FileReader, SerializedFileReader};

use crate::data::schema::{self, Transitions};
use crate::error::{Error, Result};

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

/// Decodes row group `g` (rows `row0..`) of a file of `file_len` bytes
/// into a block (`into`, reused when given, or a new one), or `Ok(None)`
/// when the row group is laid out in a way this module leaves to the Arrow
/// reader.
#[allow(clippy::too_many_arguments)]
pub fn decode_row_group(
    path: &Path,
    reader: &SerializedFileReader<File>,
    g: usize,
    row0: u64,
    obs_dim: usize,
    act_dim: usize,
    file_len: usize,
    into: Option<Transitions>,
) -> Result<Option<Transitions>> {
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

/// Where a column chunk is, for errors.
struct Where<'a> {
    path: &'a Path,
    column: &'a str,
    group: usize,
    /// The row group's first row in the file.
    row0: u64,
}

impl Where<'_> {
    fn err(&self, message: impl std::fmt::Display) -> Error {
        Error::Parquet { path: self.path.to_path_buf(), message: format!("column `{}`, row group {}: {message}", self.column, self.group) }
    }
}

fn parquet_err(path: &Path, e: parquet::errors::ParquetError) -> Error {
    Error::Parquet { path: path.to_path_buf(), message: e.to_string() }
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

/// Splits off a level section: a 4-byte little-endian length, then that many bytes.
fn take_prefixed<'a>(at: &Where, data: &mut &'a [u8]) -> Result<&'a [u8]> {
    let len = data
        .get(..4)
        .map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")) as usize)
        .ok_or_else(|| at.err("data page ends inside a level length"))?;
    let body = data.get(4..4 + len).ok_or_else(|| at.err(format!("level section of {len} bytes runs past the page")))?;
    *data = &data[4 + len..];
    Ok(body)
}

#[derive(Clone, Copy, PartialEq)]
enum Levels {
    Repetition,
    Definition,
}

/// Checks `n` levels of a required list column whose elements
/// `first..first+n` start here: every definition level is 1 (an element is
/// present) and the repetition level is 0 exactly at the start of each
/// row of `width` elements, so every row holds exactly `width` values.
fn check_levels(at: &Where, buf: &[u8], n: usize, first: usize, width: usize, kind: Levels) -> Result<()> {
    let mut e = first;
    let bad = |e: usize, v: u64| {
        let row = at.row0 + (e / width) as u64;
        match kind {
            Levels::Definition => at.err(format!("row {row} has an empty or null list (definition level {v}); expected {width} elements")),
            Levels::Repetition => {
                at.err(format!("row {row} does not hold exactly {width} elements (repetition level {v} at element {})", e % width))
            }
        }
    };
    let want = |e: usize| match kind {
        Levels::Definition => 1,
        Levels::Repetition => u64::from(!e.is_multiple_of(width)),
    };
    // expected[r]: the byte of 8 levels starting at position r of a row.
    let expected: Vec<u8> = (0..width).map(|r| (0..8).fold(0u8, |b, i| b | ((want(r + i) as u8) << i))).collect();
    hybrid(at, buf, 1, n, |run| {
        match run {
            Run::Repeat(v, len) => {
                if kind == Levels::Definition || width == 1 {
                    if v != want(e) {
                        return Err(bad(e, v));
                    }
                } else if v == 1 {
                    // A run of continuations must not reach a row start.
                    if e.is_multiple_of(width) || e % width + len > width {
                        let at_start = if e.is_multiple_of(width) { e } else { e + (width - e % width) };
                        return Err(bad(at_start, 1));
                    }
                } else if len > 1 || !e.is_multiple_of(width) {
                    // A run of starts: only rows of one element allow more than one.
                    let off = if !e.is_multiple_of(width) { e } else { e + 1 };
                    return Err(bad(off, 0));
                }
                e += len;
            }
            Run::Packed(bytes, count) => {
                // Whole bytes (8 levels) against the expected pattern for
                // their position in the row; unpack only to report.
                let full = count / 8;
                let mut r = e % width;
                for (j, &b) in bytes[..full].iter().enumerate() {
                    if b != expected[r] {
                        let i = (0..8).find(|&i| u64::from((b >> i) & 1) != want(e + 8 * j + i)).unwrap_or(0);
                        return Err(bad(e + 8 * j + i, u64::from((b >> i) & 1)));
                    }
                    r = (r + 8) % width;
                }
                for i in 8 * full..count {
                    let v = u64::from((bytes[i / 8] >> (i % 8)) & 1);
                    if v != want(e + i) {
                        return Err(bad(e + i, v));
                    }
                }
                e += count;
            }
        }
        Ok(())
    })
}

/// Copies PLAIN little-endian values into `dst` (`src` holds exactly
/// `dst.len()` values).
fn copy_plain<T: Copy>(dst: &mut [T], src: &[u8], read: &impl Fn(&[u8]) -> T) {
    let size = std::mem::size_of::<T>();
    debug_assert_eq!(src.len(), std::mem::size_of_val(dst));
    if cfg!(target_endian = "little") {
        // SAFETY: T is f32, u32 or u64 here, whose in-memory form on a
        // little-endian target is their PLAIN encoding; the lengths match.
        unsafe { std::ptr::copy_nonoverlapping(src.as_ptr(), dst.as_mut_ptr() as *mut u8, src.len()) }
    } else {
        for (d, b) in dst.iter_mut().zip(src.chunks_exact(size)) {
            *d = read(b);
        }
    }
}

/// Unpacks `count` values of `bw` bits (least significant first) into `out`.
fn unpack(bytes: &[u8], bw: u8, count: usize, out: &mut Vec<u64>) {
    let bw = bw as usize;
    let mask = (1u64 << bw) - 1;
    out.clear();
    let (mut acc, mut bits, mut idx) = (0u64, 0usize, 0usize);
    for _ in 0..count {
        while bits < bw {
            acc |= (bytes[idx] as u64) << bits;
            idx += 1;
            bits += 8;
        }
        out.push(acc & mask);
        acc >>= bw;
        bits -= bw;
    }
}

/// One run of an RLE/bit-packed hybrid stream.
enum Run<'a> {
    /// A value repeated `len` times.
    Repeat(u64, usize),
    /// `count` bit-packed values (`bytes` holds whole groups of 8).
    Packed(&'a [u8], usize),
}

/// Walks the first `n` values of an RLE/bit-packed hybrid stream of
/// `bit_width`-bit values, handing each run to `f`.
fn hybrid(at: &Where, mut buf: &[u8], bit_width: u8, n: usize, mut f: impl FnMut(Run<'_>) -> Result<()>) -> Result<()> {
    if bit_width > 32 {
        return Err(at.err(format!("bit width {bit_width}; expected at most 32")));
    }
    let bw = bit_width as usize;
    let value_bytes = bw.div_ceil(8);
    let mask = (1u64 << bw) - 1;
    let mut left = n;
    while left > 0 {
        let header = varint(&mut buf).ok_or_else(|| at.err("level or index stream ends early"))?;
        if header & 1 == 0 {
            let len = ((header >> 1) as usize).min(left);
            if len == 0 {
                return Err(at.err("empty run in a level or index stream"));
            }
            let bytes = buf.get(..value_bytes).ok_or_else(|| at.err("level or index stream ends inside a run"))?;
            let mut v = 0u64;
            for (i, &b) in bytes.iter().enumerate() {
                v |= (b as u64) << (8 * i);
            }
            buf = &buf[value_bytes..];
            if v > mask {
                return Err(at.err(format!("run value {v} does not fit in {bw} bits")));
            }
            f(Run::Repeat(v, len))?;
            left -= len;
        } else {
            let groups = (header >> 1) as usize;
            let nbytes = groups
                .checked_mul(bw)
                .filter(|&b| b <= buf.len())
                .ok_or_else(|| at.err("level or index stream ends inside a bit-packed run"))?;
            let bytes = &buf[..nbytes];
            buf = &buf[nbytes..];
            let count = groups.saturating_mul(8).min(left);
            if count == 0 {
                return Err(at.err("empty bit-packed run in a level or index stream"));
            }
            f(Run::Packed(bytes, count))?;
            left -= count;
        }
    }
    Ok(())
}

/// An unsigned LEB128 integer.
fn varint(buf: &mut &[u8]) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let (&b, rest) = buf.split_first()?;
        *buf = rest;
        v |= ((b & 0x7f) as u64) << shift;
        if b & 0x80 == 0 {
            return Some(v);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at() -> Where<'static> {
        Where { path: Path::new("t.parquet"), column: "obs", group: 0, row0: 100 }
    }

    /// Rows of 3 elements: repetition levels 0,1,1 per row, bit-packed
    /// (one group of 8, least significant bit first).
    #[test]
    fn bit_packed_repetition_levels_follow_the_row_width() {
        // levels 0,1,1,0,1,1 (+ 2 padding bits): 0b0011_0110
        let ok = [0x03, 0b0011_0110];
        check_levels(&at(), &ok, 6, 0, 3, Levels::Repetition).unwrap();
        // levels 0,1,0,1,1,… : the first row holds 2 elements.
        let short = [0x03, 0b0011_1010];
        let e = check_levels(&at(), &short, 6, 0, 3, Levels::Repetition).unwrap_err().to_string();
        assert!(e.contains("row 100 does not hold exactly 3 elements"), "{e}");
        // The same stream is fine starting mid-row (a page that begins at element 1).
        let mid = [0x03, 0b0001_1011];
        check_levels(&at(), &mid, 5, 1, 3, Levels::Repetition).unwrap();
    }

    #[test]
    fn rle_runs_of_levels_are_checked_against_row_starts() {
        // definition levels: one run of six 1s is fine, a run of 0s is an empty list
        check_levels(&at(), &[12, 1], 6, 0, 3, Levels::Definition).unwrap();
        let e = check_levels(&at(), &[12, 0], 6, 0, 3, Levels::Definition).unwrap_err().to_string();
        assert!(e.contains("row 100 has an empty or null list"), "{e}");
        // repetition: a run of 1s crossing a row start
        let e = check_levels(&at(), &[2, 0, 8, 1], 5, 0, 3, Levels::Repetition).unwrap_err().to_string();
        assert!(e.contains("row 101"), "{e}");
        // width 1: every level is a row start
        check_levels(&at(), &[8, 0], 4, 0, 1, Levels::Repetition).unwrap();
        // a run value that does not fit the bit width
        assert!(check_levels(&at(), &[8, 2], 4, 0, 3, Levels::Definition).is_err());
    }

    #[test]
    fn damaged_streams_are_errors_not_panics() {
        // ends early, bit-packed run past the end, huge group count
        assert!(check_levels(&at(), &[], 3, 0, 3, Levels::Repetition).is_err());
        assert!(check_levels(&at(), &[0x05, 0xff], 16, 0, 3, Levels::Repetition).is_err());
        let huge = [0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x7f, 0x00];
        assert!(check_levels(&at(), &huge, 3, 0, 3, Levels::Repetition).is_err());
    }

    #[test]
    fn bit_unpacking_reads_values_least_significant_first() {
        // 3-bit values 1..=8 (8 wraps to 0): packed into 3 bytes
        let vals: Vec<u64> = (1..=8).map(|v| v % 8).collect();
        let mut bits = 0u32;
        let mut bytes = vec![0u8; 3];
        for (i, &v) in vals.iter().enumerate() {
            for b in 0..3 {
                if (v >> b) & 1 == 1 {
                    let pos = 3 * i + b;
                    bytes[pos / 8] |= 1 << (pos % 8);
                }
            }
            bits += 3;
        }
        assert_eq!(bits, 24);
        let mut out = Vec::new();
        unpack(&bytes, 3, 8, &mut out);
        assert_eq!(out, vals);
    }
}
