//! The one error type of the core: every failure names the argument and what was expected,
//! and says which kind of failure it is (the bindings map each kind to one exception class).

use std::fmt;

/// What went wrong, as callers need to tell it apart (the bindings map each kind to one
/// exception class of `seqslam_rs.errors`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// A parameter or scalar argument is outside what the stage accepts.
    Invalid,
    /// An array has the wrong shape, or two arrays do not fit together.
    Shape,
    /// A traverse is too short for one full sequence.
    TooShort,
    /// The requested instruction set (SIMD level) is not available on this CPU.
    Unsupported,
    /// A buffer whose size comes from the input could not be allocated.
    OutOfMemory,
    /// The caller asked the run to stop (Ctrl-C).
    Interrupted,
}

/// A failure, named as the caller knows the argument, with what was expected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Error {
    /// The kind of failure.
    pub kind: ErrorKind,
    /// The argument (or parameter) that is wrong, e.g. `"ds"`.
    pub name: String,
    /// What was expected, e.g. `"an integer >= 2, got 1"` (for `OutOfMemory`: the size
    /// that could not be allocated).
    pub expected: String,
}

impl Error {
    /// An invalid argument `name`.
    pub fn invalid(name: impl Into<String>, expected: impl Into<String>) -> Self {
        Error {
            kind: ErrorKind::Invalid,
            name: name.into(),
            expected: expected.into(),
        }
    }

    /// An error of `kind` about the argument `name`.
    pub fn new(kind: ErrorKind, name: impl Into<String>, expected: impl Into<String>) -> Self {
        Error {
            kind,
            name: name.into(),
            expected: expected.into(),
        }
    }

    /// Arrays of the wrong shape, or that do not fit together: `name` and what was expected.
    pub fn shape(name: impl Into<String>, expected: impl Into<String>) -> Self {
        Error::new(ErrorKind::Shape, name, expected)
    }

    /// The run was stopped by the caller (its progress callback asked to stop).
    pub fn interrupted() -> Self {
        Error::new(
            ErrorKind::Interrupted,
            "run",
            "to run to the end, but it was interrupted",
        )
    }

    /// `bytes` could not be allocated for `name` (the argument whose size asked for them).
    pub fn out_of_memory(name: impl Into<String>, bytes: u128) -> Self {
        Error {
            kind: ErrorKind::OutOfMemory,
            name: name.into(),
            expected: format!(
                "{} of memory, which could not be allocated",
                fmt_bytes(bytes)
            ),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.kind {
            ErrorKind::OutOfMemory => write!(f, "{}: needs {}", self.name, self.expected),
            ErrorKind::Interrupted => write!(f, "{}: interrupted", self.name),
            _ => write!(f, "{}: expected {}", self.name, self.expected),
        }
    }
}

impl std::error::Error for Error {}

/// Result with the core's error type.
pub type Result<T> = std::result::Result<T, Error>;

/// `b` bytes as a short human size (binary units), for messages.
pub fn fmt_bytes(b: u128) -> String {
    let kib = b as f64 / 1024.0;
    if kib >= 1024.0 * 1024.0 {
        format!("{:.2} GiB", kib / (1024.0 * 1024.0))
    } else if kib >= 1024.0 {
        format!("{:.1} MiB", kib / 1024.0)
    } else {
        format!("{kib:.1} KiB")
    }
}
