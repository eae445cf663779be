//! The run's input, opened: the simulated pass (the built-in default), a recording directory,
//! or footage (an image directory, a Y4M file or stream, a V4L2 camera), each with what the
//! controller needs to know of it — its camera, its canopy band and mounting when it knows
//! them, its trajectory and its truth when it has them.

use std::path::Path;

use sflm_control::Clock;
use sflm_control::{FrameSource, Mount, SourceError, TrajectorySpeed};
use sflm_core::{Direction, Intrinsics};
use sflm_io::v4l2::{V4l2Source, V4l2Uri};
use sflm_io::{ImageDirSource, Y4mSource};
use sflm_sim::pass::SimPass;
use sflm_sim::{MotionProfile, Recording, SimConfig};

use crate::config::RunConfig;
use crate::sources::{RecordingFrames, Rotated};
use crate::{Context, Result, bail, refuse};

impl Input {
    /// Opens `config.input`: `sim`, a recording directory (it has a `meta.json`), an image
    /// directory, a `.y4m` file, `-` (Y4M on standard input) or `v4l2:…`; frames turned a
    /// quarter turn when the camera lies on its side.
    pub fn open(config: &RunConfig, clock: Clock) -> Result<Self> {
        let input = config.input.as_str();
        let path = Path::new(input);
        let mut opened = match input {
            "sim" => simulated(config.speed_mps, config.fps)?,
            _ if path.join("meta.json").is_file() => recording(path)?,
            _ if input.starts_with("v4l2:")
                || input == "-"
                || path.is_dir()
                || (path.is_file() && input.to_ascii_lowercase().ends_with(".y4m")) =>
            {
                footage(input, config, clock)?
            }
            _ if path.exists() => bail!(
                "--input {input}: not a recording, an image directory or a .y4m file (expected sim, a directory, FILE.y4m or -)"
            ),
            _ => bail!("--input {input}: no such file or directory (expected sim, a directory, FILE.y4m or -)"),
        };
        if let Some(rotation) = config.rotation {
            let frames = std::mem::replace(&mut opened.frames, Box::new(NoFrames));
            opened.frames = Box::new(Rotated {
                inner: frames,
                rotation,
                rgb: Vec::new(),
            });
            opened.intrinsics = opened.intrinsics.to_portrait();
        }
        Ok(opened)
    }

    /// Hands the frames over (to the reader thread), leaving a source that has none.
    pub fn take_frames(&mut self) -> Box<dyn FrameSource + Send> {
        std::mem::replace(&mut self.frames, Box::new(NoFrames))
    }
}

/// An open input: its frames and what the controller needs to know of it.
pub struct Input {
    /// What it is, for the report (`simulated june pass, 20 m at 2 m/s, 15 fps`).
    pub what: String,
    /// The frames; taken by the run's reader thread.
    pub frames: Box<dyn FrameSource + Send>,
    /// The input's own trajectory (the simulated pass, a recording), if it has one.
    pub trajectory: Option<TrajectorySpeed>,
    /// The camera as the frames arrive (after any portrait rotation).
    pub intrinsics: Intrinsics,
    /// How the scene moves across the image driving forwards.
    pub direction: Direction,
    /// The input's canopy distance band, metres, if it knows one.
    pub canopy: Option<(f64, f64)>,
    /// Where the camera is mounted, if the input knows.
    pub mount: Option<Mount>,
    /// Canopy height range the nozzles cover, metres; `None`: the whole image height.
    pub heights_m: Option<(f64, f64)>,
    /// Frame rate, for the overlay video.
    pub fps: f64,
    /// File name of each frame (image directories), for the masks and overlays.
    pub names: Option<Vec<String>>,
    /// Where the truth of the input is, if it has one.
    pub truth: TruthSource,
}

impl std::fmt::Debug for Input {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Input")
            .field("what", &self.what)
            .field("intrinsics", &self.intrinsics)
            .field("direction", &self.direction)
            .finish_non_exhaustive()
    }
}

/// Where the truth the run is scored against comes from.
#[derive(Debug)]
pub enum TruthSource {
    /// The simulated pass: its wall map is rendered from the same configuration at the end.
    Sim(Box<SimConfig>),
    /// A recording, as it was opened (its `meta.json` and `trajectory.csv` in memory): its
    /// `gt_wall.png` is read at the end.
    Recording(Box<Recording>),
    /// Footage: nothing knows where its leaves are.
    None(&'static str),
}

/// The built-in default: `june`, 20 m at 2 m/s, 15 fps.
fn simulated(speed_mps: Option<f64>, fps: Option<f64>) -> Result<Input> {
    let mut config = SimConfig::preset("june").context("the june preset")?;
    config.length_m = 20.0;
    config.camera.fps = fps.unwrap_or(15.0);
    // The preset's exposure, but never longer than a frame period: a camera cannot expose a
    // frame for longer than it takes, and `--fps` up to 1000 must run with the preset.
    config.camera.exposure_s = config.camera.exposure_s.min(1.0 / config.camera.fps);
    let speed_mps = speed_mps.unwrap_or(2.0);
    if speed_mps <= 0.0 {
        bail!("invalid --speed 0 for a simulated pass (expected > 0 and <= 10 m/s)");
    }
    config.motion = MotionProfile::Constant { speed_mps };
    config.validate().context("simulation parameters")?;
    let pass = SimPass::new(config).context("generating the scene")?;
    let intrinsics = pass.intrinsics;
    Ok(Input {
        what: format!(
            "simulated june pass, {} m at {speed_mps} m/s, {} fps",
            pass.config.length_m, pass.config.camera.fps
        ),
        trajectory: Some(pass.speed()?),
        direction: pass.direction(),
        intrinsics,
        canopy: Some(pass.canopy_m),
        mount: Some(pass.mount()),
        heights_m: Some(pass.config.canopy_heights_m()),
        fps: pass.config.camera.fps,
        names: None,
        truth: TruthSource::Sim(Box::new(pass.config.clone())),
        frames: Box::new(pass.into_frames()),
    })
}

/// A recording directory.
fn recording(dir: &Path) -> Result<Input> {
    let rec = Recording::open(dir).with_context(|| format!("opening the recording {}", dir.display()))?;
    let meta = rec.meta();
    let c = &meta.camera;
    let intrinsics = Intrinsics::new(c.focal_px, c.cx_px, c.cy_px, c.width_px, c.height_px)
        .context("the recording's camera (meta.json → camera)")?;
    let points = sflm_sim::trajectory_points(rec.trajectory());
    Ok(Input {
        what: format!("recording {} ({} frames)", dir.display(), rec.frames()),
        trajectory: Some(TrajectorySpeed::new(points).context("the recording's trajectory.csv")?),
        intrinsics,
        direction: meta.scene.direction,
        canopy: Some((meta.scene.canopy_min_m, meta.scene.canopy_max_m)),
        mount: Some(Mount {
            camera_height_m: c.position_m[1],
            wall_distance_m: meta.scene.wall_distance_m,
        }),
        heights_m: meta.truth.as_ref().map(|t| (t.canopy_bottom_m, t.canopy_top_m)),
        fps: c.fps,
        names: None,
        truth: TruthSource::Recording(Box::new(rec.clone())),
        frames: Box::new(RecordingFrames {
            rec,
            next: 0,
            rgb: Vec::new(),
        }),
    })
}

/// Footage: a directory of images or a Y4M stream, with the camera from the flags or the config.
fn footage(input: &str, config: &RunConfig, clock: Clock) -> Result<Input> {
    let fps = config.fps;
    let (what, frames, (w, h), fps, names): (String, Box<dyn FrameSource + Send>, _, f64, _) =
        if input.starts_with("v4l2:") {
            let uri = V4l2Uri::parse(input)?;
            let src = V4l2Source::open(&uri, clock)?;
            let dims = src.dimensions();
            (
                format!("camera {}", uri.device.display()),
                Box::new(src),
                dims,
                f64::from(uri.fps),
                None,
            )
        } else if input == "-" || input.to_ascii_lowercase().ends_with(".y4m") {
            let mut src: Box<dyn Y4mLike> = if input == "-" {
                Box::new(Y4mSource::stdin().context("--input -: Y4M on standard input")?)
            } else {
                Box::new(Y4mSource::open(input).with_context(|| format!("--input {input}"))?)
            };
            if let Some(fps) = fps {
                src.set_fps(fps).context("--fps")?;
            }
            let Some(fps) = src.fps() else {
                refuse!("--input {input}: the Y4M header gives no frame rate; give --fps (or camera.fps in --config)");
            };
            let dims = src.dimensions();
            let what = if input == "-" {
                "Y4M on standard input".to_string()
            } else {
                format!("Y4M {input}")
            };
            (what, src.into_source(), dims, fps, None)
        } else {
            let Some(fps) = fps else {
                refuse!("--input {input}: a directory of images needs --fps (or camera.fps in --config)");
            };
            let src = ImageDirSource::open(input, fps).with_context(|| format!("--input {input}"))?;
            let names = (0..src.frame_count() as u64)
                .map(|k| {
                    src.name(k)
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default()
                })
                .collect();
            let what = format!("images {input} ({} frames)", src.frame_count());
            let dims = src.dimensions();
            (what, Box::new(src), dims, fps, Some(names))
        };
    let intrinsics = match (config.focal_px, config.hfov_deg) {
        (Some(f), _) => Intrinsics::new(f, w as f64 / 2.0, h as f64 / 2.0, w, h).context("--focal-px")?,
        (None, Some(hfov)) => Intrinsics::from_hfov(hfov, w, h).context("--hfov-deg")?,
        (None, None) => refuse!(
            "--input {input}: footage needs the camera's focal length: give --focal-px or --hfov-deg (or camera.focal_px / camera.hfov_deg in --config)"
        ),
    };
    let direction = config.direction.unwrap_or(Direction::Rightward);
    let kind = if input.starts_with("v4l2:") {
        "a camera"
    } else if names.is_some() {
        "an image directory"
    } else {
        "a Y4M stream"
    };
    Ok(Input {
        what: format!("{what}, {fps} fps"),
        frames,
        trajectory: None,
        intrinsics,
        direction,
        canopy: None,
        mount: None,
        heights_m: None,
        fps,
        names,
        truth: TruthSource::None(kind),
    })
}

/// A Y4M source from a file or standard input, behind one type.
trait Y4mLike {
    fn set_fps(&mut self, fps: f64) -> Result<(), sflm_io::Error>;
    fn fps(&self) -> Option<f64>;
    fn dimensions(&self) -> (usize, usize);
    fn into_source(self: Box<Self>) -> Box<dyn FrameSource + Send>;
}

impl<R: std::io::Read + Send + 'static> Y4mLike for Y4mSource<R> {
    fn set_fps(&mut self, fps: f64) -> Result<(), sflm_io::Error> {
        Y4mSource::set_fps(self, fps)
    }
    fn fps(&self) -> Option<f64> {
        Y4mSource::fps(self)
    }
    fn dimensions(&self) -> (usize, usize) {
        Y4mSource::dimensions(self)
    }
    fn into_source(self: Box<Self>) -> Box<dyn FrameSource + Send> {
        self
    }
}

/// A source that has nothing: what [`Input`] holds once its frames are handed to the reader.
struct NoFrames;

impl FrameSource for NoFrames {
    fn next_frame(&mut self) -> Result<Option<sflm_control::FrameRef<'_>>, SourceError> {
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_simulated_pass_opens_at_every_documented_frame_rate() {
        // `--fps 0.1 ..= 1000` (settings::FPS): the preset's exposure must not refuse the top.
        for fps in [crate::settings::FPS.min, 15.0, 120.0, crate::settings::FPS.max] {
            let input = simulated(None, Some(fps)).unwrap_or_else(|e| panic!("--fps {fps}: {e:#}"));
            let TruthSource::Sim(config) = &input.truth else {
                panic!("the simulated pass has its truth");
            };
            assert_eq!(input.fps, fps);
            assert!(config.camera.exposure_s <= 1.0 / fps, "--fps {fps}: {config:?}");
        }
    }
}
