//! Streaming localisation: one frame at a time, with work and memory bounded by the map.
//!
//! Per new frame: one SAD row against the map, the neighbourhood normalisation of that row,
//! and the trailing-window search over the `L` most recent rows (kept in a ring). The
//! search is the batch search's own per-query function, so a stream gives exactly the
//! batch matches of the trailing window.

use crate::alloc::try_grow;
use crate::enhance::{normalise_row, EnhanceMode};
use crate::error::{Error, Result};
use crate::params::{Params, TemplateType};
use crate::sad::{sad_f32, sad_u8};
use crate::search::{search_query, QueryMatch, Scratch, NO_MATCH};
use crate::simd::SimdLevel;
use crate::templates::TemplatesRef;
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

/// The streaming state.
#[derive(Debug, Clone)]
pub struct Online {
    params: Params,
    d: usize,
    mode: Mode,
    eps: f64,
    learned_u8: Vec<u8>,
    learned_f32: Vec<f32>,
    ring: VecDeque<Vec<f32>>,
    scratch: Scratch,
}

impl Online {
    /// A stream of templates of `d` values. Needs the paper's neighbourhood normalisation
    /// and the trailing window (the only causal combination).
    pub fn new(params: Params, d: usize, mode: Mode) -> Result<Self> {
        params.validate()?;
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
        if d == 0 {
            return Err(Error::invalid(
                "template",
                "templates with at least one value",
            ));
        }
        Ok(Online {
            params,
            d,
            mode,
            eps,
            learned_u8: Vec::new(),
            learned_f32: Vec::new(),
            ring: VecDeque::new(),
            scratch: Scratch::default(),
        })
    }

    /// Number of templates learned so far (`Slam` mode).
    pub fn n_learned(&self) -> usize {
        self.learned_u8.len().max(self.learned_f32.len()) / self.d
    }

    /// The templates learned so far (`Slam` mode), `[n_learned, d]`.
    pub fn learned(&self) -> TemplatesRef<'_> {
        match self.params.template_type {
            TemplateType::U8 => TemplatesRef::U8(&self.learned_u8),
            TemplateType::F32 => TemplatesRef::F32(&self.learned_f32),
        }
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

    /// Processes one template. `map` is the fixed map (`Localise`; ignored by `Slam`),
    /// `allowed` optionally restricts the velocities searched. Returns `None` until `L`
    /// frames have been seen, then the match of this frame (`reference_index = -1` when no
    /// trajectory fits yet).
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
        if let Some(a) = allowed {
            if a.len() != self.params.trajectories.velocities.len() {
                return Err(Error::invalid(
                    "allowed",
                    format!("{} entries", self.params.trajectories.velocities.len()),
                ));
            }
        }
        let level = SimdLevel::resolve(Some(level))?;
        let mut row = match self.mode {
            Mode::Localise => {
                let map = map.ok_or_else(|| Error::invalid("map", "a map in localise mode"))?;
                self.check(&map, "map")?;
                if map.is_empty() {
                    return Err(Error::invalid("map", "a non-empty map in localise mode"));
                }
                self.row(map, template, level, n_threads)?
            }
            Mode::Slam { r_recent } => {
                let usable = self.n_learned().saturating_sub(r_recent);
                let row = if usable == 0 {
                    Vec::new()
                } else {
                    let map = match self.params.template_type {
                        TemplateType::U8 => TemplatesRef::U8(&self.learned_u8[..usable * self.d]),
                        TemplateType::F32 => {
                            TemplatesRef::F32(&self.learned_f32[..usable * self.d])
                        }
                    };
                    self.row(map, template, level, n_threads)?
                };
                match template {
                    TemplatesRef::U8(t) => {
                        try_grow(&mut self.learned_u8, t.len(), "template")?;
                        self.learned_u8.extend_from_slice(t)
                    }
                    TemplatesRef::F32(t) => {
                        try_grow(&mut self.learned_f32, t.len(), "template")?;
                        self.learned_f32.extend_from_slice(t)
                    }
                }
                row
            }
        };
        let n_ref = row.len();
        if n_ref > 0 {
            normalise_row(&mut row, self.params.r_window, self.eps, level)?;
        }
        let l = self.params.trajectories.len();
        if self.ring.len() == l {
            self.ring.pop_front();
        }
        self.ring.push_back(row);
        // With ds_min < ds the first frames are matched along the shorter sequences they
        // have, exactly as the offline search does at the start of the query traverse.
        let seen = self.ring.len();
        let Some(traj) = self.params.trajectories.for_query(seen - 1, seen) else {
            return Ok(None);
        };
        if n_ref == 0 {
            return Ok(Some(NO_MATCH));
        }
        // Older rows of a growing map are shorter: the references they never saw are +inf.
        for r in self.ring.iter_mut() {
            r.resize(n_ref, f32::INFINITY);
        }
        let rows: Vec<&[f32]> = self.ring.iter().map(|r| r.as_slice()).collect();
        Ok(Some(search_query(
            &rows,
            n_ref,
            &traj,
            &self.params.search,
            allowed,
            level,
            &mut self.scratch,
        )))
    }

    fn row(
        &self,
        map: TemplatesRef<'_>,
        template: TemplatesRef<'_>,
        level: SimdLevel,
        n_threads: usize,
    ) -> Result<Vec<f32>> {
        let n_map = map.len() / self.d;
        let divisor = self.params.sad_divisor(self.d, n_map);
        match (map, template) {
            (TemplatesRef::U8(m), TemplatesRef::U8(t)) => {
                sad_u8(t, m, self.d, divisor, level, n_threads)
            }
            (TemplatesRef::F32(m), TemplatesRef::F32(t)) => {
                sad_f32(t, m, self.d, divisor, level, n_threads)
            }
            _ => Err(Error::invalid("template", "the map's dtype")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blocked::match_templates;
    use crate::patch::PatchMode;
    use crate::search::{Score, SearchOptions, Trajectories, Window};
    use crate::select::Criterion;
    use crate::templates::{Templates, TemplatesRef};
    use crate::testutil::noise;

    fn params() -> Params {
        Params {
            patch_size: 8,
            patch_mode: PatchMode::Paper,
            template_type: TemplateType::U8,
            sad_scale: crate::params::SadScale::PerPixel,
            r_window: 10,
            enhance: EnhanceMode::Paper { eps: 1e-6 },
            q_window: 0,
            trajectories: Trajectories::new(Window::Trailing, 6, 0.8, 1.2, 0.1, 1.0).unwrap(),
            search: SearchOptions {
                score: Score::Mean,
                exclusion_half: 5,
                floor_cell: -(10f32).sqrt(),
                criterion: Criterion::Score(-1.0),
            },
        }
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
        let mut online = Online::new(p, d, Mode::Localise).unwrap();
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
        let mut online = Online::new(params(), d, Mode::Slam { r_recent: 10 }).unwrap();
        let mut last = None;
        for j in 0..80 {
            last = online
                .step(
                    None,
                    TemplatesRef::U8(&stream[j * d..(j + 1) * d]),
                    None,
                    SimdLevel::Scalar,
                    1,
                )
                .unwrap();
        }
        assert_eq!(last.unwrap().reference_index, 19);
        assert_eq!(online.n_learned(), 80);
        let mut p = params();
        p.enhance = EnhanceMode::OpenSeqSlam;
        assert_eq!(
            Online::new(p, d, Mode::Localise).unwrap_err().name,
            "enhance"
        );
        let mut loc = Online::new(params(), d, Mode::Localise).unwrap();
        assert_eq!(
            loc.step(
                Some(TemplatesRef::U8(&[])),
                TemplatesRef::U8(&route[..d]),
                None,
                SimdLevel::Scalar,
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
                SimdLevel::Scalar,
                1
            )
            .unwrap_err()
            .name,
            "template"
        );
    }
}
