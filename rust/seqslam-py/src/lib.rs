//! Python bindings of `seqslam-core` (the `seqslam_rs._core` extension module): conversion
//! of arguments and results and the checks that name Python arguments, nothing else. Every
//! algorithm, and every check a core caller needs too, is in the core.

mod args;
mod convert;
mod errors;
mod jobs;
mod online;
mod params;
mod pipeline;
mod run;
mod stages;
mod templates;

use pyo3::prelude::*;

#[pymodule]
mod _core {
    use super::*;

    #[pymodule_export]
    use crate::jobs::{job_layout, merge_jobs, normalised_min_job, run_job};
    #[pymodule_export]
    use crate::online::OnlineState;
    #[pymodule_export]
    use crate::params::CompiledParams;
    #[pymodule_export]
    use crate::pipeline::{match_descriptors, match_frames, match_matrix, match_templates};
    #[pymodule_export]
    use crate::stages::{
        choices, difference_matrix, distance_matrix, lower, lower_step, normalise_neighbourhood,
        normalise_queries, patch_normalise, search, shift_overlaps, simd_levels, template_length,
        templates, trajectories,
    };

    #[pymodule_init]
    fn init(m: &Bound<'_, PyModule>) -> PyResult<()> {
        m.add("__version__", env!("CARGO_PKG_VERSION"))?;
        m.add("MAX_CANDIDATES", seqslam_core::params::MAX_CANDIDATES)?;
        m.add("MAX_VALUE", seqslam_core::values::MAX_VALUE)?;
        m.add("MAX_HOG_BINS", seqslam_core::hog::MAX_BINS)?;
        m.add("MAX_HOG_SIDE", seqslam_core::hog::MAX_CELL)?;
        Ok(())
    }
}
