//! Core results as Python objects.

use crate::args::column;
use numpy::PyReadonlyArray1;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};
use seqslam_core::blocked::Output;
use seqslam_core::job::JobResult;
use seqslam_core::search::Matches;
use seqslam_core::select::Partial;

/// A query-major buffer `[n_query, n_ref]` as the user's `[n_ref, n_query]` array (a
/// transposed view, no copy).
pub fn matrix_to_py<'py>(
    py: Python<'py>,
    qmajor: Vec<f32>,
    n_query: usize,
    n_ref: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let a = PyArray1::from_vec(py, qmajor).reshape([n_query, n_ref])?;
    Ok(a.transpose()?.into_any())
}

/// Per-query matches (and the kept matrices) as a dict of arrays.
pub fn output_to_py<'py>(
    py: Python<'py>,
    out: Output,
    n_query: usize,
    n_ref: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = matches_to_py(py, out.matches)?;
    if let Some(raw) = out.difference {
        d.set_item("difference", matrix_to_py(py, raw, n_query, n_ref)?)?;
    }
    if let Some(dd) = out.normalised {
        d.set_item("normalised", matrix_to_py(py, dd, n_query, n_ref)?)?;
    }
    if let Some(shift) = out.shift {
        d.set_item("shift", PyArray1::from_vec(py, shift))?;
    }
    Ok(d)
}

/// Per-query matches as a dict of arrays.
pub fn matches_to_py(py: Python<'_>, m: Matches) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("reference_index", PyArray1::from_vec(py, m.reference_index))?;
    d.set_item("velocity", PyArray1::from_vec(py, m.velocity))?;
    d.set_item("score", PyArray1::from_vec(py, m.score))?;
    d.set_item("ratio", PyArray1::from_vec(py, m.ratio))?;
    d.set_item("matched", PyArray1::from_vec(py, m.matched))?;
    Ok(d)
}

/// A job's per-query partials as a dict of arrays (`edges [n, per query]`).
pub fn partials_to_py(py: Python<'_>, res: JobResult) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    let p = &res.partials;
    let col = |f: fn(&Partial) -> f32| p.iter().map(f).collect::<Vec<f32>>();
    d.set_item(
        "anchor",
        PyArray1::from_vec(py, p.iter().map(|x| x.anchor as i64).collect()),
    )?;
    d.set_item("score", PyArray1::from_vec(py, col(|x| x.score)))?;
    d.set_item(
        "velocity",
        PyArray1::from_vec(py, p.iter().map(|x| x.velocity).collect()),
    )?;
    d.set_item("second", PyArray1::from_vec(py, col(|x| x.second)))?;
    d.set_item("middle", PyArray1::from_vec(py, col(|x| x.middle)))?;
    let per_query = res.edges.len() / p.len().max(1);
    d.set_item(
        "edges",
        PyArray1::from_vec(py, res.edges).reshape([p.len(), per_query])?,
    )?;
    Ok(d)
}

/// The per-query arrays of a match function's dict as the core's [`Matches`] (`name` names
/// the dict in errors).
pub fn matches_of(d: &Bound<'_, PyDict>, name: &str) -> PyResult<Matches> {
    fn col<'py, T: numpy::Element + Copy>(
        d: &Bound<'py, PyDict>,
        name: &str,
        key: &str,
    ) -> PyResult<Vec<T>> {
        let a: PyReadonlyArray1<'py, T> = d
            .get_item(key)?
            .ok_or_else(|| crate::errors::shape_error(format!("{name}: a result without {key:?}")))?
            .extract()?;
        column(&a, key)
    }
    Ok(Matches {
        reference_index: col(d, name, "reference_index")?,
        velocity: col(d, name, "velocity")?,
        score: col(d, name, "score")?,
        ratio: col(d, name, "ratio")?,
        matched: col(d, name, "matched")?,
    })
}
