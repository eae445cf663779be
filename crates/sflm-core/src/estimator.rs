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
use crate::pixel::{PixelLabel, PixelRefiner, PixelStats};
use crate::profile::SflmProfile;
use crate::projection::ProjectionMatcher;
use crate::shiftmap::{GridGeometry, ShiftMap};
use crate::simd::CpuLevel;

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
        Self::with_cpu(profile, direction, CpuLevel::detect())
    }

    /// [`CanopyEstimator::new`] with the kernels of `cpu` (the maps do not depend on it: the
    /// equivalence tests compare every level).
    pub fn with_cpu(profile: SflmProfile, direction: Direction, cpu: CpuLevel) -> Result<Self, Error> {
        let config = MatchConfig {
            // Each pair gives its own search; this one fits any frame (for `grid`).
            search: SearchRange::new(0, 0)?,
            direction,
            band: profile.band(),
            refine: profile.refine,
            cpu,
        };
        let matcher = ProjectionMatcher::new(profile.projection, config)?;
        let mut refiner = profile.pixel.map(PixelRefiner::new).transpose()?;
        if let Some(r) = &mut refiner {
            r.set_cpu(cpu);
        }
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
    /// when the profile says so (depth and the vegetation index of `rgb`, frame A's packed RGB;
    /// without it depth alone), then AND-ed with the green mask of `rgb` (needed with a green
    /// mask). `other`, when given, is a frame on A's other side
    /// (content moving the other way) and its baseline to A: the per-pixel decision then takes,
    /// for each hypothesis, the better of the two pairs, so background a leaf hides in B is seen.
    #[allow(clippy::too_many_arguments)]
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
                rgb,
                self.profile.green.as_ref(),
                &self.shifts,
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

    /// The canopy pixels of the last pair over the band, laid out as [`Self::labels`] (see
    /// [`PixelRefiner::canopy_pixels`]), when the profile decides pixels.
    pub fn canopy_pixels(&self) -> Option<&[u8]> {
        self.refiner.as_ref().map(|r| r.canopy_pixels())
    }

    /// The per-pixel decision's counters of the last pair, when the profile decides pixels.
    pub fn pixel_stats(&self) -> Option<&PixelStats> {
        self.refiner.as_ref().map(|r| r.stats())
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
    // Sums of 257 pixels at most fit in 16 bits (257 · 255 = 65 535): twice the lanes of u32.
    let row_sums = |v: &LumaView<'_>, out: &mut Vec<u32>| {
        out.clear();
        out.extend((0..h).map(|y| {
            v.row(y)[x0..x1]
                .chunks(257)
                .map(|c| c.iter().fold(0u16, |s, &p| s + p as u16) as u32)
                .sum::<u32>()
        }));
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
        // Gain in 1/64, within ±25 %; none within ±4 % (3/64), where the two means differ by what
        // the views show rather than by exposure (on a rectified stereo pair, correcting a 1.6 %
        // difference moved the projection matcher's shifts on a third of the cells).
        let gain = (64 * sa + sb / 2).checked_div(sb).map_or(64, |g| g.clamp(48, 80));
        let gain = if gain.abs_diff(64) < 3 { 64 } else { gain };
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
            // 255 · 80 + 32 fits in 16 bits: twice the lanes of u32, the same values.
            let gain = gain as u16;
            for (d, &s) in dst.iter_mut().zip(src) {
                *d = ((s as u16 * gain + 32) >> 6).min(255) as u8;
            }
        }
    }
    (dy, gain)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canopy::CanopyState;

    /// Leaves (shift 24) over a row behind (shift 8), smooth value noise, a vertical bounce of
    /// 2 rows and a gain of 1.05 in frame B, and a frame on A's other side.
    fn frames(w: usize, h: usize) -> (Vec<u8>, Vec<u8>, Vec<u8>) {
        let noise = |x: i64, y: i64, salt: u64| {
            let mut z =
                (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F) ^ salt;
            z ^= z >> 31;
            z = z.wrapping_mul(0xBF58_476D_1CE4_E5B9);
            (z >> 56) as i64
        };
        let smooth = |x: i64, y: i64, salt: u64| (noise(x / 2, y / 2, salt) + noise(x / 2 + 1, y / 2, salt)) / 2;
        let leaf = |x: i64, y: i64| ((x / 40) % 3 != 0) && ((y / 30) % 4 != 0);
        // The scene at time t: content at world column X shows at image column X − t·d.
        let render = |t: i64, dy: i64, gain: f64| {
            let mut f = vec![0u8; w * h];
            for y in 0..h as i64 {
                for x in 0..w as i64 {
                    let (xn, xf) = (x + 24 * t, x + 8 * t);
                    let yy = y + dy;
                    let v = if leaf(xn, yy) {
                        40 + smooth(xn, yy, 1) * 3 / 4
                    } else {
                        20 + smooth(xf, yy, 2) / 2
                    };
                    f[y as usize * w + x as usize] = (v as f64 * gain).round().clamp(0.0, 255.0) as u8;
                }
            }
            f
        };
        (render(0, 0, 1.0), render(1, 2, 1.05), render(-1, 0, 1.0))
    }

    #[test]
    fn the_default_profile_gives_the_same_maps_on_every_cpu_level_and_finds_the_leaves() {
        let (w, h) = (320, 96);
        let (a, b, o) = frames(w, h);
        let (va, vb, vo) = (
            LumaView::new(&a, w, h).unwrap(),
            LumaView::new(&b, w, h).unwrap(),
            LumaView::new(&o, w, h).unwrap(),
        );
        let profile = SflmProfile {
            band_width_px: 120,
            ..SflmProfile::standard()
        };
        // Frame B is the earlier frame: its content lies to the left (A(x) = B(x − d)).
        let run = |cpu| {
            let mut e = CanopyEstimator::with_cpu(profile, Direction::Leftward, cpu).unwrap();
            let shifts = e
                .match_pair(&va, &vb, SearchRange::new(0, 40).unwrap())
                .unwrap()
                .clone();
            let canopy = e
                .classify(
                    &va,
                    &vb,
                    100.0,
                    0.24,
                    CanopyThreshold::new(0.8, 1.2).unwrap(),
                    None,
                    Some((&vo, 0.24)),
                )
                .unwrap()
                .clone();
            (shifts, canopy, e.correction())
        };
        let (shifts, canopy, correction) = run(CpuLevel::Scalar);
        // B row y − 2 shows A row y; B is 5 % brighter: 61/64 ≈ 1 / 1.05.
        assert_eq!(correction, (-2, 61), "the bounce and the gain are found");
        for cpu in CpuLevel::all_supported() {
            let (s, c, k) = run(cpu);
            assert_eq!((&s, &c, k), (&shifts, &canopy, correction), "{cpu:?}");
        }
        // Most cells right: leaf columns canopy, the row behind clear.
        let g = *canopy.geometry();
        let mut right = 0;
        for row in 0..g.rows {
            for col in 0..g.cols {
                let (x, y) = g.centre(col, row);
                let leaf = ((x as i64 / 40) % 3 != 0) && ((y as i64 / 30) % 4 != 0);
                right += usize::from((canopy.state(col, row) == CanopyState::Canopy) == leaf);
            }
        }
        assert!(right * 100 >= g.len() * 85, "{right} of {} cells right", g.len());
    }
}
