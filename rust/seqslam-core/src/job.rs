//! A unit of the blocked pipeline's work, what it returns, and its progress callback: shared
//! by the exhaustive jobs (`crate::blocked`) and the candidate jobs (`crate::candidates`).

use crate::error::Result;
use crate::select::Partial;

/// One unit of work: the reported queries `q0 .. q1` searched over the anchors `a0 .. a1`,
/// in blocks that fit `budget` bytes.
#[derive(Debug, Clone, Copy)]
pub struct Job {
    /// First reported query.
    pub q0: usize,
    /// One past the last reported query.
    pub q1: usize,
    /// First anchor (reference) of the shard.
    pub a0: usize,
    /// One past its last anchor.
    pub a1: usize,
    /// Memory budget of the working set, bytes.
    pub budget: usize,
}

/// Called between blocks with `(queries done, queries in all passes)`; an error stops the
/// run (Ctrl-C, a failed progress callback).
pub type Progress<'a> = &'a mut dyn FnMut(usize, usize) -> Result<()>;

/// What a job returns: one partial per reported query, and their edges when asked for
/// (`2 * min(exclusion_half, n_ref)` per query).
#[derive(Debug, Clone, Default)]
pub struct JobResult {
    /// One per query `q0 .. q1` ([`crate::select::EMPTY`] where the sequence does not fit the traverse).
    pub partials: Vec<Partial>,
    /// `2 * exclusion_half` edge scores per query (see `crate::select::partial`), if asked.
    pub edges: Vec<f32>,
}
