//! The BLIS-style driver: depth blocks, packed panels of `B`, row blocks
//! of `A`, and the split of that work over rayon tasks.

use rayon::prelude::*;

use super::pack::{narrow, pack_panel, NARROW};
use super::types::{Epilogue, Gemm, Operand, SendOperand, SendPtr, Tile, TileEpilogue, Tuning, MC, NR};
use crate::nn::cpu::Kernel;

thread_local! {
    static PACKED_B: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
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
    if k == 0 && !accumulate {
        for i in 0..m {
            std::ptr::write_bytes(c.add(i * ldc), 0, n);
        }
    }
    if k == 0 || (n <= NARROW && a.cs == 1 && b.rs == 1) {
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
                    // AVX-512 tiles are whole panels; AVX2 tiles are halves, and
                    // each half runs down every strip before the other, so the
                    // half panel it reads (16 KiB at the full depth block) stays
                    // in L1 while the strips of A stream from L2.
                    let halves = if kernel == Kernel::Avx512 { 1 } else { cols.div_ceil(16) };
                    for h in 0..halves {
                        for r0 in (blk..blk + rows).step_by(mr) {
                            let dst = c_ptr.get().add(r0 * ldc + j * NR);
                            let height = mr.min(blk + rows - r0);
                            // A is read in place: packing it into strips measured no
                            // faster on one thread, for a 1024³ product and for a
                            // 25,600 × 256 · 256 one.
                            let at = Operand { ptr: a.ptr.offset(r0 as isize * a.rs + p0 as isize * a.cs), ..a };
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
    if tune.kernel == Kernel::GemmCrate || !tune.kernel.supported() {
        return None;
    }
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let mut c = vec![0.0f32; m * n];
    let go = |c: &mut Vec<f32>| unsafe {
        // SAFETY: the kernel's instructions checked above; row-major buffers of the sizes given.
        let g = Gemm {
            m,
            n,
            k,
            c: c.as_mut_ptr(),
            ldc: n,
            accumulate: false,
            a: Operand { ptr: a.as_ptr(), cs: 1, rs: k as isize },
            b: Operand { ptr: b.as_ptr(), cs: 1, rs: n as isize },
        };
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
