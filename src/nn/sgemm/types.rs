//! The multiply's operands and what it is asked to do: the problem
//! ([`Gemm`]), an operand's strides ([`Operand`]), the fused epilogue
//! ([`Epilogue`]), the tile shape in force ([`Tuning`]), one micro-tile's
//! work ([`Tile`], [`TileEpilogue`]) and the pointer wrappers that let
//! rayon tasks share them.

use crate::nn::cpu::Kernel;
use crate::nn::mask::{LayerKey, GROUP};

/// Rows of `C` per micro-tile where nothing was measured.
pub const MR: usize = 6;
/// Columns of a packed panel of `B`: one mask group; an AVX-512 tile is
/// the whole panel (two 16-lane registers a row), an AVX2 tile half of it
/// (two 8-lane registers a row).
pub const NR: usize = 32;
/// Depth of one packed block.
pub const KC: usize = 256;

/// Micro-tile rows and depth block in force, and how they were chosen.
#[derive(Clone, Copy, Debug)]
pub struct Tuning {
    /// The kernel these apply to ([`Kernel::Avx512`] or [`Kernel::Avx2`]).
    pub kernel: Kernel,
    /// Rows of `C` per micro-tile (`2·mr` accumulators, at most
    /// [`max_mr`] of the kernel).
    pub mr: usize,
    /// Depth block. Fixed at [`KC`]: it sets the order in which each element
    /// sums its products, so choosing it per machine would change results.
    pub kc: usize,
    /// GFLOP/s each of [`candidates`] reached at start-up (one thread,
    /// best of several calls); zeros when `UADA_SGEMM_MR` chose.
    pub measured: [f64; CANDIDATES],
}

impl Tuning {
    /// `mr` rows on `kernel`, nothing measured.
    pub fn fixed(kernel: Kernel, mr: usize) -> Self {
        Tuning { kernel, mr, kc: KC, measured: [0.0; CANDIDATES] }
    }
}

/// How many tile heights start-up tries.
pub const CANDIDATES: usize = 4;

/// Micro-tile heights tried at start-up on `kernel`. All keep the tile in
/// registers: AVX-512 up to 14 rows (28 accumulators of its 32 registers,
/// two of `B`, one broadcast), AVX2 up to 6 (12 of its 16, two, one).
pub fn candidates(kernel: Kernel) -> [usize; CANDIDATES] {
    match kernel {
        Kernel::Avx512 => [6, 8, 12, 14],
        _ => [3, 4, 5, 6],
    }
}

/// The tallest tile `kernel` has.
pub fn max_mr(kernel: Kernel) -> usize {
    match kernel {
        Kernel::Avx512 => 14,
        _ => 6,
    }
}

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

/// The epilogue as one tile sees it: its first row (in `C`) and its
/// column group (the panel index; panels are [`GROUP`] columns wide).
#[derive(Clone, Copy)]
pub(super) struct TileEpilogue {
    pub e: Epilogue,
    pub row: usize,
    pub group: usize,
    pub groups: usize,
}

const _: () = assert!(NR == GROUP, "a panel is one mask group");

/// One tile's share of a multiply: `rows × cols` of `C` at `c` against
/// the packed panel `bp` over depth `kc`, `A`'s strip at `a`.
#[derive(Clone, Copy)]
pub(super) struct Tile {
    pub kc: usize,
    pub a: Operand,
    pub bp: *const f32,
    pub c: *mut f32,
    pub ldc: usize,
    pub cols: usize,
    /// Add to what `C` holds (a later depth block, or accumulate).
    pub load_c: bool,
}
