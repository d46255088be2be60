//! Sources of raw differences (lower = more similar) that the blocked pipeline reads block
//! by block: SAD between templates and distances between descriptors (a user's matrix is
//! read in place by the bindings).

use crate::descriptors::{distances_into, Metric, Prepared};
use crate::error::{Error, Result};
use crate::params::Params;
use crate::sad::{sad_f32_into, sad_u8_into};
use crate::simd::SimdLevel;
use crate::templates::TemplatesRef;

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
    /// Writes the differences of queries `q0 .. q1` to references `c0 .. c1` into `out`,
    /// query-major (`(q1 - q0) * (c1 - c0)` values).
    #[allow(clippy::too_many_arguments)]
    fn fill(
        &self,
        q0: usize,
        q1: usize,
        c0: usize,
        c1: usize,
        out: &mut [f32],
        level: SimdLevel,
        n_threads: usize,
    ) -> Result<()>;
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
        Ok(TemplateDifferences {
            refs,
            r_offset: 0,
            n_ref: refs.len() / d,
            queries,
            q_offset: 0,
            n_query: queries.len() / d,
            d,
            divisor: params.sad_divisor(d, refs.len() / d),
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

    fn fill(
        &self,
        q0: usize,
        q1: usize,
        c0: usize,
        c1: usize,
        out: &mut [f32],
        level: SimdLevel,
        n_threads: usize,
    ) -> Result<()> {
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
        match (self.queries, self.refs) {
            (TemplatesRef::U8(q), TemplatesRef::U8(r)) => sad_u8_into(
                &q[q0 * d..q1 * d],
                &r[c0 * d..c1 * d],
                d,
                self.divisor,
                level,
                n_threads,
                out,
            ),
            (TemplatesRef::F32(q), TemplatesRef::F32(r)) => sad_f32_into(
                &q[q0 * d..q1 * d],
                &r[c0 * d..c1 * d],
                d,
                self.divisor,
                level,
                n_threads,
                out,
            ),
            _ => Err(Error::shape(
                "templates",
                "reference and query templates of the same dtype",
            )),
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

    fn fill(
        &self,
        q0: usize,
        q1: usize,
        c0: usize,
        c1: usize,
        out: &mut [f32],
        level: SimdLevel,
        n_threads: usize,
    ) -> Result<()> {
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
