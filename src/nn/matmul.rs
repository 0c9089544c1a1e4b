//! The one matrix multiply every layer calls: our AVX-512 kernel
//! ([`super::sgemm`]) where the CPU has it, the `gemm` crate elsewhere,
//! on the current rayon pool unless a [`join`] half keeps it serial.

use std::sync::atomic::{AtomicU64, Ordering};

use super::backend::{backend, with_backend, Backend};

/// Multiply-adds done by [`gemm_then`] in this process (all threads): the
/// bench reads it around a timed piece of work to give that work's GFLOP/s
/// and share of the FMA peak from what it multiplied, not from a formula.
/// One relaxed add per multiply call.
static MACS: AtomicU64 = AtomicU64::new(0);

/// Multiply-adds the fast path's matrix multiplies have done so far in
/// this process (see [`MACS`]).
pub fn macs_done() -> u64 {
    MACS.load(Ordering::Relaxed)
}

/// Operand layouts of [`gemm_into`] (all buffers row-major): a layer's
/// forward pass, weight gradient and input gradient.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Layout {
    /// `dst (m × n) = a (m × k) · bᵀ`, `b` stored `n × k`.
    XWt,
    /// `dst (m × n) = aᵀ · b`, `a` stored `k × m`, `b` stored `k × n`.
    GtX,
    /// `dst (m × n) = a (m × k) · b (k × n)`.
    GW,
}

impl Layout {
    /// `(column, row)` strides of the left and then the right operand of
    /// an `m × k · k × n` product stored this way.
    pub(crate) fn strides(self, m: usize, n: usize, k: usize) -> (isize, isize, isize, isize) {
        match self {
            Layout::XWt => (1, k as isize, k as isize, 1),
            Layout::GtX => (m as isize, 1, 1, n as isize),
            Layout::GW => (1, k as isize, 1, n as isize),
        }
    }
}

/// A forward layer's work after its multiply: `dst ← mask ⊙ act(dst + bias)`
/// with the mask of the next layer's input ([`super::mask`]), fused into
/// the AVX-512 kernel's stores, or one pass over `dst` elsewhere.
pub(super) struct Epilogue<'a> {
    pub bias: &'a [f32],
    pub relu: bool,
    /// The pass's masks and the layer whose input `dst` is.
    pub mask: Option<(&'a super::mask::PassMask, usize)>,
}

/// `dst (+)= a·b` in one of the layouts, on the current rayon pool; `mnk`
/// is `(m, n, k)`: `dst` is `m × n` and the product's depth is `k`.
pub(super) fn gemm_into(dst: &mut [f32], a: &[f32], b: &[f32], mnk: (usize, usize, usize), layout: Layout, accumulate: bool) {
    gemm_then(dst, a, b, mnk, layout, accumulate, None)
}

/// [`gemm_into`], then `epilogue` on `dst` (`m × n`).
pub(super) fn gemm_then(
    dst: &mut [f32],
    a: &[f32],
    b: &[f32],
    (m, n, k): (usize, usize, usize),
    layout: Layout,
    accumulate: bool,
    epilogue: Option<Epilogue<'_>>,
) {
    assert_eq!(dst.len(), m * n);
    if let Some(e) = &epilogue {
        assert_eq!(e.bias.len(), n, "one bias per output column");
    }
    if m == 0 || n == 0 {
        return;
    }
    MACS.fetch_add((m * n * k) as u64, Ordering::Relaxed);
    if k == 0 {
        if !accumulate {
            dst.iter_mut().for_each(|v| *v = 0.0);
        }
        if let Some(e) = epilogue {
            apply_epilogue(dst, n, &e);
        }
        return;
    }
    // Every layout reads m·k elements of `a` and k·n of `b`.
    assert!(a.len() >= m * k && b.len() >= k * n);
    let (lhs_cs, lhs_rs, rhs_cs, rhs_rs) = layout.strides(m, n, k);
    let threads = if SERIAL_GEMM.with(|c| c.get()) { 1 } else { rayon::current_num_threads() };
    #[cfg(target_arch = "x86_64")]
    if crate::nn::sgemm::available() {
        use crate::nn::sgemm::{sgemm_then, Gemm, Operand};
        // SAFETY: AVX-512 is present; the asserts above keep every element
        // the strides describe inside the buffers, and dst is a separate
        // m × n row-major buffer.
        unsafe {
            let epi = epilogue.map(|e| crate::nn::sgemm::Epilogue {
                bias: e.bias.as_ptr(),
                relu: e.relu,
                mask: e.mask.map(|(pm, layer)| (pm.layer(layer), pm.threshold, pm.keep)),
                row0: e.mask.map_or(0, |(pm, _)| pm.row0),
            });
            let g = Gemm {
                m,
                n,
                k,
                c: dst.as_mut_ptr(),
                ldc: n,
                accumulate,
                a: Operand { ptr: a.as_ptr(), cs: lhs_cs, rs: lhs_rs },
                b: Operand { ptr: b.as_ptr(), cs: rhs_cs, rs: rhs_rs },
            };
            sgemm_then(g, threads, epi);
        }
        return;
    }
    let par = if threads > 1 && m * n * k >= 64 * 64 * 64 { gemm::Parallelism::Rayon(threads) } else { gemm::Parallelism::None };
    // SAFETY: the asserts above keep every index gemm forms inside the
    // buffers: dst is m × n row-major (cs 1, rs n); the operands' strides
    // describe row-major buffers of the checked sizes.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.as_ptr(),
            lhs_cs,
            lhs_rs,
            b.as_ptr(),
            rhs_cs,
            rhs_rs,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
    if let Some(e) = epilogue {
        apply_epilogue(dst, n, &e);
    }
}

/// The epilogue as a pass over `dst` (where the kernel does not fuse it).
fn apply_epilogue(dst: &mut [f32], n: usize, e: &Epilogue<'_>) {
    for row in dst.chunks_exact_mut(n) {
        for (v, &b) in row.iter_mut().zip(e.bias) {
            *v += b;
            if e.relu {
                *v = v.max(0.0);
            }
        }
    }
    if let Some((pm, layer)) = e.mask {
        pm.apply(layer, n, dst);
    }
}

/// `rayon::join` whose two halves run on this thread's backend (a stolen
/// half would otherwise run on the pool thread's own).
/// Inside, each half's matrix multiplies run on one thread: the two halves
/// already keep both cores busy, and splitting their multiplies as well
/// only adds hand-offs.
pub fn join<A: Send, B: Send>(a: impl FnOnce() -> A + Send, b: impl FnOnce() -> B + Send) -> (A, B) {
    let be = backend();
    rayon::join(|| serially(be, a), || serially(be, b))
}

thread_local! {
    static SERIAL_GEMM: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with this thread's multiplies kept serial (work already split
/// over the pool at a coarser grain).
pub fn serial<R>(f: impl FnOnce() -> R) -> R {
    serially(backend(), f)
}

/// Runs `f` on backend `be` with this thread's multiplies kept serial.
fn serially<R>(be: Backend, f: impl FnOnce() -> R) -> R {
    let prev = SERIAL_GEMM.with(|c| c.replace(true));
    let r = with_backend(be, f);
    SERIAL_GEMM.with(|c| c.set(prev));
    r
}
