//! Match selection: best anchor, second best outside the exclusion window, uniqueness
//! ratio and the match decision (see `docs/algorithm.md`, section 5).

/// How a query's best sequence is accepted as a match.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Criterion {
    /// Accept when `score < threshold` (the paper's `s_m`).
    Score(f32),
    /// Accept when `ratio <= threshold` (OpenSeqSLAM's demo drops `ratio > thresh`).
    Ratio(f32),
}

/// The selection for one query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Selection {
    /// Anchor reference of the best trajectory (0-based).
    pub anchor: usize,
    /// Its score.
    pub score: f32,
    /// `(score - floor) / (second - floor)`; 0 when no other anchor is valid, 1 when both
    /// are at the floor.
    pub ratio: f32,
}

/// Picks the best anchor of `best` (first on ties) and its uniqueness ratio against the best
/// anchor farther than `exclusion_half` from it. `None` when no anchor is finite.
pub fn select(best: &[f32], exclusion_half: usize, floor: f32) -> Option<Selection> {
    let (mut anchor, mut score) = (0, f32::INFINITY);
    for (a, &s) in best.iter().enumerate() {
        if s < score {
            (anchor, score) = (a, s);
        }
    }
    if !score.is_finite() {
        return None;
    }
    let lo = anchor.saturating_sub(exclusion_half);
    let hi = anchor
        .saturating_add(exclusion_half)
        .saturating_add(1)
        .min(best.len());
    let second = best[..lo]
        .iter()
        .chain(&best[hi..])
        .copied()
        .fold(f32::INFINITY, f32::min);
    let ratio = if !second.is_finite() {
        0.0
    } else if second as f64 == floor as f64 {
        // Best and second best both at the floor: as ambiguous as it gets.
        1.0
    } else {
        ((score as f64 - floor as f64) / (second as f64 - floor as f64)) as f32
    };
    Some(Selection {
        anchor,
        score,
        ratio,
    })
}

impl Criterion {
    /// Whether a query with this `score` and `ratio` is a match.
    pub fn accepts(self, score: f32, ratio: f32) -> bool {
        match self {
            Criterion::Score(t) => score < t,
            Criterion::Ratio(t) => ratio <= t,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratio_excludes_the_neighbourhood() {
        let best = [5.0, 1.0, 1.5, 4.0, 4.0, 2.0];
        let s = select(&best, 2, 0.0).unwrap();
        assert_eq!((s.anchor, s.score), (1, 1.0));
        assert_eq!(s.ratio, 0.5);
        let only = select(&[f32::INFINITY, 3.0], 5, 0.0).unwrap();
        assert_eq!((only.anchor, only.ratio), (1, 0.0));
        assert!(select(&[f32::INFINITY; 3], 1, 0.0).is_none());
    }
}
