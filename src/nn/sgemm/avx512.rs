//! The AVX-512 kernels: the `R × 32` micro-kernel with its fused
//! epilogue, the panel packing (with gathers for a transposed `B`), and the
//! dot-product path for outputs at most six columns wide.

use std::arch::x86_64::*;

use rayon::prelude::*;

use super::types::{Epilogue, Gemm, Operand, SendOperand, SendPtr, NR};
use crate::nn::mask::simd::group_masks;
use crate::nn::mask::GROUP;

/// `panel[p·NR + jj] = src[jj·cs + p]` for a full panel.
#[target_feature(enable = "avx512f")]
unsafe fn gather_panel(panel: &mut [f32], src: *const f32, cs: isize, kc: usize) {
    let lanes: [i32; 16] = std::array::from_fn(|l| l as i32 * cs as i32);
    let idx = _mm512_loadu_si512(lanes.as_ptr() as *const _);
    let out = panel.as_mut_ptr();
    for p in 0..kc {
        let lo = _mm512_i32gather_ps::<4>(idx, src.add(p) as *const _);
        let hi = _mm512_i32gather_ps::<4>(idx, src.offset(16 * cs).add(p) as *const _);
        _mm512_store_ps(out.add(p * NR), lo);
        _mm512_store_ps(out.add(p * NR + 16), hi);
    }
}

/// Widest `n` that [`narrow`] handles: a tile would waste most of its lanes.
pub(super) const NARROW: usize = 6;

/// `c (+)= a·b` for `n ≤ NARROW` with `a`'s rows and `b`'s columns
/// contiguous (a network's output layer, `X·Wᵀ`): one dot product per
/// element, 32 lanes at a time, rows split over `threads`.
pub(super) unsafe fn narrow(g: Gemm, threads: usize) {
    let Gemm { m, n, k, c, ldc, accumulate, a, b } = g;
    let c_ptr = SendPtr(c);
    let (a_op, b_op) = (SendOperand(a), SendOperand(b));
    let rows = |i0: usize, i1: usize| {
        let (a, b) = (a_op.get(), b_op.get());
        for i in i0..i1 {
            let x = a.ptr.offset(i as isize * a.rs);
            for j in 0..n {
                let y = b.ptr.offset(j as isize * b.cs);
                let d = dot(x, y, k);
                let dst = c_ptr.get().add(i * ldc + j);
                *dst = if accumulate { *dst + d } else { d };
            }
        }
    };
    const ROWS_PER_TASK: usize = 256;
    if threads > 1 && m * n * k >= 64 * 64 * 64 {
        (0..m.div_ceil(ROWS_PER_TASK)).into_par_iter().for_each(|t| rows(t * ROWS_PER_TASK, m.min((t + 1) * ROWS_PER_TASK)));
    } else {
        rows(0, m);
    }
}

/// `Σ_p x[p]·y[p]` over `k` contiguous elements.
#[target_feature(enable = "avx512f")]
unsafe fn dot(x: *const f32, y: *const f32, k: usize) -> f32 {
    let (mut s0, mut s1) = (_mm512_setzero_ps(), _mm512_setzero_ps());
    let mut p = 0;
    while p + 32 <= k {
        s0 = _mm512_fmadd_ps(_mm512_loadu_ps(x.add(p)), _mm512_loadu_ps(y.add(p)), s0);
        s1 = _mm512_fmadd_ps(_mm512_loadu_ps(x.add(p + 16)), _mm512_loadu_ps(y.add(p + 16)), s1);
        p += 32;
    }
    while p < k {
        let left = (k - p).min(16);
        let mask: __mmask16 = if left == 16 { 0xFFFF } else { ((1u32 << left) - 1) as u16 };
        s0 = _mm512_fmadd_ps(_mm512_maskz_loadu_ps(mask, x.add(p)), _mm512_maskz_loadu_ps(mask, y.add(p)), s0);
        p += left;
    }
    _mm512_reduce_add_ps(_mm512_add_ps(s0, s1))
}

/// Packs depths `p0..p0+kc` of columns `j·NR..` of `b` into one panel,
/// zero-padded: `panel[p·NR + jj]`.
pub(super) unsafe fn pack_panel(panel: &mut [f32], b: Operand, p0: usize, kc: usize, n: usize, j: usize) {
    let cols = NR.min(n - j * NR);
    if b.rs == 1 && cols == NR && b.cs.unsigned_abs() * NR < (i32::MAX as usize) {
        // Columns contiguous in depth (B = Wᵀ with W row-major): each depth
        // row of the panel is two 16-lane gathers down the columns.
        gather_panel(panel, b.ptr.offset((j * NR) as isize * b.cs + p0 as isize), b.cs, kc);
    } else if b.rs == 1 {
        for jj in 0..cols {
            let src = b.ptr.offset((j * NR + jj) as isize * b.cs + p0 as isize);
            for p in 0..kc {
                panel[p * NR + jj] = *src.add(p);
            }
        }
        if cols < NR {
            for p in 0..kc {
                panel[p * NR + cols..(p + 1) * NR].fill(0.0);
            }
        }
    } else if b.cs == 1 {
        // Rows contiguous (B row-major).
        for p in 0..kc {
            let row = &mut panel[p * NR..(p + 1) * NR];
            let src = std::slice::from_raw_parts(b.ptr.offset((p0 + p) as isize * b.rs + (j * NR) as isize), cols);
            row[..cols].copy_from_slice(src);
            row[cols..].fill(0.0);
        }
    } else {
        for p in 0..kc {
            let row = &mut panel[p * NR..(p + 1) * NR];
            for (jj, v) in row.iter_mut().enumerate() {
                *v = if jj < cols { b.at(p0 + p, j * NR + jj) } else { 0.0 };
            }
        }
    }
}

/// The epilogue as one tile sees it: its first row (in `C`) and its
/// column group (the panel index; panels are [`GROUP`] columns wide).
#[derive(Clone, Copy)]
pub(super) struct TileEpilogue {
    pub e: Epilogue,
    pub row: usize,
    pub group: usize,
    pub groups: usize,
}

const _: () = assert!(NR == GROUP, "a panel is one mask group");

/// One tile's share of a multiply: `rows × cols` of `C` at `c` against
/// the packed panel `bp` over depth `kc`, `A`'s strip at `a`.
#[derive(Clone, Copy)]
pub(super) struct Tile {
    pub kc: usize,
    pub a: Operand,
    pub bp: *const f32,
    pub c: *mut f32,
    pub ldc: usize,
    pub cols: usize,
    /// Add to what `C` holds (a later depth block, or accumulate).
    pub load_c: bool,
}

/// The `rows`-high kernel for a tile.
#[inline(always)]
pub(super) unsafe fn kernel_dispatch(rows: usize, t: Tile, epi: Option<TileEpilogue>) {
    match rows {
        14 => kernel::<14>(t, epi),
        13 => kernel::<13>(t, epi),
        12 => kernel::<12>(t, epi),
        11 => kernel::<11>(t, epi),
        10 => kernel::<10>(t, epi),
        9 => kernel::<9>(t, epi),
        8 => kernel::<8>(t, epi),
        7 => kernel::<7>(t, epi),
        6 => kernel::<6>(t, epi),
        5 => kernel::<5>(t, epi),
        4 => kernel::<4>(t, epi),
        3 => kernel::<3>(t, epi),
        2 => kernel::<2>(t, epi),
        _ => kernel::<1>(t, epi),
    }
}

/// One `R × NR` tile: `c (+)= Σ_p ap[p,·] ⊗ bp[p,·]`, then the epilogue,
/// storing `cols` columns.
#[target_feature(enable = "avx512f")]
unsafe fn kernel<const R: usize>(t: Tile, epi: Option<TileEpilogue>) {
    let Tile { kc, a, bp, c, ldc, cols, load_c } = t;
    let mut lo = [_mm512_setzero_ps(); R];
    let mut hi = [_mm512_setzero_ps(); R];
    // `A` is read in place (each element broadcast once per tile): its
    // rows or columns stay in L1 across the tile's depth loop.
    let mut rows = [a.ptr; R];
    for (r, ptr) in rows.iter_mut().enumerate() {
        *ptr = a.ptr.offset(r as isize * a.rs);
    }
    for p in 0..kc {
        let b0 = _mm512_load_ps(bp.add(p * NR));
        let b1 = _mm512_load_ps(bp.add(p * NR + 16));
        let step = p as isize * a.cs;
        for r in 0..R {
            let x = _mm512_set1_ps(*rows[r].offset(step));
            lo[r] = _mm512_fmadd_ps(x, b0, lo[r]);
            hi[r] = _mm512_fmadd_ps(x, b1, hi[r]);
        }
    }
    let m0: __mmask16 = if cols >= 16 { 0xFFFF } else { ((1u32 << cols) - 1) as u16 };
    let m1: __mmask16 = if cols >= NR {
        0xFFFF
    } else if cols > 16 {
        ((1u32 << (cols - 16)) - 1) as u16
    } else {
        0
    };
    for r in 0..R {
        let row = c.add(r * ldc);
        // Masked-off lanes are never touched, so the second half's address
        // may lie past the row when `cols ≤ 16`.
        let row_hi = row.wrapping_add(16);
        let (mut v0, mut v1) = (lo[r], hi[r]);
        if load_c {
            v0 = _mm512_add_ps(_mm512_maskz_loadu_ps(m0, row), v0);
            v1 = _mm512_add_ps(_mm512_maskz_loadu_ps(m1, row_hi), v1);
        }
        if let Some(te) = epi {
            let bias = te.e.bias.add(te.group * NR);
            v0 = _mm512_add_ps(v0, _mm512_maskz_loadu_ps(m0, bias));
            v1 = _mm512_add_ps(v1, _mm512_maskz_loadu_ps(m1, bias.wrapping_add(16)));
            if te.e.relu {
                v0 = _mm512_max_ps(v0, _mm512_setzero_ps());
                v1 = _mm512_max_ps(v1, _mm512_setzero_ps());
            }
            if let Some((key, threshold, keep)) = te.e.mask {
                let base = (((te.e.row0 + te.row + r) * te.groups + te.group) * 16) as u32;
                let (k0, k1) = group_masks(key, base, threshold);
                let keep = _mm512_set1_ps(keep);
                v0 = _mm512_maskz_mul_ps(k0, v0, keep);
                v1 = _mm512_maskz_mul_ps(k1, v1, keep);
            }
        }
        _mm512_mask_storeu_ps(row, m0, v0);
        _mm512_mask_storeu_ps(row_hi, m1, v1);
    }
}
