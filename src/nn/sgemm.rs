//! f32 matrix multiply on AVX-512, for the network fast path.
//!
//! The `gemm` crate that dfdx uses reaches its AVX-512 kernels only when
//! built on nightly Rust; on stable it runs AVX2 kernels, which on this
//! machine's cores (Sapphire Rapids, two 512-bit FMA ports) top out at about
//! half of what the FMA units can do. This module is a small BLIS-style
//! multiply with one AVX-512 micro-kernel that the fast path calls instead
//! when the CPU has `avx512f` (checked at run time, once); elsewhere
//! [`crate::nn`] keeps calling the `gemm` crate.
//!
//! Layout: `C (m × n, row stride ldc) (+)= A (m × k) · B (k × n)`, the
//! operands given by element pointers and (column, row) strides, so the
//! three layouts the backward pass needs (`X·Wᵀ`, `Gᵀ·X`, `G·W`) need no
//! transposed copies. `k` is cut into blocks of [`KC`]; each block packs `B`
//! into panels of [`NR`] columns (zero-padded; a transposed `B` with AVX-512
//! gathers), and the micro-kernel keeps an `mr × NR` tile of `C` in `2·mr`
//! registers while it broadcasts `A`'s elements straight from `A` (its rows
//! or columns stay in L1 across a tile). Outputs at most six columns wide
//! (a network's last layer) take a dot-product path instead of a tile that
//! would waste most of its lanes. A forward layer's bias, ReLU and dropout
//! mask are applied to each tile before it is stored ([`Epilogue`]).
//!
//! The tile height `mr` is measured, not assumed ([`tuning`]): at first use
//! each of [`MR_CANDIDATES`] runs a layer-sized multiply and the fastest is
//! kept. (Profiling on an Intel Xeon found the tile shape worth a few per
//! cent either way, 8 rows best on the AMD EPYC it was first tuned on; what
//! had held UADA to 43% of the ceiling there was the work outside the
//! multiply, now in the epilogue: see [`super::mask`].)
//!
//! Results do not depend on the thread count or the tile height: threads
//! split rows and column panels, never `k`, and every element sums its
//! products in the same order for any `mr`.

use std::arch::x86_64::*;

use rayon::prelude::*;

use super::mask::{simd::group_masks, LayerKey, GROUP};

/// Rows of `C` per micro-tile where nothing was measured (no AVX-512).
pub const MR: usize = 8;
/// Columns of `C` per micro-tile (two 16-lane registers).
pub const NR: usize = 32;
/// Depth of one packed block.
pub const KC: usize = 256;

/// Micro-tile rows and depth block in force, and how they were chosen.
#[derive(Clone, Copy, Debug)]
pub struct Tuning {
    /// Rows of `C` per micro-tile (`2·mr` accumulators of 16 lanes).
    pub mr: usize,
    /// Depth block. Fixed at [`KC`]: it sets the order in which each element
    /// sums its products, so choosing it per machine would change results.
    pub kc: usize,
    /// GFLOP/s each of [`MR_CANDIDATES`] reached at start-up (one thread,
    /// best of several calls); zeros when `UADA_SGEMM_MR` chose.
    pub measured: [f64; MR_CANDIDATES.len()],
}

/// Micro-tile heights tried at start-up. All keep the tile in registers
/// (14 rows: 28 accumulators, two of `B`, one broadcast).
pub const MR_CANDIDATES: [usize; 4] = [6, 8, 12, 14];

/// The tuning in force: `UADA_SGEMM_MR` if set (1–14), otherwise the
/// candidate height that ran a layer-sized multiply (384 × 256 · 256, the
/// 3×256 critics' shape) fastest on this machine, measured once, on first
/// use, in about 20 ms. The micro-tile height changes only speed: every
/// element sums its products in the same order for any height.
pub fn tuning() -> Tuning {
    static T: std::sync::OnceLock<Tuning> = std::sync::OnceLock::new();
    *T.get_or_init(|| {
        let forced = std::env::var("UADA_SGEMM_MR").ok().and_then(|v| v.parse::<usize>().ok()).filter(|mr| (1..=14).contains(mr));
        match forced {
            Some(mr) => Tuning { mr, kc: KC, measured: [0.0; MR_CANDIDATES.len()] },
            None if available() => autotune(),
            None => Tuning { mr: MR, kc: KC, measured: [0.0; MR_CANDIDATES.len()] },
        }
    })
}

/// Times each of [`MR_CANDIDATES`] on one thread, rounds interleaved so a
/// burst of load on a shared machine hits every candidate alike, and keeps
/// the fastest (best call of each).
fn autotune() -> Tuning {
    let mut measured = [0.0f64; MR_CANDIDATES.len()];
    for _round in 0..3 {
        for (i, &mr) in MR_CANDIDATES.iter().enumerate() {
            let g = gflops_with(Tuning { mr, kc: KC, measured: [0.0; MR_CANDIDATES.len()] }, 384, 256, 256, 3, 1).unwrap_or(0.0);
            measured[i] = measured[i].max(g);
        }
    }
    let best = (0..MR_CANDIDATES.len()).max_by(|&a, &b| measured[a].total_cmp(&measured[b])).unwrap_or(1);
    Tuning { mr: MR_CANDIDATES[best], kc: KC, measured }
}

/// Whether this CPU runs the AVX-512 kernel (checked once; [`super::cpu`]).
pub fn available() -> bool {
    super::cpu::avx512()
}

/// An operand: element `(i, j)` is at `ptr + i·rs + j·cs`.
#[derive(Clone, Copy)]
pub struct Operand {
    pub ptr: *const f32,
    pub cs: isize,
    pub rs: isize,
}

impl Operand {
    #[inline(always)]
    unsafe fn at(&self, i: usize, j: usize) -> f32 {
        *self.ptr.offset(i as isize * self.rs + j as isize * self.cs)
    }
}

#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
// SAFETY: tasks write disjoint tiles of C (see `sgemm`).
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}
impl SendPtr {
    // A method, so closures capture the wrapper and not the bare pointer.
    fn get(&self) -> *mut f32 {
        self.0
    }
}
#[derive(Clone, Copy)]
struct SendOperand(Operand);
// SAFETY: operands are only read while `sgemm` runs.
unsafe impl Send for SendOperand {}
unsafe impl Sync for SendOperand {}
impl SendOperand {
    fn get(&self) -> Operand {
        self.0
    }
}

thread_local! {
    static PACKED_B: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// Rows of `A` one task runs down each panel of `B` (they stay in L2).
pub const MC: usize = 128;

/// A buffer of at least `len` floats from `slot`, and the offset of its
/// first 64-byte aligned element. The buffer is taken out of the
/// thread-local (not borrowed), so a nested call on this thread while it
/// waits on rayon just allocates its own.
fn scratch(slot: &'static std::thread::LocalKey<std::cell::Cell<Vec<f32>>>, len: usize) -> (Vec<f32>, usize) {
    let mut v = slot.with(|c| c.take());
    if v.len() < len + 16 {
        v = vec![0.0; len + 16];
    }
    let off = v.as_ptr().align_offset(64).min(15);
    (v, off)
}

/// `c (m × n, row stride ldc) = (accumulate ? c : 0) + a · b`, split over
/// rayon tasks on the current pool when `threads > 1` and the product is
/// big enough.
///
/// Loop order (BLIS): for each depth block, `B` is packed once (by the
/// tasks that use each panel, or in parallel beforehand); a task takes
/// blocks of up to [`MC`] rows of `A` (they stay in L2) and, for each panel
/// of `B` in its share (the panel stays in L1), runs the micro-kernel down
/// the block's strips of `mr` rows.
///
/// # Safety
/// The CPU must support AVX-512F ([`available`]); every element the
/// strides describe must be inside live allocations; `c` must not overlap
/// `a` or `b`, and `ldc ≥ n`.
#[allow(clippy::too_many_arguments)]
pub unsafe fn sgemm(m: usize, n: usize, k: usize, c: *mut f32, ldc: usize, accumulate: bool, a: Operand, b: Operand, threads: usize) {
    sgemm_then(m, n, k, c, ldc, accumulate, a, b, threads, None)
}

/// What the kernel does to a tile of a layer's output before storing it:
/// `y = mask ⊙ act(acc + bias)`, so the forward pass needs no second pass
/// over its output. The mask is [`super::mask`]'s for the output viewed as
/// the next layer's input, rows counted from `row0`.
#[derive(Clone, Copy)]
pub struct Epilogue {
    /// `n` biases.
    pub bias: *const f32,
    pub relu: bool,
    /// Key words, threshold and keep scale of the mask.
    pub mask: Option<(LayerKey, u32, f32)>,
    /// Global index of `C`'s first row (for the mask's counters).
    pub row0: usize,
}
// SAFETY: the bias is only read while `sgemm_then` runs.
unsafe impl Send for Epilogue {}
unsafe impl Sync for Epilogue {}

impl Epilogue {
    /// The epilogue of one element (the paths that do not fuse it).
    #[inline]
    unsafe fn scalar(&self, v: f32, n: usize, i: usize, j: usize) -> f32 {
        let mut v = v + *self.bias.add(j);
        if self.relu {
            v = v.max(0.0);
        }
        if let Some((k, threshold, keep)) = self.mask {
            let groups = n.div_ceil(GROUP);
            let (g, o) = (j / GROUP, j % GROUP);
            let h = super::mask::hash(k, (((self.row0 + i) * groups + g) * 16 + o % 16) as u32);
            let half = if o < 16 { h & 0xFFFF } else { h >> 16 };
            v = if half >= threshold { v * keep } else { 0.0 };
        }
        v
    }
}

/// [`sgemm`], then `epilogue` on every element of `C` (fused into the
/// kernel's stores on the last depth block).
///
/// # Safety
/// As [`sgemm`]; `epilogue.bias` must point at `n` floats.
#[allow(clippy::too_many_arguments)]
pub unsafe fn sgemm_then(
    m: usize,
    n: usize,
    k: usize,
    c: *mut f32,
    ldc: usize,
    accumulate: bool,
    a: Operand,
    b: Operand,
    threads: usize,
    epilogue: Option<Epilogue>,
) {
    sgemm_tuned(tuning(), m, n, k, c, ldc, accumulate, a, b, threads, epilogue)
}

/// [`sgemm_then`] with the given micro-tile rows and depth block.
///
/// # Safety
/// As [`sgemm_then`]; `tune.mr` in `1..=14`, `tune.kc ≥ 1`.
#[allow(clippy::too_many_arguments)]
pub unsafe fn sgemm_tuned(
    tune: Tuning,
    m: usize,
    n: usize,
    k: usize,
    c: *mut f32,
    ldc: usize,
    accumulate: bool,
    a: Operand,
    b: Operand,
    threads: usize,
    epilogue: Option<Epilogue>,
) {
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 && !accumulate {
        for i in 0..m {
            std::ptr::write_bytes(c.add(i * ldc), 0, n);
        }
    }
    if k == 0 || (n <= NARROW && a.cs == 1 && b.rs == 1) {
        if k > 0 {
            narrow(m, n, k, c, ldc, accumulate, a, b, threads);
        }
        if let Some(e) = epilogue {
            for i in 0..m {
                for j in 0..n {
                    let v = c.add(i * ldc + j);
                    *v = e.scalar(*v, n, i, j);
                }
            }
        }
        return;
    }
    let panels = n.div_ceil(NR);
    let (mr, kcmax) = (tune.mr, tune.kc);
    let (mut pb, off) = scratch(&PACKED_B, panels * NR * kcmax.min(k));
    let c_ptr = SendPtr(c);
    let a_op = SendOperand(a);
    let b_op = SendOperand(b);
    let parallel = threads > 1 && m * n * k >= 64 * 64 * 64;
    // Up to OWN_ROWS rows with a panel per thread, each task packs its own
    // panels and runs every row against them: no serial packing, one
    // fork-join. Otherwise B is packed first (in parallel) and tasks split
    // row blocks × chunks of panels.
    const OWN_ROWS: usize = 512;
    let own_panels = parallel && m <= OWN_ROWS && panels >= threads;
    let blocks = m.div_ceil(MC);
    let chunks = if own_panels {
        threads.min(panels)
    } else if parallel && blocks < 2 * threads {
        panels.min((2 * threads).div_ceil(blocks))
    } else {
        1
    };
    let per_chunk = panels.div_ceil(chunks);
    let mut p0 = 0;
    while p0 < k {
        let kc = kcmax.min(k - p0);
        let load_c = accumulate || p0 > 0;
        let epi = if p0 + kc == k { epilogue } else { None };
        let packed = SendPtr(pb.as_mut_ptr().add(off));
        // Rows i0..i1 against panels first..last (already packed).
        let compute = |i0: usize, i1: usize, first: usize, last: usize| {
            let a = a_op.get();
            for blk in (i0..i1).step_by(MC) {
                let rows = MC.min(i1 - blk);
                for j in first..last {
                    let cols = NR.min(n - j * NR);
                    let bp = packed.get().add(j * NR * kc) as *const f32;
                    for r0 in (blk..blk + rows).step_by(mr) {
                        let dst = c_ptr.get().add(r0 * ldc + j * NR);
                        let at = Operand { ptr: a.ptr.offset(r0 as isize * a.rs + p0 as isize * a.cs), ..a };
                        let tile_epi = epi.map(|e| TileEpilogue { e, row: r0, group: j, groups: panels });
                        kernel_dispatch(mr.min(blk + rows - r0), kc, at, bp, dst, ldc, cols, load_c, tile_epi);
                    }
                }
            }
        };
        // SAFETY (all three branches): panel j lives at packed + j·NR·kc,
        // inside the scratch buffer; concurrent tasks pack disjoint panels
        // and write disjoint tiles of C.
        let pack = |j: usize| pack_panel(std::slice::from_raw_parts_mut(packed.get().add(j * NR * kc), NR * kc), b_op.get(), p0, kc, n, j);
        if own_panels {
            (0..chunks).into_par_iter().for_each(|ch| {
                let (first, last) = (ch * per_chunk, panels.min((ch + 1) * per_chunk));
                (first..last).for_each(pack);
                compute(0, m, first, last);
            });
        } else if parallel {
            (0..panels).into_par_iter().for_each(pack);
            (0..blocks * chunks).into_par_iter().for_each(|t| {
                let (blk, ch) = (t / chunks, t % chunks);
                compute(blk * MC, m.min((blk + 1) * MC), ch * per_chunk, panels.min((ch + 1) * per_chunk));
            });
        } else {
            (0..panels).for_each(pack);
            compute(0, m, 0, panels);
        }
        p0 += kc;
    }
    PACKED_B.with(|c| c.set(pb));
}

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
const NARROW: usize = 6;

/// `c (+)= a·b` for `n ≤ NARROW` with `a`'s rows and `b`'s columns
/// contiguous (a network's output layer, `X·Wᵀ`): one dot product per
/// element, 32 lanes at a time, rows split over `threads`.
#[allow(clippy::too_many_arguments)]
unsafe fn narrow(m: usize, n: usize, k: usize, c: *mut f32, ldc: usize, accumulate: bool, a: Operand, b: Operand, threads: usize) {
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
unsafe fn pack_panel(panel: &mut [f32], b: Operand, p0: usize, kc: usize, n: usize, j: usize) {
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
struct TileEpilogue {
    e: Epilogue,
    row: usize,
    group: usize,
    groups: usize,
}

const _: () = assert!(NR == GROUP, "a panel is one mask group");

#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn kernel_dispatch(
    rows: usize,
    kc: usize,
    a: Operand,
    bp: *const f32,
    c: *mut f32,
    ldc: usize,
    cols: usize,
    load_c: bool,
    epi: Option<TileEpilogue>,
) {
    match rows {
        14 => kernel::<14>(kc, a, bp, c, ldc, cols, load_c, epi),
        13 => kernel::<13>(kc, a, bp, c, ldc, cols, load_c, epi),
        12 => kernel::<12>(kc, a, bp, c, ldc, cols, load_c, epi),
        11 => kernel::<11>(kc, a, bp, c, ldc, cols, load_c, epi),
        10 => kernel::<10>(kc, a, bp, c, ldc, cols, load_c, epi),
        9 => kernel::<9>(kc, a, bp, c, ldc, cols, load_c, epi),
        8 => kernel::<8>(kc, a, bp, c, ldc, cols, load_c, epi),
        7 => kernel::<7>(kc, a, bp, c, ldc, cols, load_c, epi),
        6 => kernel::<6>(kc, a, bp, c, ldc, cols, load_c, epi),
        5 => kernel::<5>(kc, a, bp, c, ldc, cols, load_c, epi),
        4 => kernel::<4>(kc, a, bp, c, ldc, cols, load_c, epi),
        3 => kernel::<3>(kc, a, bp, c, ldc, cols, load_c, epi),
        2 => kernel::<2>(kc, a, bp, c, ldc, cols, load_c, epi),
        _ => kernel::<1>(kc, a, bp, c, ldc, cols, load_c, epi),
    }
}

/// One `R × NR` tile: `c (+)= Σ_p ap[p,·] ⊗ bp[p,·]`, then the epilogue,
/// storing `cols` columns.
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx512f")]
unsafe fn kernel<const R: usize>(
    kc: usize,
    a: Operand,
    bp: *const f32,
    c: *mut f32,
    ldc: usize,
    cols: usize,
    load_c: bool,
    epi: Option<TileEpilogue>,
) {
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
        if let Some(t) = epi {
            let bias = t.e.bias.add(t.group * NR);
            v0 = _mm512_add_ps(v0, _mm512_maskz_loadu_ps(m0, bias));
            v1 = _mm512_add_ps(v1, _mm512_maskz_loadu_ps(m1, bias.wrapping_add(16)));
            if t.e.relu {
                v0 = _mm512_max_ps(v0, _mm512_setzero_ps());
                v1 = _mm512_max_ps(v1, _mm512_setzero_ps());
            }
            if let Some((key, threshold, keep)) = t.e.mask {
                let base = (((t.e.row0 + t.row + r) * t.groups + t.group) * 16) as u32;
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

/// Achieved GFLOP/s of an `m×k · k×n` multiply through [`sgemm`] on the
/// current rayon pool (`None` without AVX-512).
pub fn gflops(m: usize, k: usize, n: usize, reps: usize) -> Option<f64> {
    if !available() {
        return None;
    }
    gflops_with(tuning(), m, k, n, reps, rayon::current_num_threads())
}

/// [`gflops`] under a given tuning and thread count; the best of `reps`
/// timed calls.
pub fn gflops_with(tune: Tuning, m: usize, k: usize, n: usize, reps: usize, threads: usize) -> Option<f64> {
    if !available() {
        return None;
    }
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let mut c = vec![0.0f32; m * n];
    let go = |c: &mut Vec<f32>| unsafe {
        // SAFETY: AVX-512 checked above; row-major buffers of the sizes given.
        sgemm_tuned(
            tune,
            m,
            n,
            k,
            c.as_mut_ptr(),
            n,
            false,
            Operand { ptr: a.as_ptr(), cs: 1, rs: k as isize },
            Operand { ptr: b.as_ptr(), cs: 1, rs: n as isize },
            threads,
            None,
        )
    };
    go(&mut c);
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) {
        let t0 = std::time::Instant::now();
        go(&mut c);
        std::hint::black_box(&c);
        best = best.min(t0.elapsed().as_secs_f64());
    }
    Some(2.0 * (m * k * n) as f64 / best / 1e9)
}
