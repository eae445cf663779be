//! Structure from Linear Motion: depth from the sideways motion of one camera.
//!
//! A camera on a tractor looks sideways at a vine row and moves in a straight line at a known
//! speed. Between two frames, image content shifts horizontally by `d = f·b / Z` pixels (focal
//! length `f` in pixels, baseline `b = v·Δt`, distance `Z`): near leaves shift more than the
//! row behind. This crate measures that shift on a vertical band of the frame, turns it into
//! distance, and keeps the cells whose distance lies in the canopy band. It does no I/O and,
//! once warmed up, no allocation per frame: each matcher owns its scratch buffers.
//!
//! # Brief overview
//!
//! * [`ProjectionMatcher`] — the paper's SfLM (§3.5): strips projected to 1-D signals by
//!   column sums, 1-D windows matched by mean absolute error. The default profile.
//! * [`BlockMatcher`] — the prototype's 2-D variant (§4.1): square blocks on a grid.
//! * Both implement [`Matcher`] and fill a [`ShiftMap`] (a grid of [`Cell`]s with its
//!   [`GridGeometry`] in frame pixels).
//! * [`MatchConfig`] holds the search range, direction, band and the [`Refinements`] beyond the
//!   paper (sub-pixel parabola, [`Confidence`] tests); the 3×3 median is the paper's.
//! * [`geometry`] — [`Intrinsics`], baseline, distance ↔ shift, and the [`SearchPlanner`] that
//!   follows the speed: shift range, frame gap at low speed, overlap check.
//! * [`CanopyMap`] — double threshold on distance, with a documented policy for invalid cells,
//!   optionally AND-ed with a [`GreenMask`] (excess green over each cell's pitch, §4.1).
//! * [`DisparityMatcher`] — a shift per pixel rather than per cell, over every candidate of the
//!   search (box-filtered SAD of the x-Sobel prefiltered frames, as OpenCV's `StereoBM`), for
//!   offline depth maps (`sflm pair --disparity`) and per-pixel comparison with stereo matchers.
//! * [`SflmProfile`] — how SfLM runs along a pass (matcher, band, pairing, green mask), shared
//!   by the comparison bench and the controller.
//! * [`CpuLevel`] — the SIMD level, ordered (`Scalar < Avx2 < Avx512` on x86-64,
//!   `Scalar < Neon` on aarch64), detected once; `SFLM_CPU=scalar` forces the scalar kernels,
//!   which are the specification, and `SFLM_CPU=avx2` keeps an AVX-512 machine on AVX2 (a
//!   level above the detected one is capped at it). [`CpuLevel::from_env`] refuses a value
//!   that names no level; binaries call it at start. The kernels, by architecture, and the one
//!   place that picks them from the level are in the private `kernels` module.
//!
//! # Example
//!
//! ```
//! use sflm_core::{Band, LumaView, MatchConfig, Matcher, ProjectionMatcher, ProjectionParams, ShiftMap};
//!
//! // Frame B is frame A moved 7 px to the left: A(x) = B(x - 7).
//! let (w, h) = (160, 48);
//! let texture = |x: usize, y: usize| ((x * 7919 + y * 104729) % 251) as u8;
//! let a: Vec<u8> = (0..h).flat_map(|y| (0..w).map(move |x| texture(x, y))).collect();
//! let b: Vec<u8> = (0..h).flat_map(|y| (0..w).map(move |x| texture(x + 7, y))).collect();
//! let config = MatchConfig {
//!     search: "0..15".parse()?,
//!     band: Band { x0_px: None, width_px: 64 },
//!     ..MatchConfig::default()
//! };
//! let mut matcher = ProjectionMatcher::new(ProjectionParams::default(), config)?;
//! let mut map = ShiftMap::new();
//! matcher.match_pair(&LumaView::new(&a, w, h)?, &LumaView::new(&b, w, h)?, &mut map)?;
//! assert!(map.iter().all(|c| c.shift_px == 7.0));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod bands;
mod block;
mod canopy;
mod disparity;
mod error;
mod estimator;
pub mod geometry;
mod green;
mod image;
mod kernels;
mod luma;
mod median;
mod params;
mod pixel;
mod profile;
mod projection;
mod range;
mod select;
mod shiftmap;
mod simd;
mod vegetation;

pub use bands::{height_band, height_bands};
pub use block::{BlockLayout, BlockMatcher};
pub use canopy::{CanopyMap, CanopyState, CanopyThreshold, InvalidPolicy};
pub use disparity::{DisparityMatcher, DisparityParams};
pub use error::{Error, ParseError};
pub use estimator::CanopyEstimator;
pub use geometry::{Intrinsics, SearchPlan, SearchPlanner};
pub use green::GreenMask;
pub use image::{LumaView, MAX_DIMENSION_PX};
pub use luma::{luma601, rgb_to_luma};
pub use params::{
    Band, BlockParams, Confidence, Direction, MAX_BLOCK, MAX_CANDIDATES, MAX_STRIP_HEIGHT, MatchConfig,
    ProjectionParams, Refinements, SearchRange,
};
pub use pixel::{PixelLabel, PixelParams, PixelRefiner, PixelStats};
pub use profile::SflmProfile;
pub use projection::{ProjectionLayout, ProjectionMatcher};
pub use range::{OutOfRange, check_range, range_text};
pub use shiftmap::{Cell, CellStatus, GridGeometry, ShiftMap};
pub use simd::CpuLevel;
pub use vegetation::{VegetationIndex, VegetationStats};

/// A seeded generator of `u64`s, for reproducible unit tests.
#[cfg(test)]
pub(crate) fn test_rng(seed: u64) -> impl FnMut() -> u64 {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    move || rng.r#gen()
}

/// A matcher: two frames in, a [`ShiftMap`] out, buffers reused from call to call.
pub trait Matcher {
    /// The grid this matcher produces on `width × height` frames, or why it cannot.
    fn grid(&self, width: usize, height: usize) -> Result<GridGeometry, Error>;

    /// Measures the shift of every cell from frame `a` to frame `b` into `out`.
    ///
    /// `out` is resized to [`Matcher::grid`]; its storage is reused.
    fn match_pair(&mut self, a: &LumaView<'_>, b: &LumaView<'_>, out: &mut ShiftMap) -> Result<(), Error>;

    /// The configuration in force.
    fn config(&self) -> &MatchConfig;

    /// Changes the candidate shifts (they follow the speed from frame to frame).
    fn set_search(&mut self, search: SearchRange);
}
