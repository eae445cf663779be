//! The simulation's parameters: [`SimConfig`], its presets and its validation.
//!
//! Every field has a unit suffix and lives under the TOML table it is written in, so an error
//! can name it as `camera.fps` or `scene.wall_distance_m`.
//!
//! * `mod.rs` — [`SimConfig`] and the camera, scene, layout, vibration and encoder tables.
//! * `sensors.rs` — [`SensorsConfig`]: the IR barrier, LIDAR and RGB-D parameters.
//! * `truth.rs` — [`TruthConfig`]: the wall map's cell and the nozzle zones of `gt_zones.csv`.
//!
//! The parameters live apart from what uses them (the sensors' sampling, the truth's
//! drawing, the scene), so that this module depends on none of those.

use serde::{Deserialize, Serialize};
use sflm_core::Intrinsics;

use crate::error::{SimError, check};
use crate::gps::GpsConfig;
use crate::motion::MotionProfile;

mod sensors;
mod truth;

pub use sensors::{IrBarrierConfig, LidarConfig, RgbdConfig, SensorsConfig};
pub use truth::TruthConfig;

/// The preset names, in growth order, then the bench.
pub const PRESETS: [&str; 4] = ["april", "may", "june", "lab"];

/// Everything one recording depends on. Serialise it and the recording can be made again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// The preset this configuration started from (written to `meta.json`).
    pub preset: String,
    /// Seed of the scene layout and the sensor noise.
    pub seed: u64,
    /// Distance the camera travels along the row, metres.
    pub length_m: f64,
    /// The camera.
    pub camera: CameraConfig,
    /// How the speed varies along the pass.
    pub motion: MotionProfile,
    /// The wheel encoder.
    pub encoder: EncoderConfig,
    /// The GPS receiver (`gps.nmea`).
    #[serde(default)]
    pub gps: GpsConfig,
    /// The comparison sensors (IR barrier, LIDAR, RGB-D).
    #[serde(default)]
    pub sensors: SensorsConfig,
    /// The pass's ground truth (`gt_wall.png`, `gt_zones.csv`).
    #[serde(default)]
    pub truth: TruthConfig,
    /// Vibration of the camera mount: vertical bounce and pitch (off by default).
    #[serde(default)]
    pub vibration: VibrationConfig,
    /// The vineyard.
    pub scene: SceneConfig,
}

/// How the camera is mounted relative to its sensor's long side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Orientation {
    /// Long side horizontal.
    Landscape,
    /// Rotated 90°: long side vertical, as on the paper's bench (480×640, §3.5).
    Portrait,
}

/// When the rows of a frame are exposed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Shutter {
    /// Every pixel exposed at the frame's time `t`.
    #[default]
    Global,
    /// Sensor row `r` (of `H`) exposed at `t + r/H · readout_s`: the camera moves between rows.
    /// In portrait the sensor's rows are the delivered image's columns, read left to right.
    Rolling,
}

/// A pinhole camera looking sideways (+z) at the row from the vehicle, global shutter unless
/// [`Shutter::Rolling`].
///
/// `width_px`, `height_px`, `focal_px`/`hfov_deg` and the principal point describe the sensor
/// in landscape; [`Orientation::Portrait`] rotates the delivered image with
/// [`Intrinsics::to_portrait`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Sensor width in landscape, pixels.
    pub width_px: usize,
    /// Sensor height in landscape, pixels.
    pub height_px: usize,
    /// Focal length in pixels; when absent, derived from `hfov_deg`.
    pub focal_px: Option<f64>,
    /// Horizontal field of view of the landscape sensor, degrees (used without `focal_px`).
    pub hfov_deg: f64,
    /// Principal point x in landscape, pixels; the image centre when absent.
    pub cx_px: Option<f64>,
    /// Principal point y in landscape, pixels; the image centre when absent.
    pub cy_px: Option<f64>,
    /// Landscape or portrait mounting.
    pub orientation: Orientation,
    /// Height of the optical centre above the ground, metres.
    pub height_m: f64,
    /// Frames per second.
    pub fps: f64,
    /// Exposure time, seconds (drives the motion blur).
    pub exposure_s: f64,
    /// Smear each frame by exposure × speed (horizontal, depth dependent).
    pub motion_blur: bool,
    /// Standard deviation of the sensor noise, in 8-bit grey levels (0 = none).
    pub noise_sigma: f64,
    /// Brightness lost in the image corners, 0 (none) to 1 (black corners).
    pub vignetting: f64,
    /// Global or rolling shutter.
    #[serde(default)]
    pub shutter: Shutter,
    /// Rolling shutter: time from the first sensor row's exposure to the last's, seconds
    /// (default 1/30 s, a typical CMOS readout at 30 fps); unused with a global shutter.
    #[serde(default = "default_readout_s")]
    pub readout_s: f64,
    /// Per-frame gain jitter: the frame's light × `exp(gain_sigma · N)`, `N` a seeded
    /// (bounded) standard normal per frame; 0 = none.
    #[serde(default)]
    pub gain_sigma: f64,
    /// Relative amplitude of a periodic light flicker (mains lighting), 0 = none: gain ×
    /// `1 + a · mean of sin(2π·flicker_hz·t + φ)` over the exposure.
    #[serde(default)]
    pub flicker_amplitude: f64,
    /// Frequency of the light flicker, Hz (100 Hz: lamps on 50 Hz mains).
    #[serde(default = "default_flicker_hz")]
    pub flicker_hz: f64,
}

/// A CMOS sensor read out over one frame interval at 30 fps.
fn default_readout_s() -> f64 {
    1.0 / 30.0
}

/// Lamps on 50 Hz mains flicker at twice the mains frequency.
fn default_flicker_hz() -> f64 {
    100.0
}

impl CameraConfig {
    /// True when a frame's gain can differ from 1 (`gain_sigma` or `flicker_amplitude` set).
    pub fn has_gain(&self) -> bool {
        self.gain_sigma > 0.0 || self.flicker_amplitude > 0.0
    }
}

/// Vibration of the camera mount, applied to the camera pose (per frame, and per band of rows
/// with a rolling shutter): `y(t) = height_m + bounce_m · sin(2π·bounce_hz·t + φ_b)`, pitch
/// `θ(t) = pitch_deg · sin(2π·pitch_hz·t + φ_p)` about the world x axis (positive tilts the
/// optical axis up); the phases are seeded and written to `meta.json → vibration`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VibrationConfig {
    /// Amplitude of the vertical bounce, metres (0 = none).
    pub bounce_m: f64,
    /// Frequency of the bounce, Hz.
    pub bounce_hz: f64,
    /// Amplitude of the pitch oscillation, degrees (0 = none).
    pub pitch_deg: f64,
    /// Frequency of the pitch oscillation, Hz.
    pub pitch_hz: f64,
}

impl Default for VibrationConfig {
    /// Off; the frequencies of a tractor's body on an orchard track (1–4 Hz) when switched on.
    fn default() -> Self {
        Self {
            bounce_m: 0.0,
            bounce_hz: 2.5,
            pitch_deg: 0.0,
            pitch_hz: 1.5,
        }
    }
}

impl VibrationConfig {
    /// True when either oscillation has a non-zero amplitude.
    pub fn is_on(&self) -> bool {
        self.bounce_m > 0.0 || self.pitch_deg > 0.0
    }

    /// Checks the amplitudes and frequencies.
    pub fn validate(&self) -> Result<(), SimError> {
        check("vibration.bounce_m", self.bounce_m, 0.0, 0.2)?;
        check("vibration.bounce_hz", self.bounce_hz, 0.01, 200.0)?;
        check("vibration.pitch_deg", self.pitch_deg, 0.0, 15.0)?;
        check("vibration.pitch_hz", self.pitch_hz, 0.01, 200.0)
    }
}

impl CameraConfig {
    /// The intrinsics of the delivered image (after portrait rotation).
    pub fn intrinsics(&self) -> Result<Intrinsics, SimError> {
        check("camera.width_px", self.width_px as f64, 16.0, 8192.0)?;
        check("camera.height_px", self.height_px as f64, 16.0, 8192.0)?;
        let (w, h) = (self.width_px as f64, self.height_px as f64);
        let focal = match self.focal_px {
            Some(f) => {
                check("camera.focal_px", f, 1.0, 1.0e5)?;
                f
            }
            None => {
                check("camera.hfov_deg", self.hfov_deg, 1.0, 179.0)?;
                w / 2.0 / (self.hfov_deg.to_radians() / 2.0).tan()
            }
        };
        let cx = self.cx_px.unwrap_or(w / 2.0);
        let cy = self.cy_px.unwrap_or(h / 2.0);
        check("camera.cx_px", cx, 0.0, w)?;
        check("camera.cy_px", cy, 0.0, h)?;
        let k = Intrinsics::new(focal, cx, cy, self.width_px, self.height_px).map_err(|_| {
            SimError::Parameter(sflm_core::OutOfRange {
                name: "camera.focal_px",
                value: focal,
                min: 1.0,
                max: 1.0e5,
            })
        })?;
        Ok(match self.orientation {
            Orientation::Landscape => k,
            Orientation::Portrait => k.to_portrait(),
        })
    }
}

/// The wheel encoder on the vehicle (or the bench cart).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderConfig {
    /// Ticks per metre travelled; the count is floored (quantised) at each frame.
    pub ticks_per_m: f64,
}

/// What is behind the lab's leaf wall.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backdrop {
    /// A magenta cloth, for colour segmentation of the ground truth (paper §3.1).
    Magenta,
    /// The lab's grey wall.
    None,
}

/// The scene: a leaf wall at a fixed distance, laid out as a field row or as the lab bench.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// Distance from the camera to the wall's mid-plane, metres.
    pub wall_distance_m: f64,
    /// Depth over which leaf centres spread around the mid-plane, metres.
    pub wall_thickness_m: f64,
    /// Shortest leaf blade (petiole sinus to tip of the middle lobe ≈ blade width), metres.
    pub leaf_min_m: f64,
    /// Longest leaf blade, metres.
    pub leaf_max_m: f64,
    /// Standard deviation of the leaf tilt away from facing the camera, degrees.
    pub leaf_tilt_deg: f64,
    /// Field row or lab bench.
    pub layout: Layout,
}

/// Field row or lab bench.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Layout {
    /// A trellised vine row with the next row behind it.
    Field(FieldLayout),
    /// The paper's bench: plastic leaves in patches on a 1.5 m × 7 m wall (§3).
    Lab(LabLayout),
}

/// A vertically shoot-positioned row: trunks, a cordon, shoots rising from it with leaves at
/// their nodes, posts and trellis wires; the next row behind at the row spacing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldLayout {
    /// Height of the cordon (the horizontal arm the shoots rise from), metres.
    pub cordon_height_m: f64,
    /// Distance between vines (one trunk each), metres.
    pub plant_spacing_m: f64,
    /// Distance between trellis posts, metres.
    pub post_spacing_m: f64,
    /// Mean distance between shoots along the cordon, metres.
    pub shoot_spacing_m: f64,
    /// Fraction of shoot positions left empty (gaps in the wall).
    pub missing_shoot_fraction: f64,
    /// Shortest shoot, metres.
    pub shoot_min_m: f64,
    /// Longest shoot, metres.
    pub shoot_max_m: f64,
    /// Distance between leaf-bearing nodes along a shoot, metres.
    pub node_spacing_m: f64,
    /// Mean number of extra (lateral-shoot) leaves per node.
    pub laterals_per_node: f64,
    /// Heights of the trellis wires, metres.
    pub wire_heights_m: Vec<f64>,
    /// Distance to the next row behind, metres (0 = no next row).
    pub row_spacing_m: f64,
}

/// The lab bench (paper §3): leaves in patches on a flat wall, optional magenta backdrop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabLayout {
    /// Height of the wall's lower edge above the floor, metres.
    pub wall_bottom_m: f64,
    /// Height of the wall, metres.
    pub wall_height_m: f64,
    /// Length of the wall, metres (centred on the camera's path).
    pub wall_length_m: f64,
    /// Mean diameter of a patch of leaves, metres.
    pub patch_size_m: f64,
    /// Patches per square metre of wall.
    pub patches_per_m2: f64,
    /// Leaves per patch.
    pub leaves_per_patch: f64,
    /// Backdrop behind the wall.
    pub backdrop: Backdrop,
    /// Distance from the wall's mid-plane to the backdrop, metres.
    pub backdrop_gap_m: f64,
}

impl SimConfig {
    /// The configuration of a named preset: `april`, `may`, `june` or `lab`.
    ///
    /// | preset | leaf blade | shoots | gaps | what it is |
    /// |---|---|---|---|---|
    /// | `april` | 5–9 cm | 10–35 cm | 30 % | a few weeks after bud-break: much open wall |
    /// | `may` | 7–12 cm | 45–80 cm | 15 % | shoots half way up the trellis |
    /// | `june` | 12–20 cm | 85–110 cm + laterals | 5 % | a dense wall to the top wire |
    /// | `lab` | 9–14 cm | patches | — | the paper's 1.5 m × 7 m bench, magenta backdrop |
    ///
    /// The resulting leaf-wall cover is measured on the ground truth and written in
    /// `docs/RECORDING.md`.
    pub fn preset(name: &str) -> Result<Self, SimError> {
        let field_camera = CameraConfig {
            width_px: 640,
            height_px: 480,
            focal_px: None,
            hfov_deg: 70.0,
            cx_px: None,
            cy_px: None,
            orientation: Orientation::Landscape,
            height_m: 1.25,
            fps: 15.0,
            exposure_s: 0.002,
            motion_blur: false,
            noise_sigma: 0.0,
            vignetting: 0.0,
            shutter: Shutter::Global,
            readout_s: default_readout_s(),
            gain_sigma: 0.0,
            flicker_amplitude: 0.0,
            flicker_hz: default_flicker_hz(),
        };
        let field = |shoot: (f64, f64), missing: f64, laterals: f64| FieldLayout {
            cordon_height_m: 0.8,
            plant_spacing_m: 1.0,
            post_spacing_m: 5.0,
            shoot_spacing_m: 0.12,
            missing_shoot_fraction: missing,
            shoot_min_m: shoot.0,
            shoot_max_m: shoot.1,
            node_spacing_m: 0.085,
            laterals_per_node: laterals,
            wire_heights_m: vec![0.8, 1.2, 1.55, 1.85],
            row_spacing_m: 2.5,
        };
        let scene = |leaf: (f64, f64), thickness: f64, layout: FieldLayout| SceneConfig {
            wall_distance_m: 1.5,
            wall_thickness_m: thickness,
            leaf_min_m: leaf.0,
            leaf_max_m: leaf.1,
            leaf_tilt_deg: 30.0,
            layout: Layout::Field(layout),
        };
        // 4–12 km/h in the field sequences (paper §4.1); 1.5 m/s sits in that range.
        let base = |name: &str, scene: SceneConfig| SimConfig {
            preset: name.to_string(),
            seed: 1,
            length_m: 20.0,
            camera: field_camera.clone(),
            motion: MotionProfile::Constant { speed_mps: 1.5 },
            encoder: EncoderConfig { ticks_per_m: 1000.0 },
            gps: GpsConfig::default(),
            sensors: SensorsConfig::default(),
            truth: TruthConfig::default(),
            vibration: VibrationConfig::default(),
            scene,
        };
        Ok(match name {
            "april" => base(name, scene((0.06, 0.11), 0.15, field((0.15, 0.45), 0.20, 0.6))),
            "may" => base(name, scene((0.07, 0.12), 0.25, field((0.45, 0.80), 0.15, 0.3))),
            "june" => base(name, scene((0.12, 0.20), 0.35, field((0.85, 1.10), 0.05, 2.2))),
            "lab" => SimConfig {
                preset: name.to_string(),
                seed: 1,
                length_m: 6.0,
                // 480×640 portrait as on the bench (§3.5).
                camera: CameraConfig {
                    hfov_deg: 62.0,
                    orientation: Orientation::Portrait,
                    height_m: 1.05,
                    fps: 30.0,
                    ..field_camera.clone()
                },
                // The cart is pushed by hand at 0.1–0.6 m/s (§4, Table 1).
                motion: MotionProfile::HandPushed {
                    mean_mps: 0.4,
                    variation: 0.35,
                    period_s: 2.5,
                },
                encoder: EncoderConfig { ticks_per_m: 2000.0 },
                // A bench indoors has no sky: keep the receiver, as a stand-in, at 10 Hz.
                gps: GpsConfig {
                    rate_hz: 10.0,
                    ..GpsConfig::default()
                },
                sensors: SensorsConfig::default(),
                truth: TruthConfig::default(),
                vibration: VibrationConfig::default(),
                scene: SceneConfig {
                    wall_distance_m: 1.3,
                    wall_thickness_m: 0.08,
                    leaf_min_m: 0.09,
                    leaf_max_m: 0.14,
                    leaf_tilt_deg: 20.0,
                    layout: Layout::Lab(LabLayout {
                        wall_bottom_m: 0.3,
                        wall_height_m: 1.5,
                        wall_length_m: 7.0,
                        patch_size_m: 0.45,
                        patches_per_m2: 4.5,
                        leaves_per_patch: 20.0,
                        backdrop: Backdrop::Magenta,
                        backdrop_gap_m: 0.4,
                    }),
                },
            },
            _ => {
                return Err(SimError::UnknownPreset {
                    name: name.to_string(),
                    known: "april, may, june, lab",
                });
            }
        })
    }

    /// Reads a TOML scene file: its `preset` (default `june`) gives every value the file
    /// leaves out. The result is validated.
    pub fn from_toml(text: &str) -> Result<Self, SimError> {
        let config = Self::parse_toml(text, "june")?;
        config.validate()?;
        Ok(config)
    }

    /// Reads a TOML scene file over its `preset` (`default_preset` when the file names none),
    /// without validating the result: for callers that override values before
    /// [`SimConfig::validate`].
    pub fn parse_toml(text: &str, default_preset: &str) -> Result<Self, SimError> {
        let user: toml::Table = text.parse().map_err(|source| SimError::Config { source })?;
        let name = user.get("preset").and_then(|v| v.as_str()).unwrap_or(default_preset);
        let base = Self::preset(name)?;
        let mut merged = toml::Table::try_from(&base).map_err(|e| SimError::Inconsistent {
            name: "preset",
            reason: format!("cannot serialise preset {name}: {e}"),
        })?;
        merge(&mut merged, user);
        toml::Value::Table(merged)
            .try_into()
            .map_err(|source| SimError::Config { source })
    }

    /// The configuration as TOML (a scene file that reproduces this recording).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// The canopy's height range (bottom, top), metres: from the cordon to the longest shoot
    /// plus a leaf (field), or the bench wall's lower and upper edge (lab).
    pub fn canopy_heights_m(&self) -> (f64, f64) {
        match &self.scene.layout {
            Layout::Field(f) => (
                f.cordon_height_m,
                f.cordon_height_m + f.shoot_max_m + self.scene.leaf_max_m,
            ),
            Layout::Lab(l) => (l.wall_bottom_m, l.wall_bottom_m + l.wall_height_m),
        }
    }

    /// Checks every parameter; the error names the first bad one and its valid range.
    pub fn validate(&self) -> Result<(), SimError> {
        let k = self.camera.intrinsics()?;
        let c = &self.camera;
        check("camera.fps", c.fps, 0.1, 1000.0)?;
        check("camera.exposure_s", c.exposure_s, 0.0, 1.0 / c.fps)?;
        check("camera.noise_sigma", c.noise_sigma, 0.0, 64.0)?;
        check("camera.vignetting", c.vignetting, 0.0, 1.0)?;
        check("camera.height_m", c.height_m, 0.05, 5.0)?;
        if c.shutter == Shutter::Rolling {
            // The readout of one frame must end before the next frame's begins.
            check("camera.readout_s", c.readout_s, 1.0e-4, 1.0 / c.fps)?;
        }
        check("camera.gain_sigma", c.gain_sigma, 0.0, 1.0)?;
        check("camera.flicker_amplitude", c.flicker_amplitude, 0.0, 0.95)?;
        check("camera.flicker_hz", c.flicker_hz, 0.01, 10_000.0)?;
        self.vibration.validate()?;
        check("length_m", self.length_m, 0.0, 10_000.0)?;
        check("encoder.ticks_per_m", self.encoder.ticks_per_m, 1.0, 1.0e7)?;
        self.motion.validate()?;
        self.gps.validate()?;
        self.sensors.validate()?;
        self.truth.validate()?;
        // At least one frame interval of travel, or there is no pair of frames to match.
        let one_frame_m = self.motion.distance_at(1.0 / c.fps, self.seed);
        if self.length_m < one_frame_m {
            return Err(SimError::Parameter(sflm_core::OutOfRange {
                name: "length_m",
                value: self.length_m,
                min: one_frame_m,
                max: 10_000.0,
            }));
        }
        let s = &self.scene;
        check("scene.wall_distance_m", s.wall_distance_m, 0.2, 20.0)?;
        check(
            "scene.wall_thickness_m",
            s.wall_thickness_m,
            0.0,
            0.8 * s.wall_distance_m,
        )?;
        check("scene.leaf_min_m", s.leaf_min_m, 0.005, 0.5)?;
        check("scene.leaf_max_m", s.leaf_max_m, s.leaf_min_m, 0.5)?;
        check("scene.leaf_tilt_deg", s.leaf_tilt_deg, 0.0, 80.0)?;
        let (bottom, top) = match &s.layout {
            Layout::Field(f) => {
                check("scene.layout.cordon_height_m", f.cordon_height_m, 0.1, 3.0)?;
                check("scene.layout.plant_spacing_m", f.plant_spacing_m, 0.2, 10.0)?;
                check(
                    "scene.layout.post_spacing_m",
                    f.post_spacing_m,
                    f.plant_spacing_m,
                    100.0,
                )?;
                check("scene.layout.shoot_spacing_m", f.shoot_spacing_m, 0.02, 2.0)?;
                check(
                    "scene.layout.missing_shoot_fraction",
                    f.missing_shoot_fraction,
                    0.0,
                    1.0,
                )?;
                check("scene.layout.shoot_min_m", f.shoot_min_m, 0.0, 3.0)?;
                check("scene.layout.shoot_max_m", f.shoot_max_m, f.shoot_min_m, 3.0)?;
                check("scene.layout.node_spacing_m", f.node_spacing_m, 0.02, 1.0)?;
                check("scene.layout.laterals_per_node", f.laterals_per_node, 0.0, 8.0)?;
                for &h in &f.wire_heights_m {
                    check("scene.layout.wire_heights_m", h, 0.0, 5.0)?;
                }
                let min_spacing = s.wall_thickness_m + 0.1;
                if f.row_spacing_m != 0.0 {
                    check("scene.layout.row_spacing_m", f.row_spacing_m, min_spacing, 20.0)?;
                }
                (f.cordon_height_m, f.cordon_height_m + f.shoot_max_m + s.leaf_max_m)
            }
            Layout::Lab(l) => {
                check("scene.layout.wall_bottom_m", l.wall_bottom_m, 0.0, 3.0)?;
                check("scene.layout.wall_height_m", l.wall_height_m, 0.1, 5.0)?;
                check("scene.layout.wall_length_m", l.wall_length_m, 0.5, 1000.0)?;
                check("scene.layout.patch_size_m", l.patch_size_m, 0.02, 3.0)?;
                check("scene.layout.patches_per_m2", l.patches_per_m2, 0.0, 100.0)?;
                check("scene.layout.leaves_per_patch", l.leaves_per_patch, 0.0, 1000.0)?;
                check(
                    "scene.layout.backdrop_gap_m",
                    l.backdrop_gap_m,
                    s.wall_thickness_m / 2.0 + 0.05,
                    20.0,
                )?;
                (l.wall_bottom_m, l.wall_bottom_m + l.wall_height_m)
            }
        };
        // The rows of the image span heights [y_low, y_high] on the wall plane; they must
        // meet the canopy [bottom, top], which bounds the camera height.
        let d = s.wall_distance_m;
        let above = k.cy_px * d / k.focal_px;
        let below = (k.height_px as f64 - 1.0 - k.cy_px) * d / k.focal_px;
        let (min, max) = (bottom - above, top + below);
        if !(c.height_m > min && c.height_m < max) {
            return Err(SimError::Parameter(sflm_core::OutOfRange {
                name: "camera.height_m",
                value: c.height_m,
                min: min.max(0.05),
                max,
            }));
        }
        Ok(())
    }
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_round_trip_through_toml() {
        for name in PRESETS {
            let c = SimConfig::preset(name).unwrap();
            c.validate().unwrap();
            assert_eq!(SimConfig::from_toml(&c.to_toml()).unwrap(), c, "{name}");
        }
        assert!(matches!(SimConfig::preset("july"), Err(SimError::UnknownPreset { .. })));
    }

    #[test]
    fn toml_overrides_the_preset() {
        let c = SimConfig::from_toml("preset = \"may\"\nseed = 9\n[camera]\nfps = 30.0\n").unwrap();
        assert_eq!((c.preset.as_str(), c.seed, c.camera.fps), ("may", 9, 30.0));
        assert_eq!(c.scene, SimConfig::preset("may").unwrap().scene);
        assert!(matches!(
            SimConfig::from_toml("[camera]\nfsp = 3"),
            Err(SimError::Config { .. })
        ));
    }
}
