//! Run-time choice of the SIMD instruction set (never `-C target-cpu=native`).

use crate::error::{Error, ErrorKind, Result};
use std::sync::OnceLock;

/// Instruction sets the kernels are compiled for. `Scalar` builds everywhere (aarch64
/// included) and is the Rust-side oracle for the vector kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SimdLevel {
    /// Portable code, no explicit vector instructions.
    Scalar,
    /// x86-64 AVX2 with FMA.
    Avx2,
    /// x86-64 AVX-512 F + BW.
    Avx512,
}

impl SimdLevel {
    /// The name used in the Python API and the `SEQSLAM_RS_SIMD` environment variable.
    pub fn name(self) -> &'static str {
        match self {
            SimdLevel::Scalar => "scalar",
            SimdLevel::Avx2 => "avx2",
            SimdLevel::Avx512 => "avx512",
        }
    }

    /// The names [`SimdLevel::parse`] accepts.
    pub const NAMES: [&'static str; 4] = ["auto", "scalar", "avx2", "avx512"];

    /// Parses `"scalar"`, `"avx2"`, `"avx512"` or `"auto"` (`None`).
    pub fn parse(text: &str) -> Result<Option<SimdLevel>> {
        match text {
            "auto" => Ok(None),
            "scalar" => Ok(Some(SimdLevel::Scalar)),
            "avx2" => Ok(Some(SimdLevel::Avx2)),
            "avx512" => Ok(Some(SimdLevel::Avx512)),
            other => Err(Error::invalid(
                "simd",
                format!("one of {:?}, got {other:?}", SimdLevel::NAMES),
            )),
        }
    }

    /// Whether this CPU can run `self`.
    pub fn is_supported(self) -> bool {
        match self {
            SimdLevel::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// Every level this CPU supports, slowest first.
    pub fn available() -> Vec<SimdLevel> {
        [SimdLevel::Scalar, SimdLevel::Avx2, SimdLevel::Avx512]
            .into_iter()
            .filter(|l| l.is_supported())
            .collect()
    }

    /// The best supported level, detected once per process.
    pub fn best() -> SimdLevel {
        static BEST: OnceLock<SimdLevel> = OnceLock::new();
        *BEST.get_or_init(|| *SimdLevel::available().last().unwrap_or(&SimdLevel::Scalar))
    }

    /// `requested` if the CPU supports it, the best level for `None`.
    pub fn resolve(requested: Option<SimdLevel>) -> Result<SimdLevel> {
        match requested {
            None => Ok(SimdLevel::best()),
            Some(level) if level.is_supported() => Ok(level),
            Some(level) => Err(Error::new(
                ErrorKind::Unsupported,
                "simd",
                format!(
                    "an instruction set this CPU supports ({}), got {:?}",
                    SimdLevel::available()
                        .iter()
                        .map(|l| l.name())
                        .collect::<Vec<_>>()
                        .join(", "),
                    level.name()
                ),
            )),
        }
    }
}

/// The one SIMD dispatch of the core: evaluates the AVX-512, AVX2 or scalar expression for
/// `level`. `level` must come from [`SimdLevel::resolve`], the one place where a level the
/// CPU lacks is an error; that makes the `unsafe` target-feature calls of the vector arms
/// sound (the arms exist on x86_64 only; elsewhere every level runs the scalar arm).
macro_rules! dispatch {
    ($level:expr, avx512 => $a512:expr, avx2 => $a2:expr, scalar => $s:expr $(,)?) => {{
        let level: $crate::simd::SimdLevel = $level;
        debug_assert!(level.is_supported(), "an unresolved SIMD level");
        match level {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `level` was resolved, so the CPU has AVX-512BW.
            $crate::simd::SimdLevel::Avx512 => unsafe { $a512 },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `level` was resolved, so the CPU has AVX2 and FMA.
            $crate::simd::SimdLevel::Avx2 => unsafe { $a2 },
            _ => $s,
        }
    }};
}
pub(crate) use dispatch;
