//! Candidate search (`Params::candidates = Some(K)`, `docs/algorithm.md` section 10): a
//! coarse sequence search shortlists `K` anchors per query, and the exact pipeline scores
//! only the trajectories of the anchors near them.
//!
//! Coarse stage, per query `j` (approximate):
//! - coarse templates keep one value per run of [`STRIDE`] template values, the mean of its
//!   first [`AVERAGED`], as uint8 (float32 z-scores quantised like the paper's uint8
//!   templates, `round(16 z) + 128`, first);
//! - their SAD rows (exact integers) are z-scored over the normalisation window of
//!   `r_window` (population std plus one SAD unit, clipped at the traverse's ends);
//! - the coarse score of anchor `a` sums those rows along the one trajectory of the middle
//!   velocity;
//! - the `K` lowest local minima of that score (lowest within [`MARGIN`] anchors on each
//!   side) are kept.
//!
//! Exact stage: the anchors within [`MARGIN`] of a kept one are scored as the exhaustive
//! pipeline scores them (the same SAD, neighbourhood normalisation and trajectories, cell
//! for cell), so a query whose exhaustive best anchor is among them gets the exhaustive
//! match. The second best of the ratio is taken over the scored anchors only.
//!
//! Work per query: one coarse row of `n_ref` cells (`d / STRIDE` values each), and exact
//! cells for about `K (2 MARGIN + 1)` anchors per visited row. Memory besides the
//! templates: the coarse rows of a sequence per thread (`4 (L + 64) n_ref` bytes) and the
//! exact cells of a block of queries.

use std::borrow::Cow;
use std::sync::Mutex;

use crate::alloc::{try_filled, try_zeros};
use crate::differences::{Block, Differences, TemplateDifferences};
use crate::enhance::{normalise_rows, RowSpan, Segment};
use crate::error::{fmt_bytes, Error, Result};
use crate::job::{Job, JobResult, Progress};
use crate::params::Params;
use crate::sad::{sad_u8_into, sad_u8_overlaps_into};
use crate::search::{search_span, Scratch, Span, Trajectories};
use crate::select::{combine, Partial, ShardPart, EMPTY};
use crate::shift::{Grid, Shifts};
use crate::simd::SimdLevel;
use crate::templates::TemplatesRef;
use crate::threads::for_chunks_with;

/// Each run of `STRIDE` template values makes one coarse value (256 of a 64 x 32 template).
pub const STRIDE: usize = 8;
/// Values of each run averaged into its coarse value.
pub const AVERAGED: usize = 4;
/// Anchors scored exactly on each side of a shortlisted one; also the radius of the local
/// minima the shortlist is made of.
pub const MARGIN: usize = 1;
/// Coarse rows computed per SAD call.
const COARSE_ROWS: usize = 32;
/// Queries refined together (their exact cells are shared).
const REFINE_QUERIES: usize = 64;
/// Queries per thread between two progress checks.
const STEP_QUERIES: usize = 1024;

/// Exclusive bound of a coarse SAD: its float32 value is then the exact integer.
const MAX_COARSE_SAD: u64 = 1 << 24;

/// Checks that the coarse z-score is exact for templates of `d` values and `r_window`: a
/// coarse SAD below [`MAX_COARSE_SAD`] and a window's sum of squared SADs below 2^52 (so
/// that its float64 is exact). The coarse length is that of runs within segments of `seg`
/// values ([`coarse_templates`]: `seg = d` without lateral shifts).
pub(crate) fn check_lengths(d: usize, seg: usize, r_window: usize) -> Result<()> {
    let h = r_window / 2;
    // The largest coarse SAD that keeps both bounds, and so the most coarse values.
    let by_squares = (((1u128 << 52) - 1) / (2 * h as u128 + 1)).isqrt();
    let max_dc = (MAX_COARSE_SAD as u128 - 1).min(by_squares) / 255;
    if (d / seg.max(1) * seg.div_ceil(STRIDE)) as u128 > max_dc {
        return Err(Error::invalid(
            "candidates",
            format!(
                "None for templates of {d} values with r_window = {r_window}: the coarse \
                 search's sums are exact for templates of up to {} values at this r_window",
                max_dc * STRIDE as u128
            ),
        ));
    }
    Ok(())
}

/// Coarse templates `[n, ceil(d / STRIDE)]` of templates `[n, d]`: coarse value `g` is the
/// mean of the first [`AVERAGED`] values of the `g`-th run of `STRIDE` (fewer in a short
/// last run), rounded half up; float32 values are quantised to uint8 first by `quantise`
/// (the quantisation of uint8 templates, `Params::quantise`). The mean of a few neighbours keeps more of a template than one sample of
/// each run (docs/shortlists.md measures both). With lateral shifts the runs stay within
/// each grid column of `seg` values (`seg` = the column's length; `d` without shifts), so
/// coarse templates shift by whole coarse columns: `d / seg` columns of `ceil(seg /
/// STRIDE)` values.
pub fn coarse_templates(
    t: TemplatesRef<'_>,
    d: usize,
    seg: usize,
    quantise: impl Fn(f32) -> u8,
) -> Result<(Vec<u8>, usize)> {
    let per_seg = seg.div_ceil(STRIDE);
    let dc = d / seg * per_seg;
    let n = t.len() / d;
    let mut out = try_zeros::<u8>(n * dc, "candidates")?;
    for (i, o) in out.chunks_exact_mut(dc).enumerate() {
        for (g, y) in o.iter_mut().enumerate() {
            let start = i * d + g / per_seg * seg + g % per_seg * STRIDE;
            let end = i * d + (g / per_seg + 1) * seg;
            let (b0, b1) = (start, (start + AVERAGED).min(end));
            let s: u32 = match t {
                TemplatesRef::U8(v) => v[b0..b1].iter().map(|&x| x as u32).sum(),
                TemplatesRef::F32(v) => v[b0..b1].iter().map(|&z| quantise(z) as u32).sum(),
            };
            let c = (b1 - b0) as u32;
            *y = ((2 * s + c) / (2 * c)) as u8;
        }
    }
    Ok((out, dc))
}

/// The lateral shifts of the coarse templates of `shifts`' grid: the same steps over coarse
/// columns of `ceil(col_len / STRIDE)` values.
fn coarse_shifts(shifts: &Shifts) -> Shifts {
    let g = shifts.grid;
    Shifts {
        grid: Grid {
            rows: 1,
            unit: g.col_len().div_ceil(STRIDE),
            ..g
        },
        steps: shifts.steps,
        // One shift compared (`Params::shift_step`): its factor is a constant, and without it
        // every coarse value stays within `check_lengths`' bound.
        penalty: if shifts.only.is_some() {
            0.0
        } else {
            shifts.penalty
        },
        only: shifts.only,
    }
}

/// The coarse data of a job: coarse templates of every reference and of the held queries.
struct Coarse<'a> {
    refs: &'a [u8],
    queries: &'a [u8],
    /// Global index of the first held query.
    q_base: usize,
    /// One past the last held query.
    q_end: usize,
    dc: usize,
    n_ref: usize,
    /// Half-width of the normalisation window.
    h: usize,
    /// Lateral shifts of the coarse templates (`coarse_shifts`).
    shifts: Option<Shifts>,
}

/// One thread's ring of normalised coarse rows: row `r` at slot `r % cap`, rows
/// `next - cap .. next` held.
struct Ring {
    cap: usize,
    z: Vec<f32>,
    next: usize,
    sad: Vec<f32>,
    /// One shift's SADs of a batch (with lateral shifts).
    shifted: Vec<f32>,
    /// Prefix sums of a coarse row and of its squares (`2 (n_ref + 1)`).
    prefix: Vec<u64>,
}

/// Bytes of one thread's coarse buffers for a sequence spanning `span + 1` query rows.
fn ring_bytes(span: usize, n_ref: usize) -> u128 {
    let n = n_ref as u128;
    // The ring and two batches of SAD rows, the score, the two prefix sums.
    4 * (span + 3 * COARSE_ROWS) as u128 * n + 4 * n + 16 * (n + 1)
}

impl Ring {
    fn new(span: usize, n_ref: usize) -> Result<Self> {
        let cap = span + COARSE_ROWS;
        Ok(Ring {
            cap,
            z: try_zeros(cap * n_ref, "max_memory")?,
            next: 0,
            sad: try_zeros(COARSE_ROWS * n_ref, "max_memory")?,
            shifted: Vec::new(),
            prefix: try_zeros(2 * (n_ref + 1), "max_memory")?,
        })
    }

    /// Makes rows `r0 ..= r1` available (computing them in batches from `next`).
    fn ensure(&mut self, c: &Coarse<'_>, r0: usize, r1: usize, level: SimdLevel) -> Result<()> {
        if r0 < c.q_base || r1 >= c.q_end {
            return Err(Error::shape(
                "query",
                format!(
                    "the templates of queries {r0}..={r1}, got {}..{}",
                    c.q_base, c.q_end
                ),
            ));
        }
        if r0 + self.cap <= self.next || r0 > self.next {
            // A jump (the first query of a chunk): start again at r0.
            self.next = r0;
        }
        let n = c.n_ref;
        while self.next <= r1 {
            let b0 = self.next;
            let b1 = (b0 + COARSE_ROWS).min(c.q_end);
            let rows = &c.queries[(b0 - c.q_base) * c.dc..(b1 - c.q_base) * c.dc];
            let sad = &mut self.sad[..(b1 - b0) * n];
            match &c.shifts {
                None => sad_u8_into(rows, c.refs, c.dc, 1.0, level, 1, sad)?,
                Some(shifts) => {
                    if self.shifted.is_empty() {
                        self.shifted = try_zeros(COARSE_ROWS * n, "max_memory")?;
                    }
                    let tmp = &mut self.shifted[..(b1 - b0) * n];
                    shifted_sad(rows, c.refs, c.dc, shifts, sad, tmp, level)?;
                }
            }
            for (r, x) in (b0..b1).zip(sad.chunks_exact(n)) {
                let slot = r % self.cap;
                let z = &mut self.z[slot * n..(slot + 1) * n];
                z_score(x, c.h, &mut self.prefix, z, level);
            }
            self.next = b1;
        }
        Ok(())
    }

    fn row(&self, r: usize, n_ref: usize) -> &[f32] {
        let slot = r % self.cap;
        &self.z[slot * n_ref..(slot + 1) * n_ref]
    }
}

/// The coarse SADs of `rows` against `refs` under `shifts`: per cell the lowest over the
/// shifts of the overlap's SAD scaled to the whole template's length and by the shift's
/// penalty factor, rounded to an integer (`round(SAD dc / len (1 + penalty |s|))`; a cell
/// above `255 dc` is never the lowest, the unshifted one is at most that, so the bounds of
/// [`check_lengths`] hold).
fn shifted_sad(
    rows: &[u8],
    refs: &[u8],
    dc: usize,
    shifts: &Shifts,
    out: &mut [f32],
    tmp: &mut [f32],
    level: SimdLevel,
) -> Result<()> {
    for (i, (s, o)) in shifts.overlaps().enumerate() {
        sad_u8_overlaps_into(rows, refs, dc, &[(o, 1.0)], level, 1, tmp)?;
        let scale = dc as f64 / o.len as f64 * shifts.factor(s);
        for (x, &v) in out.iter_mut().zip(tmp.iter()) {
            let v = (v as f64 * scale).round() as f32;
            if i == 0 || v < *x {
                *x = v;
            }
        }
    }
    Ok(())
}

/// `z[a] = (x[a] - mean) / (std + 1)` over the window `a - h ..= a + h` clipped to the row,
/// for a row of integer SADs that [`check_lengths`] bounds. The window sums are exact (integer
/// prefix sums); mean and variance in float64; the square root and the quotient in float32.
/// At the caller's instruction set.
fn z_score(x: &[f32], h: usize, prefix: &mut [u64], z: &mut [f32], level: SimdLevel) {
    crate::simd::dispatch!(level,
        avx512 => z_avx512(x, h, prefix, z),
        avx2 => z_avx2(x, h, prefix, z),
        scalar => z_body(x, h, prefix, z),
    )
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn z_avx512(x: &[f32], h: usize, prefix: &mut [u64], z: &mut [f32]) {
    z_body(x, h, prefix, z)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn z_avx2(x: &[f32], h: usize, prefix: &mut [u64], z: &mut [f32]) {
    z_body(x, h, prefix, z)
}

/// The exact float64 of an integer below 2^52 (the classic bias trick: it vectorises on
/// every level, where a 64-bit integer conversion needs AVX-512DQ).
#[inline(always)]
fn exact_f64(v: u64) -> f64 {
    const BIAS: u64 = 0x4330_0000_0000_0000; // 2^52 as float64
    f64::from_bits(v | BIAS) - f64::from_bits(BIAS)
}

#[inline(always)]
fn z_body(x: &[f32], h: usize, prefix: &mut [u64], z: &mut [f32]) {
    let n = x.len();
    let (p1, p2) = prefix.split_at_mut(n + 1);
    debug_assert!(x
        .iter()
        .all(|&v| (0.0..MAX_COARSE_SAD as f32).contains(&v) && v.fract() == 0.0));
    // The SADs as integers, sixteen lanes a vector (the saturating `as` would be scalar).
    // SAFETY: every value is an integer SAD in 0 .. MAX_COARSE_SAD (`check_lengths`), which
    // u32 represents exactly.
    for (o, &v) in p2[1..].iter_mut().zip(x) {
        *o = unsafe { v.to_int_unchecked::<u32>() } as u64;
    }
    // Prefix sums, serial but in integers (one-cycle adds). They wrap, and a window's
    // difference is exact: it is below 2^52 (`check_lengths`).
    let (mut c1, mut c2) = (0u64, 0u64);
    p1[0] = 0;
    p2[0] = 0;
    for (q1, q2) in p1[1..].iter_mut().zip(p2[1..].iter_mut()) {
        let v = *q2;
        c1 = c1.wrapping_add(v);
        c2 = c2.wrapping_add(v * v);
        *q1 = c1;
        *q2 = c2;
    }
    let window = |lo: usize, hi: usize| {
        (
            exact_f64(p1[hi].wrapping_sub(p1[lo])),
            exact_f64(p2[hi].wrapping_sub(p2[lo])),
        )
    };
    // The ends, where the window is clipped.
    let (i0, i1) = (h.min(n), n.saturating_sub(h).max(h.min(n)));
    for a in (0..i0).chain(i1..n) {
        let (lo, hi) = (a.saturating_sub(h), (a + h + 1).min(n));
        let (v1, v2) = window(lo, hi);
        let w = (hi - lo) as f64;
        let mean = v1 / w;
        z[a] = z_of(x[a], mean, v2 / w - mean * mean);
    }
    // The interior, whole windows: vectorised by the compiler. There is none when a window
    // is wider than the references (`2 h + 1 > n`): the ends above covered every anchor.
    if i1 <= i0 {
        return;
    }
    let inv = 1.0 / (2 * h + 1) as f64;
    let (lo1, hi1) = (&p1[i0 - h..i1 - h], &p1[i0 + h + 1..i1 + h + 1]);
    let (lo2, hi2) = (&p2[i0 - h..i1 - h], &p2[i0 + h + 1..i1 + h + 1]);
    for (i, zv) in z[i0..i1].iter_mut().enumerate() {
        let v1 = exact_f64(hi1[i].wrapping_sub(lo1[i]));
        let v2 = exact_f64(hi2[i].wrapping_sub(lo2[i]));
        let mean = v1 * inv;
        *zv = z_of(x[i0 + i], mean, v2 * inv - mean * mean);
    }
}

/// `(x - mean) / (sqrt(max(var, 0)) + 1)`: the square root and the quotient in float32,
/// sixteen lanes a vector (in float64 they were most of the z-score's time).
#[inline(always)]
fn z_of(x: f32, mean: f64, var: f64) -> f32 {
    let var = if var > 0.0 { var } else { 0.0 };
    ((x as f64 - mean) as f32) / ((var as f32).sqrt() + 1.0)
}

/// `out[a] = rows[0][a] + rows[1][a] + ...` (in row order), at the caller's instruction
/// set: the coarse score, sixty-four anchors at a time in registers over all the rows.
fn coarse_sum(rows: &[&[f32]], out: &mut [f32], level: SimdLevel) {
    crate::simd::dispatch!(level,
        avx512 => coarse_sum_avx512(rows, out),
        avx2 => coarse_sum_avx2(rows, out),
        scalar => coarse_sum_body(rows, out),
    )
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn coarse_sum_avx512(rows: &[&[f32]], out: &mut [f32]) {
    coarse_sum_body(rows, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn coarse_sum_avx2(rows: &[&[f32]], out: &mut [f32]) {
    coarse_sum_body(rows, out)
}

#[inline(always)]
fn coarse_sum_body(rows: &[&[f32]], out: &mut [f32]) {
    const LANES: usize = 64;
    let n = out.len();
    let Some((first, rest)) = rows.split_first() else {
        out.fill(0.0);
        return;
    };
    let mut a0 = 0;
    while a0 + LANES <= n {
        let mut acc = [0f32; LANES];
        acc.copy_from_slice(&first[a0..a0 + LANES]);
        for r in rest {
            for (x, &y) in acc.iter_mut().zip(&r[a0..a0 + LANES]) {
                *x += y;
            }
        }
        out[a0..a0 + LANES].copy_from_slice(&acc);
        a0 += LANES;
    }
    for a in a0..n {
        let mut x = first[a];
        for r in rest {
            x += r[a];
        }
        out[a] = x;
    }
}

/// The `k` lowest local minima of `score[lo ..= hi]` (lowest within `MARGIN` on each side:
/// `<=` the left neighbours, `<` the right ones), as anchor intervals `[b - MARGIN,
/// b + MARGIN]` clipped to `0 .. n_ref`, merged and sorted.
fn shortlist(score: &[f32], lo: usize, hi: usize, k: usize, out: &mut Vec<(usize, usize)>) {
    let mut top: Vec<(f32, usize)> = Vec::with_capacity(k + 1);
    let mut thr = f32::INFINITY;
    let is_min = |a: usize| {
        let s = score[a];
        (a.saturating_sub(MARGIN).max(lo)..a).all(|b| s <= score[b])
            && (a + 1..=(a + MARGIN).min(hi)).all(|b| s < score[b])
    };
    let mut a = lo;
    while a <= hi {
        let end = (a + 16).min(hi + 1);
        // Sixteen at a time: most chunks hold nothing below the threshold.
        let m = score[a..end].iter().fold(f32::INFINITY, |m, &x| m.min(x));
        if m < thr {
            for (b, &sb) in score.iter().enumerate().take(end).skip(a) {
                if sb < thr && is_min(b) {
                    let at = top.partition_point(|&(s, _)| s <= sb);
                    top.insert(at, (sb, b));
                    top.truncate(k);
                    if top.len() == k {
                        thr = top[k - 1].0;
                    }
                }
            }
        }
        a = end;
    }
    out.clear();
    let n_ref = score.len();
    let mut picks: Vec<usize> = top.iter().map(|&(_, b)| b).collect();
    picks.sort_unstable();
    for b in picks {
        let (a0, a1) = (b.saturating_sub(MARGIN), (b + MARGIN + 1).min(n_ref));
        match out.last_mut() {
            Some(last) if a0 <= last.1 => last.1 = last.1.max(a1),
            _ => out.push((a0, a1)),
        }
    }
}

/// The lowest and highest reference offset of any trajectory.
fn offset_range(traj: &Trajectories) -> (isize, isize) {
    let offs = traj.ref_offsets.iter().flatten().copied();
    offs.fold((0, 0), |(a, b), o| (a.min(o), b.max(o)))
}

/// The normalised columns the anchors `a0 .. a1` reach in every row of their sequences.
fn reach(a0: usize, a1: usize, (lo, hi): (isize, isize), n_ref: usize) -> (usize, usize) {
    let n0 = (a0 as isize + lo).max(0) as usize;
    let n1 = ((a1 as isize + hi).min(n_ref as isize)).max(n0 as isize) as usize;
    (n0, n1)
}

/// Query rows per group of exact cells: a group's rows share their columns, so that the SAD
/// runs on the multi-row register tiles (a column that some rows of a group do not need is
/// computed for them too).
const GROUP_ROWS: usize = 8;

/// Normalised exact cells: segment `i` of group `segs[i].0` holds the rows `.1 .. .2` (the
/// group's rows within the held queries), columns `.3 .. .4`, row-major from `.5`.
#[derive(Default)]
struct Cells {
    segs: Vec<(usize, usize, usize, usize, usize, usize)>,
    values: Vec<f32>,
}

impl Cells {
    /// Columns `n0 .. n1` of row `r` (a segment holds them by construction).
    fn slice(&self, r: usize, n0: usize, n1: usize) -> Result<&[f32]> {
        let g = r / GROUP_ROWS;
        let i = self.segs.partition_point(|s| (s.0, s.3) <= (g, n0));
        match i.checked_sub(1).map(|i| self.segs[i]) {
            Some((sg, r0, r1, s0, s1, off)) if sg == g && (r0..r1).contains(&r) && s1 >= n1 => {
                let at = off + (r - r0) * (s1 - s0) + n0 - s0;
                Ok(&self.values[at..at + n1 - n0])
            }
            _ => Err(Error::invalid(
                "candidates",
                format!("cells of row {r}, columns {n0}..{n1}, to have been computed"),
            )),
        }
    }
}

/// A query of a refined block: its trajectories (`None` without a sequence) and its
/// anchor intervals.
struct Candidates<'a> {
    j: usize,
    traj: Option<Cow<'a, Trajectories>>,
    intervals: Vec<(usize, usize)>,
}

/// Computes the exact normalised cells that `block` (queries and their anchor intervals)
/// needs: per group of [`GROUP_ROWS`] rows, the union of the columns its queries reach,
/// with their windows.
fn exact_cells(
    src: &TemplateDifferences<'_>,
    params: &Params,
    block: &[Candidates<'_>],
    level: SimdLevel,
    cells: &mut Cells,
) -> Result<()> {
    let n_ref = src.n_ref;
    let offs = offset_range(&params.trajectories);
    let mut needs: Vec<(usize, usize, usize)> = Vec::new();
    for q in block {
        let Some(tj) = &q.traj else {
            continue;
        };
        for &(a0, a1) in &q.intervals {
            let (n0, n1) = reach(a0, a1, offs, n_ref);
            if n0 < n1 {
                needs.extend(tj.query_offsets.iter().map(|&t| {
                    let r = (q.j as isize + t) as usize;
                    (r / GROUP_ROWS, n0, n1)
                }));
            }
        }
    }
    needs.sort_unstable();
    // Segments of a group closer than two windows share their raw columns: merged.
    let gap = 2 * (params.r_window / 2);
    let mut segs: Vec<(usize, usize, usize)> = Vec::new();
    for (g, n0, n1) in needs {
        match segs.last_mut() {
            Some(s) if s.0 == g && n0 <= s.2 + gap => s.2 = s.2.max(n1),
            _ => segs.push((g, n0, n1)),
        }
    }
    cells.segs.clear();
    cells.values.clear();
    // The rows a group can fill: the held queries of the traverse.
    let held = (src.q_offset, src.q_offset + src.queries.len() / src.d);
    let mut raw = Vec::new();
    for (g, n0, n1) in segs {
        let r0 = (g * GROUP_ROWS).max(held.0);
        let r1 = ((g + 1) * GROUP_ROWS).min(held.1).min(src.n_query);
        let (c0, c1) = Segment::needs(n0, n1, params.r_window, n_ref);
        let w = c1 - c0;
        raw.clear();
        raw.resize((r1 - r0) * w, 0.0);
        src.fill(
            Block {
                q0: r0,
                q1: r1,
                c0,
                c1,
            },
            &mut raw,
            level,
            1,
        )?;
        let span = RowSpan {
            w,
            c0,
            n_ref,
            n0,
            n_out: n1 - n0,
        };
        normalise_rows(
            &mut raw,
            span,
            params.r_window,
            params.enhance,
            None,
            level,
            1,
        );
        cells.segs.push((g, r0, r1, n0, n1, cells.values.len()));
        for row in raw.chunks_exact(w) {
            cells.values.extend_from_slice(&row[..n1 - n0]);
        }
    }
    Ok(())
}

/// Scores the anchor intervals of each query of `block` exactly into `out` (one partial
/// per query, [`EMPTY`] without a sequence or a candidate).
fn refine(
    src: &TemplateDifferences<'_>,
    params: &Params,
    block: &[Candidates<'_>],
    level: SimdLevel,
    cells: &mut Cells,
    out: &mut [Partial],
) -> Result<()> {
    exact_cells(src, params, block, level, cells)?;
    let n_ref = src.n_ref;
    let offs = offset_range(&params.trajectories);
    let e = params.search.exclusion_half;
    let mut s = Scratch::default();
    let mut edges: Vec<f32> = Vec::new();
    let mut partials: Vec<(usize, usize, Partial)> = Vec::new();
    let mut rows: Vec<&[f32]> = Vec::new();
    for (q, o) in block.iter().zip(out.iter_mut()) {
        *o = EMPTY;
        let Some(tj) = &q.traj else {
            continue;
        };
        let (j, ivs) = (q.j, &q.intervals);
        edges.clear();
        edges.resize(2 * e * ivs.len(), 0.0);
        partials.clear();
        for (i, &(a0, a1)) in ivs.iter().enumerate() {
            let (n0, n1) = reach(a0, a1, offs, n_ref);
            if n0 >= n1 {
                continue;
            }
            rows.clear();
            for &t in &tj.query_offsets {
                rows.push(cells.slice((j as isize + t) as usize, n0, n1)?);
            }
            let span = Span {
                col0: n0,
                n_ref,
                a0,
                a1,
            };
            let eb = &mut edges[2 * e * i..2 * e * (i + 1)];
            let p = search_span(
                &rows,
                span,
                tj,
                &params.search,
                None,
                level,
                &mut s,
                Some(eb),
            );
            partials.push((i, a1, p));
        }
        let parts: Vec<ShardPart<'_>> = partials
            .iter()
            .map(|&(i, a1, partial)| ShardPart {
                a0: ivs[i].0,
                a1,
                partial,
                edges: &edges[2 * e * i..2 * e * (i + 1)],
            })
            .collect();
        if let Some(p) = combine(&parts, e) {
            *o = p;
        }
    }
    Ok(())
}

/// One thread's buffers, kept from one step to the next.
struct Worker {
    ring: Ring,
    score: Vec<f32>,
    cells: Cells,
}

impl Worker {
    fn new(params: &Params, n_ref: usize) -> Result<Self> {
        let t = &params.trajectories.query_offsets;
        let (tmin, tmax) = (*t.iter().min().unwrap_or(&0), *t.iter().max().unwrap_or(&0));
        Ok(Worker {
            ring: Ring::new((tmax - tmin) as usize, n_ref)?,
            score: try_filled(n_ref, f32::INFINITY, "max_memory")?,
            cells: Cells::default(),
        })
    }
}

/// One thread's share of a step: coarse rows, shortlists and exact scores of the queries
/// `q0 .. q0 + out.len()`.
#[allow(clippy::too_many_arguments)] // one chunk's inputs and output, where it runs
fn run_chunk(
    src: &TemplateDifferences<'_>,
    c: &Coarse<'_>,
    params: &Params,
    k: usize,
    q0: usize,
    out: &mut [Partial],
    w: &mut Worker,
    level: SimdLevel,
) -> Result<()> {
    let traj = &params.trajectories;
    let vc = traj.velocities.len() / 2;
    let (ring, score, cells) = (&mut w.ring, &mut w.score, &mut w.cells);
    let mut block: Vec<Candidates<'_>> = Vec::with_capacity(REFINE_QUERIES);
    for (b, chunk) in out.chunks_mut(REFINE_QUERIES).enumerate() {
        block.clear();
        for i in 0..chunk.len() {
            let j = q0 + b * REFINE_QUERIES + i;
            let tj = traj.for_query(j, src.n_query);
            let mut ivs = Vec::new();
            if k >= c.n_ref {
                // As many candidates as references: every anchor, the exhaustive search.
                ivs.push((0, c.n_ref));
            } else if let Some(tj) = &tj {
                if let Some((lo, hi)) = tj.anchor_range(vc, c.n_ref) {
                    let q = &tj.query_offsets;
                    let first = (j as isize + q.iter().min().unwrap_or(&0)) as usize;
                    let last = (j as isize + q.iter().max().unwrap_or(&0)) as usize;
                    ring.ensure(c, first, last, level)?;
                    let o = &tj.ref_offsets[vc];
                    let rows: Vec<&[f32]> = (tj.query_offsets.iter().zip(o))
                        .map(|(&tk, &ok)| {
                            let z = ring.row((j as isize + tk) as usize, c.n_ref);
                            &z[(lo as isize + ok) as usize..=(hi as isize + ok) as usize]
                        })
                        .collect();
                    coarse_sum(&rows, &mut score[lo..=hi], level);
                    shortlist(score, lo, hi, k, &mut ivs);
                }
            }
            block.push(Candidates {
                j,
                traj: tj,
                intervals: ivs,
            });
        }
        refine(src, params, &block, level, cells, chunk)?;
    }
    Ok(())
}

/// Runs a job in candidate mode (see the module documentation): every query of the job
/// over the whole map; `job.a0 .. job.a1` must be `0 .. n_ref`. The partials are final
/// (their `second` is over every scored anchor; no edges).
pub fn run_job(
    src: &dyn Differences,
    params: &Params,
    k: usize,
    job: &Job,
    level: SimdLevel,
    n_threads: usize,
    progress: Progress<'_>,
) -> Result<JobResult> {
    let Some(t) = src.templates() else {
        return Err(Error::invalid(
            "candidates",
            "None for differences that are not SAD of templates (a matrix or descriptors)",
        ));
    };
    let n_ref = t.n_ref;
    let held_r = t.refs.len() / t.d;
    if (job.a0, job.a1) != (0, n_ref) || t.r_offset != 0 || held_r != n_ref {
        return Err(Error::invalid(
            "candidates",
            "None for a job over a shard of the map (candidate search needs the whole map: \
             shards = 1)",
        ));
    }
    let traj = &params.trajectories;
    let span = {
        let q = &traj.query_offsets;
        (q.iter().max().unwrap_or(&0) - q.iter().min().unwrap_or(&0)) as usize
    };
    let need = n_threads as u128 * ring_bytes(span, n_ref);
    if (job.budget as u128) < need {
        return Err(Error::invalid(
            "max_memory",
            format!(
                "at least {need} bytes ({}) for the coarse rows of {n_threads} thread(s) \
                 over {n_ref} references, got {} bytes",
                fmt_bytes(need),
                job.budget
            ),
        ));
    }
    // With shifts the coarse runs stay within the grid's columns: the coarse length
    // checked is theirs.
    let seg = t.shifts.map_or(t.d, |(s, _)| s.grid.col_len());
    check_lengths(t.d, seg, params.r_window)?;
    let quantise = |v: f32| params.quantise(v);
    let (refs_c, dc) = coarse_templates(t.refs, t.d, seg, quantise)?;
    let (queries_c, _) = coarse_templates(t.queries, t.d, seg, quantise)?;
    let coarse = Coarse {
        refs: &refs_c,
        queries: &queries_c,
        q_base: t.q_offset,
        q_end: t.q_offset + t.queries.len() / t.d,
        dc,
        n_ref,
        h: params.r_window / 2,
        shifts: t.shifts.map(|(s, _)| coarse_shifts(&s)),
    };
    let mut clamped = params.clone();
    clamped.search.exclusion_half = params.search.exclusion_half.min(n_ref);
    let params = &clamped;
    let n = job.q1 - job.q0;
    let mut partials = try_filled(n, EMPTY, "query")?;
    let step = STEP_QUERIES * n_threads;
    let mut workers = Vec::with_capacity(n_threads.min(n));
    for _ in 0..n_threads.min(n) {
        workers.push(Worker::new(params, n_ref)?);
    }
    for s0 in (0..n).step_by(step) {
        let s1 = (s0 + step).min(n);
        let failed: Mutex<Option<Error>> = Mutex::new(None);
        for_chunks_with(&mut partials[s0..s1], &mut workers, |first, out, w| {
            let q0 = job.q0 + s0 + first;
            if let Err(e) = run_chunk(&t, &coarse, params, k, q0, out, w, level) {
                *failed.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
            }
        });
        if let Some(e) = failed.into_inner().unwrap_or_else(|p| p.into_inner()) {
            return Err(e);
        }
        progress(s1, n)?;
    }
    Ok(JobResult {
        partials,
        edges: Vec::new(),
    })
}
