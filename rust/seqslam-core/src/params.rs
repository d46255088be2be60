//! The validated parameters of the whole pipeline, built once and shared by every stage.

use crate::enhance::EnhanceMode;
use crate::error::{Error, Result};
use crate::hog::HogParams;
use crate::patch::PatchMode;
use crate::search::{Score, SearchOptions, Trajectories, Window};
use crate::select::Criterion;
use crate::shift::{Grid, Shifts};

/// Widest neighbourhood of the normalisation accepted, frames: a cell costs `O(r_window)`
/// (each is computed from its own window), so a huge window is refused rather than run.
pub const MAX_R_WINDOW: usize = 1000;
/// Smallest `eps` of the paper normalisation: a constant window gives `0 / eps`, which
/// must stay `0` in float32 (an `eps` that rounds to 0 would give NaN).
pub const MIN_EPS: f64 = 1e-30;

/// Checks the query window (`0` = off, else `1 ..= MAX_R_WINDOW` rows).
pub fn check_q_window(q_window: usize) -> Result<()> {
    if q_window > MAX_R_WINDOW {
        return Err(Error::invalid(
            "q_window",
            format!("0 (off) or an integer from 1 to {MAX_R_WINDOW}, got {q_window}"),
        ));
    }
    Ok(())
}

/// Most candidates per query accepted.
pub const MAX_CANDIDATES: usize = 100_000;

/// Checks `candidates = Some(k)` against the other parameters.
pub fn check_candidates(k: usize, p: &Params) -> Result<()> {
    if !(1..=MAX_CANDIDATES).contains(&k) {
        return Err(Error::invalid(
            "candidates",
            format!("None or an integer from 1 to {MAX_CANDIDATES}, got {k}"),
        ));
    }
    if p.enhance.needs_global_min() {
        return Err(Error::invalid(
            "candidates",
            "None with enhance = 'openseqslam' (its global min-shift needs every cell)",
        ));
    }
    if p.q_window > 0 {
        return Err(Error::invalid(
            "candidates",
            "None with q_window > 0 (the normalisation across queries needs every \
             query's cell of each reference)",
        ));
    }
    Ok(())
}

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

/// A parameter whose values are names: it parses itself and publishes its names, so that
/// the Python option lists come from the core ([`choices`]).
pub trait Named: Sized + Copy + 'static {
    /// The parameter, as users name it (e.g. `"window"`).
    const PARAM: &'static str;
    /// Every value with its name, in the order users see them.
    const VALUES: &'static [(&'static str, Self)];

    /// The value named `text`; an invalid-parameter error listing the names otherwise.
    fn parse(text: &str) -> Result<Self> {
        Self::VALUES
            .iter()
            .find(|(name, _)| *name == text)
            .map(|&(_, v)| v)
            .ok_or_else(|| {
                Error::invalid(
                    Self::PARAM,
                    format!("one of {:?}, got {text:?}", names(Self::VALUES)),
                )
            })
    }
}

fn names<T>(values: &[(&'static str, T)]) -> Vec<&'static str> {
    values.iter().map(|(n, _)| *n).collect()
}

/// The kind of [`EnhanceMode`] (its `eps` is a separate parameter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EnhanceKind {
    /// [`EnhanceMode::Paper`].
    Paper,
    /// [`EnhanceMode::OpenSeqSlam`].
    OpenSeqSlam,
}

impl EnhanceKind {
    /// The mode, with `eps` for the paper's.
    pub fn with_eps(self, eps: f64) -> EnhanceMode {
        match self {
            EnhanceKind::Paper => EnhanceMode::Paper { eps },
            EnhanceKind::OpenSeqSlam => EnhanceMode::OpenSeqSlam,
        }
    }
}

/// The kind of [`Criterion`] (its threshold is a separate parameter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CriterionKind {
    /// [`Criterion::Score`].
    Score,
    /// [`Criterion::Ratio`].
    Ratio,
    /// A z-statistic of the score, `sum / sqrt(L)` over the `L` cells of the sequence
    /// (`score * sqrt(ds)` for the mean score, `score / sqrt(ds)` for the sum): under
    /// independent unit-variance cells it has the same spread at every `ds`, so one
    /// threshold means the same at every sequence length. It is the score test with the
    /// threshold scaled ([`Criterion::Score`]).
    Z,
}

impl CriterionKind {
    /// The criterion with its `threshold`, for sequences of `ds` query frames scored by
    /// `score`.
    pub fn with_threshold(self, threshold: f32, ds: usize, score: Score) -> Criterion {
        let root = (ds as f64).sqrt();
        match self {
            CriterionKind::Score => Criterion::Score(threshold),
            CriterionKind::Ratio => Criterion::Ratio(threshold),
            CriterionKind::Z => Criterion::Score(match score {
                Score::Mean => (threshold as f64 / root) as f32,
                Score::Sum => (threshold as f64 * root) as f32,
            }),
        }
    }
}

macro_rules! named {
    ($t:ty, $param:literal, [$($name:literal => $v:expr),+ $(,)?]) => {
        impl Named for $t {
            const PARAM: &'static str = $param;
            const VALUES: &'static [(&'static str, Self)] = &[$(($name, $v)),+];
        }
    };
}

named!(FeatureKind, "features", ["patch" => FeatureKind::Patch, "hog" => FeatureKind::Hog, "patch+hog" => FeatureKind::PatchHog]);
named!(PatchMode, "patch_mode", ["paper" => PatchMode::Paper, "openseqslam" => PatchMode::OpenSeqSlam]);
named!(TemplateType, "template_dtype", ["uint8" => TemplateType::U8, "float32" => TemplateType::F32]);
named!(SadScale, "sad_scale", ["pixel" => SadScale::PerPixel, "reference" => SadScale::PerReference]);
named!(EnhanceKind, "enhance", ["paper" => EnhanceKind::Paper, "openseqslam" => EnhanceKind::OpenSeqSlam]);
named!(Window, "window", [
    "trailing" => Window::Trailing,
    "centred" => Window::Centred,
    "openseqslam" => Window::OpenSeqSlam,
]);
named!(Score, "score", ["mean" => Score::Mean, "sum" => Score::Sum]);
named!(CriterionKind, "criterion", [
    "score" => CriterionKind::Score,
    "ratio" => CriterionKind::Ratio,
    "z" => CriterionKind::Z,
]);

/// The names every named parameter accepts, `(parameter, names)`, including `simd`
/// (`"auto"` and the instruction sets).
pub fn choices() -> Vec<(&'static str, Vec<&'static str>)> {
    vec![
        (FeatureKind::PARAM, names(FeatureKind::VALUES)),
        (PatchMode::PARAM, names(PatchMode::VALUES)),
        (TemplateType::PARAM, names(TemplateType::VALUES)),
        (SadScale::PARAM, names(SadScale::VALUES)),
        (EnhanceKind::PARAM, names(EnhanceKind::VALUES)),
        (Window::PARAM, names(Window::VALUES)),
        (Score::PARAM, names(Score::VALUES)),
        (CriterionKind::PARAM, names(CriterionKind::VALUES)),
        ("simd", crate::simd::Isa::NAMES.to_vec()),
    ]
}

/// The front end users name (`features`); HOG's settings are separate parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeatureKind {
    /// Patch normalisation (`crate::patch`): the paper's.
    Patch,
    /// Histograms of oriented gradients (`crate::hog`).
    Hog,
    /// Both, on the same frames: templates are the patch template followed by the HOG
    /// template, each part matched on its own and, per query, the result with the lower
    /// score kept ([`Params::parts`], `crate::select::lower`).
    PatchHog,
}

/// What makes templates of frames: the front end with its settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrontEnd {
    /// Patch normalisation in `size x size` patches.
    Patch {
        /// Side of the patches.
        size: usize,
        /// Its definition.
        mode: PatchMode,
    },
    /// HOG.
    Hog(HogParams),
    /// Patch normalisation and HOG of frames of exactly `height x width` pixels, one template
    /// (patch values first).
    PatchHog {
        /// Side of the patches.
        size: usize,
        /// Patch normalisation's definition.
        mode: PatchMode,
        /// HOG's settings.
        hog: HogParams,
        /// Rows per frame.
        height: usize,
        /// Columns per frame.
        width: usize,
    },
}

impl FrontEnd {
    /// The grid of a template of `height x width` frames that lateral shifts move
    /// (`crate::shift`): pixels in patch columns, HOG blocks one block column at a time;
    /// `None` for `PatchHog`, whose parts have their own.
    pub fn grid(&self, height: usize, width: usize) -> Result<Option<Grid>> {
        Ok(Some(match *self {
            FrontEnd::Patch { size, .. } => Grid {
                rows: height,
                cols: width,
                unit: 1,
                step: size,
                step_px: size,
            },
            FrontEnd::Hog(h) => {
                h.len(height, width)?;
                let (cr, cc) = h.cells(height, width);
                Grid {
                    rows: cr + 1 - h.block,
                    cols: cc + 1 - h.block,
                    unit: h.block * h.block * h.bins,
                    step: 1,
                    step_px: h.cell,
                }
            }
            FrontEnd::PatchHog { .. } => return Ok(None),
        }))
    }

    /// Values per template of `height x width` frames (an error naming `frames` when a
    /// frame holds less than one HOG block).
    pub fn template_len(&self, height: usize, width: usize) -> Result<usize> {
        match *self {
            FrontEnd::Patch { .. } => crate::alloc::cells(height, width, "frames"),
            FrontEnd::Hog(h) => h.len(height, width),
            FrontEnd::PatchHog {
                hog,
                height: fh,
                width: fw,
                ..
            } => {
                if (height, width) != (fh, fw) {
                    return Err(Error::shape(
                        "frames",
                        format!(
                            "frames of {fw}x{fh} (hog_size) with features = 'patch+hog', got \
                             {width}x{height}"
                        ),
                    ));
                }
                let patch = crate::alloc::cells(height, width, "frames")?;
                patch
                    .checked_add(hog.len(height, width)?)
                    .ok_or_else(|| Error::invalid("frames", "frames of a size whose templates fit"))
            }
        }
    }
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
    /// HOG's settings when the front end is HOG (`features = "hog"`); `None`: patch
    /// normalisation with `patch_size` and `patch_mode`.
    pub hog: Option<HogParams>,
    /// `features = "patch+hog"`: the frame size `(height, width)` both parts see (`hog`
    /// holds HOG's settings); `None` for one front end.
    pub patch_hog_frame: Option<(usize, usize)>,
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
    /// Candidate search: `Some(K)` scores exactly only the trajectories near the `K` best
    /// anchors of a coarse search per query (`crate::candidates`); `None` = exhaustive.
    pub candidates: Option<usize>,
    /// Largest lateral shift compared, frame pixels (0 = none; `crate::shift`).
    pub max_shift: usize,
    /// Relative cost of a shift step (`crate::shift::Shifts::penalty`).
    pub shift_penalty: f64,
    /// `Some(s)`: only the shift of `s` steps is compared (`crate::shift::Shifts::only`).
    pub shift_step: Option<isize>,
    /// The frame size `(height, width)` of shifted templates (`Some` iff `max_shift > 0`).
    pub shift_frame: Option<(usize, usize)>,
}

/// The parameters as the caller states them (the fields of `seqslam_rs.Params.to_core()`),
/// before the meanings derived from them: [`Settings::compile`] makes the core's [`Params`].
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// Front end: patch normalisation or HOG.
    pub features: FeatureKind,
    /// HOG cell side, pixels.
    pub hog_cell: usize,
    /// HOG orientation bins.
    pub hog_bins: usize,
    /// HOG block side, cells.
    pub hog_block: usize,
    /// Frame size `(height, width)` of `features = "patch+hog"` (its `hog_size`).
    pub patch_hog_frame: Option<(usize, usize)>,
    /// Side of the square patches.
    pub patch_size: usize,
    /// Patch normalisation definition.
    pub patch_mode: PatchMode,
    /// Template storage.
    pub template_type: TemplateType,
    /// SAD normalisation.
    pub sad_scale: SadScale,
    /// Neighbourhood of the normalisation, frames.
    pub r_window: usize,
    /// Neighbourhood normalisation definition, with `eps`.
    pub enhance: EnhanceKind,
    /// The paper normalisation's `eps`.
    pub eps: f64,
    /// Query window of the normalisation across queries (0 = off).
    pub q_window: usize,
    /// Where a sequence lies relative to its query.
    pub window: Window,
    /// Sequence length, frames.
    pub ds: usize,
    /// Shortest sequence searched near the traverse ends (0 = `ds`: every sequence whole).
    pub ds_min: usize,
    /// Lowest speed ratio.
    pub vmin: f64,
    /// Highest speed ratio.
    pub vmax: f64,
    /// Speed ratio step.
    pub vstep: f64,
    /// Average speed ratio the velocities are scaled by.
    pub v_av: f64,
    /// Trajectory score.
    pub score: Score,
    /// Acceptance rule, with `threshold`.
    pub criterion: CriterionKind,
    /// The acceptance rule's threshold.
    pub threshold: f32,
    /// Exclusion window of the second-best score, frames (half on each side).
    pub r_exclude: usize,
    /// Candidate search: `Some(K)`, or `None` for the exhaustive search.
    pub candidates: Option<usize>,
    /// Largest lateral shift compared, frame pixels (0 = none).
    pub max_shift: usize,
    /// A shift of `s` steps multiplies its mean difference by `1 + shift_penalty |s|`.
    pub shift_penalty: f64,
    /// `Some(s)`: compare only the shift of `s` steps of each front end's grid (clamped to
    /// its `-K ..= K`), with `max_shift > 0`; `None`: every shift up to `max_shift`.
    pub shift_step: Option<isize>,
    /// The frame size `(height, width)` the templates are made of: required with
    /// `max_shift > 0` (the grid of a template), else `None`.
    pub shift_frame: Option<(usize, usize)>,
}

impl Settings {
    /// The validated [`Params`] these settings mean: the trajectory set, the exclusion
    /// half-width, the cell floor of the last normalisation, HOG's settings.
    pub fn compile(&self) -> Result<Params> {
        let enhance = self.enhance.with_eps(self.eps);
        let trajectories = Trajectories::new(
            self.window,
            self.ds,
            self.vmin,
            self.vmax,
            self.vstep,
            self.v_av,
        )
        .and_then(|t| {
            let min_len = if self.ds_min == 0 {
                t.len()
            } else {
                self.ds_min
            };
            t.with_min_len(min_len)
        })?;
        let hog_params = HogParams {
            cell: self.hog_cell,
            bins: self.hog_bins,
            block: self.hog_block,
        };
        let (hog, patch_hog_frame) = match self.features {
            FeatureKind::Patch => (None, None),
            FeatureKind::Hog => (Some(hog_params), None),
            FeatureKind::PatchHog => {
                let frame = self.patch_hog_frame.ok_or_else(|| {
                    Error::invalid("hog_size", "the frame size of features = 'patch+hog'")
                })?;
                (Some(hog_params), Some(frame))
            }
        };
        let params = Params {
            hog,
            patch_hog_frame,
            patch_size: self.patch_size,
            patch_mode: self.patch_mode,
            template_type: self.template_type,
            sad_scale: self.sad_scale,
            r_window: self.r_window,
            enhance,
            q_window: self.q_window,
            trajectories,
            search: SearchOptions {
                score: self.score,
                exclusion_half: self.r_exclude / 2,
                // The search reads the cells of the last normalisation.
                floor_cell: if self.q_window > 0 {
                    crate::across::cell_floor(self.q_window)
                } else {
                    enhance.cell_floor(self.r_window)
                },
                criterion: self
                    .criterion
                    .with_threshold(self.threshold, self.ds, self.score),
            },
            candidates: self.candidates,
            max_shift: self.max_shift,
            shift_penalty: self.shift_penalty,
            shift_step: self.shift_step,
            shift_frame: self.shift_frame,
        };
        params.validate()?;
        Ok(params)
    }
}

impl Params {
    /// Checks the combinations the stages rely on.
    pub fn validate(&self) -> Result<()> {
        if self.patch_size == 0 {
            return Err(Error::invalid("patch_size", "an integer >= 1, got 0"));
        }
        if let Some(h) = self.hog {
            h.check()?;
        }
        if let Some((height, width)) = self.patch_hog_frame {
            if self.hog.is_none() || height == 0 || width == 0 {
                return Err(Error::invalid(
                    "hog_size",
                    "a frame size of at least one pixel, with HOG settings, for features = 'patch+hog'",
                ));
            }
            self.front_end().template_len(height, width).map_err(|e| {
                Error::invalid(
                    "hog_size",
                    format!("a frame holding one HOG block ({})", e.expected),
                )
            })?;
        }
        check_enhance(self.r_window, self.enhance)?;
        check_q_window(self.q_window)?;
        if self.q_window > 0 && self.enhance.needs_global_min() {
            return Err(Error::invalid(
                "q_window",
                "0 with enhance = 'openseqslam' (its global min-shift is not defined \
                 across queries)",
            ));
        }
        if let Some(k) = self.candidates {
            check_candidates(k, self)?;
        }
        self.check_shift()?;
        if (self.hog.is_none() || self.patch_hog_frame.is_some())
            && self.patch_mode == PatchMode::OpenSeqSlam
            && self.template_type == TemplateType::F32
        {
            return Err(Error::invalid(
                "template_dtype",
                "'uint8' with OpenSeqSLAM patch normalisation",
            ));
        }
        Ok(())
    }

    /// Checks `max_shift` with its frame size, SAD scale and front end.
    fn check_shift(&self) -> Result<()> {
        if self.shift_step.is_some() && self.max_shift == 0 {
            return Err(Error::invalid("shift_step", "None with max_shift = 0"));
        }
        match (self.max_shift, self.shift_frame) {
            (0, None) => return Ok(()),
            (0, Some(_)) => {
                return Err(Error::invalid("shift_frame", "None with max_shift = 0"));
            }
            (_, None) => {
                return Err(Error::invalid(
                    "shift_frame",
                    "the frame size (height, width) of the templates with max_shift > 0",
                ));
            }
            _ => {}
        }
        if self.sad_scale != SadScale::PerPixel {
            return Err(Error::invalid(
                "sad_scale",
                "'pixel' with max_shift > 0 (overlaps of different lengths are compared by \
                 their mean difference)",
            ));
        }
        match self.parts() {
            Some((a, b, _)) => {
                a.shifts()?;
                b.shifts()?;
            }
            None => {
                self.shifts()?;
            }
        }
        Ok(())
    }

    /// Whether templates are laid out column-major for lateral shifts (`max_shift > 0`:
    /// grid column outermost, `crate::shift`), not in the front end's row-major order.
    pub fn columns(&self) -> bool {
        self.max_shift > 0
    }

    /// The lateral shifts of a single front end (`None` with `max_shift = 0`; with
    /// `features = "patch+hog"` each of [`Params::parts`] has its own).
    pub fn shifts(&self) -> Result<Option<Shifts>> {
        let Some((height, width)) = self.shift_frame.filter(|_| self.max_shift > 0) else {
            return Ok(None);
        };
        let Some(grid) = self.front_end().grid(height, width)? else {
            return Ok(None);
        };
        let all = Shifts::new(grid, self.max_shift, self.shift_penalty)?;
        Ok(Some(match self.shift_step {
            Some(s) => all.only(s),
            None => all,
        }))
    }

    /// The front end and its settings.
    pub fn front_end(&self) -> FrontEnd {
        match (self.hog, self.patch_hog_frame) {
            (None, _) => FrontEnd::Patch {
                size: self.patch_size,
                mode: self.patch_mode,
            },
            (Some(h), None) => FrontEnd::Hog(h),
            (Some(hog), Some((height, width))) => FrontEnd::PatchHog {
                size: self.patch_size,
                mode: self.patch_mode,
                hog,
                height,
                width,
            },
        }
    }

    /// With `features = "patch+hog"`: the parameters of the patch part and of the HOG part
    /// (the same search), and the patch part's values per template (the first ones).
    pub fn parts(&self) -> Option<(Params, Params, usize)> {
        let (h, w) = self.patch_hog_frame?;
        let one = Params {
            patch_hog_frame: None,
            ..self.clone()
        };
        Some((
            Params {
                hog: None,
                ..one.clone()
            },
            one,
            h * w,
        ))
    }

    /// Refuses `features = "patch+hog"` where a caller must run its parts itself (`what`
    /// names the entry point).
    pub fn check_one_front_end(&self, what: &str) -> Result<()> {
        if self.patch_hog_frame.is_some() {
            return Err(Error::invalid(
                "features",
                format!(
                    "'patch' or 'hog' in {what} (features = 'patch+hog' runs as its two parts)"
                ),
            ));
        }
        Ok(())
    }

    /// The uint8 value of a float32 template value (the quantisation of uint8 templates).
    pub fn quantise(&self, v: f32) -> u8 {
        match self.hog {
            None => ((crate::patch::Z_SCALE * v as f64).round_ties_even() + crate::patch::Z_OFFSET)
                .clamp(0.0, 255.0) as u8,
            Some(_) => crate::hog::quantise(v),
        }
    }

    /// The `eps` of the normalisation across queries (the paper normalisation's).
    pub fn q_eps(&self) -> f32 {
        match self.enhance {
            EnhanceMode::Paper { eps } => eps as f32,
            EnhanceMode::OpenSeqSlam => 0.0,
        }
    }

    /// What one value's absolute difference is divided by in a per-pixel SAD: the unit of
    /// a template value (paper uint8 templates hold 16 z, HOG ones 255 v; OpenSeqSLAM's
    /// and float32 ones hold z or v).
    pub fn sad_unit(&self) -> f32 {
        match (self.template_type, self.front_end()) {
            (TemplateType::F32, _) => 1.0,
            (TemplateType::U8, FrontEnd::Hog(_)) => crate::hog::HOG_SCALE,
            // Each part is divided by its own unit (`Params::parts`); this one is never used.
            (TemplateType::U8, FrontEnd::PatchHog { .. }) => 1.0,
            (TemplateType::U8, FrontEnd::Patch { mode, .. }) => match mode {
                PatchMode::Paper => crate::patch::Z_SCALE as f32,
                PatchMode::OpenSeqSlam => 1.0,
            },
        }
    }

    /// The SAD divisor for `d` pixels per template and `n_ref` references.
    pub fn sad_divisor(&self, d: usize, n_ref: usize) -> f32 {
        match self.sad_scale {
            SadScale::PerReference => n_ref as f32,
            SadScale::PerPixel => per_value_divisor(self.sad_unit(), d),
        }
    }
}

/// The divisor of a per-pixel SAD over `len` values of templates whose values are in units
/// of `unit` (`Params::sad_unit`): the one expression of it, for whole templates and for
/// the overlaps of lateral shifts alike (so an unshifted overlap has the plain SAD's bits).
pub fn per_value_divisor(unit: f32, len: usize) -> f32 {
    unit * len as f32
}

#[cfg(test)]
pub(crate) mod tests_support {
    use super::*;

    /// The paper's settings, for tests.
    pub(crate) fn paper_settings() -> Settings {
        Settings {
            features: FeatureKind::Patch,
            hog_cell: 8,
            hog_bins: 9,
            hog_block: 2,
            patch_hog_frame: None,
            patch_size: 8,
            patch_mode: PatchMode::Paper,
            template_type: TemplateType::U8,
            sad_scale: SadScale::PerPixel,
            r_window: 10,
            enhance: EnhanceKind::Paper,
            eps: 1e-6,
            q_window: 0,
            window: Window::Trailing,
            ds: 10,
            ds_min: 0,
            vmin: 0.8,
            vmax: 1.2,
            vstep: 0.1,
            v_av: 1.0,
            score: Score::Mean,
            criterion: CriterionKind::Score,
            threshold: -0.5,
            r_exclude: 10,
            candidates: None,
            max_shift: 0,
            shift_penalty: 0.0,
            shift_step: None,
            shift_frame: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::tests_support::paper_settings as paper;
    use super::*;

    #[test]
    fn settings_compile_to_their_derived_meanings() {
        let p = paper().compile().unwrap();
        // ds_min = 0: every sequence whole.
        assert_eq!(p.trajectories.min_len, p.trajectories.len());
        assert_eq!(p.search.exclusion_half, 5);
        assert_eq!(
            p.search.floor_cell,
            EnhanceMode::Paper { eps: 1e-6 }.cell_floor(10)
        );
        assert!(p.hog.is_none());
        let short = Settings {
            ds_min: 4,
            ..paper()
        }
        .compile()
        .unwrap();
        assert_eq!(short.trajectories.min_len, 4);
        // The floor of the last normalisation: across queries when it is on.
        let across = Settings {
            q_window: 20,
            ..paper()
        }
        .compile()
        .unwrap();
        assert_eq!(across.search.floor_cell, crate::across::cell_floor(20));
        let hog = Settings {
            features: FeatureKind::Hog,
            hog_cell: 4,
            ..paper()
        }
        .compile()
        .unwrap();
        assert_eq!(
            hog.hog,
            Some(HogParams {
                cell: 4,
                bins: 9,
                block: 2
            })
        );
        // z: the score threshold scaled by sqrt(ds).
        let z = Settings {
            criterion: CriterionKind::Z,
            threshold: -2.0,
            ..paper()
        }
        .compile()
        .unwrap();
        assert_eq!(
            z.search.criterion,
            CriterionKind::Z.with_threshold(-2.0, 10, Score::Mean)
        );
        // Invalid settings are refused by the same validation as Params.
        let e = Settings {
            q_window: MAX_R_WINDOW + 1,
            ..paper()
        }
        .compile()
        .unwrap_err();
        assert_eq!(e.name, "q_window");
        let e = Settings {
            candidates: Some(0),
            ..paper()
        }
        .compile()
        .unwrap_err();
        assert_eq!(e.name, "candidates");
    }
}
