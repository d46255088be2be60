//! The stages chained: frames -> templates -> difference matrix -> normalisation -> matches.

use crate::enhance::normalise_neighbourhood;
use crate::error::{Error, Result};
use crate::params::{Params, TemplateType};
use crate::patch::{normalise_f32, normalise_u8, FrameShape, Pixel};
use crate::sad::{sad_f32, sad_u8};
use crate::search::{search, Matches};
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

/// The difference matrix in the query-major layout `[n_query, n_ref]`.
pub fn difference(
    refs: &Templates,
    queries: &Templates,
    d: usize,
    params: &Params,
    level: SimdLevel,
    n_threads: usize,
) -> Result<Vec<f32>> {
    if d == 0 {
        return Err(Error::invalid(
            "templates",
            "templates with at least one pixel",
        ));
    }
    let divisor = params.sad_divisor(d, refs.len() / d);
    match (refs, queries) {
        (Templates::U8(r), Templates::U8(q)) => sad_u8(q, r, d, divisor, level, n_threads),
        (Templates::F32(r), Templates::F32(q)) => sad_f32(q, r, d, divisor, level, n_threads),
        _ => Err(Error::invalid(
            "templates",
            "reference and query templates of the same dtype",
        )),
    }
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

/// Normalises the query-major difference matrix `dt` in place and searches it.
/// With `keep`, a copy of the raw matrix is kept too (peak memory twice the matrix).
pub fn match_difference(
    mut dt: Vec<f32>,
    n_ref: usize,
    params: &Params,
    keep: bool,
    level: SimdLevel,
    n_threads: usize,
) -> Result<Output> {
    if n_ref == 0 || dt.is_empty() || !dt.len().is_multiple_of(n_ref) {
        return Err(Error::invalid(
            "matrix",
            "a non-empty [n_ref, n_query] matrix",
        ));
    }
    params.trajectories.check_fits(n_ref, dt.len() / n_ref)?;
    let raw = keep.then(|| dt.clone());
    normalise_neighbourhood(
        &mut dt,
        n_ref,
        params.r_window,
        params.enhance,
        level,
        n_threads,
    )?;
    let matches = search(
        &dt,
        n_ref,
        &params.trajectories,
        &params.search,
        level,
        n_threads,
    )?;
    Ok(Output {
        matches,
        difference: raw,
        normalised: keep.then_some(dt),
    })
}

/// The whole pipeline from templates.
pub fn match_templates(
    refs: &Templates,
    queries: &Templates,
    d: usize,
    params: &Params,
    keep: bool,
    level: SimdLevel,
    n_threads: usize,
) -> Result<Output> {
    params.validate()?;
    let n_ref = refs.len() / d.max(1);
    params
        .trajectories
        .check_fits(n_ref, queries.len() / d.max(1))?;
    let dt = difference(refs, queries, d, params, level, n_threads)?;
    match_difference(dt, n_ref, params, keep, level, n_threads)
}
