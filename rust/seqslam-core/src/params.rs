//! The validated parameters of the whole pipeline, built once and shared by every stage.

use crate::enhance::EnhanceMode;
use crate::error::{Error, Result};
use crate::patch::PatchMode;
use crate::search::{SearchOptions, Trajectories};

/// Widest neighbourhood of the normalisation accepted, frames: a cell costs `O(r_window)`
/// (each is computed from its own window), so a huge window is refused rather than run.
pub const MAX_R_WINDOW: usize = 1000;
/// Smallest `eps` of the paper normalisation: a constant window gives `0 / eps`, which
/// must stay `0` in float32 (an `eps` that rounds to 0 would give NaN).
pub const MIN_EPS: f64 = 1e-30;

/// Checks the neighbourhood normalisation's window and mode.
pub fn check_enhance(r_window: usize, mode: EnhanceMode) -> Result<()> {
    if !(1..=MAX_R_WINDOW).contains(&r_window) {
        return Err(Error::invalid(
            "r_window",
            format!("an integer from 1 to {MAX_R_WINDOW}, got {r_window}"),
        ));
    }
    if let EnhanceMode::Paper { eps } = mode {
        if !(eps.is_finite() && eps >= MIN_EPS) {
            return Err(Error::invalid(
                "eps",
                format!("a finite number >= {MIN_EPS:e}, got {eps}"),
            ));
        }
    }
    Ok(())
}

/// How templates are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TemplateType {
    /// uint8 (paper: `round(16 z) + 128`; OpenSeqSLAM: `127 + round(z)`), SAD by vpsadbw.
    U8,
    /// float32 z-scores (paper mode only).
    F32,
}

/// What the SAD is divided by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SadScale {
    /// Mean absolute difference per pixel in z units (eq. 1).
    PerPixel,
    /// OpenSeqSLAM's division by the number of reference images.
    PerReference,
}

/// Every parameter of the pipeline from frames to matches.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Side of the square patches.
    pub patch_size: usize,
    /// Patch normalisation definition.
    pub patch_mode: PatchMode,
    /// Template storage.
    pub template_type: TemplateType,
    /// SAD normalisation.
    pub sad_scale: SadScale,
    /// Neighbourhood of the normalisation (rows `i - r_window/2 ..= i + r_window/2`).
    pub r_window: usize,
    /// Neighbourhood normalisation definition.
    pub enhance: EnhanceMode,
    /// Query window of the normalisation across queries (`crate::across`; 0 = off).
    pub q_window: usize,
    /// The trajectories searched.
    pub trajectories: Trajectories,
    /// Scoring and selection.
    pub search: SearchOptions,
}

impl Params {
    /// Checks the combinations the stages rely on.
    pub fn validate(&self) -> Result<()> {
        if self.patch_size == 0 {
            return Err(Error::invalid("patch_size", "an integer >= 1, got 0"));
        }
        check_enhance(self.r_window, self.enhance)?;
        crate::across::check_q_window(self.q_window)?;
        if self.q_window > 0 && self.enhance.needs_global_min() {
            return Err(Error::invalid(
                "q_window",
                "0 with enhance = 'openseqslam' (its global min-shift is not defined \
                 across queries)",
            ));
        }
        if self.patch_mode == PatchMode::OpenSeqSlam && self.template_type == TemplateType::F32 {
            return Err(Error::invalid(
                "template_dtype",
                "'uint8' with OpenSeqSLAM patch normalisation",
            ));
        }
        Ok(())
    }

    /// The `eps` of the normalisation across queries (the paper normalisation's).
    pub fn q_eps(&self) -> f32 {
        match self.enhance {
            EnhanceMode::Paper { eps } => eps as f32,
            EnhanceMode::OpenSeqSlam => 0.0,
        }
    }

    /// The SAD divisor for `d` pixels per template and `n_ref` references.
    pub fn sad_divisor(&self, d: usize, n_ref: usize) -> f32 {
        // Paper uint8 templates hold 16 z; OpenSeqSLAM's and float32 ones hold z.
        let z_unit = match (self.patch_mode, self.template_type) {
            (PatchMode::Paper, TemplateType::U8) => crate::patch::Z_SCALE as f32,
            _ => 1.0,
        };
        match self.sad_scale {
            SadScale::PerReference => n_ref as f32,
            SadScale::PerPixel => z_unit * d as f32,
        }
    }
}
