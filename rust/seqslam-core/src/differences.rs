//! Sources of raw differences (lower = more similar) that the blocked pipeline reads block
//! by block: SAD between templates, distances between descriptors, and a caller's own
//! matrix read in place.

use crate::descriptors::{distances_into, Metric, Prepared};
use crate::error::{Error, Result};
use crate::params::Params;
use crate::sad::{sad_templates_into, Overlap};
use crate::shift::Shifts;
use crate::simd::SimdLevel;
use crate::templates::TemplatesRef;
use crate::values::limit_text;

/// A source of raw differences (lower = more similar), read block by block.
pub trait Differences: Sync {
    /// References (columns of the query-major matrix).
    fn n_ref(&self) -> usize;
    /// Queries (rows).
    fn n_query(&self) -> usize;
    /// Values compared per cell (the template or descriptor length; 1 for a stored matrix):
    /// the work of a cell, which sets how often a long fill checks for an interruption.
    fn cost(&self) -> usize {
        1
    }
    /// The templates behind the differences, when they are SAD of templates (the candidate
    /// search makes its coarse templates from them).
    fn templates(&self) -> Option<TemplateDifferences<'_>> {
        None
    }
    /// Writes the differences of the block's queries to its references into `out`,
    /// query-major (`(q1 - q0) * (c1 - c0)` values).
    fn fill(&self, b: Block, out: &mut [f32], level: SimdLevel, n_threads: usize) -> Result<()>;
}

/// A block of the query-major matrix: queries `q0 .. q1` (rows) by references `c0 .. c1`
/// (columns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Block {
    /// First query.
    pub q0: usize,
    /// One past the last query.
    pub q1: usize,
    /// First reference.
    pub c0: usize,
    /// One past the last reference.
    pub c1: usize,
}

/// SAD between templates (`[n, d]` row-major, the same dtype), scaled by `divisor`.
/// `queries` may hold only the queries `q_offset ..` of a traverse of `n_query` (a task
/// that loads its block and halo), `refs` only the references `r_offset ..` of a map of
/// `n_ref` (a shard with its halo): a job reads only what its `crate::blocked::layout` needs.
#[derive(Debug, Clone, Copy)]
pub struct TemplateDifferences<'a> {
    /// Reference templates of the references `r_offset .. r_offset + refs.len() / d`.
    pub refs: TemplatesRef<'a>,
    /// Global index of the first reference held.
    pub r_offset: usize,
    /// References of the whole map.
    pub n_ref: usize,
    /// Query templates of the queries `q_offset .. q_offset + queries.len() / d`.
    pub queries: TemplatesRef<'a>,
    /// Global index of the first query held.
    pub q_offset: usize,
    /// Queries of the whole traverse.
    pub n_query: usize,
    /// Values per template.
    pub d: usize,
    /// What the SAD is divided by (`Params::sad_divisor` of the whole reference set).
    pub divisor: f32,
    /// Lateral shifts (column-major templates): each cell the lowest over the shifts of
    /// its overlap's SAD over `Params::sad_unit` times the overlap's length.
    pub shifts: Option<(Shifts, f32)>,
}

impl<'a> TemplateDifferences<'a> {
    /// The differences the pipeline uses for these templates and parameters.
    pub fn new(
        refs: TemplatesRef<'a>,
        queries: TemplatesRef<'a>,
        d: usize,
        params: &Params,
    ) -> Result<Self> {
        if d == 0 || refs.is_empty() || !refs.len().is_multiple_of(d) {
            return Err(Error::shape("reference", "non-empty templates [N, D]"));
        }
        if queries.is_empty() || !queries.len().is_multiple_of(d) {
            return Err(Error::shape(
                "query",
                format!("non-empty templates [M, {d}]"),
            ));
        }
        let same = matches!(
            (refs, queries),
            (TemplatesRef::U8(_), TemplatesRef::U8(_))
                | (TemplatesRef::F32(_), TemplatesRef::F32(_))
        );
        if !same {
            return Err(Error::shape(
                "templates",
                "reference and query templates of the same dtype",
            ));
        }
        let shifts = params.shifts()?;
        if let Some(s) = shifts {
            if s.grid.len() != d {
                return Err(Error::shape(
                    "templates",
                    format!(
                        "{} values per template with max_shift > 0 (the grid of {}x{} frames), got {d}",
                        s.grid.len(),
                        params.shift_frame.map_or(0, |f| f.1),
                        params.shift_frame.map_or(0, |f| f.0),
                    ),
                ));
            }
        }
        Ok(TemplateDifferences {
            refs,
            r_offset: 0,
            n_ref: refs.len() / d,
            queries,
            q_offset: 0,
            n_query: queries.len() / d,
            d,
            divisor: params.sad_divisor(d, refs.len() / d),
            shifts: shifts.map(|s| (s, params.sad_unit())),
        })
    }

    /// The same templates seen as the queries `q_offset ..` of a traverse of `n_query`
    /// and the references `r_offset ..` of a map of `n_ref` (the SAD divisor follows the
    /// whole map).
    pub fn window(
        self,
        q_offset: usize,
        n_query: usize,
        r_offset: usize,
        n_ref: usize,
        params: &Params,
    ) -> Result<Self> {
        let (held_q, held_r) = (self.queries.len() / self.d, self.refs.len() / self.d);
        for (name, off, held, total) in [
            ("query", q_offset, held_q, n_query),
            ("reference", r_offset, held_r, n_ref),
        ] {
            if off.checked_add(held).is_none_or(|end| end > total) {
                return Err(Error::shape(
                    name,
                    format!("{held} templates from index {off} within a traverse of {total}"),
                ));
            }
        }
        Ok(TemplateDifferences {
            q_offset,
            n_query,
            r_offset,
            n_ref,
            divisor: params.sad_divisor(self.d, n_ref),
            ..self
        })
    }
}

impl Differences for TemplateDifferences<'_> {
    fn n_ref(&self) -> usize {
        self.n_ref
    }

    fn n_query(&self) -> usize {
        self.n_query
    }

    fn cost(&self) -> usize {
        self.d
    }

    fn templates(&self) -> Option<TemplateDifferences<'_>> {
        Some(*self)
    }

    fn fill(&self, b: Block, out: &mut [f32], level: SimdLevel, n_threads: usize) -> Result<()> {
        let Block { q0, q1, c0, c1 } = b;
        let d = self.d;
        let held = self.queries.len() / d;
        if q0 < self.q_offset || q1 > self.q_offset + held {
            return Err(Error::shape(
                "query",
                format!(
                    "the templates of queries {q0}..{q1}, got {}..{}",
                    self.q_offset,
                    self.q_offset + held
                ),
            ));
        }
        let held_r = self.refs.len() / d;
        if c0 < self.r_offset || c1 > self.r_offset + held_r {
            return Err(Error::shape(
                "reference",
                format!(
                    "the templates of references {c0}..{c1}, got {}..{}",
                    self.r_offset,
                    self.r_offset + held_r
                ),
            ));
        }
        let (q0, q1) = (q0 - self.q_offset, q1 - self.q_offset);
        let (c0, c1) = (c0 - self.r_offset, c1 - self.r_offset);
        let (qs, rs) = (
            self.queries.slice(q0 * d..q1 * d),
            self.refs.slice(c0 * d..c1 * d),
        );
        match &self.shifts {
            Some((shifts, unit)) => {
                crate::shift::sad_into(qs, rs, shifts, *unit, level, n_threads, out)
            }
            None => {
                let whole = [(Overlap::whole(d), self.divisor)];
                sad_templates_into(qs, rs, d, &whole, level, n_threads, out)
            }
        }
    }
}

/// Distances between float descriptors, each set prepared once for the whole job (see
/// `crate::descriptors::Prepared`).
#[derive(Debug, Clone)]
pub struct DescriptorDifferences<'a> {
    /// Reference descriptors.
    pub refs: Prepared<'a>,
    /// Query descriptors.
    pub queries: Prepared<'a>,
    /// Distance.
    pub metric: Metric,
}

impl<'a> DescriptorDifferences<'a> {
    /// Prepares both sets (`[n, dim]` row-major, finite) for `metric`.
    pub fn new(refs: &'a [f32], queries: &'a [f32], dim: usize, metric: Metric) -> Result<Self> {
        Ok(DescriptorDifferences {
            refs: Prepared::new(refs, dim, metric, "reference")?,
            queries: Prepared::new(queries, dim, metric, "query")?,
            metric,
        })
    }
}

impl Differences for DescriptorDifferences<'_> {
    fn n_ref(&self) -> usize {
        self.refs.len()
    }

    fn n_query(&self) -> usize {
        self.queries.len()
    }

    fn cost(&self) -> usize {
        self.refs.dim
    }

    fn fill(&self, b: Block, out: &mut [f32], level: SimdLevel, n_threads: usize) -> Result<()> {
        let Block { q0, q1, c0, c1 } = b;
        distances_into(
            &self.queries,
            (q0, q1),
            &self.refs,
            (c0, c1),
            self.metric,
            level,
            n_threads,
            out,
        )
    }
}

/// Read access to a caller's difference matrix `[n_ref, n_query]` in its own memory layout
/// (the bindings implement it over a numpy view; no copy of the matrix is made).
pub trait Cells: Sync {
    /// `(n_ref, n_query)`.
    fn shape(&self) -> (usize, usize);
    /// The cell of reference `r` and query `q`, widened to float64.
    fn cell(&self, r: usize, q: usize) -> f64;
}

/// A caller's difference matrix read block by block in place: cells that are not finite
/// float32 values, or beyond `limit` in magnitude (what the normalisation computes right,
/// `EnhanceMode::max_input`), are errors naming `matrix` and their position.
pub struct MatrixDifferences<'a, C: Cells> {
    /// The matrix.
    pub cells: &'a C,
    /// Largest magnitude accepted.
    pub limit: f32,
}

impl<C: Cells> Differences for MatrixDifferences<'_, C> {
    fn n_ref(&self) -> usize {
        self.cells.shape().0
    }

    fn n_query(&self) -> usize {
        self.cells.shape().1
    }

    fn fill(&self, b: Block, out: &mut [f32], _: SimdLevel, _: usize) -> Result<()> {
        let Block { q0, q1, c0, c1 } = b;
        let w = c1 - c0;
        for (q, dst) in (q0..q1).zip(out.chunks_mut(w)) {
            for (c, o) in (c0..c1).zip(dst.iter_mut()) {
                let v = self.cells.cell(c, q);
                // Checked after the cast: float64 values beyond float32's range are errors.
                if !(v as f32).is_finite() || (v as f32).abs() > self.limit {
                    return Err(Error::invalid(
                        "matrix",
                        format!(
                            "finite float32 values{}, found {v} at [reference, query] = [{c}, {q}]",
                            limit_text(self.limit)
                        ),
                    ));
                }
                *o = v as f32;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Rows(Vec<Vec<f64>>);

    impl Cells for Rows {
        fn shape(&self) -> (usize, usize) {
            (self.0.len(), self.0[0].len())
        }
        fn cell(&self, r: usize, q: usize) -> f64 {
            self.0[r][q]
        }
    }

    #[test]
    fn a_matrix_is_read_query_major_and_bad_cells_are_named() {
        let m = Rows(vec![vec![1.0, 2.0, 3.0], vec![4.0, 5.0, 6.0]]);
        let src = MatrixDifferences {
            cells: &m,
            limit: f32::MAX,
        };
        assert_eq!((src.n_ref(), src.n_query()), (2, 3));
        let mut out = vec![0.0; 4];
        src.fill(
            Block {
                q0: 1,
                q1: 3,
                c0: 0,
                c1: 2,
            },
            &mut out,
            SimdLevel::SCALAR,
            1,
        )
        .unwrap();
        assert_eq!(out, vec![2.0, 5.0, 3.0, 6.0]);
        let wide = Rows(vec![vec![1.0, 1e39]]);
        let e = MatrixDifferences {
            cells: &wide,
            limit: f32::MAX,
        }
        .fill(
            Block {
                q0: 0,
                q1: 2,
                c0: 0,
                c1: 1,
            },
            &mut out[..2],
            SimdLevel::SCALAR,
            1,
        )
        .unwrap_err();
        assert!(
            e.to_string().ends_with("at [reference, query] = [0, 1]"),
            "{e}"
        );
        let e = MatrixDifferences {
            cells: &m,
            limit: 4.5,
        }
        .fill(
            Block {
                q0: 0,
                q1: 3,
                c0: 0,
                c1: 2,
            },
            &mut [0.0; 6],
            SimdLevel::SCALAR,
            1,
        )
        .unwrap_err();
        assert!(e.to_string().contains("of magnitude <= 4.5e0"), "{e}");
    }
}
