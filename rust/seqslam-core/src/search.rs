//! Sequence search: for each query, the best straight trajectory through the normalised
//! difference matrix for every anchor reference (see `docs/algorithm.md`, section 4).
//!
//! Works on the query-major buffer: the trajectory sum for all anchors at one velocity is a
//! sum of `L` shifted slices of `L` query rows, so each query touches `L` rows that stay in
//! cache (and that the next query mostly reuses), never one pass over the whole matrix per
//! (velocity, step). Anchors are processed in blocks so that the `L` row slices of a block
//! stay in L1/L2 even for long reference traverses.

use std::borrow::Cow;

use crate::alloc::try_filled;
use crate::error::{Error, ErrorKind, Result};
use crate::select::{merge, partial, Criterion, Partial, Selection, ShardPart};
use crate::simd::SimdLevel;
use crate::threads::for_row_chunks;

/// Where the window of query frames lies relative to the reported query.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Window {
    /// The `ds` most recent queries, ending at the reported one (the paper, online).
    Trailing,
    /// `ds` queries centred on the reported one.
    Centred,
    /// OpenSeqSLAM: `ds` forced even, `ds + 1` queries centred, `floor(k v)` offsets,
    /// index reported as trajectory start + `ds / 2`.
    OpenSeqSlam,
}

/// How the cells along a trajectory are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Score {
    /// Mean of the visited cells (the paper).
    Mean,
    /// Sum of the visited cells (OpenSeqSLAM).
    Sum,
}

/// The set of straight trajectories searched, relative to an anchor `(a, j)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectories {
    /// Query offsets `t_k` of the `L` visited query frames.
    pub query_offsets: Vec<isize>,
    /// The realised velocities (reference frames per query frame).
    pub velocities: Vec<f64>,
    /// Reference offsets `o_k(v)`, one `L`-vector per velocity.
    pub ref_offsets: Vec<Vec<isize>>,
    /// Added to the anchor to give the reported reference index.
    pub report_offset: usize,
    /// Shortest sequence searched near the start of the query traverse (`ds_min`; `len()`
    /// when every sequence must be whole). Trailing window only.
    pub min_len: usize,
    /// What a mean score's sum is divided by: `L`, or `sqrt(L ds)` for a sequence
    /// shortened to `L` of its `ds` frames (see [`Trajectories::for_query`]).
    pub mean_divisor: f32,
}

impl Trajectories {
    /// Builds the trajectories of `window` for sequence length `ds` and the velocity range
    /// `vmin ..= vmax` in steps of `vstep`, all scaled by `v_av` (ignored, like `vstep`, by
    /// `OpenSeqSlam`, whose step is `1 / ds`).
    pub fn new(
        window: Window,
        ds: usize,
        vmin: f64,
        vmax: f64,
        vstep: f64,
        v_av: f64,
    ) -> Result<Self> {
        if ds < 2 {
            return Err(Error::invalid("ds", format!("an integer >= 2, got {ds}")));
        }
        if !(vmin.is_finite() && vmin > 0.0) {
            return Err(Error::invalid(
                "vmin",
                format!("a finite number > 0, got {vmin}"),
            ));
        }
        if !(vmax.is_finite() && vmax >= vmin) {
            return Err(Error::invalid(
                "vmax",
                format!("a finite number >= vmin = {vmin}, got {vmax}"),
            ));
        }
        if !(vstep.is_finite() && vstep > 0.0) {
            return Err(Error::invalid(
                "vstep",
                format!("a finite number > 0, got {vstep}"),
            ));
        }
        if !(v_av.is_finite() && v_av > 0.0) {
            return Err(Error::invalid(
                "v_av",
                format!("a finite number > 0, got {v_av}"),
            ));
        }
        if ds > MAX_DS {
            return Err(Error::invalid(
                "ds",
                format!("an integer <= {MAX_DS}, got {ds}"),
            ));
        }
        // Velocities are counted before anything is allocated: a tiny vstep is an error,
        // not an exhausted memory.
        let count = |lo: f64, hi: f64, step: f64| ((hi - lo) / step + 1e-9).floor() + 1.0;
        let n_v = match window {
            Window::OpenSeqSlam => count(vmin, vmax, 1.0 / (ds + ds % 2) as f64),
            _ => count(vmin, vmax, vstep),
        };
        if n_v > MAX_VELOCITIES as f64 {
            return Err(Error::invalid(
                "vstep",
                format!("at most {MAX_VELOCITIES} velocities between vmin and vmax, got {n_v:.0}"),
            ));
        }
        // The offsets are one L-vector per velocity: bounded before they are built.
        let cells = n_v * (ds + 1) as f64;
        if cells > MAX_TRAJECTORY_CELLS as f64 {
            return Err(Error::invalid(
                "ds",
                format!(
                    "(ds + 1) * velocities <= {MAX_TRAJECTORY_CELLS} trajectory cells, got \
                     {cells:.0} ({n_v:.0} velocities of ds = {ds}): shorten the sequence or \
                     search fewer velocities (larger vstep)"
                ),
            ));
        }
        if v_av * vmax * ds as f64 > MAX_OFFSET {
            return Err(Error::invalid(
                "v_av",
                format!(
                    "v_av * vmax * ds <= {MAX_OFFSET:e} reference frames, got {:e}",
                    v_av * vmax * ds as f64
                ),
            ));
        }
        let (query_offsets, velocities, report_offset): (Vec<isize>, Vec<f64>, usize) = match window
        {
            Window::OpenSeqSlam => {
                let ds = ds + ds % 2;
                let (lo, hi) = (vmin * ds as f64, vmax * ds as f64);
                let vs = (0..)
                    .map(|i| lo + i as f64)
                    .take_while(|&m| m <= hi + 1e-9)
                    .map(|m| m / ds as f64)
                    .collect();
                let half = (ds / 2) as isize;
                ((-half..=half).collect(), vs, ds / 2)
            }
            Window::Trailing | Window::Centred => {
                let vs = (0..)
                    .map(|i| vmin + i as f64 * vstep)
                    .take_while(|&v| v <= vmax + 1e-9)
                    .map(|v| v_av * v)
                    .collect();
                let first = match window {
                    Window::Trailing => -(ds as isize - 1),
                    _ => -((ds as isize - 1) / 2),
                };
                ((first..first + ds as isize).collect(), vs, 0)
            }
        };
        let ref_offsets = velocities
            .iter()
            .map(|&v| {
                query_offsets
                    .iter()
                    .enumerate()
                    .map(|(k, &t)| match window {
                        Window::OpenSeqSlam => (k as f64 * v).floor() as isize,
                        _ => (v * t as f64).round() as isize,
                    })
                    .collect()
            })
            .collect();
        let len = query_offsets.len();
        Ok(Trajectories {
            query_offsets,
            velocities,
            ref_offsets,
            report_offset,
            min_len: len,
            mean_divisor: len as f32,
        })
    }

    /// The same trajectories, with the queries whose sequence would start before the first
    /// query frame searched along the `L >= min_len` frames they have (trailing window
    /// only; `min_len` from 1 to `ds`).
    pub fn with_min_len(mut self, min_len: usize) -> Result<Self> {
        let trailing = self.report_offset == 0 && self.query_offsets.last() == Some(&0);
        if min_len < self.len() && !trailing {
            return Err(Error::invalid(
                "ds_min",
                format!("ds_min = ds (0) unless window = 'trailing', got {min_len}"),
            ));
        }
        if !(1..=self.len()).contains(&min_len) {
            return Err(Error::invalid(
                "ds_min",
                format!(
                    "0 (= ds) or an integer from 1 to ds = {}, got {min_len}",
                    self.len()
                ),
            ));
        }
        self.min_len = min_len;
        Ok(self)
    }

    /// The trajectories of query `j` of `n_query`: all of them when every visited query
    /// exists; for a trailing window at the start of the traverse, the last `L = j + 1`
    /// cells of each (`L >= min_len`), whose mean score is the sum over `sqrt(L ds)` (the
    /// spread of a full sequence's mean for independent cells); else none.
    pub fn for_query(&self, j: usize, n_query: usize) -> Option<Cow<'_, Trajectories>> {
        let j = j as isize;
        let fits = |t: &isize| j + t >= 0 && j + t < n_query as isize;
        if self.query_offsets.iter().all(fits) {
            return Some(Cow::Borrowed(self));
        }
        let have = self.query_offsets.iter().filter(|t| fits(t)).count();
        if have < self.min_len || self.query_offsets.last().is_none_or(|t| !fits(t)) {
            return None;
        }
        let skip = self.len() - have;
        Some(Cow::Owned(Trajectories {
            query_offsets: self.query_offsets[skip..].to_vec(),
            velocities: self.velocities.clone(),
            ref_offsets: self
                .ref_offsets
                .iter()
                .map(|o| o[skip..].to_vec())
                .collect(),
            report_offset: self.report_offset,
            min_len: self.min_len,
            mean_divisor: ((have * self.len()) as f64).sqrt() as f32,
        }))
    }

    /// Number of visited cells `L`.
    pub fn len(&self) -> usize {
        self.query_offsets.len()
    }

    /// Always false: a trajectory visits at least two cells.
    pub fn is_empty(&self) -> bool {
        self.query_offsets.is_empty()
    }

    /// The valid anchors `lo ..= hi` at velocity `vi` for `n_ref` references, if any.
    pub fn anchor_range(&self, vi: usize, n_ref: usize) -> Option<(usize, usize)> {
        let offs = &self.ref_offsets[vi];
        let lo = (-offs.iter().copied().min().unwrap_or(0)).max(0) as usize;
        // The reported index (anchor + report_offset) must exist too.
        let top = (*offs.iter().max().unwrap_or(&0)).max(self.report_offset as isize);
        let hi = n_ref as isize - 1 - top.max(0);
        (hi >= lo as isize).then_some((lo, hi as usize))
    }

    /// Checks that at least one full sequence fits in traverses of these lengths.
    pub fn check_fits(&self, n_ref: usize, n_query: usize) -> Result<()> {
        if n_query < self.len() {
            return Err(Error::new(
                ErrorKind::TooShort,
                "query",
                format!(
                    "at least {} frames for one full sequence, got {n_query}",
                    self.len()
                ),
            ));
        }
        if (0..self.velocities.len()).all(|vi| self.anchor_range(vi, n_ref).is_none()) {
            let need = self
                .ref_offsets
                .iter()
                .map(|o| o.iter().max().unwrap() - o.iter().min().unwrap() + 1)
                .min();
            return Err(Error::new(
                ErrorKind::TooShort,
                "reference",
                format!(
                    "at least {} frames for one full sequence, got {n_ref}",
                    need.unwrap_or(0)
                ),
            ));
        }
        Ok(())
    }
}

/// Longest sequence accepted, query frames.
pub const MAX_DS: usize = 100_000;
/// Most velocities accepted in one search.
pub const MAX_VELOCITIES: usize = 10_000;
/// Most cells of all trajectories together (velocities x visited query frames): 32 MiB
/// of offsets, and a search whose cost per anchor stays reasonable.
pub const MAX_TRAJECTORY_CELLS: usize = 1 << 22;
/// Largest reference offset a trajectory may reach, frames.
pub const MAX_OFFSET: f64 = 1e9;

/// Options of the search and selection.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchOptions {
    /// Mean or sum along a trajectory.
    pub score: Score,
    /// Anchors within this distance of the best are excluded from the second best.
    pub exclusion_half: usize,
    /// Lowest possible value of one normalised cell (see `docs/algorithm.md`, section 5).
    pub floor_cell: f32,
    /// Match decision.
    pub criterion: Criterion,
}

/// Per-query results, one entry per query (0-based), `reference_index = -1` where no
/// valid trajectory exists.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Matches {
    /// Reported reference index, or -1.
    pub reference_index: Vec<i64>,
    /// Velocity of the best trajectory (NaN where index is -1).
    pub velocity: Vec<f32>,
    /// Score of the best trajectory (NaN where index is -1).
    pub score: Vec<f32>,
    /// Uniqueness ratio in `[0, 1]` (NaN where index is -1).
    pub ratio: Vec<f32>,
    /// Whether the criterion accepts the match.
    pub matched: Vec<bool>,
}

/// One query's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QueryMatch {
    /// Reported reference index, or -1.
    pub reference_index: i64,
    /// Velocity (NaN if none).
    pub velocity: f32,
    /// Score (NaN if none).
    pub score: f32,
    /// Ratio (NaN if none).
    pub ratio: f32,
    /// Accepted by the criterion.
    pub matched: bool,
}

/// The result of a query without a valid trajectory.
pub const NO_MATCH: QueryMatch = QueryMatch {
    reference_index: -1,
    velocity: f32::NAN,
    score: f32::NAN,
    ratio: f32::NAN,
    matched: false,
};
/// Floats of the `L` row slices one anchor block may touch: 32 KiB, so that a block's
/// slices stay in L1 across all velocities.
const BLOCK_FLOATS: usize = 8192;

/// Scratch space of one searching thread (reused across queries).
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    best: Vec<f32>,
    best_v: Vec<u32>,
}

/// Anchors summed together in registers (4 zmm / 8 ymm registers of float32).
const CHUNK: usize = 64;

/// `best = min(best, acc)` per anchor, remembering the velocity; strict `<` keeps the
/// first velocity on ties.
#[inline(always)]
fn keep_better(acc: &[f32], best: &mut [f32], best_v: &mut [u32], vi: u32) {
    for ((b, bv), &x) in best.iter_mut().zip(best_v.iter_mut()).zip(acc) {
        let better = x < *b;
        *b = if better { x } else { *b };
        *bv = if better { vi } else { *bv };
    }
}

/// For `CHUNK` consecutive anchors `i ..`: sums the cells of every row slice (`srcs[k]`
/// holds row `k` from the block's first anchor on) in row order and keeps the better of
/// that sum and `best` (strict `<`, so the first velocity wins ties). Portable code: the
/// oracle of the vector versions. Callers guarantee `i + CHUNK <= srcs[k].len()`.
#[inline(always)]
fn chunk_scalar(srcs: &[&[f32]], i: usize, best: &mut [f32], best_v: &mut [u32], vi: u32) {
    let mut acc: [f32; CHUNK] = srcs[0][i..i + CHUNK].try_into().unwrap();
    for src in &srcs[1..] {
        for (x, &y) in acc.iter_mut().zip(&src[i..i + CHUNK]) {
            *x += y;
        }
    }
    keep_better(&acc, &mut best[i..i + CHUNK], &mut best_v[i..i + CHUNK], vi);
}

/// The vector chunk kernels. Their callers guarantee `i + CHUNK <= srcs[k].len()` for every
/// `k` and `i + CHUNK <= best.len() == best_v.len()`, which makes the unchecked loads sound.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    /// [`super::chunk_scalar`] with the 64 sums in four zmm registers.
    #[target_feature(enable = "avx512f")]
    pub fn chunk_avx512(srcs: &[&[f32]], i: usize, best: &mut [f32], best_v: &mut [u32], vi: u32) {
        // SAFETY (all loads and stores below): the module's caller contract, j < 4.
        let load = |src: &[f32], j: usize| unsafe { _mm512_loadu_ps(src.as_ptr().add(i + 16 * j)) };
        let mut acc: [__m512; 4] = std::array::from_fn(|j| load(srcs[0], j));
        for src in &srcs[1..] {
            for (j, a) in acc.iter_mut().enumerate() {
                *a = _mm512_add_ps(*a, load(src, j));
            }
        }
        let v = _mm512_set1_epi32(vi as i32);
        for (j, a) in acc.iter().enumerate() {
            unsafe {
                let (pb, pv) = (
                    best.as_mut_ptr().add(i + 16 * j),
                    best_v.as_mut_ptr().add(i + 16 * j),
                );
                let old = _mm512_loadu_ps(pb);
                let better = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(*a, old);
                _mm512_storeu_ps(pb, _mm512_mask_mov_ps(old, better, *a));
                let oldv = _mm512_loadu_si512(pv.cast());
                _mm512_storeu_si512(pv.cast(), _mm512_mask_mov_epi32(oldv, better, v));
            }
        }
    }

    /// [`super::chunk_scalar`] with the 64 sums in eight ymm registers.
    #[target_feature(enable = "avx2")]
    pub fn chunk_avx2(srcs: &[&[f32]], i: usize, best: &mut [f32], best_v: &mut [u32], vi: u32) {
        // SAFETY (all loads and stores below): the module's caller contract, j < 8.
        let load = |src: &[f32], j: usize| unsafe { _mm256_loadu_ps(src.as_ptr().add(i + 8 * j)) };
        let mut acc: [__m256; 8] = std::array::from_fn(|j| load(srcs[0], j));
        for src in &srcs[1..] {
            for (j, a) in acc.iter_mut().enumerate() {
                *a = _mm256_add_ps(*a, load(src, j));
            }
        }
        let v = _mm256_set1_epi32(vi as i32);
        for (j, a) in acc.iter().enumerate() {
            unsafe {
                let (pb, pv) = (
                    best.as_mut_ptr().add(i + 8 * j),
                    best_v.as_mut_ptr().add(i + 8 * j),
                );
                let old = _mm256_loadu_ps(pb);
                let better = _mm256_cmp_ps::<_CMP_LT_OQ>(*a, old);
                _mm256_storeu_ps(pb, _mm256_blendv_ps(old, *a, better));
                let oldv = _mm256_loadu_si256(pv.cast());
                let newv = _mm256_blendv_epi8(oldv, v, _mm256_castps_si256(better));
                _mm256_storeu_si256(pv.cast(), newv);
            }
        }
    }
}

/// Where one query's search looks: its `L` rows hold the normalised cells of the global
/// reference columns `col0 ..`, and the anchors searched are `a0 .. a1` of a traverse of
/// `n_ref` references (which decides which anchors are valid).
#[derive(Debug, Clone, Copy)]
pub struct Span {
    /// Global column of `rows[k][0]`.
    pub col0: usize,
    /// References of the whole traverse.
    pub n_ref: usize,
    /// First anchor searched.
    pub a0: usize,
    /// One past the last anchor searched.
    pub a1: usize,
}

impl Span {
    /// The whole traverse in whole rows.
    pub fn whole(n_ref: usize) -> Span {
        Span {
            col0: 0,
            n_ref,
            a0: 0,
            a1: n_ref,
        }
    }
}

#[inline(always)]
fn best_over_velocities_body(
    rows: &[&[f32]],
    span: Span,
    traj: &Trajectories,
    allowed: Option<&[bool]>,
    s: &mut Scratch,
    chunk: impl Fn(&[&[f32]], usize, &mut [f32], &mut [u32], u32),
) {
    let mut srcs: Vec<&[f32]> = Vec::with_capacity(rows.len());
    let n_anchors = span.a1 - span.a0;
    s.best.clear();
    s.best.resize(n_anchors, f32::INFINITY);
    s.best_v.clear();
    s.best_v.resize(n_anchors, 0);
    let ranges: Vec<Option<(usize, usize)>> = (0..traj.velocities.len())
        .map(|vi| {
            if allowed.is_none_or(|a| a[vi]) {
                traj.anchor_range(vi, span.n_ref)
            } else {
                None
            }
        })
        .collect();
    let block = (BLOCK_FLOATS / rows.len()).max(CHUNK) / CHUNK * CHUNK;
    for b0 in (span.a0..span.a1).step_by(block) {
        let b1 = (b0 + block).min(span.a1);
        for (vi, range) in ranges.iter().enumerate() {
            let Some((lo, hi)) = *range else { continue };
            let (a0, a1) = (lo.max(b0), (hi + 1).min(b1));
            if a0 >= a1 {
                continue;
            }
            let len = a1 - a0;
            // Each row's slice from the block's first anchor: bounds checked once here, so
            // the chunk kernels' unchecked loads stay inside (anchor_range makes it fit).
            srcs.clear();
            srcs.extend(rows.iter().zip(&traj.ref_offsets[vi]).map(|(row, &o)| {
                let st = (a0 as isize + o) as usize - span.col0;
                &row[st..st + len]
            }));
            let (best, best_v) = (
                &mut s.best[a0 - span.a0..a1 - span.a0],
                &mut s.best_v[a0 - span.a0..a1 - span.a0],
            );
            let mut i = 0;
            // Register-blocked: CHUNK sums stay in vector registers over all L rows and
            // are stored once; each cell is still summed in row order k = 0, 1, ...
            while i + CHUNK <= len {
                chunk(&srcs, i, best, best_v, vi as u32);
                i += CHUNK;
            }
            if i < len && len >= CHUNK {
                // The remainder as one more chunk that overlaps the last: anchors already
                // kept at this velocity get the same sum again, which is not `<` (no-op).
                chunk(&srcs, len - CHUNK, best, best_v, vi as u32);
                i = len;
            }
            for a in i..len {
                let mut x = srcs[0][a];
                for src in &srcs[1..] {
                    x += src[a];
                }
                keep_better(&[x], &mut best[a..a + 1], &mut best_v[a..a + 1], vi as u32);
            }
        }
    }
}

/// The best score per anchor over the velocities, finished (divided by `L` for the mean)
/// and selected: all of it at the caller's instruction set.
#[allow(clippy::too_many_arguments)] // a kernel: the rows, span, trajectories, scratch and output
#[inline(always)]
fn span_body(
    rows: &[&[f32]],
    span: Span,
    traj: &Trajectories,
    opts: &SearchOptions,
    allowed: Option<&[bool]>,
    s: &mut Scratch,
    edges: Option<&mut [f32]>,
    chunk: impl Fn(&[&[f32]], usize, &mut [f32], &mut [u32], u32),
) -> Partial {
    best_over_velocities_body(rows, span, traj, allowed, s, chunk);
    if opts.score == Score::Mean {
        let l = traj.mean_divisor;
        for b in s.best.iter_mut() {
            *b /= l;
        }
    }
    partial(&s.best, &s.best_v, span.a0, opts.exclusion_half, edges)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)] // a kernel: as span_body
fn span_avx512(
    rows: &[&[f32]],
    span: Span,
    traj: &Trajectories,
    opts: &SearchOptions,
    allowed: Option<&[bool]>,
    s: &mut Scratch,
    edges: Option<&mut [f32]>,
) -> Partial {
    span_body(
        rows,
        span,
        traj,
        opts,
        allowed,
        s,
        edges,
        |r, i, b, bv, vi| x86::chunk_avx512(r, i, b, bv, vi),
    )
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)] // a kernel: as span_body
fn span_avx2(
    rows: &[&[f32]],
    span: Span,
    traj: &Trajectories,
    opts: &SearchOptions,
    allowed: Option<&[bool]>,
    s: &mut Scratch,
    edges: Option<&mut [f32]>,
) -> Partial {
    span_body(
        rows,
        span,
        traj,
        opts,
        allowed,
        s,
        edges,
        |r, i, b, bv, vi| x86::chunk_avx2(r, i, b, bv, vi),
    )
}

/// Searches one query over the anchors of `span`: `rows` are the `L` normalised rows of
/// the query frames `j + t_k`, holding at least the columns the valid anchors of the span
/// reach. Scores are final (divided by `L` for the mean). `allowed` restricts the
/// velocities (an odometry hint); `edges` (length `2 * exclusion_half`) receives the edge
/// scores a merge of several shards needs.
#[allow(clippy::too_many_arguments)] // a kernel: as span_body, with the velocity mask
pub(crate) fn search_span(
    rows: &[&[f32]],
    span: Span,
    traj: &Trajectories,
    opts: &SearchOptions,
    allowed: Option<&[bool]>,
    level: SimdLevel,
    s: &mut Scratch,
    edges: Option<&mut [f32]>,
) -> Partial {
    crate::simd::dispatch!(level,
        avx512 => span_avx512(rows, span, traj, opts, allowed, s, edges),
        avx2 => span_avx2(rows, span, traj, opts, allowed, s, edges),
        scalar => span_body(rows, span, traj, opts, allowed, s, edges, chunk_scalar),
    )
}

impl SearchOptions {
    /// The lowest possible score of a trajectory of `traj` (the floor of the ratio).
    pub fn floor(&self, traj: &Trajectories) -> f32 {
        match self.score {
            Score::Mean => self.floor_cell,
            Score::Sum => self.floor_cell * traj.len() as f32,
        }
    }

    /// The query's result from its merged selection.
    pub fn finish(&self, sel: Option<Selection>, traj: &Trajectories) -> QueryMatch {
        match sel {
            Some(Selection {
                anchor,
                score,
                velocity,
                ratio,
            }) => QueryMatch {
                reference_index: (anchor + traj.report_offset) as i64,
                velocity: traj.velocities[velocity as usize] as f32,
                score,
                ratio,
                matched: self.criterion.accepts(score, ratio),
            },
            None => NO_MATCH,
        }
    }

    /// The result of one search over a whole traverse (a single shard).
    pub fn finish_one(&self, p: Partial, n_ref: usize, traj: &Trajectories) -> QueryMatch {
        let part = ShardPart {
            a0: 0,
            a1: n_ref,
            partial: p,
            edges: &[],
        };
        self.finish(merge(&[part], self.exclusion_half, self.floor(traj)), traj)
    }
}

/// Searches one query over a whole traverse: `rows` are the `L` normalised rows (length
/// >= `n_ref`) of the query frames `j + t_k`. See [`search_span`].
pub(crate) fn search_query(
    rows: &[&[f32]],
    n_ref: usize,
    traj: &Trajectories,
    opts: &SearchOptions,
    allowed: Option<&[bool]>,
    level: SimdLevel,
    s: &mut Scratch,
) -> QueryMatch {
    let p = search_span(
        rows,
        Span::whole(n_ref),
        traj,
        opts,
        allowed,
        level,
        s,
        None,
    );
    opts.finish_one(p, n_ref, traj)
}

impl QueryMatch {
    /// Of two results of the same query under the same search (so the same sequence
    /// lengths, where the score's order is the z-statistic's): `b` if its score is lower,
    /// else `a` (ties, and `b` without a match, keep `a`).
    pub fn lower(a: QueryMatch, b: QueryMatch) -> QueryMatch {
        if b.score < a.score {
            b
        } else {
            a
        }
    }
}

impl Matches {
    /// Per query, [`QueryMatch::lower`] of `a` and `b` (results of the same queries); an
    /// error naming `matches` when their lengths differ.
    pub fn lower(a: &Matches, b: &Matches) -> Result<Matches> {
        let n = a.score.len();
        if b.score.len() != n {
            return Err(Error::shape(
                "matches",
                format!("results of the same {n} queries, got {}", b.score.len()),
            ));
        }
        let results: Vec<QueryMatch> = (0..n)
            .map(|i| QueryMatch::lower(a.get(i), b.get(i)))
            .collect();
        Ok(Matches::from_results(&results))
    }

    /// The result of query `i`.
    pub fn get(&self, i: usize) -> QueryMatch {
        QueryMatch {
            reference_index: self.reference_index[i],
            velocity: self.velocity[i],
            score: self.score[i],
            ratio: self.ratio[i],
            matched: self.matched[i],
        }
    }

    /// Columns of per-query results.
    pub fn from_results(out: &[QueryMatch]) -> Matches {
        Matches {
            reference_index: out.iter().map(|m| m.reference_index).collect(),
            velocity: out.iter().map(|m| m.velocity).collect(),
            score: out.iter().map(|m| m.score).collect(),
            ratio: out.iter().map(|m| m.ratio).collect(),
            matched: out.iter().map(|m| m.matched).collect(),
        }
    }
}

/// The number of query rows of a query-major matrix `m` of `n_ref` references per row; a
/// shape error for an empty matrix or one that is not whole rows.
pub(crate) fn query_rows(m: &[f32], n_ref: usize) -> Result<usize> {
    if n_ref == 0 || m.is_empty() || !m.len().is_multiple_of(n_ref) {
        return Err(Error::shape(
            "matrix",
            format!("a non-empty matrix with {n_ref} references per query"),
        ));
    }
    Ok(m.len() / n_ref)
}

/// Searches and selects for every query of the normalised query-major matrix `dd`
/// (`[n_query, n_ref]`, row-major, `+inf` cells never chosen).
pub fn search(
    dd: &[f32],
    n_ref: usize,
    traj: &Trajectories,
    opts: &SearchOptions,
    level: SimdLevel,
    n_threads: usize,
) -> Result<Matches> {
    let n_query = query_rows(dd, n_ref)?;
    traj.check_fits(n_ref, n_query)?;
    let mut out = try_filled(n_query, NO_MATCH, "matrix")?;
    for_row_chunks(&mut out, 1, n_threads, |first, chunk| {
        let mut s = Scratch::default();
        let mut rows: Vec<&[f32]> = Vec::with_capacity(traj.len());
        for (i, result) in chunk.iter_mut().enumerate() {
            let j = first + i;
            let Some(traj) = traj.for_query(j, n_query) else {
                continue;
            };
            rows.clear();
            rows.extend(traj.query_offsets.iter().map(|&t| {
                let q = (j as isize + t) as usize;
                &dd[q * n_ref..(q + 1) * n_ref]
            }));
            *result = search_query(&rows, n_ref, &traj, opts, None, level, &mut s);
        }
    });
    Ok(Matches::from_results(&out))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn openseqslam_offsets_match_the_documented_examples() {
        let t = Trajectories::new(Window::OpenSeqSlam, 10, 0.8, 1.2, 0.1, 1.0).unwrap();
        assert_eq!(t.velocities, vec![0.8, 0.9, 1.0, 1.1, 1.2]);
        assert_eq!(t.ref_offsets[0], vec![0, 0, 1, 2, 3, 4, 4, 5, 6, 7, 8]);
        assert_eq!(t.ref_offsets[4], vec![0, 1, 2, 3, 4, 6, 7, 8, 9, 10, 12]);
        assert_eq!(t.query_offsets.len(), 11);
        let p = Trajectories::new(Window::Trailing, 10, 0.84, 1.19, 0.04, 1.0).unwrap();
        assert_eq!(p.velocities.len(), 9);
        assert_eq!(*p.query_offsets.last().unwrap(), 0);
        assert_eq!(p.ref_offsets[0][0], -8); // round(0.84 * 9) = 8
    }

    #[test]
    fn shortened_sequences_are_the_tails_of_the_whole_ones() {
        let t = Trajectories::new(Window::Trailing, 6, 0.8, 1.2, 0.1, 1.0).unwrap();
        assert!(t.for_query(2, 50).is_none()); // min_len = ds: whole sequences only
        let t = t.with_min_len(3).unwrap();
        assert!(t.for_query(1, 50).is_none());
        let s = t.for_query(2, 50).unwrap();
        assert_eq!(s.query_offsets, vec![-2, -1, 0]);
        assert_eq!(s.ref_offsets[4], t.ref_offsets[4][3..].to_vec());
        assert_eq!(s.mean_divisor, (18.0f64).sqrt() as f32);
        let whole = t.for_query(5, 50).unwrap();
        assert!(matches!(whole, Cow::Borrowed(_)) && whole.mean_divisor == 6.0);
        // Only the trailing window can be shortened, and only to 1 ..= ds frames.
        let c = Trajectories::new(Window::Centred, 6, 0.8, 1.2, 0.1, 1.0).unwrap();
        assert_eq!(
            c.clone()
                .with_min_len(3)
                .unwrap_err()
                .to_string()
                .split(':')
                .next(),
            Some("ds_min")
        );
        assert!(c.with_min_len(6).is_ok());
        assert!(t.clone().with_min_len(0).is_err() && t.with_min_len(7).is_err());
    }

    #[test]
    fn finds_a_diagonal_in_every_window_and_level() {
        // From 77 references on, every velocity has >= 64 anchors: the vector chunk
        // kernels run, with a scalar remainder.
        for n in [40usize, 77, 141, 300] {
            finds_the_diagonal(n, 30);
        }
    }

    fn finds_the_diagonal(n: usize, m: usize) {
        let mut dd = vec![1.0f32; n * m];
        for j in 0..m {
            dd[j * n + j + 5] = 0.0; // query j sees reference j + 5
        }
        let opts = SearchOptions {
            score: Score::Mean,
            exclusion_half: 5,
            floor_cell: -1.0,
            criterion: Criterion::Score(0.5),
        };
        for window in [Window::Trailing, Window::Centred, Window::OpenSeqSlam] {
            let t = Trajectories::new(window, 10, 0.8, 1.2, 0.1, 1.0).unwrap();
            for level in SimdLevel::available() {
                let r = search(&dd, n, &t, &opts, level, 2).unwrap();
                for j in 0..m {
                    if r.reference_index[j] >= 0 {
                        assert_eq!(r.reference_index[j], j as i64 + 5, "{window:?} {j}");
                        // Velocities with the same offsets as v = 1 tie; the first wins.
                        let vi = t
                            .velocities
                            .iter()
                            .position(|&v| v as f32 == r.velocity[j])
                            .unwrap();
                        let unit = t
                            .velocities
                            .iter()
                            .position(|&v| (v - 1.0).abs() < 1e-9)
                            .unwrap();
                        assert_eq!(t.ref_offsets[vi], t.ref_offsets[unit]);
                        assert!(r.matched[j]);
                    }
                }
                assert!(r.reference_index.iter().filter(|&&i| i >= 0).count() >= m - 15);
            }
        }
    }

    #[test]
    fn every_level_has_the_scalar_bits() {
        let opts = SearchOptions {
            score: Score::Sum,
            exclusion_half: 5,
            floor_cell: 0.0,
            criterion: Criterion::Ratio(0.9),
        };
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for n in [64usize, 77, 141, 300] {
            let m = 20;
            let dd: Vec<f32> = crate::testutil::noise(n * m, n as u64)
                .iter()
                .map(|&v| v as f32 / 17.0)
                .collect();
            for window in [Window::Trailing, Window::Centred, Window::OpenSeqSlam] {
                let t = Trajectories::new(window, 8, 0.8, 1.2, 0.1, 1.0).unwrap();
                let want = search(&dd, n, &t, &opts, SimdLevel::SCALAR, 1).unwrap();
                assert!(want.reference_index.iter().any(|&i| i >= 0));
                for level in SimdLevel::available() {
                    let got = search(&dd, n, &t, &opts, level, 2).unwrap();
                    assert_eq!(got.reference_index, want.reference_index, "{level:?} {n}");
                    assert_eq!(got.matched, want.matched, "{level:?} {n}");
                    for (g, w) in [
                        (&got.score, &want.score),
                        (&got.ratio, &want.ratio),
                        (&got.velocity, &want.velocity),
                    ] {
                        assert_eq!(bits(g), bits(w), "{level:?} {window:?} {n}");
                    }
                }
            }
        }
    }

    #[test]
    fn too_short_traverses_are_errors() {
        let t = Trajectories::new(Window::Trailing, 10, 0.8, 1.2, 0.1, 1.0).unwrap();
        assert_eq!(t.check_fits(100, 9).unwrap_err().name, "query");
        assert_eq!(t.check_fits(5, 100).unwrap_err().name, "reference");
        assert!(Trajectories::new(Window::Trailing, 1, 0.8, 1.2, 0.1, 1.0).is_err());
        assert!(Trajectories::new(Window::Trailing, 5, 1.2, 0.8, 0.1, 1.0).is_err());
        assert!(Trajectories::new(Window::Trailing, 5, 0.8, 1.2, 0.0, 1.0).is_err());
    }
}
