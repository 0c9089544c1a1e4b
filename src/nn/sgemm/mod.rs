//! f32 matrix multiply of our own, for the network fast path: an AVX-512
//! kernel and an AVX2 + FMA one.
//!
//! The `gemm` crate that dfdx uses reaches its AVX-512 kernels only when
//! built on nightly Rust; on stable it runs AVX2 kernels, which on a CPU
//! with two 512-bit FMA ports top out at about half of what the FMA units
//! can do (256-bit vectors on 512-bit units), and it has no way to fuse a
//! layer's epilogue. This module is a small BLIS-style multiply with two
//! micro-kernels, chosen at run time ([`crate::nn::cpu::kernel`]): AVX-512
//! where the CPU has `avx512f`, else AVX2 + FMA; on CPUs with neither
//! [`crate::nn`] keeps calling the `gemm` crate.
//!
//! Layout: `C (m × n, row stride ldc) (+)= A (m × k) · B (k × n)`, the
//! operands given by element pointers and (column, row) strides, so the
//! three layouts the backward pass needs (`X·Wᵀ`, `Gᵀ·X`, `G·W`) need no
//! transposed copy of a whole operand. `k` is cut into blocks of [`KC`]; each block packs `B`
//! into panels of [`NR`] columns (zero-padded; a transposed `B` with
//! AVX-512 gathers or AVX2 8 × 8 transposes), and the micro-kernel keeps a
//! tile of `C` in registers while it broadcasts `A`'s elements, straight
//! from `A` where its rows are contiguous, from strips packed once per row
//! block where `A` is transposed (the weight gradient's `Gᵀ`): `mr × 32` in
//! `2·mr` 16-lane registers on AVX-512, `mr × 16` in `2·mr` 8-lane ones on
//! AVX2, twice per panel. Outputs at most six columns wide (a network's
//! last layer) take a dot-product path instead of a tile that would waste
//! most of its lanes. A forward layer's bias, ReLU and dropout mask are
//! applied to each tile before it is stored ([`Epilogue`]).
//!
//! The tile height `mr` is measured, not assumed ([`tuning`]): at first use
//! each of the kernel's [`candidates`] runs a layer-sized multiply and the
//! fastest is kept. (In profiles the tile shape is worth a few per cent
//! either way; what limits UADA more is the work outside the multiply,
//! which the epilogue takes on: see [`super::mask`].)
//!
//! Results do not depend on the thread count, the tile height or (outside
//! the narrow path) the kernel: threads split rows and column panels, never
//! `k`, and every element sums its products in the same order with the
//! same fused multiply-adds.
//!
//! Files: [`types`] (the problem, operands, epilogue, tile shape),
//! [`driver`] (blocking and threads), [`pack`] (panel packing and the
//! narrow path), [`avx512`] and [`avx2`] (the kernels) and [`tune`] (the
//! tile height measured at start-up).

pub mod avx2;
pub mod avx512;
pub mod driver;
pub mod pack;
pub mod tune;
pub mod types;

pub use driver::{gflops_strided, gflops_with, sgemm_tuned};
pub use tune::tuning;
pub use types::{candidates, max_mr, Epilogue, Gemm, Operand, Tuning, CANDIDATES, KC, MC, MR, NR};

use crate::nn::cpu::Kernel;

/// Our kernel this process runs: AVX-512 or AVX2 + FMA ([`crate::nn::cpu::kernel`]),
/// `None` where it runs the `gemm` crate.
pub fn kernel() -> Option<Kernel> {
    Some(crate::nn::cpu::kernel()).filter(|k| *k != Kernel::GemmCrate)
}

/// Whether this process runs one of our kernels ([`kernel`]).
pub fn available() -> bool {
    kernel().is_some()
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
/// [`available`] must hold; every element the strides describe must be
/// inside live allocations; `c` must not overlap `a` or `b`, and `ldc ≥ n`.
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
/// current rayon pool (`None` where the process runs the `gemm` crate).
pub fn gflops(m: usize, k: usize, n: usize, reps: usize) -> Option<f64> {
    kernel()?;
    gflops_with(tuning(), m, k, n, reps, rayon::current_num_threads())
}
