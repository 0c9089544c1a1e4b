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
//!
//! Files: [`types`] (the problem, operands, epilogue, tile shape),
//! [`driver`] (blocking, packing and threads), [`avx512`] (the kernels) and
//! [`tune`] (the tile height measured at start-up).

pub mod avx512;
pub mod driver;
pub mod tune;
pub mod types;

pub use driver::{gflops_with, sgemm_tuned};
pub use tune::tuning;
pub use types::{Epilogue, Gemm, Operand, Tuning, KC, MC, MR, MR_CANDIDATES, NR};

/// Whether this CPU runs the AVX-512 kernel (checked once; [`crate::nn::cpu`]).
pub fn available() -> bool {
    crate::nn::cpu::avx512()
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
pub unsafe fn sgemm(g: Gemm, threads: usize) {
    sgemm_then(g, threads, None)
}

/// [`sgemm`], then `epilogue` on every element of `C` (fused into the
/// kernel's stores on the last depth block).
///
/// # Safety
/// As [`sgemm`]; `epilogue.bias` must point at `n` floats.
pub unsafe fn sgemm_then(g: Gemm, threads: usize, epilogue: Option<Epilogue>) {
    sgemm_tuned(tuning(), g, threads, epilogue)
}

/// Achieved GFLOP/s of an `m×k · k×n` multiply through [`sgemm`] on the
/// current rayon pool (`None` without AVX-512).
pub fn gflops(m: usize, k: usize, n: usize, reps: usize) -> Option<f64> {
    if !available() {
        return None;
    }
    gflops_with(tuning(), m, k, n, reps, rayon::current_num_threads())
}
