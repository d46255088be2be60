//! Lateral shifts: templates compared under small horizontal shifts of the frame, the
//! minimum per cell (see `docs/algorithm.md`, section 2c).
//!
//! A template is a grid of `rows x cols` cells of `unit` values (a patch template: pixels,
//! `unit = 1`; a HOG template: blocks, `unit = block^2 bins`). With shifts the front end
//! lays it out **column-major** (grid column outermost), so the overlap of a reference and
//! a query shifted by whole columns is one contiguous range of each template, and the SAD
//! kernels run unchanged on those ranges ([`crate::sad::Overlap`]).

use crate::error::{Error, Result};
use crate::sad::{sad_templates_into, Overlap};
use crate::simd::SimdLevel;
use crate::templates::TemplatesRef;

/// A template's grid: `rows x cols` cells of `unit` consecutive values, `px` frame pixels
/// per grid column, shifted by `step` grid columns at a time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Grid {
    /// Cell rows.
    pub rows: usize,
    /// Cell columns (the shifted axis).
    pub cols: usize,
    /// Values per cell.
    pub unit: usize,
    /// Grid columns per shift step (a patch's width in pixel columns; one HOG block column).
    pub step: usize,
    /// Frame pixels per shift step.
    pub step_px: usize,
}

impl Grid {
    /// Values per template.
    pub fn len(&self) -> usize {
        self.rows * self.cols * self.unit
    }

    /// Always false for a grid of a valid front end.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Values per grid column.
    pub fn col_len(&self) -> usize {
        self.rows * self.unit
    }
}

/// The shifts searched for one front end: `-steps ..= steps` steps of its grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shifts {
    /// The template grid.
    pub grid: Grid,
    /// Steps each way (`max_shift / step_px`).
    pub steps: usize,
    /// A shift of `s` steps multiplies its overlap's mean difference by
    /// `1 + penalty |s|` (`Params::shift_penalty`): a shift must pay for itself.
    pub penalty: f64,
    /// `Some(s)`: only the shift of `s` steps is compared (`Params::shift_step`).
    pub only: Option<isize>,
}

impl Shifts {
    /// The shifts of `max_shift` pixels on `grid` with `penalty` (an error naming
    /// `max_shift` when no column would overlap, `shift_penalty` when it is not finite
    /// and >= 0).
    pub fn new(grid: Grid, max_shift: usize, penalty: f64) -> Result<Self> {
        if !(penalty.is_finite() && penalty >= 0.0) {
            return Err(Error::invalid(
                "shift_penalty",
                format!("a finite number >= 0, got {penalty}"),
            ));
        }
        let steps = max_shift / grid.step_px.max(1);
        if steps * grid.step >= grid.cols {
            // At most (cols - 1) / step steps leave a column to compare.
            let most = (grid.cols.saturating_sub(1) / grid.step.max(1) + 1) * grid.step_px;
            return Err(Error::invalid(
                "max_shift",
                format!(
                    "less than {most} px for these templates (steps of {} px that leave a \
                     column of the {}-column grid to compare), got {max_shift}",
                    grid.step_px, grid.cols
                ),
            ));
        }
        Ok(Shifts {
            grid,
            steps,
            penalty,
            only: None,
        })
    }

    /// These shifts restricted to the one of `s` steps, clamped to `-steps ..= steps` (a
    /// front end with fewer steps than asked compares its largest of that sign).
    pub fn only(self, s: isize) -> Shifts {
        let k = self.steps as isize;
        Shifts {
            only: Some(s.clamp(-k, k)),
            ..self
        }
    }

    /// The shifts in the order they are tried (`0, -1, 1, -2, 2, ...` steps; the first of
    /// equal differences is kept), each as its signed steps and its overlap: query grid
    /// column `x` against reference column `x + s step`.
    pub fn overlaps(&self) -> impl Iterator<Item = (isize, Overlap)> + '_ {
        let (g, only) = (self.grid, self.only);
        (0..=2 * self.steps).filter_map(move |i| {
            let s = if i % 2 == 1 {
                -((i as isize + 1) / 2)
            } else {
                i as isize / 2
            };
            if only.is_some_and(|o| o != s) {
                return None;
            }
            let c = s.unsigned_abs() * g.step;
            let off = c * g.col_len();
            let len = (g.cols - c) * g.col_len();
            let (row_offset, col_offset) = if s >= 0 { (0, off) } else { (off, 0) };
            // Rows are queries, columns references (the pipeline's query-major layout).
            Some((
                s,
                Overlap {
                    row_offset,
                    col_offset,
                    len,
                },
            ))
        })
    }

    /// The factor of a shift of `s` steps' mean difference, `1 + penalty |s|`.
    pub fn factor(&self, s: isize) -> f64 {
        1.0 + self.penalty * s.unsigned_abs() as f64
    }

    /// Pixels of a shift of `s` steps.
    pub fn pixels(&self, s: isize) -> isize {
        s * self.grid.step_px as isize
    }
}

/// Each overlap of `shifts` with its divisor, in the order they are tried: the per-pixel
/// divisor of its length (`params::per_value_divisor`), over the shift's penalty factor
/// (none for the unshifted overlap: its divisor is the plain SAD's).
fn with_divisors(shifts: &Shifts, unit: f32) -> Vec<(Overlap, f32)> {
    shifts
        .overlaps()
        .map(|(s, o)| {
            let plain = crate::params::per_value_divisor(unit, o.len);
            match s {
                0 => (o, plain),
                _ => (o, (plain as f64 / shifts.factor(s)) as f32),
            }
        })
        .collect()
}

/// The shifted differences of `rows` (queries) against `cols` (references), both
/// column-major templates of `shifts.grid`, query-major into `out`: per cell the lowest
/// over the shifts of the SAD of the overlap divided by `unit` times its length (the mean
/// difference per value, in the units of `Params::sad_divisor`) times the shift's penalty
/// factor, the first tried on ties.
pub fn sad_into(
    rows: TemplatesRef<'_>,
    cols: TemplatesRef<'_>,
    shifts: &Shifts,
    unit: f32,
    level: SimdLevel,
    n_threads: usize,
    out: &mut [f32],
) -> Result<()> {
    let overlaps = with_divisors(shifts, unit);
    sad_templates_into(
        rows,
        cols,
        shifts.grid.len(),
        &overlaps,
        level,
        n_threads,
        out,
    )
}

/// The shift, in pixels, of the lowest difference of each pair `(query q, reference r)`
/// of `pairs` (indices into `rows` and `cols`), the first tried on ties: the shift that
/// [`sad_into`] chose for that cell.
pub fn best_shifts(
    rows: TemplatesRef<'_>,
    cols: TemplatesRef<'_>,
    shifts: &Shifts,
    unit: f32,
    pairs: &[(usize, usize)],
    level: SimdLevel,
) -> Result<Vec<isize>> {
    let d = shifts.grid.len();
    fn one<'a>(t: TemplatesRef<'a>, d: usize, i: usize) -> Result<TemplatesRef<'a>> {
        let range = i.checked_mul(d).and_then(|a| Some(a..a.checked_add(d)?));
        let bad = || Error::invalid("pairs", format!("indices of the templates held, got {i}"));
        let range = range.ok_or_else(bad)?;
        match t {
            TemplatesRef::U8(v) if range.end <= v.len() => Ok(TemplatesRef::U8(&v[range])),
            TemplatesRef::F32(v) if range.end <= v.len() => Ok(TemplatesRef::F32(&v[range])),
            _ => Err(bad()),
        }
    }
    let overlaps = with_divisors(shifts, unit);
    let steps: Vec<isize> = shifts.overlaps().map(|(s, _)| s).collect();
    let mut out = Vec::with_capacity(pairs.len());
    for &(q, r) in pairs {
        let (a, b) = (one(rows, d, q)?, one(cols, d, r)?);
        let (mut best, mut at) = (f32::INFINITY, 0isize);
        for (&o, &s) in overlaps.iter().zip(&steps) {
            let mut v = [0f32];
            sad_templates_into(a, b, d, &[o], level, 1, &mut v)?;
            if v[0] < best {
                (best, at) = (v[0], s);
            }
        }
        out.push(shifts.pixels(at));
    }
    Ok(out)
}

/// Appends templates `[n, grid.len()]` to `out`, each from row-major grid order (row,
/// column, value) to the column-major order (column, row, value) that shifts need (`out`
/// has room for them: the caller reserved it fallibly).
pub fn append_columns<T: Copy>(out: &mut Vec<T>, templates: &[T], grid: Grid) {
    let (d, u) = (grid.len(), grid.unit);
    for t in templates.chunks_exact(d) {
        for c in 0..grid.cols {
            for r in 0..grid.rows {
                out.extend_from_slice(&t[(r * grid.cols + c) * u..][..u]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::noise;

    fn grid(rows: usize, cols: usize, unit: usize, step: usize) -> Grid {
        Grid {
            rows,
            cols,
            unit,
            step,
            step_px: 8,
        }
    }

    #[test]
    fn overlaps_in_order() {
        let s = Shifts::new(grid(2, 5, 3, 1), 16, 0.0).unwrap();
        let got: Vec<(isize, Overlap)> = s.overlaps().collect();
        let col = 6;
        let want = [
            (0, 0, 0, 5 * col),
            (-1, col, 0, 4 * col),
            (1, 0, col, 4 * col),
            (-2, 2 * col, 0, 3 * col),
            (2, 0, 2 * col, 3 * col),
        ];
        for ((s, o), (ws, r, c, l)) in got.iter().zip(want) {
            assert_eq!((*s, o.row_offset, o.col_offset, o.len), (ws, r, c, l));
        }
        assert_eq!(got.len(), 5);
    }

    #[test]
    fn too_wide_a_shift_is_an_error() {
        assert!(Shifts::new(grid(2, 3, 1, 1), 16, 0.0).is_ok());
        let e = Shifts::new(grid(2, 3, 1, 1), 24, 0.0).unwrap_err();
        assert_eq!(e.name, "max_shift");
    }

    /// The shifted SAD of every instruction set against a naive loop: grids whose overlaps
    /// run past the vector blocks with odd remainders, more than one tile of queries and
    /// references, uint8 and float32.
    #[test]
    fn every_level_matches_the_naive_minimum() {
        for (rows, cols, unit, step) in [(3, 7, 36, 1), (32, 13, 1, 4), (5, 9, 3, 2)] {
            let g = Grid {
                rows,
                cols,
                unit,
                step,
                step_px: 8,
            };
            let d = g.len();
            let (nq, nr) = (9, 13);
            let q = noise(nq * d, 1 + d as u64);
            let r = noise(nr * d, 2 + d as u64);
            let qf: Vec<f32> = q.iter().map(|&v| v as f32 / 7.0).collect();
            let rf: Vec<f32> = r.iter().map(|&v| v as f32 / 7.0).collect();
            let shifts = Shifts::new(g, 8 * ((cols - 1) / step), 0.0).unwrap();
            let naive = |a: &[u8], b: &[u8]| -> f32 {
                let mut best = f32::INFINITY;
                for (s, o) in shifts.overlaps() {
                    let c = s.unsigned_abs() * step * rows * unit;
                    let len = d - c;
                    assert_eq!(o.len, len);
                    let (qa, rb) = if s >= 0 {
                        (&a[..len], &b[c..])
                    } else {
                        (&a[c..], &b[..len])
                    };
                    let sum: u64 = qa.iter().zip(rb).map(|(x, y)| x.abs_diff(*y) as u64).sum();
                    best = best.min((sum as f64 / (16.0 * len as f32) as f64) as f32);
                }
                best
            };
            let mut want = vec![0f32; nq * nr];
            for i in 0..nq {
                for j in 0..nr {
                    want[i * nr + j] = naive(&q[i * d..][..d], &r[j * d..][..d]);
                }
            }
            let mut scalar_f32 = vec![0f32; nq * nr];
            for level in SimdLevel::available() {
                let mut got = vec![0f32; nq * nr];
                let (tq, tr) = (TemplatesRef::U8(&q), TemplatesRef::U8(&r));
                sad_into(tq, tr, &shifts, 16.0, level, 2, &mut got).unwrap();
                assert_eq!(got, want, "{level:?} {rows}x{cols}x{unit}");
                let mut gf = vec![0f32; nq * nr];
                let (tq, tr) = (TemplatesRef::F32(&qf), TemplatesRef::F32(&rf));
                sad_into(tq, tr, &shifts, 1.0, level, 1, &mut gf).unwrap();
                if level == SimdLevel::SCALAR {
                    scalar_f32 = gf;
                } else {
                    assert_eq!(gf, scalar_f32, "{level:?} float32");
                }
            }
            // The chosen shift of a pair is the one whose overlap gave the cell.
            let pairs: Vec<(usize, usize)> = (0..nq).map(|i| (i, (3 * i) % nr)).collect();
            let got = best_shifts(
                TemplatesRef::U8(&q),
                TemplatesRef::U8(&r),
                &shifts,
                16.0,
                &pairs,
                SimdLevel::best(),
            )
            .unwrap();
            for (&(i, j), &px) in pairs.iter().zip(&got) {
                let o = shifts
                    .overlaps()
                    .find(|(s, _)| shifts.pixels(*s) == px)
                    .unwrap()
                    .1;
                let mut v = [0f32];
                sad_templates_into(
                    TemplatesRef::U8(&q[i * d..][..d]),
                    TemplatesRef::U8(&r[j * d..][..d]),
                    d,
                    &[(o, 16.0 * o.len as f32)],
                    SimdLevel::SCALAR,
                    1,
                    &mut v,
                )
                .unwrap();
                assert_eq!(v[0], want[i * nr + j]);
            }
        }
    }

    #[test]
    fn columns_outermost() {
        // 2 rows x 3 columns of 2 values: (r, c, k) -> value 10 (r * 3 + c) + k.
        let t: Vec<u8> = (0..2)
            .flat_map(|r| (0..3).flat_map(move |c| (0..2).map(move |k| 10 * (r * 3 + c) + k)))
            .collect();
        let mut got = Vec::new();
        append_columns(&mut got, &t, grid(2, 3, 2, 1));
        assert_eq!(got, [0, 1, 30, 31, 10, 11, 40, 41, 20, 21, 50, 51]);
    }
}
