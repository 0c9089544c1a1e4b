//! Which vector instructions this CPU offers the kernels, checked once per
//! process. `UADA_NO_AVX512` (set to anything) makes the AVX-512 paths
//! unavailable, so the fallback paths can be run and compared on a machine
//! that has AVX-512.

/// Whether this CPU runs the AVX-512 kernels (the multiply of [`super::sgemm`]
/// and the mask fill of [`super::mask`]).
pub fn avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static AVX512: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *AVX512.get_or_init(|| std::env::var("UADA_NO_AVX512").is_err() && is_x86_feature_detected!("avx512f"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
