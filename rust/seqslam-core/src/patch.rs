//! Patch normalisation: a z-score within each non-overlapping `P x P` patch (eq. 2-3).

use crate::alloc::try_filled;
use crate::error::{Error, Result};
use crate::threads::for_row_chunks;

/// Which definition of patch normalisation to apply (see `docs/algorithm.md`, section 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PatchMode {
    /// Population std; flat patch -> 0; the remainder strip is a smaller patch of its own.
    Paper,
    /// OpenSeqSLAM: sample std; `127 + round(z)`; flat patch -> 0; remainder strip untouched.
    OpenSeqSlam,
}

/// Scale of the uint8 quantisation of paper-mode z-scores: `q = round(16 z) + 128`.
pub const Z_SCALE: f64 = 16.0;
/// Offset of the uint8 quantisation of paper-mode z-scores.
pub const Z_OFFSET: f64 = 128.0;

/// A pixel type the normaliser accepts.
pub trait Pixel: Copy + Send + Sync {
    /// Whether squared deviations can leave float64's normal range (tiny or huge floats).
    const EXTREME: bool;
    /// The value as float64.
    fn to_f64(self) -> f64;
}
impl Pixel for u8 {
    const EXTREME: bool = false;
    fn to_f64(self) -> f64 {
        self as f64
    }
}
impl Pixel for f32 {
    const EXTREME: bool = true;
    fn to_f64(self) -> f64 {
        self as f64
    }
}
impl Pixel for f64 {
    const EXTREME: bool = true;
    fn to_f64(self) -> f64 {
        self
    }
}

/// Shape of a stack of frames, `[n, height, width]`, row-major.
#[derive(Debug, Clone, Copy)]
pub struct FrameShape {
    /// Number of frames.
    pub n: usize,
    /// Rows per frame.
    pub height: usize,
    /// Columns per frame.
    pub width: usize,
}

impl FrameShape {
    fn pixels(&self) -> usize {
        self.height * self.width
    }
}

fn check(frames_len: usize, shape: FrameShape, patch_size: usize) -> Result<()> {
    if patch_size == 0 {
        return Err(Error::invalid("patch_size", "an integer >= 1, got 0"));
    }
    if shape.n == 0 || shape.height == 0 || shape.width == 0 {
        return Err(Error::invalid(
            "frames",
            format!(
                "a non-empty [N, H, W] array, got [{}, {}, {}]",
                shape.n, shape.height, shape.width
            ),
        ));
    }
    if frames_len != shape.n * shape.pixels() {
        return Err(Error::invalid(
            "frames",
            format!(
                "{} values for shape {:?}, got {}",
                shape.n * shape.pixels(),
                shape,
                frames_len
            ),
        ));
    }
    Ok(())
}

/// Round half away from zero (MATLAB's rounding), then saturate to uint8.
fn saturate_u8(x: f64) -> u8 {
    x.round().clamp(0.0, 255.0) as u8
}

/// Visits every patch of one frame as `(rows, cols, is_complete)`.
fn for_each_patch(
    h: usize,
    w: usize,
    p: usize,
    mut f: impl FnMut(std::ops::Range<usize>, std::ops::Range<usize>, bool),
) {
    for y0 in (0..h).step_by(p) {
        for x0 in (0..w).step_by(p) {
            let (y1, x1) = ((y0 + p).min(h), (x0 + p).min(w));
            f(y0..y1, x0..x1, y1 - y0 == p && x1 - x0 == p);
        }
    }
}

/// Two-pass mean and sum of squared deviations of a patch (float64), of the pixels times
/// the returned scale. The scale is 1 unless the squares overflow or underflow (float
/// pixels near 1e155 or 1e-150): the pixels are then divided by their largest magnitude,
/// which leaves every z-score as it is.
fn patch_moments<T: Pixel>(
    frame: &[T],
    w: usize,
    ys: &std::ops::Range<usize>,
    xs: &std::ops::Range<usize>,
) -> (f64, f64, usize, f64) {
    let (mean, ss, n) = scaled_moments(frame, w, ys, xs, 1.0);
    if T::EXTREME && (!ss.is_finite() || ss < 1e-250) {
        let big = ys
            .clone()
            .flat_map(|y| xs.clone().map(move |x| frame[y * w + x].to_f64().abs()))
            .fold(0.0, f64::max);
        if big > 0.0 && big.is_finite() {
            let (mean, ss, n) = scaled_moments(frame, w, ys, xs, 1.0 / big);
            return (mean, ss, n, 1.0 / big);
        }
    }
    (mean, ss, n, 1.0)
}

fn scaled_moments<T: Pixel>(
    frame: &[T],
    w: usize,
    ys: &std::ops::Range<usize>,
    xs: &std::ops::Range<usize>,
    scale: f64,
) -> (f64, f64, usize) {
    let n = ys.len() * xs.len();
    let mut sum = 0.0;
    for y in ys.clone() {
        for x in xs.clone() {
            sum += frame[y * w + x].to_f64() * scale;
        }
    }
    let mean = sum / n as f64;
    let mut ss = 0.0;
    for y in ys.clone() {
        for x in xs.clone() {
            let d = frame[y * w + x].to_f64() * scale - mean;
            ss += d * d;
        }
    }
    (mean, ss, n)
}

/// A template value type; `keep` stores a pixel of an untouched remainder strip.
trait Stored: Copy {
    fn keep(x: f64) -> Self;
}
impl Stored for u8 {
    fn keep(x: f64) -> Self {
        saturate_u8(x)
    }
}
impl Stored for f32 {
    fn keep(x: f64) -> Self {
        x as f32
    }
}

/// Normalises one frame into `out` (same length), writing `emit(z)` for every pixel of a
/// normalised patch and `flat` for every pixel of a zero-variance patch.
fn normalise_frame<T: Pixel, O: Stored>(
    frame: &[T],
    shape: FrameShape,
    p: usize,
    mode: PatchMode,
    out: &mut [O],
    emit: impl Fn(f64) -> O,
    flat: O,
) {
    let w = shape.width;
    for_each_patch(shape.height, w, p, |ys, xs, complete| {
        if mode == PatchMode::OpenSeqSlam && !complete {
            for y in ys.clone() {
                for x in xs.clone() {
                    out[y * w + x] = O::keep(frame[y * w + x].to_f64());
                }
            }
            return;
        }
        let (mean, ss, n, scale) = patch_moments(frame, w, &ys, &xs);
        let dof = match mode {
            PatchMode::Paper => n as f64,
            PatchMode::OpenSeqSlam => (n as f64 - 1.0).max(0.0),
        };
        let std = if dof > 0.0 { (ss / dof).sqrt() } else { 0.0 };
        for y in ys.clone() {
            for x in xs.clone() {
                out[y * w + x] = if std > 0.0 {
                    emit((frame[y * w + x].to_f64() * scale - mean) / std)
                } else {
                    flat
                };
            }
        }
    });
}

/// Patch-normalises frames `[n, H, W]` into uint8 templates `[n, H*W]` (row-major flatten).
///
/// `Paper`: `clamp(round_half_even(16 z) + 128, 0, 255)`, flat patch -> 128 (z = 0).
/// `OpenSeqSlam`: `clamp(127 + round(z), 0, 255)`, flat patch -> 0, remainder strip keeps
/// the original pixel (rounded, saturated).
pub fn normalise_u8<T: Pixel>(
    frames: &[T],
    shape: FrameShape,
    patch_size: usize,
    mode: PatchMode,
    n_threads: usize,
) -> Result<Vec<u8>> {
    check(frames.len(), shape, patch_size)?;
    let d = shape.pixels();
    let mut out = try_filled(frames.len(), 0u8, "frames")?;
    for_row_chunks(&mut out, d, n_threads, |first, chunk| {
        for (i, row) in chunk.chunks_mut(d).enumerate() {
            let frame = &frames[(first + i) * d..(first + i + 1) * d];
            match mode {
                PatchMode::Paper => normalise_frame(
                    frame,
                    shape,
                    patch_size,
                    mode,
                    row,
                    |z| ((Z_SCALE * z).round_ties_even() + Z_OFFSET).clamp(0.0, 255.0) as u8,
                    Z_OFFSET as u8,
                ),
                PatchMode::OpenSeqSlam => normalise_frame(
                    frame,
                    shape,
                    patch_size,
                    mode,
                    row,
                    |z| saturate_u8(127.0 + z.round()),
                    0,
                ),
            }
        }
    });
    Ok(out)
}

/// Patch-normalises frames `[n, H, W]` into float32 z-score templates `[n, H*W]`
/// (paper definition: population std, flat patch -> 0, remainder strip as its own patch).
pub fn normalise_f32<T: Pixel>(
    frames: &[T],
    shape: FrameShape,
    patch_size: usize,
    n_threads: usize,
) -> Result<Vec<f32>> {
    check(frames.len(), shape, patch_size)?;
    let d = shape.pixels();
    let mut out = try_filled(frames.len(), 0f32, "frames")?;
    for_row_chunks(&mut out, d, n_threads, |first, chunk| {
        for (i, row) in chunk.chunks_mut(d).enumerate() {
            let frame = &frames[(first + i) * d..(first + i + 1) * d];
            normalise_frame(
                frame,
                shape,
                patch_size,
                PatchMode::Paper,
                row,
                |z| z as f32,
                0.0,
            );
        }
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(n: usize, h: usize, w: usize) -> FrameShape {
        FrameShape {
            n,
            height: h,
            width: w,
        }
    }

    #[test]
    fn flat_patches_follow_each_mode() {
        let frames = vec![7u8; 64];
        let s = shape(1, 8, 8);
        assert!(normalise_u8(&frames, s, 8, PatchMode::Paper, 1)
            .unwrap()
            .iter()
            .all(|&v| v == 128));
        assert!(normalise_u8(&frames, s, 8, PatchMode::OpenSeqSlam, 1)
            .unwrap()
            .iter()
            .all(|&v| v == 0));
    }

    #[test]
    fn two_level_patch_has_unit_z() {
        // Half 0, half 10: population mean 5, std 5 -> z = -1, +1.
        let frames: Vec<u8> = (0..64).map(|i| if i < 32 { 0 } else { 10 }).collect();
        let z = normalise_f32(&frames, shape(1, 8, 8), 8, 1).unwrap();
        assert!(z[..32].iter().all(|&v| (v + 1.0).abs() < 1e-6));
        assert!(z[32..].iter().all(|&v| (v - 1.0).abs() < 1e-6));
        let q = normalise_u8(&frames, shape(1, 8, 8), 8, PatchMode::Paper, 1).unwrap();
        assert_eq!((q[0], q[63]), (112, 144));
    }

    #[test]
    fn openseqslam_keeps_remainder_strip() {
        let frames: Vec<u8> = (0..90).map(|i| (i * 3 % 251) as u8).collect();
        let out = normalise_u8(&frames, shape(1, 9, 10), 8, PatchMode::OpenSeqSlam, 2).unwrap();
        assert_eq!(out[8], frames[8]);
        assert_eq!(out[89], frames[89]);
    }

    #[test]
    fn bad_shapes_are_errors() {
        assert!(normalise_u8(&[0u8; 4], shape(1, 2, 2), 0, PatchMode::Paper, 1).is_err());
        assert!(normalise_u8(&[0u8; 4], shape(1, 2, 3), 8, PatchMode::Paper, 1).is_err());
        assert!(normalise_f32::<u8>(&[], shape(0, 2, 2), 8, 1).is_err());
    }
}
