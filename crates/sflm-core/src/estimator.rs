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
}

impl CanopyEstimator {
    /// An estimator for `profile`, matching frame A against frame B whose content moved in
    /// `direction`.
    pub fn new(profile: SflmProfile, direction: Direction) -> Result<Self, Error> {
        let config = MatchConfig {
            search: SearchRange::default(),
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
    pub fn match_pair(&mut self, a: &LumaView<'_>, b: &LumaView<'_>, search: SearchRange) -> Result<&ShiftMap, Error> {
        self.matcher.set_search(search);
        self.matcher.match_pair(a, b, &mut self.shifts)?;
        Ok(&self.shifts)
    }

    /// The canopy map of the last matched pair (`a`, `b` again) for the canopy band
    /// `threshold` at a baseline `baseline_m`: the cells in the band, refined pixel by pixel
    /// when the profile says so, then AND-ed with the green mask of `rgb` (frame A's packed RGB,
    /// needed only with a green mask).
    pub fn classify(
        &mut self,
        a: &LumaView<'_>,
        b: &LumaView<'_>,
        focal_px: f64,
        baseline_m: f64,
        threshold: CanopyThreshold,
        rgb: Option<&[u8]>,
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
        if let Some(r) = &mut self.refiner {
            // Depth and colour pixel by pixel; the cells follow their pixels.
            let config = self.matcher.config();
            let band = config.band.resolve(a.width())?;
            let canopy_px = threshold.shift_band_px(focal_px, baseline_m);
            r.refine(a, b, config.direction, band, config.search, canopy_px, green, &mut self.canopy)?;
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
