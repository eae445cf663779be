//! The panorama of a pass from the central bands of contiguous frames (paper §3.1, after its ref. 26).
//!
//! Each frame contributes the vertical band just before its seam column (the centre by default)
//! that the previous frame did not cover; the band's width is the displacement between the two
//! frames, measured on the images ([`PanoramaBuilder::push`]) or given, e.g. from the encoder
//! ([`PanoramaBuilder::push_displaced`]).
//!
//! * **Orientation.** The panorama is in *wall order*: its columns advance along the direction
//!   of travel. In a [`Direction::Rightward`] pass (the simulator's camera: image x runs along
//!   world −x) every frame is mirrored left–right first, so the panorama is the mirror image of
//!   what the camera sees and reads like a [`crate::WallMap`]. A [`Direction::Leftward`] pass is
//!   used as it is.
//! * **Placement.** Frame `k` sits at `D_k = Σ d_i` pixels (`D_0 = 0`): its column `x` is
//!   panorama column `X = x + D_k` (in wall order). Frame `k` paints the columns
//!   `X ∈ [X_done, ⌈c + D_k⌉)`, `c` the seam column and `X_done` the first column not yet
//!   painted; the first frame also paints everything left of its seam, the last one everything
//!   right of it. A fractional `D_k` is sampled by linear interpolation along x; integer
//!   displacements copy pixels exactly. A pixel the current frame cannot see (a displacement
//!   larger than the seam column) is taken from the previous frame if that one sees it, else left
//!   black and counted in [`Panorama::gap_columns`]. Backward motion paints nothing new.
//! * **Measured displacement.** The pair's luma (Rec. 601: `(77 R + 150 G + 29 B + 128) >> 8`)
//!   is matched by sflm-core's [`ProjectionMatcher`]; of the valid cells, the *near layer* is
//!   those whose shift is at least `(1 − near_tolerance)` times the 90th percentile of the valid
//!   shifts (the leaf wall, not the backdrop or the next row behind it), and the displacement is
//!   the median of the near layer. A pair with no valid cell reuses the previous displacement
//!   (0 for the first pair) and is counted in [`Panorama::fallback_pairs`].

use image::RgbImage;
use sflm_core::{
    Band, Direction, LumaView, MatchConfig, Matcher, ProjectionMatcher, ProjectionParams, ShiftMap, check_range,
    luma601,
};

use crate::EvalError;

/// Largest displacement between two frames accepted by [`PanoramaBuilder::push_displaced`], px.
pub const MAX_DISPLACEMENT_PX: f64 = 1e5;

/// How a pass is turned into a panorama.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanoramaParams {
    /// Image motion of the static scene as the camera travels (the simulator's: rightward).
    pub direction: Direction,
    /// Seam column in wall-order (mirrored, for a rightward pass) frame pixels; `None`: the
    /// centre, `width / 2`.
    pub seam_px: Option<usize>,
    /// Strip and window sizes of the matcher that measures the displacement.
    pub projection: ProjectionParams,
    /// Search range, band and refinements of that matcher; its `direction` is ignored (frames
    /// are matched in wall order, where content always moves leftward).
    pub matching: MatchConfig,
    /// Width of the near layer below its 90th-percentile shift, as a fraction `0 ..= 1`.
    pub near_tolerance: f64,
}

impl Default for PanoramaParams {
    /// Rightward pass, centre seam, the paper's matcher (16/4 strips and windows, 200 px band,
    /// shifts 0..63, median), near layer 15 % deep.
    fn default() -> Self {
        Self {
            direction: Direction::Rightward,
            seam_px: None,
            projection: ProjectionParams::default(),
            matching: MatchConfig {
                band: Band::default(),
                ..MatchConfig::default()
            },
            near_tolerance: 0.15,
        }
    }
}

/// A finished panorama and how it was placed.
#[derive(Debug, Clone, PartialEq)]
pub struct Panorama {
    /// The panorama, wall order (see the module docs).
    pub image: RgbImage,
    /// Position `D_k` of every frame, pixels: frame `k`'s (wall-order) column `x` is panorama
    /// column `x + D_k`.
    pub positions_px: Vec<f64>,
    /// Displacement measured for every pair `(k − 1, k)` (`None` for frame 0, for pairs placed by
    /// a given displacement, and for pairs with no valid cell).
    pub measured_px: Vec<Option<f64>>,
    /// Seam column in frame pixels.
    pub seam_px: usize,
    /// Pairs with no valid cell, placed by the previous displacement.
    pub fallback_pairs: usize,
    /// Panorama columns that no frame saw (left black).
    pub gap_columns: usize,
}

impl Panorama {
    /// Panorama column of frame `k`'s seam, `seam_px + D_k`; `None` past the last frame.
    pub fn seam_column(&self, frame: usize) -> Option<f64> {
        self.positions_px.get(frame).map(|d| self.seam_px as f64 + d)
    }
}

/// Builds a panorama frame by frame, keeping only the previous frame.
#[derive(Debug)]
pub struct PanoramaBuilder {
    params: PanoramaParams,
    matcher: ProjectionMatcher,
    map: ShiftMap,
    width: usize,
    height: usize,
    seam: usize,
    /// Previous and current frame, wall order, RGB.
    prev: Vec<u8>,
    cur: Vec<u8>,
    prev_luma: Vec<u8>,
    cur_luma: Vec<u8>,
    /// Panorama so far, column-major: `height × 3` bytes per column.
    columns: Vec<u8>,
    positions: Vec<f64>,
    measured: Vec<Option<f64>>,
    last_displacement: f64,
    fallback_pairs: usize,
    gap_columns: usize,
    shifts: Vec<f32>,
}

impl PanoramaBuilder {
    /// A builder for `params`; the matcher's sizes are checked here, the rest on the first frame.
    pub fn new(params: PanoramaParams) -> Result<Self, EvalError> {
        check_range("near_tolerance", params.near_tolerance, 0.0, 1.0)?;
        let matching = MatchConfig {
            direction: Direction::Leftward,
            ..params.matching
        };
        let matcher = ProjectionMatcher::new(params.projection, matching)
            .map_err(|source| EvalError::Core { frame: 0, source })?;
        Ok(Self {
            params,
            matcher,
            map: ShiftMap::new(),
            width: 0,
            height: 0,
            seam: 0,
            prev: Vec::new(),
            cur: Vec::new(),
            prev_luma: Vec::new(),
            cur_luma: Vec::new(),
            columns: Vec::new(),
            positions: Vec::new(),
            measured: Vec::new(),
            last_displacement: 0.0,
            fallback_pairs: 0,
            gap_columns: 0,
            shifts: Vec::new(),
        })
    }

    /// Frames pushed so far.
    pub fn frames(&self) -> usize {
        self.positions.len()
    }

    /// Adds the next frame, placed by the displacement measured between it and the previous
    /// frame; returns the displacement used, pixels.
    pub fn push(&mut self, frame: &RgbImage) -> Result<f64, EvalError> {
        self.load(frame)?;
        let k = self.positions.len();
        if k == 0 {
            self.place(0.0, None);
            return Ok(0.0);
        }
        let (w, h) = (self.width, self.height);
        let a = LumaView::new(&self.prev_luma, w, h).map_err(|source| EvalError::Core { frame: k, source })?;
        let b = LumaView::new(&self.cur_luma, w, h).map_err(|source| EvalError::Core { frame: k, source })?;
        self.matcher
            .match_pair(&a, &b, &mut self.map)
            .map_err(|source| EvalError::Core { frame: k, source })?;
        self.shifts.clear();
        self.shifts
            .extend(self.map.iter().filter(|c| c.is_valid()).map(|c| c.shift_px));
        let measured = near_layer_median(&mut self.shifts, self.params.near_tolerance);
        let d = match measured {
            Some(d) => d,
            None => {
                self.fallback_pairs += 1;
                self.last_displacement
            }
        };
        self.place(d, measured);
        Ok(d)
    }

    /// Adds the next frame, placed `displacement_px` (wall-order pixels, positive along the
    /// travel) after the previous one, e.g. the encoder's `Δx · f / Z_wall`. Ignored for the first
    /// frame; finite, at most [`MAX_DISPLACEMENT_PX`] either way. A displacement wider than the
    /// frame leaves a gap (black columns, counted in [`Panorama::gap_columns`]).
    pub fn push_displaced(&mut self, frame: &RgbImage, displacement_px: f64) -> Result<(), EvalError> {
        if !(displacement_px.is_finite() && displacement_px.abs() <= MAX_DISPLACEMENT_PX) {
            return Err(EvalError::Parameter(sflm_core::OutOfRange {
                name: "displacement_px",
                value: displacement_px,
                min: -MAX_DISPLACEMENT_PX,
                max: MAX_DISPLACEMENT_PX,
            }));
        }
        self.load(frame)?;
        let d = if self.positions.is_empty() {
            0.0
        } else {
            displacement_px
        };
        self.place(d, None);
        Ok(())
    }

    /// The panorama of the frames pushed so far; the last frame paints everything right of its
    /// seam.
    pub fn finish(mut self) -> Result<Panorama, EvalError> {
        let Some(&d) = self.positions.last() else {
            return Err(EvalError::EmptyPass);
        };
        let end = (d + self.width as f64 - 1.0).floor() as i64 + 1;
        self.paint_to(end);
        let h = self.height;
        let cols = self.columns.len() / (h * 3);
        let mut image = RgbImage::new(cols as u32, h as u32);
        let raw: &mut [u8] = &mut image;
        for x in 0..cols {
            for y in 0..h {
                let src = &self.columns[(x * h + y) * 3..(x * h + y) * 3 + 3];
                raw[(y * cols + x) * 3..(y * cols + x) * 3 + 3].copy_from_slice(src);
            }
        }
        Ok(Panorama {
            image,
            positions_px: self.positions,
            measured_px: self.measured,
            seam_px: self.seam,
            fallback_pairs: self.fallback_pairs,
            gap_columns: self.gap_columns,
        })
    }

    /// Checks the frame's size and loads it, in wall order, as the current frame.
    fn load(&mut self, frame: &RgbImage) -> Result<(), EvalError> {
        let (w, h) = (frame.width() as usize, frame.height() as usize);
        let k = self.positions.len();
        if k == 0 {
            if w == 0 || h == 0 {
                return Err(EvalError::FrameSize {
                    frame: 0,
                    width: w,
                    height: h,
                    expected_width: 1,
                    expected_height: 1,
                });
            }
            let seam = self.params.seam_px.unwrap_or(w / 2);
            if seam >= w {
                return Err(EvalError::Parameter(sflm_core::OutOfRange {
                    name: "seam_px",
                    value: seam as f64,
                    min: 0.0,
                    max: (w - 1) as f64,
                }));
            }
            // Refuse a matcher that cannot work on these frames now, not at the second frame.
            self.matcher
                .grid(w, h)
                .map_err(|source| EvalError::Core { frame: 0, source })?;
            self.matcher
                .layout(w, h)
                .map_err(|source| EvalError::Core { frame: 0, source })?;
            (self.width, self.height, self.seam) = (w, h, seam);
        } else if (w, h) != (self.width, self.height) {
            return Err(EvalError::FrameSize {
                frame: k,
                width: w,
                height: h,
                expected_width: self.width,
                expected_height: self.height,
            });
        }
        std::mem::swap(&mut self.prev, &mut self.cur);
        std::mem::swap(&mut self.prev_luma, &mut self.cur_luma);
        let mirror = self.params.direction == Direction::Rightward;
        self.cur.resize(w * h * 3, 0);
        self.cur_luma.resize(w * h, 0);
        let src = frame.as_raw();
        for y in 0..h {
            for x in 0..w {
                let sx = if mirror { w - 1 - x } else { x };
                let s = &src[(y * w + sx) * 3..(y * w + sx) * 3 + 3];
                self.cur[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(s);
                self.cur_luma[y * w + x] = luma601(s[0], s[1], s[2]);
            }
        }
        Ok(())
    }

    /// Places the current frame `d` pixels after the previous one and paints its band.
    fn place(&mut self, d: f64, measured: Option<f64>) {
        let position = self.positions.last().map_or(0.0, |p| p + d);
        self.positions.push(position);
        self.measured.push(measured);
        if self.positions.len() > 1 {
            self.last_displacement = d;
        }
        let end = (self.seam as f64 + position).ceil() as i64;
        self.paint_to(end);
    }

    /// Paints panorama columns from the first unpainted one up to `end` (excluded) from the
    /// current frame, or the previous one where the current cannot see.
    fn paint_to(&mut self, end: i64) {
        let h = self.height;
        let done = (self.columns.len() / (h * 3)) as i64;
        let n = self.positions.len();
        let cur_pos = self.positions[n - 1];
        let prev_pos = if n > 1 { Some(self.positions[n - 2]) } else { None };
        let mut column = vec![0u8; h * 3];
        for x_pano in done.max(0)..end {
            let x_pano = x_pano as f64;
            let painted = sample_column(&self.cur, self.width, h, x_pano - cur_pos, &mut column)
                || prev_pos.is_some_and(|p| sample_column(&self.prev, self.width, h, x_pano - p, &mut column));
            if !painted {
                column.fill(0);
                self.gap_columns += 1;
            }
            self.columns.extend_from_slice(&column);
        }
    }
}

/// Column `x` (fractional) of an RGB frame into `out`, linearly interpolated; false when `x`
/// lies outside `0 ..= width − 1`.
fn sample_column(frame: &[u8], width: usize, height: usize, x: f64, out: &mut [u8]) -> bool {
    if frame.is_empty() || !(x >= 0.0 && x <= (width - 1) as f64) {
        return false;
    }
    let x0 = x.floor() as usize;
    let t = (x - x0 as f64) as f32;
    for y in 0..height {
        let i = (y * width + x0) * 3;
        for c in 0..3 {
            out[y * 3 + c] = if t == 0.0 {
                frame[i + c]
            } else {
                let (a, b) = (frame[i + c] as f32, frame[i + 3 + c] as f32);
                (a + t * (b - a)).round() as u8
            };
        }
    }
    true
}

/// The median of the near layer of `shifts` (module docs); `None` when no shift is finite.
/// Drops the non-finite shifts and sorts the rest.
pub fn near_layer_median(shifts: &mut Vec<f32>, near_tolerance: f64) -> Option<f64> {
    shifts.retain(|s| s.is_finite());
    if shifts.is_empty() {
        return None;
    }
    shifts.sort_by(f32::total_cmp);
    let n = shifts.len();
    let q90 = shifts[(0.9 * (n - 1) as f64).floor() as usize] as f64;
    let floor = q90 * (1.0 - near_tolerance);
    let first = shifts.partition_point(|&s| (s as f64) < floor);
    let near = &shifts[first..];
    let m = near.len();
    Some(if m % 2 == 1 {
        near[m / 2] as f64
    } else {
        (near[m / 2 - 1] as f64 + near[m / 2] as f64) / 2.0
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;
    use sflm_core::Refinements;

    /// A long, well-textured image (deterministic hash): the pattern a pass moves over.
    fn texture(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            let v = (x.wrapping_mul(2654435761) ^ y.wrapping_mul(40503)).wrapping_mul(2246822519) >> 8;
            Rgb([(v & 0xff) as u8, (v >> 8 & 0xff) as u8, (v >> 16 & 0xff) as u8])
        })
    }

    /// A smooth pattern (second derivative well below 1 grey level per px²), textured enough to
    /// match, for fractional shifts.
    fn smooth(w: u32, h: u32) -> Vec<[f64; 3]> {
        let tau = std::f64::consts::TAU;
        (0..h)
            .flat_map(|y| {
                (0..w).map(move |x| {
                    let (x, y) = (x as f64, y as f64);
                    let a = 128.0 + 50.0 * (tau * x / 64.0 + y / 9.0).sin() + 20.0 * (tau * x / 97.0 - y / 5.0).cos();
                    let b = 120.0 + 60.0 * (tau * x / 71.0 + y / 13.0).cos();
                    [a, b, 255.0 - a]
                })
            })
            .collect()
    }

    /// Frame of `fw` columns starting at fractional column `offset` of `pattern` (linear
    /// interpolation), in wall order.
    fn crop(pattern: &[[f64; 3]], pw: usize, h: usize, fw: usize, offset: f64) -> RgbImage {
        RgbImage::from_fn(fw as u32, h as u32, |x, y| {
            let xs = x as f64 + offset;
            let x0 = xs.floor() as usize;
            let t = xs - x0 as f64;
            let p0 = pattern[y as usize * pw + x0];
            let p1 = pattern[y as usize * pw + (x0 + 1).min(pw - 1)];
            Rgb([0, 1, 2].map(|c| (p0[c] + t * (p1[c] - p0[c])).round() as u8))
        })
    }

    fn mirrored(img: &RgbImage) -> RgbImage {
        image::imageops::flip_horizontal(img)
    }

    fn params(direction: Direction, search_max: usize) -> PanoramaParams {
        PanoramaParams {
            direction,
            matching: MatchConfig {
                search: sflm_core::SearchRange::new(0, search_max).unwrap(),
                band: Band {
                    x0_px: None,
                    width_px: 48,
                },
                refine: Refinements::paper(),
                ..MatchConfig::default()
            },
            ..PanoramaParams::default()
        }
    }

    fn integer_pass(direction: Direction, k: u32) {
        let (fw, h, n) = (96u32, 40u32, 30u32);
        let pattern = texture(fw + k * (n - 1), h);
        let mut b = PanoramaBuilder::new(params(direction, 20)).unwrap();
        for i in 0..n {
            let frame = image::imageops::crop_imm(&pattern, i * k, 0, fw, h).to_image();
            let frame = if direction == Direction::Rightward {
                mirrored(&frame)
            } else {
                frame
            };
            let d = b.push(&frame).unwrap();
            assert_eq!(d, if i == 0 { 0.0 } else { k as f64 }, "frame {i}");
        }
        let p = b.finish().unwrap();
        assert_eq!((p.fallback_pairs, p.gap_columns), (0, 0));
        assert_eq!(p.image.dimensions(), pattern.dimensions());
        assert!(p.image == pattern, "panorama differs from the pattern");
        assert_eq!(p.seam_column(2), Some(48.0 + 2.0 * k as f64));
    }

    #[test]
    fn integer_pass_reproduces_the_pattern_exactly() {
        for k in [1, 5, 13] {
            integer_pass(Direction::Leftward, k);
        }
    }

    #[test]
    fn rightward_pass_is_mirrored_into_wall_order() {
        integer_pass(Direction::Rightward, 7);
    }

    /// Compares a panorama with the rounded pattern over `cols` columns; returns the worst
    /// difference in grey levels.
    fn worst(p: &RgbImage, pattern: &[[f64; 3]], pw: usize, cols: usize) -> i32 {
        let mut worst = 0;
        for (x, y, px) in p.enumerate_pixels() {
            if (x as usize) < cols {
                let want = pattern[y as usize * pw + x as usize];
                for (&got, w) in px.0.iter().zip(want) {
                    worst = worst.max((got as i32 - w.round() as i32).abs());
                }
            }
        }
        worst
    }

    /// A pass of `n` frames of `fw`×`h` cut from a [`smooth`] pattern every `step` px: the
    /// pattern, its width and the frames.
    fn fractional_pass(fw: usize, h: usize, n: usize, step: f64) -> (Vec<[f64; 3]>, usize, Vec<RgbImage>) {
        let pw = fw + (step * n as f64) as usize + 2;
        let pattern = smooth(pw as u32, h as u32);
        let frames = (0..n).map(|i| crop(&pattern, pw, h, fw, i as f64 * step)).collect();
        (pattern, pw, frames)
    }

    #[test]
    fn fractional_pass_placed_by_given_displacement_is_within_one_grey_level() {
        let (fw, n, step) = (96, 25, 2.5);
        let (pattern, pw, frames) = fractional_pass(fw, 40, n, step);
        let mut b = PanoramaBuilder::new(params(Direction::Leftward, 20)).unwrap();
        for f in &frames {
            b.push_displaced(f, step).unwrap();
        }
        let p = b.finish().unwrap();
        let cols = fw + (step * (n - 1) as f64) as usize;
        assert_eq!(p.image.width() as usize, cols);
        assert_eq!(p.positions_px[4], 10.0);
        assert!(p.measured_px.iter().all(Option::is_none));
        assert!(worst(&p.image, &pattern, pw, cols) <= 1);
    }

    #[test]
    fn fractional_pass_measured_with_subpixel_lands_near_the_pattern() {
        let (n, step) = (25, 2.5);
        let (_, _, frames) = fractional_pass(96, 48, n, step);
        let mut config = params(Direction::Leftward, 20);
        config.matching.refine.subpixel = true;
        let mut b = PanoramaBuilder::new(config).unwrap();
        for f in &frames {
            b.push(f).unwrap();
        }
        let p = b.finish().unwrap();
        for (i, m) in p.measured_px.iter().enumerate().skip(1) {
            let m = m.expect("every pair has valid cells");
            assert!((m - step).abs() < 0.3, "pair {i}: measured {m}");
        }
        let last = *p.positions_px.last().unwrap();
        assert!((last - step * (n - 1) as f64).abs() < 2.0, "drift {last}");
    }

    #[test]
    fn integer_matcher_on_a_half_pixel_pass_rounds_each_pair() {
        // The paper's integer matcher on a 2.5 px pass: each pair measures 2 or 3 px, so the
        // placement drifts by up to half a pixel per pair (here it rounds up: 57 px for 47.5).
        // Use the sub-pixel refinement, or the encoder, for panoramas of slow passes.
        let (n, step) = (20, 2.5);
        let (_, _, frames) = fractional_pass(96, 48, n, step);
        let mut b = PanoramaBuilder::new(params(Direction::Leftward, 20)).unwrap();
        for (i, f) in frames.iter().enumerate() {
            let d = b.push(f).unwrap();
            assert!(i == 0 || (2.0..=3.0).contains(&d), "pair {i}: {d}");
        }
        let p = b.finish().unwrap();
        let last = *p.positions_px.last().unwrap();
        assert!((last - step * (n - 1) as f64).abs() <= 0.5 * (n - 1) as f64);
    }

    #[test]
    fn near_layer_ignores_the_far_background() {
        // 30 cells on the wall at ~10 px, 60 on the backdrop at 4 px.
        let mut v: Vec<f32> = (0..30).map(|i| 10.0 + (i % 3) as f32 * 0.5 - 0.5).collect();
        v.extend(std::iter::repeat_n(4.0, 60));
        assert_eq!(near_layer_median(&mut v, 0.15), Some(10.0));
        assert_eq!(near_layer_median(&mut vec![], 0.15), None);
        assert_eq!(near_layer_median(&mut vec![f32::NAN], 0.15), None);
        assert_eq!(near_layer_median(&mut vec![3.0, 5.0], 1.0), Some(4.0));
    }

    #[test]
    fn flat_frames_fall_back_to_the_previous_displacement() {
        let flat = RgbImage::from_pixel(96, 40, Rgb([200, 0, 200]));
        let mut config = params(Direction::Leftward, 20);
        config.matching.refine.confidence = Some(sflm_core::Confidence::PROJECTION);
        let mut b = PanoramaBuilder::new(config).unwrap();
        b.push(&flat).unwrap();
        assert_eq!(b.push(&flat).unwrap(), 0.0);
        let p = b.finish().unwrap();
        assert_eq!(p.fallback_pairs, 1);
        assert_eq!(p.image.width(), 96);
    }

    #[test]
    fn large_displacements_use_the_previous_frame_then_leave_gaps() {
        let (fw, h) = (96u32, 40u32);
        let pattern = texture(400, h);
        let frame = |o| image::imageops::crop_imm(&pattern, o, 0, fw, h).to_image();
        // 70 px > seam 48: the previous frame still sees the columns the current one cannot.
        let mut b = PanoramaBuilder::new(params(Direction::Leftward, 20)).unwrap();
        b.push_displaced(&frame(0), 0.0).unwrap();
        b.push_displaced(&frame(70), 70.0).unwrap();
        let p = b.finish().unwrap();
        assert_eq!(p.gap_columns, 0);
        assert!(p.image == image::imageops::crop_imm(&pattern, 0, 0, 166, h).to_image());
        // 150 px > frame width 96: nobody saw columns 96..150.
        let mut b = PanoramaBuilder::new(params(Direction::Leftward, 20)).unwrap();
        b.push_displaced(&frame(0), 0.0).unwrap();
        b.push_displaced(&frame(150), 150.0).unwrap();
        let p = b.finish().unwrap();
        assert_eq!((p.gap_columns, p.image.width()), (54, 246));
        assert!(p.image.get_pixel(100, 3).0 == [0, 0, 0]);
        assert!(p.image.get_pixel(200, 3) == pattern.get_pixel(200, 3));
        let mut b = PanoramaBuilder::new(params(Direction::Leftward, 20)).unwrap();
        let e = b.push_displaced(&frame(0), f64::NAN).unwrap_err();
        assert!(
            matches!(
                e,
                EvalError::Parameter(sflm_core::OutOfRange {
                    name: "displacement_px",
                    ..
                })
            ),
            "{e}"
        );
    }

    #[test]
    fn bad_passes_are_refused() {
        let b = PanoramaBuilder::new(params(Direction::Leftward, 20)).unwrap();
        assert!(matches!(b.finish(), Err(EvalError::EmptyPass)));
        let mut b = PanoramaBuilder::new(params(Direction::Leftward, 20)).unwrap();
        b.push(&texture(96, 40)).unwrap();
        let e = b.push(&texture(90, 40)).unwrap_err();
        assert!(e.to_string().contains("frame 1 is 90x40"), "{e}");
        // The default matcher needs frames of at least 326 px: refused at the first frame.
        let mut b = PanoramaBuilder::new(PanoramaParams::default()).unwrap();
        assert!(matches!(
            b.push(&texture(96, 40)),
            Err(EvalError::Core { frame: 0, .. })
        ));
        assert!(
            PanoramaBuilder::new(PanoramaParams {
                near_tolerance: 2.0,
                ..PanoramaParams::default()
            })
            .is_err()
        );
    }
}
