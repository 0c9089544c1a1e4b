//! The rows that set the network rows' limits: the cores' FMA peak
//! (measured on registers alone) and the large-multiply ceiling.

use super::row::{row, BenchRow, Pools};
use crate::nn;

/// What a network row's GFLOP/s is a share of, all threads and one thread.
#[derive(Debug, Clone, Copy)]
pub(super) struct Limits {
    /// The faster large multiply of this run.
    pub ceiling: (f64, f64),
    /// The FMA peak (0 where the CPU has no FMA vectors).
    pub peak: (f64, f64),
}

impl Limits {
    /// `gflops` as shares of the ceiling and the peak of `threads` (all or one).
    pub(super) fn shares(&self, gflops: f64, all: bool) -> (f64, Option<f64>) {
        let (c, p) = if all { (self.ceiling.0, self.peak.0) } else { (self.ceiling.1, self.peak.1) };
        (gflops / c, (p > 0.0).then(|| gflops / p))
    }
}

/// The FMA peak and gemm rows, and the limits they set.
pub(super) fn gemm_rows(p: &Pools, quick: bool, rows: &mut Vec<BenchRow>) -> Limits {
    let cpus = p.cpus;
    let reps = if quick { 2 } else { 5 };
    let peak_all = nn::peak::fma_peak_gflops(cpus, reps).unwrap_or(0.0);
    let peak_one = nn::peak::fma_peak_gflops(1, reps).unwrap_or(0.0);
    for (threads, v) in [(cpus, peak_all), (1, peak_one)] {
        let mut r = row(format!("FMA peak ({threads} thread{})", if threads == 1 { "" } else { "s" }), v, "GFLOP/s");
        r.note = format!("{}: independent FMAs on registers, every thread at once", nn::peak::isa());
        rows.push(r);
    }
    let (all, one) = (&p.all, &p.one);
    // The ceiling is the faster of the `gemm` crate (dfdx's, AVX2 on
    // stable Rust) and our kernel (AVX-512 or AVX2), on a large multiply.
    let crate_all = all.install(|| nn::matmul_gflops(1024, 1024, 1024, if quick { 3 } else { 10 }));
    let crate_one = one.install(|| nn::matmul_gflops(1024, 1024, 1024, if quick { 2 } else { 5 }));
    rows.push(row(format!("gemm crate 1024³ f32 ({cpus} threads)"), crate_all, "GFLOP/s"));
    rows.push(row("gemm crate 1024³ f32 (1 thread)", crate_one, "GFLOP/s"));
    #[cfg(target_arch = "x86_64")]
    let (ours_all, ours_one) = (
        all.install(|| crate::nn::sgemm::gflops(1024, 1024, 1024, if quick { 3 } else { 10 })),
        one.install(|| crate::nn::sgemm::gflops(1024, 1024, 1024, if quick { 2 } else { 5 })),
    );
    #[cfg(not(target_arch = "x86_64"))]
    let (ours_all, ours_one): (Option<f64>, Option<f64>) = (None, None);
    if let (Some(a), Some(o)) = (ours_all, ours_one) {
        let isa = if nn::cpu::avx512() { "AVX-512" } else { "AVX2" };
        rows.push(row(format!("uada {isa} sgemm 1024³ f32 ({cpus} threads)"), a, "GFLOP/s"));
        rows.push(row(format!("uada {isa} sgemm 1024³ f32 (1 thread)"), o, "GFLOP/s"));
    }
    let ceiling = crate_all.max(ours_all.unwrap_or(0.0));
    let ceiling1 = crate_one.max(ours_one.unwrap_or(0.0));
    let mut r = row(format!("gemm ceiling ({cpus} threads)"), ceiling, "GFLOP/s");
    r.note = "the faster of the two above: the network rows' ceiling".into();
    rows.push(r);
    rows.push(row("gemm ceiling (1 thread)", ceiling1, "GFLOP/s"));
    let limits = Limits { ceiling: (ceiling, ceiling1), peak: (peak_all, peak_one) };
    // Every multiply row as a share of the peak of its thread count.
    for r in rows.iter_mut().filter(|r| r.stage.contains("1024³") || r.stage.starts_with("gemm ceiling")) {
        let all = !r.stage.contains("(1 thread)");
        r.gflops = Some(r.value);
        r.of_peak = limits.shares(r.value, all).1;
    }
    #[cfg(target_arch = "x86_64")]
    layer_rows(p, quick, &limits, rows);
    limits
}

/// One layer's three multiplies at the learners' shapes (batch 256, 256
/// units, a 23-wide input as HalfCheetah's state and action), on one
/// thread, as shares of the peak: what a learner's update can reach at
/// most, layout by layout. The narrow first layer and its weight gradient
/// fill a fraction of a tile's depth or width, so they sit below the rest.
#[cfg(target_arch = "x86_64")]
fn layer_rows(p: &Pools, quick: bool, limits: &Limits, rows: &mut Vec<BenchRow>) {
    use crate::nn::matmul::Layout;
    use crate::nn::sgemm::{gflops_strided, kernel, tuning};
    if kernel().is_none() {
        return;
    }
    let isa = if nn::cpu::avx512() { "AVX-512" } else { "AVX2" };
    let reps = if quick { 10 } else { 50 };
    let passes = [
        ("X·Wᵀ", "forward pass", Layout::XWt, (256, 256, 256)),
        ("X·Wᵀ first layer", "forward pass", Layout::XWt, (256, 23, 256)),
        ("G·W", "input gradient", Layout::GW, (256, 256, 256)),
        ("Gᵀ·X", "weight gradient", Layout::GtX, (256, 256, 256)),
        ("Gᵀ·X first layer", "weight gradient", Layout::GtX, (256, 256, 23)),
    ];
    for (label, pass, layout, (m, k, n)) in passes {
        let strides = layout.strides(m, n, k);
        let Some(g) = p.one.install(|| gflops_strided(tuning(), (m, k, n), strides, reps, 1)) else { continue };
        let mut r = row(format!("uada {isa} sgemm {label} {m}×{k}·{k}×{n} (1 thread)"), g, "GFLOP/s");
        r.gflops = Some(g);
        r.of_peak = limits.shares(g, false).1;
        r.note = format!("a learner layer's {pass}: batch 256, 256 units");
        rows.push(r);
    }
}
