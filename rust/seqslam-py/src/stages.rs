//! The stages one at a time on numpy arrays: templates, the difference matrix, the two
//! normalisations, the search, descriptor distances, and what the parameters realise.

use crate::args::{column, describe, user_matrix, with_descriptors};
use crate::convert::{matches_of, matches_to_py, matrix_to_py};
use crate::errors::{core, shape_error};
use crate::params::CompiledParams;
use crate::run::{compute_blocked, Exec};
use crate::templates::{make_array, TemplatesArg};
use numpy::PyArray1;
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};
use seqslam_core::blocked;
use seqslam_core::descriptors::Metric;
use seqslam_core::differences::TemplateDifferences;
use seqslam_core::enhance::EnhanceMode;
use seqslam_core::params::{check_enhance, EnhanceKind, FrontEnd, Named, Params, TemplateType};
use seqslam_core::patch::PatchMode;
use seqslam_core::search::{Matches, QueryMatch};
use seqslam_core::stages;
use seqslam_core::values::{check_matrix, check_searchable};
use seqslam_core::SimdLevel;

/// The names every named parameter accepts, ``{parameter: [names]}`` (the core's enums,
/// e.g. ``"window": ["trailing", "centred", "openseqslam"]``; ``simd`` with ``"auto"``).
#[pyfunction]
pub fn choices() -> Vec<(&'static str, Vec<&'static str>)> {
    seqslam_core::params::choices()
}

/// Instruction sets this process can run, slowest first (e.g. ``["scalar", "avx2",
/// "avx512"]``; ``$SEQSLAM_RS_SIMD_MAX`` caps them).
#[pyfunction]
pub fn simd_levels() -> Vec<&'static str> {
    SimdLevel::available()
        .into_iter()
        .map(|l| l.name())
        .collect()
}

/// patch_normalise(frames, patch_size, mode, template_dtype, n_threads)
/// --
///
/// Patch-normalises frames ``[N, H, W]`` (uint8, float32 or float64) into templates
/// ``[N, H*W]`` (row-major flatten): uint8 for ``template_dtype="uint8"``, float32 z-scores
/// for ``"float32"`` (``mode="paper"`` only). See docs/algorithm.md, section 1.
#[pyfunction]
pub fn patch_normalise<'py>(
    py: Python<'py>,
    frames: &Bound<'py, PyAny>,
    patch_size: usize,
    mode: &str,
    template_dtype: &str,
    n_threads: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let ex = Exec::best(n_threads)?;
    let mode = core(PatchMode::parse(mode))?;
    let ttype = core(TemplateType::parse(template_dtype))?;
    make_array(
        py,
        frames,
        FrontEnd::Patch {
            size: patch_size,
            mode,
        },
        ttype,
        false,
        ex,
    )
}

/// templates(frames, params, simd, n_threads)
/// --
///
/// Templates ``[N, D]`` of frames ``[N, H, W]`` by the front end of ``params``
/// (``features``: patch normalisation of uint8/float32/float64 frames, ``D = H*W``; HOG of
/// uint8 frames), stored as ``params.template_dtype``; the same bits at every ``simd``
/// level. See docs/algorithm.md, sections 1 and 1b.
#[pyfunction]
pub fn templates<'py>(
    py: Python<'py>,
    frames: &Bound<'py, PyAny>,
    params: &Bound<'py, CompiledParams>,
    simd: &str,
    n_threads: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let ex = Exec::new(simd, n_threads)?;
    let p = params.get().params();
    make_array(py, frames, p.front_end(), p.template_type, p.columns(), ex)
}

/// template_length(params, height, width)
/// --
///
/// Values per template of ``height x width`` frames under the front end of ``params``
/// (``ValueError`` naming ``frames`` when a frame holds less than one HOG block).
#[pyfunction]
pub fn template_length(
    params: &Bound<'_, CompiledParams>,
    height: usize,
    width: usize,
) -> PyResult<usize> {
    core(
        params
            .get()
            .params()
            .front_end()
            .template_len(height, width),
    )
}

/// difference_matrix(reference, query, params, simd, n_threads)
/// --
///
/// SAD between templates ``reference [N, D]`` and ``query [M, D]`` (both uint8 or both
/// float32) scaled as ``params`` says for templates of their dtype (``sad_scale``, the
/// front end's unit; the lowest over the lateral shifts of ``max_shift``): float32
/// ``[N, M]``, rows = reference.
#[pyfunction]
pub fn difference_matrix<'py>(
    py: Python<'py>,
    reference: &Bound<'py, PyAny>,
    query: &Bound<'py, PyAny>,
    params: &Bound<'py, CompiledParams>,
    simd: &str,
    n_threads: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let ex = Exec::new(simd, n_threads)?;
    let bad = || {
        PyTypeError::new_err(format!(
            "reference, query: expected two 2-D numpy arrays [N, D] of the same dtype, uint8 or \
             float32; got {} and {}",
            describe(reference),
            describe(query)
        ))
    };
    let (r, q) = match (
        TemplatesArg::of(reference, "reference", None),
        TemplatesArg::of(query, "query", None),
    ) {
        (Ok(r), Ok(q)) if r.same_dtype(&q) => (r, q),
        _ => return Err(bad()),
    };
    let ((n, d), (m, dq)) = (r.shape(), q.shape());
    if dq != d {
        return Err(shape_error(format!(
            "query: expected templates of {d} values like the reference, got {dq}"
        )));
    }
    if n == 0 || m == 0 || d == 0 {
        return Err(shape_error(format!(
            "reference, query: expected non-empty templates, got [{n}, {d}] and [{m}, {d}]"
        )));
    }
    // The divisor follows the templates' own dtype (uint8 ones hold the front end's
    // quantised values, float32 ones its values).
    let p = Params {
        template_type: r.template_type(),
        ..params.get().params().clone()
    };
    core(p.check_one_front_end("difference_matrix"))?;
    r.with("reference", true, |refs| {
        q.with("query", true, |queries| {
            let src = core(TemplateDifferences::new(refs, queries, d, &p))?;
            let out = compute_blocked(py, None, |tick| {
                blocked::raw_matrix(&src, ex.level, ex.threads, tick)
            })?;
            matrix_to_py(py, out, m, n)
        })
    })
}

/// normalise_neighbourhood(matrix, r_window, mode, eps, simd, n_threads)
/// --
///
/// Local neighbourhood normalisation of a difference matrix ``[N, M]`` (rows = reference)
/// along the reference axis. Returns float32 ``[N, M]``. See docs/algorithm.md, section 3.
#[pyfunction]
pub fn normalise_neighbourhood<'py>(
    py: Python<'py>,
    matrix: &Bound<'py, PyAny>,
    r_window: usize,
    mode: &str,
    eps: f64,
    simd: &str,
    n_threads: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let ex = Exec::new(simd, n_threads)?;
    let mode = core(EnhanceKind::parse(mode))?.with_eps(eps);
    core(check_enhance(r_window, mode))?;
    let (mut qm, n, m) = user_matrix(matrix)?;
    core(check_matrix(&qm, n, "matrix", mode.max_input()))?;
    compute_blocked(py, None, |tick| {
        stages::normalise_neighbourhood(&mut qm, n, r_window, mode, ex.level, ex.threads, tick)
    })?;
    matrix_to_py(py, qm, m, n)
}

/// normalise_queries(matrix, q_window, eps, simd, n_threads)
/// --
///
/// Normalisation across queries of a (normalised) matrix ``[N, M]`` (rows = reference):
/// each cell's z-score over the query window of its row. Returns float32 ``[N, M]``.
/// See docs/algorithm.md, section 3b.
#[pyfunction]
pub fn normalise_queries<'py>(
    py: Python<'py>,
    matrix: &Bound<'py, PyAny>,
    q_window: usize,
    eps: f64,
    simd: &str,
    n_threads: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let ex = Exec::new(simd, n_threads)?;
    core(check_enhance(1, EnhanceMode::Paper { eps }))?;
    let (qm, n, m) = user_matrix(matrix)?;
    core(check_matrix(&qm, n, "matrix", f32::MAX))?;
    let out = compute_blocked(py, None, |tick| {
        stages::normalise_queries(&qm, n, q_window, eps as f32, ex.level, ex.threads, tick)
    })?;
    matrix_to_py(py, out, m, n)
}

/// search(matrix, params, simd, n_threads)
/// --
///
/// Sequence search and match selection on an already normalised matrix ``[N, M]``
/// (rows = reference; ``+inf`` cells are never chosen). Returns a dict of per-query arrays.
#[pyfunction]
pub fn search<'py>(
    py: Python<'py>,
    matrix: &Bound<'py, PyAny>,
    params: &Bound<'py, CompiledParams>,
    simd: &str,
    n_threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let ex = Exec::new(simd, n_threads)?;
    let p = params.get().params();
    let (qm, n, _) = user_matrix(matrix)?;
    core(check_searchable(&qm, "matrix"))?;
    let matches = compute_blocked(py, None, |tick| {
        stages::search_matrix(
            &qm,
            n,
            &p.trajectories,
            &p.search,
            ex.level,
            ex.threads,
            tick,
        )
    })?;
    matches_to_py(py, matches)
}

/// distance_matrix(reference, query, metric, simd, n_threads)
/// --
///
/// Distances between float descriptors ``reference [N, K]`` and ``query [M, K]``:
/// ``metric`` is ``"cosine"`` (1 - cos), ``"euclidean"`` or ``"sad"`` (mean |a - b|).
/// Returns float32 ``[N, M]``, rows = reference.
#[pyfunction]
pub fn distance_matrix<'py>(
    py: Python<'py>,
    reference: &Bound<'py, PyAny>,
    query: &Bound<'py, PyAny>,
    metric: &str,
    simd: &str,
    n_threads: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let ex = Exec::new(simd, n_threads)?;
    let metric = core(Metric::parse(metric))?;
    with_descriptors(reference, query, metric, false, |src, n, m| {
        let out = compute_blocked(py, None, |tick| {
            blocked::raw_matrix(src, ex.level, ex.threads, tick)
        })?;
        matrix_to_py(py, out, m, n)
    })
}

/// trajectories(params)
/// --
///
/// The realised trajectory set: a dict with ``velocities`` (list of float),
/// ``query_offsets`` (list of int), ``reference_offsets`` (one list per velocity),
/// ``report_offset`` (added to the anchor to give the reported index) and ``min_len``.
#[pyfunction]
pub fn trajectories<'py>(
    py: Python<'py>,
    params: &Bound<'py, CompiledParams>,
) -> PyResult<Bound<'py, PyDict>> {
    let t = &params.get().params().trajectories;
    let d = PyDict::new(py);
    d.set_item("velocities", t.velocities.clone())?;
    d.set_item("query_offsets", t.query_offsets.clone())?;
    d.set_item("reference_offsets", t.ref_offsets.clone())?;
    d.set_item("report_offset", t.report_offset)?;
    d.set_item("min_len", t.min_len)?;
    Ok(d)
}

/// shift_overlaps(params)
/// --
///
/// The lateral shifts ``params`` compares (``max_shift > 0``), per part of its templates
/// (one, or the patch and the HOG part of ``features="patch+hog"``, in template order): per
/// part a list of ``(steps, pixels, query_offset, reference_offset, length)`` in the order
/// the shifts are tried, the shift ``steps`` comparing the ``length`` values of the part's
/// column-major query template from ``query_offset`` with those of the reference template
/// from ``reference_offset`` (docs/algorithm.md, section 2c). An empty list per part
/// without shifts.
#[pyfunction]
#[allow(clippy::type_complexity)] // the documented tuples
pub fn shift_overlaps(
    params: &Bound<'_, CompiledParams>,
) -> PyResult<Vec<Vec<(isize, isize, usize, usize, usize)>>> {
    let p = params.get().params();
    let parts = match p.parts() {
        Some((a, b, _)) => vec![a, b],
        None => vec![p.clone()],
    };
    parts
        .iter()
        .map(|part| {
            Ok(core(part.shifts())?.map_or_else(Vec::new, |s| {
                s.overlaps()
                    .map(|(k, o)| (k, s.pixels(k), o.row_offset, o.col_offset, o.len))
                    .collect()
            }))
        })
        .collect()
}

/// lower(a, b)
/// --
///
/// Per query, of two results of the same queries under the same search (dicts of per-query
/// arrays, as the match functions return them): ``b``'s where its score is lower, else
/// ``a``'s (with the kept part's ``shift`` when both have one). How
/// ``features="patch+hog"`` keeps one of its two parts' results.
#[pyfunction]
pub fn lower<'py>(
    py: Python<'py>,
    a: &Bound<'py, PyDict>,
    b: &Bound<'py, PyDict>,
) -> PyResult<Bound<'py, PyDict>> {
    let (ma, mb) = (matches_of(a, "a")?, matches_of(b, "b")?);
    let m = core(Matches::lower(&ma, &mb))?;
    // With lateral shifts in both: the kept part's shift.
    let shift = |d: &Bound<'py, PyDict>| -> PyResult<Option<Vec<i32>>> {
        d.get_item("shift")?
            .map(|v| column::<i32>(&v.extract()?, "shift"))
            .transpose()
    };
    let kept = match (shift(a)?, shift(b)?) {
        (Some(x), Some(y)) => Some(core(Matches::lower_values(&ma, &mb, &x, &y))?),
        (None, None) => None,
        _ => {
            return Err(shape_error(
                "a, b: expected a shift in both results or in neither",
            ))
        }
    };
    let d = matches_to_py(py, m)?;
    if let Some(v) = kept {
        d.set_item("shift", PyArray1::from_vec(py, v))?;
    }
    Ok(d)
}

/// One online step's result, ``(reference_index, velocity, score, ratio, matched)``.
type Step = (i64, f32, f32, f32, bool);

/// lower_step(a, b)
/// --
///
/// ``lower`` of two online steps' results (``None`` until a sequence fits: then both are).
#[pyfunction]
pub fn lower_step(a: Option<Step>, b: Option<Step>) -> Option<Step> {
    let q = |(reference_index, velocity, score, ratio, matched): Step| QueryMatch {
        reference_index,
        velocity,
        score,
        ratio,
        matched,
    };
    let pick = match (a, b) {
        (Some(x), Some(y)) => QueryMatch::lower(q(x), q(y)),
        (x, y) => return x.or(y),
    };
    Some((
        pick.reference_index,
        pick.velocity,
        pick.score,
        pick.ratio,
        pick.matched,
    ))
}
