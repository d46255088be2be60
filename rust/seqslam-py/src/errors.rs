//! The one mapping of core errors to the exception classes of `seqslam_rs.errors`.

use pyo3::prelude::*;
use seqslam_core::{Error, ErrorKind};

/// A core error as a Python exception (the orphan rule forbids `From<Error> for PyErr`).
pub struct CoreError(pub Error);

impl From<CoreError> for PyErr {
    fn from(e: CoreError) -> PyErr {
        error_of_kind(e.0.kind, e.0.to_string())
    }
}

/// A core result as a Python one.
pub fn core<T>(r: Result<T, Error>) -> PyResult<T> {
    r.map_err(|e| CoreError(e).into())
}

/// The class of `seqslam_rs.errors` for `kind` (each subclasses ValueError, MemoryError or
/// KeyboardInterrupt), with `message`.
pub fn error_of_kind(kind: ErrorKind, message: impl Into<String>) -> PyErr {
    let class = match kind {
        ErrorKind::Invalid => "InvalidParameter",
        ErrorKind::Shape => "ShapeError",
        ErrorKind::TooShort => "SequenceTooShort",
        ErrorKind::Unsupported => "UnsupportedInstructionSet",
        ErrorKind::OutOfMemory => "OutOfMemory",
        ErrorKind::Interrupted => "Interrupted",
    };
    let message = message.into();
    Python::attach(|py| {
        match py
            .import("seqslam_rs.errors")
            .and_then(|m| m.getattr(class))
            .and_then(|c| c.call1((message,)))
        {
            Ok(exc) => PyErr::from_value(exc),
            Err(err) => err,
        }
    })
}

/// An array of the wrong shape, or arrays that do not fit together.
pub fn shape_error(message: impl Into<String>) -> PyErr {
    error_of_kind(ErrorKind::Shape, message)
}

/// A value outside what the argument accepts.
pub fn invalid_error(message: impl Into<String>) -> PyErr {
    error_of_kind(ErrorKind::Invalid, message)
}
