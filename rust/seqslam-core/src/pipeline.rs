//! The stages chained: frames -> templates -> difference matrix -> normalisation -> matches.

use crate::blocked::{match_source, Progress, TemplateDifferences};
use crate::error::Result;
use crate::params::{Params, TemplateType};
use crate::patch::{normalise_f32, normalise_u8, FrameShape, Pixel};
use crate::search::Matches;
use crate::simd::SimdLevel;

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

/// Patch-normalises frames into templates.
pub fn make_templates<T: Pixel>(
    frames: &[T],
    shape: FrameShape,
    params: &Params,
    n_threads: usize,
) -> Result<Templates> {
    params.validate()?;
    Ok(match params.template_type {
        TemplateType::U8 => Templates::U8(normalise_u8(
            frames,
            shape,
            params.patch_size,
            params.patch_mode,
            n_threads,
        )?),
        TemplateType::F32 => {
            Templates::F32(normalise_f32(frames, shape, params.patch_size, n_threads)?)
        }
    })
}

/// What a match run returns: the matches and, on request, the matrices (query-major).
#[derive(Debug, Clone, Default)]
pub struct Output {
    /// Per-query matches.
    pub matches: Matches,
    /// The raw difference matrix `[n_query, n_ref]`, if kept.
    pub difference: Option<Vec<f32>>,
    /// The normalised matrix `[n_query, n_ref]`, if kept.
    pub normalised: Option<Vec<f32>>,
}

/// The whole pipeline from templates `[n, d]`, in blocks that fit `budget` bytes
/// (see `crate::blocked`); `keep` returns the full matrices as well.
#[allow(clippy::too_many_arguments)]
pub fn match_templates(
    refs: &Templates,
    queries: &Templates,
    d: usize,
    params: &Params,
    budget: usize,
    keep: bool,
    level: SimdLevel,
    n_threads: usize,
    progress: Progress<'_>,
) -> Result<Output> {
    params.validate()?;
    let src = TemplateDifferences::new(refs.as_ref(), queries.as_ref(), d, params)?;
    match_source(&src, params, budget, keep, level, n_threads, progress)
}
