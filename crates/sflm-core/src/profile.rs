//! The SfLM profile shared by everything that runs the matcher along a pass (the comparison
//! bench, the controller): matcher sizes, band, refinements, how frames are paired, what an
//! invalid cell becomes, and the optional green mask.

use crate::canopy::{CanopyThreshold, InvalidPolicy};
use crate::geometry::SearchPlanner;
use crate::green::GreenMask;
use crate::params::{Band, Confidence, ProjectionParams, Refinements};
use crate::pixel::PixelParams;

/// How SfLM is run on a stream of frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SflmProfile {
    /// Strip and window sizes (paper: 16/4, 16/4).
    pub projection: ProjectionParams,
    /// Width of the band, pixels (paper: 200).
    pub band_width_px: usize,
    /// First column of the band; `None`: centred (the paper).
    pub band_x0_px: Option<usize>,
    /// Refinements after the argmin.
    pub refine: Refinements,
    /// Widening of the canopy's shift range by the planner, fraction.
    pub margin: f64,
    /// Least shift of the canopy's far edge before an older frame is paired, pixels.
    pub min_shift_px: f64,
    /// Candidate shifts per search (the constant work per frame).
    pub candidates: usize,
    /// Largest frame gap `n`.
    pub max_gap: usize,
    /// What an invalid cell becomes (default: no leaf).
    pub policy: InvalidPolicy,
    /// AND the canopy map with a green mask on the frame's colours (paper §4.1); `None` for
    /// distance alone.
    pub green: Option<GreenMask>,
    /// The search always reaches the shifts of what lies this many times as far as the canopy
    /// (see [`SearchPlanner::background_factor`]); `None`: the paper's search, centred on the
    /// canopy.
    pub background_factor: Option<f64>,
    /// Decide the canopy pixel by pixel ([`crate::PixelRefiner`]) where the cells only say
    /// what to do where the pixels cannot tell; `None`: the cells alone.
    pub pixel: Option<PixelParams>,
    /// Align frame B on frame A before matching: the vertical offset (up to this many rows)
    /// and the gain that best match the band's row profiles (a bounce or pitch of the mount,
    /// an exposure change); `None`: the frames as they are.
    pub stabilise_px: Option<usize>,
    /// Decide each pixel from the pairs on both sides of its frame (the frame before and the
    /// frame after, at the same gap): what a leaf hides on one side is seen on the other. Live,
    /// a frame is then decided one gap late.
    pub both_sides: bool,
}

impl Default for SflmProfile {
    /// [`SflmProfile::standard`].
    fn default() -> Self {
        Self::standard()
    }
}

impl SflmProfile {
    /// The paper's profile (§3.5): 200 px centred band, 16/4 strips and windows, integer argmin,
    /// every cell kept, 3×3 median; 64 candidates, the far edge of the canopy shifting at least
    /// one window length (16 px) between the pair (frames up to 30 apart at low speed), 15 %
    /// margin; invalid cells no leaf; no green mask.
    pub fn paper() -> Self {
        Self {
            projection: ProjectionParams::default(),
            band_width_px: 200,
            band_x0_px: None,
            refine: Refinements::paper(),
            margin: 0.15,
            min_shift_px: 16.0,
            candidates: 64,
            max_gap: 30,
            policy: InvalidPolicy::Clear,
            green: None,
            background_factor: None,
            pixel: None,
            stabilise_px: None,
            both_sides: false,
        }
    }

    /// The default of `sflm run`, `sflm eval spray` and `sflm pair`: the paper's sizes and
    /// cells; frame B aligned on frame A first (a vertical offset of up to 4 rows and a gain,
    /// from the band's row profiles); a search that always reaches shift 0, so the row and the
    /// ground behind have candidates of their own; and the canopy decided pixel by pixel
    /// ([`PixelParams::default`]: depth and the vegetation index together) against the frames
    /// on both sides of frame A, the cells deciding only where the pixels cannot tell
    /// (`docs/RESULTS.md`, canopy maps).
    pub fn standard() -> Self {
        Self {
            background_factor: Some(1e6),
            pixel: Some(PixelParams::default()),
            stabilise_px: Some(4),
            both_sides: true,
            ..Self::paper()
        }
    }

    /// The paper's profile with every refinement of the core: sub-pixel and the projection
    /// matcher's confidence tests.
    pub fn full() -> Self {
        Self {
            refine: Refinements::full(Confidence::PROJECTION),
            ..Self::paper()
        }
    }

    /// Whether the profile reads frame A's colours (a green mask, or the per-pixel vegetation
    /// index): the caller must then pass them to [`crate::CanopyEstimator::classify`].
    pub fn reads_colour(&self) -> bool {
        self.green.is_some() || self.pixel.is_some_and(|p| p.vegetation.is_some())
    }

    /// The profile with depth alone, for a monochrome or near-infrared camera: no per-pixel
    /// vegetation index (a green mask, if set, stays).
    pub fn without_colour(mut self) -> Self {
        if let Some(p) = &mut self.pixel {
            p.vegetation = None;
        }
        self
    }

    /// The band (centred unless [`SflmProfile::band_x0_px`] is set).
    pub fn band(&self) -> Band {
        Band {
            x0_px: self.band_x0_px,
            width_px: self.band_width_px,
        }
    }

    /// The search planner for a camera of focal length `focal_px`, the canopy band `canopy`, and
    /// `room_px` of room for the shift (see [`SearchPlanner::room_px`]).
    pub fn planner(&self, focal_px: f64, canopy: CanopyThreshold, room_px: usize) -> SearchPlanner {
        SearchPlanner {
            focal_px,
            canopy_near_m: canopy.near_m,
            canopy_far_m: canopy.far_m,
            margin: self.margin,
            min_shift_px: self.min_shift_px,
            candidates: self.candidates,
            max_gap: self.max_gap,
            room_px,
            background_factor: self.background_factor,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_is_the_paper_profile_with_every_refinement() {
        let (p, f) = (SflmProfile::paper(), SflmProfile::full());
        assert_eq!(p.refine, Refinements::paper());
        assert!(f.refine.subpixel && f.refine.confidence.is_some() && f.refine.median);
        assert_eq!(SflmProfile { refine: p.refine, ..f }, p);
        let planner = p.planner(500.0, CanopyThreshold::new(1.0, 2.0).unwrap(), 140);
        assert_eq!((planner.candidates, planner.max_gap, planner.room_px), (64, 30, 140));
        assert_eq!(
            p.band(),
            Band {
                x0_px: None,
                width_px: 200
            }
        );
    }
}
