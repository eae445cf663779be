//! `--canopy auto`: the canopy's distance band found from the shifts themselves, and tracked
//! slowly along the row.
//!
//! **One frame.** Of a shift map, the valid cells with a shift of at least 2 px are counted in
//! a histogram of `ln(shift)` (bins [`BIN_WIDTH`] wide, 2 %: a relative width, so the near row
//! and the row behind are resolved alike whatever the baseline), smoothed over five bins (±4 %,
//! which also fills the gaps integer shifts leave between log bins). A *mode* is a run of bins
//! whose smoothed count reaches 10 % of the highest; a mode is *strong* when it holds at least
//! [`AutoCanopyConfig::min_share`] of the valid cells. The near row is the strong mode of the
//! **largest** shift (the nearest): the row behind and the ground come at smaller shifts, the
//! sky is spread thin, and a few stray cells (a post, bad matches) never hold a significant
//! share.
//!
//! **Shift to distance.** The mode's median shift `d` gives the centre `Z = f·b/d`; the band is
//! `Z / (1 + h) ..= Z·(1 + h)`, `h` the relative half-width: half the spread from the mode's
//! [`QUANTILE`] to its `1 − QUANTILE` quantile (relative, in `ln` shift, the same in distance),
//! widened by [`WIDEN`], clamped to
//! [`AutoCanopyConfig::min_half_width`] ..= [`AutoCanopyConfig::max_half_width`] (default
//! 8 % ..= 35 %: a wall thinner than ±8 % is still given room for a leaf's tilt, and one
//! thicker than ±35 % would reach into the space between rows). The widening is there because
//! the band must hold the nearest and farthest leaves, not 90 % of the cells, and because a
//! 16-px window and the 3×3 median average the depth of neighbouring leaves, narrowing the
//! mode: on the simulated `june` and `april` passes (640×480, 2 m/s, 15 fps) the 5–95 % spread
//! is ±9 % and ±4.5 % where the scenes' leaves span ±26 % and ±10 % (`Scene::canopy_band_m`),
//! and 2.75 brings both bands within 10 % of the truth (the tests check it).
//!
//! **Tracking.** The centre (in `ln` distance) and the half-width are smoothed exponentially
//! with a time constant of [`AutoCanopyConfig::time_constant_frames`] measurements (matched
//! frames: at constant work per frame that is also time). A measurement whose centre differs by
//! more than [`AutoCanopyConfig::max_jump`] from the tracked one is refused; only
//! [`AutoCanopyConfig::confirm_frames`] such measurements in a row that agree with each other
//! move the band there (the sprayer entering a different row, the camera remounted). Nothing is
//! given until [`AutoCanopyConfig::warm_up_frames`] consistent measurements in a row have been
//! seen (they are averaged evenly); during the warm-up a jump restarts it.
//!
//! Every buffer is allocated in [`CanopyTracker::new`]; an update allocates nothing.

use sflm_core::{CanopyThreshold, CellStatus, ShiftMap, check_range};

use crate::error::Error;

/// Width of a histogram bin in `ln(shift)`: 2 % per bin.
pub const BIN_WIDTH: f64 = 0.02;
/// Bins each side of a bin in the smoothed histogram (five bins, ±4 %).
const SMOOTH_BINS: usize = 2;
/// A mode is a run of bins whose smoothed count reaches this fraction of the highest.
const MODE_LEVEL: f64 = 0.10;
/// The mode's spread is measured between this quantile and `1 − QUANTILE`.
pub const QUANTILE: f64 = 0.05;
/// The measured half-spread is widened by this factor into the band's half-width.
pub const WIDEN: f64 = 2.75;
/// Smallest shift histogrammed, pixels: below it the relative error of an integer argmin is
/// more than 50 %.
const MIN_SHIFT_PX: f64 = 2.0;

/// How the canopy band is found and followed; [`AutoCanopyConfig::default`] gives the values
/// the tests were run with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutoCanopyConfig {
    /// Least share of the valid cells a mode must hold to be the canopy, `0 < share <= 1`.
    pub min_share: f64,
    /// Least share of the map's cells that must be valid with a shift of at least 2 px for the
    /// frame to be measured, `0 < share <= 1`.
    pub min_valid: f64,
    /// Least relative half-width of the band, `0.01 ..= max_half_width`.
    pub min_half_width: f64,
    /// Largest relative half-width of the band, `min_half_width ..= 0.9`.
    pub max_half_width: f64,
    /// Time constant of the smoothing, in measurements (`1 ..= 10000`; 1 follows each frame).
    pub time_constant_frames: f64,
    /// Largest relative change of the centre distance accepted from one measurement, `0.01 ..= 10`.
    pub max_jump: f64,
    /// Consecutive agreeing measurements beyond `max_jump` that move the band, `1 ..= 1000`.
    pub confirm_frames: usize,
    /// Consistent measurements before the first band is given, `1 ..= 1000`.
    pub warm_up_frames: usize,
    /// Largest shift histogrammed, pixels (`4 ..= 32768`); larger shifts are ignored.
    pub max_shift_px: f64,
}

impl Default for AutoCanopyConfig {
    /// A mode of 15 % of the valid cells, a frame measured when 20 % of its cells are valid,
    /// half-widths 8 % ..= 35 %, a time constant of 10 matched frames (0.7 s at 15 fps),
    /// jumps above 25 % refused unless 5 frames in a row agree, 3 frames of warm-up, shifts up
    /// to 1024 px.
    fn default() -> Self {
        Self {
            min_share: 0.15,
            min_valid: 0.2,
            min_half_width: 0.08,
            max_half_width: 0.35,
            time_constant_frames: 10.0,
            max_jump: 0.25,
            confirm_frames: 5,
            warm_up_frames: 3,
            max_shift_px: 1024.0,
        }
    }
}

impl AutoCanopyConfig {
    /// Checks every parameter against its range.
    pub fn validate(&self) -> Result<(), Error> {
        check_range("auto_min_share", self.min_share, 1e-6, 1.0)?;
        check_range("auto_min_valid", self.min_valid, 1e-6, 1.0)?;
        check_range("auto_min_half_width", self.min_half_width, 0.01, 0.9)?;
        check_range("auto_max_half_width", self.max_half_width, self.min_half_width, 0.9)?;
        check_range("auto_time_constant_frames", self.time_constant_frames, 1.0, 1e4)?;
        check_range("auto_max_jump", self.max_jump, 0.01, 10.0)?;
        check_range("auto_confirm_frames", self.confirm_frames as f64, 1.0, 1000.0)?;
        check_range("auto_warm_up_frames", self.warm_up_frames as f64, 1.0, 1000.0)?;
        check_range("auto_max_shift_px", self.max_shift_px, 4.0, 32768.0)?;
        Ok(())
    }
}

/// The near row measured on one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CanopyMeasurement {
    /// Median shift of the near row's mode, pixels.
    pub shift_px: f64,
    /// Its distance `f·b / shift_px`, metres.
    pub centre_m: f64,
    /// Relative half-width of the band, after widening and clamping.
    pub half_width: f64,
    /// Share of the valid cells in the mode, `0 ..= 1`.
    pub share: f64,
    /// Valid cells histogrammed.
    pub valid_cells: usize,
}

impl CanopyMeasurement {
    /// The band `centre / (1 + h) ..= centre·(1 + h)`.
    pub fn threshold(&self) -> CanopyThreshold {
        band(self.centre_m.ln(), self.half_width)
    }
}

fn band(ln_centre_m: f64, half_width: f64) -> CanopyThreshold {
    let centre = ln_centre_m.exp();
    CanopyThreshold {
        near_m: centre / (1.0 + half_width),
        far_m: centre * (1.0 + half_width),
    }
}

/// Where the tracker is.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Track {
    ln_centre_m: f64,
    half_width: f64,
}

/// Finds the canopy band on each frame's shifts and follows it; see the
/// [module documentation](self).
///
/// In the loop: after matching frame `k` against `k − n`, call [`CanopyTracker::update`] with
/// that shift map, the focal length and the odometer's baseline between the two frames; while
/// it returns `None` keep the configured (prior) band, and once it returns a band use it for the
/// canopy map and the [`sflm_core::SearchPlanner`] of the next frames.
#[derive(Debug, Clone)]
pub struct CanopyTracker {
    config: AutoCanopyConfig,
    /// Counts per `ln(shift)` bin, from `ln(MIN_SHIFT_PX)`.
    hist: Vec<u32>,
    /// The histogram smoothed over `2 · SMOOTH_BINS + 1` bins.
    smooth: Vec<u32>,
    /// The tracked band, once seeded.
    track: Option<Track>,
    /// Consistent measurements so far (up to the warm-up).
    agreeing: usize,
    /// Measurements refused in a row since the first of them, `pending`.
    refused: usize,
    pending: Option<Track>,
    last: Option<CanopyMeasurement>,
}

impl CanopyTracker {
    /// A tracker with its histogram allocated, or the first parameter out of range.
    pub fn new(config: AutoCanopyConfig) -> Result<Self, Error> {
        config.validate()?;
        let bins = ((config.max_shift_px.ln() - MIN_SHIFT_PX.ln()) / BIN_WIDTH).ceil() as usize + 1;
        Ok(Self {
            config,
            hist: vec![0; bins],
            smooth: vec![0; bins],
            track: None,
            agreeing: 0,
            refused: 0,
            pending: None,
            last: None,
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &AutoCanopyConfig {
        &self.config
    }

    /// The tracked band, `None` until the warm-up is over.
    pub fn current(&self) -> Option<CanopyThreshold> {
        self.confident()
            .then(|| self.track.map(|t| band(t.ln_centre_m, t.half_width)))
            .flatten()
    }

    /// The last frame's measurement, accepted or not; `None` when it had no strong mode.
    pub fn last_measurement(&self) -> Option<CanopyMeasurement> {
        self.last
    }

    /// Forgets the band (a new row, a remounted camera): the warm-up starts again.
    pub fn reset(&mut self) {
        self.track = None;
        self.agreeing = 0;
        self.refused = 0;
        self.pending = None;
        self.last = None;
    }

    fn confident(&self) -> bool {
        self.agreeing >= self.config.warm_up_frames
    }

    /// Measures the near row on `shifts`, matched over a baseline `baseline_m` by a camera of
    /// focal length `focal_px`, without changing the tracked band: `None` when too few cells
    /// are valid, no mode is strong, or `focal_px` or `baseline_m` is not a positive number.
    pub fn measure(&mut self, shifts: &ShiftMap, focal_px: f64, baseline_m: f64) -> Option<CanopyMeasurement> {
        if !(focal_px.is_finite() && focal_px > 0.0 && baseline_m.is_finite() && baseline_m > 0.0) {
            return None;
        }
        let bins = self.hist.len();
        self.hist.fill(0);
        let ln_min = MIN_SHIFT_PX.ln();
        let mut valid = 0usize;
        for (&s, &status) in shifts.shifts().iter().zip(shifts.statuses()) {
            let s = s as f64;
            if status != CellStatus::Valid || !(s >= MIN_SHIFT_PX && s <= self.config.max_shift_px) {
                continue;
            }
            let bin = ((s.ln() - ln_min) / BIN_WIDTH) as usize;
            self.hist[bin.min(bins - 1)] += 1;
            valid += 1;
        }
        if valid == 0 || (valid as f64) < self.config.min_valid * shifts.len() as f64 {
            return None;
        }
        // Five-bin box filter (shorter at the ends).
        let mut run: u32 = self.hist[..SMOOTH_BINS.min(bins)].iter().sum();
        for i in 0..bins {
            if i + SMOOTH_BINS < bins {
                run += self.hist[i + SMOOTH_BINS];
            }
            if i > SMOOTH_BINS {
                run -= self.hist[i - SMOOTH_BINS - 1];
            }
            self.smooth[i] = run;
        }
        // Modes: runs of bins whose smoothed count reaches `MODE_LEVEL` of the highest, from
        // the largest shift down; the first that holds `min_share` of the valid cells is the
        // near row.
        let need = self.config.min_share * valid as f64;
        let top = self.smooth.iter().copied().max().unwrap_or(0);
        let level = ((top as f64 * MODE_LEVEL).ceil() as u32).max(1);
        let mut i = bins;
        while i > 0 {
            i -= 1;
            if self.smooth[i] < level {
                continue;
            }
            let hi = i;
            while i > 0 && self.smooth[i - 1] >= level {
                i -= 1;
            }
            let lo = i;
            let mass: u32 = self.hist[lo..=hi].iter().sum();
            if (mass as f64) < need {
                continue;
            }
            let quantile = |q: f64| {
                let target = q * mass as f64;
                let mut acc = 0.0;
                for (j, &c) in self.hist[lo..=hi].iter().enumerate() {
                    let next = acc + c as f64;
                    if next >= target && c > 0 {
                        // Linear inside the bin.
                        let frac = (target - acc) / c as f64;
                        return ln_min + ((lo + j) as f64 + frac) * BIN_WIDTH;
                    }
                    acc = next;
                }
                ln_min + (hi + 1) as f64 * BIN_WIDTH
            };
            let (q_lo, median, q_hi) = (quantile(QUANTILE), quantile(0.5), quantile(1.0 - QUANTILE));
            let half_spread = ((q_hi - q_lo) / 2.0).exp() - 1.0;
            let half_width = (half_spread * WIDEN).clamp(self.config.min_half_width, self.config.max_half_width);
            let shift_px = median.exp();
            return Some(CanopyMeasurement {
                shift_px,
                centre_m: focal_px * baseline_m / shift_px,
                half_width,
                share: mass as f64 / valid as f64,
                valid_cells: valid,
            });
        }
        None
    }

    /// Measures `shifts` (see [`CanopyTracker::measure`]) and follows the band; returns the
    /// tracked band, `None` until the warm-up is over. A frame without a measurement leaves
    /// the band as it was.
    pub fn update(&mut self, shifts: &ShiftMap, focal_px: f64, baseline_m: f64) -> Option<CanopyThreshold> {
        let m = self.measure(shifts, focal_px, baseline_m);
        self.last = m;
        if let Some(m) = m {
            self.follow(Track {
                ln_centre_m: m.centre_m.ln(),
                half_width: m.half_width,
            });
        }
        self.current()
    }

    fn follow(&mut self, m: Track) {
        let c = self.config;
        let max_jump = (1.0 + c.max_jump).ln();
        let Some(track) = self.track.as_mut() else {
            self.track = Some(m);
            self.agreeing = 1;
            return;
        };
        if (m.ln_centre_m - track.ln_centre_m).abs() <= max_jump {
            // Before confidence, average evenly so the seed frame weighs no more than the rest;
            // then smooth with the time constant.
            let alpha = if self.agreeing < c.warm_up_frames {
                1.0 / (self.agreeing + 1) as f64
            } else {
                1.0 - (-1.0 / c.time_constant_frames).exp()
            };
            track.ln_centre_m += alpha * (m.ln_centre_m - track.ln_centre_m);
            track.half_width += alpha * (m.half_width - track.half_width);
            self.agreeing = (self.agreeing + 1).min(c.warm_up_frames.max(1));
            self.refused = 0;
            self.pending = None;
            return;
        }
        if !self.confident() {
            // During the warm-up the seed itself may be the outlier: start again from this one.
            self.track = Some(m);
            self.agreeing = 1;
            return;
        }
        // An outlier: refused, unless it continues a run of agreeing ones long enough.
        match self.pending {
            Some(p) if (m.ln_centre_m - p.ln_centre_m).abs() <= max_jump => self.refused += 1,
            _ => {
                self.pending = Some(m);
                self.refused = 1;
            }
        }
        if self.refused >= c.confirm_frames {
            self.track = Some(m);
            self.refused = 0;
            self.pending = None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use sflm_core::{
        Band, Direction, GridGeometry, LumaView, MatchConfig, Matcher, ProjectionMatcher, ProjectionParams,
        Refinements, SearchRange,
    };

    /// A `cols × rows` map with the given shifts, row-major, every cell valid unless negative.
    fn map(shifts: &[f32], cols: usize) -> ShiftMap {
        let rows = shifts.len() / cols;
        // The paper's projection grid: 16-px windows and strips every 4 px.
        let geometry = GridGeometry::regular(cols, rows, 0, (16, 16), (4, 4));
        let statuses = shifts
            .iter()
            .map(|&s| {
                if s < 0.0 {
                    CellStatus::LowTexture
                } else {
                    CellStatus::Valid
                }
            })
            .collect();
        ShiftMap::from_parts(geometry, shifts.to_vec(), vec![0.0; shifts.len()], statuses).unwrap()
    }

    /// A small deterministic generator (SplitMix64), uniform in `0 .. 1`.
    struct Mix(u64);
    impl Mix {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            (z ^ (z >> 31)) as f64 / u64::MAX as f64
        }
    }

    /// f·b = 60 px·m (f = 600 px, b = 0.1 m): a near plane spread over `near_m` ± `spread`, a
    /// far plane at 4 m (15 px), `outliers` cells at 2–3× the near shift, sky cells at random
    /// shifts 0–63, invalid cells; integer shifts as the paper profile gives.
    fn two_planes(seed: u64, near_m: f64, near_share: f64, outliers: usize) -> ShiftMap {
        let mut r = Mix(seed);
        let n = 50 * 120;
        let shifts: Vec<f32> = (0..n)
            .map(|i| {
                if i < outliers {
                    return (60.0 / near_m * (2.0 + r.next())).round() as f32;
                }
                let u = r.next();
                let z = if u < near_share {
                    near_m * (1.0 + 0.15 * (2.0 * r.next() - 1.0))
                } else if u < near_share + 0.3 {
                    4.0 * (1.0 + 0.05 * (2.0 * r.next() - 1.0))
                } else if u < near_share + 0.4 {
                    return (r.next() * 63.0).round() as f32;
                } else {
                    return -1.0;
                };
                (60.0 / z).round() as f32
            })
            .collect();
        map(&shifts, 50)
    }

    #[test]
    fn the_near_plane_is_found_over_the_far_one_the_sky_and_outliers() {
        let mut t = CanopyTracker::new(AutoCanopyConfig::default()).unwrap();
        for (seed, near_m) in [(1, 1.0), (2, 1.5), (3, 2.0)] {
            // 40 % near, 30 % far, 10 % sky, 200 cells (3 %) of outliers nearer than the wall.
            let m = t.measure(&two_planes(seed, near_m, 0.4, 200), 600.0, 0.1).unwrap();
            assert!((m.centre_m / near_m - 1.0).abs() < 0.03, "{m:?} for {near_m} m");
            assert!(m.half_width > 0.10 && m.half_width <= 0.35, "{m:?}");
            let band = m.threshold();
            assert!(band.near_m < near_m * 0.9 && band.far_m > near_m * 1.1, "{band:?}");
        }
    }

    #[test]
    fn a_weak_near_cluster_is_not_the_canopy() {
        let mut t = CanopyTracker::new(AutoCanopyConfig::default()).unwrap();
        // 4 % of the cells (9 % of the valid ones) at 1 m: a post, a few stray leaves. The far
        // plane wins.
        let m = t.measure(&two_planes(4, 1.0, 0.04, 0), 600.0, 0.1).unwrap();
        assert!((m.centre_m / 4.0 - 1.0).abs() < 0.05, "{m:?}");
    }

    #[test]
    fn too_few_valid_cells_or_a_bad_baseline_give_no_measurement() {
        let mut t = CanopyTracker::new(AutoCanopyConfig::default()).unwrap();
        assert_eq!(t.measure(&map(&[-1.0; 100], 10), 600.0, 0.1), None);
        let m = two_planes(5, 1.0, 0.4, 0);
        assert_eq!(t.measure(&m, 600.0, 0.0), None);
        assert_eq!(t.measure(&m, f64::NAN, 0.1), None);
        assert_eq!(t.update(&m, 600.0, -1.0), None);
        assert_eq!(t.measure(&ShiftMap::new(), 600.0, 0.1), None);
    }

    #[test]
    fn nothing_is_given_before_the_warm_up_and_a_single_outlier_frame_is_refused() {
        let config = AutoCanopyConfig::default();
        let mut t = CanopyTracker::new(config).unwrap();
        for seed in 0..config.warm_up_frames as u64 - 1 {
            assert_eq!(t.update(&two_planes(seed, 1.5, 0.4, 0), 600.0, 0.1), None);
        }
        let settled = t.update(&two_planes(10, 1.5, 0.4, 0), 600.0, 0.1).unwrap();
        for seed in 11..40 {
            t.update(&two_planes(seed, 1.5, 0.4, 0), 600.0, 0.1);
        }
        let before = t.current().unwrap();
        assert!((before.near_m / settled.near_m - 1.0).abs() < 0.05);
        // One frame sees a wall at 0.8 m (a post, a person): refused.
        let after = t.update(&two_planes(50, 0.8, 0.6, 0), 600.0, 0.1).unwrap();
        assert_eq!(after, before);
        assert!(t.last_measurement().unwrap().centre_m < 0.9);
        // Back to the wall: still the same band (smoothing moves it only a little).
        let back = t.update(&two_planes(51, 1.5, 0.4, 0), 600.0, 0.1).unwrap();
        assert!(
            (back.near_m / before.near_m - 1.0).abs() < 0.02,
            "{back:?} vs {before:?}"
        );
    }

    #[test]
    fn a_lasting_change_is_followed_after_the_confirmation_frames() {
        let config = AutoCanopyConfig::default();
        let mut t = CanopyTracker::new(config).unwrap();
        for seed in 0..20 {
            t.update(&two_planes(seed, 1.5, 0.4, 0), 600.0, 0.1);
        }
        for seed in 0..config.confirm_frames as u64 - 1 {
            let b = t.update(&two_planes(100 + seed, 1.0, 0.4, 0), 600.0, 0.1).unwrap();
            assert!((b.near_m * b.far_m).sqrt() > 1.45, "refused so far: {b:?}");
        }
        let moved = t.update(&two_planes(200, 1.0, 0.4, 0), 600.0, 0.1).unwrap();
        let centre = (moved.near_m * moved.far_m).sqrt();
        assert!((centre - 1.0).abs() < 0.05, "{moved:?}");
        // And reset starts over.
        t.reset();
        assert_eq!(t.current(), None);
    }

    #[test]
    fn parameters_are_checked() {
        let bad = |c: AutoCanopyConfig| CanopyTracker::new(c).unwrap_err();
        let d = AutoCanopyConfig::default();
        assert!(matches!(
            bad(AutoCanopyConfig { min_share: 0.0, ..d }),
            Error::Parameter(sflm_core::OutOfRange {
                name: "auto_min_share",
                ..
            })
        ));
        assert_eq!(
            bad(AutoCanopyConfig {
                max_half_width: 0.05,
                ..d
            })
            .to_string(),
            "invalid auto_max_half_width 0.05 (expected 0.08 ..= 0.9)"
        );
        assert!(
            CanopyTracker::new(AutoCanopyConfig {
                time_constant_frames: f64::NAN,
                ..d
            })
            .is_err()
        );
        assert!(CanopyTracker::new(AutoCanopyConfig { warm_up_frames: 0, ..d }).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Whatever the shifts, a measurement is a valid band within the half-width limits.
        #[test]
        fn any_map_gives_a_valid_band_or_none(
            shifts in proptest::collection::vec(-1.0f32..200.0, 1..400),
            baseline_m in 0.01f64..1.0,
        ) {
            let mut t = CanopyTracker::new(AutoCanopyConfig::default()).unwrap();
            let m = map(&shifts, 1);
            if let Some(b) = t.measure(&m, 500.0, baseline_m) {
                let band = b.threshold();
                prop_assert!(band.near_m > 0.0 && band.far_m > band.near_m);
                prop_assert!((0.08..=0.35).contains(&b.half_width));
                prop_assert!(b.share >= 0.15 && b.share <= 1.0);
            }
        }
    }

    /// A simulated pass: luma frames, the camera, the scene's true canopy band.
    struct Pass {
        luma: Vec<Vec<u8>>,
        width: usize,
        height: usize,
        focal_px: f64,
        direction: Direction,
        baseline_m: f64,
        true_band_m: (f64, f64),
    }

    /// `frames` frames of `preset` at 2 m/s, 15 fps, 640×480 (the controller's defaults).
    fn pass(preset: &str, frames: usize) -> Pass {
        use sflm_sim::{Frame, MotionProfile, Renderer, Scene, SimConfig, image_direction};
        let (speed, fps) = (2.0, 15.0);
        let mut sim = SimConfig::preset(preset).unwrap();
        sim.length_m = frames as f64 * speed / fps + 1.0;
        sim.camera.fps = fps;
        sim.motion = MotionProfile::Constant { speed_mps: speed };
        let k = sim.camera.intrinsics().unwrap();
        let scene = Scene::generate(&sim).unwrap();
        let mut renderer = Renderer::new(k, sim.camera.height_m);
        let mut frame = Frame::default();
        let luma = (0..frames)
            .map(|i| {
                renderer.render(&scene, i as f64 * speed / fps, &mut frame);
                let mut luma = vec![0; frame.rgb.len() / 3];
                sflm_core::rgb_to_luma(&frame.rgb, &mut luma);
                luma
            })
            .collect();
        Pass {
            luma,
            width: k.width_px,
            height: k.height_px,
            focal_px: k.focal_px,
            direction: image_direction(&k),
            baseline_m: speed / fps,
            true_band_m: scene.canopy_band_m().unwrap(),
        }
    }

    /// Tracks the band along `pass` as the controller matches: frame `k` against `k − 1` (the
    /// gap the planner picks at this speed), motion reversed, the paper's band and refinements,
    /// over every shift the band leaves room for up to 64 candidates (no prior on the canopy).
    fn track(pass: &Pass, tracker: &mut CanopyTracker, mut each: impl FnMut(usize, Option<CanopyThreshold>)) {
        let direction = pass.direction.reversed();
        let config = MatchConfig {
            search: SearchRange::new(0, 63).unwrap(),
            direction,
            band: Band {
                x0_px: None,
                width_px: 200,
            },
            refine: Refinements::paper(),
            ..MatchConfig::default()
        };
        let mut matcher = ProjectionMatcher::new(ProjectionParams::default(), config).unwrap();
        let mut shifts = ShiftMap::new();
        for k in 1..pass.luma.len() {
            let a = LumaView::new(&pass.luma[k], pass.width, pass.height).unwrap();
            let b = LumaView::new(&pass.luma[k - 1], pass.width, pass.height).unwrap();
            matcher.match_pair(&a, &b, &mut shifts).unwrap();
            let band = tracker.update(&shifts, pass.focal_px, pass.baseline_m);
            each(k, band);
        }
    }

    fn converges_on(preset: &str) {
        let pass = pass(preset, 40);
        let mut tracker = CanopyTracker::new(AutoCanopyConfig::default()).unwrap();
        let (near, far) = pass.true_band_m;
        let mut first = None;
        track(&pass, &mut tracker, |k, band| {
            if band.is_some() && first.is_none() {
                first = Some(k);
            }
        });
        // Confident after the warm-up: frames 1, 2, 3 measured.
        assert_eq!(first, Some(AutoCanopyConfig::default().warm_up_frames), "{preset}");
        let band = tracker.current().expect("confident after 40 frames");
        assert!(
            (band.near_m / near - 1.0).abs() <= 0.10 && (band.far_m / far - 1.0).abs() <= 0.10,
            "{preset}: tracked {band:?}, true {near}..{far} m"
        );
    }

    #[test]
    fn a_june_pass_converges_to_the_scenes_canopy_band() {
        converges_on("june");
    }

    #[test]
    fn an_april_pass_converges_to_the_scenes_canopy_band() {
        converges_on("april");
    }
}
