//! The vegetation index of each pixel: leaves told from wood, wire and soil by colour.
//!
//! Depth alone cannot tell a leaf from the shoots, trunks, cordon, wires and posts that stand at
//! the same distance: on a simulated April pass 70 % of the pixels whose true depth lies in the
//! canopy band are not leaves. Colour can. Each pixel gets the *normalised excess green*
//! `(2G − R − B) / (R + G + B)` (Woebbecke et al., 1995; it does not change when the exposure
//! scales all three channels), and is vegetation when its index reaches a threshold that adapts
//! frame by frame: **Otsu's method** on the index of the pixels the depth already puts in the
//! canopy band, so a darker frame, a paler variety or a tinted lens moves the split with it.
//! The threshold is kept within `min_index ..= max_index`: Otsu splits any histogram in two,
//! and a band that holds only leaves (a dense June wall) must not lose half of them.
//!
//! Where colour fails: leaves that are not green (autumn colours, red-leaved varieties), a
//! monochrome or near-infrared camera (then the test is off, `--no-colour`), or a frame without
//! chroma, which the test recognises and skips. Thin green shoots pass the colour test; the
//! opening of the per-pixel map removes them ([`crate::PixelParams::open_px`]).
//!
//! The index is held as a bin `⌊384·G / (R + G + B)⌋` in `0 ..= 384` (`128·(index + 1)`): the
//! histogram's bins and the test's comparison are the same integer, computed through one `f32`
//! division that is exact for 8-bit channels (a quotient `n / s` with `s ≤ 765` is never closer
//! than `1/765` to an integer it is not equal to, far above `f32`'s rounding at 384), so every
//! CPU level gives the same bins.

use crate::Error;
use crate::range::check_range;

/// Bins of the index histogram: `0 ..= 384`.
pub const BINS: usize = 385;

/// Bin of index 0 (a grey pixel).
const GREY_BIN: u16 = 128;

/// The adaptive threshold on the normalised excess green.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VegetationIndex {
    /// Least threshold, normalised excess green (`-1 ..= 2`).
    pub min_index: f32,
    /// Greatest threshold, normalised excess green (`min_index ..= 2`).
    pub max_index: f32,
    /// Fewest pixels in the canopy band for Otsu's method to run; below it the threshold is
    /// `min_index`.
    pub min_pixels: usize,
}

impl Default for VegetationIndex {
    /// Threshold between 0.05 and 0.35, Otsu's method from 64 pixels on. A grey or brown
    /// surface reads about 0, a sunlit leaf 0.3–0.8; the lower bound keeps grey and brown out
    /// when the band holds no wood to split from, the upper bound keeps most leaves when Otsu
    /// splits a band of leaves only. The upper bound was chosen on the simulator's presets (0.25
    /// let its green shoots, 0.28–0.30, through on the June pass; 0.35 and 0.40 gave the same
    /// accuracy), so a paler real variety may need it lower.
    fn default() -> Self {
        Self {
            min_index: 0.05,
            max_index: 0.35,
            min_pixels: 64,
        }
    }
}

/// What the colour test did on one frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VegetationStats {
    /// The threshold applied, normalised excess green; `None` when the frame had no colour
    /// and the test was skipped.
    pub threshold: Option<f32>,
    /// Pixels whose index formed the histogram.
    pub pixels: usize,
}

impl VegetationIndex {
    /// Checks the thresholds.
    pub fn validate(&self) -> Result<(), Error> {
        check_range("vegetation.min_index", self.min_index as f64, -1.0, 2.0)?;
        check_range(
            "vegetation.max_index",
            self.max_index as f64,
            self.min_index as f64,
            2.0,
        )?;
        Ok(check_range("vegetation.min_pixels", self.min_pixels as f64, 1.0, 1e9)?)
    }

    /// The bin of the pixel `(r, g, b)`: `⌊384·g / (r + g + b)⌋`, 0 for black.
    #[inline(always)]
    pub fn bin(r: u8, g: u8, b: u8) -> u16 {
        let s = r as u32 + g as u32 + b as u32;
        if s == 0 {
            0
        } else {
            // Exact: see the module docs.
            ((384 * g as u32) as f32 / s as f32) as u16
        }
    }

    /// The normalised excess green of bin `bin`.
    pub fn index_of_bin(bin: u16) -> f32 {
        bin as f32 / 128.0 - 1.0
    }

    /// The least bin that is vegetation for `histogram` (counts per bin of the pixels in the
    /// canopy band), with what was decided; `None` when the frame has no colour (at least 99 %
    /// of the pixels exactly grey).
    pub fn threshold_bin(&self, histogram: &[u32; BINS]) -> (Option<u16>, VegetationStats) {
        let total: u64 = histogram.iter().map(|&c| c as u64).sum();
        let stats = |bin: Option<u16>| VegetationStats {
            threshold: bin.map(Self::index_of_bin),
            pixels: total as usize,
        };
        if total > 0 && histogram[GREY_BIN as usize] as u64 * 100 >= total * 99 {
            return (None, stats(None));
        }
        let lo = bin_at_least(self.min_index);
        let hi = bin_at_least(self.max_index).max(lo);
        let bin = if (total as usize) < self.min_pixels {
            lo
        } else {
            otsu(histogram).clamp(lo, hi)
        };
        (Some(bin), stats(Some(bin)))
    }
}

/// The least bin whose index is at least `index`.
fn bin_at_least(index: f32) -> u16 {
    (((index as f64 + 1.0) * 128.0).ceil()).clamp(0.0, (BINS - 1) as f64) as u16
}

/// Otsu's method: the first bin of the upper class that maximises the between-class variance
/// (ties to the lowest), over a histogram with at least one count.
fn otsu(histogram: &[u32; BINS]) -> u16 {
    let total: f64 = histogram.iter().map(|&c| c as f64).sum();
    let sum: f64 = histogram.iter().enumerate().map(|(i, &c)| i as f64 * c as f64).sum();
    let (mut w0, mut s0) = (0.0, 0.0);
    let (mut best, mut best_t) = (-1.0, 0u16);
    for (t, &c) in histogram.iter().enumerate().take(BINS - 1) {
        w0 += c as f64;
        s0 += t as f64 * c as f64;
        let w1 = total - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (m0, m1) = (s0 / w0, (sum - s0) / w1);
        let between = w0 * w1 * (m0 - m1) * (m0 - m1);
        if between > best {
            best = between;
            best_t = t as u16 + 1;
        }
    }
    best_t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bin_is_the_exact_floor_for_every_channel_sum() {
        for s in 1u32..=765 {
            for g in (0..=s.min(255)).step_by(7) {
                let (r, b) = ((s - g).min(255), (s - g).saturating_sub(255));
                if r + b + g != s || b > 255 {
                    continue;
                }
                let bin = VegetationIndex::bin(r as u8, g as u8, b as u8) as u32;
                assert_eq!(bin, 384 * g / s, "r {r} g {g} b {b}");
            }
        }
        assert_eq!(VegetationIndex::bin(0, 0, 0), 0);
        assert_eq!(VegetationIndex::bin(90, 90, 90), GREY_BIN);
        assert_eq!(VegetationIndex::index_of_bin(VegetationIndex::bin(0, 200, 0)), 2.0);
    }

    #[test]
    fn otsu_splits_wood_from_leaves_and_is_bounded_on_a_band_of_leaves() {
        let v = VegetationIndex::default();
        let mut h = [0u32; BINS];
        // Wood about index 0 (bin 128), leaves about 0.6 (bin 205).
        for d in 0..10 {
            h[124 + d] += 50;
            h[200 + d] += 30;
        }
        let (bin, stats) = v.threshold_bin(&h);
        let t = VegetationIndex::index_of_bin(bin.unwrap());
        assert!((0.05..=0.35).contains(&t), "{t}");
        assert_eq!(stats.pixels, 800);
        // Leaves only, spread 0.4..0.8: Otsu would cut them in half; the bound keeps them.
        let mut h = [0u32; BINS];
        for v in &mut h[180..231] {
            *v = 10;
        }
        let (bin, _) = v.threshold_bin(&h);
        assert_eq!(bin, Some(bin_at_least(0.35)));
        assert!(bin.unwrap() < 180);
    }

    #[test]
    fn a_frame_without_colour_skips_the_test_and_few_pixels_take_the_least_threshold() {
        let v = VegetationIndex::default();
        let mut h = [0u32; BINS];
        h[GREY_BIN as usize] = 1000;
        h[200] = 5;
        assert_eq!(v.threshold_bin(&h).0, None);
        let mut h = [0u32; BINS];
        h[200] = 10;
        assert_eq!(v.threshold_bin(&h).0, Some(bin_at_least(0.05)));
        assert!(
            VegetationIndex { max_index: -2.0, ..v }
                .validate()
                .unwrap_err()
                .to_string()
                .contains("vegetation.max_index")
        );
    }
}
