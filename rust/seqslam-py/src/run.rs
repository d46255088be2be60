//! Running a core call from Python: the instruction set and threads it runs on, the GIL
//! released, Ctrl-C and progress between blocks, a panic as `RuntimeError`.

use crate::errors::{core, CoreError};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use seqslam_core::job::Progress;
use seqslam_core::{Error, Isa, SimdLevel};
use std::sync::Mutex;

/// Where a call runs: the checked instruction set and the thread count.
#[derive(Debug, Clone, Copy)]
pub struct Exec {
    /// The instruction set (`simd=`), checked against the CPU.
    pub level: SimdLevel,
    /// Threads (>= 1).
    pub threads: usize,
}

impl Exec {
    /// The `simd` and `n_threads` arguments every computing function takes.
    pub fn new(simd: &str, n_threads: usize) -> PyResult<Exec> {
        let level = core(Isa::parse(simd, "simd").and_then(SimdLevel::resolve))?;
        let threads = core(seqslam_core::threads::check_threads(n_threads))?;
        Ok(Exec { level, threads })
    }

    /// The best level on `n_threads` threads.
    pub fn best(n_threads: usize) -> PyResult<Exec> {
        Exec::new("auto", n_threads)
    }
}

/// Runs `f` without the GIL; a core error becomes its exception, a panic `RuntimeError`.
pub fn compute<T: Send>(
    py: Python<'_>,
    f: impl FnOnce() -> Result<T, Error> + Send,
) -> PyResult<T> {
    let out = py.detach(|| std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
    match out {
        Ok(r) => r.map_err(|e| CoreError(e).into()),
        Err(_) => Err(PyRuntimeError::new_err(
            "internal error in the seqslam_rs core (please report it)",
        )),
    }
}

/// As [`compute`] for a run in blocks: between blocks the core calls back with
/// `(done, total)`; the callback checks for Ctrl-C and calls `progress` (a Python callable)
/// with the GIL held. A Python error there stops the run and is raised as it is.
pub fn compute_blocked<T: Send>(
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
