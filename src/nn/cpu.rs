//! Which vector instructions this CPU offers the kernels, checked once per
//! process, and so which matrix kernel runs ([`Kernel`]).
//!
//! The rule: AVX-512 where the CPU has `avx512f`, else AVX2 + FMA where it
//! has both, else the `gemm` crate. `UADA_NO_AVX512` (set to anything)
//! makes the AVX-512 paths unavailable and `UADA_NO_AVX2` the AVX2 ones, so
//! every fallback can be run and compared on a machine that has more (both
//! set: the `gemm` crate). `uada augment`, the Python `Augmenter` and Ray
//! actors run in processes of this crate and follow the same rule.

/// The matrix kernel (and mask fill) a process runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// Our AVX-512 multiply ([`super::sgemm::avx512`]).
    Avx512,
    /// Our AVX2 + FMA multiply ([`super::sgemm::avx2`]).
    Avx2,
    /// The `gemm` crate (dfdx's), on CPUs with neither.
    GemmCrate,
}

impl Kernel {
    /// The short name written to `summary.json` and returned by the Python
    /// package's `uada.kernel()`.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Avx512 => "avx512",
            Kernel::Avx2 => "avx2",
            Kernel::GemmCrate => "gemm-crate",
        }
    }

    /// How it is named in tables.
    pub fn label(self) -> &'static str {
        match self {
            Kernel::Avx512 => "AVX-512 sgemm (ours)",
            Kernel::Avx2 => "AVX2 + FMA sgemm (ours)",
            Kernel::GemmCrate => "gemm crate",
        }
    }

    /// Whether this CPU can run it (whatever the environment says).
    pub fn supported(self) -> bool {
        match self {
            Kernel::Avx512 => detected("avx512f"),
            Kernel::Avx2 => detected("avx2") && detected("fma"),
            Kernel::GemmCrate => true,
        }
    }
}

fn detected(feature: &str) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        match feature {
            "avx512f" => is_x86_feature_detected!("avx512f"),
            "avx2" => is_x86_feature_detected!("avx2"),
            "fma" => is_x86_feature_detected!("fma"),
            _ => false,
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = feature;
        false
    }
}

/// The kernel this process runs (chosen once, by the rule above).
pub fn kernel() -> Kernel {
    static K: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
    *K.get_or_init(|| {
        if std::env::var_os("UADA_NO_AVX512").is_none() && Kernel::Avx512.supported() {
            Kernel::Avx512
        } else if std::env::var_os("UADA_NO_AVX2").is_none() && Kernel::Avx2.supported() {
            Kernel::Avx2
        } else {
            Kernel::GemmCrate
        }
    })
}

/// Every kernel this CPU can run, fastest first (the tests run each).
pub fn supported_kernels() -> Vec<Kernel> {
    [Kernel::Avx512, Kernel::Avx2, Kernel::GemmCrate].into_iter().filter(|k| k.supported()).collect()
}

/// Whether this process runs the AVX-512 kernels (the multiply of
/// [`super::sgemm`] and the mask fill of [`super::mask`]).
pub fn avx512() -> bool {
    kernel() == Kernel::Avx512
}
