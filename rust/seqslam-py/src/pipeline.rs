//! The whole pipeline in one call, in query blocks that fit a memory budget: from frames,
//! templates, a user's difference matrix or float descriptors.

use crate::args::{describe, frames_u8, with_descriptors, MatrixArg, ViewCells};
use crate::convert::output_to_py;
use crate::errors::{core, shape_error};
use crate::params::CompiledParams;
use crate::run::{compute_blocked, Exec};
use crate::templates::{make, same_width, TemplatesArg};
use numpy::{PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use seqslam_core::blocked;
use seqslam_core::descriptors::Metric;
use seqslam_core::differences::{Differences, MatrixDifferences, TemplateDifferences};
use seqslam_core::params::Params;

/// How a pipeline call runs and what it keeps.
struct Run<'a> {
    params: &'a Params,
    keep_matrices: bool,
    max_memory: usize,
    ex: Exec,
    progress: Option<Py<PyAny>>,
}

impl<'a> Run<'a> {
    fn new(
        params: &'a Params,
        keep_matrices: bool,
        max_memory: usize,
        ex: Exec,
        progress: Option<Py<PyAny>>,
    ) -> Self {
        Run {
            params,
            keep_matrices,
            max_memory,
            ex,
            progress,
        }
    }

    /// The pipeline on `src`, as a dict of per-query arrays.
    fn on<'py>(self, py: Python<'py>, src: &dyn Differences) -> PyResult<Bound<'py, PyDict>> {
        let (n, m) = (src.n_ref(), src.n_query());
        let Run {
            params,
            keep_matrices,
            max_memory,
            ex,
            progress,
        } = self;
        let out = compute_blocked(py, progress, |tick| {
            blocked::match_source(
                src,
                params,
                max_memory,
                keep_matrices,
                ex.level,
                ex.threads,
                tick,
            )
        })?;
        output_to_py(py, out, m, n)
    }
}

/// match_frames(reference, query, params, keep_matrices, max_memory, simd, n_threads, progress=None)
/// --
///
/// The whole pipeline on uint8 grey frames ``reference [N, H, W]`` and ``query [M, H, W]``,
/// in query blocks whose working set fits ``max_memory`` bytes. Returns a dict of
/// per-query arrays (and ``difference``/``normalised`` ``[N, M]`` views when
/// ``keep_matrices``). ``progress(done, total)`` is called between blocks.
#[pyfunction]
#[pyo3(signature = (reference, query, params, keep_matrices, max_memory, simd, n_threads, progress=None))]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn match_frames<'py>(
    py: Python<'py>,
    reference: &Bound<'py, PyAny>,
    query: &Bound<'py, PyAny>,
    params: &Bound<'py, CompiledParams>,
    keep_matrices: bool,
    max_memory: usize,
    simd: &str,
    n_threads: usize,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let ex = Exec::new(simd, n_threads)?;
    let p = params.get().params();
    let (r, q) = (
        frames_u8(reference, "reference")?,
        frames_u8(query, "query")?,
    );
    let (rs, qs) = (r.shape().to_vec(), q.shape().to_vec());
    for (name, s) in [("reference", &rs), ("query", &qs)] {
        if s.contains(&0) {
            return Err(shape_error(format!(
                "{name}: expected a non-empty [N, H, W] array, got shape {s:?}"
            )));
        }
    }
    if rs[1..] != qs[1..] {
        return Err(shape_error(format!(
            "query: expected frames of the reference's size {}x{} (H x W), got {}x{}",
            rs[1], rs[2], qs[1], qs[2]
        )));
    }
    core(p.trajectories.check_fits(rs[0], qs[0]))?;
    let (front, ttype) = (p.front_end(), p.template_type);
    let rt = make(py, &r, front, ttype, p.columns(), ex)?;
    let qt = make(py, &q, front, ttype, p.columns(), ex)?;
    let d = rt.len() / rs[0];
    let src = core(TemplateDifferences::new(rt.as_ref(), qt.as_ref(), d, p))?;
    Run::new(p, keep_matrices, max_memory, ex, progress).on(py, &src)
}

/// match_templates(reference, query, params, keep_matrices, max_memory, simd, n_threads, progress=None)
/// --
///
/// Difference matrix, normalisation, search and selection from templates
/// ``reference [N, D]`` and ``query [M, D]`` (both of ``params.template_dtype``), in
/// blocks as in ``match_frames``.
#[pyfunction]
#[pyo3(signature = (reference, query, params, keep_matrices, max_memory, simd, n_threads, progress=None))]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn match_templates<'py>(
    py: Python<'py>,
    reference: &Bound<'py, PyAny>,
    query: &Bound<'py, PyAny>,
    params: &Bound<'py, CompiledParams>,
    keep_matrices: bool,
    max_memory: usize,
    simd: &str,
    n_threads: usize,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let ex = Exec::new(simd, n_threads)?;
    let p = params.get().params();
    let dtype = Some(p.template_type);
    let r = TemplatesArg::non_empty(reference, "reference", dtype)?;
    let q = TemplatesArg::non_empty(query, "query", dtype)?;
    let d = same_width(&r, &q)?;
    r.with("reference", true, |refs| {
        q.with("query", true, |queries| {
            let src = core(TemplateDifferences::new(refs, queries, d, p))?;
            Run::new(p, keep_matrices, max_memory, ex, progress).on(py, &src)
        })
    })
}

/// match_matrix(matrix, params, keep_matrices, max_memory, simd, n_threads, progress=None)
/// --
///
/// Normalisation, search and selection on a user difference matrix ``[N, M]``
/// (rows = reference, finite float32/float64, any memory order, lower = more similar),
/// read in place block by block.
#[pyfunction]
#[pyo3(signature = (matrix, params, keep_matrices, max_memory, simd, n_threads, progress=None))]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn match_matrix<'py>(
    py: Python<'py>,
    matrix: &Bound<'py, PyAny>,
    params: &Bound<'py, CompiledParams>,
    keep_matrices: bool,
    max_memory: usize,
    simd: &str,
    n_threads: usize,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let ex = Exec::new(simd, n_threads)?;
    let p = params.get().params();
    let arg: MatrixArg<'py> = matrix.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "matrix: expected a 2-D float32 or float64 numpy array, got {}",
            describe(matrix)
        ))
    })?;
    let run = Run::new(p, keep_matrices, max_memory, ex, progress);
    let limit = p.enhance.max_input();
    fn non_empty<T: numpy::Element>(a: &PyReadonlyArray2<'_, T>) -> PyResult<()> {
        let (n, m) = (a.shape()[0], a.shape()[1]);
        if n == 0 || m == 0 {
            return Err(shape_error(format!(
                "matrix: expected a non-empty [N, M] matrix, got shape [{n}, {m}]"
            )));
        }
        Ok(())
    }
    match &arg {
        MatrixArg::F32(a) => {
            non_empty(a)?;
            run.on(
                py,
                &MatrixDifferences {
                    cells: &ViewCells(a.as_array()),
                    limit,
                },
            )
        }
        MatrixArg::F64(a) => {
            non_empty(a)?;
            run.on(
                py,
                &MatrixDifferences {
                    cells: &ViewCells(a.as_array()),
                    limit,
                },
            )
        }
    }
}

/// match_descriptors(reference, query, metric, params, keep_matrices, max_memory, simd, n_threads, progress=None)
/// --
///
/// The pipeline on float descriptors ``reference [N, K]`` and ``query [M, K]``: the
/// distances of ``metric`` (see ``distance_matrix``) computed block by block, then
/// normalised and searched as in ``match_matrix``.
#[pyfunction]
#[pyo3(signature = (reference, query, metric, params, keep_matrices, max_memory, simd, n_threads, progress=None))]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn match_descriptors<'py>(
    py: Python<'py>,
    reference: &Bound<'py, PyAny>,
    query: &Bound<'py, PyAny>,
    metric: &str,
    params: &Bound<'py, CompiledParams>,
    keep_matrices: bool,
    max_memory: usize,
    simd: &str,
    n_threads: usize,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let ex = Exec::new(simd, n_threads)?;
    let p = params.get().params();
    let metric = core(Metric::parse(metric))?;
    with_descriptors(reference, query, metric, true, |src, _, _| {
        Run::new(p, keep_matrices, max_memory, ex, progress).on(py, src)
    })
}
