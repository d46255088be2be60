//! The blocked pipeline: memory bounded by a budget, whatever the traverse lengths.
//!
//! Queries are processed in blocks. Per block: the raw difference rows of the block's
//! queries and of the halo rows their sequences reach (`crate::search::Trajectories`
//! query offsets), for the reference columns the job needs; the neighbourhood
//! normalisation of those rows; the search of the block's queries. Only per-query results
//! are kept. A job may also cover one shard of anchors `a0 .. a1` of the reference axis:
//! it then needs the reference columns its trajectories reach plus the normalisation
//! window on each side, and returns partials that `crate::select::merge` combines exactly.
//!
//! Every cell is computed from its own inputs only (SAD of one pair, one normalisation
//! window, one trajectory), so the results do not depend on the block size or the shards.
//! Working set (bytes): `4 (B + H) W + T (4 W + 8 A)` for `B` queries per block, `H` halo
//! rows, `W` raw columns, `T` threads and `A` anchors; see `docs/algorithm.md`.

use crate::across::{self, Rows};
use crate::alloc::{cells, try_filled, try_zeros};
use crate::differences::{Block, Differences, TemplateDifferences};
use crate::enhance::{finite_min, normalise_rows, shift_by_min, RowSpan, Segment};
use crate::error::{fmt_bytes, Error, Result};
use crate::job::{Job, JobResult, Progress};
use crate::params::Params;
use crate::search::{search_span, Matches, Scratch, Span};
use crate::select::EMPTY;
use crate::simd::SimdLevel;
use crate::stages::items_per_step;
use crate::templates::{Templates, TemplatesRef};
use crate::threads::{for_row_chunks, for_split_chunks};

/// The geometry of a job.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Normalised columns `n0 .. n1` the job's anchors reach.
    pub n0: usize,
    /// One past the last.
    pub n1: usize,
    /// Raw columns `c0 .. c1` their windows need.
    pub c0: usize,
    /// One past the last.
    pub c1: usize,
    /// Halo rows before a block (`-min t_k`).
    pub before: usize,
    /// Halo rows after a block (`max t_k`).
    pub after: usize,
    /// Reported queries per block.
    pub block: usize,
    /// Rows on each side of the searched ones that the normalisation across queries reads
    /// (`q_window / 2`; 0 when it is off).
    pub across: usize,
}

/// Bytes of the working set for `block` queries per block: the filled rows, with the
/// normalisation across queries a second buffer of the searched rows, and per thread.
fn working_set(l: &Layout, block: usize, anchors: usize, n_threads: usize) -> u128 {
    let w = (l.c1 - l.c0) as u128;
    let searched = (block + l.before + l.after) as u128;
    let second = if l.across > 0 { searched } else { 0 };
    4 * (searched + 2 * l.across as u128 + second) * w
        + n_threads as u128 * (4 * w + 8 * anchors as u128)
}

/// Plans the blocks of `job` for a traverse of `n_ref` x `n_query` (checks the job).
pub fn layout(
    job: &Job,
    n_ref: usize,
    n_query: usize,
    params: &Params,
    n_threads: usize,
) -> Result<Layout> {
    if !(job.q0 < job.q1 && job.q1 <= n_query) {
        return Err(Error::invalid(
            "queries",
            format!(
                "a non-empty range within 0..{n_query}, got {}..{}",
                job.q0, job.q1
            ),
        ));
    }
    if !(job.a0 < job.a1 && job.a1 <= n_ref) {
        return Err(Error::invalid(
            "anchors",
            format!(
                "a non-empty range within 0..{n_ref}, got {}..{}",
                job.a0, job.a1
            ),
        ));
    }
    let traj = &params.trajectories;
    let offs = traj.ref_offsets.iter().flatten().copied();
    // The reported reference too (OpenSeqSLAM's window reports start + ds / 2): its cell's
    // lateral shift is read from the held templates.
    let (lo, hi) = offs.fold((0isize, traj.report_offset as isize), |(a, b), o| {
        (a.min(o), b.max(o))
    });
    let clamp = |x: isize| x.clamp(0, n_ref as isize) as usize;
    let n0 = clamp(job.a0 as isize + lo).min(job.a0);
    let n1 = clamp(job.a1 as isize + hi).max(job.a1);
    let (c0, c1) = Segment::needs(n0, n1, params.r_window, n_ref);
    let t = &traj.query_offsets;
    let before = (-t.iter().copied().min().unwrap_or(0)).max(0) as usize;
    let after = t.iter().copied().max().unwrap_or(0).max(0) as usize;
    let mut l = Layout {
        n0,
        n1,
        c0,
        c1,
        before,
        after,
        block: 1,
        across: params.q_window / 2,
    };
    let anchors = job.a1 - job.a0;
    let least = working_set(&l, 1, anchors, n_threads);
    if (job.budget as u128) < least {
        return Err(Error::invalid(
            "max_memory",
            format!(
                "at least {least} bytes ({}) for one query and its {} halo rows of {} \
                 reference columns, got {} bytes",
                fmt_bytes(least),
                before + after + 2 * l.across,
                c1 - c0,
                job.budget
            ),
        ));
    }
    let per_row = if l.across > 0 { 8 } else { 4 } * (c1 - c0) as u128;
    let fit = (job.budget as u128 - least) / per_row + 1;
    l.block = fit.min((job.q1 - job.q0) as u128) as usize;
    Ok(l)
}

/// Rows of a fill per step between two interruption checks, for `values` compared per row
/// (at least 16, so that the kernels keep their register tiles full). A compared value costs
/// about an eighth of a step unit: the SAD kernels compare a vector of them per instruction.
fn fill_step(values: usize) -> usize {
    items_per_step(values / 8, 16)
}

/// Fills rows `r0 .. r1` of `buf` with normalised differences: raw columns `c0 .. c1` are
/// read, and each row then holds its normalised columns `n0 .. n1` from its start (row
/// stride `c1 - c0`), shifted by `shift`. `raw_copy` receives the raw rows first.
/// `check` is called between steps (an error from it stops the fill).
#[allow(clippy::too_many_arguments)] // the job's source, rows and geometry, the output, where it runs
fn normalised_rows(
    src: &dyn Differences,
    params: &Params,
    l: &Layout,
    (r0, r1): (usize, usize),
    buf: &mut [f32],
    shift: Option<f32>,
    mut raw_copy: Option<&mut [f32]>,
    level: SimdLevel,
    n_threads: usize,
    check: &mut dyn FnMut() -> Result<()>,
) -> Result<()> {
    let w = l.c1 - l.c0;
    // The fill compares `cost` values per cell; the normalisation reads a window per cell.
    let window = (params.r_window / 2 * 2 + 1).min(src.n_ref());
    let step = fill_step(w * src.cost()).min(items_per_step(w * window, 16));
    let span = RowSpan {
        w,
        c0: l.c0,
        n_ref: src.n_ref(),
        n0: l.n0,
        n_out: l.n1 - l.n0,
    };
    for s0 in (r0..r1).step_by(step) {
        let s1 = (s0 + step).min(r1);
        let rows = &mut buf[(s0 - r0) * w..(s1 - r0) * w];
        let block = Block {
            q0: s0,
            q1: s1,
            c0: l.c0,
            c1: l.c1,
        };
        src.fill(block, rows, level, n_threads)?;
        if let Some(dst) = raw_copy.as_deref_mut() {
            dst[(s0 - r0) * w..(s1 - r0) * w].copy_from_slice(rows);
        }
        normalise_rows(
            rows,
            span,
            params.r_window,
            params.enhance,
            shift,
            level,
            n_threads,
        );
        check()?;
    }
    Ok(())
}

/// The whole raw matrix of `src`, query-major `[n_query, n_ref]`, filled in steps with
/// `progress(done queries, n_query)` between them (an error from it stops the fill).
pub fn raw_matrix(
    src: &dyn Differences,
    level: SimdLevel,
    n_threads: usize,
    progress: Progress<'_>,
) -> Result<Vec<f32>> {
    let (n_ref, n_query) = (src.n_ref(), src.n_query());
    let mut out = try_zeros(cells(n_query, n_ref, "reference")?, "reference")?;
    let step = fill_step(n_ref * src.cost());
    for q0 in (0..n_query).step_by(step) {
        let q1 = (q0 + step).min(n_query);
        let block = Block {
            q0,
            q1,
            c0: 0,
            c1: n_ref,
        };
        src.fill(block, &mut out[q0 * n_ref..q1 * n_ref], level, n_threads)?;
        progress(q1, n_query)?;
    }
    Ok(out)
}

/// Kept matrices need every cell: refused with the candidate search.
fn check_keep(params: &Params, keep: bool) -> Result<()> {
    if keep && params.candidates.is_some() {
        return Err(Error::invalid(
            "keep_matrices",
            "False with candidates (only the cells near the candidates are computed)",
        ));
    }
    Ok(())
}

fn check_source(src: &dyn Differences, params: &Params) -> Result<()> {
    params.validate()?;
    params.trajectories.check_fits(src.n_ref(), src.n_query())
}

/// The smallest finite normalised cell (before any shift) of the job's queries `q0 .. q1`
/// and anchor columns `a0 .. a1`: one job's share of OpenSeqSLAM's global minimum.
pub fn normalised_min(
    src: &dyn Differences,
    params: &Params,
    job: &Job,
    level: SimdLevel,
    n_threads: usize,
    progress: Progress<'_>,
) -> Result<f32> {
    params.check_one_front_end("normalised_min")?;
    check_source(src, params)?;
    let mut l = layout(job, src.n_ref(), src.n_query(), params, n_threads)?;
    // Only the job's own rows: no halo.
    l.block += l.before + l.after;
    (l.before, l.after) = (0, 0);
    l.block = l.block.min(job.q1 - job.q0);
    let w = l.c1 - l.c0;
    let mut buf = try_zeros(l.block * w, "max_memory")?;
    let mut min = f32::INFINITY;
    for b0 in (job.q0..job.q1).step_by(l.block) {
        let b1 = (b0 + l.block).min(job.q1);
        normalised_rows(
            src,
            params,
            &l,
            (b0, b1),
            &mut buf,
            None,
            None,
            level,
            n_threads,
            &mut || progress(b0 - job.q0, job.q1 - job.q0),
        )?;
        for row in buf[..(b1 - b0) * w].chunks(w) {
            min = min.min(finite_min(&row[job.a0 - l.n0..job.a1 - l.n0]));
        }
        progress(b1 - job.q0, job.q1 - job.q0)?;
    }
    Ok(min)
}

/// The full matrices `[n_query, n_ref]` (query-major) a whole-traverse job may fill.
#[derive(Debug)]
pub struct Kept<'a> {
    /// Raw differences.
    pub raw: &'a mut [f32],
    /// Normalised (and shifted) differences.
    pub normalised: &'a mut [f32],
}

/// OpenSeqSLAM's global shift of the normalised cells, as a job applies it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shift {
    /// No shift (the paper's normalisation, or no finite cell anywhere).
    Off,
    /// Subtract this global minimum (from [`normalised_min`] over every job).
    By(f32),
    /// The job covers both whole traverses in one block: subtract that block's own
    /// minimum (the global one, without a second pass).
    Own,
}

/// Runs one job: blocks of queries, each normalised and searched over the job's anchors.
/// `shift` says how OpenSeqSLAM's global minimum is applied;
/// `edges` asks for the edge scores a merge of several shards needs; `kept` (a job over all
/// queries and all anchors only) receives the matrices.
#[allow(clippy::too_many_arguments)] // a job, how it shifts and what it returns, where it runs
pub fn run_job(
    src: &dyn Differences,
    params: &Params,
    job: &Job,
    shift: Shift,
    edges: bool,
    mut kept: Option<Kept<'_>>,
    level: SimdLevel,
    n_threads: usize,
    progress: Progress<'_>,
) -> Result<JobResult> {
    params.check_one_front_end("run_job")?;
    check_source(src, params)?;
    if let Some(k) = params.candidates {
        check_keep(params, kept.is_some())?;
        return crate::candidates::run_job(src, params, k, job, level, n_threads, progress);
    }
    let (n_ref, n_query) = (src.n_ref(), src.n_query());
    let mut l = layout(job, n_ref, n_query, params, n_threads)?;
    if kept.is_some() {
        if (job.q0, job.q1, job.a0, job.a1) != (0, n_query, 0, n_ref) {
            return Err(Error::invalid(
                "keep_matrices",
                "a run over the whole traverses",
            ));
        }
        // Every column is kept: normalise the whole row.
        (l.n0, l.n1, l.c0, l.c1) = (0, n_ref, 0, n_ref);
    }
    if shift == Shift::Own && !(l.block >= n_query && (job.a0, job.a1) == (0, n_ref)) {
        return Err(Error::invalid(
            "shift",
            "a job over both whole traverses in one block for its own minimum",
        ));
    }
    // An exclusion wider than the map excludes every anchor, as the map's width does:
    // clamped, so that the edge scores stay within the map.
    let mut clamped = params.clone();
    clamped.search.exclusion_half = params.search.exclusion_half.min(n_ref);
    let params = &clamped;
    let traj = &params.trajectories;
    let e = params.search.exclusion_half;
    let n_jobs = job.q1 - job.q0;
    let epq = if edges { 2 * e } else { 0 };
    let n_edges = n_jobs.checked_mul(epq).ok_or_else(|| {
        Error::invalid(
            "r_exclude",
            format!("an exclusion whose edge scores fit in memory, got {e} anchors"),
        )
    })?;
    let mut out = JobResult {
        partials: try_filled(n_jobs, EMPTY, "query")?,
        edges: try_zeros(n_edges, "edges")?,
    };
    let w = l.c1 - l.c0;
    let searched = l.block + l.before + l.after;
    let mut buf = try_zeros((searched + 2 * l.across) * w, "max_memory")?;
    let mut across = try_zeros(if l.across > 0 { searched * w } else { 0 }, "max_memory")?;
    let span = Span {
        col0: l.n0,
        n_ref,
        a0: job.a0,
        a1: job.a1,
    };
    for b0 in (job.q0..job.q1).step_by(l.block) {
        let b1 = (b0 + l.block).min(job.q1);
        // Rows r0 .. r1 are searched; f0 .. f1 are filled (the windows across queries).
        let (r0, r1) = (b0.saturating_sub(l.before), (b1 + l.after).min(n_query));
        let (f0, f1) = (r0.saturating_sub(l.across), (r1 + l.across).min(n_query));
        let raw_copy = kept.as_mut().map(|k| &mut k.raw[f0 * n_ref..f1 * n_ref]);
        normalised_rows(
            src,
            params,
            &l,
            (f0, f1),
            &mut buf,
            match shift {
                Shift::By(m) => Some(m),
                _ => None,
            },
            raw_copy,
            level,
            n_threads,
            &mut || progress(b0 - job.q0, n_jobs),
        )?;
        if shift == Shift::Own {
            // One block of every row and column: its minimum is the matrix's.
            let cells = &mut buf[..(r1 - r0) * w];
            let min = finite_min(cells);
            for_row_chunks(cells, w, n_threads, |_, chunk| shift_by_min(chunk, min));
        }
        let buf = if l.across > 0 {
            let rows = Rows {
                data: &buf[..(f1 - f0) * w],
                stride: w,
                g0: f0,
                n_query,
            };
            // In steps of rows, with a check for an interruption between them.
            let window = (params.q_window / 2 * 2 + 1).min(n_query);
            let step = items_per_step(w * window, 1);
            for s0 in (r0..r1).step_by(step) {
                let s1 = (s0 + step).min(r1);
                across::normalise_rows(
                    rows,
                    s0,
                    l.n1 - l.n0,
                    params.q_window,
                    params.q_eps(),
                    &mut across[(s0 - r0) * w..(s1 - r0) * w],
                    level,
                    n_threads,
                );
                progress(b0 - job.q0, n_jobs)?;
            }
            &across[..]
        } else {
            &buf[..]
        };
        if let Some(k) = kept.as_mut() {
            // Without the normalisation across queries the filled rows are the searched ones.
            for (r, row) in (r0..r1).zip(buf.chunks(w)) {
                k.normalised[r * n_ref..(r + 1) * n_ref].copy_from_slice(row);
            }
        }
        // Searched in steps of queries, with a check for an interruption between them.
        let step = items_per_step(
            span.a1.saturating_sub(span.a0) * traj.len() * traj.velocities.len(),
            1,
        );
        for s0 in (b0..b1).step_by(step) {
            let s1 = (s0 + step).min(b1);
            let (parts, edge_buf) = (
                &mut out.partials[s0 - job.q0..s1 - job.q0],
                &mut out.edges[(s0 - job.q0) * epq..(s1 - job.q0) * epq],
            );
            for_split_chunks(parts, edge_buf, epq, n_threads, |first, parts, edge_buf| {
                let mut s = Scratch::default();
                let mut rows: Vec<&[f32]> = Vec::with_capacity(traj.len());
                for (i, p) in parts.iter_mut().enumerate() {
                    let j = s0 + first + i;
                    let Some(traj) = traj.for_query(j, n_query) else {
                        continue;
                    };
                    rows.clear();
                    rows.extend(traj.query_offsets.iter().map(|&t| {
                        let r = (j as isize + t) as usize - r0;
                        &buf[r * w..r * w + (l.n1 - l.n0)]
                    }));
                    let eb = edges.then(|| &mut edge_buf[i * epq..(i + 1) * epq]);
                    *p = search_span(&rows, span, &traj, &params.search, None, level, &mut s, eb);
                }
            });
            progress(s0 - job.q0, n_jobs)?;
        }
        progress(b1 - job.q0, n_jobs)?;
    }
    Ok(out)
}

/// The whole pipeline over a source in blocks of `budget` bytes: one job over all queries
/// and anchors, preceded by a pass for OpenSeqSLAM's global minimum when the parameters
/// need it and the matrix does not fit one block. With `keep`, the full matrices are
/// returned too.
///
/// With `features = "patch+hog"` ([`Params::parts`]) and templates, each part runs on its
/// own columns of the templates (copied once, `(N + M) D` values beyond the budget) and,
/// per query, the result with the lower score is kept; the kept matrices are then the patch
/// part's raw differences and the cell-wise lower of the two normalised matrices. Other
/// sources have no front end: they run with the patch part's parameters.
pub fn match_source(
    src: &dyn Differences,
    params: &Params,
    budget: usize,
    keep: bool,
    level: SimdLevel,
    n_threads: usize,
    progress: Progress<'_>,
) -> Result<Output> {
    let Some((patch, hog, dp)) = params.parts() else {
        return match_one(src, params, budget, keep, level, n_threads, progress);
    };
    let Some(t) = src.templates() else {
        return match_one(src, &patch, budget, keep, level, n_threads, progress);
    };
    let (h, w) = params.patch_hog_frame.unwrap_or_default();
    let want = params.front_end().template_len(h, w)?;
    if t.d != want {
        return Err(Error::shape(
            "templates",
            format!(
                "{want} values per template (features = 'patch+hog' of {w}x{h} frames, hog_size), \
                 got {}",
                t.d
            ),
        ));
    }
    let (ra, rb) = split_columns(t.refs, t.d, dp)?;
    let (qa, qb) = split_columns(t.queries, t.d, dp)?;
    let sa = TemplateDifferences::new(ra.as_ref(), qa.as_ref(), dp, &patch)?;
    let sb = TemplateDifferences::new(rb.as_ref(), qb.as_ref(), t.d - dp, &hog)?;
    let mut first = |d: usize, total: usize| progress(d, 2 * total);
    let a = match_one(&sa, &patch, budget, keep, level, n_threads, &mut first)?;
    let mut second = |d: usize, total: usize| progress(total + d, 2 * total);
    let b = match_one(&sb, &hog, budget, keep, level, n_threads, &mut second)?;
    let normalised = match (a.normalised, b.normalised) {
        (Some(x), Some(y)) => Some(x.iter().zip(&y).map(|(u, v)| u.min(*v)).collect()),
        _ => None,
    };
    // The shift of the part whose result was kept.
    let shift = match (&a.shift, &b.shift) {
        (Some(x), Some(y)) => Some(Matches::lower_values(&a.matches, &b.matches, x, y)?),
        _ => None,
    };
    Ok(Output {
        matches: Matches::lower(&a.matches, &b.matches)?,
        difference: a.difference,
        normalised,
        shift,
    })
}

/// The columns `0 .. dp` and `dp .. d` of templates `[n, d]`, each contiguous.
fn split_columns(t: TemplatesRef<'_>, d: usize, dp: usize) -> Result<(Templates, Templates)> {
    fn split<T: Copy>(v: &[T], d: usize, dp: usize) -> Result<(Vec<T>, Vec<T>)> {
        let n = v.len() / d;
        let mut a = crate::alloc::try_with_capacity(cells(n, dp, "templates")?, "templates")?;
        let mut b = crate::alloc::try_with_capacity(cells(n, d - dp, "templates")?, "templates")?;
        for row in v.chunks(d) {
            a.extend_from_slice(&row[..dp]);
            b.extend_from_slice(&row[dp..]);
        }
        Ok((a, b))
    }
    if dp == 0 || dp >= d {
        return Err(Error::shape(
            "templates",
            format!("templates of more than the patch part's {dp} values (features = 'patch+hog'), got {d}"),
        ));
    }
    Ok(match t {
        TemplatesRef::U8(v) => {
            let (a, b) = split(v, d, dp)?;
            (Templates::U8(a), Templates::U8(b))
        }
        TemplatesRef::F32(v) => {
            let (a, b) = split(v, d, dp)?;
            (Templates::F32(a), Templates::F32(b))
        }
    })
}

/// [`match_source`] with one front end.
fn match_one(
    src: &dyn Differences,
    params: &Params,
    budget: usize,
    keep: bool,
    level: SimdLevel,
    n_threads: usize,
    progress: Progress<'_>,
) -> Result<Output> {
    check_source(src, params)?;
    // Before the matrices are allocated.
    check_keep(params, keep)?;
    let (n_ref, n_query) = (src.n_ref(), src.n_query());
    let job = Job {
        q0: 0,
        q1: n_query,
        a0: 0,
        a1: n_ref,
        budget,
    };
    // OpenSeqSLAM's global minimum: from the one block itself when everything fits one
    // block, else from a first pass over the blocks.
    let one_block = layout(&job, n_ref, n_query, params, n_threads)?.block >= n_query;
    let passes = if params.enhance.needs_global_min() && !one_block {
        2
    } else {
        1
    };
    let total = passes * n_query;
    let shift = if !params.enhance.needs_global_min() {
        Shift::Off
    } else if one_block {
        Shift::Own
    } else {
        let min = normalised_min(src, params, &job, level, n_threads, &mut |d, _| {
            progress(d, total)
        })?;
        if min.is_finite() {
            Shift::By(min)
        } else {
            Shift::Off
        }
    };
    let offset = (passes - 1) * n_query;
    let mut tick = |d: usize, _: usize| progress(offset + d, total);
    let (mut raw, mut normalised) = if keep {
        let cells = n_ref
            .checked_mul(n_query)
            .ok_or_else(|| Error::invalid("keep_matrices", "matrices that fit in memory"))?;
        (
            try_zeros(cells, "keep_matrices")?,
            try_zeros(cells, "keep_matrices")?,
        )
    } else {
        (Vec::new(), Vec::new())
    };
    let kept = keep.then(|| Kept {
        raw: &mut raw,
        normalised: &mut normalised,
    });
    let res = run_job(
        src, params, &job, shift, false, kept, level, n_threads, &mut tick,
    )?;
    let results: Vec<_> = res
        .partials
        .iter()
        .map(|&p| params.search.finish_one(p, n_ref, &params.trajectories))
        .collect();
    let matches = Matches::from_results(&results);
    let shift = match src.templates() {
        Some(t) => pair_shifts(&t, 0, &matches.reference_index, level)?,
        None => None,
    };
    Ok(Output {
        matches,
        difference: keep.then_some(raw),
        normalised: keep.then_some(normalised),
        shift,
    })
}

/// With lateral shifts in `t`: the shift, pixels, of the cell of each global query
/// `q0 + i` against the global reference `refs[i]` (0 where `refs[i] < 0`); `None`
/// without shifts. The templates of every pair must be held (`t`'s windows).
pub fn pair_shifts(
    t: &TemplateDifferences<'_>,
    q0: usize,
    refs: &[i64],
    level: SimdLevel,
) -> Result<Option<Vec<i32>>> {
    let Some((shifts, unit)) = &t.shifts else {
        return Ok(None);
    };
    let pairs = refs
        .iter()
        .enumerate()
        .filter(|(_, &r)| r >= 0)
        .map(|(i, &r)| {
            let held = (
                (q0 + i).checked_sub(t.q_offset),
                (r as usize).checked_sub(t.r_offset),
            );
            match held {
                (Some(q), Some(r)) => Ok((q, r)),
                _ => Err(Error::shape(
                    "templates",
                    "the templates of every matched pair",
                )),
            }
        })
        .collect::<Result<Vec<(usize, usize)>>>()?;
    let mut px =
        crate::shift::best_shifts(t.queries, t.refs, shifts, *unit, &pairs, level)?.into_iter();
    let out = refs
        .iter()
        .map(|&r| {
            if r >= 0 {
                px.next().unwrap_or(0) as i32
            } else {
                0
            }
        })
        .collect();
    Ok(Some(out))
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
    /// With lateral shifts (`max_shift > 0`) and templates: per query, the shift in pixels
    /// of its match's cell (`crate::shift`), 0 for a query without a match.
    pub shift: Option<Vec<i32>>,
}

/// The whole pipeline from templates `[n, d]`, in blocks that fit `budget` bytes
/// (see `crate::blocked`); `keep` returns the full matrices as well.
#[allow(clippy::too_many_arguments)] // the templates, parameters, budget, what is kept, where it runs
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
    let src = TemplateDifferences::new(refs.as_ref(), queries.as_ref(), d, params)?;
    match_source(&src, params, budget, keep, level, n_threads, progress)
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::params::tests_support::paper_settings;
    use crate::params::{EnhanceKind, SadScale, Settings};

    use crate::search::{search, Score, Window};
    use crate::select::{merge, ShardPart};
    use crate::stages::normalise_neighbourhood;
    use crate::templates::TemplatesRef;
    use crate::testutil::noise;

    fn params(window: Window, ds: usize, oss: bool) -> Params {
        let s = Settings {
            window,
            ds,
            vmax: 1.25,
            r_exclude: 6,
            ..paper_settings()
        };
        let s = if oss {
            let (enhance, sad_scale, score) =
                (EnhanceKind::OpenSeqSlam, SadScale::PerReference, Score::Sum);
            Settings {
                enhance,
                sad_scale,
                score,
                ..s
            }
        } else {
            s
        };
        s.compile().unwrap()
    }

    /// The unblocked reference: whole matrix, whole-matrix normalisation, whole search.
    fn whole(src: &dyn Differences, p: &Params) -> Matches {
        let (n, m) = (src.n_ref(), src.n_query());
        let mut dt = vec![0f32; n * m];
        let all = crate::differences::Block {
            q0: 0,
            q1: m,
            c0: 0,
            c1: n,
        };
        src.fill(all, &mut dt, SimdLevel::best(), 2).unwrap();
        normalise_neighbourhood(
            &mut dt,
            n,
            p.r_window,
            p.enhance,
            SimdLevel::best(),
            2,
            &mut |_, _| Ok(()),
        )
        .unwrap();
        search(&dt, n, &p.trajectories, &p.search, SimdLevel::best(), 2).unwrap()
    }

    fn eq_bits(a: &Matches, b: &Matches) -> bool {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        a.reference_index == b.reference_index
            && bits(&a.score) == bits(&b.score)
            && bits(&a.ratio) == bits(&b.ratio)
            && bits(&a.velocity) == bits(&b.velocity)
            && a.matched == b.matched
    }

    #[test]
    fn every_block_size_gives_the_whole_result() {
        let (n, m, d) = (57usize, 41usize, 48usize);
        let (r, q) = (noise(n * d, 3), noise(m * d, 4));
        for window in [Window::Trailing, Window::Centred, Window::OpenSeqSlam] {
            for oss in [false, true] {
                let p = params(window, 6, oss);
                let src =
                    TemplateDifferences::new(TemplatesRef::U8(&r), TemplatesRef::U8(&q), d, &p)
                        .unwrap();
                let want = whole(&src, &p);
                let job = Job {
                    q0: 0,
                    q1: m,
                    a0: 0,
                    a1: n,
                    budget: 0,
                };
                let l = layout(
                    &Job {
                        budget: usize::MAX,
                        ..job
                    },
                    n,
                    m,
                    &p,
                    2,
                )
                .unwrap();
                let least = working_set(&l, 1, n, 2) as usize;
                for rows in [1, 2, 3, 5, 7, 40, 41, 100] {
                    for threads in [1, 2] {
                        let budget = least - 4 * n + 4 * (l.c1 - l.c0) * rows;
                        let least_t = working_set(&l, 1, n, threads) as usize;
                        let budget = budget.max(least_t);
                        let got = match_source(
                            &src,
                            &p,
                            budget,
                            false,
                            SimdLevel::best(),
                            threads,
                            &mut |_, _| Ok(()),
                        )
                        .unwrap();
                        assert!(
                            eq_bits(&got.matches, &want),
                            "{window:?} oss={oss} rows={rows} threads={threads}"
                        );
                    }
                }
                let err = match_source(
                    &src,
                    &p,
                    least - 1,
                    false,
                    SimdLevel::best(),
                    2,
                    &mut |_, _| Ok(()),
                );
                assert_eq!(err.unwrap_err().name, "max_memory");
            }
        }
    }

    #[test]
    fn shards_merge_to_the_whole_result() {
        let (n, m, d) = (70usize, 30usize, 32usize);
        let (r, q) = (noise(n * d, 5), noise(m * d, 6));
        for window in [Window::Trailing, Window::OpenSeqSlam] {
            for oss in [false, true] {
                let p = params(window, 5, oss);
                let src =
                    TemplateDifferences::new(TemplatesRef::U8(&r), TemplatesRef::U8(&q), d, &p)
                        .unwrap();
                let want = whole(&src, &p);
                let e = p.search.exclusion_half;
                let none = &mut |_: usize, _: usize| Ok(());
                // Shard edges at every position (two shards), and three uneven shards.
                let mut splits: Vec<Vec<usize>> = (1..n).map(|s| vec![0, s, n]).collect();
                splits.push(vec![0, 1, 2, n]);
                splits.push(vec![0, 23, 24, 61, n]);
                for bounds in splits {
                    let shards: Vec<(usize, usize)> =
                        bounds.windows(2).map(|w| (w[0], w[1])).collect();
                    let jobs: Vec<Job> = shards
                        .iter()
                        .map(|&(a0, a1)| Job {
                            q0: 0,
                            q1: m,
                            a0,
                            a1,
                            budget: 1 << 20,
                        })
                        .collect();
                    let shift = if oss {
                        Shift::By(
                            jobs.iter()
                                .map(|j| {
                                    normalised_min(&src, &p, j, SimdLevel::best(), 2, none).unwrap()
                                })
                                .fold(f32::INFINITY, f32::min),
                        )
                    } else {
                        Shift::Off
                    };
                    // Each shard sees only the reference templates its layout needs.
                    let res: Vec<JobResult> = jobs
                        .iter()
                        .map(|j| {
                            let l = layout(j, n, m, &p, 2).unwrap();
                            let part = TemplateDifferences {
                                refs: TemplatesRef::U8(&r[l.c0 * d..l.c1 * d]),
                                ..src
                            }
                            .window(0, m, l.c0, n, &p)
                            .unwrap();
                            run_job(&part, &p, j, shift, true, None, SimdLevel::best(), 2, none)
                                .unwrap()
                        })
                        .collect();
                    let got: Vec<_> = (0..m)
                        .map(|i| {
                            let parts: Vec<ShardPart> = shards
                                .iter()
                                .zip(&res)
                                .map(|(&(a0, a1), jr)| ShardPart {
                                    a0,
                                    a1,
                                    partial: jr.partials[i],
                                    edges: &jr.edges[i * 2 * e..(i + 1) * 2 * e],
                                })
                                .collect();
                            let sel = merge(&parts, e, p.search.floor(&p.trajectories));
                            p.search.finish(sel, &p.trajectories)
                        })
                        .collect();
                    assert!(
                        eq_bits(&Matches::from_results(&got), &want),
                        "{window:?} oss={oss} shards {bounds:?}"
                    );
                }
            }
        }
    }
}
