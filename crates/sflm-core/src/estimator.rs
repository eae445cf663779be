//! A pair of frames to a canopy map, the way a [`SflmProfile`] says: the projection matcher's
//! cells, the distance band, the per-pixel decision, the green mask.
//!
//! Everything that turns pairs into canopy (the controller, the comparison bench, `sflm pair
//! --mask`) goes through [`CanopyEstimator`], so they all act on the same map.

use crate::Matcher;
use crate::canopy::{CanopyMap, CanopyThreshold};
use crate::error::Error;
use crate::geometry::SearchPlanner;
use crate::image::LumaView;
use crate::params::{Direction, MatchConfig, SearchRange};
use crate::pixel::{PixelLabel, PixelRefiner};
use crate::profile::SflmProfile;
use crate::projection::ProjectionMatcher;
use crate::shiftmap::{GridGeometry, ShiftMap};

/// The matcher, the per-pixel refiner and the maps of one stream of pairs (buffers reused).
#[derive(Debug, Clone)]
pub struct CanopyEstimator {
    profile: SflmProfile,
    matcher: ProjectionMatcher,
    refiner: Option<PixelRefiner>,
    shifts: ShiftMap,
    canopy: CanopyMap,
    green: Vec<bool>,
    /// Frame B moved and scaled onto frame A's rows and exposure (with `stabilise_px`).
    stable_b: Vec<u8>,
    /// The frame on A's other side, aligned the same way.
    stable_o: Vec<u8>,
    profile_a: Vec<u32>,
    profile_b: Vec<u32>,
    /// The last pair's vertical offset (rows of B per row of A) and gain in 1/64.
    correction: (i32, u32),
}

impl CanopyEstimator {
    /// An estimator for `profile`, matching frame A against frame B whose content moved in
    /// `direction`.
    pub fn new(profile: SflmProfile, direction: Direction) -> Result<Self, Error> {
        let config = MatchConfig {
            // Each pair gives its own search; this one fits any frame (for `grid`).
            search: SearchRange::new(0, 0)?,
            direction,
            band: profile.band(),
            refine: profile.refine,
            ..MatchConfig::default()
        };
        let matcher = ProjectionMatcher::new(profile.projection, config)?;
        let refiner = profile.pixel.map(PixelRefiner::new).transpose()?;
        if let Some(g) = &profile.green {
            g.validate()?;
        }
        Ok(Self {
            profile,
            matcher,
            refiner,
            shifts: ShiftMap::new(),
            canopy: CanopyMap::new(),
            green: Vec::new(),
            stable_b: Vec::new(),
            stable_o: Vec::new(),
            profile_a: Vec::new(),
            profile_b: Vec::new(),
            correction: (0, 64),
        })
    }

    /// The profile.
    pub fn profile(&self) -> &SflmProfile {
        &self.profile
    }

    /// The grid of cells on `width × height` frames.
    pub fn grid(&self, width: usize, height: usize) -> Result<GridGeometry, Error> {
        self.matcher.grid(width, height)
    }

    /// The largest shift the band leaves room for in frames `width` pixels wide.
    pub fn room_px(&self, width: usize) -> Result<usize, Error> {
        SearchPlanner::room_px(&self.profile.band(), width, self.matcher.config().direction)
    }

    /// The profile's planner for a camera of focal length `focal_px` and the canopy band
    /// `canopy`, on frames `width` pixels wide.
    pub fn planner(&self, focal_px: f64, canopy: CanopyThreshold, width: usize) -> Result<SearchPlanner, Error> {
        Ok(self.profile.planner(focal_px, canopy, self.room_px(width)?))
    }

    /// Matches the cells of `a` against `b` over `search` (the shift map, [`Self::shifts`]).
    ///
    /// With [`SflmProfile::stabilise_px`], frame B is first moved by the vertical offset and
    /// scaled by the gain that best align its row profile with A's over the band (a bounce or
    /// pitch of the mount, an exposure change), and [`Self::classify`] reads that frame B.
    pub fn match_pair(&mut self, a: &LumaView<'_>, b: &LumaView<'_>, search: SearchRange) -> Result<&ShiftMap, Error> {
        self.matcher.set_search(search);
        crate::image::check_same_size(a, b)?;
        if let Some(max_dy) = self.profile.stabilise_px {
            let band = self.matcher.config().band.resolve(a.width())?;
            self.correction = stabilise(
                a,
                b,
                band,
                max_dy,
                &mut self.profile_a,
                &mut self.profile_b,
                &mut self.stable_b,
            );
            let b = LumaView::new(&self.stable_b, a.width(), a.height())?;
            self.matcher.match_pair(a, &b, &mut self.shifts)?;
        } else {
            self.matcher.match_pair(a, b, &mut self.shifts)?;
        }
        Ok(&self.shifts)
    }

    /// The vertical offset (frame B's row `y + dy` shows what frame A's row `y` shows) and the
    /// gain (in 1/64) applied to frame B of the last pair; `(0, 64)` without stabilisation.
    pub fn correction(&self) -> (i32, u32) {
        self.correction
    }

    /// The canopy map of the last matched pair (`a`, `b` again) for the canopy band
    /// `threshold` at a baseline `baseline_m`: the cells in the band, refined pixel by pixel
    /// when the profile says so, then AND-ed with the green mask of `rgb` (frame A's packed RGB,
    /// needed only with a green mask). `other`, when given, is a frame on A's other side
    /// (content moving the other way) and its baseline to A: the per-pixel decision then takes,
    /// for each hypothesis, the better of the two pairs, so background a leaf hides in B is seen.
    pub fn classify(
        &mut self,
        a: &LumaView<'_>,
        b: &LumaView<'_>,
        focal_px: f64,
        baseline_m: f64,
        threshold: CanopyThreshold,
        rgb: Option<&[u8]>,
        other: Option<(&LumaView<'_>, f64)>,
    ) -> Result<&CanopyMap, Error> {
        self.canopy
            .update(&self.shifts, focal_px, baseline_m, threshold, self.profile.policy);
        let green = match (&self.profile.green, rgb) {
            (Some(mask), Some(rgb)) => Some((mask, rgb)),
            (Some(_), None) => {
                return Err(Error::BufferTooSmall {
                    len: 0,
                    needed: a.width() * a.height() * 3,
                    width: a.width(),
                    height: a.height(),
                    stride: a.width() * 3,
                });
            }
            (None, _) => None,
        };
        let b = if self.profile.stabilise_px.is_some() {
            &LumaView::new(&self.stable_b, a.width(), a.height())?
        } else {
            b
        };
        if let Some(r) = &mut self.refiner {
            // Depth and colour pixel by pixel; the cells follow their pixels.
            let config = self.matcher.config();
            let band = config.band.resolve(a.width())?;
            let canopy_px = threshold.shift_band_px(focal_px, baseline_m);
            let other = match (other, self.profile.stabilise_px) {
                (Some((o, baseline)), Some(max_dy)) => {
                    stabilise(
                        a,
                        o,
                        band,
                        max_dy,
                        &mut self.profile_a,
                        &mut self.profile_b,
                        &mut self.stable_o,
                    );
                    Some((LumaView::new(&self.stable_o, a.width(), a.height())?, baseline))
                }
                (Some((o, baseline)), None) => Some((*o, baseline)),
                (None, _) => None,
            };
            let other = other.map(|(o, baseline)| (o, threshold.shift_band_px(focal_px, baseline)));
            r.refine(
                a,
                b,
                config.direction,
                band,
                config.search,
                canopy_px,
                other.as_ref().map(|(o, c)| (o, *c)),
                green,
                &mut self.canopy,
            )?;
        } else if let Some((mask, rgb)) = green {
            mask.cells(rgb, a.width(), a.height(), self.canopy.geometry(), &mut self.green)?;
            self.canopy.apply_green(&self.green);
        }
        Ok(&self.canopy)
    }

    /// The shift map of the last pair.
    pub fn shifts(&self) -> &ShiftMap {
        &self.shifts
    }

    /// The canopy map of the last pair.
    pub fn canopy(&self) -> &CanopyMap {
        &self.canopy
    }

    /// The per-pixel labels of the last pair over the band (see [`PixelRefiner::labels`]), when
    /// the profile decides pixels.
    pub fn labels(&self) -> Option<(&[PixelLabel], usize, usize, usize)> {
        self.refiner.as_ref().map(|r| r.labels())
    }
}

/// Fills `out` with frame B aligned on A: the offset `dy` in `−max_dy ..= max_dy` and
/// the gain that minimise the difference of the band's row means (integers throughout).
#[allow(clippy::too_many_arguments)]
fn stabilise(
    a: &LumaView<'_>,
    b: &LumaView<'_>,
    (x0, x1): (usize, usize),
    max_dy: usize,
    profile_a: &mut Vec<u32>,
    profile_b: &mut Vec<u32>,
    out: &mut Vec<u8>,
) -> (i32, u32) {
    let (w, h) = (a.width(), a.height());
    let row_sums = |v: &LumaView<'_>, out: &mut Vec<u32>| {
        out.clear();
        out.extend((0..h).map(|y| v.row(y)[x0..x1].iter().map(|&p| p as u32).sum::<u32>()));
    };
    row_sums(a, profile_a);
    row_sums(b, profile_b);
    let max_dy = max_dy.min(h / 4) as i32;
    let (pa, pb) = (&*profile_a, &*profile_b);
    // Rows of A that every offset can compare.
    let (y0, y1) = (max_dy as usize, h - max_dy as usize);
    let mut best = (u64::MAX, 0i32, 64u32);
    for dy in -max_dy..=max_dy {
        let at = |y: usize| pb[(y as i32 + dy) as usize] as u64;
        let (sa, sb): (u64, u64) = (y0..y1).fold((0, 0), |(sa, sb), y| (sa + pa[y] as u64, sb + at(y)));
        // Gain in 1/64, within ±25 %.
        let gain = if sb == 0 {
            64
        } else {
            ((64 * sa + sb / 2) / sb).clamp(48, 80)
        };
        let cost: u64 = (y0..y1).map(|y| (64 * pa[y] as u64).abs_diff(gain * at(y))).sum();
        // Ties to the smallest |dy|, then to 0 before positive.
        if cost < best.0 || (cost == best.0 && dy.abs() < best.1.abs()) {
            best = (cost, dy, gain as u32);
        }
    }
    let (_, dy, gain) = best;
    out.resize(w * h, 0);
    for y in 0..h {
        let src = b.row((y as i32 + dy).clamp(0, h as i32 - 1) as usize);
        let dst = &mut out[y * w..(y + 1) * w];
        if gain == 64 {
            dst.copy_from_slice(&src[..w]);
        } else {
            for (d, &s) in dst.iter_mut().zip(src) {
                *d = ((s as u32 * gain + 32) >> 6).min(255) as u8;
            }
        }
    }
    (dy, gain)
}
