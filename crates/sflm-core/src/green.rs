//! The green mask (paper §4.1): which cells of a shift map's grid see green vegetation.
//!
//! Distance alone cannot tell a leaf from a post or a trunk at canopy depth, and a matching
//! window that overlaps a leaf edge takes the leaf's shift over a flat background next to it;
//! colour catches both where the background is not green. Here a pixel is green when its
//! *excess green* `2G − R − B` (Woebbecke et al., 1995) is at least `min_excess_green`, and a
//! cell is green when at least `min_fraction` of the pixels of its *pitch* (the
//! `pitch_x × pitch_y` rectangle around its centre that the cell stands for in the grid) are.
//! The mask is meant to be AND-ed with the canopy map ([`CanopyMap::apply_green`]).
//!
//! [`CanopyMap::apply_green`]: crate::CanopyMap::apply_green

use crate::Error;
use crate::range::check_range;
use crate::shiftmap::GridGeometry;

/// Thresholds of the green mask.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GreenMask {
    /// Least excess green `2G − R − B` of a green pixel, on 8-bit channels (`-510 ..= 510`).
    pub min_excess_green: i32,
    /// Least fraction of a cell's pitch that must be green for the cell to be green, `0 ..= 1`.
    pub min_fraction: f32,
}

impl Default for GreenMask {
    /// `2G − R − B >= 20` on at least half of the cell's pitch.
    fn default() -> Self {
        Self {
            min_excess_green: 20,
            min_fraction: 0.5,
        }
    }
}

impl GreenMask {
    /// Checks the thresholds.
    pub fn validate(&self) -> Result<(), Error> {
        check_range("min_excess_green", self.min_excess_green as f64, -510.0, 510.0)?;
        Ok(check_range("min_fraction", self.min_fraction as f64, 0.0, 1.0)?)
    }

    /// True when the pixel `(r, g, b)` is green.
    pub fn is_green(&self, r: u8, g: u8, b: u8) -> bool {
        2 * g as i32 - r as i32 - b as i32 >= self.min_excess_green
    }

    /// Per cell of `grid`, whether it is green, into `out` (row-major, resized; its storage is
    /// reused). `rgb` is a packed 8-bit RGB frame of `width × height` pixels, the frame A the
    /// grid was measured on.
    pub fn cells(
        &self,
        rgb: &[u8],
        width: usize,
        height: usize,
        grid: &GridGeometry,
        out: &mut Vec<bool>,
    ) -> Result<(), Error> {
        self.validate()?;
        if rgb.len() < width * height * 3 {
            return Err(Error::BufferTooSmall {
                len: rgb.len(),
                needed: width * height * 3,
                width,
                height,
                stride: width * 3,
            });
        }
        out.clear();
        if grid.cols > MAX_COLS {
            self.cells_by_cell(rgb, width, height, grid, out);
            return Ok(());
        }
        // Row by row over each row of cells: every frame row is read once, left to right,
        // into per-column counts (the frame arrives cold in cache; cell by cell it was read in
        // 12-byte pieces).
        let mut xs = [(0usize, 0usize); MAX_COLS];
        for (col, x) in xs[..grid.cols].iter_mut().enumerate() {
            *x = pitch_span(grid.centre(col, 0).0, grid.pitch_x_px, width);
        }
        let mut counts = [0u32; MAX_COLS];
        let t = self.min_excess_green;
        for row in 0..grid.rows {
            let (y0, y1) = pitch_span(grid.centre(0, row).1, grid.pitch_y_px, height);
            let counts = &mut counts[..grid.cols];
            counts.fill(0);
            for y in y0..y1 {
                let line = &rgb[y * width * 3..(y + 1) * width * 3];
                for (n, &(x0, x1)) in counts.iter_mut().zip(&xs[..grid.cols]) {
                    *n += line[x0 * 3..x1 * 3]
                        .chunks_exact(3)
                        .map(|p| (2 * p[1] as i32 - p[0] as i32 - p[2] as i32 >= t) as u32)
                        .sum::<u32>();
                }
            }
            for (&n, &(x0, x1)) in counts.iter().zip(&xs[..grid.cols]) {
                let total = (x1 - x0) * (y1 - y0);
                out.push(total > 0 && n as f32 >= self.min_fraction * total as f32);
            }
        }
        Ok(())
    }

    /// [`GreenMask::cells`] cell by cell, the specification (and the path for grids wider than
    /// [`MAX_COLS`]); `rgb` is checked by the caller.
    fn cells_by_cell(&self, rgb: &[u8], width: usize, height: usize, grid: &GridGeometry, out: &mut Vec<bool>) {
        out.clear();
        for row in 0..grid.rows {
            for col in 0..grid.cols {
                let (cx, cy) = grid.centre(col, row);
                let (x0, x1) = pitch_span(cx, grid.pitch_x_px, width);
                let (y0, y1) = pitch_span(cy, grid.pitch_y_px, height);
                let mut green = 0usize;
                for y in y0..y1 {
                    let line = &rgb[(y * width + x0) * 3..(y * width + x1) * 3];
                    green += line.chunks_exact(3).filter(|p| self.is_green(p[0], p[1], p[2])).count();
                }
                let total = (x1 - x0) * (y1 - y0);
                out.push(total > 0 && green as f32 >= self.min_fraction * total as f32);
            }
        }
    }
}

/// The pitch around a cell centre `c`, in whole pixels `lo..hi`, clipped to `0..len`.
fn pitch_span(c: f32, pitch: f32, len: usize) -> (usize, usize) {
    let lo = (c - pitch / 2.0).round().max(0.0) as usize;
    let hi = ((c + pitch / 2.0).round().max(0.0) as usize).min(len);
    (lo.min(hi), hi)
}

/// Widest grid the row-by-row path of [`GreenMask::cells`] takes, cells.
const MAX_COLS: usize = 2048;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn excess_green_either_side_of_the_threshold() {
        let m = GreenMask::default();
        assert!(m.is_green(100, 130, 140)); // 260 - 240 = 20
        assert!(!m.is_green(100, 129, 139)); // 258 - 239 = 19
        assert!(!m.is_green(200, 60, 200)); // magenta
        assert!(m.is_green(60, 140, 40)); // leaf green
    }

    #[test]
    fn cells_follow_the_green_half_of_the_frame() {
        // 16×8 frame: left half leaf green, right half magenta; 4×4 cells on a 4 px pitch.
        let (w, h) = (16, 8);
        let rgb: Vec<u8> = (0..w * h)
            .flat_map(|i| if i % w < 8 { [60u8, 140, 40] } else { [200, 60, 200] })
            .collect();
        let grid = GridGeometry::regular(4, 2, 0, (4, 4), (4, 4));
        let mut out = Vec::new();
        GreenMask::default().cells(&rgb, w, h, &grid, &mut out).unwrap();
        assert_eq!(out, [true, true, false, false, true, true, false, false]);
        assert!(GreenMask::default().cells(&rgb[..10], w, h, &grid, &mut out).is_err());
        assert!(
            GreenMask {
                min_fraction: 1.5,
                ..GreenMask::default()
            }
            .validate()
            .is_err()
        );
    }

    proptest::proptest! {
        #[test]
        fn row_by_row_equals_cell_by_cell(
            seed in 0u64..1_000_000,
            (w, h) in (8usize..80, 8usize..60),
            pitch in proptest::prop_oneof![proptest::prelude::Just(4.0f32), proptest::prelude::Just(10.0f32), 3.0f32..12.0],
            first in 0.0f32..8.0,
            t in -40i32..60,
        ) {
            let mut v = seed;
            let rgb: Vec<u8> = (0..w * h * 3)
                .map(|_| {
                    v = v.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    (v >> 56) as u8
                })
                .collect();
            let cols = ((w as f32 - first) / pitch).max(1.0) as usize;
            let rows = ((h as f32 - first) / pitch).max(1.0) as usize;
            let grid = GridGeometry {
                cols,
                rows,
                first_x_px: first,
                first_y_px: first,
                pitch_x_px: pitch,
                pitch_y_px: pitch,
                footprint_w_px: 16.0,
                footprint_h_px: 16.0,
            };
            let m = GreenMask { min_excess_green: t, min_fraction: 0.5 };
            let (mut fast, mut spec) = (Vec::new(), Vec::new());
            m.cells(&rgb, w, h, &grid, &mut fast).unwrap();
            m.cells_by_cell(&rgb, w, h, &grid, &mut spec);
            proptest::prop_assert_eq!(fast, spec);
        }
    }
}
