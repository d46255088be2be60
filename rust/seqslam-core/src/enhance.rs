//! Local neighbourhood normalisation of difference vectors along the reference axis
//! (eq. 5-6), in place on a query-major `[n_query, n_ref]` buffer.

use crate::error::{Error, Result};
use crate::simd::SimdLevel;
use crate::threads::for_row_chunks;

/// Which definition to apply (see `docs/algorithm.md`, section 3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EnhanceMode {
    /// `(x - mean) / (std + eps)` with the population std, running sums in float64.
    Paper {
        /// Added to the std; a constant window gives 0.
        eps: f64,
    },
    /// OpenSeqSLAM: MATLAB single-precision sample std, std 0 -> `+inf`, then shift by
    /// the global minimum.
    OpenSeqSlam,
}

impl EnhanceMode {
    /// The lowest value a normalised cell can take for this window (the floor of the
    /// uniqueness ratio): a population z-score over `n <= 2h + 1` values is
    /// `>= -sqrt(2h)`; OpenSeqSLAM's min-shift makes every cell `>= 0`.
    pub fn cell_floor(self, r_window: usize) -> f32 {
        match self {
            EnhanceMode::Paper { .. } => -(((r_window / 2) * 2) as f32).sqrt(),
            EnhanceMode::OpenSeqSlam => 0.0,
        }
    }
}

/// The inclusive window of rows `[i - h, i + h]` clipped to `[0, n)`.
fn window(i: usize, h: usize, n: usize) -> (usize, usize) {
    (i.saturating_sub(h), (i + h).min(n - 1))
}

/// The constants of one row's normalisation.
#[derive(Clone, Copy)]
struct RowStats {
    /// 1 / cells per full window.
    inv_cnt: f64,
    /// The row mean the prefix sums are taken from.
    base: f64,
    /// Added to the std.
    eps: f32,
}

/// Window sums `a1 - a0` (of `x - base`) and `b1 - b0` (squares) -> normalised cells of the
/// interior (full windows); returns how many leading cells it did (the rest are scalar).
type Interior = fn(&mut [f32], [&[f64]; 4], RowStats) -> usize;

/// One normalised cell: window moments in float64, the final z-score in float32.
#[inline(always)]
fn cell(x: f32, sum: f64, sq: f64, inv_cnt: f64, st: RowStats) -> f32 {
    let mean = sum * inv_cnt;
    let var = (sq * inv_cnt - mean * mean).max(0.0);
    let num = (x as f64 - st.base - mean) as f32;
    num / ((var as f32).sqrt() + st.eps)
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::RowStats;
    use std::arch::x86_64::*;

    /// The interior of [`super::paper_row_body`], eight cells per step, the same operations
    /// in the same order as [`super::cell`] (so the same bits).
    #[target_feature(enable = "avx512f")]
    pub fn interior_avx512(x: &mut [f32], s: [&[f64]; 4], st: RowStats) -> usize {
        let [a1, a0, b1, b0] = s;
        let (inv, base, zero) = (
            _mm512_set1_pd(st.inv_cnt),
            _mm512_set1_pd(st.base),
            _mm512_setzero_pd(),
        );
        let eps = _mm256_set1_ps(st.eps);
        let m = x
            .len()
            .min(a1.len())
            .min(a0.len())
            .min(b1.len())
            .min(b0.len());
        let mut i = 0;
        while i + 8 <= m {
            // SAFETY: i + 8 <= m, the shortest of the five slices.
            unsafe {
                let xs = _mm512_cvtps_pd(_mm256_loadu_ps(x.as_ptr().add(i)));
                let sum = _mm512_sub_pd(
                    _mm512_loadu_pd(a1.as_ptr().add(i)),
                    _mm512_loadu_pd(a0.as_ptr().add(i)),
                );
                let sq = _mm512_sub_pd(
                    _mm512_loadu_pd(b1.as_ptr().add(i)),
                    _mm512_loadu_pd(b0.as_ptr().add(i)),
                );
                let mean = _mm512_mul_pd(sum, inv);
                let var = _mm512_max_pd(
                    _mm512_sub_pd(_mm512_mul_pd(sq, inv), _mm512_mul_pd(mean, mean)),
                    zero,
                );
                let num = _mm512_cvtpd_ps(_mm512_sub_pd(_mm512_sub_pd(xs, base), mean));
                let std = _mm256_sqrt_ps(_mm512_cvtpd_ps(var));
                _mm256_storeu_ps(
                    x.as_mut_ptr().add(i),
                    _mm256_div_ps(num, _mm256_add_ps(std, eps)),
                );
            }
            i += 8;
        }
        i
    }

    /// As [`interior_avx512`], four cells per step.
    #[target_feature(enable = "avx2")]
    pub fn interior_avx2(x: &mut [f32], s: [&[f64]; 4], st: RowStats) -> usize {
        let [a1, a0, b1, b0] = s;
        let (inv, base, zero) = (
            _mm256_set1_pd(st.inv_cnt),
            _mm256_set1_pd(st.base),
            _mm256_setzero_pd(),
        );
        let eps = _mm_set1_ps(st.eps);
        let m = x
            .len()
            .min(a1.len())
            .min(a0.len())
            .min(b1.len())
            .min(b0.len());
        let mut i = 0;
        while i + 4 <= m {
            // SAFETY: i + 4 <= m, the shortest of the five slices.
            unsafe {
                let xs = _mm256_cvtps_pd(_mm_loadu_ps(x.as_ptr().add(i)));
                let sum = _mm256_sub_pd(
                    _mm256_loadu_pd(a1.as_ptr().add(i)),
                    _mm256_loadu_pd(a0.as_ptr().add(i)),
                );
                let sq = _mm256_sub_pd(
                    _mm256_loadu_pd(b1.as_ptr().add(i)),
                    _mm256_loadu_pd(b0.as_ptr().add(i)),
                );
                let mean = _mm256_mul_pd(sum, inv);
                let var = _mm256_max_pd(
                    _mm256_sub_pd(_mm256_mul_pd(sq, inv), _mm256_mul_pd(mean, mean)),
                    zero,
                );
                let num = _mm256_cvtpd_ps(_mm256_sub_pd(_mm256_sub_pd(xs, base), mean));
                let std = _mm_sqrt_ps(_mm256_cvtpd_ps(var));
                _mm_storeu_ps(x.as_mut_ptr().add(i), _mm_div_ps(num, _mm_add_ps(std, eps)));
            }
            i += 4;
        }
        i
    }
}

fn interior_scalar(_: &mut [f32], _: [&[f64]; 4], _: RowStats) -> usize {
    0
}

fn paper_row_body(
    row: &mut [f32],
    h: usize,
    eps: f64,
    s1: &mut Vec<f64>,
    s2: &mut Vec<f64>,
    interior: Interior,
) {
    let n = row.len();
    s1.clear();
    s2.clear();
    s1.resize(n + 1, 0.0);
    s2.resize(n + 1, 0.0);
    // Sums of (x - base) keep the variance exact for rows with a large common offset.
    let base = row.iter().map(|&x| x as f64).sum::<f64>() / n.max(1) as f64;
    let (mut a, mut b) = (0.0f64, 0.0f64);
    for ((&x, p1), p2) in row.iter().zip(&mut s1[1..]).zip(&mut s2[1..]) {
        let y = x as f64 - base;
        a += y;
        b += y * y;
        *p1 = a;
        *p2 = b;
    }
    let w = 2 * h + 1;
    let st = RowStats {
        inv_cnt: 1.0 / w as f64,
        base,
        eps: eps as f32,
    };
    // Interior cells have full windows: vector code where available, the rest scalar.
    let (lo_end, hi_start) = (h.min(n), n.saturating_sub(h).max(h.min(n)));
    if hi_start > lo_end {
        let m = hi_start - lo_end;
        let sums = [&s1[w..w + m], &s1[..m], &s2[w..w + m], &s2[..m]];
        let done = interior(&mut row[lo_end..hi_start], sums, st);
        for i in done..m {
            row[lo_end + i] = cell(
                row[lo_end + i],
                s1[w + i] - s1[i],
                s2[w + i] - s2[i],
                st.inv_cnt,
                st,
            );
        }
    }
    for i in (0..lo_end).chain(hi_start..n) {
        let (lo, hi) = window(i, h, n);
        row[i] = cell(
            row[i],
            s1[hi + 1] - s1[lo],
            s2[hi + 1] - s2[lo],
            1.0 / (hi - lo + 1) as f64,
            st,
        );
    }
}

fn paper_row(
    row: &mut [f32],
    h: usize,
    eps: f64,
    level: SimdLevel,
    s1: &mut Vec<f64>,
    s2: &mut Vec<f64>,
) {
    let interior: Interior = match level {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: callers pass a level that `SimdLevel::resolve` checked.
        SimdLevel::Avx512 => |x, s, st| unsafe { x86::interior_avx512(x, s, st) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        SimdLevel::Avx2 => |x, s, st| unsafe { x86::interior_avx2(x, s, st) },
        _ => interior_scalar,
    };
    paper_row_body(row, h, eps, s1, s2, interior)
}

/// MATLAB's `(x - mean(w)) ./ std(w)` on single data: float32, sequential sums.
fn openseqslam_row(row: &mut [f32], h: usize, orig: &mut Vec<f32>) {
    let n = row.len();
    orig.clear();
    orig.extend_from_slice(row);
    for (i, x) in row.iter_mut().enumerate() {
        let (lo, hi) = window(i, h, n);
        let w = &orig[lo..=hi];
        if w.len() < 2 {
            *x = f32::INFINITY;
            continue;
        }
        let mean = w.iter().fold(0.0f32, |a, &v| a + v) / w.len() as f32;
        let ss = w.iter().fold(0.0f32, |a, &v| a + (v - mean) * (v - mean));
        let std = (ss / (w.len() - 1) as f32).sqrt();
        // MATLAB: std = 0 gives NaN, which its min() skips: never the best trajectory.
        *x = if std > 0.0 {
            (orig[i] - mean) / std
        } else {
            f32::INFINITY
        };
    }
}

/// Normalises one query row of differences to every reference (the online step), paper
/// definition only: OpenSeqSLAM's global min-shift needs the whole matrix.
pub fn normalise_row(row: &mut [f32], r_window: usize, eps: f64, level: SimdLevel) -> Result<()> {
    let level = SimdLevel::resolve(Some(level))?;
    let (mut s1, mut s2) = (
        Vec::with_capacity(row.len() + 1),
        Vec::with_capacity(row.len() + 1),
    );
    paper_row(row, r_window / 2, eps, level, &mut s1, &mut s2);
    Ok(())
}

/// Normalises every query row of `dt` (`[n_query, n_ref]`, row-major) over the window of
/// `r_window // 2` references on each side. Input must be finite.
pub fn normalise_neighbourhood(
    dt: &mut [f32],
    n_ref: usize,
    r_window: usize,
    mode: EnhanceMode,
    level: SimdLevel,
    n_threads: usize,
) -> Result<()> {
    let level = SimdLevel::resolve(Some(level))?;
    if r_window < 1 {
        return Err(Error::invalid("r_window", "an integer >= 1, got 0"));
    }
    if n_ref == 0 || dt.is_empty() || !dt.len().is_multiple_of(n_ref) {
        return Err(Error::invalid(
            "matrix",
            format!("a non-empty matrix with {n_ref} references per query"),
        ));
    }
    let h = r_window / 2;
    for_row_chunks(dt, n_ref, n_threads, |_, chunk| {
        let (mut s1, mut s2, mut orig) = (Vec::new(), Vec::new(), Vec::new());
        for row in chunk.chunks_mut(n_ref) {
            match mode {
                EnhanceMode::Paper { eps } => paper_row(row, h, eps, level, &mut s1, &mut s2),
                EnhanceMode::OpenSeqSlam => openseqslam_row(row, h, &mut orig),
            }
        }
    });
    if mode == EnhanceMode::OpenSeqSlam {
        let min = dt
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .fold(f32::INFINITY, f32::min);
        if min.is_finite() {
            for_row_chunks(dt, n_ref, n_threads, |_, chunk| {
                chunk.iter_mut().for_each(|v| *v -= min)
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_matches_two_pass() {
        let row: Vec<f32> = (0..37).map(|i| ((i * 7919) % 101) as f32 / 10.0).collect();
        let mut got = row.clone();
        for level in SimdLevel::available() {
            let mut g = row.clone();
            normalise_neighbourhood(&mut g, 37, 10, EnhanceMode::Paper { eps: 1e-6 }, level, 1)
                .unwrap();
            if level == SimdLevel::Scalar {
                got = g;
            } else {
                assert_eq!(g, got);
            }
        }
        for i in 0..37 {
            let (lo, hi) = window(i, 5, 37);
            let w: Vec<f64> = row[lo..=hi].iter().map(|&v| v as f64).collect();
            let m = w.iter().sum::<f64>() / w.len() as f64;
            let s = (w.iter().map(|v| (v - m).powi(2)).sum::<f64>() / w.len() as f64).sqrt();
            let want = (row[i] as f64 - m) / (s + 1e-6);
            assert!((got[i] as f64 - want).abs() < 1e-5, "{i}");
        }
    }

    #[test]
    fn openseqslam_constant_window_is_inf_and_min_is_zero() {
        let mut m = vec![1.0f32; 20];
        m.extend((0..20).map(|i| i as f32));
        normalise_neighbourhood(
            &mut m,
            20,
            10,
            EnhanceMode::OpenSeqSlam,
            SimdLevel::Scalar,
            2,
        )
        .unwrap();
        assert!(m[..20].iter().all(|v| v.is_infinite()));
        let min = m[20..].iter().copied().fold(f32::INFINITY, f32::min);
        assert_eq!(min, 0.0);
    }
}
