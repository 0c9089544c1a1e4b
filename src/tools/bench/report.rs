//! The machine header and the table as text.

use super::row::BenchRow;
use crate::nn;

/// The CPU model (`/proc/cpuinfo`'s `model name`) and the matrix kernel
/// this process runs, printed at the top of the table: the figures depend
/// on both, so tables are comparable only where these match.
pub fn machine() -> (String, String) {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| t.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split_once(':')).map(|(_, v)| v.trim().to_string()))
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    #[cfg(target_arch = "x86_64")]
    let kernel = if let Some(k) = nn::sgemm::kernel() {
        let t = nn::sgemm::tuning();
        let measured: Vec<String> =
            nn::sgemm::candidates(k).iter().zip(t.measured).filter(|(_, g)| *g > 0.0).map(|(mr, g)| format!("{mr}: {g:.0}")).collect();
        let how = if measured.is_empty() {
            "set by UADA_SGEMM_MR".to_string()
        } else {
            format!("fastest at start-up, 1-thread GFLOP/s by height {}", measured.join(", "))
        };
        let width = if k == nn::cpu::Kernel::Avx512 { nn::sgemm::NR } else { nn::sgemm::NR / 2 };
        format!("{}, {}×{width} tiles ({how})", k.label(), t.mr)
    } else {
        "gemm crate (neither AVX-512 nor AVX2 + FMA in use)".to_string()
    };
    #[cfg(not(target_arch = "x86_64"))]
    let kernel = "gemm crate".to_string();
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    (format!("{cpu} ({cores} cores)"), kernel)
}

/// The table as text.
pub fn to_text(rows: &[BenchRow]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let (cpu, kernel) = machine();
    let _ = writeln!(s, "CPU: {cpu}; matrix kernel: {kernel}");
    let _ = writeln!(s, "{:<52} {:>14} {:<14} {:>9} {:>8} {:>6}  note", "stage", "value", "unit", "GFLOP/s", "ceiling", "peak");
    let pct = |x: Option<f64>| x.map(|c| format!("{:.0}%", 100.0 * c)).unwrap_or_default();
    for r in rows {
        let g = r.gflops.map(|g| format!("{g:.1}")).unwrap_or_default();
        let v = if r.value >= 100.0 { format!("{:.0}", r.value) } else { format!("{:.3}", r.value) };
        let _ = writeln!(s, "{:<52} {:>14} {:<14} {:>9} {:>8} {:>6}  {}", r.stage, v, r.unit, g, pct(r.of_ceiling), pct(r.of_peak), r.note);
    }
    s
}
