//! The BLIS-style driver: depth blocks, packed panels of `B`, row blocks
//! of `A`, and the split of that work over rayon tasks.

use rayon::prelude::*;

use super::pack::{narrow, pack_panel, NARROW};
use super::types::{Epilogue, Gemm, Operand, SendOperand, SendPtr, Tile, TileEpilogue, Tuning, MC, NR};
use crate::nn::cpu::Kernel;

thread_local! {
    static PACKED_B: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
    static PACKED_A: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// Packs rows `i0..i0+rows`, depths `p0..p0+kc` of a column-major `a`
/// (`rs == 1`: the weight gradient's `Gᵀ`) into strips of `mr` rows: strip
/// `s`, depth `p`, row `r` at `dst[s·mr·kc + p·mr + r]`.
///
/// Read in place, such an `A` puts each depth of a strip on its own cache
/// line, one row of `G` apart (1 KiB for 256 columns), so a strip's lines
/// crowd into a few of L1's sets and miss on every step. Packed, a strip
/// is `mr·kc` contiguous floats. The block is packed once and read by every
/// panel of `B` (only where there are two or more; against one panel the
/// copy costs more than it saves). Packed strips measured faster at the
/// learners' 256 × 256 · 256 weight gradient and at larger ones
/// (results/bench/README.md).
unsafe fn pack_strips(dst: *mut f32, a: Operand, i0: usize, rows: usize, p0: usize, kc: usize, mr: usize) {
    match mr {
        6 => strips::<6>(dst, a, i0, rows, p0, kc),
        5 => strips::<5>(dst, a, i0, rows, p0, kc),
        4 => strips::<4>(dst, a, i0, rows, p0, kc),
        3 => strips::<3>(dst, a, i0, rows, p0, kc),
        8 => strips::<8>(dst, a, i0, rows, p0, kc),
        12 => strips::<12>(dst, a, i0, rows, p0, kc),
        14 => strips::<14>(dst, a, i0, rows, p0, kc),
        _ => {
            for p in 0..kc {
                for i in 0..rows {
                    *dst.add(i / mr * mr * kc + p * mr + i % mr) = *a.ptr.offset((i0 + i) as isize + (p0 + p) as isize * a.cs);
                }
            }
        }
    }
}

#[inline(always)]
unsafe fn strips<const R: usize>(dst: *mut f32, a: Operand, i0: usize, rows: usize, p0: usize, kc: usize) {
    let full = rows / R * R;
    let base = a.ptr.offset(i0 as isize + p0 as isize * a.cs);
    for s0 in (0..full).step_by(R) {
        let (src, out) = (base.add(s0), dst.add(s0 * kc));
        for p in 0..kc {
            let v = (src.offset(p as isize * a.cs) as *const [f32; R]).read_unaligned();
            (out.add(p * R) as *mut [f32; R]).write_unaligned(v);
        }
    }
    for p in 0..kc {
        for r in 0..rows - full {
            *dst.add(full * kc + p * R + r) = *base.offset(p as isize * a.cs).add(full + r);
        }
    }
}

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

/// The products that need no packed panels, done here: depth 0 (`C`
/// zeroed or kept, then the epilogue) and outputs at most [`NARROW`]
/// columns wide (the dot-product path). Returns whether `g` was one.
unsafe fn without_panels(kernel: Kernel, g: Gemm, threads: usize, epilogue: Option<Epilogue>) -> bool {
    let Gemm { m, n, k, c, ldc, accumulate, a, b } = g;
    if k == 0 && !accumulate {
        for i in 0..m {
            std::ptr::write_bytes(c.add(i * ldc), 0, n);
        }
    }
    if k > 0 && !(n <= NARROW && a.cs == 1 && b.rs == 1) {
        return false;
    }
    if k > 0 {
        narrow(kernel, g, threads);
    }
    if let Some(e) = epilogue {
        for i in 0..m {
            for j in 0..n {
                let v = c.add(i * ldc + j);
                *v = e.scalar(*v, n, i, j);
            }
        }
    }
    true
}

/// [`super::sgemm_then`] with the given kernel, micro-tile rows and depth
/// block.
///
/// # Safety
/// As [`super::sgemm_then`]; the CPU must have `tune.kernel`'s
/// instructions (AVX-512F, or AVX2 and FMA); `tune.mr` in
/// `1..=max_mr(tune.kernel)`, `tune.kc ≥ 1`.
pub unsafe fn sgemm_tuned(tune: Tuning, g: Gemm, threads: usize, epilogue: Option<Epilogue>) {
    let Gemm { m, n, k, c, ldc, accumulate, a, b } = g;
    let kernel = tune.kernel;
    assert!(matches!(kernel, Kernel::Avx512 | Kernel::Avx2), "sgemm runs our kernels only");
    if m == 0 || n == 0 {
        return;
    }
    if without_panels(kernel, g, threads, epilogue) {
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
        let pack_a = a_op.get().rs == 1 && a_op.get().cs != 1 && panels >= 2;
        // Rows i0..i1 against panels first..last (already packed).
        let compute = |i0: usize, i1: usize, first: usize, last: usize| {
            let a = a_op.get();
            let (mut pa, pa_off) = if pack_a { scratch(&PACKED_A, MC.div_ceil(mr) * mr * kc) } else { (Vec::new(), 0) };
            for blk in (i0..i1).step_by(MC) {
                let rows = MC.min(i1 - blk);
                let strips = pa.as_mut_ptr().wrapping_add(pa_off);
                if pack_a {
                    pack_strips(strips, a, blk, rows, p0, kc, mr);
                }
                for j in first..last {
                    let cols = NR.min(n - j * NR);
                    let bp = packed.get().add(j * NR * kc) as *const f32;
                    // AVX-512 tiles are whole panels; AVX2 tiles are halves, and
                    // each half runs down every strip before the other, so the
                    // half panel it reads (16 KiB at the full depth block) stays
                    // in L1 while the strips of A stream from L2.
                    let halves = if kernel == Kernel::Avx512 { 1 } else { cols.div_ceil(16) };
                    for h in 0..halves {
                        for r0 in (blk..blk + rows).step_by(mr) {
                            let dst = c_ptr.get().add(r0 * ldc + j * NR);
                            let height = mr.min(blk + rows - r0);
                            // A with contiguous rows is read in place: packing it
                            // measured no faster on one thread, for a 1024³ product
                            // and for a 25,600 × 256 · 256 one. A transposed A (the
                            // weight gradient's Gᵀ) is read from its strips.
                            let at = if pack_a {
                                Operand { ptr: strips.add((r0 - blk) * kc), rs: 1, cs: mr as isize }
                            } else {
                                Operand { ptr: a.ptr.offset(r0 as isize * a.rs + p0 as isize * a.cs), ..a }
                            };
                            let tile_epi = epi.map(|e| TileEpilogue { e, row: r0, group: j, groups: panels });
                            let tile = Tile { kc, a: at, bp, c: dst, ldc, cols, load_c };
                            match kernel {
                                Kernel::Avx512 => super::avx512::kernel_dispatch(height, tile, tile_epi),
                                _ => super::avx2::kernel_dispatch(height, tile, h, tile_epi),
                            }
                        }
                    }
                }
            }
            if pack_a {
                PACKED_A.with(|c| c.set(pa));
            }
        };
        // SAFETY (all three branches): panel j lives at packed + j·NR·kc,
        // inside the scratch buffer; concurrent tasks pack disjoint panels
        // and write disjoint tiles of C.
        let pack =
            |j: usize| pack_panel(kernel, std::slice::from_raw_parts_mut(packed.get().add(j * NR * kc), NR * kc), b_op.get(), p0, kc, n, j);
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

/// [`super::gflops`] under a given tuning and thread count; the best of
/// `reps` timed calls (`None` where the CPU lacks the tuning's kernel).
pub fn gflops_with(tune: Tuning, m: usize, k: usize, n: usize, reps: usize, threads: usize) -> Option<f64> {
    gflops_strided(tune, (m, k, n), (1, k as isize, 1, n as isize), reps, threads)
}

/// GFLOP/s of an `m×k · k×n` multiply whose left and right operands have
/// the `(column, row)` strides given (`A` holds `m·k` floats, `B` `k·n`),
/// under a given tuning and thread count: the best of `reps` timed calls
/// (`None` where the CPU lacks the tuning's kernel). Strides that reach
/// outside those buffers panic.
pub fn gflops_strided(
    tune: Tuning,
    (m, k, n): (usize, usize, usize),
    (acs, ars, bcs, brs): (isize, isize, isize, isize),
    reps: usize,
    threads: usize,
) -> Option<f64> {
    if tune.kernel == Kernel::GemmCrate || !tune.kernel.supported() {
        return None;
    }
    // The last element each operand's strides reach, inside its buffer.
    let inside = |rows: usize, cols: usize, cs: isize, rs: isize| {
        cs >= 0 && rs >= 0 && (rows == 0 || cols == 0 || (rows - 1) * (rs as usize) + (cols - 1) * (cs as usize) < rows * cols)
    };
    assert!(inside(m, k, acs, ars) && inside(k, n, bcs, brs), "strides reach outside the operands");
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let mut c = vec![0.0f32; m * n];
    let (a_op, b_op) = (Operand { ptr: a.as_ptr(), cs: acs, rs: ars }, Operand { ptr: b.as_ptr(), cs: bcs, rs: brs });
    let go = |c: &mut Vec<f32>| unsafe {
        // SAFETY: the kernel's instructions checked above; the strides
        // describe buffers of the sizes given.
        let g = Gemm { m, n, k, c: c.as_mut_ptr(), ldc: n, accumulate: false, a: a_op, b: b_op };
        sgemm_tuned(tune, g, threads, None)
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
