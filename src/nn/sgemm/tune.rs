//! The tile height in force: measured once at start-up, or set by
//! `UADA_SGEMM_MR`.

use super::driver::gflops_with;
use super::types::{Tuning, KC, MR, MR_CANDIDATES};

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
            None if crate::nn::cpu::avx512() => autotune(),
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
