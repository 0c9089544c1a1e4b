//! MC-dropout masks as a function of position: counter-based, so any tiling
//! of a layer (or a kernel's store epilogue) can make them.
//!
//! A stochastic pass draws one 64-bit key from its [`MaskRng`]; the mask of
//! the input of layer `l` keeps element `(row, col)` when a 16-bit value
//! hashed from `(key, l, row, col)` is at least `round(p · 65536)`, and
//! scales kept elements by `1/(1 − p)`. The value is half of a 32-bit hash:
//! columns are taken in groups of 32 (the multiply's panel width), and
//! column `32g + o` of a row uses the low (`o < 16`) or high half of the hash
//! of counter `(row · groups + g) · 16 + o mod 16`. The hash is two rounds of
//! Wellons' `lowbias32` with the layer's key words mixed in, a bijection on
//! the counter for each key.
//!
//! Why not a stream: drawing masks from xoshiro256++ one `u64` per four
//! elements, and a separate pass applying bias, ReLU and the mask to each
//! layer's output (which does not fit in L2 at T = 100), are each a large
//! share of a UADA profile at T = 100. A stream fixes the order of the
//! draws, so the mask could only be made after the whole layer; a hash of
//! the position lets the multiply's kernels apply bias, ReLU and the mask
//! to each tile while it is still in registers ([`super::sgemm`]), a
//! vector of lanes at a time, and makes the masks independent of how rows
//! are split over threads. The fast path, the dfdx path and the backward
//! passes all take their masks from here, so they agree exactly.

use super::rng::MaskRng;
use super::spec::Pass;

/// Columns per hash group (one AVX-512 register of 32-bit hashes covers
/// 32 columns: the low halves give the first 16, the high halves the rest).
pub const GROUP: usize = 32;

/// The masks of one stochastic pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassMask {
    key: u64,
    /// Added to every row index before hashing: a pass over rows
    /// `row0..row0 + n` of a larger matrix makes that matrix's masks.
    pub row0: usize,
    /// Keep when the 16-bit value is at least this.
    pub threshold: u32,
    /// Scale of a kept element, `1/(1 − p)`.
    pub keep: f32,
}

/// The two key words of layer `l`'s mask.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerKey {
    pub k0: u32,
    pub k1: u32,
}

#[inline(always)]
fn lowbias32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^ (x >> 16)
}

/// The 32-bit hash of `counter` under a layer's key.
#[inline(always)]
pub fn hash(k: LayerKey, counter: u32) -> u32 {
    lowbias32(lowbias32(counter ^ k.k0) ^ k.k1)
}

impl PassMask {
    /// A pass's masks at dropout rate `p`, drawing one value from `rng`.
    pub fn draw(rng: &mut MaskRng, p: f32) -> Self {
        Self::keyed(rng.next_u64(), 0, p)
    }

    /// A pass's masks from a given key, rows counted from `row0`.
    pub fn keyed(key: u64, row0: usize, p: f32) -> Self {
        PassMask { key, row0, threshold: (p as f64 * 65536.0).round() as u32, keep: 1.0 / (1.0 - p) }
    }

    /// The masks a forward pass of a network with dropout rate `p` uses
    /// (`None` for a mean pass or `p = 0`; a stochastic pass draws its key).
    pub fn of(pass: &mut Pass<'_>, p: f32) -> Option<Self> {
        match pass {
            Pass::Stochastic(rng) if p > 0.0 => Some(Self::draw(rng, p)),
            Pass::Keyed { key, row0 } if p > 0.0 => Some(Self::keyed(*key, *row0, p)),
            _ => None,
        }
    }

    /// The key words of the mask on the input of layer `layer`.
    pub fn layer(&self, layer: usize) -> LayerKey {
        // SplitMix64 of (key, layer): distinct layers get unrelated words.
        let mut z = self.key.wrapping_add((layer as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        LayerKey { k0: z as u32, k1: (z >> 32) as u32 }
    }

    /// Whether element `(row, col)` of a `width`-column layer input is kept
    /// (the definition; [`PassMask::fill`] and the kernel make the same).
    pub fn kept(&self, k: LayerKey, width: usize, row: usize, col: usize) -> bool {
        let groups = width.div_ceil(GROUP);
        let (g, o) = (col / GROUP, col % GROUP);
        let counter = (((self.row0 + row) * groups + g) * 16 + o % 16) as u32;
        let h = hash(k, counter);
        let half = if o < 16 { h & 0xFFFF } else { h >> 16 };
        half >= self.threshold
    }

    /// Writes the mask (`0` or `1/(1 − p)`) of layer `layer`'s input for
    /// rows `row0..row0 + out.len()/width` into `out` (row-major).
    pub fn fill(&self, layer: usize, width: usize, row0: usize, out: &mut [f32]) {
        self.fill_with(super::cpu::kernel(), layer, width, row0, out)
    }

    /// [`PassMask::fill`] with the vector code of `kernel` (the scalar code
    /// for the `gemm` crate's, or where the CPU lacks `kernel`'s
    /// instructions); every choice writes the same mask.
    pub fn fill_with(&self, kernel: super::cpu::Kernel, layer: usize, width: usize, row0: usize, out: &mut [f32]) {
        self.fill_from(kernel, layer, width, row0, None, out)
    }

    /// `out ← mask ⊙ src` in one pass (`src` the same shape as `out`): the
    /// bits of [`PassMask::fill`] followed by a multiply by `src`, without
    /// writing the mask first (MC dropout's stacked passes apply the next
    /// layer's mask to the once-computed first layer this way).
    pub fn fill_times(&self, layer: usize, width: usize, row0: usize, src: &[f32], out: &mut [f32]) {
        self.fill_times_with(super::cpu::kernel(), layer, width, row0, src, out)
    }

    /// [`PassMask::fill_times`] with the vector code of `kernel`.
    pub fn fill_times_with(&self, kernel: super::cpu::Kernel, layer: usize, width: usize, row0: usize, src: &[f32], out: &mut [f32]) {
        assert_eq!(src.len(), out.len(), "fill_times: src and out differ in length");
        self.fill_from(kernel, layer, width, row0, Some(src), out)
    }

    fn fill_from(&self, kernel: super::cpu::Kernel, layer: usize, width: usize, row0: usize, src: Option<&[f32]>, out: &mut [f32]) {
        let (k, row0) = (self.layer(layer), self.row0 + row0);
        #[cfg(target_arch = "x86_64")]
        {
            use super::cpu::Kernel;
            if kernel == Kernel::Avx2 && kernel.supported() {
                // SAFETY: AVX2 is present (checked at run time).
                unsafe { fill_avx2(self, k, width, row0, src, out) };
                return;
            }
            if kernel == Kernel::Avx512 && kernel.supported() {
                // SAFETY: AVX-512F is present (checked at run time).
                unsafe { fill_avx512(self, k, width, row0, out) };
            } else {
                fill_scalar(self, k, width, row0, out);
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = kernel;
            fill_scalar(self, k, width, row0, out);
        }
        if let Some(src) = src {
            out.iter_mut().zip(src).for_each(|(m, &v)| *m *= v);
        }
    }

    /// `x ← x ⊙ mask` for layer `layer`'s input (`n × width`, row-major).
    pub fn apply(&self, layer: usize, width: usize, x: &mut [f32]) {
        let k = self.layer(layer);
        let groups = width.div_ceil(GROUP);
        for (row, r) in x.chunks_exact_mut(width).enumerate() {
            for (g, seg) in r.chunks_mut(GROUP).enumerate() {
                let base = (((self.row0 + row) * groups + g) * 16) as u32;
                for (o, v) in seg.iter_mut().enumerate() {
                    let h = hash(k, base + (o % 16) as u32);
                    let half = if o < 16 { h & 0xFFFF } else { h >> 16 };
                    if half < self.threshold {
                        *v = 0.0;
                    } else {
                        *v *= self.keep;
                    }
                }
            }
        }
    }
}

fn fill_scalar(m: &PassMask, k: LayerKey, width: usize, row0: usize, out: &mut [f32]) {
    let groups = width.div_ceil(GROUP);
    for (r, row) in out.chunks_exact_mut(width).enumerate() {
        for (g, seg) in row.chunks_mut(GROUP).enumerate() {
            let base = (((row0 + r) * groups + g) * 16) as u32;
            for (o, v) in seg.iter_mut().enumerate() {
                let h = hash(k, base + (o % 16) as u32);
                let half = if o < 16 { h & 0xFFFF } else { h >> 16 };
                *v = if half >= m.threshold { m.keep } else { 0.0 };
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) mod simd {
    use std::arch::x86_64::*;

    use crate::nn::mask::LayerKey;

    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn lowbias32(x: __m512i) -> __m512i {
        let x = _mm512_xor_si512(x, _mm512_srli_epi32::<16>(x));
        let x = _mm512_mullo_epi32(x, _mm512_set1_epi32(0x7feb_352d_u32 as i32));
        let x = _mm512_xor_si512(x, _mm512_srli_epi32::<15>(x));
        let x = _mm512_mullo_epi32(x, _mm512_set1_epi32(0x846c_a68b_u32 as i32));
        _mm512_xor_si512(x, _mm512_srli_epi32::<16>(x))
    }

    /// Keep-masks of the 32 columns of group `g` in one row: lanes of the
    /// first 16 columns, lanes of the next 16. `base` is the group's first
    /// counter, `(row · groups + g) · 16`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub unsafe fn group_masks(k: LayerKey, base: u32, threshold: u32) -> (__mmask16, __mmask16) {
        let lanes = _mm512_set_epi32(15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0);
        let c = _mm512_add_epi32(_mm512_set1_epi32(base as i32), lanes);
        let h = lowbias32(_mm512_xor_si512(lowbias32(_mm512_xor_si512(c, _mm512_set1_epi32(k.k0 as i32))), _mm512_set1_epi32(k.k1 as i32)));
        let t = _mm512_set1_epi32(threshold as i32);
        let lo = _mm512_and_si512(h, _mm512_set1_epi32(0xFFFF));
        let hi = _mm512_srli_epi32::<16>(h);
        (_mm512_cmpge_epu32_mask(lo, t), _mm512_cmpge_epu32_mask(hi, t))
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn lowbias32_8(x: __m256i) -> __m256i {
        let x = _mm256_xor_si256(x, _mm256_srli_epi32::<16>(x));
        let x = _mm256_mullo_epi32(x, _mm256_set1_epi32(0x7feb_352d_u32 as i32));
        let x = _mm256_xor_si256(x, _mm256_srli_epi32::<15>(x));
        let x = _mm256_mullo_epi32(x, _mm256_set1_epi32(0x846c_a68b_u32 as i32));
        _mm256_xor_si256(x, _mm256_srli_epi32::<16>(x))
    }

    /// Keep-masks (all bits set where kept) of 16 columns of a group in one
    /// row, as two 8-lane halves: its first 16 columns (`high` false, the
    /// hashes' low halves) or its last 16 (`high`, the high halves). `base`
    /// is the group's first counter, as for [`group_masks`].
    #[inline]
    #[target_feature(enable = "avx2")]
    pub unsafe fn half_group_masks(k: LayerKey, base: u32, threshold: u32, high: bool) -> (__m256, __m256) {
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let (k0, k1) = (_mm256_set1_epi32(k.k0 as i32), _mm256_set1_epi32(k.k1 as i32));
        // 16-bit values are below 2³¹, so a signed compare with threshold − 1 is `≥ threshold`.
        let t = _mm256_set1_epi32(threshold as i32 - 1);
        let keep = |first: u32| {
            let c = _mm256_add_epi32(_mm256_set1_epi32(first as i32), lanes);
            let h = lowbias32_8(_mm256_xor_si256(lowbias32_8(_mm256_xor_si256(c, k0)), k1));
            let v = if high { _mm256_srli_epi32::<16>(h) } else { _mm256_and_si256(h, _mm256_set1_epi32(0xFFFF)) };
            _mm256_castsi256_ps(_mm256_cmpgt_epi32(v, t))
        };
        (keep(base), keep(base.wrapping_add(8)))
    }

    /// Keep-masks of all 32 columns of a group in one row from one hash of
    /// its 16 counters: `((cols 0..8, 8..16), (cols 16..24, 24..32))`, the
    /// same lanes as [`half_group_masks`] gives for each half.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub unsafe fn group_keeps_8(k: LayerKey, base: u32, threshold: u32) -> ((__m256, __m256), (__m256, __m256)) {
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let (k0, k1) = (_mm256_set1_epi32(k.k0 as i32), _mm256_set1_epi32(k.k1 as i32));
        let t = _mm256_set1_epi32(threshold as i32 - 1);
        let low16 = _mm256_set1_epi32(0xFFFF);
        let halves = |first: u32| {
            let c = _mm256_add_epi32(_mm256_set1_epi32(first as i32), lanes);
            let h = lowbias32_8(_mm256_xor_si256(lowbias32_8(_mm256_xor_si256(c, k0)), k1));
            let lo = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_and_si256(h, low16), t));
            let hi = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_srli_epi32::<16>(h), t));
            (lo, hi)
        };
        let ((l0, h0), (l1, h1)) = (halves(base), halves(base.wrapping_add(8)));
        ((l0, l1), (h0, h1))
    }
}

/// The AVX2 fill (times `src` element by element when given): each
/// 16-counter hash of a group is computed once and gives both of its
/// halves (columns `0..16` from the low 16 bits, `16..32` from the high
/// ones), and whole 8-lane runs are stored straight into the row, rather
/// than hashing every counter twice (once per half, as a kernel tile that
/// covers one half must) and copying each run through a stack array, which
/// costs a visible share of the augmenter's time in a profile of a Walker2d
/// UADA grid cell at T = 20 (results/bench/README.md).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fill_avx2(m: &PassMask, k: LayerKey, width: usize, row0: usize, src: Option<&[f32]>, out: &mut [f32]) {
    use std::arch::x86_64::*;
    let groups = width.div_ceil(GROUP);
    let keep = _mm256_set1_ps(m.keep);
    for (r, row) in out.chunks_exact_mut(width).enumerate() {
        let src_row = src.map(|s| &s[r * width..(r + 1) * width]);
        for g in 0..groups {
            let base = (((row0 + r) * groups + g) * 16) as u32;
            let c0 = g * GROUP;
            let cols = (width - c0).min(GROUP);
            let (lo, hi) = simd::group_keeps_8(k, base, m.threshold);
            let runs = [lo.0, lo.1, hi.0, hi.1];
            for (q, kept) in runs.into_iter().enumerate() {
                let start = c0 + 8 * q;
                if start >= c0 + cols {
                    break;
                }
                let n = (c0 + cols - start).min(8);
                let mut v = _mm256_and_ps(kept, keep);
                if n == 8 {
                    if let Some(s) = src_row {
                        v = _mm256_mul_ps(v, _mm256_loadu_ps(s.as_ptr().add(start)));
                    }
                    _mm256_storeu_ps(row.as_mut_ptr().add(start), v);
                } else {
                    let mut lanes = [0.0f32; 8];
                    _mm256_storeu_ps(lanes.as_mut_ptr(), v);
                    for (j, out) in row[start..start + n].iter_mut().enumerate() {
                        *out = src_row.map_or(lanes[j], |s| lanes[j] * s[start + j]);
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fill_avx512(m: &PassMask, k: LayerKey, width: usize, row0: usize, out: &mut [f32]) {
    use std::arch::x86_64::*;
    let groups = width.div_ceil(GROUP);
    let keep = _mm512_set1_ps(m.keep);
    for (r, row) in out.chunks_exact_mut(width).enumerate() {
        for g in 0..groups {
            let base = (((row0 + r) * groups + g) * 16) as u32;
            let (k0, k1) = simd::group_masks(k, base, m.threshold);
            let c0 = g * GROUP;
            let cols = (width - c0).min(GROUP);
            let w0: __mmask16 = if cols >= 16 { 0xFFFF } else { ((1u32 << cols) - 1) as u16 };
            let w1: __mmask16 = if cols >= 32 {
                0xFFFF
            } else if cols > 16 {
                ((1u32 << (cols - 16)) - 1) as u16
            } else {
                0
            };
            let p = row.as_mut_ptr().add(c0);
            _mm512_mask_storeu_ps(p, w0, _mm512_maskz_mov_ps(k0, keep));
            _mm512_mask_storeu_ps(p.wrapping_add(16), w1, _mm512_maskz_mov_ps(k1, keep));
        }
    }
}
