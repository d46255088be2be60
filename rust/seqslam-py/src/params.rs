//! The parameter dictionary of `seqslam_rs.Params.to_core()` read into the core's
//! [`Settings`], compiled once into a `CompiledParams`.

use crate::errors::{core, invalid_error};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};
use seqslam_core::params::{Named, Params, Settings};

/// The value of `key` of `d`, of type `T`.
fn get<'py, T>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<T>
where
    T: for<'a> FromPyObject<'a, 'py>,
    for<'a> <T as FromPyObject<'a, 'py>>::Error: Into<PyErr>,
{
    d.get_item(key)?
        .ok_or_else(|| invalid_error(format!("params: missing key {key:?}")))?
        .extract::<T>()
        .map_err(|e| PyTypeError::new_err(format!("params.{key}: {}", Into::<PyErr>::into(e))))
}

/// The value of the named parameter `key` of `d` (its names are the core's, [`Named`]).
fn named<T: Named>(d: &Bound<'_, PyDict>, key: &str) -> PyResult<T> {
    core(T::parse(&get::<String>(d, key)?))
}

/// The settings of the dictionary (every key is required).
fn settings(d: &Bound<'_, PyDict>) -> PyResult<Settings> {
    Ok(Settings {
        features: named(d, "features")?,
        hog_cell: get(d, "hog_cell")?,
        hog_bins: get(d, "hog_bins")?,
        hog_block: get(d, "hog_block")?,
        patch_hog_frame: get(d, "patch_hog_frame")?,
        patch_size: get(d, "patch_size")?,
        patch_mode: named(d, "patch_mode")?,
        template_type: named(d, "template_dtype")?,
        sad_scale: named(d, "sad_scale")?,
        r_window: get(d, "r_window")?,
        enhance: named(d, "enhance")?,
        eps: get(d, "eps")?,
        q_window: get(d, "q_window")?,
        window: named(d, "window")?,
        ds: get(d, "ds")?,
        ds_min: get(d, "ds_min")?,
        vmin: get(d, "vmin")?,
        vmax: get(d, "vmax")?,
        vstep: get(d, "vstep")?,
        v_av: get(d, "v_av")?,
        score: named(d, "score")?,
        criterion: named(d, "criterion")?,
        threshold: get(d, "threshold")?,
        r_exclude: get(d, "r_exclude")?,
        candidates: get(d, "candidates")?,
        max_shift: get(d, "max_shift")?,
        shift_penalty: get(d, "shift_penalty")?,
        shift_step: get(d, "shift_step")?,
        shift_frame: get(d, "shift_frame")?,
    })
}

/// The parameters compiled once: the dict of ``seqslam_rs.Params.to_core()`` parsed and
/// validated by the core when a ``Params`` is made (``Params.compiled``), then passed to
/// every call instead of being parsed again.
#[pyclass(frozen, module = "seqslam_rs._core")]
pub struct CompiledParams {
    params: Params,
}

impl CompiledParams {
    /// The core's parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }
}

#[pymethods]
impl CompiledParams {
    #[new]
    fn new(params: &Bound<'_, PyDict>) -> PyResult<Self> {
        Ok(CompiledParams {
            params: core(settings(params)?.compile())?,
        })
    }
}
