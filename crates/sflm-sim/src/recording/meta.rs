//! `meta.json`: what a recording says about its camera, scene, sensors and truth.

use std::path::Path;

use serde_json::Value;
use sflm_core::Direction;

use super::error::RecordingError;
use crate::wall::{MAX_WALL_PX, WallGeometry};

/// Camera keys of `meta.json → camera`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMeta {
    /// Focal length, pixels.
    pub focal_px: f64,
    /// Principal point x, pixels (pixel centres at integers).
    pub cx_px: f64,
    /// Principal point y, pixels.
    pub cy_px: f64,
    /// Image width, pixels.
    pub width_px: usize,
    /// Image height, pixels.
    pub height_px: usize,
    /// Frames per second.
    pub fps: f64,
    /// Optical centre at frame 0, `[x, y, z]` metres.
    pub position_m: [f64; 3],
    /// World x component of image +x: `-1` when the static scene moves rightward, `+1` otherwise.
    pub image_x_sign: f64,
    /// World y component of image +y: `-1` (image y down, world y up).
    pub image_y_sign: f64,
}

/// Scene keys of `meta.json → scene`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneMeta {
    /// Nearest z of any near-row leaf, metres.
    pub canopy_min_m: f64,
    /// Farthest z of any near-row leaf, metres.
    pub canopy_max_m: f64,
    /// Image motion of the static scene.
    pub direction: Direction,
    /// Camera to the wall's mid-plane, metres.
    pub wall_distance_m: f64,
    /// Depth over which leaf centres spread, metres.
    pub wall_thickness_m: f64,
}

/// `meta.json → sensors.ir_barrier`.
#[derive(Debug, Clone, PartialEq)]
pub struct IrMeta {
    /// Receiver heights, metres, in column order `r1..rN`.
    pub heights_m: Vec<f64>,
    /// Samples per second.
    pub rate_hz: f64,
    /// Beam spot diameter, metres.
    pub spot_m: f64,
}

/// `meta.json → sensors.lidar`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarMeta {
    /// Scanner centre at `x = 0`, metres.
    pub position_m: [f64; 3],
    /// Revolutions per second.
    pub rate_hz: f64,
    /// Samples per revolution.
    pub samples_per_rev: usize,
    /// Beam divergence, degrees.
    pub divergence_deg: f64,
}

/// `meta.json → sensors.rgbd`.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbdMeta {
    /// Folder of the depth PNGs, relative to the recording.
    pub folder: String,
    /// Stereo baseline, metres.
    pub baseline_m: f64,
}

/// `meta.json → truth`.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthMeta {
    /// File of the wall map, relative to the recording.
    pub wall_png: String,
    /// World x of column 0's left edge, metres.
    pub x0_m: f64,
    /// Height of row 0's top edge, metres.
    pub top_m: f64,
    /// Cell size, metres.
    pub cell_m: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Lower edge of the canopy band, metres.
    pub canopy_bottom_m: f64,
    /// Upper edge of the canopy band, metres.
    pub canopy_top_m: f64,
}

impl TruthMeta {
    /// The geometry of the whole wall map.
    pub fn geometry(&self) -> Result<WallGeometry, crate::SimError> {
        WallGeometry::new(
            self.width,
            self.height,
            self.x0_m,
            self.top_m - self.height as f64 * self.cell_m,
            self.cell_m,
        )
    }
}

/// The keys of `meta.json` the bench reads.
#[derive(Debug, Clone, PartialEq)]
pub struct Meta {
    /// Preset the config started from.
    pub preset: String,
    /// Seed of the scene and the noise.
    pub seed: u64,
    /// Number of frames.
    pub frames: usize,
    /// The camera.
    pub camera: CameraMeta,
    /// The scene.
    pub scene: SceneMeta,
    /// The IR barrier, if recorded.
    pub ir: Option<IrMeta>,
    /// The LIDAR, if recorded.
    pub lidar: Option<LidarMeta>,
    /// The RGB-D camera, if recorded.
    pub rgbd: Option<RgbdMeta>,
    /// The wall ground truth, if recorded.
    pub truth: Option<TruthMeta>,
}

/// Reads `meta.json` keys with errors naming the file and the key.
struct Keys<'a> {
    path: &'a Path,
    root: &'a Value,
}

impl Keys<'_> {
    fn get(&self, key: &str) -> Result<&Value, RecordingError> {
        let mut v = self.root;
        for part in key.split('.') {
            v = v.get(part).ok_or_else(|| RecordingError::MissingKey {
                path: self.path.to_path_buf(),
                key: key.to_string(),
            })?;
        }
        Ok(v)
    }

    fn bad(&self, key: &str, v: &Value, expected: &str) -> RecordingError {
        RecordingError::BadValue {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            value: v.to_string(),
            expected: expected.to_string(),
        }
    }

    /// A finite number in `min..=max`.
    fn num(&self, key: &str, min: f64, max: f64) -> Result<f64, RecordingError> {
        let v = self.get(key)?;
        match v.as_f64() {
            Some(x) if x.is_finite() && (min..=max).contains(&x) => Ok(x),
            _ => Err(self.bad(key, v, &format!("a number in {min} ..= {max}"))),
        }
    }

    fn int(&self, key: &str, min: u64, max: u64) -> Result<u64, RecordingError> {
        let v = self.get(key)?;
        match v.as_u64() {
            Some(x) if (min..=max).contains(&x) => Ok(x),
            _ => Err(self.bad(key, v, &format!("an integer in {min} ..= {max}"))),
        }
    }

    fn string(&self, key: &str) -> Result<String, RecordingError> {
        let v = self.get(key)?;
        v.as_str()
            .map(str::to_string)
            .ok_or_else(|| self.bad(key, v, "a string"))
    }

    fn vec3(&self, key: &str) -> Result<[f64; 3], RecordingError> {
        let v = self.get(key)?;
        let arr = v.as_array().filter(|a| a.len() == 3);
        let nums: Option<Vec<f64>> = arr.map(|a| a.iter().filter_map(Value::as_f64).collect());
        match nums {
            Some(n) if n.len() == 3 && n.iter().all(|x| x.is_finite()) => Ok([n[0], n[1], n[2]]),
            _ => Err(self.bad(key, v, "an array of 3 finite numbers")),
        }
    }

    /// `None` when the key holds `null`.
    fn is_null(&self, key: &str) -> Result<bool, RecordingError> {
        Ok(self.get(key)?.is_null())
    }
}

/// Largest plausible image side, pixels.
const MAX_SIDE_PX: u64 = 1 << 15;

pub(crate) fn parse_meta(path: &Path, text: &str) -> Result<Meta, RecordingError> {
    let root: Value = serde_json::from_str(text).map_err(|source| RecordingError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    let k = Keys { path, root: &root };
    let format = k.string("format")?;
    if format != "sflm-recording" {
        return Err(k.bad("format", k.get("format")?, "\"sflm-recording\""));
    }
    k.int("version", 1, 1)?;
    let width_px = k.int("camera.width", 1, MAX_SIDE_PX)? as usize;
    let height_px = k.int("camera.height", 1, MAX_SIDE_PX)? as usize;
    let axis_sign = |key: &str, index: usize| -> Result<f64, RecordingError> {
        let a = k.vec3(key)?;
        let s = a[index];
        if (s.abs() - 1.0).abs() > 1e-9 || a.iter().enumerate().any(|(i, &c)| i != index && c != 0.0) {
            return Err(k.bad(
                key,
                k.get(key)?,
                "an axis along ±world x (image x) or ±world y (image y)",
            ));
        }
        Ok(s)
    };
    let camera = CameraMeta {
        focal_px: k.num("camera.focal_px", 1.0, 1e6)?,
        cx_px: k.num("camera.cx", -0.5, width_px as f64)?,
        cy_px: k.num("camera.cy", -0.5, height_px as f64)?,
        width_px,
        height_px,
        fps: k.num("camera.fps", 1e-3, 1e5)?,
        position_m: k.vec3("extrinsics.position_m")?,
        image_x_sign: axis_sign("extrinsics.image_x_axis", 0)?,
        image_y_sign: axis_sign("extrinsics.image_y_axis", 1)?,
    };
    let direction = match k.string("scene.direction")?.as_str() {
        "rightward" => Direction::Rightward,
        "leftward" => Direction::Leftward,
        _ => return Err(k.bad("scene.direction", k.get("scene.direction")?, "rightward or leftward")),
    };
    let canopy_min_m = k.num("scene.canopy_min_m", 1e-3, 1e4)?;
    let scene = SceneMeta {
        canopy_min_m,
        canopy_max_m: k.num("scene.canopy_max_m", canopy_min_m, 1e4)?,
        direction,
        wall_distance_m: k.num("scene.wall_distance_m", 1e-3, 1e4)?,
        wall_thickness_m: k.num("scene.wall_thickness_m", 0.0, 1e4)?,
    };
    let ir = if k.is_null("sensors.ir_barrier")? {
        None
    } else {
        let key = "sensors.ir_barrier.heights_m";
        let v = k.get(key)?;
        let heights: Option<Vec<f64>> = v
            .as_array()
            .map(|a| {
                a.iter()
                    .map(|h| h.as_f64().filter(|x| x.is_finite()))
                    .collect::<Option<Vec<f64>>>()
            })
            .unwrap_or(None);
        let heights_m = heights
            .filter(|h| !h.is_empty())
            .ok_or_else(|| k.bad(key, v, "a non-empty array of heights in metres"))?;
        Some(IrMeta {
            heights_m,
            rate_hz: k.num("sensors.ir_barrier.rate_hz", 1e-3, 1e6)?,
            spot_m: k.num("sensors.ir_barrier.spot_m", 0.0, 10.0)?,
        })
    };
    let lidar = if k.is_null("sensors.lidar")? {
        None
    } else {
        Some(LidarMeta {
            position_m: k.vec3("sensors.lidar.position_m")?,
            rate_hz: k.num("sensors.lidar.rate_hz", 1e-3, 1e4)?,
            samples_per_rev: k.int("sensors.lidar.samples_per_rev", 1, 1 << 20)? as usize,
            divergence_deg: k.num("sensors.lidar.divergence_deg", 0.0, 90.0)?,
        })
    };
    let rgbd = if k.is_null("sensors.rgbd")? {
        None
    } else {
        Some(RgbdMeta {
            folder: k.string("sensors.rgbd.folder")?,
            baseline_m: k.num("sensors.rgbd.baseline_m", 0.0, 100.0)?,
        })
    };
    let truth = if k.is_null("truth")? {
        None
    } else {
        let canopy_bottom_m = k.num("truth.canopy_bottom_m", -1e4, 1e4)?;
        Some(TruthMeta {
            wall_png: k.string("truth.wall_png")?,
            x0_m: k.num("truth.x0_m", -1e6, 1e6)?,
            top_m: k.num("truth.top_m", -1e4, 1e4)?,
            cell_m: k.num("truth.cell_m", 1e-4, 1.0)?,
            width: k.int("truth.width", 1, MAX_WALL_PX as u64)? as usize,
            height: k.int("truth.height", 1, MAX_WALL_PX as u64)? as usize,
            canopy_bottom_m,
            canopy_top_m: k.num("truth.canopy_top_m", canopy_bottom_m, 1e4)?,
        })
    };
    Ok(Meta {
        preset: k.string("preset")?,
        seed: k.int("seed", 0, u64::MAX)?,
        frames: k.int("frames", 1, u32::MAX as u64)? as usize,
        camera,
        scene,
        ir,
        lidar,
        rgbd,
        truth,
    })
}

