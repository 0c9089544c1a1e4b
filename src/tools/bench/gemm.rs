//! The large-multiply rows that set the network rows' ceiling.

use super::row::{row, BenchRow, Pools};
use crate::nn;

/// The gemm rows and the ceilings (all threads, one thread) they set.
pub(super) fn gemm_rows(p: &Pools, quick: bool, rows: &mut Vec<BenchRow>) -> (f64, f64) {
    let cpus = p.cpus;
    let (all, one) = (&p.all, &p.one);
    // The ceiling is the faster of the `gemm` crate (dfdx's, AVX2 on
    // stable Rust) and our AVX-512 kernel, on a large multiply.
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
        rows.push(row(format!("uada AVX-512 sgemm 1024³ f32 ({cpus} threads)"), a, "GFLOP/s"));
        rows.push(row("uada AVX-512 sgemm 1024³ f32 (1 thread)", o, "GFLOP/s"));
    }
    let ceiling = crate_all.max(ours_all.unwrap_or(0.0));
    let ceiling1 = crate_one.max(ours_one.unwrap_or(0.0));
    let mut r = row(format!("gemm ceiling ({cpus} threads)"), ceiling, "GFLOP/s");
    r.note = "the faster of the two above: the network rows' ceiling".into();
    rows.push(r);
    rows.push(row("gemm ceiling (1 thread)", ceiling1, "GFLOP/s"));

    (ceiling, ceiling1)
}
