//! The synthetic vineyard: a seeded leaf wall, a sideways camera moving along it, and the
//! recording that the rest of sflm reads.
//!
//! Every accuracy figure the project reports rests on this simulator, so it follows the
//! physics (perspective, parallax, occlusion, sampling in time) and knows nothing of the
//! matchers under test. The scene is built of planar primitives — vine leaves with a lobed
//! outline, trunks, cordons, shoots, posts and wires — and drawn by a z-buffer rasteriser with
//! the pinhole model (scanline polygon fill; about 8 ms for a 640×480 `june` frame on one
//! core, `cargo bench -p sflm-sim --bench render`); per frame it yields colour, true depth and
//! the ground-truth leaf mask. The other sensors cast rays into the same scene.
//!
//! # Brief overview
//!
//! * [`SimConfig`] — every parameter (serde, TOML), [`SimConfig::preset`] (`april`, `may`,
//!   `june`, `lab`) and [`SimConfig::validate`], whose errors name the parameter and its range.
//! * [`Scene`] — the seeded vineyard, primitives binned along the row.
//! * [`Renderer`] — renders a [`Frame`] (RGB, depth in metres, leaf mask) from a camera
//!   position, or band by band from each [`Band`]'s own [`Pose`]; its buffers are reused
//!   from frame to frame.
//! * [`MotionProfile`] — constant, trapezoid, stop-and-go, hand-pushed; sampled per frame
//!   into [`TrajectorySample`]s with encoder ticks.
//! * [`CameraPath`] — the pose at any instant (travel, [`VibrationConfig`] bounce and pitch)
//!   and the bands a [`Shutter::Rolling`] exposes at their own times; [`frame_gain`] — the
//!   per-frame gain jitter and mains flicker. All three effects are off in every preset.
//! * [`GpsConfig`] — the GPS receiver behind `gps.nmea` (RMC + VTG, noise, latency).
//! * [`SensorsConfig`] — the comparison sensors, each sampling the scene in time as the real
//!   device does: [`IrBarrierConfig`] (paper §3.2), [`LidarConfig`] (§3.3), [`RgbdConfig`]
//!   (§3.4).
//! * [`TruthConfig`] — the pass's ground truth: the orthographic leaf-wall map and the
//!   per-nozzle-zone leaf fraction along the row.
//! * [`recording`] — the recording directory of `ARCHITECTURE.md` (documented field by field
//!   in `docs/RECORDING.md`): [`write_recording`] (returning a [`Summary`]) and
//!   [`Recording::open`], sharing one typed [`recording::Meta`] and one [`TrajectorySample`].
//! * [`WallMap`] / [`WallGeometry`] — leaf maps in wall coordinates; [`truth_wall`], the exact
//!   wall map of a pass in memory (what `gt_wall.png` holds); [`DepthWall`], the nearest
//!   surface's depth on the same cells (`gt_depth_wall.png`; [`truth_walls`] draws both), the
//!   depth oracle's input.
//! * [`pass`] — the simulated pass as the controller's input ([`pass::SimPass`],
//!   [`pass::SimFrames`], a `sflm_control::FrameSource`) and its valves scored against the
//!   truth ([`pass::ZoneTruth`], [`pass::against_truth`] with the oracle and the depth
//!   oracle): what `sflm run` needs of a simulated
//!   pass or a recording, without the evaluation bench.
//!
//! Frames: world x along the row (direction of travel), y up, z from the camera towards the
//! canopy; the camera looks along +z, so the static scene moves **rightward** in the image.
//!
//! # Example
//!
//! ```
//! use sflm_sim::{Frame, Renderer, Scene, SimConfig};
//!
//! let mut config = SimConfig::preset("june")?;
//! config.length_m = 2.0;
//! let scene = Scene::generate(&config)?;
//! let mut renderer = Renderer::new(config.camera.intrinsics()?, config.camera.height_m);
//! let mut frame = Frame::default();
//! renderer.render(&scene, 1.0, &mut frame);
//! assert_eq!((frame.width, frame.height), (640, 480));
//! assert!(frame.leaf_fraction() > 0.2);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod camera;
mod config;
mod error;
mod gps;
mod leaf;
mod motion;
pub mod pass;
mod pose;
mod probe;
pub mod recording;
mod render;
mod rng;
mod scene;
mod sensors;
#[doc(hidden)]
pub mod testing;
mod texture;
mod wall;

pub use camera::{apply_effects, frame_gain};
pub use config::{
    Backdrop, CameraConfig, EncoderConfig, FieldLayout, IrBarrierConfig, LabLayout, Layout, LidarConfig, Orientation,
    PRESETS, RgbdConfig, SceneConfig, SensorsConfig, Shutter, SimConfig, TruthConfig, VibrationConfig,
};
pub use error::SimError;
pub use gps::{GpsConfig, MPS_PER_KNOT, checksum};
pub use motion::{MAX_FRAMES, MotionProfile};
pub use pose::{BAND_TOLERANCE_PX, Band, CameraPath, Pose};
pub use recording::{
    FORMAT_VERSION, Recording, RecordingError, Summary, TRAJECTORY_HEADER, TrajectorySample, read_trajectory,
    trajectory_points, write_recording,
};
pub use render::{Frame, Renderer, image_direction};
pub use scene::{Material, Scene};
pub use wall::{DEFAULT_RESOLUTION_M, DepthWall, MAX_WALL_PX, WallGeometry, WallMap, truth_wall, truth_walls};
