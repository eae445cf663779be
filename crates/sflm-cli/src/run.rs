//! `sflm run`: the sprayer controller — frames and speed in, nozzle commands out, savings report.
//!
//! With no `--input` (or `--input sim`) it runs the built-in default: a simulated `june` pass of
//! 20 m at a constant 2 m/s, 15 fps, rendered in memory. `--input DIR` plays a recording
//! directory (the simulator's format, speed from its `trajectory.csv`). Every parameter can
//! also come from `--config sprayer.toml` (flags win). It prints a live line of nozzle states
//! when standard error is a terminal, warnings for skipped frames and the fail-safe, and at the
//! end each nozzle's and the whole boom's product savings against continuous spraying. When the
//! input has a truth (the simulated pass, a recording with its wall map) the end table puts
//! beside them the missed canopy of what the valves were sent and the saving of an oracle that
//! knows where the leaves are (`sflm_eval::spray::against_truth`, as `sflm eval spray`).
//!
//! Nothing recorded is lost: the nozzle log and the events log are written line by line, and Ctrl-C, a truncated stream or a source error still write them and the report.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::Sender;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use sflm_control::{
    AutoCanopyConfig, Clock, Controller, ControllerConfig, FailSafe, FrameSource, FusionEventKind, Mount, OutputBank,
    OutputReport, OutputRole, Prefetch, Proportional, RowSpan, SensorEvent, SensorMessage, SourceError, SpeedReading,
    SpeedSource, SprayStats, Step, StepKind, TrajectoryPoint, TrajectorySpeed, ZoneLayout, Zones, optical_speed,
};
use sflm_core::{CanopyThreshold, Direction, GreenMask, Intrinsics, SflmProfile};
use sflm_eval::Recording;
use sflm_sim::{MotionProfile, Renderer, Scene, SimConfig, image_direction};

use sflm_io::v4l2::{V4l2Source, V4l2Uri};
use sflm_io::{Colorspace, FrameRate, ImageDirSource, OutputUri, Y4mSource, Y4mWriter, open_output, parse_output_uri};

use crate::applied::AppliedMap;
use crate::nozzle_plot::{Axis, Timeline, timeline_plot};
use crate::overlay::{Depth, OverlayInput, caption, depth_range_m, mask_image, overlay_image};
use crate::records::{Record, RecordFailure, Written};
use crate::signals;
use crate::sources::{RecordingFrames, Rotated};
use crate::speed::{self, SpeedSetup, SpeedUri, Taps, parse_speed_source};
use crate::sprayer::{CanopyBand, Rotation, SprayerFile, parse_canopy};
use sflm_eval::spray::{self, CommandLog, SimFrames, TrueMotion, TruthScores, ZoneTruth};

/// Arguments of `sflm run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// What to play: `sim` (the default: a simulated `june` pass, 20 m at 2 m/s, 15 fps,
    /// rendered in memory), a recording directory (`sflm simulate --out DIR`), a directory of
    /// PNG/JPEG frames (in natural name order, needs --fps), a `.y4m` file, `-` for Y4M on
    /// standard input (`ffmpeg -i field.mp4 -f yuv4mpegpipe - | sflm run --input - …`), or a
    /// camera, `v4l2:/dev/video0?width=640&height=480&fps=15[&format=yuyv|mjpg]` (a build with
    /// `--features v4l2`).
    #[arg(long, value_name = "SOURCE")]
    pub input: Option<String>,
    /// Every parameter in one TOML file (see `examples/sprayer.toml`); flags override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Number of nozzles, equally spaced over the canopy's height (1 ..= 64) [default: 10].
    #[arg(long, value_parser = parse_nozzles)]
    pub nozzles: Option<usize>,
    /// A closed nozzle opens when its zone's leaf percentage exceeds this (0 ..= 100); it closes
    /// 5 points below (hysteresis) [default: 15].
    #[arg(long, value_parser = parse_threshold, value_name = "PCT")]
    pub threshold: Option<f64>,
    /// Canopy distance band, `MIN..MAX` metres from the camera, or `auto`: found from the
    /// distribution of measured shifts (the nearest strong mode) and followed along the row,
    /// starting from 0.6 ..= 1.6 × the wall distance (default: the recording's or the scene's
    /// band).
    #[arg(long, value_parser = parse_canopy, value_name = "MIN..MAX|auto")]
    pub canopy: Option<CanopyBand>,
    /// AND the canopy map with a green mask (excess green `2G − R − B >= 20` on at least half of
    /// each cell, paper §4.1).
    #[arg(long)]
    pub green_mask: bool,
    /// Match with the paper's profile (§3.5: integer shifts, every cell kept, the cells alone)
    /// instead of the default: the same sizes, frame B aligned on A, a search that always holds
    /// the background's shifts, and the canopy decided pixel by pixel.
    #[arg(long)]
    pub paper: bool,
    /// Decide on the slice of the band that looks at the wall travelled since the last frame
    /// (centred on the optical axis) instead of the whole band's 0.5–1 m of wall: more product
    /// saved, a little more canopy missed at stops (docs/RESULTS.md).
    #[arg(long)]
    pub slice: bool,
    /// Proportional mode for PWM valves: an open nozzle's duty follows its leaf percentage
    /// (0 at 0 %, 1 from 60 %, or `[proportional]` in the config).
    #[arg(long)]
    pub proportional: bool,
    /// Constant speed, m/s (0 ..= 10): the simulated pass's speed, or for other inputs the
    /// shorthand for `--speed-source const:V`.
    #[arg(long, allow_negative_numbers = true, value_parser = parse_speed, value_name = "M/S")]
    pub speed: Option<f64>,
    /// Where speed and odometer come from (repeatable; several are fused): `const:V`,
    /// `csv:trajectory.csv`, `sim` (the input's trajectory), `encoder:gpiochip0:17?ticks_per_m=…`
    /// (a build with `--features gpio`), `nmea-serial:/dev/ttyUSB0?baud=4800`,
    /// `nmea-udp:127.0.0.1:10110`, `gpsd:127.0.0.1:2947`, `optical` (the camera's own measure, a
    /// cross-check). Default: the input's trajectory.
    #[arg(long = "speed-source", value_name = "URI", value_parser = parse_speed_source)]
    pub speed_sources: Vec<SpeedUri>,
    /// Write the as-applied map: GeoJSON, one LineString per nozzle-on segment with a GPS
    /// source (positions along the row in metres without one).
    #[arg(long, value_name = "FILE.geojson")]
    pub applied: Option<PathBuf>,
    /// Frames per second (0.1 ..= 1000): of the simulated pass, or of footage.
    #[arg(long, value_parser = parse_fps)]
    pub fps: Option<f64>,
    /// Focal length of the camera's sensor, pixels (1 ..= 1e6), for footage.
    #[arg(long, value_parser = parse_focal, value_name = "PX", conflicts_with = "hfov_deg")]
    pub focal_px: Option<f64>,
    /// Horizontal field of view of the camera's sensor, degrees (1 ..= 179), for footage.
    #[arg(long, value_parser = parse_hfov, value_name = "DEG")]
    pub hfov_deg: Option<f64>,
    /// How the scene moves across the image driving forwards, for footage: leftward or
    /// rightward [default: rightward].
    #[arg(long)]
    pub direction: Option<Direction>,
    /// The camera lies on its side: turn each frame a quarter turn, cw or ccw, so that the
    /// canopy's height runs down the image.
    #[arg(long, value_name = "cw|ccw")]
    pub portrait: Option<Rotation>,
    /// Height of the camera above the ground, metres (0 ..= 20): with --wall-distance, maps the
    /// nozzles' heights to image rows.
    #[arg(long, value_parser = parse_height, value_name = "M")]
    pub camera_height: Option<f64>,
    /// Distance from the camera to the canopy wall, metres (0.05 ..= 100).
    #[arg(long, value_parser = parse_wall, value_name = "M")]
    pub wall_distance: Option<f64>,
    /// Distance from the camera's line of sight back to the nozzles, metres (0 ..= 100)
    /// [default: 0.5].
    #[arg(long, value_parser = parse_offset, value_name = "M")]
    pub nozzle_offset: Option<f64>,
    /// More unusable frames in a row than this (0 ..= 1000) engage the fail-safe [default: 3].
    #[arg(long, value_parser = parse_bad_frames, value_name = "N")]
    pub max_bad_frames: Option<u32>,
    /// What the nozzles do under the fail-safe: closed, open or hold [default: closed].
    #[arg(long, value_name = "ACTION")]
    pub fail_safe: Option<FailSafe>,
    /// Play files at their frame rate, as a camera delivers them (to drive real valves from a
    /// recording); without it they are processed as fast as the machine allows.
    #[arg(long)]
    pub realtime: bool,
    /// Write the nozzle log: CSV `t_s,frame,odometer_m,speed_mps,n1,…,nN`, states as applied:
    /// a row per frame, and per valve tick between frames where a state changed.
    #[arg(long, value_name = "FILE")]
    pub nozzles_out: Option<PathBuf>,
    /// Write each frame's canopy mask into this directory: an 8-bit PNG of the frame's size
    /// and name, 255 canopy, 0 no canopy, 128 not analysed.
    #[arg(long, value_name = "DIR")]
    pub mask_out: Option<PathBuf>,
    /// Draw each frame with its depth map, canopy map, nozzle zones and states (paper Figs.
    /// 15–16): a directory of PNGs, or a `.y4m` file (4:2:0).
    #[arg(long, value_name = "DIR|FILE.y4m")]
    pub overlay: Option<PathBuf>,
    /// Send the nozzle states to a valve output (repeatable): `serial:/dev/ttyUSB0?baud=115200`
    /// (a relay board: the valve frame of docs/VALVES.md on change and as a heartbeat),
    /// `udp:127.0.0.1:8888` (the same frame as a datagram), `gpio:gpiochip0:5,6,13,…` (one
    /// line per nozzle, a build with `--features gpio`), `csv:FILE`, `terminal`.
    #[arg(long = "output", value_name = "URI", value_parser = parse_output)]
    pub outputs: Vec<OutputUri>,
    /// What the other outputs do while an output fails to write: closed, open or hold
    /// [default: closed].
    #[arg(long, value_name = "ACTION")]
    pub output_fail_safe: Option<FailSafe>,
    /// What the nozzles do while no speed is usable: closed, open or hold [default: closed].
    #[arg(long, value_name = "ACTION")]
    pub no_speed_fail_safe: Option<FailSafe>,
    /// A live input (a camera, `-`, `--realtime`) that delivers no frame for this long engages
    /// the fail-safe at once, seconds (0.05 ..= 10) [default: 0.5].
    #[arg(long, value_parser = parse_frame_timeout, value_name = "S")]
    pub frame_timeout: Option<f64>,
    /// A GPS silent for this long drops out of the speed fusion (with no other sensor, the
    /// no-speed fail-safe engages), seconds (0.2 ..= 10) [default: 1.5].
    #[arg(long, value_parser = parse_gps_timeout, value_name = "S")]
    pub gps_timeout: Option<f64>,
    /// What the run does when a record (nozzle log, events log, pictures, report) cannot be
    /// written, e.g. a full disk: continue (spraying goes on, the records are incomplete and
    /// say so) or stop (the valves are closed and the run ends) [default: continue].
    #[arg(long, value_name = "continue|stop")]
    pub record_failure: Option<RecordFailure>,
    /// Write `summary.json` (per-nozzle and overall savings, counters, latency), `events.log`
    /// and the nozzle timelines `nozzles.png` (by distance) and `nozzles_time.png` (paper Figs.
    /// 17–18) into this directory.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
    /// Print no live line and no end table, only warnings and errors.
    #[arg(long, short)]
    pub quiet: bool,
}

fn parse_nozzles(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=sflm_control::MAX_NOZZLES).contains(&n) => Ok(n),
        _ => Err(format!(
            "invalid nozzle count {s:?} (expected 1 ..= {})",
            sflm_control::MAX_NOZZLES
        )),
    }
}

fn parse_f64_in(s: &str, what: &str, min: f64, max: f64, unit: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (min..=max).contains(&v) => Ok(v),
        _ => Err(format!("invalid {what} {s:?} (expected {min} ..= {max}{unit})")),
    }
}

fn parse_threshold(s: &str) -> Result<f64, String> {
    parse_f64_in(s, "threshold", 0.0, 100.0, " %")
}

fn parse_speed(s: &str) -> Result<f64, String> {
    parse_f64_in(s, "speed", 0.0, 10.0, " m/s")
}

fn parse_fps(s: &str) -> Result<f64, String> {
    parse_f64_in(s, "frame rate", 0.1, 1000.0, " fps")
}

fn parse_offset(s: &str) -> Result<f64, String> {
    parse_f64_in(s, "nozzle offset", 0.0, 100.0, " m")
}

fn parse_focal(s: &str) -> Result<f64, String> {
    parse_f64_in(s, "focal length", 1.0, 1.0e6, " px")
}

fn parse_hfov(s: &str) -> Result<f64, String> {
    parse_f64_in(s, "field of view", 1.0, 179.0, " degrees")
}

fn parse_height(s: &str) -> Result<f64, String> {
    parse_f64_in(s, "camera height", 0.0, 20.0, " m")
}

fn parse_wall(s: &str) -> Result<f64, String> {
    parse_f64_in(s, "wall distance", 0.05, 100.0, " m")
}

fn parse_frame_timeout(s: &str) -> Result<f64, String> {
    parse_f64_in(s, "frame timeout", 0.05, 10.0, " s")
}

fn parse_gps_timeout(s: &str) -> Result<f64, String> {
    parse_f64_in(s, "GPS timeout", 0.2, 10.0, " s")
}

fn parse_output(s: &str) -> Result<OutputUri, String> {
    parse_output_uri(s).map_err(|e| e.to_string())
}

fn parse_bad_frames(s: &str) -> Result<u32, String> {
    match s.trim().parse::<u32>() {
        Ok(n) if n <= 1000 => Ok(n),
        _ => Err(format!("invalid bad-frame count {s:?} (expected 0 ..= 1000)")),
    }
}

/// What the controller needs to know of the input, besides the frames.
struct Setup {
    what: String,
    frames: Box<dyn FrameSource + Send>,
    /// The input's own trajectory (the simulated pass, a recording), if it has one.
    trajectory: Option<TrajectorySpeed>,
    intrinsics: Intrinsics,
    direction: Direction,
    canopy: Option<(f64, f64)>,
    mount: Option<Mount>,
    /// Canopy height range the nozzles cover, metres; `None`: the whole image height.
    heights_m: Option<(f64, f64)>,
    /// Frame rate, for the overlay video.
    fps: f64,
    /// File name of each frame (image directories), for the masks and overlays.
    names: Option<Vec<String>>,
    /// Where the truth of the input is, if it has one.
    truth: TruthSource,
}

/// Where the truth the run is scored against comes from.
enum TruthSource {
    /// The simulated pass: its wall map is rendered from the same configuration at the end.
    Sim(Box<SimConfig>),
    /// A recording directory: its `gt_wall.png` and `trajectory.csv`.
    Recording(PathBuf),
    /// Footage: nothing knows where its leaves are.
    None(&'static str),
}

/// The built-in default: `june`, 20 m at 2 m/s, 15 fps.
fn simulated(speed_mps: Option<f64>, fps: Option<f64>) -> Result<Setup> {
    let mut config = SimConfig::preset("june").context("the june preset")?;
    config.length_m = 20.0;
    config.camera.fps = fps.unwrap_or(15.0);
    let speed_mps = speed_mps.unwrap_or(2.0);
    if speed_mps <= 0.0 {
        bail!("invalid --speed 0 for a simulated pass (expected > 0 and <= 10 m/s)");
    }
    config.motion = MotionProfile::Constant { speed_mps };
    config.validate().context("simulation parameters")?;
    let intrinsics = config.camera.intrinsics().context("camera")?;
    let scene = Scene::generate(&config).context("generating the scene")?;
    let trajectory = config.motion.trajectory(
        config.length_m,
        config.camera.fps,
        config.encoder.ticks_per_m,
        config.seed,
    );
    let points = sflm_eval::spray::trajectory_points(&trajectory);
    let canopy = scene.canopy_band_m();
    Ok(Setup {
        what: format!(
            "simulated june pass, {} m at {speed_mps} m/s, {} fps",
            config.length_m, config.camera.fps
        ),
        trajectory: Some(TrajectorySpeed::new(points)?),
        frames: Box::new(SimFrames::new(
            std::borrow::Cow::Owned(scene),
            Renderer::new(intrinsics, config.camera.height_m),
            trajectory,
        )),
        direction: image_direction(&intrinsics),
        intrinsics,
        canopy: Some(canopy.unwrap_or((config.scene.wall_distance_m * 0.8, config.scene.wall_distance_m * 1.2))),
        mount: Some(Mount {
            camera_height_m: config.camera.height_m,
            wall_distance_m: config.scene.wall_distance_m,
        }),
        heights_m: Some(config.canopy_heights_m()),
        fps: config.camera.fps,
        names: None,
        truth: TruthSource::Sim(Box::new(config)),
    })
}

/// A recording directory.
fn recording(dir: &Path) -> Result<Setup> {
    let rec = Recording::open(dir).with_context(|| format!("opening the recording {}", dir.display()))?;
    let meta = rec.meta();
    let c = &meta.camera;
    let intrinsics = Intrinsics::new(c.focal_px, c.cx_px, c.cy_px, c.width_px, c.height_px)
        .context("the recording's camera (meta.json → camera)")?;
    let points: Vec<TrajectoryPoint> = rec
        .trajectory()
        .iter()
        .map(|p| TrajectoryPoint {
            t_s: p.t_s,
            x_m: p.x_m,
            speed_mps: p.speed_mps,
        })
        .collect();
    Ok(Setup {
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
        truth: TruthSource::Recording(dir.to_path_buf()),
        frames: Box::new(RecordingFrames {
            rec,
            next: 0,
            rgb: Vec::new(),
        }),
    })
}

/// Footage: a directory of images or a Y4M stream, with the camera from the flags or the config.
fn footage(input: &str, args: &RunArgs, file: &SprayerFile, clock: Clock) -> Result<Setup> {
    let fps = args.fps.or(file.camera.fps);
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
                bail!("--input {input}: the Y4M header gives no frame rate; give --fps (or camera.fps in --config)");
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
                bail!("--input {input}: a directory of images needs --fps (or camera.fps in --config)");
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
    let intrinsics = match (
        args.focal_px.or(file.camera.focal_px),
        args.hfov_deg.or(file.camera.hfov_deg),
    ) {
        (Some(f), _) => Intrinsics::new(f, w as f64 / 2.0, h as f64 / 2.0, w, h).context("--focal-px")?,
        (None, Some(hfov)) => Intrinsics::from_hfov(hfov, w, h).context("--hfov-deg")?,
        (None, None) => bail!(
            "--input {input}: footage needs the camera's focal length: give --focal-px or --hfov-deg (or camera.focal_px / camera.hfov_deg in --config)"
        ),
    };
    let direction = flag_or_key(args.direction, file.camera.direction.as_deref(), "camera.direction")?
        .unwrap_or(Direction::Rightward);
    let kind = if input.starts_with("v4l2:") {
        "a camera"
    } else if names.is_some() {
        "an image directory"
    } else {
        "a Y4M stream"
    };
    Ok(Setup {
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

/// The wall distance `--canopy auto` starts from when nothing gives it, metres.
const DEFAULT_WALL_M: f64 = 1.2;

/// Everything resolved from the flags, the config file and the input.
struct Settings {
    nozzles: usize,
    threshold_pct: f64,
    canopy: CanopyBand,
    green_mask: bool,
}

/// Everything a step is written to: the valve outputs (through the [`OutputBank`] and its
/// fail-safe), the nozzle log, the events log, the live line, the pictures and the report's
/// statistics — all of them from the states the valves were sent.
struct Outputs {
    nozzle_log: Option<Record>,
    events: Option<Record>,
    live: bool,
    last_live: Instant,
    last_row: Vec<f32>,
    line: String,
    /// Processing time of each frame, from its arrival to its nozzle commands, µs.
    latencies_us: Vec<f32>,
    /// Where the current status minute's latencies start, and when it started.
    status_from: (usize, f64),
    /// Every state change, for the report's plots.
    timeline: Timeline,
    pictures: Pictures,
    bank: OutputBank,
    /// What the valves were sent at the last step (the commanded states without outputs).
    sent: Vec<f32>,
    /// Open time and distance of what the valves were sent.
    stats: SprayStats,
    /// Every change of what the valves were sent, for the score against the truth.
    commands: CommandLog,
    /// The as-applied map, if asked.
    applied: Option<(PathBuf, AppliedMap)>,
    /// The fusion's events and fixes, and where optical readings go.
    taps: Option<Rc<RefCell<Taps>>>,
    optical: Option<Optical>,
    /// Speed events logged, for the report.
    speed_events: u64,
    /// What a record that cannot be written does to the run.
    record_failure: RecordFailure,
    /// Pictures (masks, overlay frames) that could not be written.
    pictures_lost: u64,
    /// The last step: time, frame, odometer, speed (for the closing row).
    last: (f64, u64, f64, f64),
}

/// The optical cross-check: the camera's own speed measure sent to the fusion.
struct Optical {
    sensor: usize,
    tx: Sender<SensorMessage>,
    focal_px: f64,
    /// `(frame, t_s)` of the last frames, to time a pair.
    times: VecDeque<(u64, f64)>,
    scratch: Vec<f32>,
    sent: u64,
}

impl Optical {
    fn step(&mut self, step: &Step<'_>, offset_s: f64) {
        if step.kind != StepKind::Frame {
            return;
        }
        if self.times.len() == 64 {
            self.times.pop_front();
        }
        self.times.push_back((step.index, step.t_s));
        let Some(gap) = step.gap_frames else {
            return;
        };
        let older = step.index.saturating_sub(gap as u64);
        let Some(&(_, t0)) = self.times.iter().find(|(k, _)| *k == older) else {
            return;
        };
        let Some(o) = optical_speed(
            step.shifts,
            step.canopy,
            step.canopy_band,
            self.focal_px,
            step.t_s - t0,
            &mut self.scratch,
        ) else {
            return;
        };
        let t_s = step.t_s + offset_s;
        let reading = SpeedReading {
            t_s,
            speed_mps: Some(o.speed_mps),
            odometer_m: None,
            fix: None,
        };
        if self
            .tx
            .send(SensorMessage {
                sensor: self.sensor,
                t_s,
                event: SensorEvent::Reading(reading),
            })
            .is_ok()
        {
            self.sent += 1;
        }
    }
}

/// Where the overlay goes.
enum OverlaySink {
    /// A PNG per frame.
    Dir(PathBuf),
    /// One Y4M video, opened at the first frame (its size).
    Y4m(PathBuf, Option<Y4mWriter<BufWriter<File>>>),
}

/// The per-frame pictures: masks and overlays.
struct Pictures {
    masks: Option<PathBuf>,
    overlay: Option<OverlaySink>,
    names: Option<Vec<String>>,
    fps: f64,
    focal_px: f64,
    depth_range_m: (f64, f64),
    threshold_pct: f64,
    zones: Vec<RowSpan>,
    /// Frames seen whose mask is not written yet (the default profile decides a frame once the
    /// next one arrived), with their sizes: written "not analysed" at the end.
    pending: std::collections::BTreeMap<u64, (usize, usize)>,
}

impl Pictures {
    /// The file name of frame `k`'s picture: the frame's own name as PNG, or `00042.png`.
    fn name(&self, k: u64) -> String {
        match self.names.as_ref().and_then(|n| n.get(k as usize)) {
            Some(name) => Path::new(name).with_extension("png").to_string_lossy().into_owned(),
            None => format!("{k:05}.png"),
        }
    }

    fn frame(&mut self, step: &Step<'_>) -> Result<()> {
        let Some(frame) = step.frame else {
            return Ok(());
        };
        let (w, h) = (frame.width_px, frame.height_px);
        // The canopy belongs to the frame it was decided on (with the default profile the frame
        // a gap back, decided once the frame after it arrived).
        let decided = step.decided_frame.filter(|_| step.gap_frames.is_some());
        if let Some(dir) = &self.masks {
            let (index, mask) = match decided {
                Some(d) => (d.index, mask_image(step.canopy, w, h)),
                // Not matched: nothing analysed.
                None => (
                    step.index,
                    image::GrayImage::from_pixel(w as u32, h as u32, image::Luma([128])),
                ),
            };
            self.pending.insert(step.index, (w, h));
            self.pending.remove(&index);
            let path = dir.join(self.name(index));
            mask.save(&path)
                .with_context(|| format!("writing the mask {}", path.display()))?;
        }
        if self.overlay.is_none() {
            return Ok(());
        }
        let depth = step.baseline_m.map(|baseline_m| Depth {
            shifts: step.shifts,
            canopy: step.canopy,
            focal_px: self.focal_px,
            baseline_m,
            range_m: self.depth_range_m,
        });
        let text = caption(step);
        let img = overlay_image(&OverlayInput {
            rgb: decided.map_or(frame.rgb, |d| d.rgb),
            width_px: w,
            height_px: h,
            depth,
            zones: &self.zones,
            states: step.states,
            fractions: step.leaf_fractions,
            threshold_pct: Some(self.threshold_pct),
            caption: &text,
        })?;
        let name = self.name(step.index);
        match self.overlay.as_mut() {
            Some(OverlaySink::Dir(dir)) => {
                let path = dir.join(name);
                img.save(&path)
                    .with_context(|| format!("writing the overlay {}", path.display()))?;
            }
            Some(OverlaySink::Y4m(path, writer)) => {
                if writer.is_none() {
                    let rate =
                        FrameRate::from_fps(self.fps).with_context(|| format!("the overlay {}", path.display()))?;
                    *writer = Some(
                        Y4mWriter::create(&*path, w, h, rate, Colorspace::C420jpeg)
                            .with_context(|| format!("creating the overlay {}", path.display()))?,
                    );
                }
                if let Some(wr) = writer.as_mut() {
                    // A frame of another size would corrupt the video: the loop refuses it first.
                    wr.write_frame(img.as_raw())
                        .with_context(|| format!("writing the overlay {}", path.display()))?;
                }
            }
            None => {}
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        // The last frames were never decided (no frame after them): "not analysed".
        if let Some(dir) = &self.masks {
            for (&k, &(w, h)) in &self.pending {
                let path = dir.join(self.name(k));
                image::GrayImage::from_pixel(w as u32, h as u32, image::Luma([128]))
                    .save(&path)
                    .with_context(|| format!("writing the mask {}", path.display()))?;
            }
            self.pending.clear();
        }
        if let Some(OverlaySink::Y4m(path, writer)) = self.overlay.as_mut()
            && let Some(w) = writer.take()
        {
            let mut inner = w
                .finish()
                .with_context(|| format!("writing the overlay {}", path.display()))?;
            inner
                .flush()
                .with_context(|| format!("writing the overlay {}", path.display()))?;
        }
        Ok(())
    }
}

/// Seconds of stream time between two status lines in the events log.
const STATUS_EVERY_S: f64 = 60.0;

impl Outputs {
    fn new(
        args: &RunArgs,
        nozzles: usize,
        live: bool,
        pictures: Pictures,
        output_fail_safe: FailSafe,
        applied: Option<AppliedMap>,
        record_failure: RecordFailure,
    ) -> Result<Self> {
        let sinks = args
            .outputs
            .iter()
            .map(|uri| open_output(uri, nozzles).with_context(|| format!("--output {uri}")))
            .collect::<Result<Vec<_>>>()?;
        let nozzle_log = match &args.nozzles_out {
            Some(path) => {
                let mut log = Record::create(path)?;
                let mut header = String::from("t_s,frame,odometer_m,speed_mps");
                for n in 1..=nozzles {
                    let _ = write!(header, ",n{n}");
                }
                if let Written::Failed(e) = log.line(&header) {
                    // A disk already full: the operator hears of it before the pass begins.
                    let what = format!("writing the nozzle log {}", path.display());
                    match record_failure {
                        RecordFailure::Stop => {
                            bail!("{what} failed: {e} (safety.record_failure = stop: not starting)")
                        }
                        RecordFailure::Continue => {
                            let _ = writeln!(
                                std::io::stderr(),
                                "warning: {what} failed: {e}; the run goes on without it (lost rows are counted in the report; safety.record_failure = continue)"
                            );
                        }
                    }
                }
                Some(log)
            }
            None => None,
        };
        let events = match &args.report {
            Some(dir) => {
                fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
                Some(Record::create(&dir.join("events.log"))?)
            }
            None => None,
        };
        Ok(Self {
            nozzle_log,
            events,
            live,
            last_live: Instant::now() - Duration::from_secs(1),
            last_row: vec![f32::NAN; nozzles],
            line: String::new(),
            latencies_us: Vec::with_capacity(1 << 14),
            status_from: (0, 0.0),
            timeline: Timeline::new(nozzles),
            pictures,
            bank: OutputBank::new(nozzles, sinks, output_fail_safe),
            sent: vec![0.0; nozzles],
            stats: SprayStats::new(nozzles),
            commands: CommandLog::new(nozzles),
            applied: args.applied.clone().zip(applied),
            taps: None,
            optical: None,
            speed_events: 0,
            record_failure,
            pictures_lost: 0,
            last: (0.0, 0, 0.0, 0.0),
        })
    }

    /// A line of the events log (without the terminal).
    fn log(&mut self, t_s: f64, text: &str) -> Result<()> {
        let Some(events) = self.events.as_mut() else {
            return Ok(());
        };
        match events.line(&format!("t={t_s:.3}s {text}")) {
            Written::Ok | Written::Lost => Ok(()),
            Written::Failed(e) => {
                let what = format!("writing {}", events.path().display());
                self.record_failed(t_s, &what, &e)
            }
            Written::Recovered { lost } => {
                let text = format!("{} works again ({lost} lines lost)", events.path().display());
                self.warn(&text);
                Ok(())
            }
        }
    }

    /// A warning: standard error and the events log.
    fn event(&mut self, t_s: f64, text: &str) -> Result<()> {
        self.warn(text);
        self.log(t_s, text)
    }

    /// A warning on standard error only (never fails: a closed standard error is no reason to
    /// stop the valves).
    fn warn(&mut self, text: &str) {
        let mut err = std::io::stderr().lock();
        if self.live {
            let _ = writeln!(err);
        }
        let _ = writeln!(err, "warning: {text}");
    }

    /// A record could not be written: warned about, and the run goes on or stops as configured.
    fn record_failed(&mut self, t_s: f64, what: &str, e: &dyn std::fmt::Display) -> Result<()> {
        match self.record_failure {
            RecordFailure::Continue => {
                self.warn(&format!(
                    "{what} failed: {e}; the records are incomplete from t = {t_s:.3} s (lost lines are counted in the report), spraying goes on (safety.record_failure = continue)"
                ));
                Ok(())
            }
            RecordFailure::Stop => Err(anyhow::anyhow!(
                "{what} failed: {e}; stopping the run with the valves closed (safety.record_failure = stop)"
            )),
        }
    }

    /// The fusion's events (logged), fixes (to the as-applied map) and the optical reading.
    fn speed(&mut self, step: &Step<'_>) -> Result<()> {
        let Some(taps) = &self.taps else {
            return Ok(());
        };
        let (events, fixes, offset) = {
            let mut t = taps.borrow_mut();
            (std::mem::take(&mut t.events), std::mem::take(&mut t.fixes), t.offset_s)
        };
        for e in events {
            self.speed_events += 1;
            let text = format!("speed: {}", e.text);
            match e.kind {
                // Every rejected sentence goes to the log file, not to the terminal.
                FusionEventKind::DeviceRejected { .. } | FusionEventKind::BadReading { .. } => {
                    self.log(e.t_s, &text)?
                }
                _ => self.event(e.t_s, &text)?,
            }
        }
        if let Some((_, map)) = self.applied.as_mut() {
            for (odometer_m, fix) in fixes {
                map.push_fix(odometer_m, fix);
            }
        }
        if let (Some(o), Some(offset)) = (self.optical.as_mut(), offset) {
            o.step(step, offset);
        }
        Ok(())
    }

    fn step(&mut self, step: &Step<'_>) -> Result<()> {
        self.speed(step)?;
        // What the valves are sent is what everything below records.
        if self.bank.is_empty() {
            self.sent.copy_from_slice(step.states);
        } else {
            let sent = self.bank.send(step.t_s, step.states);
            self.sent.copy_from_slice(sent);
            let events: Vec<String> = self.bank.drain_events().map(|e| e.to_string()).collect();
            for e in events {
                self.event(step.t_s, &e)?;
            }
        }
        self.last = (step.t_s, step.index, step.odometer_m, step.speed_mps);
        if let Some((_, map)) = self.applied.as_mut() {
            map.push(step.t_s, step.odometer_m, &self.sent);
        }
        self.stats.record(step.t_s, step.odometer_m, &self.sent);
        self.commands.record(step.t_s, &self.sent);
        self.timeline.push(step.t_s, step.odometer_m, &self.sent);
        if let Err(e) = self.pictures.frame(step) {
            self.pictures_lost += 1;
            if self.pictures_lost == 1 {
                self.record_failed(step.t_s, "writing a picture", &format!("{e:#}"))?;
            }
        }
        match step.kind {
            StepKind::Skipped => {
                let reason = step.reason.unwrap_or("unusable frame");
                self.event(step.t_s, &format!("frame {} skipped: {reason}", step.index))?;
            }
            // Logged when they begin (the fail-safe change below), not at every step.
            StepKind::NoSpeed | StepKind::Stalled | StepKind::Frame | StepKind::Tick => {}
        }
        if step.fail_safe_changed {
            let why = match step.kind {
                StepKind::NoSpeed => format!("no usable speed ({})", step.reason.unwrap_or("no sensor")),
                StepKind::Stalled => step.reason.unwrap_or("no frame").to_string(),
                _ => "too many unusable frames in a row".to_string(),
            };
            let text = match step.fail_safe {
                Some(action) => format!(
                    "fail-safe engaged: {why} (frame {}): every nozzle {}",
                    step.index,
                    match action {
                        FailSafe::Closed => "closed",
                        FailSafe::Open => "open",
                        FailSafe::Hold => "held as it was",
                    }
                ),
                None => format!("fail-safe released at frame {}", step.index),
            };
            self.event(step.t_s, &text)?;
        }
        let changed = self.sent.iter().zip(&self.last_row).any(|(a, b)| a != b);
        // A stall repeats the last step's time: a row only when it changed the states.
        if !matches!(step.kind, StepKind::Tick | StepKind::Stalled) || changed {
            self.row(step.t_s, step.index, step.odometer_m, step.speed_mps)?;
        }
        if self.live && step.kind == StepKind::Frame && self.last_live.elapsed() >= Duration::from_millis(100) {
            self.last_live = Instant::now();
            self.line.clear();
            let _ = write!(
                self.line,
                "\rframe {:5}  {:7.2} m  {:4.2} m/s  ",
                step.index, step.odometer_m, step.speed_mps
            );
            // Nozzle N (the highest) first, as on the boom.
            for &s in self.sent.iter().rev() {
                self.line.push(match s {
                    s if s >= 1.0 => '█',
                    s if s > 0.0 => '▒',
                    _ => '·',
                });
            }
            let _ = write!(std::io::stderr().lock(), "{}", self.line);
        }
        if step.kind == StepKind::Frame && step.t_s - self.status_from.1 >= STATUS_EVERY_S {
            self.status(step)?;
        }
        Ok(())
    }

    /// A row of the nozzle log with what the valves were sent.
    fn row(&mut self, t_s: f64, index: u64, odometer_m: f64, speed_mps: f64) -> Result<()> {
        self.last_row.copy_from_slice(&self.sent);
        let Some(log) = self.nozzle_log.as_mut() else {
            return Ok(());
        };
        self.line.clear();
        let _ = write!(self.line, "{t_s:.6},{index},{odometer_m:.6},{speed_mps:.6}");
        for &s in &self.sent {
            let _ = write!(self.line, ",{s}");
        }
        match log.line(&self.line) {
            Written::Ok | Written::Lost => Ok(()),
            Written::Failed(e) => {
                let what = format!("writing the nozzle log {}", log.path().display());
                self.record_failed(t_s, &what, &e)
            }
            Written::Recovered { lost } => {
                let text = format!("the nozzle log {} works again ({lost} rows lost)", log.path().display());
                self.event(t_s, &text)
            }
        }
    }

    /// The status line of the last minute, in the events log: frames, fail-safes and latency.
    fn status(&mut self, step: &Step<'_>) -> Result<()> {
        let mut window = self.latencies_us[self.status_from.0..].to_vec();
        self.status_from = (self.latencies_us.len(), step.t_s);
        let Some((p50, p99, max)) = percentiles(&mut window) else {
            return Ok(());
        };
        let text = format!(
            "status: frames={} latency_p50_us={p50:.0} latency_p99_us={p99:.0} latency_max_us={max:.0} (last {} frames) outputs_failing={}",
            step.index + 1,
            window.len(),
            self.bank.reports().filter(|r| r.failing).count()
        );
        self.log(step.t_s, &text)
    }

    /// The end of the run, whatever ended it: every valve output is sent all-closed (a failing
    /// one retried once more), and the nozzle log's last row says so. Returns whether every
    /// valve output took it.
    fn close(&mut self) -> Result<bool> {
        let (t_s, index, odometer_m, speed_mps) = self.last;
        let all = self.bank.close_all(t_s);
        let events: Vec<String> = self.bank.drain_events().map(|e| e.to_string()).collect();
        for e in events {
            self.event(t_s, &e)?;
        }
        self.sent.fill(0.0);
        self.stats.record(t_s, odometer_m, &self.sent);
        self.commands.record(t_s, &self.sent);
        self.timeline.push(t_s, odometer_m, &self.sent);
        if let Some((_, map)) = self.applied.as_mut() {
            map.push(t_s, odometer_m, &self.sent);
        }
        self.row(t_s, index, odometer_m, speed_mps)?;
        if !all {
            let failing: Vec<String> = self
                .bank
                .reports()
                .filter(|r| r.failing && r.role == OutputRole::Valves)
                .map(|r| r.name.clone())
                .collect();
            self.event(
                t_s,
                &format!(
                    "could not send the all-closed state to {}: its board must close on its heartbeat timeout (docs/VALVES.md)",
                    failing.join(", ")
                ),
            )?;
        }
        Ok(all)
    }

    /// Closes the live line and writes the as-applied map and the overlay's end; what fails is
    /// warned about and counted, never lost silently.
    fn finish(&mut self) -> Vec<String> {
        let mut problems = Vec::new();
        if self.live {
            let _ = writeln!(std::io::stderr());
            self.live = false;
        }
        if let Some((path, map)) = self.applied.as_mut() {
            map.finish();
            if let Err(e) = map.write(path) {
                problems.push(format!("{e:#}"));
            } else if !map.has_gps() {
                let _ = writeln!(
                    std::io::stderr(),
                    "note: {}: {} nozzle-on segments; no GPS source, so no coordinates: positions along the row in metres",
                    path.display(),
                    map.segments()
                );
            }
        }
        if let Err(e) = self.pictures.finish() {
            problems.push(format!("{e:#}"));
        }
        for r in self.nozzle_log.iter().chain(self.events.iter()) {
            if r.lost > 0 {
                problems.push(format!("{}: {} lines lost", r.path().display(), r.lost));
            }
        }
        if self.pictures_lost > 0 {
            problems.push(format!(
                "{} pictures (masks, overlay frames) not written",
                self.pictures_lost
            ));
        }
        problems
    }
}

/// Median and 99th percentile, µs.
fn percentiles(values: &mut [f32]) -> Option<(f32, f32, f32)> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f32::total_cmp);
    let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
    Some((at(0.5), at(0.99), values[values.len() - 1]))
}

/// Runs `sflm run`: how it ended, or the error that ended it (the valves closed and the
/// records written all the same).
pub fn run(args: &RunArgs) -> Result<Outcome> {
    let started = Instant::now();
    let file = match &args.config {
        Some(path) => SprayerFile::load(path)?,
        None => SprayerFile::default(),
    };
    let speed_flag = args.speed.or(file.speed.speed_mps);
    let fps = args.fps.or(file.camera.fps);
    let input = args.input.as_deref().unwrap_or("sim");
    let path = Path::new(input);
    let clock = Clock::new();
    let mut setup = match input {
        "sim" => simulated(speed_flag, fps)?,
        _ if path.join("meta.json").is_file() => recording(path)?,
        _ if input.starts_with("v4l2:")
            || input == "-"
            || path.is_dir()
            || (path.is_file() && input.to_ascii_lowercase().ends_with(".y4m")) =>
        {
            footage(input, args, &file, clock)?
        }
        _ if path.exists() => bail!(
            "--input {input}: not a recording, an image directory or a .y4m file (expected sim, a directory, FILE.y4m or -)"
        ),
        _ => bail!("--input {input}: no such file or directory (expected sim, a directory, FILE.y4m or -)"),
    };
    let rotation: Option<Rotation> = flag_or_key(args.portrait, file.camera.portrait.as_deref(), "camera.portrait")?;
    if let Some(rotation) = rotation {
        setup.frames = Box::new(Rotated {
            inner: setup.frames,
            rotation,
            rgb: Vec::new(),
        });
        setup.intrinsics = setup.intrinsics.to_portrait();
    }

    // Speed: the --speed-source list (and the config's), `--speed V` as `const:V` (for the
    // simulated pass it is the pass's own speed), else the input's trajectory.
    let mut uris = args.speed_sources.clone();
    for s in file.speed.sources.iter().flatten() {
        uris.push(parse_speed_source(s).map_err(|e| anyhow::anyhow!("speed.sources in --config: {e}"))?);
    }
    if let (Some(v), false) = (speed_flag, input == "sim") {
        uris.insert(0, SpeedUri::Const(v));
    }
    let (mut speed_source, speed_setup): (Box<dyn SpeedSource>, Option<SpeedSetup>) = if uris.is_empty() {
        match setup.trajectory.take() {
            Some(t) => (Box::new(t), None),
            None => bail!(
                "--input {input}: footage has no trajectory: give --speed M/S or --speed-source URI (or speed.speed_mps / speed.sources in --config)"
            ),
        }
    } else {
        let gps_timeout_s = args
            .gps_timeout
            .or(file.speed.gps_timeout_s)
            .unwrap_or(sflm_control::fusion::DEFAULT_GPS_TIMEOUT_S);
        let (source, s) = speed::build(&uris, setup.trajectory.take(), clock, gps_timeout_s)?;
        if s.live && !args.realtime && !input.starts_with("v4l2:") {
            bail!(
                "live speed sensors ({}) need a live camera (--input v4l2:…) or --realtime: files are otherwise played faster than the sensors' clock",
                s.what
            );
        }
        (source, Some(s))
    };
    let speed_what = speed_setup
        .as_ref()
        .map_or_else(|| "the input's trajectory".to_string(), |s| s.what.clone());
    let canopy_file = match file.row.canopy.as_deref() {
        Some(s) => Some(parse_canopy(s).map_err(anyhow::Error::msg)?),
        None => None,
    };
    let settings = Settings {
        nozzles: args.nozzles.or(file.nozzles.count).unwrap_or(10),
        threshold_pct: args.threshold.or(file.decision.threshold_pct).unwrap_or(15.0),
        canopy: match args.canopy.or(canopy_file) {
            Some(band) => band,
            None => match setup.canopy {
                Some((a, b)) => CanopyBand::Fixed(a, b),
                None => bail!(
                    "no canopy band: give --canopy MIN..MAX (metres) or --canopy auto (or row.canopy in --config)"
                ),
            },
        },
        green_mask: args.green_mask || file.matcher.green_mask.unwrap_or(false),
    };
    // `auto` starts from 0.6 ..= 1.6 × the wall distance (the search range must hold the
    // canopy's shifts for the tracker to see them) and follows what it finds.
    let wall_m = args
        .wall_distance
        .or(file.row.wall_distance_m)
        .or(setup.mount.map(|m| m.wall_distance_m))
        .unwrap_or(DEFAULT_WALL_M);
    let canopy_m = match settings.canopy {
        CanopyBand::Fixed(a, b) => (a, b),
        CanopyBand::Auto => (0.6 * wall_m, 1.6 * wall_m),
    };
    let canopy = CanopyThreshold::new(canopy_m.0, canopy_m.1)
        .with_context(|| format!("invalid canopy band {}..{} m (--canopy)", canopy_m.0, canopy_m.1))?;
    let nozzles = settings.nozzles;
    let zones = zones(args, &setup, &file, nozzles)?;
    let mut config = ControllerConfig::new(setup.intrinsics, setup.direction, canopy, zones);
    if settings.canopy == CanopyBand::Auto {
        config.auto_canopy = Some(AutoCanopyConfig::default());
    }
    let d = &file.decision;
    config.decision.on_pct = settings.threshold_pct;
    config.decision.off_pct = settings.threshold_pct - hysteresis_pct(settings.threshold_pct, d.hysteresis_pct)?;
    config.decision.min_on_m = d.min_on_m.unwrap_or(config.decision.min_on_m);
    config.decision.min_off_m = d.min_off_m.unwrap_or(config.decision.min_off_m);
    config.decision.margin_before_m = d.margin_before_m.unwrap_or(config.decision.margin_before_m);
    config.decision.margin_after_m = d.margin_after_m.unwrap_or(config.decision.margin_after_m);
    let n = &file.nozzles;
    config.delay.offset_m = args.nozzle_offset.or(n.offset_m).unwrap_or(config.delay.offset_m);
    config.delay.open_latency_s = n.open_latency_s.unwrap_or(config.delay.open_latency_s);
    config.delay.close_latency_s = n.close_latency_s.unwrap_or(config.delay.close_latency_s);
    let profile = if args.paper {
        "paper"
    } else {
        match file.matcher.profile.as_deref() {
            None | Some("standard") => "standard",
            Some(p @ ("full" | "paper")) => p,
            Some(other) => bail!("invalid matcher.profile = {other:?} (expected standard, full or paper)"),
        }
    };
    config.sflm = match profile {
        "paper" => SflmProfile::paper(),
        "full" => SflmProfile::full(),
        _ => SflmProfile::standard(),
    };
    config.sflm.green = settings.green_mask.then(GreenMask::default);
    config.slice = args.slice || file.decision.slice.unwrap_or(false);
    if let Some(w) = file.matcher.band_width_px {
        config.sflm.band_width_px = w;
    }
    let s = &file.safety;
    config.min_speed_mps = s.min_speed_mps.unwrap_or(config.min_speed_mps);
    config.max_bad_frames = args
        .max_bad_frames
        .or(s.max_bad_frames)
        .unwrap_or(config.max_bad_frames);
    config.fail_safe =
        flag_or_key(args.fail_safe, s.fail_safe.as_deref(), "safety.fail_safe")?.unwrap_or(config.fail_safe);
    config.tick_s = s.tick_s.unwrap_or(config.tick_s);
    config.no_speed = flag_or_key(
        args.no_speed_fail_safe,
        s.no_speed_fail_safe.as_deref(),
        "safety.no_speed_fail_safe",
    )?
    .unwrap_or(config.no_speed);
    let p = &file.proportional;
    if args.proportional || p.enabled.unwrap_or(false) {
        let (zero, full) = (p.zero_pct.unwrap_or(0.0), p.full_pct.unwrap_or(60.0));
        config.proportional = Some(
            Proportional::new(zero, full)
                .with_context(|| format!("proportional.zero_pct = {zero}, full_pct = {full}"))?,
        );
    }
    let mut controller = Controller::new(config).context("controller configuration")?;

    for dir in [&args.mask_out, &args.overlay].into_iter().flatten() {
        if dir.extension().is_some_and(|e| e.eq_ignore_ascii_case("y4m")) {
            continue;
        }
        fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let pictures = Pictures {
        masks: args.mask_out.clone(),
        overlay: args.overlay.as_ref().map(|p| {
            if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("y4m")) {
                OverlaySink::Y4m(p.clone(), None)
            } else {
                OverlaySink::Dir(p.clone())
            }
        }),
        names: setup.names.take(),
        fps: setup.fps,
        focal_px: setup.intrinsics.focal_px,
        depth_range_m: depth_range_m(canopy_m.0, canopy_m.1),
        threshold_pct: settings.threshold_pct,
        zones: controller.zones().spans().to_vec(),
        pending: Default::default(),
    };
    let stop = signals::install()?;
    install_panic_hook();
    let live = std::io::stderr().is_terminal() && !args.quiet;
    let output_fail_safe = flag_or_key(
        args.output_fail_safe,
        file.safety.output_fail_safe.as_deref(),
        "safety.output_fail_safe",
    )?
    .unwrap_or(FailSafe::Closed);
    let record_failure = flag_or_key(
        args.record_failure,
        file.safety.record_failure.as_deref(),
        "safety.record_failure",
    )?
    .unwrap_or_default();
    let frame_timeout_s = args
        .frame_timeout
        .or(file.safety.frame_timeout_s)
        .unwrap_or(DEFAULT_FRAME_TIMEOUT_S);
    let applied = args.applied.as_ref().map(|_| {
        let heights = zone_heights(&setup, &file, nozzles);
        AppliedMap::new(controller.config().delay.offset_m, heights)
    });
    let mut out = Outputs::new(args, nozzles, live, pictures, output_fail_safe, applied, record_failure)?;
    if let Some(s) = &speed_setup {
        out.taps = Some(s.taps.clone());
        out.optical = s.optical.clone().map(|(sensor, tx)| Optical {
            sensor,
            tx,
            focal_px: setup.intrinsics.focal_px,
            times: VecDeque::with_capacity(64),
            scratch: Vec::new(),
            sent: 0,
        });
    }
    // Frames are read on a thread of their own: a stop request is heard while the input blocks,
    // and a live input (a camera, a pipe, a file played in real time) that stalls engages the
    // frame fail-safe after the frame timeout. Files played as fast as possible wait as long as
    // a frame takes to decode, so that a slow disk never changes what the run decides.
    let live_input = input.starts_with("v4l2:") || input == "-" || args.realtime;
    let timeout = live_input.then(|| Duration::from_secs_f64(frame_timeout_s));
    let frames = std::mem::replace(&mut setup.frames, Box::new(NoFrames));
    let mut frames = Prefetch::spawn(frames, stop.clone(), timeout).context("starting the frame reader")?;
    let mut sink_error: Option<anyhow::Error> = None;
    // Arrival of the frame being processed: after the pacer, so realtime sleeps are excluded.
    let arrived = std::cell::Cell::new(Instant::now());
    let clock = Instant::now();
    let mut first_t: Option<f64> = None;
    let realtime = args.realtime;
    let pace_stop = stop.clone();
    let mut pace = |t_s: f64| {
        if realtime {
            let t0 = *first_t.get_or_insert(t_s);
            let due = clock + Duration::from_secs_f64((t_s - t0).max(0.0));
            while !pace_stop.load(Ordering::Relaxed) {
                let now = Instant::now();
                if now >= due {
                    break;
                }
                std::thread::sleep((due - now).min(Duration::from_millis(20)));
            }
        }
        arrived.set(Instant::now());
    };
    let mut on_step = |step: &Step<'_>| -> Result<(), SourceError> {
        if step.kind == StepKind::Frame {
            out.latencies_us.push(arrived.get().elapsed().as_secs_f32() * 1e6);
        }
        if let Err(e) = out.step(step) {
            sink_error.get_or_insert(e);
            return Err("a record failed".into());
        }
        Ok(())
    };
    let result = controller.run_paced(&mut frames, speed_source.as_mut(), &mut pace, &mut on_step);
    let signal = signals::received();
    // Every way out of the loop ends here: the valves first, then the records.
    let closed = out.close();
    let mut problems = out.finish();
    // A source error still leaves the logs and the report written, then reports the error.
    let elapsed_s = started.elapsed().as_secs_f64();
    let latency = percentiles(&mut out.latencies_us);
    let outputs: Vec<OutputReport> = out.bank.reports().cloned().collect();
    let truth = against_truth(&setup, &file, controller.config(), &out.commands, out.last.0, nozzles);
    let report = Report {
        args,
        setup: &setup,
        controller: &controller,
        stats: &out.stats,
        truth: &truth,
        outputs: &outputs,
        output_fail_safes: out.bank.episodes(),
        records_lost: out.nozzle_log.as_ref().map_or(0, |r| r.lost) + out.events.as_ref().map_or(0, |r| r.lost),
        pictures_lost: out.pictures_lost,
        record_failure,
        nozzles,
        threshold_pct: settings.threshold_pct,
        canopy_m,
        auto_canopy: settings.canopy == CanopyBand::Auto,
        speed: speed_what,
        speed_events: out.speed_events,
        optical_readings: out.optical.as_ref().map_or(0, |o| o.sent),
        green_mask: settings.green_mask,
        elapsed_s,
        latency_us: latency,
        stopped_by: match (&result, signal, &sink_error) {
            (_, _, Some(_)) => "a record that could not be written".to_string(),
            (Err(_), _, _) => "an error".to_string(),
            (Ok(()), Some(sig), _) => signals::name(sig).to_string(),
            (Ok(()), None, _) => "the end of the input".to_string(),
        },
        interrupted: signal.is_some(),
        error: result
            .as_ref()
            .err()
            .map(|e| sflm_control::outputs::error_chain(e))
            .or_else(|| sink_error.as_ref().map(|e| format!("{e:#}"))),
    };
    // The report before the table: a closed or full standard output must not lose it.
    if let Some(dir) = &args.report {
        if let Err(e) = report.write(dir) {
            problems.push(format!("{e:#}"));
        }
        for (axis, name) in [(Axis::Distance, "nozzles.png"), (Axis::Time, "nozzles_time.png")] {
            let path = dir.join(name);
            if out.timeline.span().is_some()
                && let Err(e) = timeline_plot(
                    &out.timeline,
                    axis,
                    &format!(
                        "{}; {} profile; speed from {}",
                        report.setup.what,
                        if report.args.paper {
                            "paper"
                        } else {
                            file.matcher.profile.as_deref().unwrap_or("standard")
                        },
                        report.speed
                    ),
                    900,
                    480,
                )
                .and_then(|img| img.save(&path).map_err(anyhow::Error::from))
                .with_context(|| format!("writing {}", path.display()))
            {
                problems.push(format!("{e:#}"));
            }
        }
    }
    if !args.quiet {
        let mut stdout = std::io::stdout().lock();
        if let Err(e) = stdout.write_all(report.text().as_bytes()).and_then(|()| stdout.flush()) {
            problems.push(format!("printing the summary on standard output: {e}"));
        }
    }
    match &closed {
        Ok(false) => problems.push("a valve output did not take the all-closed state at the end".into()),
        Ok(true) => {}
        Err(e) => problems.push(format!("{e:#}")),
    }
    for r in &outputs {
        if r.failing {
            problems.push(format!("output {} was failing at the end", r.name));
        }
    }
    for p in &problems {
        let _ = writeln!(std::io::stderr(), "warning: {p}");
    }
    if let Some(e) = sink_error {
        return Err(e);
    }
    result.context("running the controller")?;
    if let Some(sig) = signal {
        let _ = writeln!(
            std::io::stderr(),
            "stopped by {}: the valves were sent all-closed, the logs and the report written",
            signals::name(sig)
        );
    }
    Ok(Outcome {
        signal,
        degraded: !problems.is_empty(),
    })
}

/// How a run ended that did not end on an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outcome {
    /// The stop signal that ended it, if one did.
    pub signal: Option<i32>,
    /// Something was not written or an output failed at the end (warned about).
    pub degraded: bool,
}

impl Outcome {
    /// The exit code: 128 + the signal, 3 when the run was degraded, else 0.
    pub fn exit_code(self) -> u8 {
        match (self.signal, self.degraded) {
            (Some(sig), _) => u8::try_from(128 + sig).unwrap_or(1),
            (None, true) => EXIT_DEGRADED,
            (None, false) => 0,
        }
    }
}

/// The exit code of a run that reached its end but could not write everything or left an
/// output failing (named in the warnings).
pub const EXIT_DEGRADED: u8 = 3;

/// How long a live input may deliver no frame before the frame fail-safe engages, seconds: 0.5 s
/// is 7 frames at 15 fps and 1 m of row at 2 m/s — longer than any hiccup of a working camera,
/// shorter than a valve board's own silence timeout would leave GPIO valves (which have none).
pub const DEFAULT_FRAME_TIMEOUT_S: f64 = 0.5;

/// A source that has nothing: what `Setup` holds once its frames are handed to the reader.
struct NoFrames;

impl FrameSource for NoFrames {
    fn next_frame(&mut self) -> Result<Option<sflm_control::FrameRef<'_>>, SourceError> {
        Ok(None)
    }
}

/// On a panic, every valve output is sent all-closed before anything else (the unwinding that
/// follows drops the outputs, which close them again): a bug must not leave nozzles open. A
/// panic the image decoder raises on a corrupt file is caught and skipped as a bad frame
/// (`sflm_io::catch_decoder_panic`): it closes nothing.
fn install_panic_hook() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if sflm_io::panic_is_contained() {
            return default(info);
        }
        let closed = sflm_io::valves::close_all_now();
        default(info);
        let _ = writeln!(
            std::io::stderr(),
            "sflm: internal error; {closed} valve outputs were sent all-closed"
        );
    }));
}

/// A setting from its flag, else from its config key (checked at load: a parse error here names
/// the key all the same), else `None`.
fn flag_or_key<T: std::str::FromStr>(flag: Option<T>, key: Option<&str>, name: &str) -> Result<Option<T>>
where
    T::Err: std::fmt::Display,
{
    match (flag, key) {
        (Some(v), _) => Ok(Some(v)),
        (None, Some(k)) => k.parse().map(Some).map_err(|e| anyhow::anyhow!("{name}: {e}")),
        (None, None) => Ok(None),
    }
}

/// The camera's mounting: the flags over the config's keys over the input's own.
fn mount_of(args: &RunArgs, setup: &Setup, file: &SprayerFile) -> Option<Mount> {
    let height = args.camera_height.or(file.camera.height_m);
    let wall = args.wall_distance.or(file.row.wall_distance_m);
    match (height, wall, setup.mount) {
        (Some(camera_height_m), Some(wall_distance_m), _) => Some(Mount {
            camera_height_m,
            wall_distance_m,
        }),
        (c, w, Some(m)) => Some(Mount {
            camera_height_m: c.unwrap_or(m.camera_height_m),
            wall_distance_m: w.unwrap_or(m.wall_distance_m),
        }),
        _ => None,
    }
}

/// The height the nozzles cover, metres: the config's keys over the input's own.
fn heights_of(setup: &Setup, file: &SprayerFile) -> Option<(f64, f64)> {
    match (file.row.canopy_bottom_m, file.row.canopy_top_m, setup.heights_m) {
        (Some(b), Some(t), _) => Some((b, t)),
        (b, t, Some((sb, st))) => Some((b.unwrap_or(sb), t.unwrap_or(st))),
        _ => None,
    }
}

/// The nozzle zones: explicit rows from the config, else from the camera geometry, else the
/// image height split evenly.
fn zones(args: &RunArgs, setup: &Setup, file: &SprayerFile, nozzles: usize) -> Result<Zones> {
    let h = setup.intrinsics.height_px;
    if let Some(rows) = &file.nozzles.rows {
        if rows.len() != nozzles {
            bail!(
                "nozzles.rows lists {} nozzles but {nozzles} are configured (--nozzles or nozzles.count)",
                rows.len()
            );
        }
        let spans: Vec<RowSpan> = rows
            .iter()
            .map(|&[top_px, bottom_px]| RowSpan { top_px, bottom_px })
            .collect();
        return Zones::from_rows(&spans, h).context("nozzles.rows");
    }
    let (mount, heights) = (mount_of(args, setup, file), heights_of(setup, file));
    match (mount, heights) {
        (Some(mount), Some((bottom_m, top_m))) => Zones::from_geometry(
            &setup.intrinsics,
            &mount,
            &ZoneLayout {
                nozzles,
                bottom_m,
                top_m,
            },
        )
        .context("nozzle zones from the camera height, wall distance and canopy heights"),
        _ => {
            let step = h as f64 / nozzles as f64;
            let spans: Vec<RowSpan> = (0..nozzles)
                .map(|i| RowSpan {
                    top_px: h as f64 - (i + 1) as f64 * step,
                    bottom_px: h as f64 - i as f64 * step,
                })
                .collect();
            Zones::from_rows(&spans, h).context("nozzle zones (--nozzles)")
        }
    }
}

/// The hysteresis in points: the config's, which must leave the closing point above 0 % (else an
/// open nozzle never closes), or by default 5 points, at most half the threshold.
fn hysteresis_pct(threshold_pct: f64, hysteresis_pct: Option<f64>) -> Result<f64> {
    match hysteresis_pct {
        None => Ok(DEFAULT_HYSTERESIS_PCT.min(threshold_pct / 2.0)),
        Some(h) if h == 0.0 || h < threshold_pct => Ok(h),
        Some(h) => bail!(
            "invalid decision.hysteresis_pct = {h} with a threshold of {threshold_pct} %: a nozzle would close only below {} %, so an open nozzle would never close (expected 0 <= hysteresis_pct < the threshold)",
            threshold_pct - h
        ),
    }
}

/// The default hysteresis, points of leaf percentage.
const DEFAULT_HYSTERESIS_PCT: f64 = 5.0;

/// Each nozzle's height band on the wall, metres, when the zones come from the geometry.
fn zone_heights(setup: &Setup, file: &SprayerFile, nozzles: usize) -> Vec<Option<(f64, f64)>> {
    match (heights_of(setup, file), file.nozzles.rows.is_none()) {
        (Some((b, t)), true) => {
            let h = (t - b) / nozzles as f64;
            (0..nozzles)
                .map(|i| Some((b + i as f64 * h, b + (i + 1) as f64 * h)))
                .collect()
        }
        _ => vec![None; nozzles],
    }
}

/// The run against its input's truth, or why there is none.
enum Truth {
    /// What the valves were sent and the oracle, scored on the truth.
    Scored {
        /// Where the truth came from.
        source: &'static str,
        /// The scores.
        scores: TruthScores,
    },
    /// No truth, or one that could not be read: the sentence to print.
    Unavailable(String),
}

/// Scores what the valves were sent (`commands`, each taking effect a valve latency later at
/// its nozzle's wall position on the true motion) against the input's truth, beside the oracle
/// (`sflm_eval::spray::against_truth`, as `sflm eval spray` does), over the wall from the
/// lead-in to where the nozzles were at the last step (`last_t_s`).
fn against_truth(
    setup: &Setup,
    file: &SprayerFile,
    config: &ControllerConfig,
    commands: &CommandLog,
    last_t_s: f64,
    nozzles: usize,
) -> Truth {
    let no_truth = |why: String| Truth::Unavailable(format!("no truth for this input ({why})"));
    let layout = match (heights_of(setup, file), file.nozzles.rows.is_none()) {
        (Some((bottom_m, top_m)), true) => ZoneLayout {
            nozzles,
            bottom_m,
            top_m,
        },
        (_, false) => {
            return no_truth("the nozzle zones are image rows (nozzles.rows), not heights on the wall".into());
        }
        (None, true) => match &setup.truth {
            TruthSource::None(kind) => return no_truth(format!("{kind}: nothing knows where its leaves are")),
            _ => return no_truth("the recording gives no canopy heights (meta.json → truth is null)".into()),
        },
    };
    let read = || -> Result<Option<(&'static str, ZoneTruth, TrueMotion)>> {
        Ok(match &setup.truth {
            TruthSource::None(_) => None,
            TruthSource::Sim(config) => Some((
                "the simulator's wall map of the pass",
                spray::sim_truth(config, &layout).context("the simulator's wall map")?,
                TrueMotion::new(&config.motion, config.length_m, config.seed),
            )),
            TruthSource::Recording(dir) => {
                let rec = Recording::open(dir).with_context(|| format!("opening {}", dir.display()))?;
                if rec.meta().truth.is_none() {
                    return Ok(None);
                }
                let wall = rec.gt_wall().context("the recording's wall map")?;
                let points: Vec<(f64, f64)> = rec.trajectory().iter().map(|p| (p.t_s, p.x_m)).collect();
                Some((
                    "the recording's wall map (gt_wall.png)",
                    ZoneTruth::from_wall(&wall, &layout).context("the recording's wall map")?,
                    TrueMotion::from_points(&points).context("the recording's trajectory.csv")?,
                ))
            }
        })
    };
    let scored = read().and_then(|found| {
        let Some((source, truth, motion)) = found else {
            return Ok(None);
        };
        let applied = commands.applied(&config.delay, &motion)?;
        let first_m = motion.extent_m().0;
        let stretch = spray::scored_stretch(
            first_m,
            motion.odometer_at(last_t_s),
            config.delay.offset_m,
            spray::LEAD_IN_M,
        );
        let scores = spray::against_truth(&truth, config.decision, &applied, stretch)?;
        Ok(Some((source, scores)))
    });
    match scored {
        Ok(Some((source, scores))) => Truth::Scored { source, scores },
        Ok(None) => match &setup.truth {
            TruthSource::None(kind) => no_truth(format!("{kind}: nothing knows where its leaves are")),
            _ => no_truth("the recording has no wall map: meta.json → truth is null".into()),
        },
        Err(e) => Truth::Unavailable(format!("the truth could not be read: {e:#}")),
    }
}

/// A fraction as a percentage with one decimal, `—` when undefined.
fn pct_or_dash(v: Option<f64>) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{:.1} %", 100.0 * v))
}

/// A missed-canopy fraction as a percentage with two decimals (the target is 2 %, and what a
/// good run misses is a few hundredths of it), `—` when undefined.
fn missed_pct(v: Option<f64>) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{:.2} %", 100.0 * v))
}

/// The end of a run: the table and `summary.json`.
struct Report<'a> {
    args: &'a RunArgs,
    setup: &'a Setup,
    controller: &'a Controller,
    /// What the valves were sent.
    stats: &'a SprayStats,
    /// What the valves were sent against the truth, beside the oracle.
    truth: &'a Truth,
    outputs: &'a [OutputReport],
    output_fail_safes: u64,
    records_lost: u64,
    pictures_lost: u64,
    record_failure: RecordFailure,
    stopped_by: String,
    nozzles: usize,
    threshold_pct: f64,
    canopy_m: (f64, f64),
    auto_canopy: bool,
    speed: String,
    speed_events: u64,
    optical_readings: u64,
    green_mask: bool,
    elapsed_s: f64,
    latency_us: Option<(f32, f32, f32)>,
    interrupted: bool,
    error: Option<String>,
}

impl Report<'_> {
    /// The band used: fixed, or what `auto` found at the end.
    fn canopy_text(&self) -> String {
        let b = self.controller.canopy_band();
        match (self.auto_canopy, self.controller.canopy_tracked()) {
            (false, _) => format!("{:.2}..{:.2} m", self.canopy_m.0, self.canopy_m.1),
            (true, true) => format!("auto, tracked at {:.2}..{:.2} m at the end", b.near_m, b.far_m),
            (true, false) => format!(
                "auto, never found (stayed at the start band {:.2}..{:.2} m)",
                self.canopy_m.0, self.canopy_m.1
            ),
        }
    }

    fn text(&self) -> String {
        let stats = self.stats;
        let counters = self.controller.counters();
        let mut out = String::new();
        let _ = writeln!(out, "sflm run: {}; speed from {}", self.setup.what, self.speed);
        let _ = writeln!(
            out,
            "{} frames ({} matched, {} below the minimum speed, {} unpaired, {} too fast for the overlap, {} skipped), \
             {:.2} m in {:.2} s, {} nozzles, threshold {} %, canopy {}; {:.2} s wall time",
            counters.frames,
            counters.matched,
            counters.below_min_speed,
            counters.no_pair,
            counters.no_overlap,
            counters.bad_frames,
            stats.total_m(),
            stats.total_s(),
            self.nozzles,
            self.threshold_pct,
            self.canopy_text(),
            self.elapsed_s
        );
        if counters.fail_safes > 0 {
            let _ = writeln!(out, "the fail-safe engaged {} times", counters.fail_safes);
        }
        for o in self.outputs.iter().filter(|o| o.episodes > 0) {
            let _ = writeln!(
                out,
                "output {} ({}) failed {} times, {:.2} s in all{}",
                o.name,
                o.role.as_str(),
                o.episodes,
                o.failing_s,
                if o.failing { ", still failing at the end" } else { "" }
            );
        }
        if let Some((median, p99, _)) = self.latency_us {
            let _ = writeln!(
                out,
                "latency from frame arrival to nozzle commands: median {median:.0} µs, p99 {p99:.0} µs"
            );
        }
        let scores = match self.truth {
            Truth::Scored { scores, .. } => Some(scores),
            Truth::Unavailable(_) => None,
        };
        let _ = write!(out, "nozzle   open_m   open_s   saving_by_distance   saving_by_time");
        let _ = writeln!(
            out,
            "{}",
            if scores.is_some() {
                "   missed_canopy   oracle_saving"
            } else {
                ""
            }
        );
        for (i, n) in stats.nozzles().iter().enumerate().rev() {
            let _ = write!(
                out,
                "{:>6} {:8.2} {:8.2} {:>18.1} % {:>14.1} %",
                i + 1,
                n.open_m,
                n.open_s,
                100.0 * stats.saving_by_distance(i),
                100.0 * stats.saving_by_time(i)
            );
            if let Some(s) = scores {
                let missed = s.applied.nozzles.get(i).and_then(|n| n.missed());
                let oracle = s.oracle.nozzles.get(i).and_then(|n| n.saving());
                let _ = write!(out, " {:>15} {:>15}", pct_or_dash(missed), pct_or_dash(oracle));
            }
            out.push('\n');
        }
        let _ = writeln!(
            out,
            "overall saving against continuous spraying: {:.1} % by distance, {:.1} % by time",
            100.0 * stats.overall_by_distance(),
            100.0 * stats.overall_by_time()
        );
        match self.truth {
            Truth::Scored { source, scores } => {
                let (a, o) = (scores.applied.overall(), scores.oracle.overall());
                let (x0, x1) = scores.stretch_m;
                let _ = writeln!(
                    out,
                    "against the truth ({source}, wall {x0:.2}..{x1:.2} m at the nozzles): saving {}, missed canopy {} of the leaf area",
                    pct_or_dash(a.saving()),
                    missed_pct(a.missed())
                );
                let _ = writeln!(
                    out,
                    "oracle (the same rule on the true leaf fraction of each zone, perfect timing): saving {}, missed canopy {} of the leaf area",
                    pct_or_dash(o.saving()),
                    missed_pct(o.missed())
                );
                let leafless = scores.leafless();
                if !leafless.is_empty() {
                    let points = |s: &spray::SprayScore| {
                        let total: f64 = s.nozzles.iter().map(|n| n.length_m).sum();
                        let closed: f64 = leafless
                            .iter()
                            .filter_map(|&i| s.nozzles.get(i))
                            .map(|n| n.length_m - n.open_m)
                            .sum();
                        if total > 0.0 { 100.0 * closed / total } else { 0.0 }
                    };
                    let names: Vec<String> = leafless.iter().map(|i| (i + 1).to_string()).collect();
                    let _ = writeln!(
                        out,
                        "{} {}: {:.1} points of this run's saving and {:.1} of the oracle's come from {}",
                        if leafless.len() == 1 {
                            "no leaf in the zone of nozzle"
                        } else {
                            "no leaf in the zones of nozzles"
                        },
                        names.join(", "),
                        points(&scores.applied),
                        points(&scores.oracle),
                        if leafless.len() == 1 { "it" } else { "them" }
                    );
                }
            }
            Truth::Unavailable(why) => {
                let _ = writeln!(out, "against the truth: {why}");
            }
        }
        out
    }

    fn write(&self, dir: &Path) -> Result<()> {
        fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let stats = self.stats;
        let counters = self.controller.counters();
        let per_nozzle: Vec<serde_json::Value> = stats
            .nozzles()
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let scored = |f: &dyn Fn(&TruthScores) -> Option<f64>| match self.truth {
                    Truth::Scored { scores, .. } => f(scores),
                    Truth::Unavailable(_) => None,
                };
                serde_json::json!({
                    "nozzle": i + 1,
                    "open_m": n.open_m,
                    "open_s": n.open_s,
                    "saving_by_distance": stats.saving_by_distance(i),
                    "saving_by_time": stats.saving_by_time(i),
                    "missed_canopy": scored(&|s| s.applied.nozzles.get(i).and_then(|n| n.missed())),
                    "oracle_saving": scored(&|s| s.oracle.nozzles.get(i).and_then(|n| n.saving())),
                })
            })
            .collect();
        let (truth, missed, oracle_saving) = match self.truth {
            Truth::Scored { source, scores } => {
                let (a, o) = (scores.applied.overall(), scores.oracle.overall());
                let side = |s: &spray::NozzleScore| {
                    serde_json::json!({
                        "saving": s.saving(),
                        "missed_canopy": s.missed(),
                        "wasted": s.wasted(),
                        "open_m": s.open_m,
                        "leaf_m2": s.leaf_m2,
                        "missed_m2": s.missed_m2,
                    })
                };
                (
                    serde_json::json!({
                        "available": true,
                        "source": source,
                        "stretch_m": [scores.stretch_m.0, scores.stretch_m.1],
                        "run": side(&a),
                        "oracle": side(&o),
                        "leafless_nozzles": scores.leafless().iter().map(|i| i + 1).collect::<Vec<_>>(),
                    }),
                    a.missed(),
                    o.saving(),
                )
            }
            Truth::Unavailable(why) => (serde_json::json!({ "available": false, "note": why }), None, None),
        };
        let config = self.controller.config();
        let outputs: Vec<serde_json::Value> = self
            .outputs
            .iter()
            .map(|o| {
                serde_json::json!({
                    "name": o.name,
                    "role": o.role.as_str(),
                    "episodes": o.episodes,
                    "errors": o.errors,
                    "retries": o.retries,
                    "failing_s": o.failing_s,
                    "failing_at_end": o.failing,
                })
            })
            .collect();
        let mut summary = serde_json::json!({
            "input": self.setup.what,
            "speed_source": self.speed,
            "speed_events": self.speed_events,
            "optical_readings": self.optical_readings,
            "frames_no_speed": counters.no_speed,
            "frames": counters.frames,
            "frames_matched": counters.matched,
            "frames_below_min_speed": counters.below_min_speed,
            "frames_unpaired": counters.no_pair,
            "frames_no_overlap": counters.no_overlap,
            "frames_skipped": counters.bad_frames,
            "fail_safes": counters.fail_safes + self.output_fail_safes,
            "ticks": counters.ticks,
            "late_transitions": self.controller.late_transitions(),
            "nozzles": self.nozzles,
            "threshold_pct": self.threshold_pct,
            "canopy_min_m": self.controller.canopy_band().near_m,
            "canopy_max_m": self.controller.canopy_band().far_m,
            "canopy_auto": self.auto_canopy,
            "canopy_tracked": self.controller.canopy_tracked(),
            "green_mask": self.green_mask,
            "paper_profile": config.sflm == SflmProfile { band_width_px: config.sflm.band_width_px, green: None, ..SflmProfile::paper() },
            "slice": config.slice,
            "proportional": config.proportional.is_some(),
            "fail_safe": config.fail_safe.as_str(),
            "nozzle_offset_m": config.delay.offset_m,
            "realtime": self.args.realtime,
            "interrupted": self.interrupted,
            "error": self.error,
            "latency_us": self.latency_us.map(|(median, p99, max)| serde_json::json!({
                "median": median, "p99": p99, "max": max,
            })),
            "wall_time_s": self.elapsed_s,
            "total_m": stats.total_m(),
            "total_s": stats.total_s(),
            "overall": {
                "saving_by_distance": stats.overall_by_distance(),
                "saving_by_time": stats.overall_by_time(),
                "missed_canopy": missed,
                "oracle_saving": oracle_saving,
            },
            "per_nozzle": per_nozzle,
            "truth": truth,
        });
        // Safety: what stopped the run, every fail-safe episode, and what the records lost.
        let safety = serde_json::json!({
            "stopped_by": self.stopped_by,
            "stalls": counters.stalls,
            "fail_safes_frames_and_speed": counters.fail_safes,
            "fail_safes_outputs": self.output_fail_safes,
            "outputs": outputs,
            "records_lines_lost": self.records_lost,
            "pictures_lost": self.pictures_lost,
            "record_failure": self.record_failure.as_str(),
        });
        if let (Some(map), serde_json::Value::Object(extra)) = (summary.as_object_mut(), safety) {
            map.extend(extra);
        }
        let path = dir.join("summary.json");
        let text = serde_json::to_string_pretty(&summary).context("summary.json")?;
        fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    }
}
