//! Histograms of oriented gradients (Dalal and Triggs, CVPR 2005) of uint8 grey frames, as
//! `skimage.feature.hog` defines them: central-difference gradients, hard orientation
//! binning of the unsigned angle, per-cell sums of the gradient magnitude, blocks of
//! `block x block` cells at a stride of one cell, L2-Hys block normalisation. The exact
//! definition is in `docs/algorithm.md`, section 1b.
//!
//! The per-pixel work (gradient, magnitude, orientation bin) runs at the instruction set
//! asked for; every level performs the same float32 operations in the same order, so the
//! templates are the same bits at every level. Cell sums and blocks are shared code.

use crate::alloc::{cells, try_collect, try_filled};
use crate::error::{Error, Result};
use crate::frames::FrameShape;
use crate::simd::SimdLevel;
use crate::threads::for_chunks_with;

/// Most orientation bins accepted (one bin per degree).
pub const MAX_BINS: usize = 180;
/// Largest cell side and block side accepted (a template must stay small).
pub const MAX_CELL: usize = 1024;
/// uint8 quantisation of a normalised HOG value `v` in `[0, 1)`: `round(255 v)`.
pub const HOG_SCALE: f32 = 255.0;
/// L2-Hys clipping value (Dalal and Triggs; skimage).
pub const L2HYS_CLIP: f32 = 0.2;
/// The `eps` of both L2 normalisations of L2-Hys (skimage's `1e-5`).
pub const L2HYS_EPS: f32 = 1e-5;

/// The HOG settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HogParams {
    /// Side of a square cell, pixels.
    pub cell: usize,
    /// Orientation bins over 0..180 degrees.
    pub bins: usize,
    /// Side of a square block, cells.
    pub block: usize,
}

impl HogParams {
    /// Checks the settings (errors name `hog_cell`, `hog_bins`, `hog_block`).
    pub fn check(&self) -> Result<()> {
        if !(1..=MAX_CELL).contains(&self.cell) {
            return Err(Error::invalid(
                "hog_cell",
                format!("an integer from 1 to {MAX_CELL}, got {}", self.cell),
            ));
        }
        if !(1..=MAX_BINS).contains(&self.bins) {
            return Err(Error::invalid(
                "hog_bins",
                format!("an integer from 1 to {MAX_BINS}, got {}", self.bins),
            ));
        }
        if !(1..=MAX_CELL).contains(&self.block) {
            return Err(Error::invalid(
                "hog_block",
                format!("an integer from 1 to {MAX_CELL}, got {}", self.block),
            ));
        }
        Ok(())
    }

    /// Cells of a `height x width` frame, `(rows, cols)` (pixels beyond whole cells unused).
    pub fn cells(&self, height: usize, width: usize) -> (usize, usize) {
        (height / self.cell, width / self.cell)
    }

    /// Values of one template of a `height x width` frame; an error naming `frames` when
    /// the frame holds less than one block.
    pub fn len(&self, height: usize, width: usize) -> Result<usize> {
        self.check()?;
        let (cr, cc) = self.cells(height, width);
        if cr < self.block || cc < self.block {
            let side = self.block * self.cell;
            return Err(Error::shape(
                "frames",
                format!(
                    "frames of at least {side}x{side} pixels for HOG blocks of {} x {} cells \
                     of {} pixels (hog_block, hog_cell), got {width}x{height}",
                    self.block, self.block, self.cell
                ),
            ));
        }
        let per_block = self.block * self.block * self.bins;
        let blocks = cells(cr - self.block + 1, cc - self.block + 1, "frames")?;
        cells(blocks, per_block, "frames")
    }
}

/// The boundaries between orientation bins `k = 1 .. bins` as unit vectors
/// `(cos, sin)` of `180 k / bins` degrees, float32. Angles whose sine and cosine are
/// rational for integer gradients (multiples of 45 degrees) are exact, so a gradient lying
/// on such a boundary falls in the upper bin, as with an exact angle.
struct Bounds {
    cos: Vec<f32>,
    sin: Vec<f32>,
}

impl Bounds {
    fn new(bins: usize) -> Bounds {
        let half = std::f32::consts::FRAC_1_SQRT_2;
        let (mut cos, mut sin) = (Vec::with_capacity(bins), Vec::with_capacity(bins));
        for k in 1..bins {
            // 180 k / bins in units of 45 degrees, exactly: 4 k / bins.
            let (c, s) = if (4 * k) % bins == 0 {
                match 4 * k / bins {
                    1 => (half, half),
                    2 => (0.0, 1.0),
                    _ => (-half, half),
                }
            } else {
                let a = std::f64::consts::PI * k as f64 / bins as f64;
                (a.cos() as f32, a.sin() as f32)
            };
            cos.push(c);
            sin.push(s);
        }
        Bounds { cos, sin }
    }
}

/// Magnitude and orientation bin of one gradient `(gx, gy)` (integers as float32). The
/// gradient is turned into the upper half plane (angle in `[0, 180)` degrees); its bin is
/// the number of boundaries it is at or past, by the sign of the cross product.
#[inline(always)]
fn pixel(gx: f32, gy: f32, b: &Bounds) -> (f32, u32) {
    let flip = gy < 0.0 || (gy == 0.0 && gx < 0.0);
    let (gx, gy) = if flip { (-gx, -gy) } else { (gx, gy) };
    let mag = (gx * gx + gy * gy).sqrt();
    let mut bin = 0u32;
    for (&c, &s) in b.cos.iter().zip(&b.sin) {
        bin += (gy * c - gx * s >= 0.0) as u32;
    }
    (mag, bin)
}

/// The gradient of pixels `x0 .. x1` of a row: `gx = row[x+1] - row[x-1]` (0 in the first
/// and last column), `gy = below[x] - above[x]` (callers pass the row itself as `above`
/// and `below` in the first and last row, giving 0).
#[inline(always)]
fn scalar_span(
    rows: [&[u8]; 3],
    x0: usize,
    x1: usize,
    b: &Bounds,
    mag: &mut [f32],
    bin: &mut [u32],
) {
    let [above, row, below] = rows;
    let w = row.len();
    for x in x0..x1 {
        let gx = if x == 0 || x + 1 >= w {
            0.0
        } else {
            row[x + 1] as f32 - row[x - 1] as f32
        };
        let gy = below[x] as f32 - above[x] as f32;
        (mag[x], bin[x]) = pixel(gx, gy, b);
    }
}

/// [`scalar_span`] of pixels `0 .. n` of a row.
fn row_scalar(rows: [&[u8]; 3], n: usize, b: &Bounds, mag: &mut [f32], bin: &mut [u32]) {
    scalar_span(rows, 0, n, b, mag, bin)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw")]
fn row_avx512(rows: [&[u8]; 3], n: usize, b: &Bounds, mag: &mut [f32], bin: &mut [u32]) {
    use std::arch::x86_64::*;
    const L: usize = 16;
    let [above, row, below] = rows;
    let w = row.len();
    scalar_span(rows, 0, 1.min(n), b, mag, bin);
    let sign = _mm512_set1_epi32(i32::MIN);
    let zero = _mm512_setzero_ps();
    let one = _mm512_set1_epi32(1);
    let load = |s: &[u8], at: usize| {
        // SAFETY: the caller keeps `at + 16 <= s.len()`.
        unsafe {
            _mm512_cvtepi32_ps(_mm512_cvtepu8_epi32(_mm_loadu_si128(
                s.as_ptr().add(at) as *const __m128i
            )))
        }
    };
    // Lanes x .. x + 16 read row[x + 16]: the body stops before the last column.
    let mut x = 1;
    while x + L <= n && x + L < w {
        let gx = _mm512_sub_ps(load(row, x + 1), load(row, x - 1));
        let gy = _mm512_sub_ps(load(below, x), load(above, x));
        let flip = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(gy, zero)
            | (_mm512_cmp_ps_mask::<_CMP_EQ_OQ>(gy, zero)
                & _mm512_cmp_ps_mask::<_CMP_LT_OQ>(gx, zero));
        let neg = |v: __m512| {
            _mm512_mask_mov_ps(
                v,
                flip,
                _mm512_castsi512_ps(_mm512_xor_si512(_mm512_castps_si512(v), sign)),
            )
        };
        let (gx, gy) = (neg(gx), neg(gy));
        let m = _mm512_sqrt_ps(_mm512_add_ps(_mm512_mul_ps(gx, gx), _mm512_mul_ps(gy, gy)));
        let mut acc = _mm512_setzero_si512();
        for (&c, &s) in b.cos.iter().zip(&b.sin) {
            let cross = _mm512_sub_ps(
                _mm512_mul_ps(gy, _mm512_set1_ps(c)),
                _mm512_mul_ps(gx, _mm512_set1_ps(s)),
            );
            let ge = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(cross, zero);
            acc = _mm512_mask_add_epi32(acc, ge, acc, one);
        }
        // SAFETY: `x + 16 <= n <= mag.len(), bin.len()`.
        unsafe {
            _mm512_storeu_ps(mag.as_mut_ptr().add(x), m);
            _mm512_storeu_si512(bin.as_mut_ptr().add(x) as *mut __m512i, acc);
        }
        x += L;
    }
    scalar_span(rows, x.min(n), n, b, mag, bin);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn row_avx2(rows: [&[u8]; 3], n: usize, b: &Bounds, mag: &mut [f32], bin: &mut [u32]) {
    use std::arch::x86_64::*;
    const L: usize = 8;
    let [above, row, below] = rows;
    let w = row.len();
    scalar_span(rows, 0, 1.min(n), b, mag, bin);
    let sign = _mm256_set1_ps(-0.0);
    let zero = _mm256_setzero_ps();
    let load = |s: &[u8], at: usize| {
        // SAFETY: the caller keeps `at + 8 <= s.len()`.
        unsafe {
            _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_loadl_epi64(
                s.as_ptr().add(at) as *const __m128i
            )))
        }
    };
    let mut x = 1;
    while x + L <= n && x + L < w {
        let gx = _mm256_sub_ps(load(row, x + 1), load(row, x - 1));
        let gy = _mm256_sub_ps(load(below, x), load(above, x));
        let flip = _mm256_or_ps(
            _mm256_cmp_ps::<_CMP_LT_OQ>(gy, zero),
            _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_EQ_OQ>(gy, zero),
                _mm256_cmp_ps::<_CMP_LT_OQ>(gx, zero),
            ),
        );
        let flip_sign = _mm256_and_ps(flip, sign);
        let (gx, gy) = (_mm256_xor_ps(gx, flip_sign), _mm256_xor_ps(gy, flip_sign));
        let m = _mm256_sqrt_ps(_mm256_add_ps(_mm256_mul_ps(gx, gx), _mm256_mul_ps(gy, gy)));
        let mut acc = _mm256_setzero_si256();
        for (&c, &s) in b.cos.iter().zip(&b.sin) {
            let cross = _mm256_sub_ps(
                _mm256_mul_ps(gy, _mm256_set1_ps(c)),
                _mm256_mul_ps(gx, _mm256_set1_ps(s)),
            );
            // All ones (-1) where at or past the boundary.
            let ge = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GE_OQ>(cross, zero));
            acc = _mm256_sub_epi32(acc, ge);
        }
        // SAFETY: `x + 8 <= n <= mag.len(), bin.len()`.
        unsafe {
            _mm256_storeu_ps(mag.as_mut_ptr().add(x), m);
            _mm256_storeu_si256(bin.as_mut_ptr().add(x) as *mut __m256i, acc);
        }
        x += L;
    }
    scalar_span(rows, x.min(n), n, b, mag, bin);
}

/// Per-frame working buffers.
struct Scratch {
    mag: Vec<f32>,
    bin: Vec<u32>,
    hist: Vec<f32>,
    block: Vec<f32>,
}

impl Scratch {
    /// The buffers of frames of `cr x cc` cells, allocated fallibly.
    fn new(p: &HogParams, cr: usize, cc: usize) -> Result<Scratch> {
        let row = cells(cc, p.cell, "frames")?;
        Ok(Scratch {
            mag: try_filled(row, 0.0, "frames")?,
            bin: try_filled(row, 0, "frames")?,
            hist: try_filled(
                cells(cells(cr, cc, "frames")?, p.bins, "frames")?,
                0.0,
                "frames",
            )?,
            block: try_filled(p.block * p.block * p.bins, 0.0, "frames")?,
        })
    }
}

/// The normalised HOG values of one frame (`h x w` pixels) into `out` (the template's
/// length, `p.len(h, w)`), each in `[0, 1)`, through `store`.
#[allow(clippy::too_many_arguments)] // a kernel: one frame, its shape, settings, scratch and output
fn frame_hog(
    frame: &[u8],
    h: usize,
    w: usize,
    p: &HogParams,
    b: &Bounds,
    level: SimdLevel,
    s: &mut Scratch,
    mut store: impl FnMut(usize, f32),
) {
    let (cr, cc) = p.cells(h, w);
    let (c, bins) = (p.cell, p.bins);
    let n = cc * c;
    s.hist.fill(0.0);
    for y in 0..cr * c {
        let row = &frame[y * w..(y + 1) * w];
        let (above, below) = if y == 0 || y + 1 == h {
            (row, row)
        } else {
            (&frame[(y - 1) * w..y * w], &frame[(y + 1) * w..(y + 2) * w])
        };
        let rows = [above, row, below];
        let (mag, bin) = (&mut s.mag[..n], &mut s.bin[..n]);
        crate::simd::dispatch!(level,
            avx512 => row_avx512(rows, n, b, mag, bin),
            avx2 => row_avx2(rows, n, b, mag, bin),
            scalar => row_scalar(rows, n, b, mag, bin),
        );
        // Each cell's sums in row-major pixel order (skimage's order).
        let cells = &mut s.hist[(y / c) * cc * bins..][..cc * bins];
        for (cx, hist) in cells.chunks_exact_mut(bins).enumerate() {
            for x in cx * c..(cx + 1) * c {
                hist[s.bin[x] as usize] += s.mag[x];
            }
        }
    }
    let k = p.block;
    let eps2 = L2HYS_EPS * L2HYS_EPS;
    let mut at = 0;
    for by in 0..=cr - k {
        for bx in 0..=cc - k {
            let mut len = 0;
            for yy in by..by + k {
                let cells = &s.hist[(yy * cc + bx) * bins..][..k * bins];
                s.block[len..len + k * bins].copy_from_slice(cells);
                len += k * bins;
            }
            let block = &mut s.block[..len];
            let norm = (block.iter().fold(0f32, |a, &v| a + v * v) + eps2).sqrt();
            for v in block.iter_mut() {
                *v = (*v / norm).min(L2HYS_CLIP);
            }
            let norm = (block.iter().fold(0f32, |a, &v| a + v * v) + eps2).sqrt();
            for &v in block.iter() {
                store(at, v / norm);
                at += 1;
            }
        }
    }
}

/// The uint8 value of a normalised HOG value (`round(255 v)`, half away from zero).
#[inline(always)]
pub fn quantise(v: f32) -> u8 {
    (v * HOG_SCALE).round().clamp(0.0, 255.0) as u8
}

/// Runs [`frame_hog`] over frames `[n, H, W]` into `out` (`[n, D]`), threads by frames.
fn run<O: Copy + Send>(
    frames: &[u8],
    shape: FrameShape,
    p: &HogParams,
    n_threads: usize,
    level: SimdLevel,
    convert: impl Fn(f32) -> O + Sync,
) -> Result<Vec<O>> {
    let d = check(frames.len(), shape, p)?;
    let b = Bounds::new(p.bins);
    let (h, w) = (shape.height, shape.width);
    let (cr, cc) = p.cells(h, w);
    let mut out = try_filled(cells(shape.n, d, "frames")?, convert(0.0), "frames")?;
    // Each thread's buffers, allocated fallibly before any thread starts.
    let mut states = Vec::new();
    for _ in 0..n_threads.clamp(1, shape.n) {
        states.push(Scratch::new(p, cr, cc)?);
    }
    let mut rows = try_collect(out.chunks_mut(d), shape.n, "frames")?;
    for_chunks_with(&mut rows, &mut states, |first, chunk, s| {
        for (i, row) in chunk.iter_mut().enumerate() {
            let f = first + i;
            let frame = &frames[f * h * w..(f + 1) * h * w];
            frame_hog(frame, h, w, p, &b, level, s, |j, v| row[j] = convert(v));
        }
    });
    Ok(out)
}

/// Checks frames `[n, H, W]` against the settings; the template length.
fn check(frames_len: usize, shape: FrameShape, p: &HogParams) -> Result<usize> {
    shape.check(frames_len)?;
    p.len(shape.height, shape.width)
}

/// HOG templates `[n, D]` (uint8, `round(255 v)`) of uint8 frames `[n, H, W]`, row-major,
/// `D = (H/cell - block + 1) (W/cell - block + 1) block^2 bins` in the order block row,
/// block column, cell row in the block, cell column in the block, bin (skimage's order).
pub fn hog_u8(
    frames: &[u8],
    shape: FrameShape,
    p: &HogParams,
    n_threads: usize,
) -> Result<Vec<u8>> {
    hog_u8_at(frames, shape, p, n_threads, SimdLevel::best())
}

/// [`hog_u8`] at a given instruction set (the same bits at every level).
pub fn hog_u8_at(
    frames: &[u8],
    shape: FrameShape,
    p: &HogParams,
    n_threads: usize,
    level: SimdLevel,
) -> Result<Vec<u8>> {
    run(frames, shape, p, n_threads, level, quantise)
}

/// [`hog_u8`] before quantisation: float32 values in `[0, 1)`.
pub fn hog_f32(
    frames: &[u8],
    shape: FrameShape,
    p: &HogParams,
    n_threads: usize,
) -> Result<Vec<f32>> {
    hog_f32_at(frames, shape, p, n_threads, SimdLevel::best())
}

/// [`hog_f32`] at a given instruction set (the same bits at every level).
pub fn hog_f32_at(
    frames: &[u8],
    shape: FrameShape,
    p: &HogParams,
    n_threads: usize,
    level: SimdLevel,
) -> Result<Vec<f32>> {
    run(frames, shape, p, n_threads, level, |v| v)
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::testutil::shape;

    const P: HogParams = HogParams {
        cell: 8,
        bins: 9,
        block: 2,
    };

    #[test]
    fn length_follows_cells_and_blocks() {
        assert_eq!(P.len(32, 64).unwrap(), 3 * 7 * 36);
        assert_eq!(P.len(64, 128).unwrap(), 3780);
        assert_eq!(P.len(39, 71).unwrap(), 3 * 7 * 36);
        assert!(P.len(15, 64).is_err());
        let bad = HogParams { bins: 0, ..P };
        assert_eq!(bad.check().unwrap_err().name, "hog_bins");
    }

    #[test]
    fn flat_frames_give_zero() {
        let frames = vec![77u8; 2 * 32 * 64];
        let t = hog_u8(&frames, shape(2, 32, 64), &P, 1).unwrap();
        assert!(t.iter().all(|&v| v == 0));
    }

    #[test]
    fn vertical_edge_lands_in_bin_zero() {
        // Columns 0..20 dark, 20.. bright: gx > 0, gy = 0, angle 0.
        let (h, w) = (16, 40);
        let frame: Vec<u8> = (0..h * w)
            .map(|i| if i % w < 20 { 10 } else { 200 })
            .collect();
        let p = HogParams {
            cell: 8,
            bins: 9,
            block: 1,
        };
        let t = hog_f32(&frame, shape(1, h, w), &p, 1).unwrap();
        for (i, &v) in t.iter().enumerate() {
            let (cell, bin) = (i / 9, i % 9);
            let cx = cell % 5;
            if cx == 2 && bin == 0 {
                assert!((v - 1.0).abs() < 1e-3, "{i} {v}");
            } else {
                assert_eq!(v, 0.0, "{i}");
            }
        }
    }

    #[test]
    fn boundaries_at_45_and_90_degrees_fall_in_the_upper_bin() {
        let b = Bounds::new(4);
        assert_eq!(pixel(1.0, 1.0, &b).1, 1);
        assert_eq!(pixel(0.0, 3.0, &b).1, 2);
        assert_eq!(pixel(-2.0, 2.0, &b).1, 3);
        assert_eq!(pixel(-2.0, 0.0, &b).1, 0);
        assert_eq!(pixel(2.0, -2.0, &b).1, 3);
        assert_eq!(pixel(5.0, -1.0, &b).1, 3);
    }

    #[test]
    fn every_level_gives_the_scalar_bits() {
        // Widths below, at and above both vector widths, odd widths and cells, so the
        // vector bodies and their scalar remainders all run.
        for (h, w, cell, bins, block) in [
            (32, 64, 8, 9, 2),
            (37, 70, 8, 9, 2),
            (64, 128, 16, 9, 2),
            (9, 9, 3, 4, 1),
            (20, 33, 5, 8, 2),
            (18, 19, 6, 7, 3),
            (40, 100, 7, 12, 2),
            (24, 24, 24, 9, 1),
        ] {
            let n = 5;
            let mut frames = crate::testutil::noise(n * h * w, (h * w + cell) as u64);
            frames[..h * w].fill(3);
            for (i, v) in frames[h * w..2 * h * w].iter_mut().enumerate() {
                *v = if (i % w) / 3 % 2 == (i / w) / 2 % 2 {
                    0
                } else {
                    255
                };
            }
            let p = HogParams { cell, bins, block };
            let s = shape(n, h, w);
            let want = hog_f32_at(&frames, s, &p, 1, SimdLevel::SCALAR).unwrap();
            let want_u8 = hog_u8_at(&frames, s, &p, 2, SimdLevel::SCALAR).unwrap();
            assert_eq!(
                want_u8,
                want.iter().map(|&v| quantise(v)).collect::<Vec<_>>()
            );
            for level in SimdLevel::available() {
                let got = hog_f32_at(&frames, s, &p, 2, level).unwrap();
                let same = got
                    .iter()
                    .zip(&want)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{level:?} {h}x{w} cell {cell}");
                assert_eq!(hog_u8_at(&frames, s, &p, 1, level).unwrap(), want_u8);
            }
        }
    }

    #[test]
    fn bad_shapes_are_errors() {
        assert_eq!(
            hog_u8(&[], shape(0, 32, 64), &P, 1).unwrap_err().name,
            "frames"
        );
        assert_eq!(
            hog_u8(&[0; 10], shape(1, 32, 64), &P, 1).unwrap_err().name,
            "frames"
        );
        assert_eq!(
            hog_u8(&[0; 64], shape(1, 8, 8), &P, 1).unwrap_err().name,
            "frames"
        );
    }
}
