//! Camera geometry: intrinsics, baseline, distance ↔ shift, and the search plan that follows
//! the speed.
//!
//! A camera translating by `b` metres parallel to its image x axis sees a point at distance `Z`
//! (along the optical axis) shift by `d = f·b / Z` pixels, `f` the focal length in pixels. The
//! baseline between frames `k − n` and `k` is `b = v·n·Δt`.

use crate::check_range;
use crate::params::{Band, Direction, SearchRange};
use crate::{Error, MAX_CANDIDATES};

/// Pinhole intrinsics of a camera, in pixels of the image as it is matched.
///
/// A camera mounted in portrait (rotated 90°, as on the paper's bench: 480×640) has its
/// intrinsics given for the rotated image: [`Intrinsics::to_portrait`] turns landscape
/// intrinsics into those.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length in pixels.
    pub focal_px: f64,
    /// Principal point, x.
    pub cx_px: f64,
    /// Principal point, y.
    pub cy_px: f64,
    /// Image width in pixels.
    pub width_px: usize,
    /// Image height in pixels.
    pub height_px: usize,
}

impl Intrinsics {
    /// Intrinsics from a focal length and principal point.
    pub fn new(focal_px: f64, cx_px: f64, cy_px: f64, width_px: usize, height_px: usize) -> Result<Self, Error> {
        check_range("focal_px", focal_px, 1.0, 1.0e6)?;
        check_range("width_px", width_px as f64, 1.0, crate::MAX_DIMENSION_PX as f64)?;
        check_range("height_px", height_px as f64, 1.0, crate::MAX_DIMENSION_PX as f64)?;
        check_range("cx_px", cx_px, 0.0, width_px as f64)?;
        check_range("cy_px", cy_px, 0.0, height_px as f64)?;
        Ok(Self {
            focal_px,
            cx_px,
            cy_px,
            width_px,
            height_px,
        })
    }

    /// Intrinsics from the horizontal field of view, principal point at the image centre.
    pub fn from_hfov(hfov_deg: f64, width_px: usize, height_px: usize) -> Result<Self, Error> {
        check_range("hfov_deg", hfov_deg, 1.0, 179.0)?;
        let focal = width_px as f64 / 2.0 / (hfov_deg.to_radians() / 2.0).tan();
        Self::new(
            focal,
            width_px as f64 / 2.0,
            height_px as f64 / 2.0,
            width_px,
            height_px,
        )
    }

    /// The intrinsics of the same camera rotated 90° (width and height swapped).
    pub fn to_portrait(&self) -> Self {
        Self {
            focal_px: self.focal_px,
            cx_px: self.cy_px,
            cy_px: self.cx_px,
            width_px: self.height_px,
            height_px: self.width_px,
        }
    }

    /// True when the image is taller than wide.
    pub fn is_portrait(&self) -> bool {
        self.height_px > self.width_px
    }

    /// Horizontal field of view in degrees.
    pub fn hfov_deg(&self) -> f64 {
        2.0 * (self.width_px as f64 / 2.0 / self.focal_px).atan().to_degrees()
    }
}

/// Baseline in metres travelled at `speed_mps` over `interval_s`.
pub fn baseline_m(speed_mps: f64, interval_s: f64) -> f64 {
    speed_mps * interval_s
}

/// Distance `Z = f·b / d` in metres of a point that shifted `shift_px`; `None` for `d <= 0`
/// (a point at infinity, or no motion).
pub fn distance_m(focal_px: f64, baseline_m: f64, shift_px: f64) -> Option<f64> {
    (shift_px > 0.0).then(|| focal_px * baseline_m / shift_px)
}

/// Shift `d = f·b / Z` in pixels of a point at `distance_m`.
pub fn shift_px(focal_px: f64, baseline_m: f64, distance_m: f64) -> f64 {
    focal_px * baseline_m / distance_m
}

/// Chooses, frame by frame, which earlier frame to pair with and which shifts to search, from
/// the speed and the canopy's distance band.
///
/// * The canopy band `[near, far]` maps to shifts `[f·b/far, f·b/near]`, widened by `margin`
///   (a fraction of the shift) on both sides.
/// * The work per frame stays constant as the speed varies (paper §4.3): the search always holds
///   `candidates` shifts, centred on the canopy's shifts when they need fewer.
/// * At low speed the current frame is paired with frame `k − n`, the smallest `n` (up to
///   `max_gap`) for which the far edge of the canopy still shifts at least `min_shift_px`.
/// * When the band leaves too little room for the largest shift the canopy needs, the plan
///   is refused with [`Error::InsufficientOverlap`]: the frames no longer overlap enough.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchPlanner {
    /// Focal length in pixels.
    pub focal_px: f64,
    /// Nearest canopy distance, metres.
    pub canopy_near_m: f64,
    /// Farthest canopy distance, metres.
    pub canopy_far_m: f64,
    /// Widening of the canopy's shift range on each side, as a fraction (0.15 = 15 %).
    pub margin: f64,
    /// Least shift, in pixels, of the canopy's far edge before pairing with an older frame.
    pub min_shift_px: f64,
    /// Candidate shifts per search (the constant work per frame).
    pub candidates: usize,
    /// Largest frame gap `n`.
    pub max_gap: usize,
    /// Largest shift the band leaves room for in the frame (see [`SearchPlanner::room_px`]).
    pub room_px: usize,
    /// `Some(k)`: the search always reaches down to the shift of a point `k` times as far as the
    /// canopy's far edge, so that the row and the ground behind have candidates of their own
    /// and are never forced onto the canopy's shifts; the search then holds at least
    /// `candidates` shifts and more when the canopy and the background need them. `None` (the
    /// paper): `candidates` shifts centred on the canopy's.
    pub background_factor: Option<f64>,
}

/// One frame's plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchPlan {
    /// Pair frame `k` with frame `k − gap_frames`.
    pub gap_frames: usize,
    /// Baseline between the two frames, metres.
    pub baseline_m: f64,
    /// Shifts to search.
    pub search: SearchRange,
    /// Shifts of the canopy band's far and near edges, pixels.
    pub canopy_shift_px: (f64, f64),
    /// True when even `max_gap` leaves the far edge below `min_shift_px` (very slow travel).
    pub below_min_shift: bool,
    /// True when the canopy's shifts need more than `candidates` and the search was cut.
    pub truncated: bool,
}

impl SearchPlanner {
    /// Largest shift a band leaves room for in a frame `width` pixels wide: the columns on the
    /// side frame B's content comes from.
    pub fn room_px(band: &Band, width: usize, direction: Direction) -> Result<usize, Error> {
        let (x0, x1) = band.resolve(width)?;
        Ok(match direction {
            Direction::Leftward => x0,
            Direction::Rightward => width - x1,
        })
    }

    /// The plan at `speed_mps` with frames `interval_s` apart.
    pub fn plan(&self, speed_mps: f64, interval_s: f64) -> Result<SearchPlan, Error> {
        check_range("speed_mps", speed_mps, 1e-6, 100.0)?;
        check_range("frame_interval_s", interval_s, 1e-6, 10.0)?;
        check_range("canopy_near_m", self.canopy_near_m, 1e-3, self.canopy_far_m)?;
        check_range("canopy_far_m", self.canopy_far_m, self.canopy_near_m, 1e6)?;
        check_range("margin", self.margin, 0.0, 0.9)?;
        check_range("candidates", self.candidates as f64, 1.0, MAX_CANDIDATES as f64)?;
        check_range("max_gap", self.max_gap as f64, 1.0, 1000.0)?;
        let far_shift = |gap: usize| {
            shift_px(
                self.focal_px,
                baseline_m(speed_mps, interval_s * gap as f64),
                self.canopy_far_m,
            )
        };
        let gap = (1..=self.max_gap)
            .find(|&g| far_shift(g) >= self.min_shift_px)
            .unwrap_or(self.max_gap);
        let b = baseline_m(speed_mps, interval_s * gap as f64);
        let (lo, hi) = (
            shift_px(self.focal_px, b, self.canopy_far_m),
            shift_px(self.focal_px, b, self.canopy_near_m),
        );
        let mut need_lo = (lo * (1.0 - self.margin)).floor().max(0.0) as usize;
        let mut candidates = self.candidates;
        if let Some(k) = self.background_factor {
            check_range("background_factor", k, 1.0, 1e6)?;
            need_lo = need_lo.min((lo / k).floor() as usize);
        }
        let need_hi = (hi * (1.0 + self.margin)).ceil() as usize;
        if hi.ceil() as usize > self.room_px {
            return Err(Error::InsufficientOverlap {
                needed_px: hi.ceil() as usize,
                available_px: self.room_px,
            });
        }
        let need_hi = need_hi.min(self.room_px);
        let width = need_hi - need_lo + 1;
        if self.background_factor.is_some() {
            candidates = candidates.max(width.min(MAX_CANDIDATES));
        }
        let (min, max, truncated) = if width <= candidates {
            // Spend the constant budget: widen evenly, then slide inside [0, room].
            let spare = candidates - width;
            let mut min = need_lo.saturating_sub(spare / 2);
            let mut max = min + candidates - 1;
            if max > self.room_px {
                max = self.room_px;
                min = max.saturating_sub(candidates - 1);
            }
            (min, max, false)
        } else {
            let centre = (need_lo + need_hi) / 2;
            let min = centre.saturating_sub(candidates / 2);
            (min, min + candidates - 1, true)
        };
        Ok(SearchPlan {
            gap_frames: gap,
            baseline_m: b,
            search: SearchRange::new(min, max)?,
            canopy_shift_px: (lo, hi),
            below_min_shift: far_shift(gap) < self.min_shift_px,
            truncated,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planner() -> SearchPlanner {
        SearchPlanner {
            focal_px: 500.0,
            canopy_near_m: 1.0,
            canopy_far_m: 2.0,
            margin: 0.1,
            min_shift_px: 8.0,
            candidates: 64,
            max_gap: 8,
            room_px: 140,
            background_factor: None,
        }
    }

    #[test]
    fn distance_and_shift_are_inverse() {
        let b = baseline_m(2.0, 1.0 / 15.0);
        let d = shift_px(600.0, b, 1.5);
        assert!((d - 53.333333).abs() < 1e-4);
        assert!((distance_m(600.0, b, d).unwrap() - 1.5).abs() < 1e-12);
        assert_eq!(distance_m(600.0, b, 0.0), None);
    }

    #[test]
    fn hfov_round_trips_and_portrait_swaps() {
        let k = Intrinsics::from_hfov(60.0, 640, 480).unwrap();
        assert!((k.hfov_deg() - 60.0).abs() < 1e-9);
        let p = k.to_portrait();
        assert_eq!((p.width_px, p.height_px, p.cx_px, p.cy_px), (480, 640, 240.0, 320.0));
        assert!(p.is_portrait() && !k.is_portrait());
        assert!(Intrinsics::from_hfov(0.0, 640, 480).is_err());
        assert!(Intrinsics::new(500.0, 700.0, 240.0, 640, 480).is_err());
    }

    #[test]
    fn search_follows_the_speed_with_constant_work() {
        // 3 m/s at 15 fps: b = 0.2 m, canopy shifts 50..100 px, with margin 45..110.
        let p = planner().plan(3.0, 1.0 / 15.0).unwrap();
        assert_eq!(p.gap_frames, 1);
        assert!(p.truncated, "66 shifts needed, 64 allowed");
        assert_eq!(p.search.len(), 64);
        // 1.5 m/s: shifts 25..50, widened 22..55 (34), filled to 64 around it.
        let p = planner().plan(1.5, 1.0 / 15.0).unwrap();
        assert!(!p.truncated);
        assert_eq!(p.search.len(), 64);
        assert!(p.search.min_px() <= 22 && p.search.max_px() >= 55);
    }

    #[test]
    fn slow_travel_pairs_with_an_older_frame() {
        // 0.1 m/s at 15 fps: one frame gives a far-edge shift of 1.67 px; 5 frames give 8.3 px.
        let p = planner().plan(0.1, 1.0 / 15.0).unwrap();
        assert_eq!(p.gap_frames, 5);
        assert!(!p.below_min_shift);
        assert!((p.baseline_m - 0.1 * 5.0 / 15.0).abs() < 1e-12);
        let p = planner().plan(0.01, 1.0 / 15.0).unwrap();
        assert_eq!(p.gap_frames, 8);
        assert!(p.below_min_shift);
    }

    #[test]
    fn too_fast_for_the_band_is_reported() {
        let fast = SearchPlanner {
            room_px: 80,
            ..planner()
        };
        assert_eq!(
            fast.plan(3.0, 1.0 / 15.0),
            Err(Error::InsufficientOverlap {
                needed_px: 100,
                available_px: 80
            })
        );
        assert!(planner().plan(0.0, 1.0 / 15.0).is_err());
    }

    #[test]
    fn room_depends_on_the_direction() {
        let band = Band {
            x0_px: Some(100),
            width_px: 200,
        };
        assert_eq!(SearchPlanner::room_px(&band, 480, Direction::Leftward).unwrap(), 100);
        assert_eq!(SearchPlanner::room_px(&band, 480, Direction::Rightward).unwrap(), 180);
    }
}
