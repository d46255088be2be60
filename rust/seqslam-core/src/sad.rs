//! Sum of absolute differences between two sets of templates (eq. 1), register- and
//! cache-blocked, multithreaded, with the instruction set chosen at run time.
//!
//! Output `[n_rows, n_cols]` row-major: `out[r * n_cols + c] = SAD(rows[r], cols[c]) / divisor`,
//! divided in float64 so the uint8 result is the correctly rounded float32 of the exact ratio.
//! The pipeline passes queries as `rows` and references as `cols` (query-major layout).

use crate::error::{Error, Result};
use crate::simd::{Isa, SimdLevel};
use crate::templates::TemplatesRef;
use crate::threads::for_row_chunks;

/// Templates per side of the register tile.
const TILE: usize = 4;
/// Columns (templates) per cache block: 128 templates of 2048 bytes = 256 KiB, L2-resident.
const COL_BLOCK: usize = 128;

type Tile<'a, T> = [&'a [T]; TILE];
/// `R` row templates against a [`Tile`] of column templates.
type Rows<'a, T, const R: usize> = [&'a [T]; R];
/// Final values `SAD / divisor` (float32) of a tile; `divisor` in float64.
type Kernel<T, const R: usize> = fn(&Rows<T, R>, &Tile<T>, f64) -> [[f32; TILE]; R];

fn check_sets(rows: usize, cols: usize, d: usize) -> Result<()> {
    if d == 0 {
        return Err(Error::shape(
            "templates",
            "templates with at least one pixel, got 0",
        ));
    }
    if !rows.is_multiple_of(d) || !cols.is_multiple_of(d) {
        return Err(Error::shape(
            "templates",
            format!("whole templates of {d} values"),
        ));
    }
    if rows == 0 || cols == 0 {
        return Err(Error::shape(
            "templates",
            "at least one template on each side, got 0",
        ));
    }
    Ok(())
}

/// The values of each template that a SAD compares: `len` values from `row_offset` of every
/// row template and from `col_offset` of every column template (the whole templates, or
/// the overlap of a lateral shift, `crate::shift`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Overlap {
    /// First value compared of each row template.
    pub row_offset: usize,
    /// First value compared of each column template.
    pub col_offset: usize,
    /// Values compared.
    pub len: usize,
}

impl Overlap {
    /// The whole templates of `d` values.
    pub fn whole(d: usize) -> Overlap {
        Overlap {
            row_offset: 0,
            col_offset: 0,
            len: d,
        }
    }

    fn check(&self, d: usize) -> Result<()> {
        let fits = |off: usize| off.checked_add(self.len).is_some_and(|end| end <= d);
        if self.len == 0 || !fits(self.row_offset) || !fits(self.col_offset) {
            return Err(Error::shape(
                "overlap",
                format!("a non-empty range of the templates' {d} values"),
            ));
        }
        Ok(())
    }
}

/// Template `i` of a set of templates of `d` values.
fn template<T>(set: &[T], d: usize, i: usize) -> &[T] {
    &set[i * d..(i + 1) * d]
}

/// Runs `tile_r` over every `R` x 4 block of (row, column) templates, cache-blocked over
/// columns, rows split across threads; pads partial tiles with repeated templates.
/// A single row (the online case) is split across threads by columns instead. Each cell is
/// the lowest over `overlaps` (each with its divisor) of the SAD of that overlap, the
/// first on ties: lateral shifts (`crate::shift`) reuse each tile's templates while they
/// are in cache, with no pass over the output per shift.
#[allow(clippy::too_many_arguments)] // a kernel driver: operands, tile kernels, output, where it runs
fn drive<T: Sync, const R: usize>(
    rows: &[T],
    cols: &[T],
    d: usize,
    overlaps: &[(Overlap, f64)],
    n_threads: usize,
    tile_r: Kernel<T, R>,
    tile1: Kernel<T, 1>,
    out: &mut [f32],
) {
    let (n_rows, n_cols) = (rows.len() / d, cols.len() / d);
    let col_tiles =
        |row_set: &[&[T]], out_rows: &mut [f32], c_lo: usize, c_hi: usize, out_c0: usize| {
            for ct0 in (c_lo..c_hi).step_by(TILE) {
                let nc = TILE.min(c_hi - ct0);
                let whole: Tile<T> =
                    std::array::from_fn(|i| template(cols, d, ct0 + i.min(nc - 1)));
                let stride = out_rows.len() / row_set.len();
                let mut put = |i: usize, values: &[f32; TILE]| {
                    out_rows[i * stride + ct0 - out_c0..][..nc].copy_from_slice(&values[..nc]);
                };
                let mut best = [[0f32; TILE]; R];
                for (k, &(o, divisor)) in overlaps.iter().enumerate() {
                    let ctile: Tile<T> = whole.map(|t| &t[o.col_offset..][..o.len]);
                    let values: [[f32; TILE]; R] = if row_set.len() == 1 {
                        let r = &row_set[0][o.row_offset..][..o.len];
                        let mut v = [[f32::INFINITY; TILE]; R];
                        v[0] = tile1(&[r], &ctile, divisor)[0];
                        v
                    } else {
                        let rt: Rows<T, R> = std::array::from_fn(|i| {
                            &row_set[i.min(row_set.len() - 1)][o.row_offset..][..o.len]
                        });
                        tile_r(&rt, &ctile, divisor)
                    };
                    for (b, v) in best.iter_mut().zip(&values) {
                        for (x, &y) in b.iter_mut().zip(v) {
                            // Strict: the first overlap keeps a tie.
                            if k == 0 || y < *x {
                                *x = y;
                            }
                        }
                    }
                }
                for (i, v) in best.iter().enumerate().take(row_set.len()) {
                    put(i, v);
                }
            }
        };
    if n_rows == 1 {
        let row = [template(rows, d, 0)];
        for_row_chunks(out, 1, n_threads, |c0, chunk| {
            col_tiles(&row, chunk, c0, c0 + chunk.len(), c0)
        });
        return;
    }
    for_row_chunks(out, n_cols, n_threads, |first_row, chunk| {
        let chunk_rows = chunk.len() / n_cols;
        for c0 in (0..n_cols).step_by(COL_BLOCK) {
            let c_end = (c0 + COL_BLOCK).min(n_cols);
            for r0 in (0..chunk_rows).step_by(R) {
                let nr = R.min(chunk_rows - r0);
                let row_set: Vec<&[T]> = (0..nr)
                    .map(|i| template(rows, d, first_row + r0 + i))
                    .collect();
                col_tiles(
                    &row_set,
                    &mut chunk[r0 * n_cols..(r0 + nr) * n_cols],
                    c0,
                    c_end,
                    0,
                );
            }
        }
    });
}

fn sad_u8_scalar(a: &[u8], b: &[u8]) -> u64 {
    a.iter().zip(b).map(|(&x, &y)| x.abs_diff(y) as u64).sum()
}

/// `sum / divisor` in float64, rounded once to float32 (exact sums give the correctly
/// rounded ratio).
fn scaled(sum: f64, divisor: f64) -> f32 {
    (sum / divisor) as f32
}

fn tile_u8_scalar<const R: usize>(r: &Rows<u8, R>, c: &Tile<u8>, div: f64) -> [[f32; TILE]; R] {
    std::array::from_fn(|i| std::array::from_fn(|j| scaled(sad_u8_scalar(r[i], c[j]) as f64, div)))
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{sad_u8_scalar, Rows, Tile, TILE};
    use std::arch::x86_64::*;

    /// Exact float64 of 64-bit integers below 2^52: the integer as the mantissa of 2^52,
    /// minus 2^52 (no AVX-512DQ needed).
    #[target_feature(enable = "avx512f")]
    fn u64_to_f64_512(v: __m512i) -> __m512d {
        let magic = _mm512_set1_epi64(0x4330_0000_0000_0000);
        _mm512_sub_pd(
            _mm512_castsi512_pd(_mm512_or_si512(v, magic)),
            _mm512_castsi512_pd(magic),
        )
    }

    /// The lane sums of eight accumulators, in their order, as one vector: a transpose
    /// tree of 14 shuffles and 7 adds instead of eight separate reductions.
    #[target_feature(enable = "avx512f")]
    fn lane_sums_8(a: [__m512i; 8]) -> __m512i {
        // Level 1: within 128-bit lanes, [a_2p, a_2p+1] pairs of partial sums.
        let pair = |x: __m512i, y: __m512i| {
            _mm512_add_epi64(_mm512_unpacklo_epi64(x, y), _mm512_unpackhi_epi64(x, y))
        };
        let (p01, p23, p45, p67) = (
            pair(a[0], a[1]),
            pair(a[2], a[3]),
            pair(a[4], a[5]),
            pair(a[6], a[7]),
        );
        // Levels 2 and 3: 128-bit lanes (0, 2) and (1, 3) of both operands, added.
        let halves = |x: __m512i, y: __m512i| {
            _mm512_add_epi64(
                _mm512_shuffle_i64x2::<0b10_00_10_00>(x, y),
                _mm512_shuffle_i64x2::<0b11_01_11_01>(x, y),
            )
        };
        halves(halves(p01, p23), halves(p45, p67))
    }

    /// 6 x 4 (or 4 x 4) tile with vpsadbw on 64-byte vectors: 24 accumulators + 5 loads of
    /// the 32 zmm registers. The sums of each pair of rows are reduced, scaled and stored
    /// eight at a time.
    #[target_feature(enable = "avx512f,avx512bw")]
    pub fn tile_u8_avx512<const R: usize>(
        r: &Rows<u8, R>,
        c: &Tile<u8>,
        div: f64,
    ) -> [[f32; TILE]; R] {
        let d = r[0].len();
        let chunks = d / 64;
        let mut acc = [[_mm512_setzero_si512(); TILE]; R];
        for k in 0..chunks {
            // SAFETY: k * 64 + 64 <= d, the length of every template in the tile.
            let cv: [__m512i; TILE] = std::array::from_fn(|j| unsafe {
                _mm512_loadu_si512(c[j].as_ptr().add(k * 64).cast())
            });
            for i in 0..R {
                // SAFETY: as above.
                let rv = unsafe { _mm512_loadu_si512(r[i].as_ptr().add(k * 64).cast()) };
                for j in 0..TILE {
                    acc[i][j] = _mm512_add_epi64(acc[i][j], _mm512_sad_epu8(rv, cv[j]));
                }
            }
        }
        let tail = chunks * 64;
        let divisor = _mm512_set1_pd(div);
        let mut out = [[0f32; TILE]; R];
        for p in 0..R.div_ceil(2) {
            let rows = [2 * p, (2 * p + 1).min(R - 1)];
            let mut sums = lane_sums_8(std::array::from_fn(|l| acc[rows[l / 4]][l % 4]));
            if tail < d {
                let t: [u64; 8] = std::array::from_fn(|l| {
                    sad_u8_scalar(&r[rows[l / 4]][tail..], &c[l % 4][tail..])
                });
                // SAFETY: `t` is 64 bytes.
                sums = _mm512_add_epi64(sums, unsafe { _mm512_loadu_si512(t.as_ptr().cast()) });
            }
            let v = _mm512_cvtpd_ps(_mm512_div_pd(u64_to_f64_512(sums), divisor));
            let mut lanes = [0f32; 8];
            // SAFETY: `lanes` is 32 bytes.
            unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), v) };
            out[rows[0]].copy_from_slice(&lanes[..4]);
            out[rows[1]].copy_from_slice(&lanes[4..]);
        }
        out
    }

    /// Exact float64 of 64-bit integers below 2^52, as [`u64_to_f64_512`].
    #[target_feature(enable = "avx2")]
    fn u64_to_f64_256(v: __m256i) -> __m256d {
        let magic = _mm256_set1_epi64x(0x4330_0000_0000_0000);
        _mm256_sub_pd(
            _mm256_castsi256_pd(_mm256_or_si256(v, magic)),
            _mm256_castsi256_pd(magic),
        )
    }

    /// The lane sums of four accumulators, in their order, as one vector.
    #[target_feature(enable = "avx2")]
    fn lane_sums_4(a: [__m256i; 4]) -> __m256i {
        let pair = |x: __m256i, y: __m256i| {
            _mm256_add_epi64(_mm256_unpacklo_epi64(x, y), _mm256_unpackhi_epi64(x, y))
        };
        let (p01, p23) = (pair(a[0], a[1]), pair(a[2], a[3]));
        _mm256_add_epi64(
            _mm256_permute2x128_si256::<0x20>(p01, p23),
            _mm256_permute2x128_si256::<0x31>(p01, p23),
        )
    }

    /// Passes of up to 2 x 4 with vpsadbw on 32-byte vectors (8 accumulators + 6 loads of
    /// the 16 ymm registers); each row's four sums are reduced and scaled together.
    #[target_feature(enable = "avx2")]
    pub fn tile_u8_avx2<const R: usize>(
        r: &Rows<u8, R>,
        c: &Tile<u8>,
        div: f64,
    ) -> [[f32; TILE]; R] {
        let d = r[0].len();
        let chunks = d / 32;
        let tail = chunks * 32;
        let divisor = _mm256_set1_pd(div);
        let mut out = [[0f32; TILE]; R];
        for half in 0..R.div_ceil(2) {
            let rows = [r[2 * half], r[(2 * half + 1).min(R - 1)]];
            let mut acc = [[_mm256_setzero_si256(); TILE]; 2];
            for k in 0..chunks {
                // SAFETY: k * 32 + 32 <= d, the length of every template in the tile.
                let cv: [__m256i; TILE] = std::array::from_fn(|j| unsafe {
                    _mm256_loadu_si256(c[j].as_ptr().add(k * 32).cast())
                });
                for i in 0..2 {
                    // SAFETY: as above.
                    let rv = unsafe { _mm256_loadu_si256(rows[i].as_ptr().add(k * 32).cast()) };
                    for j in 0..TILE {
                        acc[i][j] = _mm256_add_epi64(acc[i][j], _mm256_sad_epu8(rv, cv[j]));
                    }
                }
            }
            if tail < d && d >= 32 {
                // The last 32 bytes again, the first `skip` of them (counted above) zeroed on
                // both sides, so that vpsadbw adds the tail's sums only: short templates
                // (HOG's 756 values) have a tail too long for a scalar loop.
                let skip = 32 - (d - tail);
                let index = _mm256_setr_epi8(
                    0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21,
                    22, 23, 24, 25, 26, 27, 28, 29, 30, 31,
                );
                let keep = _mm256_cmpgt_epi8(index, _mm256_set1_epi8(skip as i8 - 1));
                // SAFETY: d - 32 + 32 = d, the length of every template in the tile.
                let last = |t: &[u8]| unsafe {
                    _mm256_and_si256(keep, _mm256_loadu_si256(t.as_ptr().add(d - 32).cast()))
                };
                let cv: [__m256i; TILE] = std::array::from_fn(|j| last(c[j]));
                for i in 0..2 {
                    let rv = last(rows[i]);
                    for j in 0..TILE {
                        acc[i][j] = _mm256_add_epi64(acc[i][j], _mm256_sad_epu8(rv, cv[j]));
                    }
                }
            }
            for i in 0..2.min(R - 2 * half) {
                let mut sums = lane_sums_4(acc[i]);
                if tail < d && d < 32 {
                    let t: [u64; TILE] =
                        std::array::from_fn(|j| sad_u8_scalar(&rows[i][tail..], &c[j][tail..]));
                    // SAFETY: `t` is 32 bytes.
                    sums = _mm256_add_epi64(sums, unsafe { _mm256_loadu_si256(t.as_ptr().cast()) });
                }
                let v = _mm256_cvtpd_ps(_mm256_div_pd(u64_to_f64_256(sums), divisor));
                // SAFETY: a row of the output is 16 bytes.
                unsafe { _mm_storeu_ps(out[2 * half + i].as_mut_ptr(), v) };
            }
        }
        out
    }

    /// Sums the 16 lanes in the fixed tree order of [`super::reduce_lanes`].
    #[target_feature(enable = "avx512f")]
    fn lanes512(v: __m512) -> [f32; 16] {
        let mut out = [0f32; 16];
        // SAFETY: `out` is 64 bytes.
        unsafe { _mm512_storeu_ps(out.as_mut_ptr(), v) };
        out
    }

    /// 4 x 4 float32 tile: lane `l` of pair `(i, j)` sums `|r_i[k + l] - c_j[k + l]|` over
    /// 16-value chunks `k`, as the scalar kernel does.
    #[target_feature(enable = "avx512f")]
    pub fn tile_f32_avx512<const R: usize>(
        r: &Rows<f32, R>,
        c: &Tile<f32>,
        div: f64,
    ) -> [[f32; TILE]; R] {
        let d = r[0].len();
        let tail = d - d % 16;
        let mut acc = [[_mm512_setzero_ps(); TILE]; R];
        for k in (0..tail).step_by(16) {
            // SAFETY: k + 16 <= tail <= d, the length of every template in the tile.
            let cv: [__m512; TILE] =
                std::array::from_fn(|j| unsafe { _mm512_loadu_ps(c[j].as_ptr().add(k)) });
            for i in 0..R {
                // SAFETY: as above.
                let rv = unsafe { _mm512_loadu_ps(r[i].as_ptr().add(k)) };
                for j in 0..TILE {
                    acc[i][j] = _mm512_add_ps(acc[i][j], _mm512_abs_ps(_mm512_sub_ps(rv, cv[j])));
                }
            }
        }
        std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                let sum = super::finish_f32(lanes512(acc[i][j]), &r[i][tail..], &c[j][tail..]);
                super::scaled(sum as f64, div)
            })
        })
    }

    /// As [`tile_f32_avx512`] with each 16-lane accumulator held as two ymm halves.
    #[target_feature(enable = "avx2")]
    pub fn tile_f32_avx2<const R: usize>(
        r: &Rows<f32, R>,
        c: &Tile<f32>,
        div: f64,
    ) -> [[f32; TILE]; R] {
        let d = r[0].len();
        let tail = d - d % 16;
        let sign = _mm256_set1_ps(-0.0);
        let mut out = [[0f32; TILE]; R];
        for i in 0..R {
            let mut acc = [[_mm256_setzero_ps(); 2]; TILE];
            for k in (0..tail).step_by(16) {
                // SAFETY: k + 16 <= tail <= d, the length of every template in the tile.
                let rv = unsafe {
                    [
                        _mm256_loadu_ps(r[i].as_ptr().add(k)),
                        _mm256_loadu_ps(r[i].as_ptr().add(k + 8)),
                    ]
                };
                for j in 0..TILE {
                    for h in 0..2 {
                        // SAFETY: as above.
                        let cv = unsafe { _mm256_loadu_ps(c[j].as_ptr().add(k + 8 * h)) };
                        let diff = _mm256_andnot_ps(sign, _mm256_sub_ps(rv[h], cv));
                        acc[j][h] = _mm256_add_ps(acc[j][h], diff);
                    }
                }
            }
            for j in 0..TILE {
                let mut lanes = [0f32; 16];
                // SAFETY: `lanes` is 64 bytes.
                unsafe {
                    _mm256_storeu_ps(lanes.as_mut_ptr(), acc[j][0]);
                    _mm256_storeu_ps(lanes.as_mut_ptr().add(8), acc[j][1]);
                }
                let sum = super::finish_f32(lanes, &r[i][tail..], &c[j][tail..]);
                out[i][j] = super::scaled(sum as f64, div);
            }
        }
        out
    }
}

/// Lanes of the float32 accumulators. The same lane split and reduction order at every
/// instruction set make the float32 results bitwise identical across `SimdLevel`s.
const F32_LANES: usize = 16;

/// Reduces the lanes in a fixed tree order and adds the tail of the templates.
fn finish_f32(mut lanes: [f32; F32_LANES], r_tail: &[f32], c_tail: &[f32]) -> f32 {
    let mut width = F32_LANES;
    while width > 1 {
        width /= 2;
        for l in 0..width {
            lanes[l] += lanes[l + width];
        }
    }
    lanes[0]
        + r_tail
            .iter()
            .zip(c_tail)
            .map(|(a, b)| (a - b).abs())
            .sum::<f32>()
}

fn tile_f32_scalar<const R: usize>(r: &Rows<f32, R>, c: &Tile<f32>, div: f64) -> [[f32; TILE]; R] {
    let d = r[0].len();
    let tail = d - d % F32_LANES;
    std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let mut lanes = [0f32; F32_LANES];
            for (rc, cc) in r[i][..tail]
                .chunks_exact(F32_LANES)
                .zip(c[j][..tail].chunks_exact(F32_LANES))
            {
                for l in 0..F32_LANES {
                    lanes[l] += (rc[l] - cc[l]).abs();
                }
            }
            scaled(finish_f32(lanes, &r[i][tail..], &c[j][tail..]) as f64, div)
        })
    })
}

fn kernels_u8<const R: usize>(level: SimdLevel) -> Kernel<u8, R> {
    crate::simd::dispatch!(level,
        avx512 => |r, c, d| x86::tile_u8_avx512::<R>(r, c, d),
        avx2 => |r, c, d| x86::tile_u8_avx2::<R>(r, c, d),
        scalar => tile_u8_scalar::<R>,
    )
}

fn kernels_f32<const R: usize>(level: SimdLevel) -> Kernel<f32, R> {
    crate::simd::dispatch!(level,
        avx512 => |r, c, d| x86::tile_f32_avx512::<R>(r, c, d),
        avx2 => |r, c, d| x86::tile_f32_avx2::<R>(r, c, d),
        scalar => tile_f32_scalar::<R>,
    )
}

/// SAD of uint8 templates: `rows` `[n_rows, d]` against `cols` `[n_cols, d]`, row-major,
/// into `out`, float32 `[n_rows, n_cols]`; sums are exact integers before the division.
#[allow(clippy::too_many_arguments)] // a kernel: operands, divisor, output, where it runs
pub fn sad_u8_into(
    rows: &[u8],
    cols: &[u8],
    d: usize,
    divisor: f32,
    level: SimdLevel,
    n_threads: usize,
    out: &mut [f32],
) -> Result<()> {
    let whole = [(Overlap::whole(d), divisor)];
    sad_u8_overlaps_into(rows, cols, d, &whole, level, n_threads, out)
}

/// [`sad_u8_into`] where each cell is the lowest over `overlaps` of the SAD of the values
/// of that overlap of each template (`d` values each) over its divisor, the first on ties
/// (lateral shifts, `crate::shift`); `[(Overlap::whole(d), divisor)]` is [`sad_u8_into`].
#[allow(clippy::too_many_arguments)] // a kernel: operands, divisor, output, where it runs
pub fn sad_u8_overlaps_into(
    rows: &[u8],
    cols: &[u8],
    d: usize,
    overlaps: &[(Overlap, f32)],
    level: SimdLevel,
    n_threads: usize,
    out: &mut [f32],
) -> Result<()> {
    check_out(rows.len(), cols.len(), d, out.len())?;
    let overlaps = check_overlaps(overlaps, d)?;
    let one = kernels_u8::<1>(level);
    match level.isa() {
        // 6 x 4 tiles: 24 accumulators + 5 loads of the 32 zmm registers, fewer loads per SAD.
        Isa::Avx512 => drive(
            rows,
            cols,
            d,
            &overlaps,
            n_threads,
            kernels_u8::<6>(level),
            one,
            out,
        ),
        _ => drive(
            rows,
            cols,
            d,
            &overlaps,
            n_threads,
            kernels_u8::<TILE>(level),
            one,
            out,
        ),
    }
    Ok(())
}

/// [`sad_u8_overlaps_into`] or [`sad_f32_overlaps_into`] by the templates' dtype (both
/// sides of one dtype, else an error naming `templates`): the one dtype dispatch of every
/// caller that holds templates of either.
#[allow(clippy::too_many_arguments)] // a kernel: operands, overlaps, output, where it runs
pub fn sad_templates_into(
    rows: TemplatesRef<'_>,
    cols: TemplatesRef<'_>,
    d: usize,
    overlaps: &[(Overlap, f32)],
    level: SimdLevel,
    n_threads: usize,
    out: &mut [f32],
) -> Result<()> {
    match (rows, cols) {
        (TemplatesRef::U8(r), TemplatesRef::U8(c)) => {
            sad_u8_overlaps_into(r, c, d, overlaps, level, n_threads, out)
        }
        (TemplatesRef::F32(r), TemplatesRef::F32(c)) => {
            sad_f32_overlaps_into(r, c, d, overlaps, level, n_threads, out)
        }
        _ => Err(Error::shape(
            "templates",
            "reference and query templates of the same dtype",
        )),
    }
}

/// The overlaps checked against templates of `d` values, with float64 divisors.
fn check_overlaps(overlaps: &[(Overlap, f32)], d: usize) -> Result<Vec<(Overlap, f64)>> {
    if overlaps.is_empty() {
        return Err(Error::shape(
            "overlap",
            "at least one range of the templates",
        ));
    }
    overlaps
        .iter()
        .map(|&(o, div)| o.check(d).map(|()| (o, div as f64)))
        .collect()
}

/// SAD of float32 templates, as [`sad_u8_into`]; accumulated in float32 lanes.
#[allow(clippy::too_many_arguments)] // a kernel: operands, divisor, output, where it runs
pub fn sad_f32_into(
    rows: &[f32],
    cols: &[f32],
    d: usize,
    divisor: f32,
    level: SimdLevel,
    n_threads: usize,
    out: &mut [f32],
) -> Result<()> {
    let whole = [(Overlap::whole(d), divisor)];
    sad_f32_overlaps_into(rows, cols, d, &whole, level, n_threads, out)
}

/// [`sad_f32_into`] under `overlaps`, as [`sad_u8_overlaps_into`].
#[allow(clippy::too_many_arguments)] // a kernel: operands, divisor, output, where it runs
pub fn sad_f32_overlaps_into(
    rows: &[f32],
    cols: &[f32],
    d: usize,
    overlaps: &[(Overlap, f32)],
    level: SimdLevel,
    n_threads: usize,
    out: &mut [f32],
) -> Result<()> {
    check_out(rows.len(), cols.len(), d, out.len())?;
    let overlaps = check_overlaps(overlaps, d)?;
    drive(
        rows,
        cols,
        d,
        &overlaps,
        n_threads,
        kernels_f32::<TILE>(level),
        kernels_f32::<1>(level),
        out,
    );
    Ok(())
}

fn check_out(rows: usize, cols: usize, d: usize, out: usize) -> Result<()> {
    check_sets(rows, cols, d)?;
    if out != rows / d * (cols / d) {
        return Err(Error::shape(
            "out",
            format!("{} values, got {out}", rows / d * (cols / d)),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `[rows / d, cols / d]` matrix that `into` writes, allocated.
    fn allocated(
        rows: usize,
        cols: usize,
        d: usize,
        into: impl FnOnce(&mut [f32]) -> Result<()>,
    ) -> Result<Vec<f32>> {
        let mut out = vec![0f32; (rows / d) * (cols / d)];
        into(&mut out).map(|()| out)
    }

    /// The SAD matrix of uint8 templates, allocated.
    fn sad_u8(r: &[u8], c: &[u8], d: usize, div: f32, l: SimdLevel, t: usize) -> Result<Vec<f32>> {
        allocated(r.len(), c.len(), d, |o| sad_u8_into(r, c, d, div, l, t, o))
    }

    /// The SAD matrix of float32 templates, allocated.
    fn sad_f32(
        r: &[f32],
        c: &[f32],
        d: usize,
        div: f32,
        l: SimdLevel,
        t: usize,
    ) -> Result<Vec<f32>> {
        allocated(r.len(), c.len(), d, |o| sad_f32_into(r, c, d, div, l, t, o))
    }
    use crate::testutil::noise;

    #[test]
    fn every_level_matches_the_naive_sum() {
        // Partial register tiles on both sides, pixels beyond whole vectors.
        for &(nr, nc, d) in &[
            (1, 1, 1),
            (5, 7, 100),
            (9, 130, 2048),
            (3, 2, 65),
            (67, 13, 2048 + 33),
            (7, 300, 191),
            (6, 9, 756),
            (5, 5, 31),
            (5, 6, 33),
            (4, 7, 63),
            (3, 5, 64 + 31),
        ] {
            let rows = noise(nr * d, 1);
            let cols = noise(nc * d, 2);
            let naive: Vec<f32> = (0..nr)
                .flat_map(|i| {
                    let rows = &rows;
                    let cols = &cols;
                    (0..nc).map(move |j| {
                        sad_u8_scalar(&rows[i * d..][..d], &cols[j * d..][..d]) as f32 / 2.0
                    })
                })
                .collect();
            let rf: Vec<f32> = rows.iter().map(|&v| v as f32).collect();
            let cf: Vec<f32> = cols.iter().map(|&v| v as f32).collect();
            let f32_scalar = sad_f32(&rf, &cf, d, 2.0, SimdLevel::SCALAR, 1).unwrap();
            for level in SimdLevel::available() {
                for threads in [1, 3] {
                    assert_eq!(
                        sad_u8(&rows, &cols, d, 2.0, level, threads).unwrap(),
                        naive,
                        "{level:?}"
                    );
                    assert_eq!(
                        sad_f32(&rf, &cf, d, 2.0, level, threads).unwrap(),
                        f32_scalar,
                        "{level:?}"
                    );
                }
            }
            assert_eq!(f32_scalar, naive);
        }
    }

    #[test]
    fn bad_sets_are_errors() {
        assert!(sad_u8(&[], &[1], 1, 1.0, SimdLevel::SCALAR, 1).is_err());
        assert!(sad_u8(&[1, 2, 3], &[1, 2], 2, 1.0, SimdLevel::SCALAR, 1).is_err());
    }
}
