//! Patch normalisation: a z-score within each non-overlapping `P x P` patch (eq. 2-3).

use crate::alloc::try_zeros;
use crate::error::{Error, Result};
use crate::frames::FrameShape;
use crate::simd::SimdLevel;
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
    /// The frame as bytes when the pixels are uint8 (the fast path of [`normalise_u8`]).
    fn bytes(frame: &[Self]) -> Option<&[u8]> {
        let _ = frame;
        None
    }
}
impl Pixel for u8 {
    const EXTREME: bool = false;
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn bytes(frame: &[u8]) -> Option<&[u8]> {
        Some(frame)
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

fn check(frames_len: usize, shape: FrameShape, patch_size: usize) -> Result<()> {
    if patch_size == 0 {
        return Err(Error::invalid("patch_size", "an integer >= 1, got 0"));
    }
    shape.check(frames_len).map(|_| ())
}

/// Round half away from zero (MATLAB's rounding), then saturate to uint8.
fn saturate_u8(x: f64) -> u8 {
    saturated(x) as u8
}

/// [`saturate_u8`]'s value as a float64 (an integer in `0 ..= 255` for a finite `x`).
#[inline(always)]
fn saturated(x: f64) -> f64 {
    x.round().clamp(0.0, 255.0)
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

/// Two-pass mean and sum of squared deviations of a patch (float64), of the pixels
/// divided by the returned divisor. It is 1 unless the squares overflow or underflow (float
/// pixels beyond about 1e150 or below 1e-150, subnormals included): the pixels are then
/// divided by their largest magnitude, which leaves every z-score as it is.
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
            let (mean, ss, n) = scaled_moments(frame, w, ys, xs, big);
            return (mean, ss, n, big);
        }
    }
    (mean, ss, n, 1.0)
}

/// [`patch_moments`] of the pixels divided by `div` (a division, not a product with
/// `1 / div`: the reciprocal of a subnormal magnitude overflows).
fn scaled_moments<T: Pixel>(
    frame: &[T],
    w: usize,
    ys: &std::ops::Range<usize>,
    xs: &std::ops::Range<usize>,
    div: f64,
) -> (f64, f64, usize) {
    let n = ys.len() * xs.len();
    let mut sum = 0.0;
    for y in ys.clone() {
        for x in xs.clone() {
            sum += frame[y * w + x].to_f64() / div;
        }
    }
    let mean = sum / n as f64;
    let mut ss = 0.0;
    for y in ys.clone() {
        for x in xs.clone() {
            let d = frame[y * w + x].to_f64() / div - mean;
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

/// Normalises one patch into `out` (the frame's layout), writing `emit(z)` for every pixel
/// of a normalised patch and `flat` for every pixel of a zero-variance patch.
#[allow(clippy::too_many_arguments)] // a kernel: one patch's operands and output
#[inline(always)]
fn normalise_patch<T: Pixel, O: Stored>(
    frame: &[T],
    w: usize,
    ys: std::ops::Range<usize>,
    xs: std::ops::Range<usize>,
    complete: bool,
    mode: PatchMode,
    out: &mut [O],
    emit: &impl Fn(f64) -> O,
    flat: O,
) {
    if mode == PatchMode::OpenSeqSlam && !complete {
        for y in ys.clone() {
            for x in xs.clone() {
                out[y * w + x] = O::keep(frame[y * w + x].to_f64());
            }
        }
        return;
    }
    let (mean, ss, n, div) = patch_moments(frame, w, &ys, &xs);
    let std = patch_std(ss, n, mode);
    for y in ys.clone() {
        for x in xs.clone() {
            out[y * w + x] = if std > 0.0 {
                emit((frame[y * w + x].to_f64() / div - mean) / std)
            } else {
                flat
            };
        }
    }
}

/// The patch's std from its sum of squared deviations over `n` pixels.
#[inline(always)]
fn patch_std(ss: f64, n: usize, mode: PatchMode) -> f64 {
    let dof = match mode {
        PatchMode::Paper => n as f64,
        PatchMode::OpenSeqSlam => (n as f64 - 1.0).max(0.0),
    };
    if dof > 0.0 {
        (ss / dof).sqrt()
    } else {
        0.0
    }
}

/// Normalises one frame into `out` (same length), patch by patch.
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
        normalise_patch(frame, w, ys, xs, complete, mode, out, &emit, flat)
    });
}

/// Side of the patches of the fast path.
const FAST_P: usize = 8;

/// The uint8 template value of a z-score (see [`normalise_u8`]).
#[inline(always)]
fn quantise(mode: PatchMode, z: f64) -> u8 {
    quantised(mode, z) as u8
}

/// The uint8 template value of a z-score as a float64: an integer in `0 ..= 255` for a
/// finite `z` (NaN otherwise, which `as u8` makes 0).
#[inline(always)]
fn quantised(mode: PatchMode, z: f64) -> f64 {
    match mode {
        PatchMode::Paper => ((Z_SCALE * z).round_ties_even() + Z_OFFSET).clamp(0.0, 255.0),
        PatchMode::OpenSeqSlam => saturated(127.0 + z.round()),
    }
}

/// The uint8 template value of a flat (zero-variance) patch.
fn flat_u8(mode: PatchMode) -> u8 {
    match mode {
        PatchMode::Paper => Z_OFFSET as u8,
        PatchMode::OpenSeqSlam => 0,
    }
}

/// One complete 8 x 8 patch of a uint8 frame. Its moments come from integer sums: with
/// 64 pixels the two-pass float64 moments are exact, so `sum x` and `sum x^2` give the
/// same bits. With `CORRECTED` the per-pixel `(x - mean) / std` is a product with
/// `1 / std` corrected by its exact FMA residual, the correctly rounded quotient (the
/// same bits; callers enable FMA), so the pixel loop vectorises without divisions.
#[inline(always)]
fn patch8<const CORRECTED: bool>(
    frame: &[u8],
    w: usize,
    y0: usize,
    x0: usize,
    mode: PatchMode,
    out: &mut [u8],
) {
    let (mut s1, mut s2) = (0u32, 0u32);
    for y in y0..y0 + FAST_P {
        for &v in &frame[y * w + x0..][..FAST_P] {
            s1 += v as u32;
            s2 += v as u32 * v as u32;
        }
    }
    let n = (FAST_P * FAST_P) as f64;
    let mean = s1 as f64 / n;
    let std = patch_std(s2 as f64 - s1 as f64 * s1 as f64 / n, FAST_P * FAST_P, mode);
    if std <= 0.0 {
        for y in y0..y0 + FAST_P {
            out[y * w + x0..][..FAST_P].fill(flat_u8(mode));
        }
        return;
    }
    let inv = 1.0 / std;
    let mut zs = [0f64; FAST_P];
    for y in y0..y0 + FAST_P {
        let (src, dst) = (
            &frame[y * w + x0..][..FAST_P],
            &mut out[y * w + x0..][..FAST_P],
        );
        for (zv, &v) in zs.iter_mut().zip(src) {
            let a = v as f64 - mean;
            *zv = if CORRECTED {
                let q = a * inv;
                (-q).mul_add(std, a).mul_add(inv, q)
            } else {
                a / std
            };
        }
        for (o, &z) in dst.iter_mut().zip(&zs) {
            // SAFETY: `z` is finite (std > 0), so the value is an integer in 0 ..= 255: the
            // unchecked conversion is exact, `quantise`'s value, and it vectorises (the
            // saturating `as` does not).
            *o = unsafe { quantised(mode, z).to_int_unchecked::<i32>() } as u8;
        }
    }
}

/// [`normalise_frame`] for uint8 frames and 8 x 8 patches: complete patches by [`patch8`]
/// (plain loops, no closures, so all of it gets the caller's instruction set).
#[inline(always)]
fn normalise_frame8<const CORRECTED: bool>(
    frame: &[u8],
    shape: FrameShape,
    mode: PatchMode,
    out: &mut [u8],
) {
    let (h, w) = (shape.height, shape.width);
    let (full_h, full_w) = (h / FAST_P * FAST_P, w / FAST_P * FAST_P);
    for y0 in (0..full_h).step_by(FAST_P) {
        for x0 in (0..full_w).step_by(FAST_P) {
            patch8::<CORRECTED>(frame, w, y0, x0, mode, out);
        }
    }
    if full_h < h || full_w < w {
        let emit = |z| quantise(mode, z);
        for_each_patch(h, w, FAST_P, |ys, xs, complete| {
            if !complete {
                normalise_patch(frame, w, ys, xs, complete, mode, out, &emit, flat_u8(mode));
            }
        });
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,fma")]
fn normalise_frame8_avx512(frame: &[u8], shape: FrameShape, mode: PatchMode, out: &mut [u8]) {
    normalise_frame8::<true>(frame, shape, mode, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn normalise_frame8_avx2(frame: &[u8], shape: FrameShape, mode: PatchMode, out: &mut [u8]) {
    normalise_frame8::<true>(frame, shape, mode, out)
}

/// One frame into uint8 templates at `level` (uint8 pixels in 8 x 8 patches by the fast
/// path, everything else by [`normalise_frame`]).
fn normalise_frame_u8<T: Pixel>(
    frame: &[T],
    shape: FrameShape,
    p: usize,
    mode: PatchMode,
    out: &mut [u8],
    level: SimdLevel,
) {
    let Some(bytes) = T::bytes(frame).filter(|_| p == FAST_P) else {
        return normalise_frame(
            frame,
            shape,
            p,
            mode,
            out,
            |z| quantise(mode, z),
            flat_u8(mode),
        );
    };
    crate::simd::dispatch!(level,
        avx512 => normalise_frame8_avx512(bytes, shape, mode, out),
        avx2 => normalise_frame8_avx2(bytes, shape, mode, out),
        scalar => normalise_frame8::<false>(bytes, shape, mode, out),
    )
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
    normalise_u8_at(
        frames,
        shape,
        patch_size,
        mode,
        n_threads,
        SimdLevel::best(),
    )
}

/// [`normalise_u8`] at a given instruction set (the same bits at every level).
pub fn normalise_u8_at<T: Pixel>(
    frames: &[T],
    shape: FrameShape,
    patch_size: usize,
    mode: PatchMode,
    n_threads: usize,
    level: SimdLevel,
) -> Result<Vec<u8>> {
    check(frames.len(), shape, patch_size)?;
    let d = shape.pixels();
    let mut out = try_zeros(frames.len(), "frames")?;
    for_row_chunks(&mut out, d, n_threads, |first, chunk| {
        for (i, row) in chunk.chunks_mut(d).enumerate() {
            let frame = &frames[(first + i) * d..(first + i + 1) * d];
            normalise_frame_u8(frame, shape, patch_size, mode, row, level);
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
    let mut out = try_zeros(frames.len(), "frames")?;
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

    use crate::testutil::shape;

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
    fn fast_path_has_the_generic_bits_at_every_level() {
        // Complete 8 x 8 patches by the fast path, remainder strips by the generic code;
        // noise, flat patches and two-level patches (exact half-way z-scores).
        for (h, w) in [(32, 64), (37, 70), (8, 8), (9, 17)] {
            let n = 6;
            let s = shape(n, h, w);
            let mut frames = crate::testutil::noise(n * h * w, (h * w) as u64);
            frames[..h * w].fill(9);
            for (i, v) in frames[h * w..2 * h * w].iter_mut().enumerate() {
                *v = if i % 3 == 0 { 20 } else { 200 };
            }
            for mode in [PatchMode::Paper, PatchMode::OpenSeqSlam] {
                let mut want = vec![0u8; frames.len()];
                for (f, o) in frames.chunks(h * w).zip(want.chunks_mut(h * w)) {
                    normalise_frame(f, s, 8, mode, o, |z| quantise(mode, z), flat_u8(mode));
                }
                for level in SimdLevel::available() {
                    let got = normalise_u8_at(&frames, s, 8, mode, 2, level).unwrap();
                    assert_eq!(got, want, "{mode:?} {level:?} {h}x{w}");
                }
            }
        }
    }

    #[test]
    fn bad_shapes_are_errors() {
        assert!(normalise_u8(&[0u8; 4], shape(1, 2, 2), 0, PatchMode::Paper, 1).is_err());
        assert!(normalise_u8(&[0u8; 4], shape(1, 2, 3), 8, PatchMode::Paper, 1).is_err());
        assert!(normalise_f32::<u8>(&[], shape(0, 2, 2), 8, 1).is_err());
    }
}
