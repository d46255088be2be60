//! The streaming localiser's state (`seqslam_rs.Localizer` holds one).

use crate::errors::{core, invalid_error, shape_error};
use crate::params::CompiledParams;
use crate::run::{compute, Exec};
use crate::templates::{one_template, TemplatesArg};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use seqslam_core::online::{Mode, Online, Search, Tracking};
use seqslam_core::templates::TemplatesRef;

/// One online step as Python sees it: `(reference_index, velocity, score, ratio, matched)`.
type StepResult = (i64, f32, f32, f32, bool);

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
pub struct OnlineState {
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
        let mode = match mode {
            "localise" => Mode::Localise,
            "slam" => Mode::Slam { r_recent },
            other => {
                return Err(invalid_error(format!(
                    "mode: expected one of [\"localise\", \"slam\"], got {other:?}"
                )))
            }
        };
        let tracking = tracking.map(|(margin, full_every)| Tracking { margin, full_every });
        Ok(OnlineState {
            inner: core(Online::new(
                params.get().params().clone(),
                d,
                mode,
                tracking,
            ))?,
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

    /// shift(map, reference, simd)
    /// --
    ///
    /// With ``max_shift > 0``: the lateral shift in pixels whose overlap gave the cell of
    /// the newest frame against ``reference`` (of ``map`` in localise mode, of the learned
    /// templates in slam mode); ``None`` without shifts.
    #[pyo3(signature = (map, reference, simd))]
    fn shift(
        &self,
        py: Python<'_>,
        map: Option<&Bound<'_, PyAny>>,
        reference: usize,
        simd: &str,
    ) -> PyResult<Option<i64>> {
        let ex = Exec::new(simd, 1)?;
        let map = map.map(|m| TemplatesArg::of(m, "map", None)).transpose()?;
        let inner = &self.inner;
        let run =
            |m: Option<TemplatesRef<'_>>| compute(py, || inner.shift_of(m, reference, ex.level));
        let px = match &map {
            Some(m) => m.with("map", false, |r| run(Some(r)))?,
            None => run(None)?,
        };
        Ok(px.map(|v| v as i64))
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
        let ex = Exec::new(simd, n_threads)?;
        let map = map.map(|m| TemplatesArg::of(m, "map", None)).transpose()?;
        let owned = one_template(template)?;
        let td = owned.len();
        if let Some((_, md)) = map.as_ref().map(TemplatesArg::shape) {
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
                    ex.level,
                    ex.threads,
                )
            })
        };
        // The map's values were checked when it was made or loaded (Map), not at every step.
        let out = match &map {
            Some(m) => m.with("map", false, |r| run(Some(r)))?,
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
