//! Which vector instructions this CPU offers the kernels, checked once per
//! process, and so which matrix kernel runs ([`Kernel`]).
//!
//! A run asks for one with `[runtime] kernel` or `--kernel`
//! ([`KernelChoice`], applied by [`choose`]); `auto`, the default, takes
//! AVX-512 where the CPU has `avx512f`, else AVX2 + FMA where it has both,
//! else the `gemm` crate. For `auto` only, two environment variables
//! override the rule: `UADA_NO_AVX512` (set to anything) makes the AVX-512
//! paths unavailable and `UADA_NO_AVX2` the AVX2 ones (both set: the `gemm`
//! crate), and `UADA_NN_BACKEND=dfdx` runs dfdx's ops. A process runs one
//! kernel: the first choice (or the first multiply) fixes it. `uada
//! augment`, the Python `Augmenter` and Ray actors run in processes of
//! this crate and follow the same rule.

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

static K: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();

/// The kernel this process runs (chosen once: by [`choose`], else by the
/// rule above at the first multiply).
pub fn kernel() -> Kernel {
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

/// The kernel a run asks for: `[runtime] kernel` in a pipeline file,
/// `--kernel` on the command line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum KernelChoice {
    /// The fastest this CPU runs (environment variables may rule kernels out).
    #[default]
    Auto,
    /// Our AVX-512 multiply; refused on a CPU without `avx512f`.
    Avx512,
    /// Our AVX2 + FMA multiply; refused on a CPU without both.
    Avx2,
    /// The `gemm` crate.
    Gemm,
    /// dfdx's tensor ops and tape for every network pass (its multiply is
    /// the `gemm` crate's).
    Dfdx,
}

impl KernelChoice {
    /// Every choice by the name files and flags spell.
    pub const ALL: [(KernelChoice, &'static str); 5] = [
        (KernelChoice::Auto, "auto"),
        (KernelChoice::Avx512, "avx512"),
        (KernelChoice::Avx2, "avx2"),
        (KernelChoice::Gemm, "gemm"),
        (KernelChoice::Dfdx, "dfdx"),
    ];

    /// The name files and flags spell.
    pub fn name(self) -> &'static str {
        KernelChoice::ALL.iter().find(|(k, _)| *k == self).map_or("auto", |(_, n)| n)
    }
}

impl std::str::FromStr for KernelChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        KernelChoice::ALL.iter().find(|(_, n)| *n == s).map(|(k, _)| *k).ok_or_else(|| {
            let names: Vec<&str> = KernelChoice::ALL.iter().map(|(_, n)| *n).collect();
            format!("unknown kernel `{s}`; expected one of {}", names.join(", "))
        })
    }
}

/// What a process runs: its matrix kernel and whether dfdx's ops run the
/// networks (`summary.json`'s `kernel`: `avx512`, `avx2`, `gemm-crate` or `dfdx`).
pub fn in_force() -> &'static str {
    if super::backend::process_backend() == super::backend::Backend::Dfdx {
        "dfdx"
    } else {
        kernel().name()
    }
}

/// Fixes this process's kernel as `choice` asks; an error names the choice
/// and why: a kernel the CPU cannot run (with the CPU's features), or a
/// process whose kernel another choice (or a multiply) already fixed.
pub fn choose(choice: KernelChoice) -> Result<&'static str, String> {
    let want = match choice {
        KernelChoice::Auto => return Ok(in_force()),
        KernelChoice::Avx512 | KernelChoice::Avx2 => {
            let k = if choice == KernelChoice::Avx512 { Kernel::Avx512 } else { Kernel::Avx2 };
            if !k.supported() {
                let has: Vec<&str> = ["avx512f", "avx2", "fma"].into_iter().filter(|f| detected(f)).collect();
                let has = if has.is_empty() { "none of avx512f, avx2, fma".to_string() } else { has.join(", ") };
                return Err(format!("kernel `{}`: this CPU cannot run it (it has {has}); use `auto`", choice.name()));
            }
            k
        }
        KernelChoice::Gemm => Kernel::GemmCrate,
        KernelChoice::Dfdx => {
            super::backend::set_process_backend(super::backend::Backend::Dfdx)
                .map_err(|_| "kernel `dfdx`: this process already runs the fast network path".to_string())?;
            return Ok(in_force());
        }
    };
    let busy = || format!("kernel `{}`: this process already runs `{}`; a process runs one kernel", choice.name(), in_force());
    super::backend::set_process_backend(super::backend::Backend::Fast).map_err(|_| busy())?;
    if *K.get_or_init(|| want) != want {
        return Err(busy());
    }
    Ok(in_force())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choices_parse_by_name_and_a_process_keeps_its_first_kernel() {
        for (k, name) in KernelChoice::ALL {
            assert_eq!(name.parse::<KernelChoice>().unwrap(), k);
            assert_eq!(k.name(), name);
        }
        assert!("neon".parse::<KernelChoice>().unwrap_err().contains("auto, avx512, avx2, gemm, dfdx"));
        // the first choice fixes the kernel; the same choice again is fine, another is refused by name
        let first = kernel();
        let same = match first {
            Kernel::Avx512 => KernelChoice::Avx512,
            Kernel::Avx2 => KernelChoice::Avx2,
            Kernel::GemmCrate => KernelChoice::Gemm,
        };
        assert_eq!(choose(same).unwrap(), first.name());
        let other = if first == Kernel::GemmCrate { KernelChoice::Avx2 } else { KernelChoice::Gemm };
        let err = choose(other).unwrap_err();
        assert!(err.contains(other.name()), "{err}");
    }
}
