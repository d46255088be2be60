//! Normalisation across queries (the `robust` preset's second axis): after the paper's
//! normalisation along the reference axis, every cell becomes the z-score of its reference
//! column over a window of query rows (see `docs/algorithm.md`, section 3b).
//!
//! A reference that resembles every query (a featureless stretch, a tunnel, a wall) gives
//! low normalised differences in all of its column; subtracting the column's local mean
//! removes that bias, which the reference-axis normalisation cannot see.
//!
//! Each cell is computed from its own window of rows alone (two-pass float64 moments), so a
//! block of queries that holds the window rows of its cells gives the same bits as the
//! whole matrix. The loops run along the reference axis with independent lanes (no
//! reduction across lanes, no contracted multiply-adds), so the compiler's vector code at
//! every instruction set gives the scalar bits.

use crate::simd::SimdLevel;
use crate::threads::for_row_chunks;

/// Reference columns per strip: 16 float64 sums, two zmm or four ymm registers.
const LANES: usize = 16;

/// The lowest value a cell can take (the floor of the uniqueness ratio): a population
/// z-score over `n <= 2h + 1` values is `>= -sqrt(2h)`.
pub fn cell_floor(q_window: usize) -> f32 {
    -(((q_window / 2) * 2) as f32).sqrt()
}

/// The query rows `lo ..= hi` of the window of query `j` (`h = q_window / 2`, clipped to
/// `0 .. n_query`).
pub fn window(j: usize, q_window: usize, n_query: usize) -> (usize, usize) {
    let h = q_window / 2;
    (j.saturating_sub(h), (j + h).min(n_query - 1))
}

/// The cells of one output row: `x` is the row's own input, `win` the rows of its window
/// (all at least `out.len()` long). Columns go in strips of `LANES`, whose sums stay in
/// registers over all the window's rows (each value is read once per pass); the
/// remainder strip is narrower, with the same per-column arithmetic.
#[inline(always)]
fn row_body<const FMA: bool>(win: &[&[f32]], x: &[f32], eps: f32, out: &mut [f32]) {
    let cols = out.len();
    let mut c = 0;
    while c + LANES <= cols {
        strip::<LANES, FMA>(win, x, eps, c, &mut out[c..c + LANES]);
        c += LANES;
    }
    for k in c..cols {
        strip::<1, FMA>(win, x, eps, k, &mut out[k..k + 1]);
    }
}

/// `a / n`, correctly rounded. With `FMA` (only where the instruction set has it) without
/// a division: `q = a (1/n)` corrected once by its exact FMA residual (Markstein), the
/// bits of `a / n`, as in `crate::enhance` (the divider was the bottleneck).
#[inline(always)]
fn div_n<const FMA: bool>(a: f64, n: f64, inv: f64) -> f64 {
    if FMA {
        let q = a * inv;
        (-q).mul_add(n, a).mul_add(inv, q)
    } else {
        a / n
    }
}

/// Columns `c .. c + S` of one output row: for each, two passes over the window's rows in
/// order (sum, then squared deviations from the mean) in float64, then the z-score.
#[inline(always)]
fn strip<const S: usize, const FMA: bool>(
    win: &[&[f32]],
    x: &[f32],
    eps: f32,
    c: usize,
    out: &mut [f32],
) {
    let n = win.len() as f64;
    let inv = 1.0 / n;
    let mut mean = [0.0f64; S];
    for r in win {
        let v = &r[c..c + S];
        for k in 0..S {
            mean[k] += v[k] as f64;
        }
    }
    // The correctly rounded quotient: a constant window's mean is exactly its value (its
    // float64 sum is exact), so it gives exactly 0.
    for m in mean.iter_mut() {
        *m = div_n::<FMA>(*m, n, inv);
    }
    let mut sq = [0.0f64; S];
    for r in win {
        let v = &r[c..c + S];
        for k in 0..S {
            let d = v[k] as f64 - mean[k];
            sq[k] += d * d;
        }
    }
    let v = &x[c..c + S];
    for k in 0..S {
        let sd = div_n::<FMA>(sq[k], n, inv).sqrt();
        out[k] = ((v[k] as f64 - mean[k]) / (sd + eps as f64)) as f32;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn row_avx512(win: &[&[f32]], x: &[f32], eps: f32, out: &mut [f32]) {
    row_body::<true>(win, x, eps, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn row_avx2(win: &[&[f32]], x: &[f32], eps: f32, out: &mut [f32]) {
    row_body::<true>(win, x, eps, out)
}

fn row(win: &[&[f32]], x: &[f32], eps: f32, out: &mut [f32], level: SimdLevel) {
    crate::simd::dispatch!(level,
        avx512 => row_avx512(win, x, eps, out),
        avx2 => row_avx2(win, x, eps, out),
        scalar => row_body::<false>(win, x, eps, out),
    )
}

/// Rows of a query-major buffer: row `r` holds global query `g0 + r` at `r * stride`.
#[derive(Debug, Clone, Copy)]
pub struct Rows<'a> {
    /// The buffer.
    pub data: &'a [f32],
    /// Values between the starts of two rows.
    pub stride: usize,
    /// Global query of row 0.
    pub g0: usize,
    /// Queries of the whole traverse (the windows are clipped to it).
    pub n_query: usize,
}

/// Normalises across queries the global query rows `o0 .. o0 + out.len() / stride` of
/// `src` (which must hold every row of their windows), the first `cols` values of each,
/// into `out` (row stride `src.stride`; the values beyond `cols` are left as they are).
/// `eps` is added to each column's std, as in the paper's normalisation.
#[allow(clippy::too_many_arguments)] // the rows, their span and window, the output, where it runs
pub fn normalise_rows(
    src: Rows<'_>,
    o0: usize,
    cols: usize,
    q_window: usize,
    eps: f32,
    out: &mut [f32],
    level: SimdLevel,
    n_threads: usize,
) {
    let stride = src.stride;
    let at = |g: usize| &src.data[(g - src.g0) * stride..(g - src.g0) * stride + cols];
    for_row_chunks(out, stride, n_threads, |first, chunk| {
        let mut win: Vec<&[f32]> = Vec::with_capacity(q_window / 2 * 2 + 1);
        for (i, o) in chunk.chunks_mut(stride).enumerate() {
            let j = o0 + first + i;
            let (lo, hi) = window(j, q_window, src.n_query);
            win.clear();
            win.extend((lo..=hi).map(at));
            row(&win, at(j), eps, &mut o[..cols], level);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cell of `docs/algorithm.md` 3b written out, for a column `c` of `m`.
    fn cell(m: &[f32], n_ref: usize, n_query: usize, j: usize, i: usize, qw: usize) -> f32 {
        let (lo, hi) = window(j, qw, n_query);
        let v: Vec<f64> = (lo..=hi).map(|r| m[r * n_ref + i] as f64).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / v.len() as f64;
        ((m[j * n_ref + i] as f64 - mean) / (var.sqrt() + 1e-6f32 as f64)) as f32
    }

    #[test]
    fn every_level_gives_the_written_out_cell() {
        // Widths below and above one strip of LANES, with and without a remainder.
        for (n_ref, n_query, qw) in [(1, 3, 2), (37, 9, 4), (47, 30, 21), (1100, 5, 100)] {
            let m: Vec<f32> = (0..n_ref * n_query)
                .map(|k| ((k * 7919) % 1009) as f32 / 97.0 - 3.0)
                .collect();
            let src = Rows {
                data: &m,
                stride: n_ref,
                g0: 0,
                n_query,
            };
            for level in SimdLevel::available() {
                let mut out = vec![0.0f32; m.len()];
                normalise_rows(src, 0, n_ref, qw, 1e-6, &mut out, level, 3);
                for j in 0..n_query {
                    for i in 0..n_ref {
                        let want = cell(&m, n_ref, n_query, j, i, qw);
                        assert_eq!(
                            out[j * n_ref + i].to_bits(),
                            want.to_bits(),
                            "{level:?} {j} {i}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn a_block_of_rows_gives_the_whole_matrix_cells() {
        let (n_ref, n_query, qw) = (70, 40, 10);
        let m: Vec<f32> = (0..n_ref * n_query)
            .map(|k| ((k * 31) % 113) as f32)
            .collect();
        let whole = Rows {
            data: &m,
            stride: n_ref,
            g0: 0,
            n_query,
        };
        let mut all = vec![0.0f32; m.len()];
        normalise_rows(whole, 0, n_ref, qw, 1e-6, &mut all, SimdLevel::SCALAR, 1);
        // Output rows 12 .. 20 from the input rows 7 .. 25 their windows need.
        let part = Rows {
            data: &m[7 * n_ref..25 * n_ref],
            stride: n_ref,
            g0: 7,
            n_query,
        };
        let mut out = vec![0.0f32; 8 * n_ref];
        normalise_rows(part, 12, n_ref, qw, 1e-6, &mut out, SimdLevel::SCALAR, 2);
        assert_eq!(out, all[12 * n_ref..20 * n_ref]);
    }
}
