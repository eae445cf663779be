//! The truth of a pass at the nozzles: [`ZoneTruth`], the true leaf fraction of every nozzle
//! zone along the wall, one value per truth column — the simulator's exact wall map
//! ([`crate::truth_wall`], the one the comparison bench scores against, or a recording's
//! `gt_wall.png`) cut into the zones' height bands ([`sflm_core::height_band`]).
//!
//! The same cut of the depth map ([`ZoneTruth::from_depth`]: the cells whose nearest surface,
//! leaf or not, lies in the canopy band) is what a perfect depth sensor would give the decision
//! rule: the depth oracle's input.

use sflm_control::ZoneLayout;
use sflm_core::height_band;

use super::error::{TruthError, check};
use crate::wall::{DepthWall, WallMap};

/// The true leaf fraction of every nozzle zone along the wall, one value per truth column.
#[derive(Debug, Clone, PartialEq)]
pub struct ZoneTruth {
    pub(super) x0_m: f64,
    pub(super) cell_m: f64,
    pub(super) bands_m: Vec<(f64, f64)>,
    pub(super) fractions: Vec<Vec<f64>>,
}

impl ZoneTruth {
    /// The zones of `layout` (equal height bands from `bottom_m` to `top_m`, nozzle 1 the
    /// lowest) cut out of a wall map: per column, the fraction of the zone's cells (centre
    /// height in `bottom ..< top`) that are leaf.
    pub fn from_wall(map: &WallMap, layout: &ZoneLayout) -> Result<Self, TruthError> {
        check("nozzles", layout.nozzles as f64, 1.0, sflm_control::MAX_NOZZLES as f64)?;
        check("wall_bottom_m", layout.bottom_m, 0.0, 100.0)?;
        check("wall_top_m", layout.top_m, layout.bottom_m + 1e-6, 100.0)?;
        let g = *map.geometry();
        let r = g.resolution_m;
        let mut bands_m = Vec::with_capacity(layout.nozzles);
        let mut fractions = Vec::with_capacity(layout.nozzles);
        for n in 0..layout.nozzles {
            let (b, t) = height_band(layout.bottom_m, layout.top_m, layout.nozzles, n);
            let rows: Vec<usize> = (0..g.height_px)
                .filter(|&row| {
                    let y = g.origin_y_m + (g.height_px - row) as f64 * r - 0.5 * r;
                    y >= b && y < t
                })
                .collect();
            if rows.is_empty() {
                return Err(TruthError::EmptyZone {
                    nozzle: n + 1,
                    bottom_m: b,
                    top_m: t,
                    rows: g.height_px,
                    cell_m: r,
                    origin_m: g.origin_y_m,
                });
            }
            let f = (0..g.width_px)
                .map(|col| rows.iter().filter(|&&row| map.get(col, row)).count() as f64 / rows.len() as f64)
                .collect();
            bands_m.push((b, t));
            fractions.push(f);
        }
        Ok(Self {
            x0_m: g.origin_x_m,
            cell_m: r,
            bands_m,
            fractions,
        })
    }

    /// The zones of `layout` cut out of the cells of `depth` whose nearest surface lies within
    /// the canopy band `band_m` (near, far; metres, [`DepthWall::in_band`]): per column, the
    /// fraction of the zone a perfect depth sensor would call canopy, whatever the surface is.
    pub fn from_depth(depth: &DepthWall, band_m: (f64, f64), layout: &ZoneLayout) -> Result<Self, TruthError> {
        Self::from_wall(&depth.in_band(band_m.0, band_m.1)?, layout)
    }

    /// A truth given column by column: column `c` of every nozzle covers
    /// `x0_m + c·cell_m ..< x0_m + (c + 1)·cell_m`; `bands_m[n]` is nozzle `n`'s height band
    /// (bottom, top), `fractions[n][c]` its leaf fraction `0 ..= 1`.
    pub fn from_fractions(
        x0_m: f64,
        cell_m: f64,
        bands_m: Vec<(f64, f64)>,
        fractions: Vec<Vec<f64>>,
    ) -> Result<Self, TruthError> {
        check("x0_m", x0_m, -1e6, 1e6)?;
        check("cell_m", cell_m, 1e-4, 1.0)?;
        if bands_m.len() != fractions.len() || fractions.is_empty() {
            return Err(TruthError::Nozzles {
                what: "fractions",
                got: fractions.len(),
                expected: bands_m.len().max(1),
            });
        }
        let columns = fractions[0].len();
        check("columns", columns as f64, 1.0, 1e8)?;
        for (f, &(b, t)) in fractions.iter().zip(&bands_m) {
            check("columns", f.len() as f64, columns as f64, columns as f64)?;
            check("zone_top_m", t - b, 1e-6, 100.0)?;
            for &v in f {
                check("leaf_fraction", v, 0.0, 1.0)?;
            }
        }
        Ok(Self {
            x0_m,
            cell_m,
            bands_m,
            fractions,
        })
    }

    /// Number of nozzles.
    pub fn nozzles(&self) -> usize {
        self.fractions.len()
    }

    /// Nozzle index `n`'s height band (bottom, top), metres.
    ///
    /// # Panics
    /// If `n` is not below [`ZoneTruth::nozzles`].
    pub fn band_m(&self, n: usize) -> (f64, f64) {
        self.bands_m[n]
    }

    /// The wall positions the truth covers, metres.
    pub fn extent_m(&self) -> (f64, f64) {
        let cols = self.fractions[0].len();
        (self.x0_m, self.x0_m + cols as f64 * self.cell_m)
    }

    /// Width of one column, metres.
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// The mean true leaf fraction of nozzle index `n`'s zone over `a_m ..< b_m`, each column
    /// weighted by its overlap (0 outside the truth; the fraction at `a_m` when `b_m <= a_m`).
    pub fn mean_fraction(&self, n: usize, a_m: f64, b_m: f64) -> f64 {
        if b_m <= a_m {
            return self.fraction(n, a_m);
        }
        let c = self.cell_m;
        let first = ((a_m - self.x0_m) / c).floor() as i64;
        let last = ((b_m - self.x0_m) / c).ceil() as i64;
        let mut sum = 0.0;
        for k in first..last {
            let (x0, x1) = (self.x0_m + k as f64 * c, self.x0_m + (k + 1) as f64 * c);
            let overlap = x1.min(b_m) - x0.max(a_m);
            if overlap > 0.0 {
                sum += overlap * self.fraction(n, 0.5 * (x0 + x1));
            }
        }
        sum / (b_m - a_m)
    }

    /// The true leaf fraction of nozzle index `n`'s zone at `x_m` (0 outside the truth, and for
    /// a nozzle that does not exist).
    pub fn fraction(&self, n: usize, x_m: f64) -> f64 {
        let Some(f) = self.fractions.get(n) else {
            return 0.0;
        };
        let c = ((x_m - self.x0_m) / self.cell_m).floor();
        if c >= 0.0 && (c as usize) < f.len() {
            f[c as usize]
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zone_truth_cuts_the_wall_map_into_height_bands() {
        use crate::WallGeometry;
        // 3 columns × 4 rows of 0.25 m from the ground: leaf in the top row, and row 2 of col 1.
        let g = WallGeometry::new(3, 4, 0.0, 0.0, 0.25).unwrap();
        #[rustfmt::skip]
        let leaves = vec![
            true, true, true,
            false, false, false,
            false, true, false,
            false, false, false,
        ];
        let map = WallMap::from_leaves(g, leaves).unwrap();
        let layout = ZoneLayout {
            nozzles: 2,
            bottom_m: 0.0,
            top_m: 1.0,
        };
        let t = ZoneTruth::from_wall(&map, &layout).unwrap();
        assert_eq!(
            (t.fraction(0, 0.1), t.fraction(0, 0.3), t.fraction(1, 0.6)),
            (0.0, 0.5, 0.5)
        );
        assert_eq!(t.extent_m(), (0.0, 0.75));
        let fine = ZoneLayout { nozzles: 8, ..layout };
        assert!(matches!(
            ZoneTruth::from_wall(&map, &fine),
            Err(TruthError::EmptyZone { .. })
        ));
    }
}
