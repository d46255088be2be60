//! Extraction of the array arguments that are not templates: frames, float matrices and
//! descriptors, with the error that names the argument and what it expected.

use crate::errors::{core, invalid_error, shape_error};
use numpy::ndarray::{ArrayView2, ArrayView3};
use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use seqslam_core::alloc::try_collect;
use seqslam_core::descriptors::Metric;
use seqslam_core::differences::{Cells, DescriptorDifferences};
use seqslam_core::frames::FrameShape;
use seqslam_core::values::{check_values, MAX_VALUE};
use std::borrow::Cow;

/// What `obj` is, for messages: `a 2-D array of uint8`, or its type name.
pub fn describe(obj: &Bound<'_, PyAny>) -> String {
    match (obj.getattr("dtype"), obj.getattr("ndim")) {
        (Ok(d), Ok(n)) => format!("a {n}-D array of {d}"),
        _ => obj
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_default(),
    }
}

/// A contiguous row-major copy of a 2-D view (allocated fallibly, `MemoryError` naming
/// `name`), or the view itself when it already is one.
pub fn contiguous2<'a, T: Clone>(a: &'a ArrayView2<'a, T>, name: &str) -> PyResult<Cow<'a, [T]>> {
    Ok(match a.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(core(try_collect(a.iter().cloned(), a.len(), name))?),
    })
}

/// A 1-D array as a vector (any memory order), allocated fallibly (`MemoryError` naming
/// `name`).
pub fn column<T: numpy::Element + Copy>(
    a: &PyReadonlyArray1<'_, T>,
    name: &str,
) -> PyResult<Vec<T>> {
    let v = a.as_array();
    core(try_collect(v.iter().copied(), v.len(), name))
}

/// As [`contiguous2`] for a 3-D view.
pub fn contiguous3<'a, T: Clone>(a: &'a ArrayView3<'a, T>, name: &str) -> PyResult<Cow<'a, [T]>> {
    Ok(match a.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(core(try_collect(a.iter().cloned(), a.len(), name))?),
    })
}

/// The shape of a `[N, H, W]` array.
pub fn frame_shape(dims: &[usize]) -> FrameShape {
    FrameShape {
        n: dims[0],
        height: dims[1],
        width: dims[2],
    }
}

/// Frames `[N, H, W]` of one of the accepted pixel dtypes.
#[derive(FromPyObject)]
pub enum FramesArg<'py> {
    U8(PyReadonlyArray3<'py, u8>),
    F32(PyReadonlyArray3<'py, f32>),
    F64(PyReadonlyArray3<'py, f64>),
}

impl<'py> FramesArg<'py> {
    /// The `frames` argument of the template functions.
    pub fn of(frames: &Bound<'py, PyAny>) -> PyResult<Self> {
        frames.extract().map_err(|_| {
            PyTypeError::new_err(format!(
                "frames: expected a 3-D uint8, float32 or float64 numpy array [N, H, W], got {}",
                describe(frames)
            ))
        })
    }
}

/// uint8 grey frames `[N, H, W]` (the whole pipeline's input).
pub fn frames_u8<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<PyReadonlyArray3<'py, u8>> {
    obj.extract::<PyReadonlyArray3<'py, u8>>().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a 3-D uint8 numpy array [N, H, W] of grey frames, got {}",
            describe(obj)
        ))
    })
}

/// A float matrix as float32 (float64 is converted; a finite value beyond float32's range
/// is refused), any memory order.
pub fn float_matrix<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<PyReadonlyArray2<'py, f32>> {
    if let Ok(a) = obj.extract::<PyReadonlyArray2<'py, f32>>() {
        return Ok(a);
    }
    if let Ok(wide) = obj.extract::<PyReadonlyArray2<'py, f64>>() {
        if let Some(((r, c), v)) = wide
            .as_array()
            .indexed_iter()
            .find(|(_, v)| v.is_finite() && v.abs() > f32::MAX as f64)
        {
            return Err(invalid_error(format!(
                "{name}: expected values within float32's range, found {v} at [{r}, {c}]"
            )));
        }
        let a = obj.call_method1("astype", ("float32",))?;
        return Ok(a.extract::<PyReadonlyArray2<'py, f32>>()?);
    }
    Err(PyTypeError::new_err(format!(
        "{name}: expected a 2-D float32 or float64 numpy array, got {}",
        describe(obj)
    )))
}

/// A user difference matrix `[n_ref, n_query]` (float32/float64, any order) as the core's
/// owned query-major buffer, with `(n_ref, n_query)`.
pub fn user_matrix(obj: &Bound<'_, PyAny>) -> PyResult<(Vec<f32>, usize, usize)> {
    let a = float_matrix(obj, "matrix")?;
    let (n, m) = (a.shape()[0], a.shape()[1]);
    if n == 0 || m == 0 {
        return Err(shape_error(format!(
            "matrix: expected a non-empty [N, M] matrix, got shape [{n}, {m}]"
        )));
    }
    let view = a.as_array();
    let t = view.t();
    Ok((
        core(try_collect(t.iter().copied(), t.len(), "matrix"))?,
        n,
        m,
    ))
}

/// A difference matrix `[N, M]` of one of the accepted float dtypes, read in place.
#[derive(FromPyObject)]
pub enum MatrixArg<'py> {
    F32(PyReadonlyArray2<'py, f32>),
    F64(PyReadonlyArray2<'py, f64>),
}

/// A numpy view read by the core's [`Cells`] (rows = reference, columns = query).
pub struct ViewCells<'a, T>(pub ArrayView2<'a, T>);

impl<T: Copy + Into<f64> + Sync> Cells for ViewCells<'_, T> {
    fn shape(&self) -> (usize, usize) {
        (self.0.shape()[0], self.0.shape()[1])
    }

    fn cell(&self, r: usize, q: usize) -> f64 {
        self.0[[r, q]].into()
    }
}

/// Calls `f` with the distances of `metric` between float descriptors `reference [N, K]`
/// and `query [M, K]` (float32, or float64 converted; values checked) and `(N, M)`;
/// `non_empty` refuses empty sets.
pub fn with_descriptors<'py, R>(
    reference: &Bound<'py, PyAny>,
    query: &Bound<'py, PyAny>,
    metric: Metric,
    non_empty: bool,
    f: impl FnOnce(&DescriptorDifferences<'_>, usize, usize) -> PyResult<R>,
) -> PyResult<R> {
    let (r, q) = (
        float_matrix(reference, "reference")?,
        float_matrix(query, "query")?,
    );
    let (n, k) = (r.shape()[0], r.shape()[1]);
    let (m, kq) = (q.shape()[0], q.shape()[1]);
    if non_empty && (n == 0 || m == 0 || k == 0) {
        return Err(shape_error(format!(
            "reference, query: expected non-empty descriptors, got [{n}, {k}] and [{m}, {kq}]"
        )));
    }
    if kq != k {
        return Err(shape_error(format!(
            "query: expected descriptors of dimension {k} like the reference, got {kq}"
        )));
    }
    let (rv, qv) = (r.as_array(), q.as_array());
    let (rs, qs) = (contiguous2(&rv, "reference")?, contiguous2(&qv, "query")?);
    let axes = "[descriptor, dimension]";
    core(check_values(&rs, k, "reference", axes, MAX_VALUE))?;
    core(check_values(&qs, k, "query", axes, MAX_VALUE))?;
    let src = core(DescriptorDifferences::new(&rs, &qs, k, metric))?;
    f(&src, n, m)
}
