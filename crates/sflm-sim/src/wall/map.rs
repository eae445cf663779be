//! Leaf maps in wall coordinates: the ground truth's shape, and what every sensor under test is
//! drawn into.
//!
//! A [`WallMap`] is a binary image of the leaf wall: x along the row in the direction of travel,
//! height above the ground, 1 cm per pixel by default (the paper's maps, §4: "about 1 cm per
//! pixel"). It lives in the simulator because the simulator draws the truth
//! ([`crate::truth_wall`]) and the recording reader returns it
//! ([`crate::recording::Recording::gt_wall`]); `sflm-eval` compares maps of the same
//! [`WallGeometry`] pixel by pixel.

use std::fmt;

use image::{GrayImage, ImageBuffer, Luma};

use sflm_core::check_range;

use crate::error::SimError;

/// Resolution of the paper's wall maps: about 1 cm per pixel (§4).
pub const DEFAULT_RESOLUTION_M: f64 = 0.01;

/// Largest width or height of a wall map, pixels (2²⁰: 10 km of row at 1 cm per pixel).
pub const MAX_WALL_PX: usize = 1 << 20;

/// Where a wall map lies on the wall and how fine its pixels are.
///
/// Pixel `(col, row)` covers `x ∈ [origin_x_m + col·r, origin_x_m + (col + 1)·r)` along the row
/// and height `∈ [origin_y_m + (height_px − 1 − row)·r, origin_y_m + (height_px − row)·r)`, with
/// `r = resolution_m`: column 0 is the start of the row, **row 0 the top of the wall** (so the
/// map reads like an image of the wall), and `(origin_x_m, origin_y_m)` is the lower-left corner
/// of the map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallGeometry {
    /// Pixels along the row.
    pub width_px: usize,
    /// Pixels along the height.
    pub height_px: usize,
    /// Position along the row of the map's left edge, metres.
    pub origin_x_m: f64,
    /// Height above the ground of the map's bottom edge, metres.
    pub origin_y_m: f64,
    /// Side of one pixel, metres.
    pub resolution_m: f64,
}

impl WallGeometry {
    /// A geometry, checked: sizes `1 ..= MAX_WALL_PX`, a finite origin, `1e-4 <= resolution_m <= 1`.
    pub fn new(
        width_px: usize,
        height_px: usize,
        origin_x_m: f64,
        origin_y_m: f64,
        resolution_m: f64,
    ) -> Result<Self, SimError> {
        for (name, v) in [("width_px", width_px), ("height_px", height_px)] {
            check_range(name, v as f64, 1.0, MAX_WALL_PX as f64)?;
        }
        for (name, v) in [("origin_x_m", origin_x_m), ("origin_y_m", origin_y_m)] {
            check_range(name, v, f64::MIN, f64::MAX)?;
        }
        check_range("resolution_m", resolution_m, 1e-4, 1.0)?;
        Ok(Self {
            width_px,
            height_px,
            origin_x_m,
            origin_y_m,
            resolution_m,
        })
    }

    /// The smallest map at `resolution_m` covering `x0_m ..x1_m` along the row and heights
    /// `y0_m .. y1_m` (origin at `(x0_m, y0_m)`; sizes rounded up).
    pub fn covering(x0_m: f64, x1_m: f64, y0_m: f64, y1_m: f64, resolution_m: f64) -> Result<Self, SimError> {
        let cols = ((x1_m - x0_m) / resolution_m).ceil();
        let rows = ((y1_m - y0_m) / resolution_m).ceil();
        let size = |name, v: f64| check_range(name, v, 1.0, MAX_WALL_PX as f64).map(|()| v as usize);
        Self::new(
            size("width_px", cols)?,
            size("height_px", rows)?,
            x0_m,
            y0_m,
            resolution_m,
        )
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.width_px * self.height_px
    }

    /// Always false for a checked geometry (a map holds at least one pixel).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Wall coordinates `(x_m, height_m)` of the centre of pixel `(col, row)`.
    pub fn centre_m(&self, col: usize, row: usize) -> (f64, f64) {
        let r = self.resolution_m;
        (
            self.origin_x_m + (col as f64 + 0.5) * r,
            self.origin_y_m + (self.height_px as f64 - row as f64 - 0.5) * r,
        )
    }

    /// The pixel `(col, row)` that covers wall point `(x_m, height_m)`, or `None` outside the map.
    pub fn pixel_at_m(&self, x_m: f64, height_m: f64) -> Option<(usize, usize)> {
        let c = ((x_m - self.origin_x_m) / self.resolution_m).floor();
        let up = ((height_m - self.origin_y_m) / self.resolution_m).floor();
        if !(c >= 0.0 && c < self.width_px as f64 && up >= 0.0 && up < self.height_px as f64) {
            return None;
        }
        Some((c as usize, self.height_px - 1 - up as usize))
    }

    /// True when both geometries have the same size and, to a thousandth of a pixel, the same
    /// origin and resolution.
    pub fn same_as(&self, other: &WallGeometry) -> bool {
        let tol = 1e-3 * self.resolution_m.min(other.resolution_m);
        self.width_px == other.width_px
            && self.height_px == other.height_px
            && (self.origin_x_m - other.origin_x_m).abs() <= tol
            && (self.origin_y_m - other.origin_y_m).abs() <= tol
            && (self.resolution_m - other.resolution_m).abs() * self.width_px.max(self.height_px) as f64 <= tol
    }
}

impl fmt::Display for WallGeometry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}x{} px at {} m/px from ({} m, {} m)",
            self.width_px, self.height_px, self.resolution_m, self.origin_x_m, self.origin_y_m
        )
    }
}

/// A binary leaf map of the wall: `true` where the map says "leaf".
///
/// Pixels are stored row-major, row 0 at the top of the wall (see [`WallGeometry`]).
#[derive(Debug, Clone, PartialEq)]
pub struct WallMap {
    geometry: WallGeometry,
    leaves: Vec<bool>,
}

impl WallMap {
    /// A map of `geometry` that says "no leaf" everywhere: the state of a sensor's map before any
    /// sample is drawn into it (unmeasured wall counts as no leaf, as on the paper's bench).
    pub fn new(geometry: WallGeometry) -> Self {
        Self {
            geometry,
            leaves: vec![false; geometry.len()],
        }
    }

    /// A map from row-major leaf flags, `geometry.len()` of them.
    pub fn from_leaves(geometry: WallGeometry, leaves: Vec<bool>) -> Result<Self, SimError> {
        if leaves.len() != geometry.len() {
            return Err(SimError::BufferSize {
                what: "wall map",
                len: leaves.len(),
                needed: geometry.len(),
                width: geometry.width_px,
                height: geometry.height_px,
            });
        }
        Ok(Self { geometry, leaves })
    }

    /// A map from an 8-bit mask of the same size: leaf where the value is `>= 128`.
    ///
    /// The recording's `gt/` masks (255 leaf, 0 not) read as they are. A `--mask-out` mask
    /// (255 canopy, 128 not analysed, 0 no canopy) would read "not analysed" as leaf: map 128 to 0
    /// first to count unanalysed wall as "no leaf", as the bench does.
    pub fn from_gray(geometry: WallGeometry, mask: &GrayImage) -> Result<Self, SimError> {
        let (w, h) = (mask.width() as usize, mask.height() as usize);
        if (w, h) != (geometry.width_px, geometry.height_px) {
            return Err(SimError::BufferSize {
                what: "leaf mask",
                len: w * h,
                needed: geometry.len(),
                width: geometry.width_px,
                height: geometry.height_px,
            });
        }
        Ok(Self {
            geometry,
            leaves: mask.as_raw().iter().map(|&v| v >= 128).collect(),
        })
    }

    /// The map as an 8-bit mask: 255 leaf, 0 no leaf.
    pub fn to_gray(&self) -> GrayImage {
        let g = &self.geometry;
        let data = self.leaves.iter().map(|&l| if l { 255 } else { 0 }).collect();
        // The buffer holds exactly width × height bytes by construction.
        GrayImage::from_raw(g.width_px as u32, g.height_px as u32, data).unwrap_or_default()
    }

    /// The geometry.
    pub fn geometry(&self) -> &WallGeometry {
        &self.geometry
    }

    /// Every pixel, row-major, row 0 at the top.
    pub fn leaves(&self) -> &[bool] {
        &self.leaves
    }

    /// Every pixel for writing.
    pub fn leaves_mut(&mut self) -> &mut [bool] {
        &mut self.leaves
    }

    /// Pixel `(col, row)`.
    ///
    /// # Panics
    /// If `(col, row)` is outside the map.
    pub fn get(&self, col: usize, row: usize) -> bool {
        assert!(col < self.geometry.width_px && row < self.geometry.height_px);
        self.leaves[row * self.geometry.width_px + col]
    }

    /// Sets pixel `(col, row)`.
    ///
    /// # Panics
    /// If `(col, row)` is outside the map.
    pub fn set(&mut self, col: usize, row: usize, leaf: bool) {
        assert!(col < self.geometry.width_px && row < self.geometry.height_px);
        self.leaves[row * self.geometry.width_px + col] = leaf;
    }

    /// Sets every pixel whose centre lies in the wall rectangle `x0_m ..x1_m` × `y0_m .. y1_m`
    /// (half-open, metres) to `leaf`, clipped to the map; returns how many pixels it set.
    ///
    /// This is the footprint model for samples: a beam spot, a depth pixel or a canopy cell is
    /// the rectangle it covers on the wall plane. A rectangle thinner than a pixel that contains
    /// no pixel centre still sets the pixel under its own centre, so a point-like sample is never
    /// lost.
    pub fn fill_rect_m(&mut self, x0_m: f64, x1_m: f64, y0_m: f64, y1_m: f64, leaf: bool) -> usize {
        let g = self.geometry;
        if !(x0_m.is_finite() && x1_m.is_finite() && y0_m.is_finite() && y1_m.is_finite()) {
            return 0;
        }
        let r = g.resolution_m;
        // Columns whose centre origin + (c + 0.5) r lies in [x0, x1): c >= (x0 - origin)/r - 0.5.
        let col_range = |a: f64, b: f64, n: usize| {
            let lo = ((a / r) - 0.5).ceil().max(0.0);
            let hi = ((b / r) - 0.5).ceil().min(n as f64);
            (lo as usize, hi.max(lo) as usize)
        };
        let (c0, c1) = col_range(x0_m - g.origin_x_m, x1_m - g.origin_x_m, g.width_px);
        // Rows counted from the bottom, then flipped.
        let (u0, u1) = col_range(y0_m - g.origin_y_m, y1_m - g.origin_y_m, g.height_px);
        if c0 >= c1 || u0 >= u1 {
            return match g.pixel_at_m((x0_m + x1_m) / 2.0, (y0_m + y1_m) / 2.0) {
                Some((c, row)) if x1_m >= x0_m && y1_m >= y0_m => {
                    self.set(c, row, leaf);
                    1
                }
                _ => 0,
            };
        }
        for u in u0..u1 {
            let row = g.height_px - 1 - u;
            self.leaves[row * g.width_px + c0..row * g.width_px + c1].fill(leaf);
        }
        (u1 - u0) * (c1 - c0)
    }

    /// Number of leaf pixels.
    pub fn leaf_count(&self) -> usize {
        self.leaves.iter().filter(|&&l| l).count()
    }
}

/// What a perfect depth sensor looking along +z sees on the wall: at every cell of a
/// [`WallGeometry`], the distance (z) of the nearest surface, whatever it is (leaf, shoot,
/// trunk, cordon, wire, post, the next row, the lab's backdrop), in millimetres; 0 where the ray
/// meets nothing.
///
/// Millimetres, as the RGB-D frames store depth, so that the recording's `gt_depth_wall.png`
/// (16-bit grey) and the map in memory are the same numbers. [`DepthWall::in_band`] turns it
/// into the wall map a depth threshold gives: the depth oracle of `sflm run` and `sflm eval
/// spray` is the decision rule on that map.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthWall {
    geometry: WallGeometry,
    depth_mm: Vec<u16>,
}

impl DepthWall {
    /// A depth map from row-major millimetres, `geometry.len()` of them (0: nothing seen).
    pub fn new(geometry: WallGeometry, depth_mm: Vec<u16>) -> Result<Self, SimError> {
        if depth_mm.len() != geometry.len() {
            return Err(SimError::BufferSize {
                what: "depth wall",
                len: depth_mm.len(),
                needed: geometry.len(),
                width: geometry.width_px,
                height: geometry.height_px,
            });
        }
        Ok(Self { geometry, depth_mm })
    }

    /// A depth map from a 16-bit grey image of the same size, millimetres.
    pub fn from_gray16(geometry: WallGeometry, image: &ImageBuffer<Luma<u16>, Vec<u16>>) -> Result<Self, SimError> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        if (w, h) != (geometry.width_px, geometry.height_px) {
            return Err(SimError::BufferSize {
                what: "depth wall image",
                len: w * h,
                needed: geometry.len(),
                width: geometry.width_px,
                height: geometry.height_px,
            });
        }
        Self::new(geometry, image.as_raw().clone())
    }

    /// The geometry.
    pub fn geometry(&self) -> &WallGeometry {
        &self.geometry
    }

    /// Every cell's depth, millimetres, row-major, row 0 at the top (0: nothing seen).
    pub fn depth_mm(&self) -> &[u16] {
        &self.depth_mm
    }

    /// The wall map of the cells whose nearest surface lies within `near_m ..= far_m`: what a
    /// double depth threshold on a perfect depth sensor marks as canopy. The band must satisfy
    /// `0 <= near_m <= far_m`, both finite; it is taken in whole millimetres rounded outwards,
    /// so that a surface the band holds is not lost to the rounding of its depth (a cell that
    /// sees nothing, 0, is never in it; one beyond 65.535 m is stored as 65.535 m).
    pub fn in_band(&self, near_m: f64, far_m: f64) -> Result<WallMap, SimError> {
        check_range("near_m", near_m, 0.0, f64::MAX)?;
        check_range("far_m", far_m, near_m, f64::MAX)?;
        let mm = |m: f64| m.clamp(0.0, u16::MAX as f64) as u16;
        let band_mm = mm((near_m * 1000.0).floor()).max(1)..=mm((far_m * 1000.0).ceil());
        let on = self.depth_mm.iter().map(|d| band_mm.contains(d)).collect();
        WallMap::from_leaves(self.geometry, on)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{geometry as geom, wall_map as map};

    #[test]
    fn bad_geometry_is_refused_with_its_name() {
        let e = WallGeometry::new(10, 10, 0.0, 0.0, 0.0).unwrap_err();
        assert!(e.to_string().contains("resolution_m 0"), "{e}");
        assert!(matches!(
            WallGeometry::new(0, 10, 0.0, 0.0, 0.01),
            Err(SimError::Parameter(sflm_core::OutOfRange { name: "width_px", .. }))
        ));
        assert!(WallGeometry::new(1, 1, f64::NAN, 0.0, 0.01).is_err());
        assert!(WallGeometry::covering(0.0, -1.0, 0.0, 1.0, 0.01).is_err());
    }

    #[test]
    fn pixels_and_wall_coordinates_agree() {
        let g = WallGeometry::covering(1.0, 8.0, 0.2, 1.7, 0.01).unwrap();
        assert_eq!((g.width_px, g.height_px), (700, 150));
        // Row 0 is the top of the wall.
        assert_eq!(g.pixel_at_m(1.005, 1.695), Some((0, 0)));
        assert_eq!(g.pixel_at_m(1.005, 0.205), Some((0, 149)));
        assert_eq!(g.pixel_at_m(0.999, 1.0), None);
        assert_eq!(g.pixel_at_m(8.0, 1.0), None);
        let (x, y) = g.centre_m(10, 20);
        assert_eq!(g.pixel_at_m(x, y), Some((10, 20)));
    }

    #[test]
    fn footprints_fill_the_pixels_they_cover() {
        let mut m = WallMap::new(geom(10, 10));
        // 3 cm × 2 cm spot at x 0.02..0.05, height 0.00..0.02: columns 2..5, bottom two rows.
        assert_eq!(m.fill_rect_m(0.02, 0.05, 0.0, 0.02, true), 6);
        assert!(m.get(2, 9) && m.get(4, 8) && !m.get(5, 9) && !m.get(2, 7));
        // A point-like sample still marks the pixel under it.
        let mut p = WallMap::new(geom(10, 10));
        assert_eq!(p.fill_rect_m(0.0551, 0.0552, 0.0551, 0.0552, true), 1);
        assert!(p.get(5, 4));
        // Clipped at the map's edges.
        let mut c = WallMap::new(geom(10, 10));
        assert_eq!(c.fill_rect_m(-1.0, 0.015, -1.0, 5.0, true), 10, "one column, every row");
        assert_eq!(c.fill_rect_m(f64::NAN, 1.0, 0.0, 1.0, true), 0);
    }

    #[test]
    fn gray_masks_round_trip() {
        let m = map(3, 2, &["#..", ".##"]);
        let g = m.to_gray();
        assert_eq!(g.as_raw(), &[255, 0, 0, 0, 255, 255]);
        assert_eq!(WallMap::from_gray(*m.geometry(), &g).unwrap(), m);
        assert!(WallMap::from_gray(geom(2, 2), &g).is_err());
    }
    #[test]
    fn buffers_of_the_wrong_size_are_refused() {
        assert!(WallMap::from_leaves(geom(2, 2), vec![false; 3]).is_err());
        assert!(DepthWall::new(geom(2, 2), vec![0; 5]).is_err());
    }

    #[test]
    fn a_depth_wall_in_a_band_marks_the_cells_whose_nearest_surface_lies_in_it() {
        // Nothing, in front of the band, its two edges, behind it.
        let d = DepthWall::new(geom(5, 1), vec![0, 899, 900, 1100, 1101]).unwrap();
        let m = d.in_band(0.9, 1.1).unwrap();
        assert_eq!(m.leaves(), &[false, false, true, true, false]);
        let image = ImageBuffer::<Luma<u16>, _>::from_raw(5, 1, d.depth_mm().to_vec()).unwrap();
        assert_eq!(DepthWall::from_gray16(*d.geometry(), &image).unwrap(), d);
        assert!(DepthWall::from_gray16(geom(4, 1), &image).is_err());
        assert!(matches!(
            d.in_band(1.2, 1.1),
            Err(SimError::Parameter(sflm_core::OutOfRange { name: "far_m", .. }))
        ));
        assert!(matches!(
            d.in_band(f64::NAN, 1.1),
            Err(SimError::Parameter(sflm_core::OutOfRange { name: "near_m", .. }))
        ));
        // A band from 0 never holds "nothing"; one past the millimetres' range holds their end.
        assert_eq!(
            d.in_band(0.0, 0.95).unwrap().leaves(),
            &[false, true, true, false, false]
        );
        let far = DepthWall::new(geom(2, 1), vec![0, u16::MAX]).unwrap();
        assert_eq!(far.in_band(60.0, 100.0).unwrap().leaves(), &[false, true]);
    }
}
