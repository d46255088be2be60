//! The task protocol of `seqslam_rs.distributed`: what a task needs (`job_layout`), one
//! task's work (`normalised_min_job`, `run_job`) and the exact merge of the shards' partials
//! (`merge_jobs`, computed by the core).

use crate::args::{column, contiguous2};
use crate::convert::{matches_to_py, partials_to_py};
use crate::errors::{core, shape_error};
use crate::params::CompiledParams;
use crate::run::{compute_blocked, Exec};
use crate::templates::{same_width, TemplatesArg};
use numpy::{PyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};
use seqslam_core::blocked;
use seqslam_core::differences::TemplateDifferences;
use seqslam_core::job::{merge_shards, Job, ShardPartials};
use seqslam_core::params::Params;

/// Where a task's templates sit, `(r_offset, n_ref, q_offset, n_query)`: reference templates
/// of references `r_offset ..` of a map of `n_ref`, query templates of queries `q_offset ..`
/// of a traverse of `n_query`.
type Windows = (usize, usize, usize, usize);

/// Runs `f` on the parameters and the template source of one task.
fn with_job_source<'py, T>(
    reference: &Bound<'py, PyAny>,
    query: &Bound<'py, PyAny>,
    w: &Windows,
    params: &Bound<'py, CompiledParams>,
    f: impl FnOnce(&Params, &TemplateDifferences<'_>) -> PyResult<T>,
) -> PyResult<T> {
    let p = params.get().params();
    let dtype = Some(p.template_type);
    let r = TemplatesArg::non_empty(reference, "reference", dtype)?;
    let q = TemplatesArg::non_empty(query, "query", dtype)?;
    let d = same_width(&r, &q)?;
    let (r_offset, n_ref, q_offset, n_query) = *w;
    r.with("reference", true, |refs| {
        q.with("query", true, |queries| {
            let src = core(
                TemplateDifferences::new(refs, queries, d, p)
                    .and_then(|s| s.window(q_offset, n_query, r_offset, n_ref, p)),
            )?;
            f(p, &src)
        })
    })
}

/// normalised_min_job(reference, query, windows, params, job, simd, n_threads)
/// --
///
/// One task's share of OpenSeqSLAM's global minimum: the smallest finite normalised cell of
/// the job's queries ``q0 .. q1`` and references ``a0 .. a1``. ``windows`` is
/// ``(r_offset, n_ref, q_offset, n_query)``: ``query`` holds the templates of queries
/// ``q_offset ..`` of a traverse of ``n_query`` (the task's block and halo), ``reference``
/// those of references ``r_offset ..`` of a map of ``n_ref`` (at least the columns
/// ``job_layout`` gives). ``job`` is ``(q0, q1, a0, a1, max_memory)``.
#[pyfunction]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn normalised_min_job<'py>(
    py: Python<'py>,
    reference: &Bound<'py, PyAny>,
    query: &Bound<'py, PyAny>,
    windows: Windows,
    params: &Bound<'py, CompiledParams>,
    job: (usize, usize, usize, usize, usize),
    simd: &str,
    n_threads: usize,
) -> PyResult<f32> {
    let ex = Exec::new(simd, n_threads)?;
    let job = job_of(job);
    with_job_source(reference, query, &windows, params, |p, src| {
        compute_blocked(py, None, |tick| {
            blocked::normalised_min(src, p, &job, ex.level, ex.threads, tick)
        })
    })
}

/// run_job(reference, query, windows, params, job, shift, simd, n_threads)
/// --
///
/// One task: the job's reported queries ``q0 .. q1`` searched over the reference shard
/// ``a0 .. a1`` (templates, ``windows`` and ``job`` as in ``normalised_min_job``; ``shift``
/// is OpenSeqSLAM's global minimum or ``None``). Returns the per-query partials
/// (``anchor``, ``score``, ``velocity`` index, ``second``, ``middle``,
/// ``edges [n, 2 * min(r_exclude // 2, n_ref)]``, ``[n, 0]`` for a single shard over the
/// whole map) that ``merge_jobs`` combines.
#[pyfunction]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn run_job<'py>(
    py: Python<'py>,
    reference: &Bound<'py, PyAny>,
    query: &Bound<'py, PyAny>,
    windows: Windows,
    params: &Bound<'py, CompiledParams>,
    job: (usize, usize, usize, usize, usize),
    shift: Option<f32>,
    simd: &str,
    n_threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let ex = Exec::new(simd, n_threads)?;
    let job = job_of(job);
    // One shard over the whole map needs no edges to merge.
    let edges = (job.a0, job.a1) != (0, windows.1);
    with_job_source(reference, query, &windows, params, |p, src| {
        let (res, lateral) = compute_blocked(py, None, |tick| {
            let shift = shift.map_or(blocked::Shift::Off, blocked::Shift::By);
            let res =
                blocked::run_job(src, p, &job, shift, edges, None, ex.level, ex.threads, tick)?;
            // The lateral shift of each query's best anchor in this shard (its reported
            // reference), so the merge can keep the winning shard's.
            let refs: Vec<i64> = res
                .partials
                .iter()
                .map(|x| match x.score.is_finite() {
                    true => (x.anchor + p.trajectories.report_offset) as i64,
                    false => -1,
                })
                .collect();
            let lateral = blocked::pair_shifts(src, job.q0, &refs, ex.level)?;
            Ok((res, lateral))
        })?;
        let d = partials_to_py(py, res)?;
        if let Some(v) = lateral {
            d.set_item("shift", PyArray1::from_vec(py, v))?;
        }
        Ok(d)
    })
}

fn job_of((q0, q1, a0, a1, budget): (usize, usize, usize, usize, usize)) -> Job {
    Job {
        q0,
        q1,
        a0,
        a1,
        budget,
    }
}

/// job_layout(params, n_ref, n_query, job, n_threads)
/// --
///
/// What a task needs: a dict with the reference columns ``c0 .. c1`` of its templates,
/// the halo query rows ``before`` and ``after`` its queries, ``block``, the queries per
/// block that fit ``max_memory`` (a ``ValueError`` gives the minimum), and ``across``.
/// ``job`` is ``(q0, q1, a0, a1, max_memory)``.
#[pyfunction]
pub fn job_layout<'py>(
    py: Python<'py>,
    params: &Bound<'py, CompiledParams>,
    n_ref: usize,
    n_query: usize,
    job: (usize, usize, usize, usize, usize),
    n_threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let ex = Exec::best(n_threads)?;
    let l = core(blocked::layout(
        &job_of(job),
        n_ref,
        n_query,
        params.get().params(),
        ex.threads,
    ))?;
    let d = PyDict::new(py);
    d.set_item("c0", l.c0)?;
    d.set_item("c1", l.c1)?;
    d.set_item("before", l.before)?;
    d.set_item("after", l.after)?;
    d.set_item("block", l.block)?;
    d.set_item("across", l.across)?;
    Ok(d)
}

/// merge_jobs(shards, params)
/// --
///
/// Merges the ``run_job`` results of consecutive reference shards ``[(a0, a1, partials),
/// ...]`` (the same queries, anchors in order, covering ``0 .. N``) into per-query
/// matches, exactly as one search over all references.
#[pyfunction]
pub fn merge_jobs<'py>(
    py: Python<'py>,
    shards: Vec<(usize, usize, Bound<'py, PyDict>)>,
    params: &Bound<'py, CompiledParams>,
) -> PyResult<Bound<'py, PyDict>> {
    let item = |d: &Bound<'py, PyDict>, k: &str| -> PyResult<Bound<'py, PyAny>> {
        d.get_item(k)?
            .ok_or_else(|| shape_error(format!("shards: partials without {k:?}")))
    };
    let parts = shards
        .iter()
        .map(|(a0, a1, d)| {
            let edges: PyReadonlyArray2<'py, f32> = item(d, "edges")?.extract()?;
            Ok(ShardPartials {
                a0: *a0,
                a1: *a1,
                anchor: column(&item(d, "anchor")?.extract()?, "anchor")?,
                score: column(&item(d, "score")?.extract()?, "score")?,
                velocity: column(&item(d, "velocity")?.extract()?, "velocity")?,
                second: column(&item(d, "second")?.extract()?, "second")?,
                middle: column(&item(d, "middle")?.extract()?, "middle")?,
                edges: contiguous2(&edges.as_array(), "edges")?.into_owned(),
                edges_per_query: edges.shape()[1],
            })
        })
        .collect::<PyResult<Vec<ShardPartials>>>()?;
    // With lateral shifts, each shard's shift of its best anchor per query.
    let each = shards
        .iter()
        .map(|(_, _, d)| match d.get_item("shift")? {
            Some(v) => Ok(Some(column::<i32>(&v.extract()?, "shift")?)),
            None => Ok(None),
        })
        .collect::<PyResult<Vec<Option<Vec<i32>>>>>()?;
    let lateral = match each.iter().filter(|x| x.is_some()).count() {
        0 => None,
        n if n == each.len() => Some(each.into_iter().flatten().collect::<Vec<_>>()),
        _ => {
            return Err(shape_error(
                "shards: a shift in every shard's partials or in none",
            ))
        }
    };
    let columns: Vec<_> = parts.iter().map(ShardPartials::columns).collect();
    let p = params.get().params();
    let merged = core(merge_shards(&columns, p))?;
    let shift = match lateral {
        Some(lat) => {
            let off = p.trajectories.report_offset as i64;
            let pick = |(q, &r): (usize, &i64)| -> PyResult<i32> {
                if r < 0 {
                    return Ok(0);
                }
                // The shard that holds the merged best anchor found it as its own best.
                let a = (r - off).max(0) as usize;
                let si = parts.iter().position(|x| x.a0 <= a && a < x.a1);
                si.and_then(|si| lat[si].get(q).copied()).ok_or_else(|| {
                    shape_error(format!("shards: no shift of query {q}'s anchor {a}"))
                })
            };
            let v: Vec<i32> = merged
                .reference_index
                .iter()
                .enumerate()
                .map(pick)
                .collect::<PyResult<_>>()?;
            Some(v)
        }
        None => None,
    };
    let d = matches_to_py(py, merged)?;
    if let Some(v) = shift {
        d.set_item("shift", PyArray1::from_vec(py, v))?;
    }
    Ok(d)
}
