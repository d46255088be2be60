//! Templates: the patch-normalised frames every later stage compares, owned or borrowed.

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

impl TemplatesRef<'_> {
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
}
