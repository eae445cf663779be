//! The four systems of Table 1 mapped into the leaf wall, in wall coordinates (paper §3.1–§3.5).
//!
//! Every system's measurements are placed on the wall by the cart position of
//! `trajectory.csv` (the paper's "reference positions defined by the cart position"), each
//! measurement covering an area of the wall set by the [`Protocol`], and binarised by the
//! paper's rule for that system.
//!
//! # Two protocols for the IR barrier and the LIDAR
//!
//! The paper (§3.1) gives each IR or LIDAR sample "a suitable size of the light beam
//! intercepting the vineyard plan" without saying which, and reports resolutions in the sensor's
//! own grid (Table 1: IR 4 points × 350 lines/m, LIDAR 80 points × 50 lines/m). Its IR figures
//! (83 % TPR from four receivers) are out of reach of four 3 cm spots on a 1.5 m wall, so the
//! bench offers both readings:
//!
//! * [`Protocol::Paper`] (the default): each sample stands for **its cell of the sensor's grid**.
//!   IR: receiver `i`'s cell is its share of the wall height band — from the midpoint to the
//!   receiver below to the midpoint to the one above, the lowest and highest reaching the band's
//!   edges (a quarter of the band each for the default four receivers at the centres of equal
//!   bands) — times the distance travelled between its samples (from the midpoint to the
//!   previous sample's position to the midpoint to the next one's; the first and last mirrored).
//!   LIDAR: beam `b` (angle `b · 360° / samples_per_rev`) covers the wall height between the
//!   midpoints of its and its neighbour beams' crossings of the wall mid-plane
//!   (`height = scanner height + D·tan θ`), times the distance travelled between revolutions
//!   (the same beam's previous and next samples, midpoints as for the IR). A return in the
//!   double threshold is a leaf over its whole cell; any other sample is "no leaf" over it.
//! * [`Protocol::Footprint`]: each sample covers only its physical footprint, below.
//!
//! RGB-D pixels and SfLM cells already stand for their pitch: both protocols map them the same.
//!
//! # Footprint model
//!
//! * **IR barrier** (§3.2): each sample of receiver `i` at vehicle position `x` covers a square
//!   centred on `(x, heights_m[i])` with the area of the beam's spot, side
//!   `spot_m · √π / 2` (2.7 cm for the 3 cm spot): "a spot of a few centimetres". Blocked =
//!   leaf, free = no leaf.
//! * **2-D LIDAR** (§3.3): each sample covers the cross-section of a cone whose aperture is the
//!   scanning resolution (`360° / samples_per_rev`, 1°), `r·α` along the row and `r·α / cos θ`
//!   up the wall (the beam meets the wall obliquely at elevation `θ`). A return whose distance
//!   along z, `r·cos θ`, lies in `canopy_min_m ..= canopy_max_m` (the double threshold) is a leaf
//!   placed where it was hit, at height `r·sin θ` above the scanner, `r` the measured range;
//!   any other sample (nearer, farther, or no return) is "no leaf" where the beam crosses the
//!   wall mid-plane, at the range to that plane. Samples looking away from the wall
//!   (`cos θ ≤ 0.05`) are not used.
//! * **RGB-D** (§3.4) and **SfLM** (§3.5): the panorama strategy of the ground truth. Frame
//!   `k` owns the wall strip between the midpoints of its camera position and its neighbours'
//!   (`[(x_{k−1} + x_k)/2, (x_k + x_{k+1})/2)`, the first and last frame open-ended), that is the
//!   central band of each frame. Each pixel (RGB-D) or cell (SfLM: its pitch, 4 × 4 px, not
//!   its 16 × 16 window) of frame `k` is projected to the wall mid-plane through the pinhole
//!   (`x = x_k + s_x·(u − c_x)·D/f`, `height = y_cam + s_y·(v − c_y)·D/f`, `D =
//!   wall_distance_m`) and clipped to the strip. RGB-D: a depth in the double threshold is a leaf;
//!   no value (0) is no leaf. SfLM: the canopy map's canopy cells are leaves.
//!
//! A wall cell is leaf when leaf footprints cover more than half of it *and* more than half of
//! the footprint area on it (overlapping footprints vote; the uncovered part of a cell counts as
//! no leaf; ties are no leaf). **Where nothing was measured the map says "no leaf"**, as on the paper's
//! bench, so sparse sampling shows up as missed leaves (FN), not as guesses.
//!
//! # Resolutions (Table 1's columns)
//!
//! Over the evaluated band of heights `truth.canopy_bottom_m ..= canopy_top_m`: IR — receivers in
//! the band, samples per metre travelled; LIDAR — samples of one revolution whose wall-plane
//! crossing lies in the band, revolutions per metre travelled; RGB-D — `band · f / D` pixels,
//! `f / D` pixels per metre; SfLM — strips whose centre lies in the band, `f / (D · pitch_x)`
//! cells per metre.

use std::collections::BTreeMap;

use image::{GrayImage, RgbImage};
use sflm_core::{
    Band, CanopyEstimator, CanopyState, CanopyThreshold, Confidence, LumaView, MatchConfig, Refinements, SearchPlanner,
    SearchRange,
};
use thiserror::Error;

use crate::recording::{Recording, RecordingError};
use crate::{EvalError, PanoramaBuilder, PanoramaParams, SegmentParams, WallGeometry, WallMap, segment_leaves};

/// What can go wrong while mapping a system.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SystemError {
    /// The recording cannot be read.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// A map, panorama or segmentation step failed.
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// The matcher refused a pair.
    #[error("SfLM on frames {frame_a} and {frame_b}")]
    Core {
        /// Frame A (earlier).
        frame_a: usize,
        /// Frame B.
        frame_b: usize,
        /// The cause.
        source: sflm_core::Error,
    },
    /// The recording lacks something the bench needs.
    #[error("{what}")]
    Unusable {
        /// What is missing or wrong.
        what: String,
    },
}

impl From<sflm_sim::SimError> for SystemError {
    fn from(e: sflm_sim::SimError) -> Self {
        SystemError::Eval(e.into())
    }
}

/// What area of the wall one IR or LIDAR sample stands for (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Protocol {
    /// Each sample covers its cell of the sensor's own grid (Table 1's resolution columns).
    #[default]
    Paper,
    /// Each sample covers its physical footprint: the IR spot, the LIDAR's 1° cone.
    Footprint,
}

impl Protocol {
    /// Both protocols, the default first.
    pub const ALL: [Protocol; 2] = [Protocol::Paper, Protocol::Footprint];

    /// The name on the command line and in `table.csv`: `paper`, `footprint`.
    pub fn as_str(self) -> &'static str {
        match self {
            Protocol::Paper => "paper",
            Protocol::Footprint => "footprint",
        }
    }

    /// The protocol called `name` ([`Protocol::as_str`]), if any.
    pub fn from_name(name: &str) -> Option<Protocol> {
        Protocol::ALL.into_iter().find(|p| p.as_str() == name)
    }

    /// One sentence saying what a sample covers under this protocol.
    pub fn description(self) -> &'static str {
        match self {
            Protocol::Paper => {
                "each IR and LIDAR sample covers its cell of the sensor's grid (IR: the receiver's share of \
                 the wall height × the travel between samples; LIDAR: the wall height between its neighbour \
                 beams' midpoints × the travel between revolutions)"
            }
            Protocol::Footprint => {
                "each IR and LIDAR sample covers its physical footprint only (IR: the beam's spot; LIDAR: the \
                 cone of the 1° scan resolution at its range)"
            }
        }
    }
}

/// One system's map of the pass and its resolutions.
#[derive(Debug, Clone, PartialEq)]
pub struct SystemMap {
    /// Leaf map in the evaluation geometry.
    pub map: WallMap,
    /// Points per wall height (Table 1's "Vertical Res").
    pub vertical_res: f64,
    /// Samples per metre along the row (Table 1's "Horizontal Res").
    pub horizontal_res_per_m: f64,
}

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

/// The evaluated part of the wall: the pass's travel `x_first ..= x_last` along the row and the
/// canopy band `truth.canopy_bottom_m ..= canopy_top_m` in height, on the ground truth's grid.
pub fn evaluation_geometry(rec: &Recording) -> Result<WallGeometry, SystemError> {
    let truth = rec.meta().truth.as_ref().ok_or_else(|| SystemError::Unusable {
        what: format!(
            "{}: truth is null (no gt_wall.png to compare with)",
            rec.dir().join("meta.json").display()
        ),
    })?;
    let traj = rec.trajectory();
    let (first, last) = match (traj.first(), traj.last()) {
        (Some(a), Some(b)) if b.x_m > a.x_m => (a.x_m, b.x_m),
        _ => {
            return Err(SystemError::Unusable {
                what: format!(
                    "{}: the camera does not move (a pass must travel to be compared)",
                    rec.dir().join("trajectory.csv").display()
                ),
            });
        }
    };
    let c = truth.cell_m;
    let c0 = ((first - truth.x0_m) / c).round().max(0.0);
    let c1 = ((last - truth.x0_m) / c).round().min(truth.width as f64);
    let r0 = ((truth.top_m - truth.canopy_top_m) / c).round().max(0.0);
    let r1 = ((truth.top_m - truth.canopy_bottom_m) / c)
        .round()
        .min(truth.height as f64);
    if c1 <= c0 || r1 <= r0 {
        return Err(SystemError::Unusable {
            what: format!(
                "the pass (x {first}..{last} m) or the canopy band ({}..{} m) lies outside gt_wall.png",
                truth.canopy_bottom_m, truth.canopy_top_m
            ),
        });
    }
    Ok(WallGeometry::new(
        (c1 - c0) as usize,
        (r1 - r0) as usize,
        truth.x0_m + c0 * c,
        truth.top_m - r1 * c,
        c,
    )?)
}

/// `map` resampled into `geometry` (nearest cell centre); cells outside `map` are no leaf.
pub fn crop(map: &WallMap, geometry: WallGeometry) -> WallMap {
    let mut out = WallMap::new(geometry);
    let src = *map.geometry();
    for row in 0..geometry.height_px {
        for col in 0..geometry.width_px {
            let (x, y) = geometry.centre_m(col, row);
            if let Some((c, r)) = src.pixel_at_m(x, y) {
                out.set(col, row, map.get(c, r));
            }
        }
    }
    out
}

/// The exact ground truth (`gt_wall.png`) over the evaluation geometry.
pub fn exact_truth(rec: &Recording, geometry: WallGeometry) -> Result<WallMap, SystemError> {
    Ok(crop(&rec.gt_wall()?, geometry))
}

fn band_of(geometry: &WallGeometry) -> (f64, f64) {
    (
        geometry.origin_y_m,
        geometry.origin_y_m + geometry.height_px as f64 * geometry.resolution_m,
    )
}

fn travel_m(rec: &Recording) -> f64 {
    let t = rec.trajectory();
    match (t.first(), t.last()) {
        (Some(a), Some(b)) => b.x_m - a.x_m,
        _ => 0.0,
    }
}

/// The cells of positions `xs` along the row under [`Protocol::Paper`]: from the midpoint to
/// the previous position to the midpoint to the next, the first and last mirrored; a lone
/// position gets `lone_m` centred on it.
fn travel_cells(xs: &[f64], lone_m: f64) -> Vec<(f64, f64)> {
    let n = xs.len();
    (0..n)
        .map(|k| {
            let x = xs[k];
            let lo = match (k.checked_sub(1), xs.get(k + 1)) {
                (Some(p), _) => 0.5 * (xs[p] + x),
                (None, Some(&next)) => x - 0.5 * (next - x),
                (None, None) => x - 0.5 * lone_m,
            };
            let hi = match (xs.get(k + 1), k.checked_sub(1)) {
                (Some(&next), _) => 0.5 * (x + next),
                (None, Some(p)) => x + 0.5 * (x - xs[p]),
                (None, None) => x + 0.5 * lone_m,
            };
            (lo, hi)
        })
        .collect()
}

/// The IR receivers' vertical cells under [`Protocol::Paper`], in the order of `heights_m`:
/// from the midpoint to the receiver below to the midpoint to the one above, the lowest from
/// the band's bottom `lo` and the highest to its top `hi` (or from and to the receiver itself
/// if it lies outside the band).
fn receiver_cells(heights_m: &[f64], (lo, hi): (f64, f64)) -> Vec<(f64, f64)> {
    let mut sorted: Vec<f64> = heights_m.to_vec();
    sorted.sort_by(f64::total_cmp);
    heights_m
        .iter()
        .map(|&h| {
            let i = sorted.partition_point(|&v| v < h);
            let below = sorted[..i].last().map_or(lo.min(h), |&b| 0.5 * (b + h));
            let above = sorted
                .get(i + 1..)
                .and_then(|s| s.first())
                .map_or(hi.max(h), |&a| 0.5 * (h + a));
            (below, above)
        })
        .collect()
}

/// The IR barrier's map under `protocol` (see the module docs).
pub fn ir_map(rec: &Recording, geometry: WallGeometry, protocol: Protocol) -> Result<SystemMap, SystemError> {
    let Some(ir) = rec.meta().sensors.ir_barrier.clone() else {
        return Err(RecordingError::Absent {
            path: rec.dir().join("meta.json"),
            key: "sensors.ir_barrier",
        }
        .into());
    };
    let samples = rec.ir_samples()?;
    let (lo, hi) = band_of(&geometry);
    let travel = travel_m(rec);
    let mut votes = Votes::new(geometry);
    match protocol {
        Protocol::Footprint => {
            let side = ir.spot_m * std::f64::consts::PI.sqrt() / 2.0;
            for s in &samples {
                for (&h, &blocked) in ir.heights_m.iter().zip(&s.blocked) {
                    votes.add_rect(
                        s.x_m - side / 2.0,
                        s.x_m + side / 2.0,
                        h - side / 2.0,
                        h + side / 2.0,
                        blocked,
                    );
                }
            }
        }
        Protocol::Paper => {
            let rows = receiver_cells(&ir.heights_m, (lo, hi));
            let xs: Vec<f64> = samples.iter().map(|s| s.x_m).collect();
            let columns = travel_cells(&xs, travel.max(0.0) / samples.len().max(1) as f64);
            for (s, &(x0, x1)) in samples.iter().zip(&columns) {
                for (&(y0, y1), &blocked) in rows.iter().zip(&s.blocked) {
                    votes.add_rect(x0, x1, y0, y1, blocked);
                }
            }
        }
    }
    Ok(SystemMap {
        map: votes.to_map(),
        vertical_res: ir.heights_m.iter().filter(|&&h| (lo..=hi).contains(&h)).count() as f64,
        horizontal_res_per_m: if travel > 0.0 {
            samples.len() as f64 / travel
        } else {
            0.0
        },
    })
}

/// The LIDAR's map under `protocol` (see the module docs).
pub fn lidar_map(rec: &Recording, geometry: WallGeometry, protocol: Protocol) -> Result<SystemMap, SystemError> {
    let Some(lidar) = rec.meta().sensors.lidar.clone() else {
        return Err(RecordingError::Absent {
            path: rec.dir().join("meta.json"),
            key: "sensors.lidar",
        }
        .into());
    };
    let meta = rec.meta();
    let samples = rec.lidar_samples()?;
    let [px, py, pz] = lidar.position_m;
    let cam_z = meta.camera.position_m[2];
    let plane_z = cam_z + meta.scene.wall_distance_m - pz;
    let (near, far) = (
        cam_z + meta.scene.canopy_min_m - pz,
        cam_z + meta.scene.canopy_max_m - pz,
    );
    // Paper §3.3: "a cone with an aperture equal to the scanning resolution".
    let aperture = (360.0 / lidar.samples_per_rev as f64).to_radians();
    let mut votes = Votes::new(geometry);
    match protocol {
        Protocol::Footprint => {
            for s in &samples {
                let (sin, cos) = s.angle_deg.to_radians().sin_cos();
                if cos <= 0.05 {
                    continue;
                }
                let x = s.x_m + px;
                let z = s.range_m * cos;
                let (r, h, leaf) = if s.range_m > 0.0 && (near..=far).contains(&z) {
                    (s.range_m, py + s.range_m * sin, true)
                } else {
                    let r = plane_z / cos;
                    (r, py + r * sin, false)
                };
                let (w, hh) = (r * aperture, r * aperture / cos);
                votes.add_rect(x - w / 2.0, x + w / 2.0, h - hh / 2.0, h + hh / 2.0, leaf);
            }
        }
        Protocol::Paper => {
            let spr = lidar.samples_per_rev;
            // Each sample's beam on the scan's grid, and each beam's samples in time order.
            let mut beams: Vec<Vec<usize>> = vec![Vec::new(); spr];
            for (i, s) in samples.iter().enumerate() {
                let b = (s.angle_deg.rem_euclid(360.0) / 360.0 * spr as f64).round() as usize % spr;
                beams[b].push(i);
            }
            // Where beam `b` crosses the wall mid-plane, if it looks at the wall.
            let crossing = |b: i64| {
                let (sin, cos) = (aperture * b as f64).sin_cos();
                (cos > 0.05).then(|| py + plane_z * sin / cos)
            };
            let travel = travel_m(rec);
            let revolutions = samples.len().div_ceil(spr).max(1);
            for (b, members) in beams.iter().enumerate() {
                let Some(h) = crossing(b as i64) else {
                    continue;
                };
                // The wall height between the midpoints to the neighbour beams' crossings; a
                // neighbour that looks away from the wall mirrors the other one.
                let (below, above) = (crossing(b as i64 - 1), crossing(b as i64 + 1));
                let (y0, y1) = match (below, above) {
                    (Some(d), Some(u)) => (0.5 * (d + h), 0.5 * (h + u)),
                    (Some(d), None) => (0.5 * (d + h), h + 0.5 * (h - d)),
                    (None, Some(u)) => (h - 0.5 * (u - h), 0.5 * (h + u)),
                    (None, None) => continue,
                };
                let cos = (aperture * b as f64).cos();
                let xs: Vec<f64> = members.iter().map(|&i| samples[i].x_m + px).collect();
                let columns = travel_cells(&xs, travel.max(0.0) / revolutions as f64);
                for (&i, &(x0, x1)) in members.iter().zip(&columns) {
                    let s = &samples[i];
                    let leaf = s.range_m > 0.0 && (near..=far).contains(&(s.range_m * cos));
                    votes.add_rect(x0, x1, y0.min(y1), y0.max(y1), leaf);
                }
            }
        }
    }
    let (lo, hi) = band_of(&geometry);
    let vertical = (0..lidar.samples_per_rev)
        .filter(|&i| {
            let (sin, cos) = (360.0 * i as f64 / lidar.samples_per_rev as f64).to_radians().sin_cos();
            cos > 0.05 && (lo..=hi).contains(&(py + plane_z / cos * sin))
        })
        .count();
    let travel = travel_m(rec);
    let duration = match (rec.trajectory().first(), rec.trajectory().last()) {
        (Some(a), Some(b)) => b.t_s - a.t_s,
        _ => 0.0,
    };
    Ok(SystemMap {
        map: votes.to_map(),
        vertical_res: vertical as f64,
        horizontal_res_per_m: if travel > 0.0 {
            lidar.rate_hz * duration / travel
        } else {
            0.0
        },
    })
}

/// The pinhole from frame pixels (centres at integers) to the wall mid-plane.
#[derive(Debug, Clone, Copy)]
struct Pinhole {
    f: f64,
    cx: f64,
    cy: f64,
    sx: f64,
    sy: f64,
    cam_y: f64,
    d: f64,
}

impl Pinhole {
    fn of(rec: &Recording) -> Self {
        let m = rec.meta();
        Self {
            f: m.camera.focal_px,
            cx: m.camera.cx_px,
            cy: m.camera.cy_px,
            sx: m.camera.image_x_sign,
            sy: m.camera.image_y_sign,
            cam_y: m.camera.position_m[1],
            d: m.scene.wall_distance_m,
        }
    }

    /// World x on the wall plane of image column `u` from camera position `x_cam`.
    fn x(&self, x_cam: f64, u: f64) -> f64 {
        x_cam + self.sx * (u - self.cx) * self.d / self.f
    }

    /// Height on the wall plane of image row `v`.
    fn y(&self, v: f64) -> f64 {
        self.cam_y + self.sy * (v - self.cy) * self.d / self.f
    }

    /// Image column seeing world x on the wall plane.
    fn u(&self, x_cam: f64, x: f64) -> f64 {
        self.cx + (x - x_cam) * self.f / (self.d * self.sx)
    }

    /// The wall rectangle of the image rectangle `[u0, u1] × [v0, v1]`, x clipped to `strip`.
    fn rect(&self, x_cam: f64, (u0, u1): (f64, f64), (v0, v1): (f64, f64), strip: (f64, f64)) -> [f64; 4] {
        let (xa, xb) = (self.x(x_cam, u0), self.x(x_cam, u1));
        let (ya, yb) = (self.y(v0), self.y(v1));
        [xa.min(xb).max(strip.0), xa.max(xb).min(strip.1), ya.min(yb), ya.max(yb)]
    }
}

/// The wall strip frame `k` owns: between the midpoints of its position and its neighbours'.
fn strip(rec: &Recording, k: usize, last: usize) -> (f64, f64) {
    let t = rec.trajectory();
    let lo = if k == 0 {
        f64::NEG_INFINITY
    } else {
        (t[k - 1].x_m + t[k].x_m) / 2.0
    };
    let hi = if k >= last {
        f64::INFINITY
    } else {
        (t[k].x_m + t[k + 1].x_m) / 2.0
    };
    (lo, hi)
}

/// The RGB-D camera's map (footprint model in the module docs); `progress(1)` after each frame.
pub fn rgbd_map(
    rec: &Recording,
    geometry: WallGeometry,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<SystemMap, SystemError> {
    let meta = rec.meta();
    let pin = Pinhole::of(rec);
    let (w, h) = (meta.camera.width_px, meta.camera.height_px);
    let (near_mm, far_mm) = (meta.scene.canopy_min_m * 1000.0, meta.scene.canopy_max_m * 1000.0);
    let mut votes = Votes::new(geometry);
    let n = rec.frames();
    for k in 0..n {
        let depth = rec.rgbd_depth(k)?;
        let x_cam = rec.trajectory()[k].x_m;
        let s = strip(rec, k, n - 1);
        let (ua, ub) = (pin.u(x_cam, s.0.max(x_cam - 1e3)), pin.u(x_cam, s.1.min(x_cam + 1e3)));
        let u_lo = (ua.min(ub) - 0.5).ceil().max(0.0) as usize;
        let u_hi = ((ua.max(ub) + 0.5).floor().max(0.0) as usize).min(w - 1);
        for u in u_lo..=u_hi {
            for v in 0..h {
                let z = depth.get_pixel(u as u32, v as u32).0[0] as f64;
                let leaf = z > 0.0 && (near_mm..=far_mm).contains(&z);
                let [x0, x1, y0, y1] = pin.rect(
                    x_cam,
                    (u as f64 - 0.5, u as f64 + 0.5),
                    (v as f64 - 0.5, v as f64 + 0.5),
                    s,
                );
                votes.add_rect(x0, x1, y0, y1, leaf);
            }
        }
        progress(1);
    }
    let (lo, hi) = band_of(&geometry);
    Ok(SystemMap {
        map: votes.to_map(),
        vertical_res: (hi - lo) * pin.f / pin.d,
        horizontal_res_per_m: pin.f / pin.d,
    })
}

/// How SfLM is run on a recording: the core's [`sflm_core::SflmProfile`] (the paper's profile
/// by default; the bench scores invalid cells as no leaf).
pub type SflmOptions = sflm_core::SflmProfile;

/// Rec. 601 luma, as the panorama builder computes it.
fn luma(img: &RgbImage, out: &mut Vec<u8>) {
    out.clear();
    out.extend(
        img.pixels()
            .map(|p| ((77 * p[0] as u32 + 150 * p[1] as u32 + 29 * p[2] as u32 + 128) >> 8) as u8),
    );
}

/// Counters of an SfLM run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SflmStats {
    /// Pairs matched.
    pub pairs: usize,
    /// Frames left unmeasured: standing still, no later frame to pair with, or a plan the band
    /// cannot hold (the frames no longer overlap enough).
    pub skipped: usize,
    /// Largest frame gap used.
    pub max_gap: usize,
}

/// SfLM's map (footprint model in the module docs): the profile's [`CanopyEstimator`] on frame
/// `k` and frame `k + gap` (luma; with [`sflm_core::SflmProfile::both_sides`] frame `k − gap`
/// too), the band centred, search and gap from [`sflm_core::SearchPlanner`] at the frame's
/// speed, baseline from the trajectory, canopy threshold `scene.canopy_min_m ..=
/// canopy_max_m`; `progress(1)` after each frame.
pub fn sflm_map(
    rec: &Recording,
    geometry: WallGeometry,
    options: &SflmOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(SystemMap, SflmStats), SystemError> {
    let meta = rec.meta();
    let pin = Pinhole::of(rec);
    let (w, h) = (meta.camera.width_px, meta.camera.height_px);
    let direction = meta.scene.direction;
    let core = |frame_a, frame_b| {
        move |source| SystemError::Core {
            frame_a,
            frame_b,
            source,
        }
    };
    let mut estimator = CanopyEstimator::new(*options, direction).map_err(core(0, 0))?;
    let grid = estimator.grid(w, h).map_err(core(0, 0))?;
    let threshold = CanopyThreshold::new(meta.scene.canopy_min_m, meta.scene.canopy_max_m).map_err(core(0, 0))?;
    let planner = estimator
        .planner(meta.camera.focal_px, threshold, w)
        .map_err(core(0, 0))?;
    let interval_s = 1.0 / meta.camera.fps;
    let traj = rec.trajectory();
    let n = rec.frames();
    // Each frame is decoded once: its luma, and its colours too when the green mask reads them.
    type Decoded = (Vec<u8>, Option<RgbImage>);
    let mut cache: BTreeMap<usize, Decoded> = BTreeMap::new();
    let load = |k: usize, cache: &mut BTreeMap<usize, Decoded>| -> Result<(), SystemError> {
        if let std::collections::btree_map::Entry::Vacant(slot) = cache.entry(k) {
            let rgb = rec.frame(k)?;
            let mut buf = Vec::new();
            luma(&rgb, &mut buf);
            slot.insert((buf, options.green.is_some().then_some(rgb)));
        }
        Ok(())
    };
    let mut votes = Votes::new(geometry);
    let mut stats = SflmStats::default();
    let mut last_paired = 0;
    let mut owners: Vec<(usize, usize)> = Vec::new();
    // First pass: which frames pair with which (the last paired frame owns the end of the pass).
    for (k, pose) in traj.iter().enumerate() {
        if pose.speed_mps <= 1e-6 {
            continue;
        }
        let Ok(plan) = planner.plan(pose.speed_mps, interval_s) else {
            continue;
        };
        if k + plan.gap_frames < n {
            owners.push((k, plan.gap_frames));
            last_paired = k;
        }
    }
    stats.skipped = n - owners.len();
    for &(k, gap) in &owners {
        let plan = planner.plan(traj[k].speed_mps, interval_s).map_err(core(k, k + gap))?;
        // With `both_sides`, frame k − gap too (when the pass has it).
        let before = (options.both_sides && k >= gap).then(|| k - gap);
        cache.retain(|&i, _| i >= before.unwrap_or(k));
        load(k, &mut cache)?;
        load(k + gap, &mut cache)?;
        if let Some(i) = before {
            load(i, &mut cache)?;
        }
        let (Some((a, rgb)), Some((b, _))) = (cache.get(&k), cache.get(&(k + gap))) else {
            continue;
        };
        let other = match before.and_then(|i| cache.get(&i)) {
            Some((o, _)) => Some(LumaView::new(o, w, h).map_err(core(k, k - gap))?),
            None => None,
        };
        let a = LumaView::new(a, w, h).map_err(core(k, k + gap))?;
        let b = LumaView::new(b, w, h).map_err(core(k, k + gap))?;
        estimator.match_pair(&a, &b, plan.search).map_err(core(k, k + gap))?;
        let baseline = traj[k + gap].x_m - traj[k].x_m;
        let rgb = rgb.as_ref().map(|r| r.as_raw().as_slice());
        let canopy = estimator
            .classify(
                &a,
                &b,
                meta.camera.focal_px,
                baseline,
                threshold,
                rgb,
                other.as_ref().map(|o| (o, traj[k].x_m - traj[k - gap].x_m)),
            )
            .map_err(core(k, k + gap))?;
        stats.pairs += 1;
        stats.max_gap = stats.max_gap.max(gap);
        // Frames that are not paired leave their strip to the paired neighbours.
        let mut s = strip(rec, k, last_paired);
        if k == owners[0].0 {
            s.0 = f64::NEG_INFINITY;
        }
        let x_cam = traj[k].x_m;
        let g = canopy.geometry();
        let (hx, hy) = (grid.pitch_x_px as f64 / 2.0, grid.pitch_y_px as f64 / 2.0);
        for col in 0..g.cols {
            // Matcher coordinates: pixel i covers [i, i + 1); the recording's centres are at i.
            let uc = (g.first_x_px + col as f32 * g.pitch_x_px) as f64 - 0.5;
            let (xa, xb) = (pin.x(x_cam, uc - hx), pin.x(x_cam, uc + hx));
            if xa.max(xb) <= s.0 || xa.min(xb) >= s.1 {
                continue;
            }
            for row in 0..g.rows {
                let vc = (g.first_y_px + row as f32 * g.pitch_y_px) as f64 - 0.5;
                let leaf = canopy.state(col, row) == CanopyState::Canopy;
                let [x0, x1, y0, y1] = pin.rect(x_cam, (uc - hx, uc + hx), (vc - hy, vc + hy), s);
                votes.add_rect(x0, x1, y0, y1, leaf);
            }
        }
        progress(1);
    }
    progress(stats.skipped);
    let (lo, hi) = band_of(&geometry);
    let strips_in_band = (0..grid.rows)
        .filter(|&row| {
            let v = (grid.first_y_px + row as f32 * grid.pitch_y_px) as f64 - 0.5;
            (lo..=hi).contains(&pin.y(v))
        })
        .count();
    Ok((
        SystemMap {
            map: votes.to_map(),
            vertical_res: strips_in_band as f64,
            horizontal_res_per_m: pin.f / (pin.d * grid.pitch_x_px as f64),
        },
        stats,
    ))
}

/// The paper's ground truth (§3.1) over the evaluation geometry: the panorama of the pass's
/// central bands, each placed by the displacement measured between the pair (sub-pixel
/// projection matcher with confidence tests, so that displacements of 1–2 px at low speed are
/// not rounded), blurred 11×11 and segmented by [`segment_leaves`]. The panorama is aligned with
/// the wall by the cart positions: its column `pp + D_k` (`pp` the principal point's column in
/// wall order, `D_k` frame `k`'s position) is `x_0 + D_k / s`, one scale `s = D_last / (x_last −
/// x_0)` pixels per metre for the whole pass; rows map to heights through the pinhole at the wall
/// mid-plane. Each wall cell takes the mask's pixel nearest its centre; outside the panorama,
/// no leaf. `progress(1)` after each frame. Returns the map and the panorama's mask.
pub fn paper_truth(
    rec: &Recording,
    geometry: WallGeometry,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(WallMap, GrayImage), SystemError> {
    let meta = rec.meta();
    let pin = Pinhole::of(rec);
    let traj = rec.trajectory();
    let (w, h) = (meta.camera.width_px, meta.camera.height_px);
    let band = Band::default();
    let room =
        SearchPlanner::room_px(&band, w, sflm_core::Direction::Leftward).map_err(|source| SystemError::Core {
            frame_a: 0,
            frame_b: 0,
            source,
        })?;
    // The largest image displacement of the pass between consecutive frames, at the canopy's
    // near edge, with 15 % to spare.
    let step_max = traj.windows(2).map(|p| p[1].x_m - p[0].x_m).fold(0.0, f64::max);
    let max_shift = ((meta.camera.focal_px * step_max / meta.scene.canopy_min_m) * 1.15).ceil() as usize + 2;
    let max_shift = max_shift.clamp(4, room.min(1023));
    let params = PanoramaParams {
        direction: meta.scene.direction,
        matching: MatchConfig {
            band,
            search: SearchRange::new(0, max_shift).map_err(|source| SystemError::Core {
                frame_a: 0,
                frame_b: 0,
                source,
            })?,
            refine: Refinements::full(Confidence::PROJECTION),
            ..MatchConfig::default()
        },
        ..PanoramaParams::default()
    };
    let mut builder = PanoramaBuilder::new(params)?;
    for k in 0..rec.frames() {
        builder.push(&rec.frame(k)?)?;
        progress(1);
    }
    let pano = builder.finish()?;
    let mask = segment_leaves(&pano.image, &SegmentParams::default())?;
    let travel = travel_m(rec);
    let d_last = pano.positions_px.last().copied().unwrap_or(0.0);
    if !(travel > 0.0 && d_last > 0.0) {
        return Err(SystemError::Unusable {
            what: format!("the panorama did not advance (measured {d_last} px over {travel} m)"),
        });
    }
    let scale = d_last / travel;
    let mirrored = meta.scene.direction == sflm_core::Direction::Rightward;
    let pp = if mirrored { w as f64 - 1.0 - pin.cx } else { pin.cx };
    let x0 = traj.first().map_or(0.0, |p| p.x_m);
    let mut out = WallMap::new(geometry);
    let (pw, ph) = (mask.width() as f64, mask.height() as f64);
    for row in 0..geometry.height_px {
        let (_, y) = geometry.centre_m(0, row);
        let v = (pin.cy + (y - pin.cam_y) * pin.f / (pin.d * pin.sy)).round();
        if !(v >= 0.0 && v < ph.min(h as f64)) {
            continue;
        }
        for col in 0..geometry.width_px {
            let (x, _) = geometry.centre_m(col, row);
            let u = (pp + (x - x0) * scale).round();
            if u >= 0.0 && u < pw && mask.get_pixel(u as u32, v as u32).0[0] >= 128 {
                out.set(col, row, true);
            }
        }
    }
    Ok((out, mask))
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

    #[test]
    fn crop_resamples_by_cell_centre() {
        let big = WallGeometry::new(10, 10, 0.0, 0.0, 0.01).unwrap();
        let mut m = WallMap::new(big);
        m.fill_rect_m(0.03, 0.05, 0.0, 0.1, true);
        let small = WallGeometry::new(4, 2, 0.02, 0.04, 0.01).unwrap();
        let c = crop(&m, small);
        assert_eq!(c.leaves(), &[false, true, true, false, false, true, true, false]);
    }
}

#[cfg(test)]
mod recording_tests {
    use std::fs;
    use std::path::Path;

    use super::*;
    use crate::Confusion;

    /// A minimal meta.json (the fixture of `sflm_sim::recording`'s reader tests) of a 40×30 recording with every sensor and the truth.
    fn meta_json(frames: usize) -> String {
        format!(
            r#"{{"format":"sflm-recording","version":1,"preset":"lab","seed":3,"frames":{frames},
            "camera":{{"focal_px":100.0,"cx":20.0,"cy":15.0,"width":40,"height":30,"fps":10.0}},
            "extrinsics":{{"position_m":[0.0,1.0,0.0],"image_x_axis":[-1.0,0.0,0.0],"image_y_axis":[0.0,-1.0,0.0]}},
            "scene":{{"canopy_min_m":0.9,"canopy_max_m":1.1,"direction":"rightward","wall_distance_m":1.0,"wall_thickness_m":0.1}},
            "sensors":{{"ir_barrier":{{"heights_m":[0.5,1.0],"rate_hz":10.0,"spot_m":0.03}},
              "lidar":{{"position_m":[0.0,1.0,0.0],"rate_hz":5.0,"samples_per_rev":360,"divergence_deg":1.0}},
              "rgbd":{{"folder":"rgbd","baseline_m":0.05}}}},
            "truth":{{"wall_png":"gt_wall.png","x0_m":-0.5,"top_m":1.5,"cell_m":0.01,"width":150,"height":150,
              "canopy_bottom_m":0.3,"canopy_top_m":1.4}}}}"#
        )
    }

    /// A 2-frame recording (meta of `meta_json`) with a wall map whose cells are leaf
    /// for heights 0.45..1.05 m, and the given sensor files.
    fn recording(dir: &Path, ir_csv: &str, lidar_csv: &str) -> Recording {
        recording_with(dir, &meta_json(2), ir_csv, lidar_csv)
    }

    /// [`recording`] with four IR receivers at the centres of the quarters of the evaluated
    /// band 0.3..1.4 m (0.275 m each), as the simulator places them by default.
    fn four_receivers(dir: &Path, ir_csv: &str) -> Recording {
        let meta = meta_json(2).replace("[0.5,1.0]", "[0.4375,0.7125,0.9875,1.2625]");
        recording_with(dir, &meta, ir_csv, "t_s,x_m,angle_deg,range_m\n")
    }

    fn recording_with(dir: &Path, meta: &str, ir_csv: &str, lidar_csv: &str) -> Recording {
        fs::write(dir.join("meta.json"), meta).unwrap();
        fs::write(
            dir.join("trajectory.csv"),
            "t_s,x_m,speed_mps,encoder_ticks\n0,0,0.5,0\n1.0,0.5,0.5,100\n",
        )
        .unwrap();
        fs::write(dir.join("ir_barrier.csv"), ir_csv).unwrap();
        fs::write(dir.join("lidar.csv"), lidar_csv).unwrap();
        // 150×150 at 1 cm, top 1.5 m: rows 45..105 are heights 1.05 down to 0.45.
        let mut img = GrayImage::new(150, 150);
        for y in 45..105 {
            for x in 0..150 {
                img.put_pixel(x, y, image::Luma([255]));
            }
        }
        img.save(dir.join("gt_wall.png")).unwrap();
        Recording::open(dir).unwrap()
    }

    #[test]
    fn evaluation_window_is_the_travel_times_the_canopy_band() {
        let tmp = tempfile::tempdir().unwrap();
        let rec = recording(tmp.path(), "t_s,x_m,r1,r2\n", "t_s,x_m,angle_deg,range_m\n");
        let g = evaluation_geometry(&rec).unwrap();
        assert_eq!((g.width_px, g.height_px), (50, 110));
        assert!((g.origin_x_m - 0.0).abs() < 1e-9 && (g.origin_y_m - 0.3).abs() < 1e-9);
        let truth = exact_truth(&rec, g).unwrap();
        assert_eq!(truth.leaf_count(), 50 * 60);
    }

    #[test]
    fn a_sensor_that_samples_nothing_scores_tpr_zero() {
        let tmp = tempfile::tempdir().unwrap();
        let rec = recording(tmp.path(), "t_s,x_m,r1,r2\n", "t_s,x_m,angle_deg,range_m\n");
        let g = evaluation_geometry(&rec).unwrap();
        let truth = exact_truth(&rec, g).unwrap();
        for p in Protocol::ALL {
            for m in [ir_map(&rec, g, p).unwrap(), lidar_map(&rec, g, p).unwrap()] {
                let c = Confusion::compare(&m.map, &truth).unwrap();
                assert_eq!(c.tpr(), Some(0.0));
                assert_eq!(c.fpr(), Some(0.0));
            }
        }
    }

    #[test]
    fn the_default_protocol_is_the_papers() {
        assert_eq!(Protocol::default(), Protocol::Paper);
        assert_eq!(crate::BenchOptions::default().protocol, Protocol::Paper);
        for p in Protocol::ALL {
            assert_eq!(Protocol::from_name(p.as_str()), Some(p));
        }
        assert_eq!(Protocol::from_name("spot"), None);
    }

    #[test]
    fn ir_footprint_samples_cover_their_spot_at_the_receiver_height() {
        let tmp = tempfile::tempdir().unwrap();
        // Receivers at 0.5 and 1.0 m; one sample at x = 0.2: r1 blocked, r2 free.
        let rec = recording(
            tmp.path(),
            "t_s,x_m,r1,r2\n0.4,0.2,1,0\n",
            "t_s,x_m,angle_deg,range_m\n",
        );
        let g = evaluation_geometry(&rec).unwrap();
        let m = ir_map(&rec, g, Protocol::Footprint).unwrap();
        // Spot 3 cm: a 2.66 cm square over 0.1867..0.2133 m: 2×2 cells more than half covered.
        assert_eq!(m.map.leaf_count(), 4);
        let (c, r) = g.pixel_at_m(0.2, 0.5).unwrap();
        assert!(m.map.get(c, r));
        let (c, r) = g.pixel_at_m(0.2, 1.0).unwrap();
        assert!(!m.map.get(c, r), "a free line is no leaf");
        assert_eq!(m.vertical_res, 2.0);
        assert_eq!(m.horizontal_res_per_m, 2.0, "1 sample over 0.5 m");
    }

    /// Four receivers, samples at x = 0.1, 0.2, 0.3, 0.4 m with only the lowest line blocked.
    const FOUR_SAMPLES: &str =
        "t_s,x_m,r1,r2,r3,r4\n0.2,0.1,1,0,0,0\n0.4,0.2,1,0,0,0\n0.6,0.3,1,0,0,0\n0.8,0.4,1,0,0,0\n";

    #[test]
    fn ir_paper_samples_cover_their_receivers_quarter_of_the_height() {
        let tmp = tempfile::tempdir().unwrap();
        let rec = four_receivers(tmp.path(), FOUR_SAMPLES);
        let g = evaluation_geometry(&rec).unwrap();
        let m = ir_map(&rec, g, Protocol::Paper).unwrap();
        // Receiver 1's cell: the lowest quarter of the band, 0.300..0.575 m; the samples' cells
        // run from midpoint to midpoint, the ends mirrored: 0.05..0.45 m. 40 columns × 27 rows
        // (the row 0.57..0.58 m is half leaf, half receiver 2's free cell: a tie, no leaf).
        assert_eq!(m.map.leaf_count(), 40 * 27);
        for row in 0..g.height_px {
            for col in 0..g.width_px {
                let (x, y) = g.centre_m(col, row);
                let inside = (0.05..0.45).contains(&x) && (0.3..0.57).contains(&y);
                assert_eq!(m.map.get(col, row), inside, "cell at x {x:.3} m, height {y:.3} m");
            }
        }
        assert_eq!(
            (m.vertical_res, m.horizontal_res_per_m),
            (4.0, 8.0),
            "the same resolutions"
        );
        // The free lines cover their quarters too: receiver 2 at 0.7125 m, no leaf.
        let (c, r) = g.pixel_at_m(0.2, 0.7125).unwrap();
        assert!(!m.map.get(c, r));
    }

    #[test]
    fn ir_footprint_covers_the_spots_only_where_the_paper_protocol_covers_the_cells() {
        let tmp = tempfile::tempdir().unwrap();
        let rec = four_receivers(tmp.path(), FOUR_SAMPLES);
        let g = evaluation_geometry(&rec).unwrap();
        let m = ir_map(&rec, g, Protocol::Footprint).unwrap();
        // Four 2.7 cm squares centred on (x_k, 0.4375 m): a few cells each, nothing else.
        assert!((4..=4 * 9).contains(&m.map.leaf_count()), "{}", m.map.leaf_count());
        for row in 0..g.height_px {
            for col in 0..g.width_px {
                let (x, y) = g.centre_m(col, row);
                let near_spot =
                    [0.1, 0.2, 0.3, 0.4].iter().any(|&xk| (x - xk).abs() < 0.02) && (y - 0.4375).abs() < 0.02;
                assert!(!m.map.get(col, row) || near_spot, "leaf at x {x:.3} m, height {y:.3} m");
            }
        }
        let paper = ir_map(&rec, g, Protocol::Paper).unwrap();
        assert!(paper.map.leaf_count() > 20 * m.map.leaf_count());
    }

    #[test]
    fn receiver_cells_split_the_band_at_the_midpoints() {
        let cells = receiver_cells(&[1.0, 0.5, 1.5], (0.25, 2.0));
        assert_eq!(cells, vec![(0.75, 1.25), (0.25, 0.75), (1.25, 2.0)]);
        // A receiver outside the band keeps its own height as the outer edge.
        assert_eq!(receiver_cells(&[0.1], (0.25, 2.0)), vec![(0.1, 2.0)]);
        assert_eq!(
            travel_cells(&[0.0, 0.25, 0.75], 1.0),
            vec![(-0.125, 0.125), (0.125, 0.5), (0.5, 1.0)]
        );
        assert_eq!(travel_cells(&[2.0], 0.5), vec![(1.75, 2.25)]);
    }

    #[test]
    fn lidar_returns_are_binarised_by_the_double_threshold() {
        let tmp = tempfile::tempdir().unwrap();
        // Scanner at height 1.0; canopy band 0.9..1.1 m; wall plane 1.0 m.
        let lidar = "t_s,x_m,angle_deg,range_m\n0,0.1,0.0,1.0\n0,0.3,0.0,2.0\n0,0.4,20.0,0\n";
        let rec = recording(tmp.path(), "t_s,x_m,r1,r2\n", lidar);
        let g = evaluation_geometry(&rec).unwrap();
        let m = lidar_map(&rec, g, Protocol::Footprint).unwrap();
        let (c, r) = g.pixel_at_m(0.1, 1.0).unwrap();
        assert!(m.map.get(c, r), "a return at 1.0 m is a leaf");
        // 1° at 1 m: 1.7 cm, 2×2 cells at most.
        assert!((0..=4).contains(&m.map.leaf_count()), "{}", m.map.leaf_count());
        // 360 samples per revolution; the band 0.3..1.4 m seen from 1.0 m high, 1.0 m away:
        // elevations from -35° to +21.8°: -34° ..= 21°, 56 samples.
        assert_eq!(m.vertical_res, 56.0);
        assert!((m.horizontal_res_per_m - 10.0).abs() < 1e-9, "5 Hz over 1 s and 0.5 m");
    }

    #[test]
    fn lidar_paper_returns_cover_their_beam_cell_between_revolutions() {
        let tmp = tempfile::tempdir().unwrap();
        // Beam 0 (towards the wall, crossing the 1.0 m plane at the scanner's 1.0 m height) on
        // two revolutions, 0.2 m apart: a return at 1.0 m (leaf), then one at 2.0 m (beyond).
        let lidar = "t_s,x_m,angle_deg,range_m\n0,0.1,0.0,1.0\n0.2,0.3,0.0,2.0\n";
        let rec = recording(tmp.path(), "t_s,x_m,r1,r2\n", lidar);
        let g = evaluation_geometry(&rec).unwrap();
        let m = lidar_map(&rec, g, Protocol::Paper).unwrap();
        // Its cell: heights between the midpoints to beams ±1° (1 ± tan 1° / 2 = 0.9913 ..
        // 1.0087 m: two rows of cells, each 87 % covered) × 0.0 .. 0.2 m (the first
        // revolution's cell, mirrored at the start): 20 columns.
        assert_eq!(m.map.leaf_count(), 2 * 20);
        for row in 0..g.height_px {
            for col in 0..g.width_px {
                let (x, y) = g.centre_m(col, row);
                let inside = x < 0.2 && (y - 1.0).abs() < 0.01;
                assert_eq!(m.map.get(col, row), inside, "cell at x {x:.3} m, height {y:.3} m");
            }
        }
        let f = lidar_map(&rec, g, Protocol::Footprint).unwrap();
        assert!(
            (1..=4).contains(&f.map.leaf_count()),
            "the 1° spot only: {}",
            f.map.leaf_count()
        );
        assert_eq!(
            (m.vertical_res, m.horizontal_res_per_m),
            (f.vertical_res, f.horizontal_res_per_m)
        );
    }
}
