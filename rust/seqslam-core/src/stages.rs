//! The stages as functions on whole arrays, run in steps with a callback between steps
//! (progress, and the bindings' check for Ctrl-C): patch normalisation of a stack of
//! frames, neighbourhood normalisation of a whole matrix and the search of a whole
//! normalised matrix. The results are those of one call over everything: frames and
//! rows are independent, and each step of the search reads the halo rows its sequences
//! need.

use crate::across::Rows;
use crate::alloc::{cells, try_filled, try_with_capacity, try_zeros};
use crate::enhance::{finite_min, normalise_rows, shift_by_min, EnhanceMode, RowSpan};
use crate::error::{Error, Result};
use crate::frames::FrameShape;
use crate::hog::{hog_f32_at, hog_u8_at};
use crate::job::Progress;
use crate::params::{FrontEnd, TemplateType};
use crate::patch::{normalise_f32, normalise_u8_at, PatchMode, Pixel};
use crate::search::{query_rows, search, Matches, SearchOptions, Trajectories, NO_MATCH};
use crate::shift::append_columns;
use crate::simd::SimdLevel;
use crate::templates::Templates;
use crate::threads::for_row_chunks;

/// Work between two callbacks, in the unit of each stage's inner operation (a pixel, a
/// window value, a trajectory cell): about 10-50 ms on one core of this project's machine.
const STEP_WORK: usize = 1 << 27;

/// Items of `work` units each per step (at least `min`).
pub fn items_per_step(work: usize, min: usize) -> usize {
    (STEP_WORK / work.max(1)).max(min)
}

/// Templates of frames `[n, H, W]` by the front end `front`, stored as `template_type`
/// (see `crate::patch` and `crate::hog`; HOG needs uint8 frames), `progress(done frames,
/// n)` between steps of frames; the same bits at every instruction set `level`. With
/// `columns` (`Params::columns`) each front end's template is laid out column-major for
/// lateral shifts (`crate::shift::append_columns`).
#[allow(clippy::too_many_arguments)] // the frames, their shape, the front end, where it runs
pub fn make_templates<T: Pixel>(
    frames: &[T],
    shape: FrameShape,
    front: FrontEnd,
    template_type: TemplateType,
    columns: bool,
    level: SimdLevel,
    n_threads: usize,
    progress: Progress<'_>,
) -> Result<Templates> {
    if let FrontEnd::Patch {
        mode: PatchMode::OpenSeqSlam,
        ..
    } = front
    {
        if template_type == TemplateType::F32 {
            return Err(Error::invalid(
                "template_dtype",
                "'uint8' with OpenSeqSLAM patch normalisation",
            ));
        }
    }
    fn bytes<T: Pixel>(chunk: &[T]) -> Result<&[u8]> {
        T::bytes(chunk).ok_or_else(|| Error::shape("frames", "uint8 frames with features = 'hog'"))
    }
    if let FrontEnd::PatchHog {
        size, mode, hog, ..
    } = front
    {
        // Checks the frame size first, then each part, then interleaves the rows.
        let d = front.template_len(shape.height, shape.width)?;
        let patch = FrontEnd::Patch { size, mode };
        let a = make_templates(
            frames,
            shape,
            patch,
            template_type,
            columns,
            level,
            n_threads,
            progress,
        )?;
        let b = make_templates(
            frames,
            shape,
            FrontEnd::Hog(hog),
            template_type,
            columns,
            level,
            n_threads,
            progress,
        )?;
        return concat_rows(&a, &b, shape.n, d);
    }
    let run = |chunk: &[T], part: FrameShape| -> Result<Templates> {
        Ok(match (front, template_type) {
            (FrontEnd::Patch { size, mode }, TemplateType::U8) => {
                Templates::U8(normalise_u8_at(chunk, part, size, mode, n_threads, level)?)
            }
            (FrontEnd::Patch { size, .. }, TemplateType::F32) => {
                Templates::F32(normalise_f32(chunk, part, size, n_threads)?)
            }
            (FrontEnd::Hog(h), TemplateType::U8) => {
                Templates::U8(hog_u8_at(bytes(chunk)?, part, &h, n_threads, level)?)
            }
            (FrontEnd::Hog(h), TemplateType::F32) => {
                Templates::F32(hog_f32_at(bytes(chunk)?, part, &h, n_threads, level)?)
            }
            (FrontEnd::PatchHog { .. }, _) => unreachable!("made from its parts above"),
        })
    };
    let d = shape.height * shape.width;
    if d == 0 || shape.n == 0 || frames.len() != shape.n * d {
        return run(frames, shape); // the stage names what is wrong
    }
    let work = match front {
        // About 16 operations per pixel (two passes over the patch, a division).
        FrontEnd::Patch { .. } => 16 * d,
        // About 4 per boundary per pixel (the bins), and the blocks.
        FrontEnd::Hog(h) => (4 * h.bins + 16) * d,
        FrontEnd::PatchHog { .. } => unreachable!("made from its parts above"),
    };
    let len = front.template_len(shape.height, shape.width)?;
    let values = cells(shape.n, len, "frames")?;
    let mut out = match template_type {
        TemplateType::U8 => Templates::U8(try_with_capacity(values, "frames")?),
        TemplateType::F32 => Templates::F32(try_with_capacity(values, "frames")?),
    };
    // Each step's templates appended in the front end's order, or column-major.
    let grid = match columns {
        true => front.grid(shape.height, shape.width)?,
        false => None,
    };
    fn append<T: Copy>(all: &mut Vec<T>, t: &[T], grid: Option<crate::shift::Grid>) {
        match grid {
            Some(g) => append_columns(all, t, g),
            None => all.extend_from_slice(t),
        }
    }
    let step = items_per_step(work, 1);
    for f0 in (0..shape.n).step_by(step) {
        let f1 = (f0 + step).min(shape.n);
        let part = FrameShape {
            n: f1 - f0,
            ..shape
        };
        match (&mut out, run(&frames[f0 * d..f1 * d], part)?) {
            (Templates::U8(all), Templates::U8(t)) => append(all, &t, grid),
            (Templates::F32(all), Templates::F32(t)) => append(all, &t, grid),
            _ => unreachable!("one template type throughout"),
        }
        progress(f1, shape.n)?;
    }
    Ok(out)
}

/// Row `i` of `a` (`[n, da]`) followed by row `i` of `b`: `[n, d]` templates, `d = da + db`.
fn concat_rows(a: &Templates, b: &Templates, n: usize, d: usize) -> Result<Templates> {
    fn cat<T: Copy>(a: &[T], b: &[T], n: usize, d: usize) -> Result<Vec<T>> {
        let (da, db) = (a.len() / n, b.len() / n);
        let mut out = try_with_capacity(cells(n, d, "frames")?, "frames")?;
        for (ra, rb) in a.chunks(da).zip(b.chunks(db)) {
            out.extend_from_slice(ra);
            out.extend_from_slice(rb);
        }
        Ok(out)
    }
    Ok(match (a, b) {
        (Templates::U8(a), Templates::U8(b)) => Templates::U8(cat(a, b, n, d)?),
        (Templates::F32(a), Templates::F32(b)) => Templates::F32(cat(a, b, n, d)?),
        _ => unreachable!("both parts of one template type"),
    })
}

/// Neighbourhood normalisation of a query-major matrix `[n_query, n_ref]` in place, every
/// row over the window of `r_window // 2` references on each side (see `crate::enhance`),
/// then OpenSeqSLAM's global shift; `progress(done rows, n_query)` between steps of rows.
/// Input must be finite.
#[allow(clippy::too_many_arguments)] // the matrix, its shape, the normalisation, where it runs
pub fn normalise_neighbourhood(
    dt: &mut [f32],
    n_ref: usize,
    r_window: usize,
    mode: EnhanceMode,
    level: SimdLevel,
    n_threads: usize,
    progress: Progress<'_>,
) -> Result<()> {
    let window = (r_window / 2 * 2 + 1).min(n_ref.max(1));
    let step = items_per_step(n_ref * window, 1);
    normalise_in_steps(dt, n_ref, r_window, mode, level, n_threads, step, progress)
}

#[allow(clippy::too_many_arguments)] // as normalise_neighbourhood
fn normalise_in_steps(
    dt: &mut [f32],
    n_ref: usize,
    r_window: usize,
    mode: EnhanceMode,
    level: SimdLevel,
    n_threads: usize,
    step: usize,
    progress: Progress<'_>,
) -> Result<()> {
    if r_window < 1 {
        return Err(Error::invalid("r_window", "an integer >= 1, got 0"));
    }
    let n_query = query_rows(dt, n_ref)?;
    // Whole rows: every column read and written.
    let span = RowSpan {
        w: n_ref,
        c0: 0,
        n_ref,
        n0: 0,
        n_out: n_ref,
    };
    for q0 in (0..n_query).step_by(step.max(1)) {
        let q1 = (q0 + step).min(n_query);
        let rows = &mut dt[q0 * n_ref..q1 * n_ref];
        normalise_rows(rows, span, r_window, mode, None, level, n_threads);
        progress(q1, n_query)?;
    }
    if mode.needs_global_min() {
        let min = finite_min(dt);
        for_row_chunks(dt, n_ref, n_threads, |_, chunk| shift_by_min(chunk, min));
    }
    Ok(())
}

/// The normalisation across queries (`crate::across`) of a whole query-major matrix
/// `[n_query, n_ref]` (normally the output of [`normalise_neighbourhood`]) over `q_window`
/// query rows, into a new matrix, in steps of queries with `progress(done, n_query)`.
#[allow(clippy::too_many_arguments)] // the matrix, its shape, the normalisation, where it runs
pub fn normalise_queries(
    dt: &[f32],
    n_ref: usize,
    q_window: usize,
    eps: f32,
    level: SimdLevel,
    n_threads: usize,
    progress: Progress<'_>,
) -> Result<Vec<f32>> {
    crate::params::check_q_window(q_window)?;
    if q_window == 0 {
        return Err(Error::invalid("q_window", "an integer >= 1, got 0"));
    }
    let n_query = query_rows(dt, n_ref)?;
    let mut out = try_zeros(dt.len(), "matrix")?;
    let rows = Rows {
        data: dt,
        stride: n_ref,
        g0: 0,
        n_query,
    };
    let window = (q_window / 2 * 2 + 1).min(n_query);
    let step = items_per_step(n_ref * window, 1);
    for q0 in (0..n_query).step_by(step) {
        let q1 = (q0 + step).min(n_query);
        let o = &mut out[q0 * n_ref..q1 * n_ref];
        crate::across::normalise_rows(rows, q0, n_ref, q_window, eps, o, level, n_threads);
        progress(q1, n_query)?;
    }
    Ok(out)
}

/// The search of a normalised query-major matrix `[n_query, n_ref]` (see
/// `crate::search::search`), in steps of queries, each with the halo rows its sequences
/// read, and `progress(done queries, n_query)` between steps.
#[allow(clippy::too_many_arguments)] // the matrix, its shape, the search, where it runs
pub fn search_matrix(
    dd: &[f32],
    n_ref: usize,
    traj: &Trajectories,
    opts: &SearchOptions,
    level: SimdLevel,
    n_threads: usize,
    progress: Progress<'_>,
) -> Result<Matches> {
    let per_query = n_ref * traj.len() * traj.velocities.len();
    let step = items_per_step(per_query, traj.len());
    search_in_steps(dd, n_ref, traj, opts, level, n_threads, step, progress)
}

#[allow(clippy::too_many_arguments)] // as search_matrix
fn search_in_steps(
    dd: &[f32],
    n_ref: usize,
    traj: &Trajectories,
    opts: &SearchOptions,
    level: SimdLevel,
    n_threads: usize,
    step: usize,
    progress: Progress<'_>,
) -> Result<Matches> {
    let n_query = query_rows(dd, n_ref)?;
    traj.check_fits(n_ref, n_query)?;
    let before = traj
        .query_offsets
        .iter()
        .map(|&t| (-t).max(0))
        .max()
        .unwrap_or(0) as usize;
    let after = traj
        .query_offsets
        .iter()
        .map(|&t| t.max(0))
        .max()
        .unwrap_or(0) as usize;
    let mut out = Matches {
        reference_index: try_filled(n_query, NO_MATCH.reference_index, "matrix")?,
        velocity: try_filled(n_query, NO_MATCH.velocity, "matrix")?,
        score: try_filled(n_query, NO_MATCH.score, "matrix")?,
        ratio: try_filled(n_query, NO_MATCH.ratio, "matrix")?,
        matched: try_filled(n_query, NO_MATCH.matched, "matrix")?,
    };
    for q0 in (0..n_query).step_by(step.max(1)) {
        let q1 = (q0 + step).min(n_query);
        let (r0, r1) = (q0.saturating_sub(before), (q1 + after).min(n_query));
        // Fewer rows than one sequence: no query of this step has a full one.
        if r1 - r0 >= traj.len() {
            let part = search(
                &dd[r0 * n_ref..r1 * n_ref],
                n_ref,
                traj,
                opts,
                level,
                n_threads,
            )?;
            // The step's queries are rows q0 - r0 .. of the part; the halo rows' own
            // results (cut sequences) are not used.
            let (a, b) = (q0 - r0, q1 - r0);
            out.reference_index[q0..q1].copy_from_slice(&part.reference_index[a..b]);
            out.velocity[q0..q1].copy_from_slice(&part.velocity[a..b]);
            out.score[q0..q1].copy_from_slice(&part.score[a..b]);
            out.ratio[q0..q1].copy_from_slice(&part.ratio[a..b]);
            out.matched[q0..q1].copy_from_slice(&part.matched[a..b]);
        }
        progress(q1, n_query)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::{Score, Window};
    use crate::select::Criterion;
    use crate::testutil::noise;

    #[test]
    fn steps_give_the_one_call_results() {
        let (n, m) = (37, 300);
        let raw: Vec<f32> = noise(n * m, 9).iter().map(|&v| v as f32).collect();
        for mode in [EnhanceMode::Paper { eps: 1e-6 }, EnhanceMode::OpenSeqSlam] {
            let mut whole = raw.clone();
            let one = m; // every query row in one step
            let level = SimdLevel::best();
            normalise_in_steps(&mut whole, n, 10, mode, level, 2, one, &mut |_, _| Ok(())).unwrap();
            for step in [1, 2, 7] {
                let mut stepped = raw.clone();
                let mut calls = 0;
                normalise_in_steps(&mut stepped, n, 10, mode, level, 2, step, &mut |_, _| {
                    calls += 1;
                    Ok(())
                })
                .unwrap();
                assert_eq!(whole, stepped);
                assert_eq!(calls, m.div_ceil(step));
            }
        }
        for window in [Window::Trailing, Window::Centred, Window::OpenSeqSlam] {
            let traj = Trajectories::new(window, 6, 0.8, 1.2, 0.1, 1.0).unwrap();
            let opts = SearchOptions {
                score: Score::Mean,
                exclusion_half: 3,
                floor_cell: EnhanceMode::Paper { eps: 1e-6 }.cell_floor(10),
                criterion: Criterion::Score(0.0),
            };
            let whole = search(&raw, n, &traj, &opts, SimdLevel::best(), 2).unwrap();
            // Steps of a few queries exercise every halo.
            for step in [1, 2, traj.len(), 50] {
                let got = search_in_steps(
                    &raw,
                    n,
                    &traj,
                    &opts,
                    SimdLevel::best(),
                    2,
                    step,
                    &mut |_, _| Ok(()),
                )
                .unwrap();
                assert_eq!(whole.reference_index, got.reference_index);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&whole.score), bits(&got.score));
                assert_eq!(bits(&whole.ratio), bits(&got.ratio));
                assert_eq!(bits(&whole.velocity), bits(&got.velocity));
                assert_eq!(whole.matched, got.matched);
            }
        }
    }
}
