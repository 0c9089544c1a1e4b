//! The cores' FMA peak, measured: each thread runs a loop of independent
//! fused multiply-adds on registers only (no loads or stores), wide enough
//! to cover the FMA units' latency (twelve accumulators), for the widest
//! vectors this CPU offers (AVX-512, else AVX2 + FMA). The benchmarks print
//! every network row's GFLOP/s as a share of it: the physical limit, where
//! the same-run gemm ceiling is only the best multiply at hand.

/// The instructions the peak was measured with.
pub fn isa() -> &'static str {
    if super::cpu::avx512() {
        "AVX-512"
    } else if avx2_fma() {
        "AVX2 + FMA"
    } else {
        "none (no FMA vectors)"
    }
}

/// Whether the CPU has AVX2 and FMA, whatever `UADA_NO_AVX2` says: the
/// peak is the hardware's, not the chosen kernel's.
fn avx2_fma() -> bool {
    super::cpu::Kernel::Avx2.supported()
}

/// FMA iterations per timed call (12 accumulators each).
const ITERS: u64 = 20_000_000;

/// GFLOP/s of `threads` threads running the FMA loop at once (the best of
/// `reps` runs; the threads start together and the slowest one's time
/// counts). `None` when the CPU has neither AVX-512 nor AVX2 + FMA.
pub fn fma_peak_gflops(threads: usize, reps: usize) -> Option<f64> {
    let per_call = flops_per_call()?;
    let threads = threads.max(1);
    let mut best = 0.0f64;
    for _ in 0..reps.max(1) {
        let barrier = std::sync::Barrier::new(threads);
        let secs = std::thread::scope(|s| {
            let handles: Vec<_> = (0..threads)
                .map(|_| {
                    s.spawn(|| {
                        barrier.wait();
                        let t0 = std::time::Instant::now();
                        std::hint::black_box(run_loop());
                        t0.elapsed().as_secs_f64()
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap_or(f64::INFINITY)).fold(0.0f64, f64::max)
        });
        best = best.max(per_call * threads as f64 / secs / 1e9);
    }
    Some(best)
}

/// Floating-point operations of one [`run_loop`] call on this CPU.
fn flops_per_call() -> Option<f64> {
    let lanes = if super::cpu::avx512() {
        16.0
    } else if avx2_fma() {
        8.0
    } else {
        return None;
    };
    Some(ITERS as f64 * 12.0 * lanes * 2.0)
}

fn run_loop() -> f32 {
    #[cfg(target_arch = "x86_64")]
    {
        if super::cpu::avx512() {
            // SAFETY: AVX-512F is present (checked at run time).
            return unsafe { x86::fma_avx512(ITERS) };
        }
        if avx2_fma() {
            // SAFETY: AVX2 and FMA are present (checked at run time).
            return unsafe { x86::fma_avx2(ITERS) };
        }
    }
    0.0
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    /// `iters` rounds of 12 independent `acc = acc·a + b` on 16 lanes.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn fma_avx512(iters: u64) -> f32 {
        let a = _mm512_set1_ps(0.999_999);
        let b = _mm512_set1_ps(1e-7);
        let mut acc = [_mm512_set1_ps(1.0); 12];
        for _ in 0..iters {
            for v in acc.iter_mut() {
                *v = _mm512_fmadd_ps(*v, a, b);
            }
        }
        let mut s = _mm512_setzero_ps();
        for v in acc {
            s = _mm512_add_ps(s, v);
        }
        _mm512_reduce_add_ps(s)
    }

    /// `iters` rounds of 12 independent `acc = acc·a + b` on 8 lanes.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn fma_avx2(iters: u64) -> f32 {
        let a = _mm256_set1_ps(0.999_999);
        let b = _mm256_set1_ps(1e-7);
        let mut acc = [_mm256_set1_ps(1.0); 12];
        for _ in 0..iters {
            for v in acc.iter_mut() {
                *v = _mm256_fmadd_ps(*v, a, b);
            }
        }
        let mut s = _mm256_setzero_ps();
        for v in acc {
            s = _mm256_add_ps(s, v);
        }
        let mut out = [0f32; 8];
        _mm256_storeu_ps(out.as_mut_ptr(), s);
        out.iter().sum()
    }
}
