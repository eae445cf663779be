//! [`Votes`]: area-weighted leaf votes over a wall geometry — a wall cell is leaf when leaf
//! footprints cover more than half of it and more than half of the footprint area on it.

use crate::{WallGeometry, WallMap};

/// Area-weighted leaf votes over a wall geometry (see the module docs).
#[derive(Debug, Clone)]
pub struct Votes {
    geometry: WallGeometry,
    leaf: Vec<f32>,
    total: Vec<f32>,
}

impl Votes {
    /// No votes yet.
    pub fn new(geometry: WallGeometry) -> Self {
        Self {
            geometry,
            leaf: vec![0.0; geometry.len()],
            total: vec![0.0; geometry.len()],
        }
    }

    /// A footprint `[x0, x1) × [y0, y1)` metres (x along the row, y height), leaf or not; each
    /// cell it overlaps gets the overlapping area. Empty or non-finite rectangles are ignored.
    pub fn add_rect(&mut self, x0_m: f64, x1_m: f64, y0_m: f64, y1_m: f64, leaf: bool) {
        let g = self.geometry;
        let r = g.resolution_m;
        let (fx0, fx1) = ((x0_m - g.origin_x_m) / r, (x1_m - g.origin_x_m) / r);
        let (fy0, fy1) = ((y0_m - g.origin_y_m) / r, (y1_m - g.origin_y_m) / r);
        if !(fx0.is_finite() && fx1.is_finite() && fy0.is_finite() && fy1.is_finite() && fx1 > fx0 && fy1 > fy0) {
            return;
        }
        let (w, h) = (g.width_px as f64, g.height_px as f64);
        let (c0, c1) = (fx0.floor().max(0.0), fx1.ceil().min(w));
        let (u0, u1) = (fy0.floor().max(0.0), fy1.ceil().min(h));
        if c0 >= c1 || u0 >= u1 {
            return;
        }
        let (c0, c1, u0, u1) = (c0 as usize, c1 as usize, u0 as usize, u1 as usize);
        for u in u0..u1 {
            let wy = (fy1.min(u as f64 + 1.0) - fy0.max(u as f64)) as f32;
            if wy <= 0.0 {
                continue;
            }
            let row = g.height_px - 1 - u;
            for c in c0..c1 {
                let wx = (fx1.min(c as f64 + 1.0) - fx0.max(c as f64)) as f32;
                if wx <= 0.0 {
                    continue;
                }
                let i = row * g.width_px + c;
                self.total[i] += wx * wy;
                if leaf {
                    self.leaf[i] += wx * wy;
                }
            }
        }
    }

    /// The map: leaf where the leaf area is more than half of the cell's area and of the area
    /// covered (overlapping footprints vote); the part of a cell no footprint covers counts as
    /// "no leaf", and a cell nothing covers is no leaf.
    pub fn to_map(&self) -> WallMap {
        let leaves = self
            .leaf
            .iter()
            .zip(&self.total)
            .map(|(&l, &t)| 2.0 * l > t.max(1.0))
            .collect();
        WallMap::from_leaves(self.geometry, leaves).unwrap_or_else(|_| WallMap::new(self.geometry))
    }

    /// Fraction of cells with any measurement, `0..=1`.
    pub fn coverage(&self) -> f64 {
        self.total.iter().filter(|&&t| t > 0.0).count() as f64 / self.total.len().max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn votes_take_the_majority_of_the_area() {
        let g = WallGeometry::new(4, 2, 0.0, 0.0, 0.01).unwrap();
        let mut v = Votes::new(g);
        // Leaf over the whole first two columns, then a smaller "no leaf" over column 1.
        v.add_rect(0.0, 0.02, 0.0, 0.02, true);
        v.add_rect(0.01, 0.015, 0.0, 0.02, false);
        v.add_rect(0.015, 0.02, 0.0, 0.02, false);
        v.add_rect(0.01, 0.02, 0.0, 0.02, false);
        let m = v.to_map();
        assert!(m.get(0, 0) && m.get(0, 1));
        assert!(!m.get(1, 0), "one leaf area against two of no leaf");
        assert!(!m.get(2, 0) && !m.get(3, 1), "unmeasured cells are no leaf");
        assert!((v.coverage() - 0.5).abs() < 1e-12);
        v.add_rect(f64::NAN, 1.0, 0.0, 1.0, true);
        v.add_rect(0.03, 0.02, 0.0, 1.0, true);
        assert_eq!(v.to_map(), m, "empty and non-finite footprints are ignored");
    }
}
