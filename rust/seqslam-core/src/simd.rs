//! Run-time choice of the SIMD instruction set (never `-C target-cpu=native`).

use crate::error::{Error, ErrorKind, Result};
use std::sync::OnceLock;

/// An instruction set the kernels are compiled for, by name: what a user asks for, not yet a
/// proof that this CPU has it (that is [`SimdLevel`]). `Scalar` builds everywhere (aarch64
/// included) and is the Rust-side oracle for the vector kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// Portable code, no explicit vector instructions.
    Scalar,
    /// x86-64 AVX2 with FMA.
    Avx2,
    /// x86-64 AVX-512 F + BW.
    Avx512,
}

impl Isa {
    /// The name used in the Python API and the `SEQSLAM_RS_SIMD` environment variable.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Scalar => "scalar",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }

    /// The names [`Isa::parse`] accepts.
    pub const NAMES: [&'static str; 4] = ["auto", "scalar", "avx2", "avx512"];

    /// Parses `"scalar"`, `"avx2"`, `"avx512"` or `"auto"` (`None`); `what` names the
    /// parameter in the error.
    pub fn parse(text: &str, what: &str) -> Result<Option<Isa>> {
        match text {
            "auto" => Ok(None),
            "scalar" => Ok(Some(Isa::Scalar)),
            "avx2" => Ok(Some(Isa::Avx2)),
            "avx512" => Ok(Some(Isa::Avx512)),
            other => Err(Error::invalid(
                what,
                format!("one of {:?}, got {other:?}", Isa::NAMES),
            )),
        }
    }

    /// Whether the CPU has `self`, ignoring the `SEQSLAM_RS_SIMD_MAX` cap.
    fn cpu_has(self) -> bool {
        match self {
            Isa::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}

/// The highest instruction set the process may use: `$SEQSLAM_RS_SIMD_MAX` if set (read once),
/// else every level. It makes a CPU look as if it lacked the levels above it, so results of a
/// smaller machine can be reproduced and the unsupported-level path is tested on any CPU; an
/// unknown value is an error at the first use of a level, naming the variable.
fn cap() -> Result<Isa> {
    static CAP: OnceLock<Result<Isa>> = OnceLock::new();
    CAP.get_or_init(|| match std::env::var("SEQSLAM_RS_SIMD_MAX") {
        Err(_) => Ok(Isa::Avx512),
        Ok(text) => Ok(Isa::parse(&text, "SEQSLAM_RS_SIMD_MAX")?.unwrap_or(Isa::Avx512)),
    })
    .clone()
}

/// An instruction set this CPU has: the proof every SIMD kernel's caller holds. It is made
/// only by [`SimdLevel::resolve`], [`SimdLevel::best`] and [`SimdLevel::available`] (which
/// check the CPU), or is [`SimdLevel::SCALAR`], so safe code cannot hand a CPU-specific kernel
/// a level the CPU lacks, in release builds too.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct SimdLevel(Isa);

impl SimdLevel {
    /// The portable level, supported everywhere.
    pub const SCALAR: SimdLevel = SimdLevel(Isa::Scalar);

    /// The instruction set this level runs.
    pub fn isa(self) -> Isa {
        self.0
    }

    /// The name of [`SimdLevel::isa`].
    pub fn name(self) -> &'static str {
        self.0.name()
    }

    /// Every level this process may use (the CPU's, up to `$SEQSLAM_RS_SIMD_MAX`), slowest
    /// first; an unknown `$SEQSLAM_RS_SIMD_MAX` leaves only scalar.
    pub fn available() -> Vec<SimdLevel> {
        let cap = cap().unwrap_or(Isa::Scalar);
        [Isa::Scalar, Isa::Avx2, Isa::Avx512]
            .into_iter()
            .filter(|&isa| isa <= cap && isa.cpu_has())
            .map(SimdLevel)
            .collect()
    }

    /// The best available level, detected once per process.
    pub fn best() -> SimdLevel {
        static BEST: OnceLock<SimdLevel> = OnceLock::new();
        *BEST.get_or_init(|| *SimdLevel::available().last().unwrap_or(&SimdLevel::SCALAR))
    }

    /// `requested` if it is available, the best level for `None`.
    pub fn resolve(requested: Option<Isa>) -> Result<SimdLevel> {
        cap()?;
        let Some(isa) = requested else {
            return Ok(SimdLevel::best());
        };
        let available = SimdLevel::available();
        match available.iter().find(|l| l.0 == isa) {
            Some(&level) => Ok(level),
            None => Err(Error::new(
                ErrorKind::Unsupported,
                "simd",
                format!(
                    "an instruction set this CPU supports ({}), got {:?}",
                    available
                        .iter()
                        .map(|l| l.name())
                        .collect::<Vec<_>>()
                        .join(", "),
                    isa.name()
                ),
            )),
        }
    }
}

/// The one SIMD dispatch of the core: evaluates the AVX-512, AVX2 or scalar expression for
/// `level`, a [`SimdLevel`]: its existence proves the CPU has the instruction set, which makes
/// the `unsafe` target-feature calls of the vector arms sound (the arms exist on x86_64 only;
/// elsewhere every level runs the scalar arm).
macro_rules! dispatch {
    ($level:expr, avx512 => $a512:expr, avx2 => $a2:expr, scalar => $s:expr $(,)?) => {{
        let level: $crate::simd::SimdLevel = $level;
        match level.isa() {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: a `SimdLevel` of AVX-512 exists only if the CPU has AVX-512F and BW.
            $crate::simd::Isa::Avx512 => unsafe { $a512 },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: a `SimdLevel` of AVX2 exists only if the CPU has AVX2 and FMA.
            $crate::simd::Isa::Avx2 => unsafe { $a2 },
            _ => $s,
        }
    }};
}
pub(crate) use dispatch;
