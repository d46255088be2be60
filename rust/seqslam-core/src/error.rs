//! The one error type of the core: every failure names the argument and what was expected.

use std::fmt;

/// An invalid argument, named as the caller knows it, with what was expected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Error {
    /// The argument (or parameter) that is wrong, e.g. `"ds"`.
    pub name: String,
    /// What was expected, e.g. `"an integer >= 2, got 1"`.
    pub expected: String,
}

impl Error {
    /// Builds an error for argument `name`.
    pub fn invalid(name: impl Into<String>, expected: impl Into<String>) -> Self {
        Error {
            name: name.into(),
            expected: expected.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: expected {}", self.name, self.expected)
    }
}

impl std::error::Error for Error {}

/// Result with the core's error type.
pub type Result<T> = std::result::Result<T, Error>;
