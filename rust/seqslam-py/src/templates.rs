//! Templates as arguments (one extraction for every function that takes them) and as
//! results (templates made from frames).

use crate::args::{contiguous2, contiguous3, describe, frame_shape, FramesArg};
use crate::errors::{core, shape_error};
use crate::run::{compute_blocked, Exec};
use numpy::{
    PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use seqslam_core::params::{FrontEnd, TemplateType};
use seqslam_core::patch::Pixel;
use seqslam_core::stages;
use seqslam_core::templates::{Templates, TemplatesRef};
use seqslam_core::values::{check_values, MAX_VALUE};

/// Templates `[N, D]` of one of the template dtypes, borrowed from numpy.
#[derive(FromPyObject)]
pub enum TemplatesArg<'py> {
    U8(PyReadonlyArray2<'py, u8>),
    F32(PyReadonlyArray2<'py, f32>),
}

impl<'py> TemplatesArg<'py> {
    /// `obj` as templates named `name`: of `dtype` when given (the parameters' template
    /// dtype), else uint8 or float32.
    pub fn of(obj: &Bound<'py, PyAny>, name: &str, dtype: Option<TemplateType>) -> PyResult<Self> {
        let want = match dtype {
            Some(TemplateType::U8) => "uint8",
            Some(TemplateType::F32) => "float32",
            None => "uint8 or float32",
        };
        let bad = || {
            PyTypeError::new_err(format!(
                "{name}: expected a 2-D {want} array of templates [N, D], got {}",
                describe(obj)
            ))
        };
        let t: TemplatesArg<'py> = obj.extract().map_err(|_| bad())?;
        match (dtype, &t) {
            (Some(TemplateType::U8), TemplatesArg::F32(_))
            | (Some(TemplateType::F32), TemplatesArg::U8(_)) => Err(bad()),
            _ => Ok(t),
        }
    }

    /// As [`TemplatesArg::of`], refusing empty templates.
    pub fn non_empty(
        obj: &Bound<'py, PyAny>,
        name: &str,
        dtype: Option<TemplateType>,
    ) -> PyResult<Self> {
        let t = Self::of(obj, name, dtype)?;
        let (n, d) = t.shape();
        if n == 0 || d == 0 {
            return Err(shape_error(format!(
                "{name}: expected non-empty templates [N, D], got [{n}, {d}]"
            )));
        }
        Ok(t)
    }

    /// `(templates, values per template)`.
    pub fn shape(&self) -> (usize, usize) {
        let s = match self {
            TemplatesArg::U8(a) => a.shape(),
            TemplatesArg::F32(a) => a.shape(),
        };
        (s[0], s[1])
    }

    /// The storage of these templates.
    pub fn template_type(&self) -> TemplateType {
        match self {
            TemplatesArg::U8(_) => TemplateType::U8,
            TemplatesArg::F32(_) => TemplateType::F32,
        }
    }

    /// Whether both are of the same dtype.
    pub fn same_dtype(&self, other: &TemplatesArg<'_>) -> bool {
        matches!(
            (self, other),
            (TemplatesArg::U8(_), TemplatesArg::U8(_))
                | (TemplatesArg::F32(_), TemplatesArg::F32(_))
        )
    }

    /// Calls `f` with the templates as one contiguous slice (borrowed when the array is
    /// contiguous, else copied); float32 values are checked first (finite, magnitude
    /// <= `MAX_VALUE`) when `checked`.
    pub fn with<R>(
        &self,
        name: &str,
        checked: bool,
        f: impl FnOnce(TemplatesRef<'_>) -> PyResult<R>,
    ) -> PyResult<R> {
        match self {
            TemplatesArg::U8(a) => {
                let v = a.as_array();
                f(TemplatesRef::U8(&contiguous2(&v, name)?))
            }
            TemplatesArg::F32(a) => {
                let v = a.as_array();
                let s = contiguous2(&v, name)?;
                if checked {
                    core(check_values(
                        &s,
                        self.shape().1,
                        name,
                        "[template, value]",
                        MAX_VALUE,
                    ))?;
                }
                f(TemplatesRef::F32(&s))
            }
        }
    }
}

/// Checks that the query templates have the reference's width; that width.
pub fn same_width(r: &TemplatesArg<'_>, q: &TemplatesArg<'_>) -> PyResult<usize> {
    let ((_, d), (_, dq)) = (r.shape(), q.shape());
    if d != dq {
        return Err(shape_error(format!(
            "query: expected templates of the reference's {d} values, got {dq}"
        )));
    }
    Ok(d)
}

/// One template `[D]` of one of the template dtypes, copied.
pub fn one_template(obj: &Bound<'_, PyAny>) -> PyResult<Templates> {
    #[derive(FromPyObject)]
    enum One<'py> {
        U8(PyReadonlyArray1<'py, u8>),
        F32(PyReadonlyArray1<'py, f32>),
    }
    let t: One<'_> = obj.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "template: expected a 1-D uint8 or float32 array, got {}",
            describe(obj)
        ))
    })?;
    Ok(match t {
        One::U8(a) => Templates::U8(a.as_array().to_vec()),
        One::F32(a) => {
            let v = a.as_array().to_vec();
            core(check_values(
                &v,
                v.len().max(1),
                "template",
                "[0, value]",
                f64::MAX,
            ))?;
            Templates::F32(v)
        }
    })
}

/// Templates of `frames` (any accepted pixel dtype) by `front`, stored as `ttype`,
/// column-major with `columns` (`Params::columns`).
pub fn make<T: Pixel + numpy::Element + Into<f64>>(
    py: Python<'_>,
    a: &PyReadonlyArray3<'_, T>,
    front: FrontEnd,
    ttype: TemplateType,
    columns: bool,
    ex: Exec,
) -> PyResult<Templates> {
    let shape = frame_shape(a.shape());
    let view = a.as_array();
    let data = contiguous3(&view, "frames")?;
    // uint8 pixels are always finite: only wider pixel types are scanned.
    if T::bytes(&data).is_none() {
        core(check_values(
            &data,
            shape.pixels(),
            "frames",
            "[frame, pixel]",
            f64::MAX,
        ))?;
    }
    compute_blocked(py, None, |tick| {
        stages::make_templates(
            &data, shape, front, ttype, columns, ex.level, ex.threads, tick,
        )
    })
}

/// Templates `[N, D]` of any frames argument as a numpy array.
pub fn make_array<'py>(
    py: Python<'py>,
    frames: &Bound<'py, PyAny>,
    front: FrontEnd,
    ttype: TemplateType,
    columns: bool,
    ex: Exec,
) -> PyResult<Bound<'py, PyAny>> {
    let (out, n) = match &FramesArg::of(frames)? {
        FramesArg::U8(a) => (make(py, a, front, ttype, columns, ex)?, a.shape()[0]),
        FramesArg::F32(a) => (make(py, a, front, ttype, columns, ex)?, a.shape()[0]),
        FramesArg::F64(a) => (make(py, a, front, ttype, columns, ex)?, a.shape()[0]),
    };
    let d = out.len().checked_div(n).unwrap_or(0);
    Ok(match out {
        Templates::U8(v) => PyArray1::from_vec(py, v).reshape([n, d])?.into_any(),
        Templates::F32(v) => PyArray1::from_vec(py, v).reshape([n, d])?.into_any(),
    })
}
