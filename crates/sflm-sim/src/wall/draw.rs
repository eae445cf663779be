//! Drawing the ground truth of a whole pass: the orthographic leaf-wall map in wall coordinates
//! (`gt_wall.png`), the leaf fraction of each nozzle zone along the row (`gt_zones.csv`), and
//! the depth of the nearest surface at every cell of the same map (`gt_depth_wall.png`).
//!
//! The map looks at the near row along +z, orthographically: a cell is leaf when the first
//! near-row primitive a ray along +z meets through the cell's centre is a leaf (shoots,
//! trunks, posts and wires in front of a leaf hide it, as in the per-frame masks; the next row
//! and the ground are not part of the wall). Drawn with the renderer's polygon fill, so the
//! map and the frames agree on the leaf outlines.
//!
//! The depth map is the same rays continued through every layer of the scene: the z of the
//! first surface of any kind (the near row's leaves and wood, the next row, the lab's backdrop;
//! the ground is parallel to the rays). It is what a perfect depth sensor would see, so the
//! canopy band thresholded on it tells how much of a depth-only controller's spray is wood at
//! canopy depth rather than leaf.

use sflm_core::{Intrinsics, height_band};

use super::map::{DepthWall, WallGeometry, WallMap};
use crate::config::SimConfig;
use crate::error::SimError;
use crate::motion::MotionProfile;
use crate::render::{PolygonScratch, Target, fill_polygon};
use crate::scene::{Background, Material, Scene};

/// The leaf-wall map as drawn: `width × height` cells, row 0 at the top (`top_m`), column 0 at
/// `x0_m`; the 8-bit mask `gt_wall.png` holds and the edges `meta.json → truth` names.
#[derive(Debug, Clone)]
pub(crate) struct Raster {
    pub x0_m: f64,
    pub top_m: f64,
    pub cell_m: f64,
    pub width: usize,
    pub height: usize,
    /// 255 leaf, 0 not.
    pub mask: Vec<u8>,
    /// z of the nearest surface of any layer, millimetres (0: none), as `gt_depth_wall.png`
    /// holds it.
    pub depth_mm: Vec<u16>,
}

/// Cells of a map at most this many, 11 bytes each while drawing: depth and id, the leaf mask
/// and the millimetres (a 1 km pass at 1 cm and 2.5 m is 2.5·10⁷).
const MAX_CELLS: usize = 30_000_000;

impl Raster {
    /// The map of `scene`'s near row over `x0_m..x1_m` and heights `0..top_m`.
    pub(crate) fn draw(scene: &Scene, x0_m: f64, x1_m: f64, top_m: f64, cell_m: f64) -> Result<Self, SimError> {
        let width = ((x1_m - x0_m) / cell_m).ceil().max(1.0) as usize;
        let height = (top_m / cell_m).ceil().max(1.0) as usize;
        if width.saturating_mul(height) > MAX_CELLS {
            return Err(SimError::Parameter(sflm_core::OutOfRange {
                name: "truth.wall_cell_m",
                value: cell_m,
                min: ((x1_m - x0_m) * top_m / MAX_CELLS as f64).sqrt(),
                max: 0.5,
            }));
        }
        let mut depth = vec![f32::NEG_INFINITY; width * height];
        let mut ids = vec![u32::MAX; width * height];
        let mut ring: Vec<[f32; 2]> = Vec::new();
        let mut scratch = PolygonScratch::default();
        // Cell centres at integer (u, v): u = (x − x0)/cell − ½, v = (top − y)/cell − ½.
        let to_uv = |x: f64, y: f64| [((x - x0_m) / cell_m - 0.5) as f32, ((top_m - y) / cell_m - 0.5) as f32];
        // The near row first: its nearest surfaces make the leaf mask. The other layers lie
        // behind it, so drawing them on into the same buffers only fills the near row's gaps.
        let mut mask = vec![0; width * height];
        for (index, layer) in scene.layers.iter().enumerate() {
            let lo = layer.keys.partition_point(|&x| x < x0_m - layer.half_extent);
            let hi = layer.keys.partition_point(|&x| x <= x1_m + layer.half_extent);
            for &id in &layer.items[lo..hi] {
                let s = &scene.surfaces[id as usize];
                let n = [s.normal[0] as f64, s.normal[1] as f64, s.normal[2] as f64];
                if n[2].abs() < 1e-3 {
                    // Edge-on to the view: no area on the map.
                    continue;
                }
                ring.clear();
                let corner = |a: f32, b: f32| {
                    let x = s.centre[0] + (a * s.e1[0] + b * s.e2[0]) as f64;
                    let y = s.centre[1] + (a * s.e1[1] + b * s.e2[1]) as f64;
                    to_uv(x, y)
                };
                match s.leaf_variant {
                    Some(v) => ring.extend(
                        scene
                            .outlines
                            .ring(v as usize, f32::INFINITY)
                            .iter()
                            .map(|p| corner(p[0], p[1])),
                    ),
                    None => {
                        ring.extend([(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(a, b)| corner(a, b)))
                    }
                }
                // Nearer wins: the fill keeps the larger value, so draw −z, affine in (u, v).
                let (gx, gy) = (n[0] / n[2], n[1] / n[2]);
                let plane = [
                    (gx * cell_m) as f32,
                    (-gy * cell_m) as f32,
                    (-s.centre[2]
                        + gx * (x0_m + 0.5 * cell_m - s.centre[0])
                        + gy * (top_m - 0.5 * cell_m - s.centre[1])) as f32,
                ];
                let target = Target {
                    inv_z: &mut depth,
                    ids: &mut ids,
                    width,
                    height,
                    clip: [0, width as i32 - 1, 0, height as i32 - 1],
                };
                fill_polygon(target, &ring, plane, id, &mut scratch);
            }
            if index == 0 {
                mask = ids
                    .iter()
                    .map(|&id| {
                        let leaf = id != u32::MAX && scene.surfaces[id as usize].material == Material::Leaf;
                        if leaf { 255 } else { 0 }
                    })
                    .collect();
            }
        }
        let backdrop_z = match scene.background {
            Background::Lab { backdrop_z, .. } => Some(backdrop_z),
            Background::Field { .. } => None,
        };
        // Millimetres as the RGB-D frames store them; 1 mm at least, so that 0 stays "none".
        let depth_mm = (depth.iter().zip(&ids))
            .map(|(&neg_z, &id)| {
                let z = if id == u32::MAX { backdrop_z } else { Some(-neg_z) };
                z.map_or(0, |z| {
                    (f64::from(z) * 1000.0).round().clamp(1.0, f64::from(u16::MAX)) as u16
                })
            })
            .collect();
        Ok(Self {
            x0_m,
            top_m,
            cell_m,
            width,
            height,
            mask,
            depth_mm,
        })
    }

    /// The map as the recording reader returns it (`gt_wall.png` in the geometry of
    /// `meta.json → truth`): the same cells, the bottom edge `top_m − height · cell_m`.
    pub(crate) fn to_map(&self) -> Result<WallMap, SimError> {
        WallMap::from_leaves(self.geometry()?, self.mask.iter().map(|&v| v >= 128).collect())
    }

    /// The depth map as the recording reader returns it (`gt_depth_wall.png`, the geometry of
    /// `gt_wall.png`).
    pub(crate) fn to_depth(&self) -> Result<DepthWall, SimError> {
        DepthWall::new(self.geometry()?, self.depth_mm.clone())
    }

    fn geometry(&self) -> Result<WallGeometry, SimError> {
        WallGeometry::new(
            self.width,
            self.height,
            self.x0_m,
            self.top_m - self.height as f64 * self.cell_m,
            self.cell_m,
        )
    }

    /// `gt_zones.csv`: header `x_m,z1,…,zN` (z1 the lowest zone), one row per `step_m` bin
    /// along the map, each value the fraction of the zone's cells in the bin that are leaf.
    pub(crate) fn zones_csv(&self, canopy: (f64, f64), zones: usize, step_m: f64) -> String {
        let mut out = String::from("x_m");
        for z in 1..=zones {
            out.push_str(&format!(",z{z}"));
        }
        out.push('\n');
        let per_bin = ((step_m / self.cell_m).round() as usize).max(1);
        // Rows of each zone: cells whose centre height lies in [bottom, top).
        let rows: Vec<Vec<usize>> = (0..zones)
            .map(|z| {
                let (b, t) = height_band(canopy.0, canopy.1, zones, z);
                (0..self.height)
                    .filter(|&j| {
                        let y = self.top_m - (j as f64 + 0.5) * self.cell_m;
                        y >= b && y < t
                    })
                    .collect()
            })
            .collect();
        let mut c0 = 0;
        while c0 < self.width {
            let c1 = (c0 + per_bin).min(self.width);
            let x = self.x0_m + (c0 + c1) as f64 / 2.0 * self.cell_m;
            out.push_str(&format!("{x:.4}"));
            for rs in &rows {
                let (mut leaf, mut all) = (0usize, 0usize);
                for &j in rs {
                    for i in c0..c1 {
                        leaf += (self.mask[j * self.width + i] != 0) as usize;
                        all += 1;
                    }
                }
                out.push_str(&format!(",{:.4}", leaf as f64 / all.max(1) as f64));
            }
            out.push('\n');
            c0 = c1;
        }
        out
    }
}

/// The truth of a pass: the map of `scene`'s near row over every wall point the camera sees,
/// the image's width at the wall's mid-plane beyond both ends of the travel (the camera from
/// `x = 0` to `last_x_m`), from the ground to 10 cm above the canopy, rounded up to 10 cm.
pub(crate) fn pass_raster(
    config: &SimConfig,
    k: &Intrinsics,
    scene: &Scene,
    last_x_m: f64,
) -> Result<Raster, SimError> {
    let d = config.scene.wall_distance_m;
    let view = (k.cx_px.max(k.width_px as f64 - 1.0 - k.cx_px) * d / k.focal_px * 100.0).ceil() / 100.0;
    let canopy_h = config.canopy_heights_m();
    let wall_top_m = ((canopy_h.1 + 0.1) * 10.0).ceil() / 10.0;
    Raster::draw(scene, -view, last_x_m + view, wall_top_m, config.truth.wall_cell_m)
}

/// The simulator's exact wall map of the pass `config` describes, in memory: the map a
/// recording of `config` holds as `gt_wall.png`, read back as [`crate::recording::Recording::gt_wall`]
/// reads it.
///
/// The scene depends on the camera, the scene and the seed only; the map covers the travel of a
/// copy of `config` that moves at a constant speed in a few steps to the pass's end (so that a
/// stop-and-go profile and a constant one give the same map), and the camera's view beyond both
/// ends.
pub fn truth_wall(config: &SimConfig) -> Result<WallMap, SimError> {
    Ok(truth_walls(config)?.0)
}

/// [`truth_wall`] and, on the same cells, the depth of the nearest surface
/// ([`DepthWall`], what a recording of `config` holds as `gt_depth_wall.png`), drawn together.
pub fn truth_walls(config: &SimConfig) -> Result<(WallMap, DepthWall), SimError> {
    let c = truth_pass(config)?;
    raster_truth(&c, &c.camera.intrinsics()?, &Scene::generate(&c)?)
}

/// [`truth_walls`] of `config`'s pass whose camera `k` and scene `scene` are already built.
pub(crate) fn pass_truth(config: &SimConfig, k: &Intrinsics, scene: &Scene) -> Result<(WallMap, DepthWall), SimError> {
    raster_truth(&truth_pass(config)?, k, scene)
}

/// The copy of `config` the truth is drawn along, validated: frames at 0, L/n, …, L (the last
/// at the pass's end, so the map covers it), at a constant speed, no sensors.
fn truth_pass(config: &SimConfig) -> Result<SimConfig, SimError> {
    let mut c = config.clone();
    let steps = (c.length_m / 40.0).ceil().max(2.0);
    c.camera.fps = 1.0;
    c.camera.exposure_s = c.camera.exposure_s.min(1.0);
    c.camera.readout_s = c.camera.readout_s.min(1.0);
    c.motion = MotionProfile::Constant {
        speed_mps: c.length_m / steps,
    };
    c.sensors.ir.enabled = false;
    c.sensors.lidar.enabled = false;
    c.sensors.rgbd.enabled = false;
    c.truth.enabled = true;
    c.validate()?;
    Ok(c)
}

/// The wall map and the depth map of the truth pass `c` over `scene`.
fn raster_truth(c: &SimConfig, k: &Intrinsics, scene: &Scene) -> Result<(WallMap, DepthWall), SimError> {
    let samples = c
        .motion
        .trajectory(c.length_m, c.camera.fps, c.encoder.ticks_per_m, c.seed);
    let last_x_m = samples.last().map_or(0.0, |s| s.x_m);
    let raster = pass_raster(c, k, scene, last_x_m)?;
    Ok((raster.to_map()?, raster.to_depth()?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pass::{WallSchedule, ZoneTruth, against_truth};
    use sflm_control::{DecisionConfig, ZoneLayout};

    /// A post and a cordon at canopy depth: the depth map sees them in the canopy band, the
    /// leaf map does not, so the depth oracle sprays them where the leaf oracle stays closed,
    /// and it is scored as waste against the leaves.
    #[test]
    fn wood_at_canopy_depth_makes_the_depth_oracle_spray_where_the_leaf_oracle_does_not() {
        let c = SimConfig::preset("june").unwrap();
        let mut scene = Scene::empty(&c).unwrap();
        // Leaves over 0.5 .. 1.5 m at 1.25 .. 1.35 m high and 1.44 .. 1.55 m deep; in the band
        // too, a cordon 4.4 cm tall under them along 0 .. 4 m and a 9 cm post at 3.0 m.
        for i in 0..10 {
            let (x, z) = (0.55 + 0.1 * i as f64, 1.44 + 0.012 * i as f64);
            scene.add_leaf([x, 1.25, z], 0.1, std::f64::consts::FRAC_PI_2, true);
        }
        scene.add_quad(Material::Bark, [2.0, 1.15, 1.48], (2.0, 0.022));
        scene.add_quad(Material::Post, [3.0, 0.9, 1.52], (0.045, 0.9));
        let band_m = scene.canopy_band_m().unwrap();
        assert!(band_m.0 < 1.48 && 1.52 < band_m.1, "{band_m:?}");
        let raster = Raster::draw(&scene, 0.0, 4.0, 2.0, 0.01).unwrap();
        // A leaf cell, and the post, in depth; the post is no leaf.
        let depth = raster.to_depth().unwrap();
        let at = |x: f64, y: f64| ((2.0 - y) / 0.01) as usize * raster.width + (x / 0.01) as usize;
        let band_mm = (band_m.0 * 1000.0).floor() as u16..=(band_m.1 * 1000.0).ceil() as u16;
        assert_eq!(raster.mask[at(1.0, 1.27)], 255);
        assert!(band_mm.contains(&depth.depth_mm()[at(1.0, 1.27)]));
        assert_eq!((raster.mask[at(3.0, 1.27)], depth.depth_mm()[at(3.0, 1.27)]), (0, 1520));
        assert_eq!(depth.depth_mm()[at(2.5, 1.0)], 0, "the field's sky: nothing");
        let layout = ZoneLayout {
            nozzles: 4,
            bottom_m: 0.9,
            top_m: 1.7,
        };
        let leaf = ZoneTruth::from_wall(&raster.to_map().unwrap(), &layout).unwrap();
        let seen = ZoneTruth::from_depth(&depth, band_m, &layout).unwrap();
        let s = against_truth(
            &leaf,
            Some(&seen),
            DecisionConfig::default(),
            &WallSchedule::closed(4),
            (0.2, 3.8),
        )
        .unwrap();
        let (o, d) = (s.oracle.overall(), s.depth_oracle.unwrap().overall());
        let (o_saving, d_saving) = (o.saving().unwrap(), d.saving().unwrap());
        assert!((0.0..o_saving).contains(&d_saving), "depth {d:?}, leaf {o:?}");
        // The post's 9 cm on all four nozzles at least, and the cordon's zone (nozzle 2,
        // 1.1 .. 1.3 m, 22 % cordon) along the stretch beyond the leaves.
        assert!(d.open_m - o.open_m > 4.0 * 0.09 + 2.0, "depth {d:?}, leaf {o:?}");
        assert_eq!((o.missed(), d.missed()), (Some(0.0), Some(0.0)));
        // Around the post the leaf oracle stays closed and the depth oracle opens every nozzle.
        let schedule = s.depth_oracle_schedule.unwrap();
        for n in 0..4 {
            assert_eq!(s.oracle_schedule.value_at(n, 3.0), 0.0, "nozzle {}", n + 1);
            assert_eq!(schedule.value_at(n, 3.0), 1.0, "nozzle {}", n + 1);
        }
    }

    #[test]
    fn a_placed_leaf_lands_on_the_wall_map_at_its_position_and_size() {
        let c = SimConfig::preset("june").unwrap();
        let mut scene = Scene::empty(&c).unwrap();
        // Tip up: the blade spans x ∈ 1 ± 0.075·(0.75 reach) and y up to 1.3 + 0.1.
        scene.add_leaf([1.0, 1.3, 1.5], 0.1, std::f64::consts::FRAC_PI_2, true);
        let m = Raster::draw(&scene, 0.0, 2.0, 2.0, 0.01).unwrap();
        assert_eq!((m.width, m.height), (200, 200));
        let at = |x: f64, y: f64| m.mask[((2.0 - y) / 0.01) as usize * m.width + (x / 0.01) as usize];
        assert_eq!(at(1.0, 1.35), 255);
        assert_eq!(at(1.0, 1.42), 0, "beyond the tip");
        assert_eq!(at(1.3, 1.35), 0);
        let zones = m.zones_csv((1.0, 1.5), 5, 0.05);
        let lines: Vec<&str> = zones.lines().collect();
        assert_eq!(lines[0], "x_m,z1,z2,z3,z4,z5");
        assert_eq!(lines.len(), 1 + 40);
        // The bin over x = 1.0–1.05, zone 4 (1.3–1.4 m) is mostly leaf; zone 1 is empty.
        let row: Vec<f64> = lines[21].split(',').map(|v| v.parse().unwrap()).collect();
        assert!((row[0] - 1.025).abs() < 1e-9);
        assert!(row[4] > 0.5, "{row:?}");
        assert_eq!(row[1], 0.0);
    }
}
