//! `meta.json`: one typed [`Meta`] that the writer serialises and the reader deserialises, so
//! the two cannot drift apart (`docs/RECORDING.md` documents it key by key).
//!
//! Fields are declared in the alphabetical order of their keys, the order `serde_json` gave the
//! untyped map this replaced, so a recording's `meta.json` is byte for byte what it was.
//! Unknown keys are ignored, so a later writer may add some; the keys a reader needs are
//! required (a nullable one, such as `truth`, must be present and may be `null`); the others
//! default when absent, so a hand-made recording needs only what the reader uses.
//!
//! [`Meta::read`] turns every refusal into a [`RecordingError`] naming the file and the dotted
//! key (`camera.fps`): serde's errors do not carry the path, so a refused section is located by
//! deserialising each section on its own ([`SECTIONS`]), and a refused field by dropping each
//! key of that section in turn until the refusal changes. Ranges are checked after the types
//! ([`Meta::check`]).

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sflm_core::{Direction, check_range, range_text};

use super::error::RecordingError;
use crate::config::{Orientation, Shutter};
use crate::wall::{MAX_WALL_PX, WallGeometry};

/// `format` of every recording.
pub const FORMAT: &str = "sflm-recording";

/// Largest plausible image side, pixels.
const MAX_SIDE_PX: usize = 1 << 15;

/// Everything `meta.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    /// The camera.
    pub camera: CameraMeta,
    /// The whole simulator configuration, as written (not read back).
    #[serde(default)]
    pub config: Value,
    /// The wheel encoder.
    #[serde(default)]
    pub encoder: Option<EncoderMeta>,
    /// Where the camera is and how its image axes lie in the world.
    pub extrinsics: Extrinsics,
    /// Always [`FORMAT`].
    pub format: String,
    /// Number of frames.
    pub frames: usize,
    /// The GPS receiver behind `gps.nmea`.
    #[serde(default)]
    pub gps: Option<GpsMeta>,
    /// Preset the config started from.
    pub preset: String,
    /// The scene.
    pub scene: SceneMeta,
    /// Seed of the scene and the noise.
    pub seed: u64,
    /// The comparison sensors.
    pub sensors: SensorsMeta,
    /// What wrote the recording (`sflm-sim`).
    #[serde(default)]
    pub source: Option<String>,
    /// The wall ground truth, if recorded.
    #[serde(deserialize_with = "Option::deserialize")]
    pub truth: Option<TruthMeta>,
    /// Units of the numbers.
    #[serde(default)]
    pub units: Option<Units>,
    /// Layout version, 1.
    pub version: u32,
    /// The camera's bounce and pitch, if any (`poses.csv`).
    #[serde(default)]
    pub vibration: Option<VibrationMeta>,
}

/// `meta.json → camera`; the last three fields are `extrinsics`' (copied by the reader).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraMeta {
    /// Principal point x, pixels (pixel centres at integers).
    #[serde(rename = "cx")]
    pub cx_px: f64,
    /// Principal point y, pixels.
    #[serde(rename = "cy")]
    pub cy_px: f64,
    /// Exposure time, seconds.
    #[serde(default)]
    pub exposure_s: Option<f64>,
    /// Focal length, pixels.
    pub focal_px: f64,
    /// Frames per second.
    pub fps: f64,
    /// Per-frame gain jitter and flicker, if any (`frames_gain.csv`).
    #[serde(default)]
    pub gain: Option<GainMeta>,
    /// Image height, pixels.
    #[serde(rename = "height")]
    pub height_px: usize,
    /// Motion blur over the exposure.
    #[serde(default)]
    pub motion_blur: Option<bool>,
    /// Sensor noise, grey levels.
    #[serde(default)]
    pub noise_sigma: Option<f64>,
    /// Landscape or portrait.
    #[serde(default)]
    pub orientation: Option<Orientation>,
    /// `rows` or `columns`: the order a rolling shutter reads the image in (`null`: global).
    #[serde(default)]
    pub readout_axis: Option<String>,
    /// Rolling-shutter readout time, seconds (`null`: global).
    #[serde(default)]
    pub readout_s: Option<f64>,
    /// Global or rolling.
    #[serde(default)]
    pub shutter: Option<Shutter>,
    /// Vignetting strength.
    #[serde(default)]
    pub vignetting: Option<f64>,
    /// Image width, pixels.
    #[serde(rename = "width")]
    pub width_px: usize,
    /// Optical centre at frame 0, `[x, y, z]` metres (`extrinsics.position_m`).
    #[serde(skip)]
    pub position_m: [f64; 3],
    /// World x component of image +x: `-1` when the static scene moves rightward, `+1` otherwise
    /// (`extrinsics.image_x_axis`).
    #[serde(skip)]
    pub image_x_sign: f64,
    /// World y component of image +y: `-1`, image y down and world y up
    /// (`extrinsics.image_y_axis`).
    #[serde(skip)]
    pub image_y_sign: f64,
}

/// `meta.json → camera.gain`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GainMeta {
    /// The per-frame gains.
    pub file: String,
    /// Mains flicker amplitude.
    pub flicker_amplitude: f64,
    /// Mains flicker frequency, Hz.
    pub flicker_hz: f64,
    /// Standard deviation of the gain jitter.
    pub gain_sigma: f64,
}

/// `meta.json → extrinsics`: unit axes in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Extrinsics {
    /// World direction of image +x.
    pub image_x_axis: [f64; 3],
    /// World direction of image +y.
    pub image_y_axis: [f64; 3],
    /// World direction of the optical axis.
    #[serde(default = "z_axis")]
    pub optical_axis: [f64; 3],
    /// Optical centre at frame 0 without vibration, metres.
    pub position_m: [f64; 3],
    /// World direction of travel.
    #[serde(default = "x_axis")]
    pub travel_axis: [f64; 3],
}

fn x_axis() -> [f64; 3] {
    [1.0, 0.0, 0.0]
}

fn z_axis() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

/// `meta.json → encoder`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EncoderMeta {
    /// Encoder ticks per metre travelled.
    pub ticks_per_m: f64,
}

/// `meta.json → gps`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GpsMeta {
    /// The NMEA file.
    pub file: String,
    /// Heading of the row, degrees from north.
    pub heading_deg: f64,
    /// Latency of a fix, seconds.
    pub latency_s: f64,
    /// Latitude of the row's start, degrees.
    pub origin_lat_deg: f64,
    /// Longitude of the row's start, degrees.
    pub origin_lon_deg: f64,
    /// Position noise, metres.
    pub position_sigma_m: f64,
    /// Fixes per second.
    pub rate_hz: f64,
    /// Sentences written (`RMC`, `VTG`).
    pub sentences: Vec<String>,
    /// Speed noise, m/s.
    pub speed_sigma_mps: f64,
}

/// `meta.json → scene`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SceneMeta {
    /// Farthest z of any near-row leaf, metres.
    pub canopy_max_m: f64,
    /// Nearest z of any near-row leaf, metres.
    pub canopy_min_m: f64,
    /// Image motion of the static scene.
    #[serde(with = "direction")]
    pub direction: Direction,
    /// Leaves in the scene (both rows).
    #[serde(default)]
    pub leaves: Option<usize>,
    /// Mean fraction of frame pixels that see a near-row leaf.
    #[serde(default)]
    pub mean_leaf_fraction: Option<f64>,
    /// Camera to the wall's mid-plane, metres.
    pub wall_distance_m: f64,
    /// Depth over which leaf centres spread, metres.
    pub wall_thickness_m: f64,
}

/// `meta.json → sensors`: each `null` when not recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorsMeta {
    /// The IR barrier.
    #[serde(deserialize_with = "Option::deserialize")]
    pub ir_barrier: Option<IrMeta>,
    /// The 2-D LIDAR.
    #[serde(deserialize_with = "Option::deserialize")]
    pub lidar: Option<LidarMeta>,
    /// The RGB-D camera.
    #[serde(deserialize_with = "Option::deserialize")]
    pub rgbd: Option<RgbdMeta>,
}

/// `meta.json → sensors.ir_barrier`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IrMeta {
    /// Modulation carrier, Hz.
    #[serde(default)]
    pub carrier_hz: Option<f64>,
    /// The samples.
    #[serde(default = "ir_file")]
    pub file: String,
    /// Receiver heights, metres, in column order `r1..rN`.
    pub heights_m: Vec<f64>,
    /// Pause between pulse trains, seconds.
    #[serde(default)]
    pub pause_s: Option<f64>,
    /// Pulses per train.
    #[serde(default)]
    pub pulses: Option<usize>,
    /// Samples per second.
    pub rate_hz: f64,
    /// z of the receivers, metres.
    #[serde(default)]
    pub receiver_z_m: Option<f64>,
    /// z of the emitters, metres.
    #[serde(default)]
    pub source_z_m: Option<f64>,
    /// The spot a reading is drawn as on the wall, metres.
    pub spot_m: f64,
    /// Length of a pulse train, seconds.
    #[serde(default)]
    pub train_s: Option<f64>,
    /// Half-intensity half-angle of the source's LEDs, degrees (recorded only).
    #[serde(default)]
    pub source_half_angle_deg: Option<f64>,
    /// Half-sensitivity half-angle of a receiver, degrees (recorded only).
    #[serde(default)]
    pub receiver_half_angle_deg: Option<f64>,
    /// Share of a clear line's power a pulse needs to arrive (recorded only).
    #[serde(default)]
    pub arrival_fraction: Option<f64>,
}

fn ir_file() -> String {
    "ir_barrier.csv".into()
}

/// `meta.json → sensors.lidar`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LidarMeta {
    /// Beam divergence, degrees.
    pub divergence_deg: f64,
    /// The samples.
    #[serde(default = "lidar_file")]
    pub file: String,
    /// Farthest return, metres.
    #[serde(default)]
    pub max_range_m: Option<f64>,
    /// Nearest return, metres.
    #[serde(default)]
    pub min_range_m: Option<f64>,
    /// Scanner centre at `x = 0`, metres.
    pub position_m: [f64; 3],
    /// Range noise, metres.
    #[serde(default)]
    pub range_sigma_m: Option<f64>,
    /// Revolutions per second.
    pub rate_hz: f64,
    /// Samples per revolution.
    pub samples_per_rev: usize,
}

fn lidar_file() -> String {
    "lidar.csv".into()
}

/// `meta.json → sensors.rgbd`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RgbdMeta {
    /// Stereo baseline, metres.
    pub baseline_m: f64,
    /// Unit of the depth PNGs (`mm`).
    #[serde(default)]
    pub depth_png: Option<String>,
    /// Disparity noise, pixels.
    #[serde(default)]
    pub disparity_sigma_px: Option<f64>,
    /// Folder of the depth PNGs, relative to the recording.
    pub folder: String,
    /// Farthest depth, metres.
    #[serde(default)]
    pub max_range_m: Option<f64>,
    /// Nearest depth, metres.
    #[serde(default)]
    pub min_range_m: Option<f64>,
    /// The right imager's offset from the left one, metres.
    #[serde(default)]
    pub right_imager_offset_m: Option<[f64; 3]>,
}

/// `meta.json → truth`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthMeta {
    /// Lower edge of the canopy band, metres above the ground.
    pub canopy_bottom_m: f64,
    /// Upper edge of the canopy band, metres above the ground.
    pub canopy_top_m: f64,
    /// Cell size, metres.
    pub cell_m: f64,
    /// File of the depth map (nearest surface, 16-bit millimetres) on the wall map's cells,
    /// relative to the recording; absent in recordings written before it was.
    #[serde(default)]
    pub depth_wall_png: Option<String>,
    /// Rows.
    pub height: usize,
    /// Height of row 0's top edge, metres.
    pub top_m: f64,
    /// Fraction of the map's cells that are leaf.
    #[serde(default)]
    pub wall_cover: Option<f64>,
    /// File of the wall map, relative to the recording.
    pub wall_png: String,
    /// Columns.
    pub width: usize,
    /// World x of column 0's left edge, metres.
    pub x0_m: f64,
    /// Length of a `gt_zones.csv` bin, metres.
    #[serde(default)]
    pub zone_step_m: Option<f64>,
    /// Nozzle zones of `gt_zones.csv`.
    #[serde(default)]
    pub zones: Option<usize>,
    /// The per-zone leaf fraction along the row.
    #[serde(default)]
    pub zones_csv: Option<String>,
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

/// `meta.json → units`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Units {
    /// Unit of the 16-bit depth PNGs.
    pub depth_png: String,
    /// Unit of lengths.
    pub length: String,
    /// Unit of image coordinates.
    pub pixel: String,
    /// Unit of speeds.
    pub speed: String,
    /// Unit of times.
    pub time: String,
}

impl Default for Units {
    /// SI units, millimetre depth PNGs, pixels.
    fn default() -> Self {
        Self {
            depth_png: "mm".into(),
            length: "m".into(),
            pixel: "px".into(),
            speed: "m/s".into(),
            time: "s".into(),
        }
    }
}

/// `meta.json → vibration`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VibrationMeta {
    /// Bounce frequency, Hz.
    pub bounce_hz: f64,
    /// Bounce amplitude, metres.
    pub bounce_m: f64,
    /// Bounce phase, radians.
    pub bounce_phase_rad: f64,
    /// The poses.
    pub file: String,
    /// Pitch amplitude, degrees.
    pub pitch_deg: f64,
    /// Pitch frequency, Hz.
    pub pitch_hz: f64,
    /// Pitch phase, radians.
    pub pitch_phase_rad: f64,
}

/// `direction` as the command line spells it.
mod direction {
    use serde::de::{Error, Unexpected};
    use serde::{Deserialize, Deserializer, Serializer};
    use sflm_core::Direction;

    pub fn serialize<S: Serializer>(d: &Direction, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(d.as_str())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Direction, D::Error> {
        let s = String::deserialize(d)?;
        match s.as_str() {
            "rightward" => Ok(Direction::Rightward),
            "leftward" => Ok(Direction::Leftward),
            _ => Err(D::Error::invalid_value(Unexpected::Str(&s), &"rightward or leftward")),
        }
    }
}

/// A section of `meta.json` deserialised on its own to locate a refusal: its dotted key and a
/// function that returns serde's error for a value of it.
type Section = (&'static str, fn(Value) -> Option<serde_json::Error>);

fn refusal<T: DeserializeOwned>(v: Value) -> Option<serde_json::Error> {
    serde_json::from_value::<T>(v).err()
}

/// The sections, innermost first; the whole file last.
const SECTIONS: &[Section] = &[
    ("camera.gain", refusal::<Option<GainMeta>>),
    ("camera", refusal::<CameraMeta>),
    ("extrinsics", refusal::<Extrinsics>),
    ("scene", refusal::<SceneMeta>),
    ("sensors.ir_barrier", refusal::<Option<IrMeta>>),
    ("sensors.lidar", refusal::<Option<LidarMeta>>),
    ("sensors.rgbd", refusal::<Option<RgbdMeta>>),
    ("sensors", refusal::<SensorsMeta>),
    ("truth", refusal::<Option<TruthMeta>>),
    ("encoder", refusal::<Option<EncoderMeta>>),
    ("gps", refusal::<Option<GpsMeta>>),
    ("units", refusal::<Option<Units>>),
    ("vibration", refusal::<Option<VibrationMeta>>),
    ("", refusal::<Meta>),
];

/// The field serde's message says is missing (``missing field `fps` ``).
fn missing_field(message: &str) -> Option<&str> {
    let rest = message.strip_prefix("missing field `")?;
    rest.split('`').next()
}

fn dotted(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

/// The key of `root` at dotted `key`, if present.
fn lookup<'a>(root: &'a Value, key: &str) -> Option<&'a Value> {
    if key.is_empty() {
        return Some(root);
    }
    key.split('.').try_fold(root, |v, part| v.get(part))
}

/// The [`RecordingError`] for a `meta.json` that serde refused with `e`.
fn locate(path: &Path, root: &Value, e: &serde_json::Error) -> RecordingError {
    for &(key, refuse) in SECTIONS {
        let Some(section) = lookup(root, key) else {
            // A missing optional section is no refusal; a required one is named by its parent.
            continue;
        };
        let Some(err) = refuse(section.clone()) else {
            continue;
        };
        let message = err.to_string();
        if let Some(field) = missing_field(&message) {
            return RecordingError::MissingKey {
                path: path.to_path_buf(),
                key: dotted(key, field),
            };
        }
        // Drop each key in turn: the refused one is where the refusal changes.
        if let Some(object) = section.as_object() {
            for (field, value) in object {
                let mut without = object.clone();
                without.remove(field);
                let changed = match refuse(Value::Object(without)) {
                    None => true,
                    Some(e) => missing_field(&e.to_string()) == Some(field.as_str()),
                };
                if changed {
                    let expected = message.rsplit_once("expected ").map_or(message.as_str(), |(_, x)| x);
                    return RecordingError::BadValue {
                        path: path.to_path_buf(),
                        key: dotted(key, field),
                        value: value.to_string(),
                        expected: expected.to_string(),
                    };
                }
            }
        }
        return RecordingError::BadValue {
            path: path.to_path_buf(),
            key: if key.is_empty() { "meta.json".into() } else { key.into() },
            value: section.to_string(),
            expected: message,
        };
    }
    RecordingError::BadValue {
        path: path.to_path_buf(),
        key: "meta.json".into(),
        value: String::new(),
        expected: e.to_string(),
    }
}

impl Meta {
    /// Reads `meta.json` (the text of the file at `path`): its types, then its ranges
    /// ([`Meta::check`]); the camera's extrinsic fields are copied from `extrinsics`.
    pub fn read(path: &Path, text: &str) -> Result<Self, RecordingError> {
        let root: Value = serde_json::from_str(text).map_err(|source| RecordingError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        let mut meta = Meta::deserialize(&root).map_err(|e| locate(path, &root, &e))?;
        meta.check(path)?;
        let x = &meta.extrinsics;
        meta.camera.position_m = x.position_m;
        meta.camera.image_x_sign = x.image_x_axis[0];
        meta.camera.image_y_sign = x.image_y_axis[1];
        Ok(meta)
    }

    /// Checks every value the reader uses against its range, naming the key.
    pub fn check(&self, path: &Path) -> Result<(), RecordingError> {
        let bad = |key: &str, value: String, expected: String| RecordingError::BadValue {
            path: path.to_path_buf(),
            key: key.to_string(),
            value,
            expected,
        };
        let num = |key: &str, v: f64, min: f64, max: f64| {
            check_range("", v, min, max)
                .map_err(|_| bad(key, v.to_string(), format!("a number in {}", range_text(min, max))))
        };
        let int = |key: &str, v: usize, min: usize, max: usize| {
            if (min..=max).contains(&v) {
                Ok(())
            } else {
                Err(bad(key, v.to_string(), format!("an integer in {min} ..= {max}")))
            }
        };
        if self.format != FORMAT {
            return Err(bad("format", format!("{:?}", self.format), format!("{FORMAT:?}")));
        }
        int("version", self.version as usize, 1, 1)?;
        int("frames", self.frames, 1, u32::MAX as usize)?;
        let c = &self.camera;
        int("camera.width", c.width_px, 1, MAX_SIDE_PX)?;
        int("camera.height", c.height_px, 1, MAX_SIDE_PX)?;
        num("camera.focal_px", c.focal_px, 1.0, 1e6)?;
        num("camera.cx", c.cx_px, -0.5, c.width_px as f64)?;
        num("camera.cy", c.cy_px, -0.5, c.height_px as f64)?;
        num("camera.fps", c.fps, 1e-3, 1e5)?;
        let x = &self.extrinsics;
        for (key, a, index) in [
            ("extrinsics.image_x_axis", x.image_x_axis, 0),
            ("extrinsics.image_y_axis", x.image_y_axis, 1),
        ] {
            let s = a[index];
            if (s.abs() - 1.0).abs() > 1e-9 || a.iter().enumerate().any(|(i, &c)| i != index && c != 0.0) {
                return Err(bad(
                    key,
                    format!("{a:?}"),
                    "an axis along ±world x (image x) or ±world y (image y)".into(),
                ));
            }
        }
        let s = &self.scene;
        num("scene.canopy_min_m", s.canopy_min_m, 1e-3, 1e4)?;
        num("scene.canopy_max_m", s.canopy_max_m, s.canopy_min_m, 1e4)?;
        num("scene.wall_distance_m", s.wall_distance_m, 1e-3, 1e4)?;
        num("scene.wall_thickness_m", s.wall_thickness_m, 0.0, 1e4)?;
        if let Some(ir) = &self.sensors.ir_barrier {
            if ir.heights_m.is_empty() {
                return Err(bad(
                    "sensors.ir_barrier.heights_m",
                    "[]".into(),
                    "a non-empty array of heights in metres".into(),
                ));
            }
            num("sensors.ir_barrier.rate_hz", ir.rate_hz, 1e-3, 1e6)?;
            num("sensors.ir_barrier.spot_m", ir.spot_m, 0.0, 10.0)?;
        }
        if let Some(l) = &self.sensors.lidar {
            num("sensors.lidar.rate_hz", l.rate_hz, 1e-3, 1e4)?;
            int("sensors.lidar.samples_per_rev", l.samples_per_rev, 1, 1 << 20)?;
            num("sensors.lidar.divergence_deg", l.divergence_deg, 0.0, 90.0)?;
        }
        if let Some(r) = &self.sensors.rgbd {
            num("sensors.rgbd.baseline_m", r.baseline_m, 0.0, 100.0)?;
        }
        if let Some(t) = &self.truth {
            num("truth.canopy_bottom_m", t.canopy_bottom_m, -1e4, 1e4)?;
            num("truth.x0_m", t.x0_m, -1e6, 1e6)?;
            num("truth.top_m", t.top_m, -1e4, 1e4)?;
            num("truth.cell_m", t.cell_m, 1e-4, 1.0)?;
            int("truth.width", t.width, 1, MAX_WALL_PX)?;
            int("truth.height", t.height, 1, MAX_WALL_PX)?;
            num("truth.canopy_top_m", t.canopy_top_m, t.canopy_bottom_m, 1e4)?;
        }
        Ok(())
    }
}
