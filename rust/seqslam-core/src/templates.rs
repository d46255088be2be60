//! Templates: the patch-normalised frames every later stage compares, owned or borrowed.

use crate::alloc::try_grow;
use crate::error::{Error, Result};

/// Templates `[n, d]` row-major, in the storage the parameters ask for.
#[derive(Debug, Clone, PartialEq)]
pub enum Templates {
    /// uint8 templates.
    U8(Vec<u8>),
    /// float32 templates.
    F32(Vec<f32>),
}

impl Templates {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            Templates::U8(v) => v.len(),
            Templates::F32(v) => v.len(),
        }
    }

    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Borrowed templates `[n, d]`, row-major.
#[derive(Debug, Clone, Copy)]
pub enum TemplatesRef<'a> {
    /// uint8 templates.
    U8(&'a [u8]),
    /// float32 templates.
    F32(&'a [f32]),
}

impl<'a> TemplatesRef<'a> {
    /// The values `range` (whole templates when it starts and ends at multiples of `d`).
    pub fn slice(self, range: std::ops::Range<usize>) -> TemplatesRef<'a> {
        match self {
            TemplatesRef::U8(v) => TemplatesRef::U8(&v[range]),
            TemplatesRef::F32(v) => TemplatesRef::F32(&v[range]),
        }
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            TemplatesRef::U8(v) => v.len(),
            TemplatesRef::F32(v) => v.len(),
        }
    }

    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl Templates {
    /// A borrowed view.
    pub fn as_ref(&self) -> TemplatesRef<'_> {
        match self {
            Templates::U8(v) => TemplatesRef::U8(v),
            Templates::F32(v) => TemplatesRef::F32(v),
        }
    }

    /// A borrowed view of the values `range` (e.g. rows `c0 * d .. c1 * d`).
    pub fn slice(&self, range: std::ops::Range<usize>) -> TemplatesRef<'_> {
        match self {
            Templates::U8(v) => TemplatesRef::U8(&v[range]),
            Templates::F32(v) => TemplatesRef::F32(&v[range]),
        }
    }

    /// Reserves room for `more` values, fallibly (`name` names what asked for them).
    pub fn try_reserve(&mut self, more: usize, name: &str) -> Result<()> {
        match self {
            Templates::U8(v) => try_grow(v, more, name),
            Templates::F32(v) => try_grow(v, more, name),
        }
    }

    /// Appends `t`, which must have the same storage (an error naming `name` otherwise).
    pub fn extend(&mut self, t: TemplatesRef<'_>, name: &str) -> Result<()> {
        match (self, t) {
            (Templates::U8(v), TemplatesRef::U8(t)) => v.extend_from_slice(t),
            (Templates::F32(v), TemplatesRef::F32(t)) => v.extend_from_slice(t),
            _ => return Err(Error::shape(name, "templates of the stream's dtype")),
        }
        Ok(())
    }

    /// Keeps the first `len` values.
    pub fn truncate(&mut self, len: usize) {
        match self {
            Templates::U8(v) => v.truncate(len),
            Templates::F32(v) => v.truncate(len),
        }
    }
}
