//! Per-pixel depth: the shift of every pixel of frame A, searched over every candidate.
//!
//! The matchers of the controller measure one shift per cell, 16 × 16 px at a time, because a
//! sprayer needs a decision per nozzle zone within a frame's time. Offline (`sflm pair
//! --disparity`), and to compare sflm with the stereo matchers of the literature pixel for pixel,
//! a shift per pixel is wanted instead. This module is the classic local matcher that OpenCV's
//! `StereoBM` also is (Konolige 1997), with the core's selection rules:
//!
//! 1. **Prefilter.** Each frame is replaced by its horizontal gradient, a 3 × 3 x-Sobel clipped to
//!    `±prefilter_cap` and offset by `prefilter_cap` (so `0 ..= 2·cap`), borders replicated:
//!    `StereoBM`'s `PREFILTER_XSOBEL`, which makes the cost blind to a brightness offset between
//!    the frames (the Middlebury pairs have one) and weighs edges, where shifts are measured.
//! 2. **Cost.** For every candidate shift `d` of the search, the sum of absolute differences
//!    `Σ |A'(x + i, y + j) − B'(x + i ∓ d, y + j)|` over a `(2·radius_x + 1) × (2·radius_y + 1)`
//!    box; samples outside the frame repeat the nearest edge (rows above and below the frame,
//!    columns of frame B that the box reaches past its edge). Integer sums: the same on every
//!    CPU level.
//! 3. **Winner takes all**, ties to the smallest shift; then [`crate::select`]'s rules as for a
//!    cell: the texture test (the box's mean `|A' − cap|`, the clipped gradient, at least
//!    `min_texture`), the uniqueness test (the best cost below `max_uniqueness_ratio` times the
//!    best one two or more shifts away) and the sub-pixel parabola through the best cost and its
//!    neighbours.
//!
//! A pixel is measured when every candidate's match lies in frame B: under leftward motion
//! (`A(x) = B(x − d)`) the columns `max_px .. width`, under rightward motion `0 .. width −
//! max_px`. Others are not measured (`NaN`), as are the pixels the tests refuse. No left–right
//! consistency check: on the Middlebury motorcycle pair one (frame B matched back to frame A,
//! a pixel kept where the two shifts agree within 1 px) halved the wrong pixels but took the
//! valid share of the pixels with known truth from 88 % to 79 %, and 4.7 points of those within
//! 3 px of the truth with them; a depth map is wanted dense (see `docs/RESULTS.md`, "Per-pixel
//! disparity").
//!
//! The work is done a row at a time, as `StereoBM` does: per row, the column sums of every
//! candidate are moved down by one row (the row that enters added, the one that leaves
//! subtracted), the boxes slide along the row the same way, and each box's argmin is taken. So a
//! pixel costs a few vector operations per 16 or 32 candidates whatever the box. Frame B's rows
//! are stored reversed (leftward), so that the candidates of one column are adjacent in memory;
//! rightward motion is leftward motion of the mirrored frames. The kernels, by CPU level, are in
//! `kernels/` (`disparity_columns`, `disparity_boxes`, `disparity_picks`).

use crate::check_range;
use crate::error::Error;
use crate::image::LumaView;
use crate::kernels::{self, Best, DisparityGeometry};
use crate::params::{Confidence, Direction, SearchRange};
use crate::select::Selector;
use crate::shiftmap::CellStatus;
use crate::simd::CpuLevel;

/// Largest box radius: a box's cost, `(2·7 + 1)² · 2·63` at most, fits 16 bits.
const MAX_RADIUS: usize = 7;
/// Largest prefilter cap (see [`MAX_RADIUS`]).
const MAX_CAP: u16 = 63;

/// The sizes and tests of the per-pixel disparity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisparityParams {
    /// Half width of the cost's box, pixels.
    pub radius_x: usize,
    /// Half height of the cost's box, pixels.
    pub radius_y: usize,
    /// The x-Sobel prefilter's clip, grey levels: the gradient is clipped to `±cap`.
    pub prefilter_cap: u16,
    /// Sub-pixel parabola through the best cost and its neighbours.
    pub subpixel: bool,
    /// Texture and uniqueness tests (see [`Confidence`]; the texture is the box's mean clipped
    /// gradient, grey levels). `None`: every measured pixel is kept.
    pub confidence: Option<Confidence>,
}

impl Default for DisparityParams {
    /// 11 × 11 boxes, `StereoBM`'s prefilter cap of 31, sub-pixel, a texture of at least 1 grey
    /// level and a uniqueness ratio of 0.94 (the best at least 6 % below any shift two or more
    /// away). Chosen on the Middlebury motorcycle pair at full size (741 × 500, search 0..60),
    /// as shares of the pixels with known truth, within 3 px / valid / wrong among the valid:
    /// these defaults 79.8 / 87.4 / 8.8 %; 9 × 9 with a texture of 2 and a ratio of 0.9
    /// 77.7 / 84.2 / 7.7 %; 13 × 13 with 2 and 0.95 80.0 / 88.0 / 9.1 %; no tests 80.5 / 92.1 /
    /// 12.6 %. The ratio is what holds the map dense (85 % of those pixels valid or more): each
    /// 0.01 below 0.94 refuses about 0.7 % more of them, a third of which were right.
    fn default() -> Self {
        Self {
            radius_x: 5,
            radius_y: 5,
            prefilter_cap: 31,
            subpixel: true,
            confidence: Some(Confidence {
                min_texture: 1.0,
                max_uniqueness_ratio: 0.94,
            }),
        }
    }
}

impl DisparityParams {
    /// Checks the ranges: radii `0 ..= 7` and cap `1 ..= 63` (a box's cost fits 16 bits), a
    /// finite texture `0 ..= 2·cap`, a uniqueness ratio `0 ..= 1`.
    pub fn validate(&self) -> Result<(), Error> {
        check_range("disparity.radius_x", self.radius_x as f64, 0.0, MAX_RADIUS as f64)?;
        check_range("disparity.radius_y", self.radius_y as f64, 0.0, MAX_RADIUS as f64)?;
        check_range(
            "disparity.prefilter_cap",
            self.prefilter_cap as f64,
            1.0,
            MAX_CAP as f64,
        )?;
        if let Some(c) = self.confidence {
            let max_texture = 2.0 * self.prefilter_cap as f64;
            check_range("disparity.min_texture", c.min_texture as f64, 0.0, max_texture)?;
            check_range(
                "disparity.max_uniqueness_ratio",
                c.max_uniqueness_ratio as f64,
                0.0,
                1.0,
            )?;
        }
        Ok(())
    }

    fn area(&self) -> usize {
        (2 * self.radius_x + 1) * (2 * self.radius_y + 1)
    }
}

/// The per-pixel disparity with its buffers (reused from pair to pair: once warmed up on a frame
/// size and search, a pair allocates nothing).
///
/// ```
/// use sflm_core::{Direction, DisparityMatcher, DisparityParams, LumaView};
///
/// // Frame B is frame A moved 5 px to the left: A(x) = B(x - 5).
/// let (w, h) = (96, 24);
/// let texture = |x: usize, y: usize| ((x * 7919 + y * 104729) % 251) as u8;
/// let a: Vec<u8> = (0..h).flat_map(|y| (0..w).map(move |x| texture(x + 20, y))).collect();
/// let b: Vec<u8> = (0..h).flat_map(|y| (0..w).map(move |x| texture(x + 25, y))).collect();
/// let mut matcher = DisparityMatcher::new(DisparityParams::default())?;
/// matcher.compute(&LumaView::new(&a, w, h)?, &LumaView::new(&b, w, h)?, "0..15".parse()?, Direction::Leftward)?;
/// let shifts = matcher.shifts();
/// // Columns 15.. are measured (every candidate's match lies in frame B), the others not.
/// // Sub-pixel: within a tenth of a pixel of the 5 px shift.
/// assert!((shifts[12 * w + 40] - 5.0).abs() < 0.1 && shifts[12 * w + 3].is_nan());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, Default)]
pub struct DisparityMatcher {
    params: DisparityParams,
    /// The kernels' level (`None`: [`CpuLevel::detect`]).
    cpu: Option<CpuLevel>,
    /// Frame A prefiltered (mirrored when rightward), `width + 2·radius_x` per row: column `x`
    /// of the frame at `x + radius_x`, the edges repeated.
    a: Vec<u16>,
    /// Frame B prefiltered, `geometry.b_len()` per row, the candidates of each column adjacent
    /// (see [`DisparityMatcher::fill_b`]).
    b: Vec<u16>,
    /// One prefiltered row before it is laid out.
    row: Vec<u16>,
    /// 0 for a real candidate, `u16::MAX` for a padded lane.
    pad: Vec<u16>,
    /// Column sums of the current row, `columns × lanes`.
    cols: Vec<u16>,
    /// Box costs of the current row, `pixels × lanes`.
    costs: Vec<u16>,
    /// Each box's argmin.
    best: Vec<u64>,
    /// Column sums of the texture, `|A' − cap|`.
    texture_cols: Vec<u32>,
    /// The shift of every pixel, row-major; `NaN`: not measured.
    shifts: Vec<f32>,
    width: usize,
    height: usize,
}

impl DisparityMatcher {
    /// A matcher for `params` (checked).
    pub fn new(params: DisparityParams) -> Result<Self, Error> {
        params.validate()?;
        Ok(Self {
            params,
            ..Self::default()
        })
    }

    /// Runs the kernels of `cpu` (the result does not depend on it; the level is clamped to what
    /// the CPU supports).
    pub fn set_cpu(&mut self, cpu: CpuLevel) {
        self.cpu = Some(cpu);
    }

    /// The parameters.
    pub fn params(&self) -> &DisparityParams {
        &self.params
    }

    /// The shift of every pixel of frame A from the last [`DisparityMatcher::compute`], pixels,
    /// row-major (`width × height`); `NaN` where not measured or refused by a test.
    pub fn shifts(&self) -> &[f32] {
        &self.shifts
    }

    /// Width of the last pair, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height of the last pair, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The columns of frame A that a pair `width` px wide can measure over `search` in
    /// `direction`: those whose every candidate's match lies in frame B (empty when none).
    pub fn measured_columns(width: usize, search: SearchRange, direction: Direction) -> std::ops::Range<usize> {
        let max = search.max_px().min(width);
        match direction {
            Direction::Leftward => max..width,
            Direction::Rightward => 0..width - max,
        }
    }

    /// Measures the shift of every pixel of `a` to `b` over the candidates of `search` in
    /// `direction` (see [`DisparityMatcher::shifts`]).
    ///
    /// Errors when the frames differ in size, or when the largest shift leaves no column of
    /// frame A measurable (`search.max_px` at most `width − 1`).
    pub fn compute(
        &mut self,
        a: &LumaView<'_>,
        b: &LumaView<'_>,
        search: SearchRange,
        direction: Direction,
    ) -> Result<(), Error> {
        crate::image::check_same_size(a, b)?;
        let (w, h) = (a.width(), a.height());
        check_range("search.max_px", search.max_px() as f64, 0.0, (w - 1) as f64)?;
        let cpu = self.cpu.unwrap_or_else(CpuLevel::detect).clamp_to_supported();
        let p = self.params;
        let (rx, ry, cap) = (p.radius_x, p.radius_y, p.prefilter_cap);
        let (min, max) = (search.min_px(), search.max_px());
        let n = max - min + 1;
        // Columns c = max − rx ..= w − 1 + rx of the mirrored-to-leftward frame A: the boxes of
        // the measured pixels max ..= w − 1.
        let g = DisparityGeometry {
            n,
            lanes: n.div_ceil(32) * 32,
            columns: w - max + 2 * rx,
            radius_x: rx,
        };
        let mirror = direction == Direction::Rightward;
        let (a_len, b_len) = (w + 2 * rx, g.b_len());
        self.width = w;
        self.height = h;
        self.a.resize(a_len * h, 0);
        self.b.resize(b_len * h, 0);
        self.row.resize(w, 0);
        self.pad.clear();
        self.pad.extend((0..g.lanes).map(|k| if k < n { 0 } else { u16::MAX }));
        self.cols.resize(g.columns * g.lanes, 0);
        self.costs.resize(g.pixels() * g.lanes, 0);
        self.best.resize(g.pixels(), 0);
        self.texture_cols.resize(g.columns, 0);
        self.shifts.clear();
        self.shifts.resize(w * h, f32::NAN);
        for y in 0..h {
            prefilter_row(a, y, mirror, cap, &mut self.row);
            let out = &mut self.a[y * a_len..(y + 1) * a_len];
            let (left, rest) = out.split_at_mut(rx);
            let (inner, right) = rest.split_at_mut(w);
            inner.copy_from_slice(&self.row[..w]);
            left.fill(self.row[0]);
            right.fill(self.row[w - 1]);
            prefilter_row(b, y, mirror, cap, &mut self.row);
            let out = &mut self.b[y * b_len..(y + 1) * b_len];
            fill_b(&self.row, w, rx, min, out);
        }

        let selector = Selector {
            min_px: min,
            n,
            subpixel: p.subpixel,
            confidence: p.confidence,
            pixels: p.area() as f32,
        };
        let want_second = selector.needs_second();
        // Column c = max − rx + i of the mirrored frame A is at c + rx in its padded rows.
        let a0 = max;
        self.cols.fill(0);
        self.texture_cols.fill(0);
        let row_of = |y: isize| y.clamp(0, h as isize - 1) as usize;
        let cap_i = cap as i32;
        for y in 0..h as isize {
            // Rows y − ry ..= y + ry (edges repeated): all of them for the first row, then the
            // one that enters and the one that leaves.
            let rows = if y == 0 {
                -(ry as isize)..=ry as isize
            } else {
                ry as isize..=ry as isize
            };
            for dy in rows {
                let add = row_of(y + dy);
                let sub = (y > 0).then(|| row_of(y - 1 - ry as isize));
                let (a_rows, b_rows) = (&self.a, &self.b);
                let at = |r: usize| (&a_rows[r * a_len + a0..][..g.columns], &b_rows[r * b_len..][..b_len]);
                kernels::disparity_columns(cpu, &g, at(add), sub.map(at), &mut self.cols);
                let gradient = |v: u16| (v as i32 - cap_i).unsigned_abs();
                for (t, &v) in self.texture_cols.iter_mut().zip(at(add).0) {
                    *t += gradient(v);
                }
                if let Some(s) = sub {
                    for (t, &v) in self.texture_cols.iter_mut().zip(at(s).0) {
                        *t -= gradient(v);
                    }
                }
            }
            kernels::disparity_boxes(cpu, &g, &self.cols, &mut self.costs);
            kernels::disparity_picks(cpu, &g, &self.costs, &self.pad, want_second, &mut self.best);
            let out = &mut self.shifts[y as usize * w..][..w];
            let mut texture: u32 = self.texture_cols[..2 * rx + 1].iter().sum();
            for (px, &best) in self.best[..g.pixels()].iter().enumerate() {
                if px > 0 {
                    texture = texture + self.texture_cols[px + 2 * rx] - self.texture_cols[px - 1];
                }
                let (index, cost, second) = (Best::index(best), Best::cost(best), Best::second(best).flatten());
                let costs = &self.costs[px * g.lanes..][..n];
                let cell = selector.finish(costs, index, cost, second, texture);
                let x = max + px;
                out[if mirror { w - 1 - x } else { x }] = if cell.status == CellStatus::Valid {
                    cell.shift_px
                } else {
                    f32::NAN
                };
            }
        }
        Ok(())
    }
}

/// Row `y` of `view` prefiltered (mirrored when `mirror`) into `out` (`width` values): the
/// 3 × 3 x-Sobel `[−1 0 1; −2 0 2; −1 0 1]`, edges repeated, clipped to `±cap`, plus `cap`.
///
/// The mirrored row is the plain one reversed and negated about `cap` (the x-Sobel of a mirrored
/// frame is the negated x-Sobel mirrored, and the clip is symmetric), so that the loop over the
/// inner columns reads plain slices, which LLVM vectorises.
fn prefilter_row(view: &LumaView<'_>, y: usize, mirror: bool, cap: u16, out: &mut [u16]) {
    let (w, h) = (view.width(), view.height());
    let (up, mid, down) = (view.row(y.saturating_sub(1)), view.row(y), view.row((y + 1).min(h - 1)));
    let out = &mut out[..w];
    let cap_i = cap as i16;
    // The Sobel sum fits i16: at most 4 · 255.
    let sobel = |l: usize, r: usize| {
        let d = |row: &[u8]| row[r] as i16 - row[l] as i16;
        ((d(up) + 2 * d(mid) + d(down)).clamp(-cap_i, cap_i) + cap_i) as u16
    };
    if w == 1 {
        out[0] = cap;
    } else {
        out[0] = sobel(0, 1);
        out[w - 1] = sobel(w - 2, w - 1);
        let ((ul, ur), (ml, mr), (dl, dr)) = (
            (&up[..w - 2], &up[2..]),
            (&mid[..w - 2], &mid[2..]),
            (&down[..w - 2], &down[2..]),
        );
        for (i, o) in out[1..w - 1].iter_mut().enumerate() {
            let d = |l: &[u8], r: &[u8]| r[i] as i16 - l[i] as i16;
            let g = d(ul, ur) + 2 * d(ml, mr) + d(dl, dr);
            *o = (g.clamp(-cap_i, cap_i) + cap_i) as u16;
        }
    }
    if mirror {
        out.reverse();
        for v in out.iter_mut() {
            *v = 2 * cap - *v;
        }
    }
}

/// Frame B's prefiltered row laid out for the kernels: `out[t] = row[clamp(w − 1 + rx − min −
/// t)]`, so that column `c` of frame A finds candidate `k` (shift `min + k`, B's column
/// `c − min − k`) at `out[w − 1 + rx − c + k]`, the candidates of a column adjacent.
///
/// In three runs (the plain loop's clamp per value kept it scalar): the last column repeated,
/// the row reversed, the first column repeated.
fn fill_b(row: &[u16], w: usize, rx: usize, min: usize, out: &mut [u16]) {
    if w == 1 {
        out.fill(row[0]);
        return;
    }
    // `min <= w − 1`, so `top >= rx`.
    let top = w - 1 + rx - min;
    // `t < right`: `top − t >= w − 1`.
    let right = (top + 2).saturating_sub(w).min(out.len());
    let (edge, rest) = out.split_at_mut(right);
    edge.fill(row[w - 1]);
    // From column `top − right` (`w − 2` when `right > 0`) down to 0.
    let first = top - right;
    let m = (first + 1).min(rest.len());
    let (middle, left) = rest.split_at_mut(m);
    for (v, &r) in middle.iter_mut().zip(row[..=first].iter().rev()) {
        *v = r;
    }
    left.fill(row[0]);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_parameters_are_named() {
        let cases = [
            (
                DisparityParams {
                    radius_x: 8,
                    ..Default::default()
                },
                "disparity.radius_x",
            ),
            (
                DisparityParams {
                    radius_y: 9,
                    ..Default::default()
                },
                "disparity.radius_y",
            ),
            (
                DisparityParams {
                    prefilter_cap: 0,
                    ..Default::default()
                },
                "disparity.prefilter_cap",
            ),
            (
                DisparityParams {
                    prefilter_cap: 64,
                    ..Default::default()
                },
                "disparity.prefilter_cap",
            ),
            (
                DisparityParams {
                    confidence: Some(Confidence {
                        min_texture: f32::NAN,
                        max_uniqueness_ratio: 0.9,
                    }),
                    ..Default::default()
                },
                "disparity.min_texture",
            ),
            (
                DisparityParams {
                    confidence: Some(Confidence {
                        min_texture: 1.0,
                        max_uniqueness_ratio: 1.5,
                    }),
                    ..Default::default()
                },
                "disparity.max_uniqueness_ratio",
            ),
        ];
        for (params, name) in cases {
            let e = DisparityMatcher::new(params).unwrap_err().to_string();
            assert!(e.contains(name) && e.contains("expected"), "{e}");
        }
    }

    #[test]
    fn a_search_wider_than_the_frame_is_refused() {
        let px = vec![0u8; 16 * 4];
        let v = LumaView::new(&px, 16, 4).unwrap();
        let mut m = DisparityMatcher::new(DisparityParams::default()).unwrap();
        let e = m
            .compute(&v, &v, SearchRange::new(0, 16).unwrap(), Direction::Leftward)
            .unwrap_err();
        assert_eq!(e.to_string(), "invalid search.max_px 16 (expected 0 ..= 15)");
        assert!(
            m.compute(&v, &v, SearchRange::new(0, 15).unwrap(), Direction::Leftward)
                .is_ok()
        );
        let other = vec![0u8; 15 * 4];
        let o = LumaView::new(&other, 15, 4).unwrap();
        assert!(matches!(
            m.compute(&v, &o, SearchRange::new(0, 3).unwrap(), Direction::Leftward),
            Err(Error::SizeMismatch { .. })
        ));
    }
}
