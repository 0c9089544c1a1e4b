//! The AVX2 + FMA kernels, for the CPUs that have AVX2 and FMA but not
//! `avx512f` (or run with `UADA_NO_AVX512`): the `R × 16` micro-kernel with
//! the same fused epilogue as the AVX-512 one, the 8 × 8 transposes that
//! pack a transposed `B`, and the dot product of the narrow path.
//!
//! With 16 vector registers a tile is half a packed panel: `R ≤ 6` rows of
//! 16 columns keep `2·R` accumulators, two registers of `B` and one
//! broadcast (the classic 6 × 16 shape of BLIS's Haswell kernel), and the
//! kernel runs down both halves of the 32-column panel in turn. Each
//! element of `C` sums its products in the same order, with the same fused
//! multiply-adds, as on the AVX-512 kernel, and the epilogue is the same
//! operations: wherever the output is wider than the narrow path, both
//! kernels give the same bits. (The narrow path's dot products reduce
//! their lanes in a different order, so a network's output layer may
//! differ in the last place between the two.)
//!
//! Why our own and not the `gemm` crate, which has AVX2 kernels too: the
//! crate reaches about half of the FMA peak at 1024³ and less on the layer
//! shapes UADA runs (`uada bench` prints both; measured in
//! results/bench/README.md), and it cannot fuse the bias, ReLU and dropout
//! mask into its stores.

use std::arch::x86_64::*;

use super::types::{Tile, TileEpilogue, NR};
use crate::nn::mask::simd::half_group_masks;

/// `panel[p·NR + jj] = src[jj·cs + p]` for a full panel: each block of
/// 8 columns × 8 depths is loaded as 8 rows of `src` and transposed.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn transpose_panel(panel: &mut [f32], src: *const f32, cs: isize, kc: usize) {
    let out = panel.as_mut_ptr();
    let full = kc / 8 * 8;
    for jj0 in (0..NR).step_by(8) {
        let col = |i: usize| src.offset((jj0 + i) as isize * cs);
        for p0 in (0..full).step_by(8) {
            let r: [__m256; 8] = std::array::from_fn(|i| _mm256_loadu_ps(col(i).add(p0)));
            let t0 = _mm256_unpacklo_ps(r[0], r[1]);
            let t1 = _mm256_unpackhi_ps(r[0], r[1]);
            let t2 = _mm256_unpacklo_ps(r[2], r[3]);
            let t3 = _mm256_unpackhi_ps(r[2], r[3]);
            let t4 = _mm256_unpacklo_ps(r[4], r[5]);
            let t5 = _mm256_unpackhi_ps(r[4], r[5]);
            let t6 = _mm256_unpacklo_ps(r[6], r[7]);
            let t7 = _mm256_unpackhi_ps(r[6], r[7]);
            let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
            let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
            let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
            let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
            let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
            let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
            let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
            let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
            let cols = [
                _mm256_permute2f128_ps::<0x20>(u0, u4),
                _mm256_permute2f128_ps::<0x20>(u1, u5),
                _mm256_permute2f128_ps::<0x20>(u2, u6),
                _mm256_permute2f128_ps::<0x20>(u3, u7),
                _mm256_permute2f128_ps::<0x31>(u0, u4),
                _mm256_permute2f128_ps::<0x31>(u1, u5),
                _mm256_permute2f128_ps::<0x31>(u2, u6),
                _mm256_permute2f128_ps::<0x31>(u3, u7),
            ];
            for (q, v) in cols.into_iter().enumerate() {
                _mm256_storeu_ps(out.add((p0 + q) * NR + jj0), v);
            }
        }
        for p in full..kc {
            for i in 0..8 {
                *out.add(p * NR + jj0 + i) = *col(i).add(p);
            }
        }
    }
}

/// `Σ_p x[p]·y[p]` over `k` contiguous elements: four 8-lane accumulators,
/// laid out as the AVX-512 dot's two 16-lane ones.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn dot(x: *const f32, y: *const f32, k: usize) -> f32 {
    let mut s = [_mm256_setzero_ps(); 4];
    let mut p = 0;
    while p + 32 <= k {
        for (q, acc) in s.iter_mut().enumerate() {
            *acc = _mm256_fmadd_ps(_mm256_loadu_ps(x.add(p + 8 * q)), _mm256_loadu_ps(y.add(p + 8 * q)), *acc);
        }
        p += 32;
    }
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    while p < k {
        let left = (k - p).min(16) as i32;
        for (q, acc) in s.iter_mut().take(2).enumerate() {
            let m = _mm256_cmpgt_epi32(_mm256_set1_epi32(left - 8 * q as i32), lanes);
            let (xa, ya) = (x.wrapping_add(p + 8 * q), y.wrapping_add(p + 8 * q));
            *acc = _mm256_fmadd_ps(_mm256_maskload_ps(xa, m), _mm256_maskload_ps(ya, m), *acc);
        }
        p += left as usize;
    }
    // Lanes 0–15 of s0 + s1, then halves added down to one.
    let h = _mm256_add_ps(_mm256_add_ps(s[0], s[2]), _mm256_add_ps(s[1], s[3]));
    let q = _mm_add_ps(_mm256_castps256_ps128(h), _mm256_extractf128_ps::<1>(h));
    let d = _mm_add_ps(q, _mm_movehl_ps(q, q));
    _mm_cvtss_f32(d) + _mm_cvtss_f32(_mm_shuffle_ps::<1>(d, d))
}

/// The `rows`-high kernel for half `h` of a tile's panel (columns
/// `16h..16h+16`; the tile must have more than `16h` columns).
#[inline(always)]
pub(super) unsafe fn kernel_dispatch(rows: usize, t: Tile, h: usize, epi: Option<TileEpilogue>) {
    match rows {
        6 => half::<6>(t, h, epi),
        5 => half::<5>(t, h, epi),
        4 => half::<4>(t, h, epi),
        3 => half::<3>(t, h, epi),
        2 => half::<2>(t, h, epi),
        _ => half::<1>(t, h, epi),
    }
}

/// Lane masks of the first `cols` (≤ 16) columns, as two 8-lane halves.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn column_masks(cols: usize) -> (__m256i, __m256i) {
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    (_mm256_cmpgt_epi32(_mm256_set1_epi32(cols as i32), lanes), _mm256_cmpgt_epi32(_mm256_set1_epi32(cols as i32 - 8), lanes))
}

/// Half `h` (columns `16h..16h+16` of the panel) of an `R`-row tile:
/// `c (+)= Σ_p ap[p,·] ⊗ bp[p,·]`, then the epilogue.
#[target_feature(enable = "avx2,fma")]
unsafe fn half<const R: usize>(t: Tile, h: usize, epi: Option<TileEpilogue>) {
    let Tile { kc, a, bp, c, ldc, cols, load_c } = t;
    let cols = (cols - 16 * h).min(16);
    let bp = bp.add(16 * h);
    let c = c.add(16 * h);
    let mut lo = [_mm256_setzero_ps(); R];
    let mut hi = [_mm256_setzero_ps(); R];
    let mut rows = [a.ptr; R];
    for (r, ptr) in rows.iter_mut().enumerate() {
        *ptr = a.ptr.offset(r as isize * a.rs);
    }
    for p in 0..kc {
        let b0 = _mm256_load_ps(bp.add(p * NR));
        let b1 = _mm256_load_ps(bp.add(p * NR + 8));
        let step = p as isize * a.cs;
        for r in 0..R {
            let x = _mm256_set1_ps(*rows[r].offset(step));
            lo[r] = _mm256_fmadd_ps(x, b0, lo[r]);
            hi[r] = _mm256_fmadd_ps(x, b1, hi[r]);
        }
    }
    let full = cols == 16;
    let (m0, m1) = column_masks(cols);
    let load = |p: *const f32, m: __m256i| if full { _mm256_loadu_ps(p) } else { _mm256_maskload_ps(p, m) };
    let bias = epi.map(|te| {
        let b = te.e.bias.add(te.group * NR + 16 * h);
        (load(b, m0), load(b.wrapping_add(8), m1))
    });
    for r in 0..R {
        let row = c.add(r * ldc);
        // Masked-off lanes are never touched, so the second half's address
        // may lie past the row when `cols ≤ 8`.
        let row_hi = row.wrapping_add(8);
        let (mut v0, mut v1) = (lo[r], hi[r]);
        if load_c {
            v0 = _mm256_add_ps(load(row, m0), v0);
            v1 = _mm256_add_ps(load(row_hi, m1), v1);
        }
        if let (Some(te), Some((b0, b1))) = (epi, bias) {
            v0 = _mm256_add_ps(v0, b0);
            v1 = _mm256_add_ps(v1, b1);
            if te.e.relu {
                v0 = _mm256_max_ps(v0, _mm256_setzero_ps());
                v1 = _mm256_max_ps(v1, _mm256_setzero_ps());
            }
            if let Some((key, threshold, keep)) = te.e.mask {
                let base = (((te.e.row0 + te.row + r) * te.groups + te.group) * 16) as u32;
                let (k0, k1) = half_group_masks(key, base, threshold, h == 1);
                let keep = _mm256_set1_ps(keep);
                v0 = _mm256_and_ps(k0, _mm256_mul_ps(v0, keep));
                v1 = _mm256_and_ps(k1, _mm256_mul_ps(v1, keep));
            }
        }
        if full {
            _mm256_storeu_ps(row, v0);
            _mm256_storeu_ps(row_hi, v1);
        } else {
            _mm256_maskstore_ps(row, m0, v0);
            _mm256_maskstore_ps(row_hi, m1, v1);
        }
    }
}
