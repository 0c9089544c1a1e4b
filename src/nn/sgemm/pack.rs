//! What both kernels share: packing a panel of `B` (the transposed layout
//! through each kernel's own vector transpose) and the dot-product path for
//! outputs at most [`NARROW`] columns wide.

use rayon::prelude::*;

use super::types::{Gemm, Operand, SendOperand, SendPtr, NR};
use crate::nn::cpu::Kernel;

/// Widest `n` that [`narrow`] handles: a tile would waste most of its lanes.
pub(super) const NARROW: usize = 6;

/// `c (+)= a·b` for `n ≤ NARROW` with `a`'s rows and `b`'s columns
/// contiguous (a network's output layer, `X·Wᵀ`): one dot product per
/// element with `kernel`'s vectors, rows split over `threads`.
pub(super) unsafe fn narrow(kernel: Kernel, g: Gemm, threads: usize) {
    let Gemm { m, n, k, c, ldc, accumulate, a, b } = g;
    let c_ptr = SendPtr(c);
    let (a_op, b_op) = (SendOperand(a), SendOperand(b));
    let rows = |i0: usize, i1: usize| {
        let (a, b) = (a_op.get(), b_op.get());
        for i in i0..i1 {
            let x = a.ptr.offset(i as isize * a.rs);
            for j in 0..n {
                let y = b.ptr.offset(j as isize * b.cs);
                let d = match kernel {
                    Kernel::Avx512 => super::avx512::dot(x, y, k),
                    _ => super::avx2::dot(x, y, k),
                };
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

/// Packs depths `p0..p0+kc` of columns `j·NR..` of `b` into one panel,
/// zero-padded: `panel[p·NR + jj]`.
pub(super) unsafe fn pack_panel(kernel: Kernel, panel: &mut [f32], b: Operand, p0: usize, kc: usize, n: usize, j: usize) {
    let cols = NR.min(n - j * NR);
    if b.rs == 1 && cols == NR && b.cs.unsigned_abs() * NR < (i32::MAX as usize) {
        // Columns contiguous in depth (B = Wᵀ with W row-major): a
        // transpose, by gathers (AVX-512) or 8 × 8 shuffles (AVX2).
        let src = b.ptr.offset((j * NR) as isize * b.cs + p0 as isize);
        match kernel {
            Kernel::Avx512 => super::avx512::gather_panel(panel, src, b.cs, kc),
            _ => super::avx2::transpose_panel(panel, src, b.cs, kc),
        }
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
