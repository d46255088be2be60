//! Sequence search: for each query, the best straight trajectory through the normalised
//! difference matrix for every anchor reference (see `docs/algorithm.md`, section 4).
//!
//! Works on the query-major buffer: the trajectory sum for all anchors at one velocity is a
//! sum of `L` shifted slices of `L` query rows, so each query touches `L` rows that stay in
//! cache (and that the next query mostly reuses), never one pass over the whole matrix per
//! (velocity, step). A step of 16-32 anchors is summed over every velocity with its best
//! kept in registers, and velocities whose offsets repeat an earlier one's are summed once.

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
    /// Reference offsets `o_k(v)`, one `L`-vector per velocity. Read-only after
    /// construction: `same_as` is derived from them.
    pub ref_offsets: Vec<Vec<isize>>,
    /// Per velocity, the first velocity with the same reference offsets (itself if none):
    /// the search sums each distinct trajectory once.
    same_as: Vec<usize>,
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
        let ref_offsets: Vec<Vec<isize>> = velocities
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
        let mut first: std::collections::HashMap<&[isize], usize> = Default::default();
        let same_as = ref_offsets
            .iter()
            .enumerate()
            .map(|(vi, o)| *first.entry(o.as_slice()).or_insert(vi))
            .collect();
        Ok(Trajectories {
            query_offsets,
            velocities,
            same_as,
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
            // Equal offsets have equal tails.
            same_as: self.same_as.clone(),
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
/// Scratch space of one searching thread (reused across queries and spans, so the search
/// allocates nothing per call once it has run).
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    best: Vec<f32>,
    best_v: Vec<u32>,
    /// Per velocity: whether a velocity with its offsets is searched already.
    searched: Vec<bool>,
    /// The searched velocities, ascending, and their anchor runs in the span.
    vis: Vec<u32>,
    ranges: Vec<(usize, usize)>,
}

/// Anchors of one step of the portable interior kernel.
const SCALAR_CHUNK: usize = 16;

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

/// The interior kernels: for the `C` anchors `i .. i + C` of a run at which every
/// searched velocity is valid, the best sum over the velocities `vis` (ascending), written
/// to `best[i..]` and `best_v[i..]`. `srcs` holds `L` row slices per velocity
/// (`srcs[t L + k]` is row `k` of velocity `vis[t]` from the run's first anchor on); each
/// sum is taken in row order `k = 0, 1, ...` and strict `<` keeps the first velocity on
/// ties, so every kernel gives the bits of this portable one. The best stays in registers
/// across the velocities: one store per anchor, not one read-modify-write per velocity.
#[inline(always)]
fn interior_scalar(srcs: &[&[f32]], vis: &[u32], i: usize, best: &mut [f32], best_v: &mut [u32]) {
    const C: usize = SCALAR_CHUNK;
    let l = srcs.len() / vis.len();
    let mut b = [f32::INFINITY; C];
    let mut bv = [0u32; C];
    for (rows, &vi) in srcs.chunks_exact(l).zip(vis) {
        let mut acc: [f32; C] = rows[0][i..i + C].try_into().unwrap();
        for src in &rows[1..] {
            for (x, &y) in acc.iter_mut().zip(&src[i..i + C]) {
                *x += y;
            }
        }
        keep_better(&acc, &mut b, &mut bv, vi);
    }
    best[i..i + C].copy_from_slice(&b);
    best_v[i..i + C].copy_from_slice(&bv);
}

/// The vector interior kernels. Their callers guarantee `i + C <= srcs[k].len()` for every
/// `k` and `i + C <= best.len() == best_v.len()` (`C` = 32 anchors for AVX-512, 16 for
/// AVX2), and `srcs.len() == L * vis.len() > 0`, which makes the unchecked loads and stores
/// sound. Velocities are summed four at a time: eight independent chains of vector adds
/// (two vectors of anchors per velocity), enough to hide the adds' latency, while each
/// velocity's sum still runs in row order.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    /// Velocities summed together.
    const GROUP: usize = 4;

    /// The running best of one step's anchors: scores and velocity indices, two vectors each.
    struct Best512 {
        b: [__m512; 2],
        bv: [__m512i; 2],
    }

    /// Adds the `G` velocities `vis` (row slices `srcs`, `L` per velocity) to `best`.
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn group_avx512<const G: usize>(srcs: &[&[f32]], vis: &[u32], i: usize, best: &mut Best512) {
        let l = srcs.len() / G;
        // SAFETY: the module's caller contract, j < 2.
        let load = |src: &[f32], j: usize| unsafe { _mm512_loadu_ps(src.as_ptr().add(i + 16 * j)) };
        let mut acc: [[__m512; 2]; G] =
            std::array::from_fn(|g| std::array::from_fn(|j| load(srcs[g * l], j)));
        for k in 1..l {
            for (g, a) in acc.iter_mut().enumerate() {
                // SAFETY: g * l + k < G * l = srcs.len().
                let src = unsafe { *srcs.get_unchecked(g * l + k) };
                for (j, x) in a.iter_mut().enumerate() {
                    *x = _mm512_add_ps(*x, load(src, j));
                }
            }
        }
        for (a, &vi) in acc.iter().zip(vis) {
            let v = _mm512_set1_epi32(vi as i32);
            for (j, &x) in a.iter().enumerate() {
                let better = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(x, best.b[j]);
                best.b[j] = _mm512_mask_mov_ps(best.b[j], better, x);
                best.bv[j] = _mm512_mask_mov_epi32(best.bv[j], better, v);
            }
        }
    }

    /// [`super::interior_scalar`] for 32 anchors in two zmm registers.
    #[target_feature(enable = "avx512f")]
    pub fn interior_avx512(
        srcs: &[&[f32]],
        vis: &[u32],
        i: usize,
        best: &mut [f32],
        best_v: &mut [u32],
    ) {
        let l = srcs.len() / vis.len();
        let mut run = Best512 {
            b: [_mm512_set1_ps(f32::INFINITY); 2],
            bv: [_mm512_setzero_si512(); 2],
        };
        for (s, v) in srcs.chunks(GROUP * l).zip(vis.chunks(GROUP)) {
            match v.len() {
                4 => group_avx512::<4>(s, v, i, &mut run),
                3 => group_avx512::<3>(s, v, i, &mut run),
                2 => group_avx512::<2>(s, v, i, &mut run),
                _ => group_avx512::<1>(s, v, i, &mut run),
            }
        }
        for j in 0..2 {
            // SAFETY: the module's caller contract.
            unsafe {
                _mm512_storeu_ps(best.as_mut_ptr().add(i + 16 * j), run.b[j]);
                _mm512_storeu_si512(best_v.as_mut_ptr().add(i + 16 * j).cast(), run.bv[j]);
            }
        }
    }

    /// The running best of one step's anchors: scores and velocity indices, two vectors each.
    struct Best256 {
        b: [__m256; 2],
        bv: [__m256i; 2],
    }

    /// Adds the `G` velocities `vis` (row slices `srcs`, `L` per velocity) to `best`.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn group_avx2<const G: usize>(srcs: &[&[f32]], vis: &[u32], i: usize, best: &mut Best256) {
        let l = srcs.len() / G;
        // SAFETY: the module's caller contract, j < 2.
        let load = |src: &[f32], j: usize| unsafe { _mm256_loadu_ps(src.as_ptr().add(i + 8 * j)) };
        let mut acc: [[__m256; 2]; G] =
            std::array::from_fn(|g| std::array::from_fn(|j| load(srcs[g * l], j)));
        for k in 1..l {
            for (g, a) in acc.iter_mut().enumerate() {
                // SAFETY: g * l + k < G * l = srcs.len().
                let src = unsafe { *srcs.get_unchecked(g * l + k) };
                for (j, x) in a.iter_mut().enumerate() {
                    *x = _mm256_add_ps(*x, load(src, j));
                }
            }
        }
        for (a, &vi) in acc.iter().zip(vis) {
            let v = _mm256_set1_epi32(vi as i32);
            for (j, &x) in a.iter().enumerate() {
                let better = _mm256_cmp_ps::<_CMP_LT_OQ>(x, best.b[j]);
                best.b[j] = _mm256_blendv_ps(best.b[j], x, better);
                best.bv[j] = _mm256_blendv_epi8(best.bv[j], v, _mm256_castps_si256(better));
            }
        }
    }

    /// [`super::interior_scalar`] for 16 anchors in two ymm registers.
    #[target_feature(enable = "avx2")]
    pub fn interior_avx2(
        srcs: &[&[f32]],
        vis: &[u32],
        i: usize,
        best: &mut [f32],
        best_v: &mut [u32],
    ) {
        let l = srcs.len() / vis.len();
        let mut run = Best256 {
            b: [_mm256_set1_ps(f32::INFINITY); 2],
            bv: [_mm256_setzero_si256(); 2],
        };
        for (s, v) in srcs.chunks(GROUP * l).zip(vis.chunks(GROUP)) {
            match v.len() {
                4 => group_avx2::<4>(s, v, i, &mut run),
                3 => group_avx2::<3>(s, v, i, &mut run),
                2 => group_avx2::<2>(s, v, i, &mut run),
                _ => group_avx2::<1>(s, v, i, &mut run),
            }
        }
        for j in 0..2 {
            // SAFETY: the module's caller contract.
            unsafe {
                _mm256_storeu_ps(best.as_mut_ptr().add(i + 8 * j), run.b[j]);
                _mm256_storeu_si256(best_v.as_mut_ptr().add(i + 8 * j).cast(), run.bv[j]);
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

/// The best sum per anchor of `span` over the searched velocities into `s.best` /
/// `s.best_v` (`+inf` / 0 where none is valid). The velocities searched, ascending: those
/// `allowed`, with valid anchors in the span, and not repeating the offsets of an earlier
/// searched one (whose sums have the same bits, so are never strictly lower). Anchors where
/// all of them are valid go through `interior` in steps of `chunk`; the few others (at the
/// ends of the traverse, or a span shorter than a step) one at a time in the same order.
#[inline(always)]
fn best_over_velocities_body(
    rows: &[&[f32]],
    span: Span,
    traj: &Trajectories,
    allowed: Option<&[bool]>,
    s: &mut Scratch,
    interior: impl Fn(&[&[f32]], &[u32], usize, &mut [f32], &mut [u32]),
    chunk: usize,
) {
    let n_anchors = span.a1 - span.a0;
    s.best.clear();
    s.best.resize(n_anchors, f32::INFINITY);
    s.best_v.clear();
    s.best_v.resize(n_anchors, 0);
    let n_v = traj.velocities.len();
    let (searched, vis, ranges) = (&mut s.searched, &mut s.vis, &mut s.ranges);
    searched.clear();
    searched.resize(n_v, false);
    vis.clear();
    ranges.clear();
    for vi in 0..n_v {
        let first = traj.same_as[vi];
        if allowed.is_some_and(|a| !a[vi]) || searched[first] {
            continue;
        }
        let Some((lo, hi)) = traj.anchor_range(vi, span.n_ref) else {
            continue;
        };
        let (lo, hi) = (lo.max(span.a0), (hi + 1).min(span.a1));
        if lo < hi {
            searched[first] = true;
            vis.push(vi as u32);
            ranges.push((lo, hi));
        }
    }
    let (vis, ranges): (&[u32], &[(usize, usize)]) = (&s.vis, &s.ranges);
    let c0 = ranges.iter().map(|r| r.0).max().unwrap_or(span.a0);
    let mut c1 = ranges.iter().map(|r| r.1).min().unwrap_or(span.a0).max(c0);
    let len = c1 - c0;
    if len >= chunk {
        // Each row's slice from the run's first anchor: bounds checked once here, so the
        // kernels' unchecked loads stay inside (anchor_range makes it fit).
        let srcs: Vec<&[f32]> = vis
            .iter()
            .flat_map(|&vi| {
                rows.iter()
                    .zip(&traj.ref_offsets[vi as usize])
                    .map(move |(row, &o)| {
                        let st = (c0 as isize + o) as usize - span.col0;
                        &row[st..st + len]
                    })
            })
            .collect();
        let (best, best_v) = (
            &mut s.best[c0 - span.a0..c1 - span.a0],
            &mut s.best_v[c0 - span.a0..c1 - span.a0],
        );
        let mut i = 0;
        while i + chunk <= len {
            interior(&srcs, vis, i, best, best_v);
            i += chunk;
        }
        if i < len {
            // The remainder as one more step that overlaps the last: its anchors get the
            // same bits again.
            interior(&srcs, vis, len - chunk, best, best_v);
        }
    } else {
        c1 = c0;
    }
    for a in (span.a0..c0).chain(c1..span.a1) {
        let (mut b, mut bv) = (f32::INFINITY, 0u32);
        for (&vi, &(lo, hi)) in vis.iter().zip(ranges) {
            if a < lo || a >= hi {
                continue;
            }
            let offs = &traj.ref_offsets[vi as usize];
            let cell = |k: usize| rows[k][(a as isize + offs[k]) as usize - span.col0];
            let x = (1..rows.len()).fold(cell(0), |x, k| x + cell(k));
            if x < b {
                (b, bv) = (x, vi);
            }
        }
        s.best[a - span.a0] = b;
        s.best_v[a - span.a0] = bv;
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
    interior: impl Fn(&[&[f32]], &[u32], usize, &mut [f32], &mut [u32]),
    chunk: usize,
) -> Partial {
    best_over_velocities_body(rows, span, traj, allowed, s, interior, chunk);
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
    let interior = |r: &[&[f32]], v: &[u32], i, b: &mut [f32], bv: &mut [u32]| {
        x86::interior_avx512(r, v, i, b, bv)
    };
    span_body(rows, span, traj, opts, allowed, s, edges, interior, 32)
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
    let interior = |r: &[&[f32]], v: &[u32], i, b: &mut [f32], bv: &mut [u32]| {
        x86::interior_avx2(r, v, i, b, bv)
    };
    span_body(rows, span, traj, opts, allowed, s, edges, interior, 16)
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
        scalar => span_body(rows, span, traj, opts, allowed, s, edges, interior_scalar, SCALAR_CHUNK),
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
        if QueryMatch::second_is_lower(a, b) {
            b
        } else {
            a
        }
    }

    /// Whether [`QueryMatch::lower`] keeps `b`.
    pub fn second_is_lower(a: QueryMatch, b: QueryMatch) -> bool {
        b.score < a.score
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

    /// Per query, `vb[q]` where [`Matches::lower`] keeps `b`'s result, else `va[q]`: a
    /// value that goes with each result (a lateral shift); an error naming `matches` when
    /// the lengths differ.
    pub fn lower_values<T: Copy>(a: &Matches, b: &Matches, va: &[T], vb: &[T]) -> Result<Vec<T>> {
        let n = a.score.len();
        if b.score.len() != n || va.len() != n || vb.len() != n {
            return Err(Error::shape(
                "matches",
                format!(
                    "results and values of the same {n} queries, got {}, {} and {}",
                    b.score.len(),
                    va.len(),
                    vb.len()
                ),
            ));
        }
        Ok((0..n)
            .map(|q| match QueryMatch::second_is_lower(a.get(q), b.get(q)) {
                true => vb[q],
                false => va[q],
            })
            .collect())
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
        // From 77 references on, every velocity has more anchors than a vector step (16 or
        // 32): the interior kernels run, with the ends anchor by anchor.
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

    /// The best sum per anchor of `span`, velocity by velocity in order (strict `<`), each
    /// sum in row order: the definition the grouped interior kernels must reproduce.
    fn best_sums(
        rows: &[&[f32]],
        span: Span,
        t: &Trajectories,
        allowed: Option<&[bool]>,
    ) -> (Vec<f32>, Vec<u32>) {
        let n = span.a1 - span.a0;
        let (mut best, mut best_v) = (vec![f32::INFINITY; n], vec![0u32; n]);
        for vi in 0..t.velocities.len() {
            if allowed.is_some_and(|a| !a[vi]) {
                continue;
            }
            let Some((lo, hi)) = t.anchor_range(vi, span.n_ref) else {
                continue;
            };
            for a in lo.max(span.a0)..(hi + 1).min(span.a1) {
                let cell =
                    |k: usize| rows[k][(a as isize + t.ref_offsets[vi][k]) as usize - span.col0];
                let x = (1..rows.len()).fold(cell(0), |x, k| x + cell(k));
                if x < best[a - span.a0] {
                    (best[a - span.a0], best_v[a - span.a0]) = (x, vi as u32);
                }
            }
        }
        (best, best_v)
    }

    #[test]
    fn grouped_kernels_keep_the_first_best_velocity_of_every_anchor() {
        // 1 to 11 velocities (groups of four and their remainders, repeated offsets among
        // them), masks that leave a repeat without its first, spans from shards read from
        // rows that start at a shard's first column (col0 > 0), +inf cells (anchors where
        // every sum is +inf keep velocity 0), and lengths around the vector steps (16 and 32
        // anchors) at every level.
        let n_ref = 203;
        let opts = SearchOptions {
            score: Score::Sum,
            exclusion_half: 3,
            floor_cell: 0.0,
            criterion: Criterion::Ratio(0.9),
        };
        let dd: Vec<f32> = crate::testutil::noise(n_ref * 12, 7)
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                // A run of +inf cells in row 2 makes every sum +inf at some anchors.
                if (i / n_ref == 2 && (100..120).contains(&(i % n_ref))) || i % 37 == 0 {
                    f32::INFINITY
                } else {
                    (v % 9) as f32 / 8.0
                }
            })
            .collect();
        for (vmax, vstep) in [
            (1.0, 0.1),
            (1.1, 0.1),
            (1.2, 0.1),
            (1.3, 0.1),
            (1.4, 0.05),
            (2.0, 0.1),
        ] {
            let t = Trajectories::new(Window::Trailing, 6, 1.0, vmax, vstep, 1.0).unwrap();
            let n_v = t.velocities.len();
            let whole: Vec<&[f32]> = (0..6).map(|q| &dd[q * n_ref..(q + 1) * n_ref]).collect();
            let masks: Vec<Option<Vec<bool>>> = vec![
                None,
                Some((0..n_v).map(|v| v % 2 == 1).collect()),
                Some((0..n_v).map(|v| v != 0).collect()),
            ];
            for mask in &masks {
                for (a0, a1) in [
                    (0usize, n_ref),
                    (20, 36),
                    (20, 37),
                    (40, 72),
                    (41, 200),
                    (190, 203),
                ] {
                    // A shard's rows start at the first column its anchors reach.
                    let col0 = a0.saturating_sub(12);
                    let rows: Vec<&[f32]> = whole.iter().map(|r| &r[col0..]).collect();
                    let span = Span {
                        col0,
                        n_ref,
                        a0,
                        a1,
                    };
                    let want = best_sums(&rows, span, &t, mask.as_deref());
                    if a1 - a0 > 100 && mask.is_none() {
                        assert!(want.0.iter().any(|x| x.is_infinite()));
                    }
                    for level in SimdLevel::available() {
                        // A sum score leaves the per-anchor sums in the scratch space.
                        let mut s = Scratch::default();
                        search_span(&rows, span, &t, &opts, mask.as_deref(), level, &mut s, None);
                        assert_eq!(s.best_v, want.1, "{level:?} {n_v} {a0}..{a1}");
                        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        assert_eq!(bits(&s.best), bits(&want.0), "{level:?} {n_v} {a0}..{a1}");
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
