//! The nozzle zones' height bands: the wall from `bottom_m` to `top_m` cut into `zones` equal
//! bands, zone 0 the lowest. The controller's zones, the truth of `sflm eval spray`, the
//! simulator's `gt_zones.csv` and `sflm run`'s report all cut the wall here, so a zone means the
//! same rows everywhere.

/// Height band `(bottom, top)` in metres of zone `i` (0 the lowest) of `zones` equal bands over
/// `bottom_m ..= top_m`. `zones` must be at least 1.
///
/// ```
/// assert_eq!(sflm_core::height_band(1.0, 2.0, 4, 1), (1.25, 1.5));
/// ```
#[inline]
pub fn height_band(bottom_m: f64, top_m: f64, zones: usize, i: usize) -> (f64, f64) {
    let h = (top_m - bottom_m) / zones.max(1) as f64;
    (bottom_m + i as f64 * h, bottom_m + (i + 1) as f64 * h)
}

/// All `zones` height bands over `bottom_m ..= top_m`, lowest first.
pub fn height_bands(bottom_m: f64, top_m: f64, zones: usize) -> impl Iterator<Item = (f64, f64)> {
    (0..zones).map(move |i| height_band(bottom_m, top_m, zones, i))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_tile_the_wall_without_gaps() {
        let bands: Vec<_> = height_bands(0.8, 2.1, 10).collect();
        assert_eq!(bands.len(), 10);
        assert_eq!(bands[0].0, 0.8);
        assert!((bands[9].1 - 2.1).abs() < 1e-12);
        for w in bands.windows(2) {
            assert_eq!(w[0].1, w[1].0);
        }
    }
}
