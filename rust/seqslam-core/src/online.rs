//! Streaming localisation: one frame at a time, with work and memory bounded by the map.
//!
//! Per new frame: one SAD row against the map, the neighbourhood normalisation of that row,
//! and the trailing-window search over the `L` most recent rows (kept in a ring). The
//! search is the batch search's own per-query function, so a stream gives exactly the
//! batch matches of the trailing window.
//!
//! With [`Tracking`], a frame after a confident match searches only the anchors that the
//! velocities allow since that match (plus a margin): the cells of the `L` newest frames for
//! those anchors and their normalisation windows are computed from the frames' templates,
//! each cell exactly as the full row would give it, so the work per frame no longer grows
//! with the map. A full search (the exhaustive step) runs when there is no confident match
//! to start from, every `full_every` frames, and whenever the tracked match is rejected or
//! lies on the edge of its window (re-localisation).

use crate::alloc::{cells, try_collect, try_grow, try_zeros};
use crate::enhance::{normalise_row, normalise_rows, EnhanceMode, RowSpan, Segment};
use crate::error::{Error, Result};
use crate::params::{Params, TemplateType};
use crate::sad::{sad_templates_into, Overlap};
use crate::search::{search_query, search_span, QueryMatch, Scratch, Span, NO_MATCH};
use crate::select::{merge, ShardPart};
use crate::simd::SimdLevel;
use crate::templates::{Templates, TemplatesRef};
use std::collections::VecDeque;

/// What the stream is matched against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Against a fixed map that the stream does not extend.
    Localise,
    /// Every frame is learned; matched against earlier frames except the `r_recent` newest.
    Slam {
        /// Most recent templates excluded from matching (so a stretch cannot match itself).
        r_recent: usize,
    },
}

/// Tracking settings: after a confident match, search only where the stream can be now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tracking {
    /// Anchors added on each side of the range the velocities allow.
    pub margin: usize,
    /// At most this many tracked frames between two full searches (>= 1).
    pub full_every: usize,
}

/// How a step searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Search {
    /// Every anchor of the map.
    Full,
    /// The anchors of the tracking window only.
    Tracked,
}

/// One of the `L` newest frames: its template, the references it is matched against
/// (the map, or in slam mode the templates usable when it arrived) and, once computed,
/// its whole normalised difference row.
#[derive(Debug, Clone)]
struct Frame {
    template: Templates,
    n_ref: usize,
    row: Option<Vec<f32>>,
}

/// Where the stream's newest anchor can be: `lo ..= hi` (fractional reference frames).
#[derive(Debug, Clone, Copy)]
struct Predicted {
    lo: f64,
    hi: f64,
}

/// The streaming state.
#[derive(Debug, Clone)]
pub struct Online {
    params: Params,
    d: usize,
    mode: Mode,
    eps: f64,
    learned: Templates,
    ring: VecDeque<Frame>,
    scratch: Scratch,
    tracking: Option<Tracking>,
    predicted: Option<Predicted>,
    since_full: usize,
    last: Option<Search>,
}

impl Online {
    /// A stream of templates of `d` values, searched exhaustively (`tracking = None`) or
    /// tracked. Needs the paper's neighbourhood normalisation and the trailing window (the
    /// only causal combination).
    pub fn new(params: Params, d: usize, mode: Mode, tracking: Option<Tracking>) -> Result<Self> {
        params.validate()?;
        params.check_one_front_end("a localiser state")?;
        let EnhanceMode::Paper { eps } = params.enhance else {
            return Err(Error::invalid(
                "enhance",
                "'paper' for online matching (OpenSeqSLAM's min-shift needs the whole matrix)",
            ));
        };
        if *params.trajectories.query_offsets.last().unwrap_or(&1) != 0
            || params.trajectories.report_offset != 0
        {
            return Err(Error::invalid("window", "'trailing' for online matching"));
        }
        if params.q_window > 0 {
            return Err(Error::invalid(
                "q_window",
                "0 for online matching (the window reaches q_window / 2 frames after each \
                 query, which have not arrived when it is matched)",
            ));
        }
        if params.candidates.is_some() {
            return Err(Error::invalid(
                "candidates",
                "None for online matching (a batch shortlist; the Localizer's sub-linear \
                 mode is tracking=True)",
            ));
        }
        if d == 0 {
            return Err(Error::invalid(
                "template",
                "templates with at least one value",
            ));
        }
        if let Some(s) = params.shifts()? {
            if s.grid.len() != d {
                return Err(Error::invalid(
                    "template",
                    format!(
                        "{} values with max_shift > 0 (the grid of the frame size), got {d}",
                        s.grid.len()
                    ),
                ));
            }
        }
        if let Some(t) = tracking {
            if t.full_every == 0 {
                return Err(Error::invalid("full_every", "an integer >= 1, got 0"));
            }
        }
        let learned = match params.template_type {
            TemplateType::U8 => Templates::U8(Vec::new()),
            TemplateType::F32 => Templates::F32(Vec::new()),
        };
        Ok(Online {
            params,
            d,
            mode,
            eps,
            learned,
            ring: VecDeque::new(),
            scratch: Scratch::default(),
            tracking,
            predicted: None,
            since_full: 0,
            last: None,
        })
    }

    /// Number of templates learned so far (`Slam` mode).
    pub fn n_learned(&self) -> usize {
        self.learned.len() / self.d
    }

    /// The templates learned so far (`Slam` mode), `[n_learned, d]`.
    pub fn learned(&self) -> TemplatesRef<'_> {
        self.learned.as_ref()
    }

    /// How the last step searched (`None` when it returned no match or searched nothing).
    pub fn last_search(&self) -> Option<Search> {
        self.last
    }

    /// With lateral shifts (`max_shift > 0`): the shift, pixels, whose overlap gave the
    /// cell of the newest frame against reference `r` of the map (`Localise`) or of the
    /// learned templates (`Slam`), `crate::shift::best_shifts`; `None` without shifts.
    pub fn shift_of(
        &self,
        map: Option<TemplatesRef<'_>>,
        r: usize,
        level: SimdLevel,
    ) -> Result<Option<isize>> {
        let (Some(shifts), Some(f)) = (self.params.shifts()?, self.ring.back()) else {
            return Ok(None);
        };
        let held = match (self.mode, map) {
            (Mode::Localise, Some(m)) => m.len() / self.d,
            _ => self.n_learned(),
        };
        if r >= held {
            return Err(Error::invalid(
                "reference",
                format!("a reference of the {held} held, got {r}"),
            ));
        }
        let refs = self.references(map, r, r + 1);
        let unit = self.params.sad_unit();
        let px =
            crate::shift::best_shifts(f.template.as_ref(), refs, &shifts, unit, &[(0, 0)], level)?;
        Ok(px.first().copied())
    }

    fn check(&self, t: &TemplatesRef<'_>, name: &str) -> Result<()> {
        let ok_type = matches!(
            (t, self.params.template_type),
            (TemplatesRef::U8(_), TemplateType::U8) | (TemplatesRef::F32(_), TemplateType::F32)
        );
        if !ok_type {
            return Err(Error::shape(
                name,
                format!(
                    "{} templates as the parameters say",
                    match self.params.template_type {
                        TemplateType::U8 => "uint8",
                        TemplateType::F32 => "float32",
                    }
                ),
            ));
        }
        if !t.len().is_multiple_of(self.d) {
            return Err(Error::shape(
                name,
                format!("templates of {} values", self.d),
            ));
        }
        Ok(())
    }

    /// Processes one template. `map` is the fixed map (`Localise`, the same every step;
    /// ignored by `Slam`), `allowed` optionally restricts the velocities searched (and, when
    /// tracking, how far the window moves). Returns `None` until `L` frames have been seen,
    /// then the match of this frame (`reference_index = -1` when no trajectory fits yet).
    pub fn step(
        &mut self,
        map: Option<TemplatesRef<'_>>,
        template: TemplatesRef<'_>,
        allowed: Option<&[bool]>,
        level: SimdLevel,
        n_threads: usize,
    ) -> Result<Option<QueryMatch>> {
        self.check(&template, "template")?;
        if template.len() != self.d {
            return Err(Error::shape(
                "template",
                format!("one template of {} values, got {}", self.d, template.len()),
            ));
        }
        let n_v = self.params.trajectories.velocities.len();
        if let Some(a) = allowed {
            if a.len() != n_v {
                return Err(Error::invalid("allowed", format!("{n_v} entries")));
            }
        }
        self.last = None;
        let n_ref = match self.mode {
            Mode::Localise => {
                let map = map.ok_or_else(|| Error::invalid("map", "a map in localise mode"))?;
                self.check(&map, "map")?;
                if map.is_empty() {
                    return Err(Error::invalid("map", "a non-empty map in localise mode"));
                }
                map.len() / self.d
            }
            Mode::Slam { r_recent } => self.n_learned().saturating_sub(r_recent),
        };
        let owned = match template {
            TemplatesRef::U8(t) => {
                Templates::U8(try_collect(t.iter().copied(), t.len(), "template")?)
            }
            TemplatesRef::F32(t) => {
                Templates::F32(try_collect(t.iter().copied(), t.len(), "template")?)
            }
        };
        let slam = matches!(self.mode, Mode::Slam { .. });
        if slam {
            self.learned.try_reserve(template.len(), "template")?;
        }
        // A failed step (out of memory) leaves the stream as it was before it.
        let before = (self.predicted, self.since_full, self.n_learned());
        let oldest = if self.ring.len() == self.params.trajectories.len() {
            self.ring.pop_front()
        } else {
            None
        };
        self.ring.push_back(Frame {
            template: owned,
            n_ref,
            row: None,
        });
        if slam {
            self.learned.extend(template, "template")?;
        }
        let out = self.search_newest(map, n_ref, allowed, level, n_threads);
        if out.is_err() {
            self.ring.pop_back();
            if let Some(f) = oldest {
                self.ring.push_front(f);
            }
            (self.predicted, self.since_full) = (before.0, before.1);
            self.learned.truncate(before.2 * self.d);
        }
        out
    }

    /// The search of the newest frame of the ring (see [`Online::step`]).
    fn search_newest(
        &mut self,
        map: Option<TemplatesRef<'_>>,
        n_ref: usize,
        allowed: Option<&[bool]>,
        level: SimdLevel,
        n_threads: usize,
    ) -> Result<Option<QueryMatch>> {
        if self.tracking.is_none() {
            // Exhaustive: every frame's whole row, once, as it arrives.
            self.full_rows(map, level, n_threads)?;
        }
        // With ds_min < ds the first frames are matched along the shorter sequences they
        // have, exactly as the offline search does at the start of the query traverse.
        let seen = self.ring.len();
        let whole = seen == self.params.trajectories.len();
        if !whole && self.params.trajectories.for_query(seen - 1, seen).is_none() {
            return Ok(None);
        }
        if n_ref == 0 {
            self.predicted = None;
            return Ok(Some(NO_MATCH));
        }
        let (mut vlo, mut vhi) = (f64::INFINITY, f64::NEG_INFINITY);
        for (vi, &v) in self.params.trajectories.velocities.iter().enumerate() {
            if allowed.is_none_or(|a| a[vi]) {
                (vlo, vhi) = (vlo.min(v), vhi.max(v));
            }
        }
        if let Some(p) = self.predicted.as_mut() {
            // One frame later: the anchor moved by one of the velocities searched.
            (p.lo, p.hi) = (p.lo + vlo, p.hi + vhi);
        }
        // Tracking follows whole sequences; a shortened one is searched in full.
        if let (Some(t), Some(p), true) = (self.tracking, self.predicted, whole) {
            if self.since_full < t.full_every {
                if let Some(q) = self.tracked(map, p, t.margin, n_ref, allowed, level)? {
                    self.since_full += 1;
                    self.last = Some(Search::Tracked);
                    self.predicted = Some(at(q));
                    return Ok(Some(q));
                }
            }
        }
        self.full_rows(map, level, n_threads)?;
        // Older rows of a growing map are shorter: the references they never saw are +inf.
        for f in self.ring.iter_mut() {
            if let Some(r) = f.row.as_mut() {
                r.resize(n_ref, f32::INFINITY);
            }
        }
        let rows: Vec<&[f32]> = self.ring.iter().flat_map(|f| f.row.as_deref()).collect();
        let traj = self.params.trajectories.for_query(seen - 1, seen);
        let traj = traj.as_deref().unwrap_or(&self.params.trajectories);
        let q = search_query(
            &rows,
            n_ref,
            traj,
            &self.params.search,
            allowed,
            level,
            &mut self.scratch,
        );
        self.since_full = 0;
        self.last = Some(Search::Full);
        self.predicted = q.matched.then(|| at(q));
        Ok(Some(q))
    }

    /// The tracked search of the newest frame over the anchors `p` allows plus `margin`
    /// on each side; `None` when its match cannot be trusted (rejected by the criterion,
    /// on an edge of the window that is not an end of the map, or no window left).
    #[allow(clippy::too_many_arguments)] // one step's state, inputs and output
    fn tracked(
        &mut self,
        map: Option<TemplatesRef<'_>>,
        p: Predicted,
        margin: usize,
        n_ref: usize,
        allowed: Option<&[bool]>,
        level: SimdLevel,
    ) -> Result<Option<QueryMatch>> {
        let clamp = |x: f64| x.clamp(0.0, n_ref as f64) as usize;
        let a0 = clamp(p.lo.floor() - margin as f64);
        let a1 = clamp(p.hi.ceil() + margin as f64 + 1.0);
        if a0 >= a1 {
            return Ok(None);
        }
        // The normalised columns the window's trajectories visit (as `blocked::layout`).
        let traj = &self.params.trajectories;
        let offs = traj.ref_offsets.iter().flatten().copied();
        let (olo, ohi) = offs.fold((0isize, 0isize), |(a, b), o| (a.min(o), b.max(o)));
        let clampi = |x: isize| x.clamp(0, n_ref as isize) as usize;
        let n0 = clampi(a0 as isize + olo).min(a0);
        let n1 = clampi(a1 as isize + ohi).max(a1);
        let mut rows = Vec::with_capacity(self.ring.len());
        for f in &self.ring {
            rows.push(self.cells(f, map, n0, n1, level)?);
        }
        let rows: Vec<&[f32]> = rows.iter().map(|r| r.as_slice()).collect();
        let span = Span {
            col0: n0,
            n_ref,
            a0,
            a1,
        };
        let traj = &self.params.trajectories;
        let opts = &self.params.search;
        let part = search_span(
            &rows,
            span,
            traj,
            opts,
            allowed,
            level,
            &mut self.scratch,
            None,
        );
        let shard = ShardPart {
            a0,
            a1,
            partial: part,
            edges: &[],
        };
        let q = opts.finish(merge(&[shard], opts.exclusion_half, opts.floor(traj)), traj);
        let inside = (a0 == 0 || part.anchor > a0) && (a1 == n_ref || part.anchor + 1 < a1);
        Ok((q.matched && inside).then_some(q))
    }

    /// The normalised cells of columns `n0 .. n1` of frame `f`'s row (`+inf` beyond the
    /// references it was matched against): from its whole row if computed, else from the SAD
    /// of the columns their normalisation windows need. Each cell is computed from its own
    /// inputs, so both give the same bits.
    fn cells(
        &self,
        f: &Frame,
        map: Option<TemplatesRef<'_>>,
        n0: usize,
        n1: usize,
        level: SimdLevel,
    ) -> Result<Vec<f32>> {
        let mut out = Vec::new();
        try_grow(&mut out, n1 - n0, "map")?;
        let m = n1.min(f.n_ref);
        if let Some(row) = &f.row {
            out.extend_from_slice(&row[n0.min(m)..m]);
        } else if n0 < m {
            let (c0, c1) = Segment::needs(n0, m, self.params.r_window, f.n_ref);
            let refs = self.references(map, c0, c1);
            let divisor = self.params.sad_divisor(self.d, f.n_ref);
            // One thread: a window's few SADs cost less than starting a second one.
            let mut raw = self.sad(refs, f.template.as_ref(), divisor, level, 1)?;
            let span = RowSpan {
                w: c1 - c0,
                c0,
                n_ref: f.n_ref,
                n0,
                n_out: m - n0,
            };
            let mode = self.params.enhance;
            normalise_rows(&mut raw, span, self.params.r_window, mode, None, level, 1);
            out.extend_from_slice(&raw[..m - n0]);
        }
        out.resize(n1 - n0, f32::INFINITY);
        Ok(out)
    }

    /// Computes the whole normalised rows of the ring frames that lack them. Frames with the
    /// same SAD divisor share one pass over the map (a matrix of SADs, each pair's value the
    /// same as alone), cut to the references each frame was matched against.
    fn full_rows(
        &mut self,
        map: Option<TemplatesRef<'_>>,
        level: SimdLevel,
        n_threads: usize,
    ) -> Result<()> {
        let missing: Vec<usize> = (0..self.ring.len())
            .filter(|&k| self.ring[k].row.is_none())
            .collect();
        let divisor = |f: &Frame| self.params.sad_divisor(self.d, f.n_ref);
        let mut rows: Vec<(usize, Vec<f32>)> = Vec::with_capacity(missing.len());
        for group in missing.chunk_by(|&a, &b| divisor(&self.ring[a]) == divisor(&self.ring[b])) {
            let frames: Vec<&Frame> = group.iter().map(|&k| &self.ring[k]).collect();
            let n = frames.iter().map(|f| f.n_ref).max().unwrap_or(0);
            if n == 0 {
                rows.extend(group.iter().map(|&k| (k, Vec::new())));
                continue;
            }
            let templates = match self.params.template_type {
                TemplateType::U8 => Templates::U8(concat(&frames, |t| match t {
                    Templates::U8(v) => v.as_slice(),
                    Templates::F32(_) => &[],
                })?),
                TemplateType::F32 => Templates::F32(concat(&frames, |t| match t {
                    Templates::F32(v) => v.as_slice(),
                    Templates::U8(_) => &[],
                })?),
            };
            let refs = self.references(map, 0, n);
            let sads = self.sad(
                refs,
                templates.as_ref(),
                divisor(frames[0]),
                level,
                n_threads,
            )?;
            for ((&k, f), sad) in group.iter().zip(&frames).zip(sads.chunks(n)) {
                let mut row = try_collect(sad.iter().copied(), f.n_ref, "map")?;
                if !row.is_empty() {
                    normalise_row(&mut row, self.params.r_window, self.eps, level)?;
                }
                rows.push((k, row));
            }
        }
        for (k, row) in rows {
            self.ring[k].row = Some(row);
        }
        Ok(())
    }

    /// References `c0 .. c1` of the map (`Localise`) or of the learned templates (`Slam`).
    fn references<'a>(
        &'a self,
        map: Option<TemplatesRef<'a>>,
        c0: usize,
        c1: usize,
    ) -> TemplatesRef<'a> {
        let d = self.d;
        match (self.mode, map) {
            (Mode::Localise, Some(TemplatesRef::U8(m))) => TemplatesRef::U8(&m[c0 * d..c1 * d]),
            (Mode::Localise, Some(TemplatesRef::F32(m))) => TemplatesRef::F32(&m[c0 * d..c1 * d]),
            _ => self.learned.slice(c0 * d..c1 * d),
        }
    }

    /// The SAD of `template` to every reference of `refs`, divided by `divisor`.
    fn sad(
        &self,
        refs: TemplatesRef<'_>,
        template: TemplatesRef<'_>,
        divisor: f32,
        level: SimdLevel,
        n_threads: usize,
    ) -> Result<Vec<f32>> {
        let mut out = try_zeros(
            cells(template.len() / self.d, refs.len() / self.d, "map")?,
            "map",
        )?;
        match self.params.shifts()? {
            Some(shifts) => {
                let unit = self.params.sad_unit();
                crate::shift::sad_into(template, refs, &shifts, unit, level, n_threads, &mut out)?
            }
            None => {
                let whole = [(Overlap::whole(self.d), divisor)];
                sad_templates_into(template, refs, self.d, &whole, level, n_threads, &mut out)?
            }
        }
        Ok(out)
    }
}

/// The templates of `frames`, one after another (`values` gives each frame's).
fn concat<'a, T: Copy + 'a>(
    frames: &[&'a Frame],
    values: impl Fn(&'a Templates) -> &'a [T],
) -> Result<Vec<T>> {
    let n = frames.iter().map(|f| values(&f.template).len()).sum();
    let all = frames
        .iter()
        .flat_map(|f| values(&f.template).iter().copied());
    try_collect(all, n, "template")
}

/// A tracked stream's prediction right after the match `q`.
fn at(q: QueryMatch) -> Predicted {
    let r = q.reference_index as f64;
    Predicted { lo: r, hi: r }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blocked::match_templates;
    use crate::params::tests_support::paper_settings;
    use crate::params::Settings;
    use crate::select::Criterion;
    use crate::templates::{Templates, TemplatesRef};
    use crate::testutil::noise;

    fn params() -> Params {
        Settings {
            ds: 6,
            threshold: -1.0,
            ..paper_settings()
        }
        .compile()
        .unwrap()
    }

    #[test]
    fn localise_stream_equals_batch_trailing() {
        let d = 64;
        let (map, qry) = (noise(50 * d, 1), noise(30 * d, 2));
        let p = params();
        let batch = match_templates(
            &Templates::U8(map.clone()),
            &Templates::U8(qry.clone()),
            d,
            &p,
            usize::MAX,
            false,
            SimdLevel::best(),
            2,
            &mut |_, _| Ok(()),
        )
        .unwrap();
        let mut online = Online::new(p, d, Mode::Localise, None).unwrap();
        for j in 0..30 {
            let got = online
                .step(
                    Some(TemplatesRef::U8(&map)),
                    TemplatesRef::U8(&qry[j * d..(j + 1) * d]),
                    None,
                    SimdLevel::best(),
                    1,
                )
                .unwrap();
            let m = &batch.matches;
            match got {
                None => assert_eq!(m.reference_index[j], -1),
                Some(q) => {
                    assert_eq!(q.reference_index, m.reference_index[j]);
                    assert_eq!(q.score.to_bits(), m.score[j].to_bits());
                    assert_eq!(q.ratio.to_bits(), m.ratio[j].to_bits());
                }
            }
        }
    }

    #[test]
    fn slam_finds_a_revisit_and_rejects_bad_setups() {
        let d = 64;
        let route = noise(40 * d, 3);
        let mut stream = route.clone();
        stream.extend_from_slice(&noise(20 * d, 4));
        stream.extend_from_slice(&route[..20 * d]); // revisit frames 0..20
        let mut online = Online::new(params(), d, Mode::Slam { r_recent: 10 }, None).unwrap();
        let mut last = None;
        for j in 0..80 {
            last = online
                .step(
                    None,
                    TemplatesRef::U8(&stream[j * d..(j + 1) * d]),
                    None,
                    SimdLevel::SCALAR,
                    1,
                )
                .unwrap();
        }
        assert_eq!(last.unwrap().reference_index, 19);
        assert_eq!(online.n_learned(), 80);
        let mut p = params();
        p.enhance = EnhanceMode::OpenSeqSlam;
        assert_eq!(
            Online::new(p, d, Mode::Localise, None).unwrap_err().name,
            "enhance"
        );
        let mut loc = Online::new(params(), d, Mode::Localise, None).unwrap();
        assert_eq!(
            loc.step(
                Some(TemplatesRef::U8(&[])),
                TemplatesRef::U8(&route[..d]),
                None,
                SimdLevel::SCALAR,
                1
            )
            .unwrap_err()
            .name,
            "map"
        );
        assert_eq!(
            loc.step(
                Some(TemplatesRef::U8(&route)),
                TemplatesRef::U8(&route[..d - 1]),
                None,
                SimdLevel::SCALAR,
                1
            )
            .unwrap_err()
            .name,
            "template"
        );
    }

    /// Streams `stream` (templates of `d`) with and without tracking; returns both match
    /// lists and how each tracked step searched.
    #[allow(clippy::too_many_arguments)] // a test helper running both paths on the same inputs
    fn both(
        p: Params,
        mode: Mode,
        map: Option<&Templates>,
        stream: &Templates,
        t: Tracking,
        allowed: Option<&[bool]>,
        level: SimdLevel,
    ) -> (Vec<QueryMatch>, Vec<QueryMatch>, Vec<Option<Search>>) {
        let d = 72;
        let mut ex = Online::new(p.clone(), d, mode, None).unwrap();
        let mut tr = Online::new(p, d, mode, Some(t)).unwrap();
        let (mut a, mut b, mut how) = (vec![], vec![], vec![]);
        let n = stream.len() / d;
        for j in 0..n {
            let one = match stream {
                Templates::U8(s) => TemplatesRef::U8(&s[j * d..(j + 1) * d]),
                Templates::F32(s) => TemplatesRef::F32(&s[j * d..(j + 1) * d]),
            };
            let m = map.map(|m| m.as_ref());
            let x = ex.step(m, one, allowed, level, 2).unwrap();
            let y = tr.step(m, one, allowed, level, 1).unwrap();
            assert_eq!(x.is_some(), y.is_some());
            if let (Some(x), Some(y)) = (x, y) {
                a.push(x);
                b.push(y);
                how.push(tr.last_search());
            }
        }
        (a, b, how)
    }

    fn same_bits(x: &QueryMatch, y: &QueryMatch) -> bool {
        x.reference_index == y.reference_index
            && x.matched == y.matched
            && [
                (x.score, y.score),
                (x.ratio, y.ratio),
                (x.velocity, y.velocity),
            ]
            .iter()
            .all(|(p, q)| p.to_bits() == q.to_bits())
    }

    /// A map of `n` noise templates and a stream that revisits `start ..` of it at speed 1
    /// with a little noise, for both template types.
    fn route(n: usize, m: usize, start: usize, d: usize, f32_: bool) -> (Templates, Templates) {
        let map = noise(n * d, 11);
        let jitter = noise(m * d, 12);
        let qry: Vec<u8> = (0..m * d)
            .map(|i| {
                let r = map[(start * d + i) % (n * d)];
                r.saturating_add(jitter[i] % 24).saturating_sub(12)
            })
            .collect();
        if f32_ {
            let f = |v: &[u8]| v.iter().map(|&x| x as f32 / 16.0 - 8.0).collect();
            (Templates::F32(f(&map)), Templates::F32(f(&qry)))
        } else {
            (Templates::U8(map), Templates::U8(qry))
        }
    }

    /// A slam stream that drives `qry` and then drives it again.
    fn twice(qry: &Templates) -> Templates {
        match qry {
            Templates::U8(q) => Templates::U8([q.as_slice(), q].concat()),
            Templates::F32(q) => Templates::F32([q.as_slice(), q].concat()),
        }
    }

    fn f32_params() -> Params {
        Params {
            template_type: TemplateType::F32,
            ..params()
        }
    }

    #[test]
    fn a_window_over_the_whole_map_gives_the_exhaustive_bits() {
        // Sizes above and below a search step (16 or 32 anchors), every level, both modes
        // and types, with and without a velocity mask.
        let all = Tracking {
            margin: 10_000,
            full_every: 1000,
        };
        let mask = [false, true, true, false, true];
        for n in [40usize, 141] {
            for f32_ in [false, true] {
                let (map, qry) = route(n, 60, 7, 72, f32_);
                for level in SimdLevel::available() {
                    for allowed in [None, Some(&mask[..])] {
                        for mode in [Mode::Localise, Mode::Slam { r_recent: 8 }] {
                            let (map, stream) = match mode {
                                Mode::Localise => (Some(&map), qry.clone()),
                                Mode::Slam { .. } => (None, twice(&qry)),
                            };
                            let p = if f32_ { f32_params() } else { params() };
                            let (a, b, how) = both(p, mode, map, &stream, all, allowed, level);
                            assert!(
                                how.contains(&Some(Search::Tracked)),
                                "{n} {level:?} {mode:?}"
                            );
                            for (x, y) in a.iter().zip(&b) {
                                assert!(same_bits(x, y), "{n} {f32_} {level:?} {mode:?}");
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_narrow_window_follows_the_route_and_relocalises() {
        // A drive along map frames 50.., lost in 30 unseen frames, then along 200..: the
        // tracked steps give the exhaustive cells (same score bits where the index agrees),
        // and a rejected tracked match falls back to a full search.
        let (n, d) = (300, 72);
        for f32_ in [false, true] {
            let (map, a) = route(n, 80, 50, d, f32_);
            let (_, b) = route(n, 60, 200, d, f32_);
            let (_, lost) = route(n, 30, 0, d, f32_);
            let lost = match lost {
                Templates::U8(_) => Templates::U8(noise(30 * d, 99)),
                Templates::F32(_) => {
                    Templates::F32(noise(30 * d, 99).iter().map(|&x| x as f32 / 16.0).collect())
                }
            };
            let stream = match (&a, &lost, &b) {
                (Templates::U8(a), Templates::U8(l), Templates::U8(b)) => {
                    Templates::U8([a.as_slice(), l, b].concat())
                }
                (Templates::F32(a), Templates::F32(l), Templates::F32(b)) => {
                    Templates::F32([a.as_slice(), l, b].concat())
                }
                _ => unreachable!(),
            };
            let t = Tracking {
                margin: 4,
                full_every: 25,
            };
            // Noise matches noise at about -1.5: a threshold that rejects it.
            let mut p = if f32_ { f32_params() } else { params() };
            p.search.criterion = Criterion::Score(-2.0);
            for level in SimdLevel::available() {
                let (ex, tr, how) = both(
                    p.clone(),
                    Mode::Localise,
                    Some(&map),
                    &stream,
                    t,
                    None,
                    level,
                );
                let tracked = how.iter().filter(|h| **h == Some(Search::Tracked)).count();
                assert!(tracked > ex.len() / 2, "{tracked} of {}", ex.len());
                let mut same = 0;
                for ((x, y), h) in ex.iter().zip(&tr).zip(&how) {
                    if x.reference_index == y.reference_index && x.matched == y.matched {
                        same += 1;
                    }
                    if x.reference_index == y.reference_index {
                        assert_eq!(x.score.to_bits(), y.score.to_bits(), "{f32_} {level:?}");
                    }
                    if *h == Some(Search::Full) {
                        assert!(same_bits(x, y));
                    }
                }
                assert_eq!(same, ex.len());
                // The lost stretch was searched in full, and the second revisit found.
                assert!(how[80..110].contains(&Some(Search::Full)));
                assert!(tr[115..]
                    .iter()
                    .all(|q| q.matched && q.reference_index >= 200));
            }
        }
    }

    #[test]
    fn slam_tracking_gives_the_exhaustive_cells_on_a_revisit() {
        // A drive that learns 200 frames and then drives 20..140 of them again: tracked
        // rows of frames that saw different numbers of usable templates are cut as the
        // exhaustive ones are.
        let d = 72;
        for f32_ in [false, true] {
            let (first, again) = route(200, 120, 20, d, f32_);
            let stream = match (&first, &again) {
                (Templates::U8(a), Templates::U8(b)) => Templates::U8([a.as_slice(), b].concat()),
                (Templates::F32(a), Templates::F32(b)) => {
                    Templates::F32([a.as_slice(), b].concat())
                }
                _ => unreachable!(),
            };
            let mut p = if f32_ { f32_params() } else { params() };
            p.search.criterion = Criterion::Score(-2.0);
            let t = Tracking {
                margin: 3,
                full_every: 30,
            };
            let mode = Mode::Slam { r_recent: 12 };
            for level in SimdLevel::available() {
                let (ex, tr, how) = both(p.clone(), mode, None, &stream, t, None, level);
                let tracked = how[200..].iter().filter(|h| **h == Some(Search::Tracked));
                assert!(tracked.count() > 80, "{level:?}");
                for ((x, y), h) in ex.iter().zip(&tr).zip(&how) {
                    assert_eq!(x.reference_index, y.reference_index);
                    assert_eq!(x.matched, y.matched);
                    assert_eq!(x.score.to_bits(), y.score.to_bits(), "{f32_} {level:?}");
                    if *h == Some(Search::Full) {
                        assert!(same_bits(x, y));
                    }
                }
            }
        }
    }

    #[test]
    fn tracking_settings_are_checked() {
        let t = Tracking {
            margin: 3,
            full_every: 0,
        };
        let e = Online::new(params(), 8, Mode::Localise, Some(t)).unwrap_err();
        assert_eq!(e.name, "full_every");
    }
}
