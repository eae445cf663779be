//! Nozzle zones: which image rows each nozzle sprays, and the leaf fraction of each zone.
//!
//! The nozzles are stacked along the wall height. With a pinhole camera looking perpendicularly
//! at a wall `D` metres away, from a height `h`, image row `v` (pixels, down) sees the height
//! `y = h − (v − cy)·D/f` (metres, up), so the height `y` is on row `v = cy + (h − y)·f/D`.
//! Pixel row `i` covers `[i, i + 1)`, the convention of [`sflm_core::GridGeometry`].

use sflm_core::{CanopyMap, CanopyState, GridGeometry, Intrinsics, check_range};

use crate::error::Error;

/// Number of nozzles when none is given: the paper's prototype (§4.1, "up to ten equally spaced
/// nozzles along the height of the wall").
pub const DEFAULT_NOZZLES: usize = 10;

/// Most nozzles a controller drives.
pub const MAX_NOZZLES: usize = 64;

/// Where the camera is, relative to the ground and the wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mount {
    /// Height of the camera's optical centre above the ground, metres.
    pub camera_height_m: f64,
    /// Distance from the camera to the wall along the optical axis, metres.
    pub wall_distance_m: f64,
}

/// The part of the wall the nozzles cover, split into equal heights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZoneLayout {
    /// Number of nozzles, `1 ..= MAX_NOZZLES`.
    pub nozzles: usize,
    /// Height of the lowest nozzle zone's bottom edge, metres above the ground.
    pub bottom_m: f64,
    /// Height of the highest nozzle zone's top edge, metres above the ground.
    pub top_m: f64,
}

impl ZoneLayout {
    /// [`DEFAULT_NOZZLES`] nozzles over `bottom_m ..= top_m`.
    pub fn new(bottom_m: f64, top_m: f64) -> Self {
        Self {
            nozzles: DEFAULT_NOZZLES,
            bottom_m,
            top_m,
        }
    }
}

/// The image rows one nozzle sprays: `top_px ..< bottom_px`, continuous pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowSpan {
    /// First row (the zone's top edge, the higher on the wall).
    pub top_px: f64,
    /// One past the last row (the zone's bottom edge).
    pub bottom_px: f64,
}

impl RowSpan {
    /// True when `y_px` lies in `top_px ..< bottom_px`.
    pub fn contains(&self, y_px: f64) -> bool {
        self.top_px <= y_px && y_px < self.bottom_px
    }
}

/// The row span of every nozzle, nozzle 1 (index 0) the lowest on the wall.
///
/// Spans are clipped to the image. Explicit spans ([`Zones::from_rows`]) may overlap (jets
/// often do); one that lies entirely outside the image is refused, and one that holds no cell
/// centre of the canopy map is an error when its fractions are asked for. Spans from the
/// geometry ([`Zones::from_geometry`]) are the nozzles' own heights, so a nozzle whose height
/// lies beyond the image, or between its rows of cells (a zone thinner than the cell pitch, or
/// in the half footprint at the image's edge that no cell centre reaches), decides on the row
/// of cells nearest to its span: with many nozzles over a canopy a little taller than the
/// view, the top nozzles would otherwise have nothing to decide on.
#[derive(Debug, Clone, PartialEq)]
pub struct Zones {
    spans: Vec<RowSpan>,
    /// A zone that holds no cell centre decides on the nearest row of cells (geometry zones).
    nearest: bool,
}

impl Zones {
    /// Equal heights of the wall, mapped to rows through the pinhole model.
    ///
    /// Refused when every zone lies outside the image (the camera does not see the sprayed
    /// height at all: the camera height, the wall distance or the heights are wrong); a zone
    /// beyond the image while others are in it decides on the nearest row of cells (see
    /// [`Zones`]).
    pub fn from_geometry(intrinsics: &Intrinsics, mount: &Mount, layout: &ZoneLayout) -> Result<Self, Error> {
        check_range("nozzles", layout.nozzles as f64, 1.0, MAX_NOZZLES as f64)?;
        check_range("camera_height_m", mount.camera_height_m, 0.0, 100.0)?;
        check_range("wall_distance_m", mount.wall_distance_m, 0.01, 100.0)?;
        check_range("wall_bottom_m", layout.bottom_m, 0.0, 100.0)?;
        // The top must lie above the bottom; the range names the bottom as the least value.
        check_range("wall_top_m", layout.top_m, layout.bottom_m + 1e-3, 100.0)?;
        // Equal heights, nozzle 1 the lowest, cut as everywhere else (`sflm_core::height_bands`):
        // a zone's top is exactly the next zone's bottom, so no cell centre on an edge can count
        // in both (a zone's top computed as `low + step` differed from the next bottom by an ulp
        // for about a quarter of the zones).
        let spans: Vec<RowSpan> = sflm_core::height_bands(layout.bottom_m, layout.top_m, layout.nozzles)
            .map(|(low_m, high_m)| RowSpan {
                top_px: row_of_height(intrinsics, mount, high_m),
                bottom_px: row_of_height(intrinsics, mount, low_m),
            })
            .collect();
        let h = intrinsics.height_px as f64;
        let outside = |span: &RowSpan| span.bottom_px <= 0.0 || span.top_px >= h;
        if !spans.iter().all(outside) {
            // Beyond the image: an empty span on the nearer edge, whose nearest cells are the
            // edge's row.
            let spans = spans
                .into_iter()
                .map(|span| RowSpan {
                    top_px: span.top_px.clamp(0.0, h),
                    bottom_px: span.bottom_px.clamp(0.0, h),
                })
                .collect();
            return Ok(Self { spans, nearest: true });
        }
        Self::clipped(spans, intrinsics.height_px)
    }

    /// Explicit spans, `spans[0]` for nozzle 1 (the lowest), in an image `height_px` rows high.
    pub fn from_rows(spans: &[RowSpan], height_px: usize) -> Result<Self, Error> {
        check_range("nozzles", spans.len() as f64, 1.0, MAX_NOZZLES as f64)?;
        for span in spans {
            check_range("zone_top_px", span.top_px, f64::MIN, f64::MAX)?;
            check_range("zone_bottom_px", span.bottom_px, span.top_px + 1e-9, f64::MAX)?;
        }
        Self::clipped(spans.to_vec(), height_px)
    }

    fn clipped(mut spans: Vec<RowSpan>, height_px: usize) -> Result<Self, Error> {
        let h = height_px as f64;
        for (i, span) in spans.iter_mut().enumerate() {
            if span.bottom_px <= 0.0 || span.top_px >= h {
                return Err(Error::ZoneOutsideImage {
                    nozzle: i + 1,
                    top_px: span.top_px,
                    bottom_px: span.bottom_px,
                    height_px,
                });
            }
            span.top_px = span.top_px.max(0.0);
            span.bottom_px = span.bottom_px.min(h);
        }
        Ok(Self { spans, nearest: false })
    }

    /// Number of nozzles.
    pub fn len(&self) -> usize {
        self.spans.len()
    }

    /// True when there is no nozzle (never, for zones built by this type's constructors).
    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    /// The spans, index 0 for nozzle 1 (the lowest).
    pub fn spans(&self) -> &[RowSpan] {
        &self.spans
    }

    /// Leaf fraction `0..=1` of every zone: of the map's cells whose centre row falls in the
    /// zone, the fraction that are [`CanopyState::Canopy`] (`Unknown` cells count as not canopy).
    ///
    /// `out` receives one value per nozzle, `out[0]` for nozzle 1.
    pub fn leaf_fractions(&self, map: &CanopyMap, out: &mut [f64]) -> Result<(), Error> {
        self.fractions(map.geometry(), map.states(), map.covers(), 0..map.geometry().cols, out)
    }

    /// [`Zones::leaf_fractions`] over the map's cell columns `cols` only (clamped to the map):
    /// the slice of the band that looks at one stretch of wall.
    pub fn leaf_fractions_in(
        &self,
        map: &CanopyMap,
        cols: std::ops::Range<usize>,
        out: &mut [f64],
    ) -> Result<(), Error> {
        self.fractions(map.geometry(), map.states(), map.covers(), cols, out)
    }

    /// [`Zones::leaf_fractions`] over a grid and its row-major states, for maps built elsewhere.
    pub fn leaf_fractions_of(
        &self,
        geometry: &GridGeometry,
        states: &[CanopyState],
        out: &mut [f64],
    ) -> Result<(), Error> {
        self.fractions(geometry, states, None, 0..geometry.cols, out)
    }

    fn fractions(
        &self,
        geometry: &GridGeometry,
        states: &[CanopyState],
        covers: Option<&[f32]>,
        cols: std::ops::Range<usize>,
        out: &mut [f64],
    ) -> Result<(), Error> {
        let cols = cols.start.min(geometry.cols)..cols.end.min(geometry.cols);
        let covers = covers.filter(|c| c.len() == states.len());
        if states.len() != geometry.len() {
            return Err(Error::Length {
                what: "canopy_states",
                got: states.len(),
                expected: geometry.len(),
            });
        }
        if out.len() != self.spans.len() {
            return Err(Error::Length {
                what: "leaf_fractions",
                got: out.len(),
                expected: self.spans.len(),
            });
        }
        for (i, (span, out)) in self.spans.iter().zip(out.iter_mut()).enumerate() {
            let (mut cells, mut canopy) = (0usize, 0.0f64);
            let mut count = |row: usize| {
                let range = row * geometry.cols + cols.start..row * geometry.cols + cols.end;
                cells += range.len();
                canopy += match covers {
                    Some(covers) => covers[range].iter().map(|&c| f64::from(c)).sum::<f64>(),
                    None => states[range].iter().filter(|&&s| s == CanopyState::Canopy).count() as f64,
                };
            };
            let mut seen = false;
            if geometry.cols > 0 {
                // Only the rows around the span are tested (the test itself decides, so the
                // window is one row wider on each side than the span's rounding needs).
                let (first, pitch) = (f64::from(geometry.first_y_px), f64::from(geometry.pitch_y_px));
                let window = if pitch > 0.0 {
                    let row_at = |y: f64| ((y - first) / pitch).floor().clamp(0.0, geometry.rows as f64) as usize;
                    row_at(span.top_px).saturating_sub(1)..(row_at(span.bottom_px) + 2).min(geometry.rows)
                } else {
                    0..geometry.rows
                };
                for row in window {
                    let y = geometry.first_y_px as f64 + row as f64 * geometry.pitch_y_px as f64;
                    if span.contains(y) {
                        seen = true;
                        count(row);
                    }
                }
                if !seen && self.nearest && geometry.rows > 0 {
                    // The row of cells whose centre is nearest the span's middle.
                    let middle = 0.5 * (span.top_px + span.bottom_px);
                    let pitch = f64::from(geometry.pitch_y_px).max(f64::MIN_POSITIVE);
                    let row = ((middle - f64::from(geometry.first_y_px)) / pitch).round();
                    let row = row.clamp(0.0, (geometry.rows - 1) as f64) as usize;
                    count(row);
                }
            }
            if cells == 0 {
                return Err(Error::EmptyZone {
                    nozzle: i + 1,
                    top_px: span.top_px,
                    bottom_px: span.bottom_px,
                    rows: geometry.rows,
                    first_y_px: geometry.first_y_px,
                    pitch_y_px: geometry.pitch_y_px,
                });
            }
            *out = canopy / cells as f64;
        }
        Ok(())
    }
}

/// Image row `v = cy + (h − y)·f/D` on which the wall height `height_m` appears.
pub fn row_of_height(intrinsics: &Intrinsics, mount: &Mount, height_m: f64) -> f64 {
    intrinsics.cy_px + (mount.camera_height_m - height_m) * intrinsics.focal_px / mount.wall_distance_m
}

/// Wall height `y = h − (v − cy)·D/f` seen on image row `row_px`.
pub fn height_of_row(intrinsics: &Intrinsics, mount: &Mount, row_px: f64) -> f64 {
    mount.camera_height_m - (row_px - intrinsics.cy_px) * mount.wall_distance_m / intrinsics.focal_px
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adjacent_zones_from_the_geometry_share_their_edge_exactly() {
        let k = Intrinsics::new(457.0, 240.0, 320.0, 480, 640).unwrap();
        let mount = Mount {
            camera_height_m: 1.25,
            wall_distance_m: 1.5,
        };
        for nozzles in [3, 7, 10, 13, 64] {
            let layout = ZoneLayout {
                nozzles,
                bottom_m: 0.8,
                top_m: 2.1,
            };
            let z = Zones::from_geometry(&k, &mount, &layout).unwrap();
            for w in z.spans().windows(2) {
                assert_eq!(w[0].top_px, w[1].bottom_px, "{nozzles} nozzles");
            }
        }
    }

    // f = 400 px, cy = 240 px, camera 1.0 m high, wall 1.6 m away: 250 px per metre of wall.
    fn camera() -> (Intrinsics, Mount) {
        (
            Intrinsics::new(400.0, 320.0, 240.0, 640, 480).unwrap(),
            Mount {
                camera_height_m: 1.0,
                wall_distance_m: 1.6,
            },
        )
    }

    #[test]
    fn rows_of_a_known_geometry() {
        let (k, m) = camera();
        assert_eq!(row_of_height(&k, &m, 1.0), 240.0);
        assert_eq!(row_of_height(&k, &m, 0.6), 340.0);
        assert!((height_of_row(&k, &m, 340.0) - 0.6).abs() < 1e-12);
        // 0.4 ..= 1.4 m in 4 nozzles of 0.25 m = 62.5 px each; nozzle 1 the lowest (largest rows).
        let layout = ZoneLayout {
            nozzles: 4,
            bottom_m: 0.4,
            top_m: 1.4,
        };
        let z = Zones::from_geometry(&k, &m, &layout).unwrap();
        let want = [(327.5, 390.0), (265.0, 327.5), (202.5, 265.0), (140.0, 202.5)];
        assert_eq!(z.len(), 4);
        for (span, (top, bottom)) in z.spans().iter().zip(want) {
            assert!(
                (span.top_px - top).abs() < 1e-9 && (span.bottom_px - bottom).abs() < 1e-9,
                "{span:?}"
            );
        }
        assert_eq!(
            Zones::from_geometry(&k, &m, &ZoneLayout::new(0.4, 1.4)).unwrap().len(),
            10
        );
    }

    #[test]
    fn zones_are_clipped_to_the_image_and_refused_outside_it() {
        let (k, m) = camera();
        // 0.0 m is row 490, below the 480-row image: nozzle 1 is clipped.
        let z = Zones::from_geometry(&k, &m, &ZoneLayout::new(0.0, 1.0)).unwrap();
        assert_eq!(z.spans()[0].bottom_px, 480.0);
        // A wall starting at 2.0 m lies above row 0.
        let layout = ZoneLayout {
            nozzles: 2,
            bottom_m: 2.0,
            top_m: 3.0,
        };
        assert!(matches!(
            Zones::from_geometry(&k, &m, &layout),
            Err(Error::ZoneOutsideImage { nozzle: 1, .. })
        ));
    }

    #[test]
    fn parameters_are_checked() {
        let (k, m) = camera();
        let bad = |layout: ZoneLayout| Zones::from_geometry(&k, &m, &layout).unwrap_err();
        assert!(matches!(
            bad(ZoneLayout {
                nozzles: 0,
                ..ZoneLayout::new(0.4, 1.4)
            }),
            Error::Parameter(sflm_core::OutOfRange { name: "nozzles", .. })
        ));
        assert!(matches!(
            bad(ZoneLayout::new(1.4, 0.4)),
            Error::Parameter(sflm_core::OutOfRange { name: "wall_top_m", .. })
        ));
        let m0 = Mount {
            wall_distance_m: 0.0,
            ..m
        };
        assert!(Zones::from_geometry(&k, &m0, &ZoneLayout::new(0.4, 1.4)).is_err());
        let reversed = RowSpan {
            top_px: 10.0,
            bottom_px: 5.0,
        };
        assert!(matches!(
            Zones::from_rows(&[reversed], 480),
            Err(Error::Parameter(sflm_core::OutOfRange {
                name: "zone_bottom_px",
                ..
            }))
        ));
        assert!(Zones::from_rows(&[], 480).is_err());
    }

    fn grid(cols: usize, rows: usize) -> GridGeometry {
        // Cells centred at y = 5, 15, 25, …: 10-px pitch.
        GridGeometry::regular(cols, rows, 0, (10, 10), (10, 10))
    }

    /// Zones of `(top_px, bottom_px)` spans, nozzle 1 first, on an image `height_px` rows tall.
    fn zones(spans: &[(f64, f64)], height_px: usize) -> Zones {
        let spans: Vec<RowSpan> = spans
            .iter()
            .map(|&(top_px, bottom_px)| RowSpan { top_px, bottom_px })
            .collect();
        Zones::from_rows(&spans, height_px).unwrap()
    }

    /// The canopy map of valid `shifts` on a grid `cols` wide: f·b = 100 px·m, canopy 1..2 m,
    /// so shifts 50..100 px are canopy.
    fn canopy_of(shifts: &[f32], cols: usize) -> CanopyMap {
        use sflm_core::{CanopyThreshold, CellStatus, InvalidPolicy, ShiftMap};
        let n = shifts.len();
        let map = ShiftMap::from_parts(
            grid(cols, n / cols),
            shifts.to_vec(),
            vec![0.0; n],
            vec![CellStatus::Valid; n],
        );
        let mut canopy = CanopyMap::new();
        canopy.update(
            &map.unwrap(),
            500.0,
            0.2,
            CanopyThreshold::new(1.0, 2.0).unwrap(),
            InvalidPolicy::Clear,
        );
        canopy
    }

    #[test]
    fn fractions_through_a_canopy_map_made_from_shifts() {
        // Top row near (canopy), bottom far.
        let canopy = canopy_of(&[75.0, 75.0, 10.0, 10.0], 2);
        let z = zones(&[(10.0, 20.0), (0.0, 10.0)], 20);
        let mut out = [0.0; 2];
        z.leaf_fractions(&canopy, &mut out).unwrap();
        assert_eq!(
            out,
            [0.0, 1.0],
            "nozzle 1 (lowest) sees the far row, nozzle 2 the canopy"
        );
    }

    #[test]
    fn fractions_in_a_slice_of_columns_count_those_columns_only() {
        // 4 columns, 1 row: canopy in columns 0 and 1 (shift 75 px), far in 2 and 3.
        let canopy = canopy_of(&[75.0, 75.0, 10.0, 10.0], 4);
        let z = zones(&[(0.0, 10.0)], 10);
        let mut out = [0.0];
        for (cols, want) in [(0..4, 0.5), (0..2, 1.0), (1..3, 0.5), (2..4, 0.0), (3..9, 0.0)] {
            z.leaf_fractions_in(&canopy, cols.clone(), &mut out).unwrap();
            assert_eq!(out[0], want, "{cols:?}");
        }
        // An empty slice holds no cell.
        assert!(z.leaf_fractions_in(&canopy, 2..2, &mut out).is_err());
    }

    #[test]
    fn fractions_on_a_hand_made_canopy_map() {
        use CanopyState::{Canopy as C, Clear as o, Unknown as U};
        // 4 columns × 4 rows (centres y = 5, 15, 25, 35).
        #[rustfmt::skip]
        let states = [
            C, C, C, C,
            C, o, o, o,
            o, o, o, o,
            C, U, o, o,
        ];
        // Nozzle 1 (lowest) rows 20..40 (cell rows 2, 3); nozzle 2 rows 0..20 (cell rows 0, 1).
        let z = zones(&[(20.0, 40.0), (0.0, 20.0)], 40);
        let mut out = [0.0; 2];
        z.leaf_fractions_of(&grid(4, 4), &states, &mut out).unwrap();
        assert_eq!(out, [1.0 / 8.0, 5.0 / 8.0]);
        // A span boundary on a centre belongs to the span below it (top_px inclusive).
        let z = zones(&[(15.0, 25.0)], 40);
        let mut one = [0.0];
        z.leaf_fractions_of(&grid(4, 4), &states, &mut one).unwrap();
        assert_eq!(one, [0.25]);
    }

    #[test]
    fn geometry_zones_beyond_the_image_or_between_its_cells_decide_on_the_nearest_row() {
        // 250 px per metre; 0.0 ..= 1.98 m is rows 490 ..< -5: nozzle 1 lies below the image,
        // the top nozzle reaches 5 px above it.
        let (k, m) = camera();
        let layout = ZoneLayout {
            nozzles: 64,
            bottom_m: 0.0,
            top_m: 1.98,
        };
        let z = Zones::from_geometry(&k, &m, &layout).unwrap();
        assert_eq!(z.len(), 64);
        // Cells every 4 px from y = 8 to 472 (117 rows), the top row canopy, the rest clear.
        let g = GridGeometry::regular(2, 117, 0, (16, 16), (4, 4));
        let mut states = vec![CanopyState::Clear; g.len()];
        states[..2].fill(CanopyState::Canopy);
        let mut out = [0.0; 64];
        z.leaf_fractions_of(&g, &states, &mut out).unwrap();
        // The top nozzle (rows 0 ..< 2.7, no centre) decides on the top row; nozzle 1, below
        // the image, on the bottom row.
        assert_eq!(out[63], 1.0);
        assert_eq!(out[0], 0.0);
        // Explicit rows are what the user wrote: no cell is an error still.
        let explicit = zones(&[(0.0, 4.0)], 480);
        let mut one = [0.0];
        assert!(matches!(
            explicit.leaf_fractions_of(&g, &states, &mut one),
            Err(Error::EmptyZone { nozzle: 1, .. })
        ));
    }

    #[test]
    fn a_zone_without_cells_and_wrong_lengths_are_errors() {
        let z = zones(&[(6.0, 14.0)], 40);
        let states = [CanopyState::Canopy; 4];
        let mut out = [0.0];
        assert!(matches!(
            z.leaf_fractions_of(&grid(1, 4), &states, &mut out),
            Err(Error::EmptyZone { nozzle: 1, .. })
        ));
        assert!(matches!(
            z.leaf_fractions_of(&grid(1, 3), &states, &mut out),
            Err(Error::Length {
                what: "canopy_states",
                ..
            })
        ));
        assert!(matches!(
            z.leaf_fractions_of(&grid(1, 4), &states, &mut [0.0; 2]),
            Err(Error::Length {
                what: "leaf_fractions",
                ..
            })
        ));
        // An empty canopy map (nothing matched yet) has no cell in any zone.
        assert!(z.leaf_fractions(&CanopyMap::new(), &mut out).is_err());
    }
}
