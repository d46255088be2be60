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

#[inline(always)]
fn paper_row_body(row: &mut [f32], h: usize, eps: f64, s1: &mut Vec<f64>, s2: &mut Vec<f64>) {
    let n = row.len();
    s1.clear();
    s2.clear();
    s1.push(0.0);
    s2.push(0.0);
    // Sums of (x - base) keep the variance exact for rows with a large common offset.
    let base = row.iter().map(|&x| x as f64).sum::<f64>() / n.max(1) as f64;
    let (mut a, mut b) = (0.0f64, 0.0f64);
    for &x in row.iter() {
        let y = x as f64 - base;
        a += y;
        b += y * y;
        s1.push(a);
        s2.push(b);
    }
    let cell = |x: f32, sum: f64, sq: f64, cnt: f64| {
        let mean = sum / cnt;
        let var = (sq / cnt - mean * mean).max(0.0);
        ((x as f64 - base - mean) / (var.sqrt() + eps)) as f32
    };
    // Interior cells have full windows: a branch-free loop the compiler vectorises.
    let (lo_end, hi_start) = (h.min(n), n.saturating_sub(h).max(h.min(n)));
    let w = 2 * h + 1;
    if hi_start > lo_end {
        let cnt = w as f64;
        let sums = s1[w..].iter().zip(&s1[..n + 1 - w]);
        let sqs = s2[w..].iter().zip(&s2[..n + 1 - w]);
        for ((x, (p1, q1)), (p2, q2)) in row[lo_end..hi_start].iter_mut().zip(sums).zip(sqs) {
            *x = cell(*x, p1 - q1, p2 - q2, cnt);
        }
    }
    for i in (0..lo_end).chain(hi_start..n) {
        let (lo, hi) = window(i, h, n);
        row[i] = cell(
            row[i],
            s1[hi + 1] - s1[lo],
            s2[hi + 1] - s2[lo],
            (hi - lo + 1) as f64,
        );
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn paper_row_avx512(row: &mut [f32], h: usize, eps: f64, s1: &mut Vec<f64>, s2: &mut Vec<f64>) {
    paper_row_body(row, h, eps, s1, s2)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn paper_row_avx2(row: &mut [f32], h: usize, eps: f64, s1: &mut Vec<f64>, s2: &mut Vec<f64>) {
    paper_row_body(row, h, eps, s1, s2)
}

fn paper_row(
    row: &mut [f32],
    h: usize,
    eps: f64,
    level: SimdLevel,
    s1: &mut Vec<f64>,
    s2: &mut Vec<f64>,
) {
    match level {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: callers pass a level that `SimdLevel::resolve` checked.
        SimdLevel::Avx512 => unsafe { paper_row_avx512(row, h, eps, s1, s2) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        SimdLevel::Avx2 => unsafe { paper_row_avx2(row, h, eps, s1, s2) },
        _ => paper_row_body(row, h, eps, s1, s2),
    }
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
