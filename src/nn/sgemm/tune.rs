//! The tile height in force: measured once at start-up, or set by
//! `UADA_SGEMM_MR`.

use super::types::{candidates, max_mr, Tuning, CANDIDATES, MR};
use crate::nn::cpu::Kernel;

/// The tuning of the kernel this process runs ([`crate::nn::cpu::kernel`]):
/// `UADA_SGEMM_MR` if set (1 up to the kernel's tallest tile, 14 rows on
/// AVX-512, 6 on AVX2), otherwise the candidate height that ran a
/// layer-sized multiply (384 × 256 · 256, the 3×256 critics' shape)
/// fastest on the CPU it runs on, measured once, on first use, in about 20 ms.
/// The micro-tile height changes only speed: every element sums its
/// products in the same order for any height. (On a CPU with neither
/// kernel it is never used: the multiply is the `gemm` crate's.)
pub fn tuning() -> Tuning {
    static T: std::sync::OnceLock<Tuning> = std::sync::OnceLock::new();
    *T.get_or_init(|| {
        let chosen = crate::nn::cpu::kernel();
        let ours = chosen != Kernel::GemmCrate;
        let kernel = if ours { chosen } else { Kernel::Avx2 };
        let forced =
            std::env::var("UADA_SGEMM_MR").ok().and_then(|v| v.parse::<usize>().ok()).filter(|mr| (1..=max_mr(kernel)).contains(mr));
        match forced {
            Some(mr) => Tuning::fixed(kernel, mr),
            None if ours => autotune(kernel),
            None => Tuning::fixed(kernel, MR),
        }
    })
}

/// Times each of the kernel's [`candidates`] on one thread, rounds
/// interleaved so a burst of load on a shared machine hits every candidate
/// alike, and keeps the fastest (best call of each).
fn autotune(kernel: Kernel) -> Tuning {
    let heights = candidates(kernel);
    let mut measured = [0.0f64; CANDIDATES];
    for _round in 0..3 {
        for (i, &mr) in heights.iter().enumerate() {
            let g = super::driver::gflops_with(Tuning::fixed(kernel, mr), 384, 256, 256, 3, 1).unwrap_or(0.0);
            measured[i] = measured[i].max(g);
        }
    }
    let best = (0..CANDIDATES).max_by(|&a, &b| measured[a].total_cmp(&measured[b])).unwrap_or(1);
    Tuning { measured, ..Tuning::fixed(kernel, heights[best]) }
}
