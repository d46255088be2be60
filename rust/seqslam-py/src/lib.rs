//! Thin pyo3 adapter over `seqslam-core`: checks dtypes and shapes, borrows numpy arrays,
//! releases the GIL while the core computes, and turns core errors into `ValueError`.
//! No algorithm lives here.

use numpy::ndarray::{ArrayView2, ArrayView3};
use numpy::{
    PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};
use seqslam_core::alloc::try_collect;
use seqslam_core::blocked;
use seqslam_core::differences::{DescriptorDifferences, Differences, TemplateDifferences};
use seqslam_core::enhance::EnhanceMode;
use seqslam_core::frames::FrameShape;
use seqslam_core::hog::HogParams;
use seqslam_core::job::{Job, JobResult, Progress};
use seqslam_core::online::{Mode, Online, Search, Tracking};
use seqslam_core::params::{
    CriterionKind, EnhanceKind, FeatureKind, FrontEnd, Named, Params, SadScale, TemplateType,
};
use seqslam_core::patch::PatchMode;
use seqslam_core::search::{Score, SearchOptions, Trajectories, Window};
use seqslam_core::select::{Partial, ShardPart};
use seqslam_core::stages;
use seqslam_core::templates::{Templates, TemplatesRef};
use seqslam_core::{Error, ErrorKind, Isa, SimdLevel};
use std::borrow::Cow;
use std::sync::Mutex;

/// One online step as Python sees it: `(reference_index, velocity, score, ratio, matched)`.
type StepResult = (i64, f32, f32, f32, bool);

/// A core error as a Python exception (the orphan rule forbids `From<Error> for PyErr`).
struct CoreError(Error);

impl From<CoreError> for PyErr {
    fn from(e: CoreError) -> PyErr {
        error_of_kind(e.0.kind, e.0.to_string())
    }
}

/// The one mapping of error kinds to exceptions: the class of `seqslam_rs.errors` for
/// `kind` (each subclasses ValueError, MemoryError or KeyboardInterrupt), with `message`.
fn error_of_kind(kind: ErrorKind, message: impl Into<String>) -> PyErr {
    let class = match kind {
        ErrorKind::Invalid => "InvalidParameter",
        ErrorKind::Shape => "ShapeError",
        ErrorKind::TooShort => "SequenceTooShort",
        ErrorKind::Unsupported => "UnsupportedInstructionSet",
        ErrorKind::OutOfMemory => "OutOfMemory",
        ErrorKind::Interrupted => "Interrupted",
    };
    let message = message.into();
    Python::attach(|py| {
        match py
            .import("seqslam_rs.errors")
            .and_then(|m| m.getattr(class))
            .and_then(|c| c.call1((message,)))
        {
            Ok(exc) => PyErr::from_value(exc),
            Err(err) => err,
        }
    })
}

/// An array of the wrong shape, or arrays that do not fit together.
fn shape_error(message: impl Into<String>) -> PyErr {
    error_of_kind(ErrorKind::Shape, message)
}

/// A value outside what the argument accepts.
fn invalid_error(message: impl Into<String>) -> PyErr {
    error_of_kind(ErrorKind::Invalid, message)
}

/// Runs `f` without the GIL; a core error becomes its exception ([`error_of_kind`]), a
/// panic `RuntimeError`.
fn compute<T: Send>(py: Python<'_>, f: impl FnOnce() -> Result<T, Error> + Send) -> PyResult<T> {
    let out = py.detach(|| std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
    match out {
        Ok(r) => r.map_err(|e| CoreError(e).into()),
        Err(_) => Err(PyRuntimeError::new_err(
            "internal error in the seqslam_rs core (please report it)",
        )),
    }
}

/// As [`compute`] for a blocked run: between blocks the core calls back with
/// `(done, total)`; the callback checks for Ctrl-C and calls `progress` (a Python callable)
/// with the GIL held. A Python error there stops the run and is raised as it is.
fn compute_blocked<T: Send>(
    py: Python<'_>,
    progress: Option<Py<PyAny>>,
    f: impl FnOnce(Progress<'_>) -> Result<T, Error> + Send,
) -> PyResult<T> {
    let stash: Mutex<Option<PyErr>> = Mutex::new(None);
    let out = compute(py, || {
        let mut tick = |done: usize, total: usize| -> Result<(), Error> {
            Python::attach(|py| -> PyResult<()> {
                py.check_signals()?;
                if let Some(cb) = &progress {
                    cb.call1(py, (done, total))?;
                }
                Ok(())
            })
            .map_err(|e| {
                *stash.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                Error::interrupted()
            })
        };
        f(&mut tick)
    });
    if let Some(e) = stash.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    out
}

fn simd(level: &str) -> PyResult<SimdLevel> {
    let parsed = Isa::parse(level, "simd").map_err(CoreError)?;
    Ok(SimdLevel::resolve(parsed).map_err(CoreError)?)
}

fn threads(n: usize) -> PyResult<usize> {
    Ok(seqslam_core::threads::check_threads(n).map_err(CoreError)?)
}

/// A row-major copy of a view, allocated fallibly (`MemoryError` naming `name`).
fn copy2<T: Clone>(a: &ArrayView2<'_, T>, name: &str) -> PyResult<Vec<T>> {
    Ok(try_collect(a.iter().cloned(), a.len(), name).map_err(CoreError)?)
}

/// A contiguous row-major copy of a view (see [`copy2`]), or the view itself when it
/// already is one.
fn contiguous2<'a, T: Clone>(a: &'a ArrayView2<'a, T>, name: &str) -> PyResult<Cow<'a, [T]>> {
    Ok(match a.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(copy2(a, name)?),
    })
}

fn contiguous3<'a, T: Clone>(a: &'a ArrayView3<'a, T>, name: &str) -> PyResult<Cow<'a, [T]>> {
    Ok(match a.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(try_collect(a.iter().cloned(), a.len(), name).map_err(CoreError)?),
    })
}

/// The transpose of a user `[n_ref, n_query]` matrix as an owned query-major buffer.
fn query_major(a: ArrayView2<'_, f32>, name: &str) -> PyResult<Vec<f32>> {
    let t = a.t();
    Ok(try_collect(t.iter().copied(), t.len(), name).map_err(CoreError)?)
}

/// A user difference matrix `[n_ref, n_query]` (float32/float64, any order) as the core's
/// owned query-major buffer, with `(n_ref, n_query)`.
fn user_matrix(obj: &Bound<'_, PyAny>) -> PyResult<(Vec<f32>, usize, usize)> {
    let a = float_matrix(obj, "matrix")?;
    let (n, m) = (a.shape()[0], a.shape()[1]);
    if n == 0 || m == 0 {
        return Err(shape_error(format!(
            "matrix: expected a non-empty [N, M] matrix, got shape [{n}, {m}]"
        )));
    }
    Ok((query_major(a.as_array(), "matrix")?, n, m))
}

/// Rejects non-finite values of a row-major buffer with `row_len` values per row,
/// naming the position as `[row, column]` (callers pass the user's orientation).
fn check_finite<T: Copy + Into<f64>>(
    values: &[T],
    row_len: usize,
    name: &str,
    axes: &str,
) -> PyResult<()> {
    check_values(values, row_len, name, axes, f64::MAX)
}

/// Largest magnitude of a template or descriptor value: sums of differences over any
/// template length then stay far inside float32 (z-scores are below 10).
const MAX_VALUE: f64 = 1e18;

/// As [`check_finite`], also refusing magnitudes above `limit`.
fn check_values<T: Copy + Into<f64>>(
    values: &[T],
    row_len: usize,
    name: &str,
    axes: &str,
    limit: f64,
) -> PyResult<()> {
    if let Some(i) = values.iter().position(|&v| {
        let x: f64 = v.into();
        x.is_nan() || x.abs() > limit
    }) {
        let (r, c) = (i / row_len.max(1), i % row_len.max(1));
        let bound = if limit < f64::MAX {
            format!(" of magnitude <= {limit:e}")
        } else {
            String::new()
        };
        return Err(invalid_error(format!(
            "{name}: expected finite values{bound}, found {} at {axes} [{r}, {c}]",
            values[i].into()
        )));
    }
    Ok(())
}

/// The bound of a magnitude limit for messages ("" when it is float32's own range).
fn magnitude(limit: f32) -> String {
    if limit < f32::MAX {
        format!(
            " of magnitude <= {limit:e} (what the openseqslam normalisation computes in float32)"
        )
    } else {
        String::new()
    }
}

/// As [`check_finite`] for a query-major buffer `[n_query, n_ref]` of a user `[n_ref, n_query]`
/// matrix, also refusing magnitudes above `limit`: the position is reported as
/// `[reference, query]`.
fn check_finite_matrix(qm: &[f32], n_ref: usize, name: &str, limit: f32) -> PyResult<()> {
    if let Some(i) = qm.iter().position(|v| !v.is_finite() || v.abs() > limit) {
        return Err(invalid_error(format!(
            "{name}: expected finite values{}, found {} at [reference, query] = [{}, {}]",
            magnitude(limit),
            qm[i],
            i % n_ref.max(1),
            i / n_ref.max(1)
        )));
    }
    Ok(())
}

/// A float matrix as float32 (float64 is converted), any memory order.
fn float_matrix<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<PyReadonlyArray2<'py, f32>> {
    if let Ok(a) = obj.extract::<PyReadonlyArray2<'py, f32>>() {
        return Ok(a);
    }
    if let Ok(wide) = obj.extract::<PyReadonlyArray2<'py, f64>>() {
        // A finite value beyond float32 would become inf (a cell never matched): refused.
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

fn describe(obj: &Bound<'_, PyAny>) -> String {
    match (obj.getattr("dtype"), obj.getattr("ndim")) {
        (Ok(d), Ok(n)) => format!("a {n}-D array of {d}"),
        _ => obj
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_default()
            .to_string(),
    }
}

fn matrix_to_py<'py>(
    py: Python<'py>,
    qmajor: Vec<f32>,
    n_query: usize,
    n_ref: usize,
) -> PyResult<Bound<'py, PyAny>> {
    // The buffer is [n_query, n_ref]; its transpose is the user's [n_ref, n_query] view.
    let a = PyArray1::from_vec(py, qmajor).reshape([n_query, n_ref])?;
    Ok(a.transpose()?.into_any())
}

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

fn choice<'a>(key: &str, value: &str, options: &[&'a str]) -> PyResult<&'a str> {
    options
        .iter()
        .copied()
        .find(|o| *o == value)
        .ok_or_else(|| invalid_error(format!("{key}: expected one of {options:?}, got {value:?}")))
}

/// The value of the named parameter `key` of `d` (its names are the core's, [`Named`]).
fn named<T: Named>(d: &Bound<'_, PyDict>, key: &str) -> PyResult<T> {
    Ok(T::parse(&get::<String>(d, key)?).map_err(CoreError)?)
}

/// Compiles the Python parameter dictionary (see `seqslam_rs.Params.to_core`) into the
/// core's validated [`Params`].
fn parse_params(d: &Bound<'_, PyDict>) -> PyResult<Params> {
    let patch_mode: PatchMode = named(d, "patch_mode")?;
    let template_type: TemplateType = named(d, "template_dtype")?;
    let sad_scale: SadScale = named(d, "sad_scale")?;
    let r_window: usize = get(d, "r_window")?;
    let enhance = named::<EnhanceKind>(d, "enhance")?.with_eps(get(d, "eps")?);
    let window: Window = named(d, "window")?;
    let ds_min: usize = get(d, "ds_min")?;
    let trajectories = Trajectories::new(
        window,
        get(d, "ds")?,
        get(d, "vmin")?,
        get(d, "vmax")?,
        get(d, "vstep")?,
        get(d, "v_av")?,
    )
    .and_then(|t| {
        // ds_min = 0: every sequence is whole (ds frames).
        let min_len = if ds_min == 0 { t.len() } else { ds_min };
        t.with_min_len(min_len)
    })
    .map_err(CoreError)?;
    let score: Score = named(d, "score")?;
    let criterion = named::<CriterionKind>(d, "criterion")?.with_threshold(
        get(d, "threshold")?,
        get(d, "ds")?,
        score,
    );
    let r_exclude: usize = get(d, "r_exclude")?;
    let q_window: usize = get(d, "q_window")?;
    let hog = match named::<FeatureKind>(d, "features")? {
        FeatureKind::Patch => None,
        FeatureKind::Hog => Some(HogParams {
            cell: get(d, "hog_cell")?,
            bins: get(d, "hog_bins")?,
            block: get(d, "hog_block")?,
        }),
    };
    let params = Params {
        hog,
        patch_size: get(d, "patch_size")?,
        patch_mode,
        template_type,
        sad_scale,
        r_window,
        enhance,
        q_window,
        trajectories,
        search: SearchOptions {
            score,
            exclusion_half: r_exclude / 2,
            // The search reads the cells of the last normalisation.
            floor_cell: if q_window > 0 {
                seqslam_core::across::cell_floor(q_window)
            } else {
                enhance.cell_floor(r_window)
            },
            criterion,
        },
        candidates: get(d, "candidates")?,
    };
    params.validate().map_err(CoreError)?;
    Ok(params)
}

fn matches_to_py<'py>(
    py: Python<'py>,
    out: blocked::Output,
    n_query: usize,
    n_ref: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let m = out.matches;
    d.set_item("reference_index", PyArray1::from_vec(py, m.reference_index))?;
    d.set_item("velocity", PyArray1::from_vec(py, m.velocity))?;
    d.set_item("score", PyArray1::from_vec(py, m.score))?;
    d.set_item("ratio", PyArray1::from_vec(py, m.ratio))?;
    d.set_item("matched", PyArray1::from_vec(py, m.matched))?;
    if let Some(raw) = out.difference {
        d.set_item("difference", matrix_to_py(py, raw, n_query, n_ref)?)?;
    }
    if let Some(dd) = out.normalised {
        d.set_item("normalised", matrix_to_py(py, dd, n_query, n_ref)?)?;
    }
    Ok(d)
}

fn frames_u8<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<PyReadonlyArray3<'py, u8>> {
    obj.extract::<PyReadonlyArray3<'py, u8>>().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a 3-D uint8 numpy array [N, H, W] of grey frames, got {}",
            describe(obj)
        ))
    })
}

fn shape3(dims: &[usize]) -> FrameShape {
    FrameShape {
        n: dims[0],
        height: dims[1],
        width: dims[2],
    }
}

fn templates_of(
    py: Python<'_>,
    frames: &PyReadonlyArray3<'_, u8>,
    params: &Params,
    level: SimdLevel,
    n_threads: usize,
) -> PyResult<Templates> {
    let view = frames.as_array();
    let data = contiguous3(&view, "frames")?;
    let shape = shape3(frames.shape());
    compute_blocked(py, None, |tick| {
        params.validate()?;
        stages::make_templates(
            &data,
            shape,
            params.front_end(),
            params.template_type,
            level,
            n_threads,
            tick,
        )
    })
}

/// A user difference matrix `[n_ref, n_query]` (float32 or float64, any memory order) read
/// block by block in place; non-finite cells, and cells beyond `limit` in magnitude (what
/// the normalisation computes right, `EnhanceMode::max_input`), are errors naming their
/// position.
struct ViewDifferences<'a, T> {
    view: ArrayView2<'a, T>,
    limit: f32,
}

impl<T: Copy + Into<f64> + Sync> Differences for ViewDifferences<'_, T> {
    fn n_ref(&self) -> usize {
        self.view.shape()[0]
    }

    fn n_query(&self) -> usize {
        self.view.shape()[1]
    }

    fn fill(
        &self,
        q0: usize,
        q1: usize,
        c0: usize,
        c1: usize,
        out: &mut [f32],
        _: SimdLevel,
        _: usize,
    ) -> Result<(), Error> {
        let w = c1 - c0;
        for (q, dst) in (q0..q1).zip(out.chunks_mut(w)) {
            for (c, o) in (c0..c1).zip(dst.iter_mut()) {
                let v: f64 = self.view[[c, q]].into();
                // Checked after the cast: float64 values beyond float32's range are errors.
                if !(v as f32).is_finite() || (v as f32).abs() > self.limit {
                    return Err(Error::invalid(
                        "matrix",
                        format!(
                            "finite float32 values{}, found {v} at [reference, query] = [{c}, {q}]",
                            magnitude(self.limit)
                        ),
                    ));
                }
                *o = v as f32;
            }
        }
        Ok(())
    }
}

/// Templates `[n, d]` borrowed from numpy (copied only when not contiguous).
enum TemplateArg<'a> {
    U8(Cow<'a, [u8]>),
    F32(Cow<'a, [f32]>),
}

impl TemplateArg<'_> {
    fn as_ref(&self) -> TemplatesRef<'_> {
        match self {
            TemplateArg::U8(v) => TemplatesRef::U8(v),
            TemplateArg::F32(v) => TemplatesRef::F32(v),
        }
    }
}

/// A 2-D template array of the dtype `params` asks for, as `(array, n, d)`.
enum HeldTemplates<'py> {
    U8(PyReadonlyArray2<'py, u8>),
    F32(PyReadonlyArray2<'py, f32>),
}

fn held_templates<'py>(
    a: &Bound<'py, PyAny>,
    name: &str,
    params: &Params,
) -> PyResult<HeldTemplates<'py>> {
    let bad = || {
        PyTypeError::new_err(format!(
            "{name}: expected a 2-D {} array of templates [N, D], got {}",
            if params.template_type == TemplateType::U8 {
                "uint8"
            } else {
                "float32"
            },
            describe(a)
        ))
    };
    let held = match params.template_type {
        TemplateType::U8 => HeldTemplates::U8(a.extract().map_err(|_| bad())?),
        TemplateType::F32 => HeldTemplates::F32(a.extract().map_err(|_| bad())?),
    };
    let (n, d) = held.shape();
    if n == 0 || d == 0 {
        return Err(shape_error(format!(
            "{name}: expected non-empty templates [N, D], got [{n}, {d}]"
        )));
    }
    Ok(held)
}

impl<'py> HeldTemplates<'py> {
    fn shape(&self) -> (usize, usize) {
        let s = match self {
            HeldTemplates::U8(a) => a.shape(),
            HeldTemplates::F32(a) => a.shape(),
        };
        (s[0], s[1])
    }

    fn arg(&self, name: &str) -> PyResult<TemplateArg<'_>> {
        Ok(match self {
            HeldTemplates::U8(a) => TemplateArg::U8(match a.as_slice() {
                Ok(s) => Cow::Borrowed(s),
                Err(_) => Cow::Owned(copy2(&a.as_array(), name)?),
            }),
            HeldTemplates::F32(a) => {
                let v: Cow<'_, [f32]> = match a.as_slice() {
                    Ok(s) => Cow::Borrowed(s),
                    Err(_) => Cow::Owned(copy2(&a.as_array(), name)?),
                };
                check_values(&v, self.shape().1, name, "[template, value]", MAX_VALUE)?;
                TemplateArg::F32(v)
            }
        })
    }
}

/// Reference and query templates of the same width `d`.
fn template_pair<'a>(
    r: &'a HeldTemplates<'_>,
    q: &'a HeldTemplates<'_>,
) -> PyResult<(TemplateArg<'a>, TemplateArg<'a>, usize)> {
    let ((_, d), (_, dq)) = (r.shape(), q.shape());
    if d != dq {
        return Err(shape_error(format!(
            "query: expected templates of the reference's {d} values, got {dq}"
        )));
    }
    Ok((r.arg("reference")?, q.arg("query")?, d))
}

/// Runs `f` on the parameters and the template source of one task: reference templates
/// of references `r_offset ..` of a map of `n_ref`, query templates of queries
/// `q_offset ..` of a traverse of `n_query` (`windows = [r_offset, n_ref, q_offset, n_query]`).
fn with_job_source<'py, T>(
    reference: &Bound<'py, PyAny>,
    query: &Bound<'py, PyAny>,
    windows: [usize; 4],
    params: &Bound<'py, CompiledParams>,
    f: impl FnOnce(&Params, &TemplateDifferences<'_>) -> PyResult<T>,
) -> PyResult<T> {
    let [r_offset, n_ref, q_offset, n_query] = windows;
    let p = params.get().params.clone();
    let (rh, qh) = (
        held_templates(reference, "reference", &p)?,
        held_templates(query, "query", &p)?,
    );
    let (ra, qa, d) = template_pair(&rh, &qh)?;
    let src = TemplateDifferences::new(ra.as_ref(), qa.as_ref(), d, &p)
        .and_then(|s| s.window(q_offset, n_query, r_offset, n_ref, &p))
        .map_err(CoreError)?;
    f(&p, &src)
}

fn partials_to_py<'py>(py: Python<'py>, res: JobResult) -> PyResult<Bound<'py, PyDict>> {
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

/// Frames `[N, H, W]` of one of the accepted dtypes: one typed extraction.
#[derive(FromPyObject)]
enum FramesArg<'py> {
    U8(PyReadonlyArray3<'py, u8>),
    F32(PyReadonlyArray3<'py, f32>),
    F64(PyReadonlyArray3<'py, f64>),
}

/// Templates `[N, D]` (a map) of one of the template dtypes.
#[derive(FromPyObject)]
enum TemplatesArg<'py> {
    U8(PyReadonlyArray2<'py, u8>),
    F32(PyReadonlyArray2<'py, f32>),
}

impl TemplatesArg<'_> {
    /// Number of templates.
    fn rows(&self) -> usize {
        match self {
            TemplatesArg::U8(a) => a.shape()[0],
            TemplatesArg::F32(a) => a.shape()[0],
        }
    }

    /// Values per template.
    fn width(&self) -> usize {
        match self {
            TemplatesArg::U8(a) => a.shape()[1],
            TemplatesArg::F32(a) => a.shape()[1],
        }
    }

    /// Calls `f` with the templates as one contiguous slice (borrowed when the array is
    /// contiguous, else copied; `name` names the argument).
    fn with<R>(&self, name: &str, f: impl FnOnce(TemplatesRef<'_>) -> PyResult<R>) -> PyResult<R> {
        match self {
            TemplatesArg::U8(a) => {
                let v = a.as_array();
                f(TemplatesRef::U8(&contiguous2(&v, name)?))
            }
            TemplatesArg::F32(a) => {
                let v = a.as_array();
                f(TemplatesRef::F32(&contiguous2(&v, name)?))
            }
        }
    }
}

/// A difference matrix `[N, M]` of one of the accepted float dtypes.
#[derive(FromPyObject)]
enum MatrixArg<'py> {
    F32(PyReadonlyArray2<'py, f32>),
    F64(PyReadonlyArray2<'py, f64>),
}

/// `(rows, columns)` of a 2-D array.
trait Shape2 {
    fn shape2(&self) -> (usize, usize);
}

impl<T: numpy::Element> Shape2 for PyReadonlyArray2<'_, T> {
    fn shape2(&self) -> (usize, usize) {
        (self.shape()[0], self.shape()[1])
    }
}

/// Checks that templates hold finite values of bounded magnitude (rows of `d` values).
fn check_templates(t: TemplatesRef<'_>, d: usize, name: &str) -> PyResult<()> {
    match t {
        // uint8 values are always finite and far below the limit.
        TemplatesRef::U8(_) => Ok(()),
        TemplatesRef::F32(v) => check_values(v, d, name, "[template, value]", MAX_VALUE),
    }
}

/// One template `[D]` of one of the template dtypes.
#[derive(FromPyObject)]
enum TemplateArg1<'py> {
    U8(PyReadonlyArray1<'py, u8>),
    F32(PyReadonlyArray1<'py, f32>),
}

/// Templates of frames of any pixel type by `front`, as a numpy array `[N, D]`.
fn templates_array<'py, T: seqslam_core::patch::Pixel + numpy::Element + Into<f64>>(
    py: Python<'py>,
    a: &PyReadonlyArray3<'py, T>,
    front: FrontEnd,
    ttype: TemplateType,
    level: SimdLevel,
    n_threads: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let shape = shape3(a.shape());
    let view = a.as_array();
    let data = contiguous3(&view, "frames")?;
    // uint8 pixels are always finite: only wider pixel types are scanned.
    if T::bytes(&data).is_none() {
        check_finite(
            &data,
            shape.height * shape.width,
            "frames",
            "[frame, pixel]",
        )?;
    }
    let out = compute_blocked(py, None, |tick| {
        stages::make_templates(&data, shape, front, ttype, level, n_threads, tick)
    })?;
    let d = out.len().checked_div(shape.n).unwrap_or(0);
    Ok(match out {
        Templates::U8(v) => PyArray1::from_vec(py, v).reshape([shape.n, d])?.into_any(),
        Templates::F32(v) => PyArray1::from_vec(py, v).reshape([shape.n, d])?.into_any(),
    })
}

/// The frames argument of the template functions, with its error.
fn frames_arg<'py>(frames: &Bound<'py, PyAny>) -> PyResult<FramesArg<'py>> {
    frames.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "frames: expected a 3-D uint8, float32 or float64 numpy array [N, H, W], got {}",
            describe(frames)
        ))
    })
}

/// [`templates_array`] of any frames argument.
fn templates_any<'py>(
    py: Python<'py>,
    frames: &Bound<'py, PyAny>,
    front: FrontEnd,
    ttype: TemplateType,
    level: SimdLevel,
    n_threads: usize,
) -> PyResult<Bound<'py, PyAny>> {
    match &frames_arg(frames)? {
        FramesArg::U8(a) => templates_array(py, a, front, ttype, level, n_threads),
        FramesArg::F32(a) => templates_array(py, a, front, ttype, level, n_threads),
        FramesArg::F64(a) => templates_array(py, a, front, ttype, level, n_threads),
    }
}

/// The parameters compiled once: the dict of ``seqslam_rs.Params.to_core()`` parsed and
/// validated by the core when a ``Params`` is made (``Params.compiled``), then passed to
/// every call instead of being parsed again.
#[pyclass(frozen, module = "seqslam_rs._core")]
struct CompiledParams {
    params: Params,
}

#[pymethods]
impl CompiledParams {
    #[new]
    fn new(params: &Bound<'_, PyDict>) -> PyResult<Self> {
        Ok(CompiledParams {
            params: parse_params(params)?,
        })
    }
}

#[pymodule]
mod _core {
    use super::*;

    #[pymodule_export]
    use super::CompiledParams;

    /// The names every named parameter accepts, ``{parameter: [names]}`` (the core's enums,
    /// e.g. ``"window": ["trailing", "centred", "openseqslam"]``; ``simd`` with ``"auto"``).
    #[pyfunction]
    fn choices() -> Vec<(&'static str, Vec<&'static str>)> {
        seqslam_core::params::choices()
    }

    /// Instruction sets this CPU can run, slowest first (e.g. ``["scalar", "avx2", "avx512"]``).
    #[pyfunction]
    fn simd_levels() -> Vec<&'static str> {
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
    fn patch_normalise<'py>(
        py: Python<'py>,
        frames: &Bound<'py, PyAny>,
        patch_size: usize,
        mode: &str,
        template_dtype: &str,
        n_threads: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        let n_threads = threads(n_threads)?;
        let mode = PatchMode::parse(mode).map_err(CoreError)?;
        let ttype = TemplateType::parse(template_dtype).map_err(CoreError)?;
        let front = FrontEnd::Patch {
            size: patch_size,
            mode,
        };
        templates_any(py, frames, front, ttype, SimdLevel::best(), n_threads)
    }

    /// templates(frames, params, simd, n_threads)
    /// --
    ///
    /// Templates ``[N, D]`` of frames ``[N, H, W]`` by the front end of ``params``
    /// (``features``: patch normalisation of uint8/float32/float64 frames, ``D = H*W``; HOG of
    /// uint8 frames), stored as ``params.template_dtype``; the same bits at every ``simd``
    /// level. See docs/algorithm.md, sections 1 and 1b.
    #[pyfunction]
    fn templates<'py>(
        py: Python<'py>,
        frames: &Bound<'py, PyAny>,
        params: &Bound<'py, CompiledParams>,
        simd: &str,
        n_threads: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
        let p = &params.get().params;
        templates_any(py, frames, p.front_end(), p.template_type, level, n_threads)
    }

    /// template_length(params, height, width)
    /// --
    ///
    /// Values per template of ``height x width`` frames under the front end of ``params``
    /// (``ValueError`` naming ``frames`` when a frame holds less than one HOG block).
    #[pyfunction]
    fn template_length(
        params: &Bound<'_, CompiledParams>,
        height: usize,
        width: usize,
    ) -> PyResult<usize> {
        Ok(params
            .get()
            .params
            .front_end()
            .template_len(height, width)
            .map_err(CoreError)?)
    }

    /// difference_matrix(reference, query, divisor, simd, n_threads)
    /// --
    ///
    /// SAD between templates ``reference [N, D]`` and ``query [M, D]`` (both uint8 or both
    /// float32) divided by ``divisor``: float32 ``[N, M]``, rows = reference.
    #[pyfunction]
    fn difference_matrix<'py>(
        py: Python<'py>,
        reference: &Bound<'py, PyAny>,
        query: &Bound<'py, PyAny>,
        divisor: f32,
        simd: &str,
        n_threads: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
        if !(divisor.is_finite() && divisor > 0.0) {
            return Err(invalid_error(format!(
                "divisor: expected a finite number > 0, got {divisor}"
            )));
        }
        let pair = reference
            .extract::<TemplatesArg<'py>>()
            .and_then(|r| Ok((r, query.extract::<TemplatesArg<'py>>()?)));
        let (r, q) = match pair {
            Ok(rq @ (TemplatesArg::U8(_), TemplatesArg::U8(_)))
            | Ok(rq @ (TemplatesArg::F32(_), TemplatesArg::F32(_))) => rq,
            _ => {
                return Err(PyTypeError::new_err(format!(
                    "reference, query: expected two 2-D numpy arrays [N, D] of the same dtype, \
                     uint8 or float32; got {} and {}",
                    describe(reference),
                    describe(query)
                )))
            }
        };
        let (n, d, m) = (r.rows(), r.width(), q.rows());
        if q.width() != d {
            return Err(shape_error(format!(
                "query: expected templates of {d} values like the reference, got {}",
                q.width()
            )));
        }
        if n == 0 || m == 0 || d == 0 {
            return Err(shape_error(format!(
                "reference, query: expected non-empty templates, got [{n}, {d}] and [{m}, {d}]"
            )));
        }
        r.with("reference", |refs| {
            q.with("query", |queries| {
                check_templates(refs, d, "reference")?;
                check_templates(queries, d, "query")?;
                let src = TemplateDifferences {
                    refs,
                    r_offset: 0,
                    n_ref: n,
                    queries,
                    q_offset: 0,
                    n_query: m,
                    d,
                    divisor,
                };
                let out = compute_blocked(py, None, |tick| {
                    blocked::raw_matrix(&src, level, n_threads, tick)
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
    fn normalise_neighbourhood<'py>(
        py: Python<'py>,
        matrix: &Bound<'py, PyAny>,
        r_window: usize,
        mode: &str,
        eps: f64,
        simd: &str,
        n_threads: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
        let mode = EnhanceKind::parse(mode).map_err(CoreError)?.with_eps(eps);
        seqslam_core::params::check_enhance(r_window, mode).map_err(CoreError)?;
        let (mut qm, n, m) = user_matrix(matrix)?;
        check_finite_matrix(&qm, n, "matrix", mode.max_input())?;
        compute_blocked(py, None, |tick| {
            stages::normalise_neighbourhood(&mut qm, n, r_window, mode, level, n_threads, tick)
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
    fn normalise_queries<'py>(
        py: Python<'py>,
        matrix: &Bound<'py, PyAny>,
        q_window: usize,
        eps: f64,
        simd: &str,
        n_threads: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
        seqslam_core::params::check_enhance(1, EnhanceMode::Paper { eps }).map_err(CoreError)?;
        let (qm, n, m) = user_matrix(matrix)?;
        check_finite_matrix(&qm, n, "matrix", f32::MAX)?;
        let out = compute_blocked(py, None, |tick| {
            stages::normalise_queries(&qm, n, q_window, eps as f32, level, n_threads, tick)
        })?;
        matrix_to_py(py, out, m, n)
    }

    /// search(matrix, params, simd, n_threads)
    /// --
    ///
    /// Sequence search and match selection on an already normalised matrix ``[N, M]``
    /// (rows = reference; ``+inf`` cells are never chosen). Returns a dict of per-query arrays.
    #[pyfunction]
    fn search<'py>(
        py: Python<'py>,
        matrix: &Bound<'py, PyAny>,
        params: &Bound<'py, CompiledParams>,
        simd: &str,
        n_threads: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
        let p = params.get().params.clone();
        let (qm, n, m) = user_matrix(matrix)?;
        // Trajectory sums of up to ds + 1 cells stay finite below MAX_VALUE.
        if qm
            .iter()
            .any(|&v| v != f32::INFINITY && (v.is_nan() || v.abs() as f64 > MAX_VALUE))
        {
            return Err(invalid_error(format!(
                "matrix: expected finite values of magnitude <= {MAX_VALUE:e} or +inf (cells \
                 never to be matched), found NaN, -inf or a larger value"
            )));
        }
        let matches = compute_blocked(py, None, |tick| {
            stages::search_matrix(&qm, n, &p.trajectories, &p.search, level, n_threads, tick)
        })?;
        matches_to_py(
            py,
            blocked::Output {
                matches,
                ..Default::default()
            },
            m,
            n,
        )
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
    #[allow(clippy::too_many_arguments)]
    fn match_frames<'py>(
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
        let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
        let p = params.get().params.clone();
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
        p.trajectories.check_fits(rs[0], qs[0]).map_err(CoreError)?;
        let rt = templates_of(py, &r, &p, level, n_threads)?;
        let qt = templates_of(py, &q, &p, level, n_threads)?;
        let d = rt.len() / rs[0];
        let out = compute_blocked(py, progress, |tick| {
            blocked::match_templates(
                &rt,
                &qt,
                d,
                &p,
                max_memory,
                keep_matrices,
                level,
                n_threads,
                tick,
            )
        })?;
        matches_to_py(py, out, qs[0], rs[0])
    }

    /// match_templates(reference, query, params, keep_matrices, max_memory, simd, n_threads, progress=None)
    /// --
    ///
    /// Difference matrix, normalisation, search and selection from templates
    /// ``reference [N, D]`` and ``query [M, D]`` (both of ``params.template_dtype``), in
    /// blocks as in ``match_frames``.
    #[pyfunction]
    #[pyo3(signature = (reference, query, params, keep_matrices, max_memory, simd, n_threads, progress=None))]
    #[allow(clippy::too_many_arguments)]
    fn match_templates<'py>(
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
        let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
        let p = params.get().params.clone();
        let (rh, qh) = (
            held_templates(reference, "reference", &p)?,
            held_templates(query, "query", &p)?,
        );
        let (n, m) = (rh.shape().0, qh.shape().0);
        let (ra, qa, d) = template_pair(&rh, &qh)?;
        let src = TemplateDifferences::new(ra.as_ref(), qa.as_ref(), d, &p).map_err(CoreError)?;
        let out = compute_blocked(py, progress, |tick| {
            blocked::match_source(&src, &p, max_memory, keep_matrices, level, n_threads, tick)
        })?;
        matches_to_py(py, out, m, n)
    }

    /// match_matrix(matrix, params, keep_matrices, max_memory, simd, n_threads, progress=None)
    /// --
    ///
    /// Normalisation, search and selection on a user difference matrix ``[N, M]``
    /// (rows = reference, finite float32/float64, any memory order, lower = more similar),
    /// read in place block by block.
    #[pyfunction]
    #[pyo3(signature = (matrix, params, keep_matrices, max_memory, simd, n_threads, progress=None))]
    #[allow(clippy::too_many_arguments)]
    fn match_matrix<'py>(
        py: Python<'py>,
        matrix: &Bound<'py, PyAny>,
        params: &Bound<'py, CompiledParams>,
        keep_matrices: bool,
        max_memory: usize,
        simd: &str,
        n_threads: usize,
        progress: Option<Py<PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
        let p = params.get().params.clone();
        let matrix: MatrixArg<'py> = matrix.extract().map_err(|_| {
            PyTypeError::new_err(format!(
                "matrix: expected a 2-D float32 or float64 numpy array, got {}",
                describe(matrix)
            ))
        })?;
        let run = |src: &dyn Differences, (n, m): (usize, usize)| -> PyResult<Bound<'py, PyDict>> {
            if n == 0 || m == 0 {
                return Err(shape_error(format!(
                    "matrix: expected a non-empty [N, M] matrix, got shape [{n}, {m}]"
                )));
            }
            let out = compute_blocked(py, progress, |tick| {
                blocked::match_source(src, &p, max_memory, keep_matrices, level, n_threads, tick)
            })?;
            matches_to_py(py, out, m, n)
        };
        let limit = p.enhance.max_input();
        match &matrix {
            MatrixArg::F32(a) => run(
                &ViewDifferences {
                    view: a.as_array(),
                    limit,
                },
                a.shape2(),
            ),
            MatrixArg::F64(a) => run(
                &ViewDifferences {
                    view: a.as_array(),
                    limit,
                },
                a.shape2(),
            ),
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
    #[allow(clippy::too_many_arguments)]
    fn match_descriptors<'py>(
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
        let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
        let p = params.get().params.clone();
        let metric = seqslam_core::descriptors::Metric::parse(metric).map_err(CoreError)?;
        let (r, q) = (
            float_matrix(reference, "reference")?,
            float_matrix(query, "query")?,
        );
        let (n, k) = (r.shape()[0], r.shape()[1]);
        let m = q.shape()[0];
        if n == 0 || m == 0 || k == 0 {
            return Err(shape_error(format!(
                "reference, query: expected non-empty descriptors, got [{n}, {k}] and [{m}, {}]",
                q.shape()[1]
            )));
        }
        if q.shape()[1] != k {
            return Err(shape_error(format!(
                "query: expected descriptors of dimension {k} like the reference, got {}",
                q.shape()[1]
            )));
        }
        let (rv, qv) = (r.as_array(), q.as_array());
        let (rs, qs) = (contiguous2(&rv, "reference")?, contiguous2(&qv, "query")?);
        check_values(&rs, k, "reference", "[descriptor, dimension]", MAX_VALUE)?;
        check_values(&qs, k, "query", "[descriptor, dimension]", MAX_VALUE)?;
        let src = DescriptorDifferences::new(&rs, &qs, k, metric).map_err(CoreError)?;
        let out = compute_blocked(py, progress, |tick| {
            blocked::match_source(&src, &p, max_memory, keep_matrices, level, n_threads, tick)
        })?;
        matches_to_py(py, out, m, n)
    }

    /// normalised_min_job(reference, r_offset, n_ref, query, q_offset, n_query, params, q0, q1, a0, a1, max_memory, simd, n_threads)
    /// --
    ///
    /// One task's share of OpenSeqSLAM's global minimum: the smallest finite normalised
    /// cell of queries ``q0 .. q1`` and references ``a0 .. a1``. ``query`` holds the
    /// templates of queries ``q_offset ..`` of a traverse of ``n_query`` (the task's block
    /// and halo), ``reference`` those of references ``r_offset ..`` of a map of ``n_ref``
    /// (at least the columns ``job_layout`` gives).
    #[pyfunction]
    #[allow(clippy::too_many_arguments)]
    fn normalised_min_job<'py>(
        py: Python<'py>,
        reference: &Bound<'py, PyAny>,
        r_offset: usize,
        n_ref: usize,
        query: &Bound<'py, PyAny>,
        q_offset: usize,
        n_query: usize,
        params: &Bound<'py, CompiledParams>,
        q0: usize,
        q1: usize,
        a0: usize,
        a1: usize,
        max_memory: usize,
        simd: &str,
        n_threads: usize,
    ) -> PyResult<f32> {
        let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
        let job = Job {
            q0,
            q1,
            a0,
            a1,
            budget: max_memory,
        };
        let windows = [r_offset, n_ref, q_offset, n_query];
        with_job_source(reference, query, windows, params, |p, src| {
            compute_blocked(py, None, |tick| {
                blocked::normalised_min(src, p, &job, level, n_threads, tick)
            })
        })
    }

    /// run_job(reference, r_offset, n_ref, query, q_offset, n_query, params, q0, q1, a0, a1, shift, max_memory, simd, n_threads)
    /// --
    ///
    /// One task: the reported queries ``q0 .. q1`` searched over the reference shard
    /// ``a0 .. a1`` (templates as in ``normalised_min_job``; ``shift`` is OpenSeqSLAM's
    /// global minimum or ``None``). Returns the per-query partials (``anchor``, ``score``,
    /// ``velocity`` index, ``second``, ``middle``, ``edges [n, 2 * min(r_exclude // 2, n_ref)]``,
    /// ``[n, 0]`` for a single shard over the whole map) that ``merge_jobs`` combines.
    #[pyfunction]
    #[allow(clippy::too_many_arguments)]
    fn run_job<'py>(
        py: Python<'py>,
        reference: &Bound<'py, PyAny>,
        r_offset: usize,
        n_ref: usize,
        query: &Bound<'py, PyAny>,
        q_offset: usize,
        n_query: usize,
        params: &Bound<'py, CompiledParams>,
        q0: usize,
        q1: usize,
        a0: usize,
        a1: usize,
        shift: Option<f32>,
        max_memory: usize,
        simd: &str,
        n_threads: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
        let job = Job {
            q0,
            q1,
            a0,
            a1,
            budget: max_memory,
        };
        let windows = [r_offset, n_ref, q_offset, n_query];
        with_job_source(reference, query, windows, params, |p, src| {
            // One shard over the whole map needs no edges to merge.
            let edges = (a0, a1) != (0, n_ref);
            let res = compute_blocked(py, None, |tick| {
                let shift = shift.map_or(blocked::Shift::Off, blocked::Shift::By);
                blocked::run_job(src, p, &job, shift, edges, None, level, n_threads, tick)
            })?;
            partials_to_py(py, res)
        })
    }

    /// job_layout(params, n_ref, n_query, q0, q1, a0, a1, max_memory, n_threads)
    /// --
    ///
    /// What a task needs: a dict with the reference columns ``c0 .. c1`` of its templates,
    /// the halo query rows ``before`` and ``after`` its queries, and ``block``, the queries
    /// per block that fit ``max_memory`` (a ``ValueError`` gives the minimum).
    #[pyfunction]
    #[allow(clippy::too_many_arguments)]
    fn job_layout<'py>(
        py: Python<'py>,
        params: &Bound<'py, CompiledParams>,
        n_ref: usize,
        n_query: usize,
        q0: usize,
        q1: usize,
        a0: usize,
        a1: usize,
        max_memory: usize,
        n_threads: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let p = params.get().params.clone();
        let job = Job {
            q0,
            q1,
            a0,
            a1,
            budget: max_memory,
        };
        let l =
            blocked::layout(&job, n_ref, n_query, &p, threads(n_threads)?).map_err(CoreError)?;
        let d = PyDict::new(py);
        d.set_item("c0", l.c0)?;
        d.set_item("c1", l.c1)?;
        d.set_item("before", l.before)?;
        d.set_item("after", l.after)?;
        d.set_item("block", l.block)?;
        d.set_item("across", l.across)?;
        Ok(d)
    }

    /// merge_jobs(shards, params)
    /// --
    ///
    /// Merges the ``run_job`` results of consecutive reference shards ``[(a0, a1, partials),
    /// ...]`` (the same queries, anchors in order, covering ``0 .. N``) into per-query
    /// matches, exactly as one search over all references.
    #[pyfunction]
    fn merge_jobs<'py>(
        py: Python<'py>,
        shards: Vec<(usize, usize, Bound<'py, PyDict>)>,
        params: &Bound<'py, CompiledParams>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let p = params.get().params.clone();
        let mut expect = 0;
        for (a0, a1, _) in &shards {
            if *a0 != expect || a1 <= a0 {
                return Err(shape_error(format!(
                    "shards: expected consecutive non-empty anchor ranges from 0, got {a0}..{a1} after {expect}"
                )));
            }
            expect = *a1;
        }
        struct Cols<'py> {
            anchor: PyReadonlyArray1<'py, i64>,
            score: PyReadonlyArray1<'py, f32>,
            velocity: PyReadonlyArray1<'py, u32>,
            second: PyReadonlyArray1<'py, f32>,
            middle: PyReadonlyArray1<'py, f32>,
            edges: PyReadonlyArray2<'py, f32>,
        }
        let item = |d: &Bound<'py, PyDict>, k: &str| -> PyResult<Bound<'py, PyAny>> {
            d.get_item(k)?
                .ok_or_else(|| shape_error(format!("shards: partials without {k:?}")))
        };
        let cols = shards
            .iter()
            .map(|(_, _, d)| {
                Ok(Cols {
                    anchor: item(d, "anchor")?.extract()?,
                    score: item(d, "score")?.extract()?,
                    velocity: item(d, "velocity")?.extract()?,
                    second: item(d, "second")?.extract()?,
                    middle: item(d, "middle")?.extract()?,
                    edges: item(d, "edges")?.extract()?,
                })
            })
            .collect::<PyResult<Vec<Cols>>>()?;
        // As run_job: the exclusion clamped to the map; one shard carries no edges.
        let e = p.search.exclusion_half.min(expect);
        let want_edges = if shards.len() == 1 { 0 } else { 2 * e };
        let m = cols.first().map_or(0, |c| c.anchor.len());
        for c in &cols {
            let lens = [
                c.anchor.len(),
                c.score.len(),
                c.velocity.len(),
                c.second.len(),
                c.middle.len(),
            ];
            if lens.iter().any(|&l| l != m) || c.edges.shape() != [m, want_edges] {
                return Err(shape_error(
                    "shards: expected partials of the same queries with 2 * (r_exclude // 2) edges each",
                ));
            }
        }
        let views: Vec<_> = cols
            .iter()
            .map(|c| {
                (
                    c.anchor.as_array(),
                    c.score.as_array(),
                    c.velocity.as_array(),
                    c.second.as_array(),
                    c.middle.as_array(),
                    c.edges.as_array(),
                )
            })
            .collect();
        let nv = p.trajectories.velocities.len();
        let floor = p.search.floor(&p.trajectories);
        let mut results = Vec::with_capacity(m);
        for i in 0..m {
            let edge_rows: Vec<Vec<f32>> = views.iter().map(|v| v.5.row(i).to_vec()).collect();
            let mut parts = Vec::with_capacity(shards.len());
            for (k, ((a0, a1, _), v)) in shards.iter().zip(&views).enumerate() {
                let (anchor, velocity) = (v.0[i], v.2[i]);
                if v.1[i].is_finite()
                    && (anchor < *a0 as i64 || anchor >= *a1 as i64 || velocity as usize >= nv)
                {
                    return Err(shape_error(format!(
                        "shards: partial {i} of shard {a0}..{a1} is not from that shard"
                    )));
                }
                parts.push(ShardPart {
                    a0: *a0,
                    a1: *a1,
                    partial: Partial {
                        anchor: anchor.max(0) as usize,
                        score: v.1[i],
                        velocity,
                        second: v.3[i],
                        middle: v.4[i],
                    },
                    edges: &edge_rows[k],
                });
            }
            let sel = seqslam_core::select::merge(&parts, e, floor);
            results.push(p.search.finish(sel, &p.trajectories));
        }
        matches_to_py(
            py,
            blocked::Output {
                matches: seqslam_core::search::Matches::from_results(&results),
                ..Default::default()
            },
            m,
            expect,
        )
    }

    /// distance_matrix(reference, query, metric, simd, n_threads)
    /// --
    ///
    /// Distances between float descriptors ``reference [N, K]`` and ``query [M, K]``:
    /// ``metric`` is ``"cosine"`` (1 - cos), ``"euclidean"`` or ``"sad"`` (mean |a - b|).
    /// Returns float32 ``[N, M]``, rows = reference.
    #[pyfunction]
    fn distance_matrix<'py>(
        py: Python<'py>,
        reference: &Bound<'py, PyAny>,
        query: &Bound<'py, PyAny>,
        metric: &str,
        simd: &str,
        n_threads: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
        let metric = seqslam_core::descriptors::Metric::parse(metric).map_err(CoreError)?;
        let (r, q) = (
            float_matrix(reference, "reference")?,
            float_matrix(query, "query")?,
        );
        let (n, k) = (r.shape()[0], r.shape()[1]);
        let m = q.shape()[0];
        if q.shape()[1] != k {
            return Err(shape_error(format!(
                "query: expected descriptors of dimension {k} like the reference, got {}",
                q.shape()[1]
            )));
        }
        let (rv, qv) = (r.as_array(), q.as_array());
        let (rs, qs) = (contiguous2(&rv, "reference")?, contiguous2(&qv, "query")?);
        check_values(&rs, k, "reference", "[descriptor, dimension]", MAX_VALUE)?;
        check_values(&qs, k, "query", "[descriptor, dimension]", MAX_VALUE)?;
        let src = DescriptorDifferences::new(&rs, &qs, k, metric).map_err(CoreError)?;
        let out = compute_blocked(py, None, |tick| {
            blocked::raw_matrix(&src, level, n_threads, tick)
        })?;
        matrix_to_py(py, out, m, n)
    }

    /// trajectories(params)
    /// --
    ///
    /// The realised trajectory set: a dict with ``velocities`` (list of float),
    /// ``query_offsets`` (list of int), ``reference_offsets`` (one list per velocity) and
    /// ``report_offset`` (added to the anchor to give the reported index).
    #[pyfunction]
    fn trajectories<'py>(
        py: Python<'py>,
        params: &Bound<'py, CompiledParams>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let p = params.get().params.clone();
        let t = p.trajectories;
        let d = PyDict::new(py);
        d.set_item("velocities", t.velocities)?;
        d.set_item("query_offsets", t.query_offsets)?;
        d.set_item("reference_offsets", t.ref_offsets)?;
        d.set_item("report_offset", t.report_offset)?;
        d.set_item("min_len", t.min_len)?;
        Ok(d)
    }

    /// OnlineState(params, d, mode, r_recent, tracking=None)
    /// --
    ///
    /// Streaming state of one localiser: ``mode`` is ``"localise"`` (against a fixed map
    /// passed to every ``step``) or ``"slam"`` (learns every frame, excludes the
    /// ``r_recent`` newest templates from matching). Templates have ``d`` values.
    /// ``tracking`` is ``None`` (every step searches the whole map) or
    /// ``(margin, full_every)``: after a confident match, search only the anchors the
    /// velocities allow plus ``margin`` on each side, with a full search at least every
    /// ``full_every`` frames and whenever the tracked match is rejected.
    #[pyclass(module = "seqslam_rs._core")]
    struct OnlineState {
        inner: Online,
    }

    #[pymethods]
    impl OnlineState {
        #[new]
        #[pyo3(signature = (params, d, mode, r_recent, tracking=None))]
        fn new(
            params: &Bound<'_, CompiledParams>,
            d: usize,
            mode: &str,
            r_recent: usize,
            tracking: Option<(usize, usize)>,
        ) -> PyResult<Self> {
            let p = params.get().params.clone();
            let mode = match choice("mode", mode, &["localise", "slam"])? {
                "localise" => Mode::Localise,
                _ => Mode::Slam { r_recent },
            };
            let tracking = tracking.map(|(margin, full_every)| Tracking { margin, full_every });
            Ok(OnlineState {
                inner: Online::new(p, d, mode, tracking).map_err(CoreError)?,
            })
        }

        /// How the last step searched: ``"full"``, ``"tracked"``, or ``None`` when it
        /// returned no match or searched nothing.
        #[getter]
        fn last_search(&self) -> Option<&'static str> {
            self.inner.last_search().map(|s| match s {
                Search::Full => "full",
                Search::Tracked => "tracked",
            })
        }

        /// step(map, template, allowed, simd, n_threads)
        /// --
        ///
        /// Processes one template (1-D uint8 or float32). ``map`` is the ``[N, d]`` map in
        /// localise mode (``None`` in slam mode); ``allowed`` an optional per-velocity mask.
        /// Returns ``None`` until a full sequence has been seen, else
        /// ``(reference_index, velocity, score, ratio, matched)``.
        #[pyo3(signature = (map, template, allowed, simd, n_threads))]
        fn step<'py>(
            &mut self,
            py: Python<'py>,
            map: Option<&Bound<'py, PyAny>>,
            template: &Bound<'py, PyAny>,
            allowed: Option<Vec<bool>>,
            simd: &str,
            n_threads: usize,
        ) -> PyResult<Option<StepResult>> {
            let (level, n_threads) = (super::simd(simd)?, threads(n_threads)?);
            let map: Option<TemplatesArg<'py>> =
                map.map(|m| m.extract()).transpose().map_err(|_| {
                    PyTypeError::new_err("map: expected a 2-D uint8 or float32 array of templates")
                })?;
            let template: TemplateArg1<'py> = template.extract().map_err(|_| {
                PyTypeError::new_err(format!(
                    "template: expected a 1-D uint8 or float32 array, got {}",
                    describe(template)
                ))
            })?;
            let owned = match &template {
                TemplateArg1::U8(a) => Templates::U8(a.as_array().to_vec()),
                TemplateArg1::F32(a) => Templates::F32(a.as_array().to_vec()),
            };
            if let Templates::F32(t) = &owned {
                check_finite(t, t.len().max(1), "template", "[0, value]")?;
            }
            let td = owned.len();
            if let Some(md) = map.as_ref().map(TemplatesArg::width) {
                if md != td {
                    return Err(shape_error(format!(
                        "map: expected templates of {td} values like the frame's, got {md}"
                    )));
                }
            }
            let inner = &mut self.inner;
            let mut run = |map_ref: Option<TemplatesRef<'_>>| {
                compute(py, || {
                    inner.step(
                        map_ref,
                        owned.as_ref(),
                        allowed.as_deref(),
                        level,
                        n_threads,
                    )
                })
            };
            let out = match &map {
                Some(m) => m.with("map", |r| run(Some(r)))?,
                None => run(None)?,
            };
            Ok(out.map(|m| (m.reference_index, m.velocity, m.score, m.ratio, m.matched)))
        }

        /// Number of templates learned so far (slam mode).
        #[getter]
        fn n_learned(&self) -> usize {
            self.inner.n_learned()
        }

        /// A copy of the templates learned so far (slam mode), ``[n_learned, d]``.
        fn learned<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
            let n = self.inner.n_learned();
            Ok(match self.inner.learned() {
                TemplatesRef::U8(t) => PyArray1::from_slice(py, t)
                    .reshape([n, t.len() / n.max(1)])?
                    .into_any(),
                TemplatesRef::F32(t) => PyArray1::from_slice(py, t)
                    .reshape([n, t.len() / n.max(1)])?
                    .into_any(),
            })
        }
    }

    #[pymodule_init]
    fn init(m: &Bound<'_, PyModule>) -> PyResult<()> {
        m.add("__version__", env!("CARGO_PKG_VERSION"))?;
        m.add("MAX_CANDIDATES", seqslam_core::params::MAX_CANDIDATES)?;
        m.add("MAX_VALUE", MAX_VALUE)?;
        m.add("MAX_HOG_BINS", seqslam_core::hog::MAX_BINS)?;
        m.add("MAX_HOG_SIDE", seqslam_core::hog::MAX_CELL)?;
        Ok(())
    }
}
