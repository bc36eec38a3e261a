//! Which build of the cost's hot loops runs: the portable (generic) code, the AVX2 + FMA build or
//! the AVX-512 build. Chosen once per process (the best the CPU supports, or `TARMAC_SIMD`),
//! stored in every [`crate::CostEngine`], and matched on in one place per hot loop, so that every
//! path can be selected, timed and tested on any machine that supports it.

use std::sync::OnceLock;

/// The environment variable that overrides the kernel choice: `generic`, `avx2`, `avx512` or
/// `auto` (the default: the best the CPU supports).
pub const SIMD_ENV: &str = "TARMAC_SIMD";

/// A build of the cost kernel (the heatmap dot product with its gradient, the weighted-map
/// combine, its transpose and the per-class breakdown).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Kernel {
    /// Portable 4-lane vector code (the `wide` crate: SSE2 on x86-64, NEON on aarch64, scalar
    /// code elsewhere); the only path on CPUs without the others.
    Generic,
    /// x86-64 with AVX2 and FMA: hand-written 8-lane intrinsics.
    Avx2,
    /// x86-64 with AVX-512 F, BW and VL (and AVX2 + FMA): hand-written 16-lane intrinsics.
    Avx512,
}

/// Errors of choosing a kernel.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KernelError {
    /// The name is none of the kernels.
    #[error("{SIMD_ENV}={0:?}: unknown kernel (expected generic, avx2, avx512 or auto)")]
    Unknown(String),
    /// The CPU lacks features the kernel needs.
    #[error(
        "{SIMD_ENV}={kernel}: this CPU does not support it (it lacks {missing}); supported: {supported}"
    )]
    Unsupported {
        /// The kernel asked for.
        kernel: &'static str,
        /// The CPU features it lacks, comma-separated.
        missing: String,
        /// The kernels this CPU runs, comma-separated.
        supported: String,
    },
}

impl Kernel {
    /// Every kernel, slowest first.
    pub const ALL: [Kernel; 3] = [Kernel::Generic, Kernel::Avx2, Kernel::Avx512];

    /// The kernel's name as `TARMAC_SIMD` and the benches spell it.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Generic => "generic",
            Kernel::Avx2 => "avx2",
            Kernel::Avx512 => "avx512",
        }
    }

    /// The CPU features (as `is_x86_feature_detected!` names them) the kernel needs.
    fn features(self) -> &'static [&'static str] {
        match self {
            Kernel::Generic => &[],
            Kernel::Avx2 => &["avx2", "fma"],
            // The AVX-512 build also runs AVX2 code (the `f64` paths), so it needs those too.
            Kernel::Avx512 => &["avx2", "fma", "avx512f", "avx512bw", "avx512vl"],
        }
    }

    /// The features of [`Kernel::features`] that this CPU lacks.
    fn missing_features(self) -> Vec<&'static str> {
        self.features()
            .iter()
            .copied()
            .filter(|&f| !cpu_has(f))
            .collect()
    }

    /// Whether this CPU can run the kernel.
    pub fn is_supported(self) -> bool {
        self.missing_features().is_empty()
    }

    /// The kernels this CPU can run, slowest first.
    pub fn supported() -> Vec<Kernel> {
        Self::ALL.into_iter().filter(|k| k.is_supported()).collect()
    }

    /// The fastest kernel this CPU can run.
    pub fn best() -> Kernel {
        Self::supported()
            .pop()
            .expect("the generic kernel runs everywhere")
    }

    /// The kernel a `TARMAC_SIMD` value names: `auto` or an empty value is [`Kernel::best`]; an
    /// unknown name or one this CPU cannot run is an error.
    pub fn parse(value: &str) -> Result<Kernel, KernelError> {
        let value = value.trim();
        if value.is_empty() || value.eq_ignore_ascii_case("auto") {
            return Ok(Self::best());
        }
        Self::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(value))
            .ok_or_else(|| KernelError::Unknown(value.to_string()))?
            .checked()
    }

    /// The kernel itself when this CPU can run it, else the error naming what the CPU lacks.
    pub fn checked(self) -> Result<Kernel, KernelError> {
        let missing = self.missing_features();
        if missing.is_empty() {
            return Ok(self);
        }
        let supported: Vec<_> = Self::supported().iter().map(|k| k.name()).collect();
        Err(KernelError::Unsupported {
            kernel: self.name(),
            missing: missing.join(", "),
            supported: supported.join(", "),
        })
    }

    /// The process's kernel: `TARMAC_SIMD` when set, else [`Kernel::best`]. Read once and
    /// remembered, so every engine of a process runs the same build.
    pub fn from_env() -> Result<Kernel, KernelError> {
        static CHOICE: OnceLock<Result<Kernel, KernelError>> = OnceLock::new();
        CHOICE
            .get_or_init(|| match std::env::var(SIMD_ENV) {
                Ok(v) => Self::parse(&v),
                Err(std::env::VarError::NotPresent) => Ok(Self::best()),
                Err(std::env::VarError::NotUnicode(v)) => {
                    Err(KernelError::Unknown(v.to_string_lossy().into_owned()))
                }
            })
            .clone()
    }
}

impl std::fmt::Display for Kernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Whether the CPU has the named x86 feature (never on other architectures).
#[cfg(target_arch = "x86_64")]
fn cpu_has(feature: &str) -> bool {
    match feature {
        "avx2" => std::arch::is_x86_feature_detected!("avx2"),
        "fma" => std::arch::is_x86_feature_detected!("fma"),
        "avx512f" => std::arch::is_x86_feature_detected!("avx512f"),
        "avx512bw" => std::arch::is_x86_feature_detected!("avx512bw"),
        "avx512vl" => std::arch::is_x86_feature_detected!("avx512vl"),
        _ => false,
    }
}

/// Whether the CPU has the named x86 feature (never on other architectures).
#[cfg(not(target_arch = "x86_64"))]
fn cpu_has(_feature: &str) -> bool {
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_generic_runs_everywhere() {
        assert!(Kernel::Generic.is_supported());
        assert_eq!(Kernel::supported()[0], Kernel::Generic);
        for k in Kernel::supported() {
            assert_eq!(Kernel::parse(k.name()), Ok(k));
            assert_eq!(Kernel::parse(&k.name().to_uppercase()), Ok(k));
        }
        assert_eq!(Kernel::parse("auto"), Ok(Kernel::best()));
        assert_eq!(Kernel::parse(""), Ok(Kernel::best()));
    }

    #[test]
    fn bad_choices_are_clear_errors() {
        let err = Kernel::parse("sse9").unwrap_err();
        assert_eq!(err, KernelError::Unknown("sse9".into()));
        assert!(err.to_string().contains("TARMAC_SIMD"), "{err}");
        for k in Kernel::ALL.into_iter().filter(|k| !k.is_supported()) {
            let err = Kernel::parse(k.name()).unwrap_err();
            assert!(
                matches!(err, KernelError::Unsupported { kernel, .. } if kernel == k.name()),
                "{err}"
            );
            assert!(err.to_string().contains("does not support"), "{err}");
        }
    }
}
