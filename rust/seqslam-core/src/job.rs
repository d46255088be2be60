//! A unit of the blocked pipeline's work, what it returns, and its progress callback: shared
//! by the exhaustive jobs (`crate::blocked`) and the candidate jobs (`crate::candidates`), and
//! the exact merge of the jobs of several reference shards.

use crate::error::{Error, Result};
use crate::params::Params;
use crate::search::{Matches, QueryMatch};
use crate::select::{merge, Partial, ShardPart};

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

/// The per-query partials of one reference shard `a0 .. a1`, as a task returned them: one
/// value per query in each column, `edges` row-major `[queries, edges_per_query]`.
#[derive(Debug, Clone, Copy)]
pub struct ShardColumns<'a> {
    /// First anchor of the shard.
    pub a0: usize,
    /// One past its last anchor.
    pub a1: usize,
    /// Best anchor per query (any value where `score` is not finite).
    pub anchor: &'a [i64],
    /// Best score per query.
    pub score: &'a [f32],
    /// Index of the best trajectory's velocity.
    pub velocity: &'a [u32],
    /// Second best score outside the exclusion window.
    pub second: &'a [f32],
    /// See [`Partial::middle`].
    pub middle: &'a [f32],
    /// Edge scores, `edges_per_query` per query.
    pub edges: &'a [f32],
    /// Width of a row of `edges`.
    pub edges_per_query: usize,
}

/// One shard's partials, owned: a job's result as it travels between processes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ShardPartials {
    /// First anchor of the shard.
    pub a0: usize,
    /// One past its last anchor.
    pub a1: usize,
    /// See [`ShardColumns::anchor`].
    pub anchor: Vec<i64>,
    /// See [`ShardColumns::score`].
    pub score: Vec<f32>,
    /// See [`ShardColumns::velocity`].
    pub velocity: Vec<u32>,
    /// See [`ShardColumns::second`].
    pub second: Vec<f32>,
    /// See [`ShardColumns::middle`].
    pub middle: Vec<f32>,
    /// See [`ShardColumns::edges`].
    pub edges: Vec<f32>,
    /// Width of a row of `edges`.
    pub edges_per_query: usize,
}

impl ShardPartials {
    /// The partials of a job over the anchors `a0 .. a1`.
    pub fn of_job(a0: usize, a1: usize, r: &JobResult) -> Self {
        let p = &r.partials;
        ShardPartials {
            a0,
            a1,
            anchor: p.iter().map(|x| x.anchor as i64).collect(),
            score: p.iter().map(|x| x.score).collect(),
            velocity: p.iter().map(|x| x.velocity).collect(),
            second: p.iter().map(|x| x.second).collect(),
            middle: p.iter().map(|x| x.middle).collect(),
            edges: r.edges.clone(),
            edges_per_query: r.edges.len() / p.len().max(1),
        }
    }

    /// The columns, borrowed.
    pub fn columns(&self) -> ShardColumns<'_> {
        ShardColumns {
            a0: self.a0,
            a1: self.a1,
            anchor: &self.anchor,
            score: &self.score,
            velocity: &self.velocity,
            second: &self.second,
            middle: &self.middle,
            edges: &self.edges,
            edges_per_query: self.edges_per_query,
        }
    }
}

/// Merges the partials of consecutive reference shards (the same queries, anchors in order,
/// covering `0 .. N`) into per-query matches, exactly as one search over all references.
/// Shards that do not fit together, or partials not from their shard, are errors naming
/// `shards`.
pub fn merge_shards(shards: &[ShardColumns<'_>], p: &Params) -> Result<Matches> {
    let mut n_ref = 0;
    for s in shards {
        if s.a0 != n_ref || s.a1 <= s.a0 {
            return Err(Error::shape(
                "shards",
                format!(
                    "consecutive non-empty anchor ranges from 0, got {}..{} after {n_ref}",
                    s.a0, s.a1
                ),
            ));
        }
        n_ref = s.a1;
    }
    // As run_job: the exclusion clamped to the map; one shard carries no edges.
    let e = p.search.exclusion_half.min(n_ref);
    let want_edges = if shards.len() == 1 { 0 } else { 2 * e };
    let m = shards.first().map_or(0, |s| s.anchor.len());
    for s in shards {
        let lens = [
            s.anchor.len(),
            s.score.len(),
            s.velocity.len(),
            s.second.len(),
            s.middle.len(),
        ];
        if lens.iter().any(|&l| l != m)
            || s.edges_per_query != want_edges
            || s.edges.len() != m * want_edges
        {
            return Err(Error::shape(
                "shards",
                "partials of the same queries with 2 * (r_exclude // 2) edges each",
            ));
        }
    }
    let nv = p.trajectories.velocities.len();
    let floor = p.search.floor(&p.trajectories);
    let mut results = Vec::new();
    results.try_reserve_exact(m).map_err(|_| {
        Error::out_of_memory("shards", (m * std::mem::size_of::<QueryMatch>()) as u128)
    })?;
    let mut parts = Vec::with_capacity(shards.len());
    for i in 0..m {
        parts.clear();
        for s in shards {
            let (anchor, velocity) = (s.anchor[i], s.velocity[i]);
            if s.score[i].is_finite()
                && (anchor < s.a0 as i64 || anchor >= s.a1 as i64 || velocity as usize >= nv)
            {
                return Err(Error::shape(
                    "shards",
                    format!(
                        "partials from their own shard, but partial {i} of shard {}..{} is not",
                        s.a0, s.a1
                    ),
                ));
            }
            parts.push(ShardPart {
                a0: s.a0,
                a1: s.a1,
                partial: Partial {
                    anchor: anchor.max(0) as usize,
                    score: s.score[i],
                    velocity,
                    second: s.second[i],
                    middle: s.middle[i],
                },
                edges: &s.edges[i * want_edges..(i + 1) * want_edges],
            });
        }
        results.push(p.search.finish(merge(&parts, e, floor), &p.trajectories));
    }
    Ok(Matches::from_results(&results))
}
