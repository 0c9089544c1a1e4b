//! The AVX-512 kernels: the `R × 32` micro-kernel with its fused
//! epilogue, the gathers that pack a transposed `B`, and the dot product of
//! the narrow path.

use std::arch::x86_64::*;

use super::types::{Tile, TileEpilogue, NR};
use crate::nn::mask::simd::group_masks;

/// `panel[p·NR + jj] = src[jj·cs + p]` for a full panel.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn gather_panel(panel: &mut [f32], src: *const f32, cs: isize, kc: usize) {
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

/// `Σ_p x[p]·y[p]` over `k` contiguous elements.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn dot(x: *const f32, y: *const f32, k: usize) -> f32 {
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
