//! The multiply's operands and what it is asked to do: the problem
//! ([`Gemm`]), an operand's strides ([`Operand`]), the fused epilogue
//! ([`Epilogue`]), the tile shape in force ([`Tuning`]) and the pointer
//! wrappers that let rayon tasks share them.

use crate::nn::mask::{LayerKey, GROUP};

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

/// Rows of `A` one task runs down each panel of `B` (they stay in L2).
pub const MC: usize = 128;

/// An operand: element `(i, j)` is at `ptr + i·rs + j·cs`.
#[derive(Clone, Copy)]
pub struct Operand {
    pub ptr: *const f32,
    pub cs: isize,
    pub rs: isize,
}

impl Operand {
    #[inline(always)]
    pub(super) unsafe fn at(&self, i: usize, j: usize) -> f32 {
        *self.ptr.offset(i as isize * self.rs + j as isize * self.cs)
    }
}

#[derive(Clone, Copy)]
pub(super) struct SendPtr(pub(super) *mut f32);
// SAFETY: tasks write disjoint tiles of C (see `sgemm`).
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}
impl SendPtr {
    // A method, so closures capture the wrapper and not the bare pointer.
    pub(super) fn get(&self) -> *mut f32 {
        self.0
    }
}
#[derive(Clone, Copy)]
pub(super) struct SendOperand(pub(super) Operand);
// SAFETY: operands are only read while `sgemm` runs.
unsafe impl Send for SendOperand {}
unsafe impl Sync for SendOperand {}
impl SendOperand {
    pub(super) fn get(&self) -> Operand {
        self.0
    }
}

/// One multiply: `C (m × n, row stride ldc) (+)= A (m × k) · B (k × n)`.
#[derive(Clone, Copy)]
pub struct Gemm {
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub c: *mut f32,
    pub ldc: usize,
    /// Add to `C` instead of overwriting it.
    pub accumulate: bool,
    pub a: Operand,
    pub b: Operand,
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
    pub(super) unsafe fn scalar(&self, v: f32, n: usize, i: usize, j: usize) -> f32 {
        let mut v = v + *self.bias.add(j);
        if self.relu {
            v = v.max(0.0);
        }
        if let Some((k, threshold, keep)) = self.mask {
            let groups = n.div_ceil(GROUP);
            let (g, o) = (j / GROUP, j % GROUP);
            let h = crate::nn::mask::hash(k, (((self.row0 + i) * groups + g) * 16 + o % 16) as u32);
            let half = if o < 16 { h & 0xFFFF } else { h >> 16 };
            v = if half >= threshold { v * keep } else { 0.0 };
        }
        v
    }
}
