//! The page encodings of a column chunk: repetition and definition levels
//! (RLE / bit-packed hybrid), PLAIN values and dictionary indices.

use super::location::Where;
use crate::error::Result;

/// Splits off a level section: a 4-byte little-endian length, then that many bytes.
pub(super) fn take_prefixed<'a>(at: &Where, data: &mut &'a [u8]) -> Result<&'a [u8]> {
    let len = data
        .get(..4)
        .map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")) as usize)
        .ok_or_else(|| at.err("data page ends inside a level length"))?;
    let body = data.get(4..4 + len).ok_or_else(|| at.err(format!("level section of {len} bytes runs past the page")))?;
    *data = &data[4 + len..];
    Ok(body)
}

#[derive(Clone, Copy, PartialEq)]
pub(super) enum Levels {
    Repetition,
    Definition,
}

/// Checks `n` levels of a required list column whose elements
/// `first..first+n` start here: every definition level is 1 (an element is
/// present) and the repetition level is 0 exactly at the start of each
/// row of `width` elements, so every row holds exactly `width` values.
pub(super) fn check_levels(at: &Where, buf: &[u8], n: usize, first: usize, width: usize, kind: Levels) -> Result<()> {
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
pub(super) fn copy_plain<T: Copy>(dst: &mut [T], src: &[u8], read: &impl Fn(&[u8]) -> T) {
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
pub(super) fn unpack(bytes: &[u8], bw: u8, count: usize, out: &mut Vec<u64>) {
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
pub(super) enum Run<'a> {
    /// A value repeated `len` times.
    Repeat(u64, usize),
    /// `count` bit-packed values (`bytes` holds whole groups of 8).
    Packed(&'a [u8], usize),
}

/// Walks the first `n` values of an RLE/bit-packed hybrid stream of
/// `bit_width`-bit values, handing each run to `f`.
pub(super) fn hybrid(at: &Where, mut buf: &[u8], bit_width: u8, n: usize, mut f: impl FnMut(Run<'_>) -> Result<()>) -> Result<()> {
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
pub(super) fn varint(buf: &mut &[u8]) -> Option<u64> {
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
    use std::path::Path;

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
