//! Distance matrices of float descriptors (for sequence matching on learned features).

use crate::alloc::try_collect;
use crate::error::{Error, Result};
use crate::sad::sad_f32_into;
use crate::simd::SimdLevel;
use crate::threads::for_row_blocks;
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// Distance between two descriptors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// `1 - cos(angle)`, in `[0, 2]`.
    Cosine,
    /// L2 distance.
    Euclidean,
    /// Mean absolute difference per dimension.
    Sad,
}

impl Metric {
    /// Parses `"cosine"`, `"euclidean"` or `"sad"`.
    pub fn parse(text: &str) -> Result<Metric> {
        match text {
            "cosine" => Ok(Metric::Cosine),
            "euclidean" => Ok(Metric::Euclidean),
            "sad" => Ok(Metric::Sad),
            other => Err(Error::invalid(
                "metric",
                format!("'cosine', 'euclidean' or 'sad', got {other:?}"),
            )),
        }
    }
}

fn squared_norms(set: &[f32], dim: usize) -> Vec<f64> {
    set.chunks(dim)
        .map(|v| v.iter().map(|&x| (x as f64) * (x as f64)).sum())
        .collect()
}

fn check_set(set: &[f32], dim: usize, name: &str) -> Result<()> {
    if dim == 0 || set.is_empty() || !set.len().is_multiple_of(dim) {
        return Err(Error::shape(
            name,
            format!("non-empty [N, {dim}] descriptors with dim >= 1"),
        ));
    }
    Ok(())
}

/// A descriptor set made ready for distances once: float64 values for the products and
/// squared norms (cosine needs every norm non-zero; the error names the descriptor).
#[derive(Debug, Clone)]
pub struct Prepared<'a> {
    /// The descriptors `[n, dim]`.
    pub values: &'a [f32],
    /// Their float64 copy (empty for the SAD metric, which does not use it).
    wide: Vec<f64>,
    /// Squared norms (empty for SAD).
    norms: Vec<f64>,
    /// Dimension.
    pub dim: usize,
}

impl<'a> Prepared<'a> {
    /// Prepares `values` (`[n, dim]`, finite) for `metric`; `name` names the argument in errors.
    pub fn new(values: &'a [f32], dim: usize, metric: Metric, name: &str) -> Result<Self> {
        check_set(values, dim, name)?;
        let (wide, norms) = if metric == Metric::Sad {
            (Vec::new(), Vec::new())
        } else {
            let norms = squared_norms(values, dim);
            if metric == Metric::Cosine {
                if let Some(i) = norms.iter().position(|&n| n == 0.0) {
                    return Err(Error::shape(
                        name,
                        format!(
                            "non-zero descriptors for the cosine metric, descriptor {i} is all zeros"
                        ),
                    ));
                }
            }
            // float64 Gram matrix: |a|^2 + |b|^2 - 2 a.b cancels badly in float32.
            (
                try_collect(values.iter().map(|&x| x as f64), values.len(), name)?,
                norms,
            )
        };
        Ok(Prepared {
            values,
            wide,
            norms,
            dim,
        })
    }

    /// Number of descriptors.
    pub fn len(&self) -> usize {
        self.values.len() / self.dim
    }

    /// Always false: a prepared set is non-empty.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }
}

/// Distances of the descriptors `r0 .. r1` of `rows` to the descriptors `c0 .. c1` of
/// `cols`, row-major into `out` (`(r1 - r0) * (c1 - c0)` values). Query rows are taken in
/// blocks of `GEMM_ROWS` from `r0`; each cell depends only on its two descriptors.
#[allow(clippy::too_many_arguments)] // two operand ranges, the metric, the output, where it runs
pub fn distances_into(
    rows: &Prepared<'_>,
    (r0, r1): (usize, usize),
    cols: &Prepared<'_>,
    (c0, c1): (usize, usize),
    metric: Metric,
    level: SimdLevel,
    n_threads: usize,
    out: &mut [f32],
) -> Result<()> {
    let dim = rows.dim;
    if cols.dim != dim {
        return Err(Error::shape(
            "query",
            format!("descriptors of dimension {}, got {dim}", cols.dim),
        ));
    }
    let n_cols = c1 - c0;
    if metric == Metric::Sad {
        return sad_f32_into(
            &rows.values[r0 * dim..r1 * dim],
            &cols.values[c0 * dim..c1 * dim],
            dim,
            dim as f32,
            level,
            n_threads,
            out,
        );
    }
    let colm = MatRef::from_row_major_slice(&cols.wide[c0 * dim..c1 * dim], n_cols, dim);
    let cn = &cols.norms[c0..c1];
    // Fixed blocks of query rows: each block's products do not depend on the thread count.
    for_row_blocks(out, n_cols, GEMM_ROWS, n_threads, |first, chunk| {
        let mut gram = vec![0f64; GEMM_ROWS.min(chunk.len() / n_cols) * n_cols];
        for (b, block) in chunk.chunks_mut(GEMM_ROWS * n_cols).enumerate() {
            let nr = block.len() / n_cols;
            let q0 = r0 + first + b * GEMM_ROWS;
            let lhs = MatRef::from_row_major_slice(&rows.wide[q0 * dim..(q0 + nr) * dim], nr, dim);
            let g = &mut gram[..nr * n_cols];
            matmul(
                MatMut::from_row_major_slice_mut(g, nr, n_cols),
                Accum::Replace,
                lhs,
                colm.transpose(),
                1.0f64,
                Par::Seq,
            );
            for (i, (row, grow)) in block.chunks_mut(n_cols).zip(g.chunks(n_cols)).enumerate() {
                let a = rows.norms[q0 + i];
                for ((x, &gv), &b) in row.iter_mut().zip(grow).zip(cn) {
                    *x = match metric {
                        Metric::Cosine => (1.0 - gv / (a * b).sqrt()).clamp(0.0, 2.0) as f32,
                        _ => (a + b - 2.0 * gv).max(0.0).sqrt() as f32,
                    };
                }
            }
        }
    });
    Ok(())
}

/// Query rows per matrix product.
const GEMM_ROWS: usize = 64;
