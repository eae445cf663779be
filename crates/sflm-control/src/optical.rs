//! The camera as a speed sensor (beyond the paper): the shift of the canopy between two frames
//! and the canopy's distance give the distance travelled between them.
//!
//! A point at distance `Z` moves `d = f · b / Z` pixels when the camera moves `b` metres
//! (pinhole, lateral view), so `v = b / Δt = Z · d / (f · Δt)`. `d` is the median shift of
//! the valid cells the canopy map keeps; `Z` is the distance whose shift lies in the middle of
//! the band's shifts, the harmonic mean `2 / (1/near + 1/far)`: the median of the shifts of
//! leaves spread over the band estimates `f·b` times the median of `1/Z`, whose centre is
//! that mean, not the band's arithmetic centre.
//!
//! The estimate is only as good as `Z`: leaves nearer than the band's harmonic mean read fast,
//! farther ones slow, so its error follows the canopy's depth along the row (see
//! `docs/RESULTS.md`, "Speed fusion", for the error on simulated `june` frames). It is also
//! circular in one way: the canopy map keeps the cells whose shifts fall in the band for the
//! baseline the loop assumed, so a speed wrong by more than the band's width loses the cells
//! that would show it. It is a cross-check for gross faults (wheel spin, a stuck encoder), fed
//! to [`crate::fusion::SpeedFusion`] as a sensor of kind [`crate::fusion::SensorKind::Optical`]
//! with a generous noise.

use sflm_core::{CanopyMap, CanopyState, CanopyThreshold, ShiftMap};

/// Fewer canopy cells than this give no estimate.
pub const MIN_CELLS: usize = 8;

/// A speed measured from one pair of frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpticalSpeed {
    /// The speed, m/s.
    pub speed_mps: f64,
    /// `0 ..= 1`: the share of the grid that is canopy (up to a quarter counts fully) times
    /// the agreement of the shifts (`1 / (1 + 10 · MAD / median)`).
    pub confidence: f64,
    /// The median shift of the canopy cells, pixels.
    pub median_shift_px: f64,
    /// The distance used, metres.
    pub distance_m: f64,
    /// Canopy cells with a valid shift.
    pub cells: usize,
}

/// The speed from `shifts` and its `canopy` map, the band `band` (metres), the focal length
/// `focal_px` and the time `dt_s` between the two frames; `None` with fewer than [`MIN_CELLS`]
/// canopy cells, a map of another size, or a non-positive `dt_s` or `focal_px`.
///
/// `scratch` holds the shifts while they are sorted (reused from call to call).
pub fn optical_speed(
    shifts: &ShiftMap,
    canopy: &CanopyMap,
    band: CanopyThreshold,
    focal_px: f64,
    dt_s: f64,
    scratch: &mut Vec<f32>,
) -> Option<OpticalSpeed> {
    if shifts.len() != canopy.states().len() || !(dt_s > 0.0 && focal_px > 0.0) {
        return None;
    }
    scratch.clear();
    scratch.extend(
        shifts
            .iter()
            .zip(canopy.states())
            .filter(|(c, s)| c.is_valid() && **s == CanopyState::Canopy && c.shift_px.is_finite())
            .map(|(c, _)| c.shift_px.abs()),
    );
    let cells = scratch.len();
    if cells < MIN_CELLS {
        return None;
    }
    let median = median_of(scratch);
    for v in scratch.iter_mut() {
        *v = (*v - median as f32).abs();
    }
    let mad = median_of(scratch);
    let distance_m = 2.0 / (1.0 / band.near_m + 1.0 / band.far_m);
    let share = (cells as f64 / shifts.len() as f64 / 0.25).min(1.0);
    let agreement = if median > 0.0 {
        1.0 / (1.0 + 10.0 * mad / median)
    } else {
        0.0
    };
    Some(OpticalSpeed {
        speed_mps: distance_m * median / (focal_px * dt_s),
        confidence: share * agreement,
        median_shift_px: median,
        distance_m,
        cells,
    })
}

/// The median (mean of the two middle values for an even count) of a non-empty slice.
fn median_of(v: &mut [f32]) -> f64 {
    let n = v.len();
    let (_, &mut m, _) = v.select_nth_unstable_by(n / 2, f32::total_cmp);
    if n % 2 == 1 {
        m as f64
    } else {
        let lower = v[..n / 2].iter().copied().fold(f32::MIN, f32::max);
        0.5 * (m as f64 + lower as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sflm_core::{CellStatus, GridGeometry, InvalidPolicy};

    #[test]
    fn the_median_shift_and_the_band_give_the_speed() {
        // 40 cells, all at the band's harmonic mean distance for a 0.1 m baseline: d = f·b/Z.
        let band = CanopyThreshold::new(0.8, 1.2).unwrap();
        let z = 2.0 / (1.0 / 0.8 + 1.0 / 1.2);
        let f = 500.0;
        let d = (f * 0.1 / z) as f32;
        let mut shift = vec![d; 40];
        let mut status = vec![CellStatus::Valid; 40];
        // Outliers on either side do not move the median.
        shift[0] = 3.0 * d;
        shift[1] = 0.2 * d;
        status[2] = CellStatus::LowTexture;
        let geometry = GridGeometry {
            cols: 8,
            rows: 5,
            ..GridGeometry::default()
        };
        let shifts = ShiftMap::from_parts(geometry, shift, vec![1.0; 40], status).unwrap();
        let mut canopy = CanopyMap::new();
        canopy.update(&shifts, f, 0.1, band, InvalidPolicy::Clear);
        let mut scratch = Vec::new();
        let est = optical_speed(&shifts, &canopy, band, f, 0.05, &mut scratch).unwrap();
        assert!((est.speed_mps - 2.0).abs() < 1e-4, "{est:?}");
        assert_eq!(est.cells, 37);
        assert!(est.confidence > 0.9, "{est:?}");
        assert!(optical_speed(&shifts, &canopy, band, f, 0.0, &mut scratch).is_none());
    }
}
