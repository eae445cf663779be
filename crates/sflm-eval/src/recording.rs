//! The recording reader: the directory layout of `docs/RECORDING.md` (format version 1).
//!
//! [`Recording::open`] reads and checks `meta.json` and `trajectory.csv`; frames, RGB-D depth
//! images and the sensor files are read on demand. Every error names the file and what is wrong
//! with it (the key, the line, the value and what was expected), so a hand-made or damaged
//! recording is easy to fix. The rest of sflm reads recordings only through this type.
//!
//! Only the keys the bench uses are read; unknown keys are ignored, so a later writer may add
//! some. A sensor whose `meta.json` entry is `null` is reported as absent (`None`), not as an
//! error, until its data is asked for.

use std::fs;
use std::path::{Path, PathBuf};

use image::{GrayImage, ImageBuffer, Luma, RgbImage};
use serde_json::Value;
use sflm_core::Direction;
use thiserror::Error;

use crate::{WallGeometry, WallMap};

/// What can be wrong with a recording.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum RecordingError {
    /// A file cannot be read.
    #[error("cannot read {}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// `meta.json` is not JSON.
    #[error("{} is not valid JSON", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// A key `meta.json` must hold is missing.
    #[error("{}: missing key {key}", path.display())]
    MissingKey {
        /// The file.
        path: PathBuf,
        /// Dotted key, e.g. `camera.focal_px`.
        key: String,
    },
    /// A key holds a value of the wrong type or outside its range.
    #[error("{}: invalid {key} = {value} (expected {expected})", path.display())]
    BadValue {
        /// The file.
        path: PathBuf,
        /// Dotted key or column name.
        key: String,
        /// The value found, as text.
        value: String,
        /// What was expected.
        expected: String,
    },
    /// A CSV line cannot be read.
    #[error("{} line {line}: {message}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// Line number, 1-based (the header is line 1).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// An image cannot be decoded.
    #[error("cannot decode image {}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: image::ImageError,
    },
    /// An image has the wrong size.
    #[error("{} is {width}x{height}, expected {expected_width}x{expected_height}", path.display())]
    ImageSize {
        /// The file.
        path: PathBuf,
        /// Width found.
        width: u32,
        /// Height found.
        height: u32,
        /// Width expected.
        expected_width: u32,
        /// Height expected.
        expected_height: u32,
    },
    /// A frame index past the end.
    #[error("frame {index} does not exist (the recording holds {frames} frames, 0..{frames})")]
    FrameIndex {
        /// Index asked for.
        index: usize,
        /// Frames in the recording.
        frames: usize,
    },
    /// A sensor's data was asked for, but `meta.json` says it was not recorded.
    #[error("{}: {key} is null (the recording has no {key} data)", path.display())]
    Absent {
        /// `meta.json`.
        path: PathBuf,
        /// Key of the sensor, e.g. `sensors.lidar`.
        key: &'static str,
    },
}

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
    pub fn geometry(&self) -> Result<WallGeometry, crate::EvalError> {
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

/// One row of `trajectory.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Exposure time, seconds.
    pub t_s: f64,
    /// Camera position along the row, metres.
    pub x_m: f64,
    /// True speed, m/s.
    pub speed_mps: f64,
}

/// One row of `ir_barrier.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct IrSample {
    /// Time, seconds.
    pub t_s: f64,
    /// Vehicle position, metres.
    pub x_m: f64,
    /// Per receiver (order of [`IrMeta::heights_m`]): true when the line of sight is blocked.
    pub blocked: Vec<bool>,
}

/// One row of `lidar.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarSample {
    /// Time, seconds.
    pub t_s: f64,
    /// Vehicle position, metres.
    pub x_m: f64,
    /// Beam angle, degrees: 0 towards the wall (+z), 90 up.
    pub angle_deg: f64,
    /// Range, metres; 0 = no valid return.
    pub range_m: f64,
}

/// An open recording directory.
#[derive(Debug, Clone)]
pub struct Recording {
    dir: PathBuf,
    meta: Meta,
    trajectory: Vec<Pose>,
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

fn parse_meta(path: &Path, text: &str) -> Result<Meta, RecordingError> {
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
            width: k.int("truth.width", 1, crate::metrics::MAX_WALL_PX as u64)? as usize,
            height: k.int("truth.height", 1, crate::metrics::MAX_WALL_PX as u64)? as usize,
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

/// A CSV file split into rows of numbers, with its header checked.
fn read_csv(path: &Path, header_prefix: &[&str]) -> Result<(Vec<String>, Vec<Vec<f64>>), RecordingError> {
    let text = fs::read_to_string(path).map_err(|source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap_or("")
        .trim()
        .split(',')
        .map(str::to_string)
        .collect();
    if header.len() < header_prefix.len() || header.iter().zip(header_prefix).any(|(a, b)| a != b) {
        return Err(RecordingError::Csv {
            path: path.to_path_buf(),
            line: 1,
            message: format!(
                "header {:?}, expected it to start with {}",
                header.join(","),
                header_prefix.join(",")
            ),
        });
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != header.len() {
            return Err(RecordingError::Csv {
                path: path.to_path_buf(),
                line: i + 2,
                message: format!("{} fields, expected {} (as the header)", fields.len(), header.len()),
            });
        }
        let mut row = Vec::with_capacity(fields.len());
        for (name, f) in header.iter().zip(&fields) {
            match f.trim().parse::<f64>() {
                Ok(x) if x.is_finite() => row.push(x),
                _ => {
                    return Err(RecordingError::Csv {
                        path: path.to_path_buf(),
                        line: i + 2,
                        message: format!("column {name}: {f:?} is not a finite number"),
                    });
                }
            }
        }
        rows.push(row);
    }
    Ok((header, rows))
}

impl Recording {
    /// Opens the recording in `dir`: reads and checks `meta.json` and `trajectory.csv` (one row
    /// per frame, times and positions non-decreasing).
    pub fn open(dir: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let dir = dir.as_ref().to_path_buf();
        let meta_path = dir.join("meta.json");
        let text = fs::read_to_string(&meta_path).map_err(|source| RecordingError::Io {
            path: meta_path.clone(),
            source,
        })?;
        let meta = parse_meta(&meta_path, &text)?;
        let traj_path = dir.join("trajectory.csv");
        let (_, rows) = read_csv(&traj_path, &["t_s", "x_m", "speed_mps"])?;
        if rows.len() != meta.frames {
            return Err(RecordingError::Csv {
                path: traj_path,
                line: rows.len() + 1,
                message: format!("{} rows, but meta.json says {} frames", rows.len(), meta.frames),
            });
        }
        let mut trajectory: Vec<Pose> = Vec::with_capacity(rows.len());
        for (i, r) in rows.iter().enumerate() {
            let pose = Pose {
                t_s: r[0],
                x_m: r[1],
                speed_mps: r[2],
            };
            if let Some(prev) = trajectory.last()
                && (pose.t_s < prev.t_s || pose.x_m < prev.x_m)
            {
                return Err(RecordingError::Csv {
                    path: traj_path,
                    line: i + 2,
                    message: "time and position must not decrease from row to row".into(),
                });
            }
            if pose.speed_mps < 0.0 {
                return Err(RecordingError::Csv {
                    path: traj_path,
                    line: i + 2,
                    message: format!("speed_mps {} is negative (expected >= 0)", pose.speed_mps),
                });
            }
            trajectory.push(pose);
        }
        Ok(Self { dir, meta, trajectory })
    }

    /// The recording's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The keys of `meta.json`.
    pub fn meta(&self) -> &Meta {
        &self.meta
    }

    /// One pose per frame.
    pub fn trajectory(&self) -> &[Pose] {
        &self.trajectory
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.meta.frames
    }

    fn frame_path(&self, folder: &str, index: usize) -> Result<PathBuf, RecordingError> {
        if index >= self.meta.frames {
            return Err(RecordingError::FrameIndex {
                index,
                frames: self.meta.frames,
            });
        }
        Ok(self.dir.join(folder).join(format!("{index:05}.png")))
    }

    fn check_size(&self, path: &Path, w: u32, h: u32) -> Result<(), RecordingError> {
        let (ew, eh) = (self.meta.camera.width_px as u32, self.meta.camera.height_px as u32);
        if (w, h) != (ew, eh) {
            return Err(RecordingError::ImageSize {
                path: path.to_path_buf(),
                width: w,
                height: h,
                expected_width: ew,
                expected_height: eh,
            });
        }
        Ok(())
    }

    fn decode(path: &Path) -> Result<image::DynamicImage, RecordingError> {
        image::open(path).map_err(|source| match source {
            image::ImageError::IoError(source) => RecordingError::Io {
                path: path.to_path_buf(),
                source,
            },
            source => RecordingError::Image {
                path: path.to_path_buf(),
                source,
            },
        })
    }

    /// Frame `index` (`frames/{index:05}.png`), RGB.
    pub fn frame(&self, index: usize) -> Result<RgbImage, RecordingError> {
        let path = self.frame_path("frames", index)?;
        let img = Self::decode(&path)?.into_rgb8();
        self.check_size(&path, img.width(), img.height())?;
        Ok(img)
    }

    /// The RGB-D depth of frame `index` (`rgbd/{index:05}.png`), millimetres, 0 = no value.
    pub fn rgbd_depth(&self, index: usize) -> Result<ImageBuffer<Luma<u16>, Vec<u16>>, RecordingError> {
        let Some(rgbd) = &self.meta.rgbd else {
            return Err(self.absent("sensors.rgbd"));
        };
        let path = self.frame_path(&rgbd.folder, index)?;
        let img = Self::decode(&path)?;
        if !matches!(img.color(), image::ColorType::L16) {
            return Err(RecordingError::BadValue {
                path,
                key: "pixel type".into(),
                value: format!("{:?}", img.color()),
                expected: "16-bit grey (L16), millimetres".into(),
            });
        }
        let img = img.into_luma16();
        self.check_size(&path, img.width(), img.height())?;
        Ok(img)
    }

    fn absent(&self, key: &'static str) -> RecordingError {
        RecordingError::Absent {
            path: self.dir.join("meta.json"),
            key,
        }
    }

    /// The IR barrier's samples (`ir_barrier.csv`), one column per receiver of
    /// [`IrMeta::heights_m`].
    pub fn ir_samples(&self) -> Result<Vec<IrSample>, RecordingError> {
        let Some(ir) = &self.meta.ir else {
            return Err(self.absent("sensors.ir_barrier"));
        };
        let path = self.dir.join("ir_barrier.csv");
        let (header, rows) = read_csv(&path, &["t_s", "x_m"])?;
        if header.len() != 2 + ir.heights_m.len() {
            return Err(RecordingError::Csv {
                path,
                line: 1,
                message: format!(
                    "{} receiver columns, but meta.json → sensors.ir_barrier.heights_m has {}",
                    header.len() - 2,
                    ir.heights_m.len()
                ),
            });
        }
        let mut out = Vec::with_capacity(rows.len());
        for (i, r) in rows.into_iter().enumerate() {
            let mut blocked = Vec::with_capacity(r.len() - 2);
            for (name, &v) in header[2..].iter().zip(&r[2..]) {
                if v != 0.0 && v != 1.0 {
                    return Err(RecordingError::Csv {
                        path,
                        line: i + 2,
                        message: format!("column {name}: {v} is neither 0 (free) nor 1 (blocked)"),
                    });
                }
                blocked.push(v == 1.0);
            }
            out.push(IrSample {
                t_s: r[0],
                x_m: r[1],
                blocked,
            });
        }
        Ok(out)
    }

    /// The LIDAR's samples (`lidar.csv`).
    pub fn lidar_samples(&self) -> Result<Vec<LidarSample>, RecordingError> {
        if self.meta.lidar.is_none() {
            return Err(self.absent("sensors.lidar"));
        }
        let path = self.dir.join("lidar.csv");
        let (header, rows) = read_csv(&path, &["t_s", "x_m", "angle_deg", "range_m"])?;
        if header.len() != 4 {
            return Err(RecordingError::Csv {
                path,
                line: 1,
                message: format!("{} columns, expected 4 (t_s,x_m,angle_deg,range_m)", header.len()),
            });
        }
        let mut out = Vec::with_capacity(rows.len());
        for (i, r) in rows.into_iter().enumerate() {
            if r[3] < 0.0 {
                return Err(RecordingError::Csv {
                    path,
                    line: i + 2,
                    message: format!("range_m {} is negative (expected >= 0; 0 = no return)", r[3]),
                });
            }
            out.push(LidarSample {
                t_s: r[0],
                x_m: r[1],
                angle_deg: r[2],
                range_m: r[3],
            });
        }
        Ok(out)
    }

    /// The exact wall ground truth (`gt_wall.png`, 255 leaf), in the geometry of
    /// `meta.json → truth`.
    pub fn gt_wall(&self) -> Result<WallMap, RecordingError> {
        let Some(truth) = &self.meta.truth else {
            return Err(self.absent("truth"));
        };
        let path = self.dir.join(&truth.wall_png);
        let img: GrayImage = Self::decode(&path)?.into_luma8();
        if (img.width() as usize, img.height() as usize) != (truth.width, truth.height) {
            return Err(RecordingError::ImageSize {
                path,
                width: img.width(),
                height: img.height(),
                expected_width: truth.width as u32,
                expected_height: truth.height as u32,
            });
        }
        let bad = |e: crate::EvalError| RecordingError::BadValue {
            path: self.dir.join("meta.json"),
            key: "truth".into(),
            value: e.to_string(),
            expected: "a valid wall geometry".into(),
        };
        let geometry = truth.geometry().map_err(bad)?;
        WallMap::from_gray(geometry, &img).map_err(bad)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A minimal meta.json of a 40×30 recording with every sensor and the truth.
    pub(crate) fn meta_json(frames: usize) -> String {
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

    fn write(dir: &Path, name: &str, text: &str) {
        fs::write(dir.join(name), text).unwrap();
    }

    fn minimal(dir: &Path) {
        write(dir, "meta.json", &meta_json(2));
        write(
            dir,
            "trajectory.csv",
            "t_s,x_m,speed_mps,encoder_ticks\n0,0,0.5,0\n0.1,0.05,0.5,100\n",
        );
    }

    #[test]
    fn opens_a_minimal_recording() {
        let tmp = tempfile::tempdir().unwrap();
        minimal(tmp.path());
        let rec = Recording::open(tmp.path()).unwrap();
        assert_eq!(rec.frames(), 2);
        assert_eq!(rec.meta().scene.direction, Direction::Rightward);
        assert_eq!(rec.meta().camera.image_x_sign, -1.0);
        assert_eq!(rec.trajectory()[1].x_m, 0.05);
        assert_eq!(rec.meta().ir.as_ref().unwrap().heights_m, vec![0.5, 1.0]);
        write(tmp.path(), "ir_barrier.csv", "t_s,x_m,r1,r2\n0,0,1,0\n");
        assert_eq!(rec.ir_samples().unwrap()[0].blocked, vec![true, false]);
        write(tmp.path(), "lidar.csv", "t_s,x_m,angle_deg,range_m\n0,0,0.0,1.0\n");
        assert_eq!(rec.lidar_samples().unwrap()[0].range_m, 1.0);
    }

    #[test]
    fn errors_name_the_file_and_the_fault() {
        let tmp = tempfile::tempdir().unwrap();
        let err = Recording::open(tmp.path()).unwrap_err().to_string();
        assert!(err.contains("meta.json"), "{err}");
        write(
            tmp.path(),
            "meta.json",
            &meta_json(2).replace("\"focal_px\":100.0", "\"focal_px\":-1"),
        );
        let err = Recording::open(tmp.path()).unwrap_err().to_string();
        assert!(err.contains("camera.focal_px") && err.contains("-1"), "{err}");
        write(
            tmp.path(),
            "meta.json",
            &meta_json(2).replace("\"fps\":10.0", "\"frame_rate\":10.0"),
        );
        let err = Recording::open(tmp.path()).unwrap_err().to_string();
        assert!(err.contains("missing key camera.fps"), "{err}");
        minimal(tmp.path());
        write(
            tmp.path(),
            "trajectory.csv",
            "t_s,x_m,speed_mps,encoder_ticks\n0,0,0.5,0\n0.1,abc,0.5,1\n",
        );
        let err = Recording::open(tmp.path()).unwrap_err().to_string();
        assert!(err.contains("trajectory.csv line 3") && err.contains("x_m"), "{err}");
        write(
            tmp.path(),
            "trajectory.csv",
            "t_s,x_m,speed_mps,encoder_ticks\n0,0,0.5,0\n",
        );
        let err = Recording::open(tmp.path()).unwrap_err().to_string();
        assert!(err.contains("1 rows, but meta.json says 2 frames"), "{err}");
        minimal(tmp.path());
        let rec = Recording::open(tmp.path()).unwrap();
        write(tmp.path(), "ir_barrier.csv", "t_s,x_m,r1,r2\n0,0,2,0\n");
        let err = rec.ir_samples().unwrap_err().to_string();
        assert!(err.contains("ir_barrier.csv line 2") && err.contains("r1"), "{err}");
        let err = rec.frame(5).unwrap_err().to_string();
        assert!(err.contains("frame 5 does not exist"), "{err}");
        let err = rec.frame(0).unwrap_err().to_string();
        assert!(err.contains("00000.png"), "{err}");
        let err = rec.gt_wall().unwrap_err().to_string();
        assert!(err.contains("gt_wall.png"), "{err}");
    }
}
