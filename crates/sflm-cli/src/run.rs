//! `sflm run`: the sprayer controller — frames and speed in, nozzle commands out, savings report.
//!
//! With no `--input` (or `--input sim`) it runs the built-in default: a simulated `june` pass of
//! 20 m at a constant 2 m/s, 15 fps, rendered in memory. `--input DIR` plays a recording
//! directory (the simulator's format, speed from its `trajectory.csv`). Every parameter can
//! also come from `--config sprayer.toml` (flags win). It prints a live line of nozzle states
//! when standard error is a terminal, warnings for skipped frames and the fail-safe, and at the
//! end each nozzle's and the whole boom's product savings against continuous spraying.
//!
//! Nothing recorded is lost: the nozzle log and the events log are flushed at least every
//! second, and Ctrl-C, a truncated stream or a source error still write them and the report.

use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use sflm_control::{
    ConstantSpeed, Controller, ControllerConfig, FailSafe, FrameSource, Mount, Proportional, RowSpan, SourceError,
    SpeedSource, Step, StepKind, TrajectoryPoint, TrajectorySpeed, ZoneLayout, Zones,
};
use sflm_core::{CanopyThreshold, Direction, GreenMask, Intrinsics};
use sflm_eval::Recording;
use sflm_sim::{Frame, MotionProfile, Renderer, Scene, SimConfig, image_direction};

use crate::sources::{RecordingFrames, Rotated, SimFrames, Stoppable};
use crate::sprayer::{CanopyBand, Rotation, SprayerFile, parse_canopy};

/// Arguments of `sflm run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// What to play: `sim` (the default: a simulated `june` pass, 20 m at 2 m/s, 15 fps,
    /// rendered in memory) or a recording directory (`sflm simulate --out DIR`).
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
    /// Canopy distance band, `MIN..MAX` metres from the camera (default: the recording's or the
    /// scene's).
    #[arg(long, value_parser = parse_canopy, value_name = "MIN..MAX")]
    pub canopy: Option<CanopyBand>,
    /// AND the canopy map with a green mask (excess green `2G − R − B >= 20` on at least half of
    /// each cell, paper §4.1).
    #[arg(long)]
    pub green_mask: bool,
    /// Proportional mode for PWM valves: an open nozzle's duty follows its leaf percentage
    /// (0 at 0 %, 1 from 60 %, or `[proportional]` in the config).
    #[arg(long)]
    pub proportional: bool,
    /// Constant speed, m/s (0 ..= 10), instead of the recording's or the simulation's.
    #[arg(long, allow_negative_numbers = true, value_parser = parse_speed, value_name = "M/S")]
    pub speed: Option<f64>,
    /// Frames per second (0.1 ..= 1000): of the simulated pass, or of footage.
    #[arg(long, value_parser = parse_fps)]
    pub fps: Option<f64>,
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
    /// Write `summary.json` (per-nozzle and overall savings, counters, latency) and
    /// `events.log` into this directory.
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

fn parse_bad_frames(s: &str) -> Result<u32, String> {
    match s.trim().parse::<u32>() {
        Ok(n) if n <= 1000 => Ok(n),
        _ => Err(format!("invalid bad-frame count {s:?} (expected 0 ..= 1000)")),
    }
}

/// What the controller needs to know of the input, besides the frames.
struct Setup {
    what: String,
    frames: Box<dyn FrameSource>,
    speed: Box<dyn SpeedSource>,
    intrinsics: Intrinsics,
    direction: Direction,
    canopy: Option<(f64, f64)>,
    mount: Option<Mount>,
    /// Canopy height range the nozzles cover, metres; `None`: the whole image height.
    heights_m: Option<(f64, f64)>,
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
    let points: Vec<TrajectoryPoint> = trajectory
        .iter()
        .map(|s| TrajectoryPoint {
            t_s: s.t_s,
            x_m: s.x_m,
            speed_mps: s.speed_mps,
        })
        .collect();
    let canopy = scene.canopy_band_m();
    Ok(Setup {
        what: format!(
            "simulated june pass, {} m at {speed_mps} m/s, {} fps",
            config.length_m, config.camera.fps
        ),
        speed: Box::new(TrajectorySpeed::new(points)?),
        frames: Box::new(SimFrames {
            renderer: Renderer::new(intrinsics, config.camera.height_m),
            scene,
            trajectory,
            frame: Frame::default(),
            next: 0,
        }),
        direction: image_direction(&intrinsics),
        intrinsics,
        canopy: Some(canopy.unwrap_or((config.scene.wall_distance_m * 0.8, config.scene.wall_distance_m * 1.2))),
        mount: Some(Mount {
            camera_height_m: config.camera.height_m,
            wall_distance_m: config.scene.wall_distance_m,
        }),
        heights_m: Some(config.canopy_heights_m()),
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
    let speed = TrajectorySpeed::new(points).context("the recording's trajectory.csv")?;
    Ok(Setup {
        what: format!("recording {} ({} frames)", dir.display(), rec.frames()),
        speed: Box::new(speed),
        intrinsics,
        direction: meta.scene.direction,
        canopy: Some((meta.scene.canopy_min_m, meta.scene.canopy_max_m)),
        mount: Some(Mount {
            camera_height_m: c.position_m[1],
            wall_distance_m: meta.scene.wall_distance_m,
        }),
        heights_m: meta.truth.as_ref().map(|t| (t.canopy_bottom_m, t.canopy_top_m)),
        frames: Box::new(RecordingFrames {
            rec,
            next: 0,
            rgb: Vec::new(),
        }),
    })
}

/// Everything resolved from the flags, the config file and the input.
struct Settings {
    nozzles: usize,
    threshold_pct: f64,
    canopy: CanopyBand,
    green_mask: bool,
}

/// Set by the Ctrl-C handler: the source ends, the loop returns, everything is written.
static STOP: AtomicBool = AtomicBool::new(false);

fn install_ctrl_c() {
    // A second Ctrl-C while the logs are written exits at once.
    let _ = ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
    });
}

/// The nozzle log, the events log and the live line, flushed at least every second.
struct Outputs {
    nozzles: usize,
    csv: Option<(PathBuf, BufWriter<File>)>,
    events: Option<(PathBuf, BufWriter<File>)>,
    live: bool,
    last_flush: Instant,
    last_live: Instant,
    last_row: Vec<f32>,
    line: String,
    /// Processing time of each frame, from its arrival to its nozzle commands, µs.
    latencies_us: Vec<f32>,
}

impl Outputs {
    fn create(path: &Path) -> Result<BufWriter<File>> {
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        Ok(BufWriter::new(file))
    }

    fn new(args: &RunArgs, nozzles: usize, live: bool) -> Result<Self> {
        let csv = match &args.nozzles_out {
            Some(path) => {
                let mut w = Self::create(path)?;
                let mut header = String::from("t_s,frame,odometer_m,speed_mps");
                for n in 1..=nozzles {
                    let _ = write!(header, ",n{n}");
                }
                writeln!(w, "{header}").with_context(|| format!("writing {}", path.display()))?;
                Some((path.clone(), w))
            }
            None => None,
        };
        let events = match &args.report {
            Some(dir) => {
                fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
                let path = dir.join("events.log");
                Some((path.clone(), Self::create(&path)?))
            }
            None => None,
        };
        Ok(Self {
            nozzles,
            csv,
            events,
            live,
            last_flush: Instant::now(),
            last_live: Instant::now() - Duration::from_secs(1),
            last_row: vec![f32::NAN; nozzles],
            line: String::new(),
            latencies_us: Vec::with_capacity(1 << 14),
        })
    }

    /// A warning: standard error and the events log.
    fn event(&mut self, t_s: f64, text: &str) -> std::io::Result<()> {
        if self.live {
            eprintln!();
        }
        eprintln!("warning: {text}");
        if let Some((_, w)) = self.events.as_mut() {
            writeln!(w, "t={t_s:.3}s {text}")?;
        }
        Ok(())
    }

    fn step(&mut self, step: &Step<'_>) -> std::io::Result<()> {
        match step.kind {
            StepKind::Skipped => {
                let reason = step.reason.unwrap_or("unusable frame");
                self.event(step.t_s, &format!("frame {} skipped: {reason}", step.index))?;
            }
            StepKind::Frame | StepKind::Tick => {}
        }
        if step.fail_safe_changed {
            let text = match step.fail_safe {
                Some(action) => format!(
                    "fail-safe engaged after too many unusable frames in a row (frame {}): every nozzle {}",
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
        let changed = step.states.iter().zip(&self.last_row).any(|(a, b)| a != b);
        if step.kind != StepKind::Tick || changed {
            if let Some((_, w)) = self.csv.as_mut() {
                self.line.clear();
                let _ = write!(
                    self.line,
                    "{:.6},{},{:.6},{:.6}",
                    step.t_s, step.index, step.odometer_m, step.speed_mps
                );
                for &s in step.states {
                    let _ = write!(self.line, ",{s}");
                }
                writeln!(w, "{}", self.line)?;
            }
            self.last_row.copy_from_slice(step.states);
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
            for &s in step.states.iter().rev() {
                self.line.push(match s {
                    s if s >= 1.0 => '█',
                    s if s > 0.0 => '▒',
                    _ => '·',
                });
            }
            eprint!("{}", self.line);
        }
        if self.last_flush.elapsed() >= Duration::from_secs(1) {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.last_flush = Instant::now();
        if let Some((_, w)) = self.csv.as_mut() {
            w.flush()?;
        }
        if let Some((_, w)) = self.events.as_mut() {
            w.flush()?;
        }
        Ok(())
    }

    /// Flushes and closes both logs, naming the file that failed.
    fn finish(&mut self) -> Result<()> {
        if self.live {
            eprintln!();
            self.live = false;
        }
        for (path, w) in self.csv.iter_mut().chain(self.events.iter_mut()) {
            w.flush().with_context(|| format!("writing {}", path.display()))?;
        }
        let _ = self.nozzles;
        Ok(())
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

/// Runs `sflm run`; `Ok(true)` when Ctrl-C stopped it (everything was still written).
pub fn run(args: &RunArgs) -> Result<bool> {
    let started = Instant::now();
    let file = match &args.config {
        Some(path) => SprayerFile::load(path)?,
        None => SprayerFile::default(),
    };
    let speed_flag = args.speed.or(file.speed.speed_mps);
    let fps = args.fps.or(file.camera.fps);
    let input = args.input.as_deref().unwrap_or("sim");
    let mut setup = match input {
        "sim" => simulated(speed_flag, fps)?,
        path => {
            let dir = Path::new(path);
            if dir.join("meta.json").is_file() {
                recording(dir)?
            } else if dir.is_dir() {
                bail!(
                    "--input {path}: the directory holds no meta.json, so it is not a recording (`sflm simulate --out DIR`)"
                );
            } else {
                bail!("--input {path}: no such recording directory (expected sim or a recording directory)");
            }
        }
    };
    if let (Some(v), true) = (speed_flag, input != "sim") {
        setup.speed = Box::new(ConstantSpeed::new(v, 0.0).context("--speed")?);
    }
    if let Some(rotation) = file.camera.portrait.as_deref() {
        let rotation: Rotation = rotation.parse().map_err(anyhow::Error::msg)?;
        let frames = std::mem::replace(&mut setup.frames, Box::new(Empty));
        setup.frames = Box::new(Rotated {
            inner: frames,
            rotation,
            rgb: Vec::new(),
        });
        setup.intrinsics = setup.intrinsics.to_portrait();
    }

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
                None => bail!("no canopy band: give --canopy MIN..MAX (metres) or row.canopy in --config"),
            },
        },
        green_mask: args.green_mask || file.matcher.green_mask.unwrap_or(false),
    };
    let canopy_m = match settings.canopy {
        CanopyBand::Fixed(a, b) => (a, b),
        CanopyBand::Auto => bail!("--canopy auto is not available in this build"),
    };
    let canopy = CanopyThreshold::new(canopy_m.0, canopy_m.1)
        .with_context(|| format!("invalid canopy band {}..{} m (--canopy)", canopy_m.0, canopy_m.1))?;
    let nozzles = settings.nozzles;
    let zones = zones(&setup, &file, nozzles)?;
    let mut config = ControllerConfig::new(setup.intrinsics, setup.direction, canopy, zones);
    let d = &file.decision;
    config.decision.on_pct = settings.threshold_pct;
    config.decision.off_pct = (settings.threshold_pct - d.hysteresis_pct.unwrap_or(5.0)).max(0.0);
    config.decision.min_on_m = d.min_on_m.unwrap_or(config.decision.min_on_m);
    config.decision.min_off_m = d.min_off_m.unwrap_or(config.decision.min_off_m);
    config.decision.margin_before_m = d.margin_before_m.unwrap_or(config.decision.margin_before_m);
    config.decision.margin_after_m = d.margin_after_m.unwrap_or(config.decision.margin_after_m);
    let n = &file.nozzles;
    config.delay.offset_m = args.nozzle_offset.or(n.offset_m).unwrap_or(config.delay.offset_m);
    config.delay.open_latency_s = n.open_latency_s.unwrap_or(config.delay.open_latency_s);
    config.delay.close_latency_s = n.close_latency_s.unwrap_or(config.delay.close_latency_s);
    config.sflm.green = settings.green_mask.then(GreenMask::default);
    if let Some(w) = file.matcher.band_width_px {
        config.sflm.band_width_px = w;
    }
    let s = &file.safety;
    config.min_speed_mps = s.min_speed_mps.unwrap_or(config.min_speed_mps);
    config.max_bad_frames = args
        .max_bad_frames
        .or(s.max_bad_frames)
        .unwrap_or(config.max_bad_frames);
    config.fail_safe = match (args.fail_safe, s.fail_safe.as_deref()) {
        (Some(f), _) => f,
        (None, Some(f)) => f.parse().map_err(anyhow::Error::msg)?,
        (None, None) => config.fail_safe,
    };
    config.tick_s = s.tick_s.unwrap_or(config.tick_s);
    let p = &file.proportional;
    if args.proportional || p.enabled.unwrap_or(false) {
        let (zero, full) = (p.zero_pct.unwrap_or(0.0), p.full_pct.unwrap_or(60.0));
        config.proportional = Some(
            Proportional::new(zero, full)
                .with_context(|| format!("proportional.zero_pct = {zero}, full_pct = {full}"))?,
        );
    }
    let mut controller = Controller::new(config).context("controller configuration")?;

    install_ctrl_c();
    let live = std::io::stderr().is_terminal() && !args.quiet;
    let mut out = Outputs::new(args, nozzles, live)?;
    let mut sink_error: Option<std::io::Error> = None;
    // Arrival of the frame being processed: after the pacer, so realtime sleeps are excluded.
    let arrived = std::cell::Cell::new(Instant::now());
    let clock = Instant::now();
    let mut first_t: Option<f64> = None;
    let realtime = args.realtime;
    let mut pace = |t_s: f64| {
        if realtime {
            let t0 = *first_t.get_or_insert(t_s);
            let due = clock + Duration::from_secs_f64((t_s - t0).max(0.0));
            while !STOP.load(Ordering::Relaxed) {
                let now = Instant::now();
                if now >= due {
                    break;
                }
                std::thread::sleep((due - now).min(Duration::from_millis(50)));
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
            return Err("writing the nozzle log failed".into());
        }
        Ok(())
    };
    let mut frames = Stoppable {
        inner: setup.frames.as_mut(),
        stop: &STOP,
    };
    let result = controller.run_paced(&mut frames, setup.speed.as_mut(), &mut pace, &mut on_step);
    let interrupted = STOP.load(Ordering::SeqCst);
    out.finish()?;
    if let Some(e) = sink_error {
        return Err(e).context("writing the nozzle log");
    }
    // A source error still leaves the logs and the report written, then reports the error.
    let elapsed_s = started.elapsed().as_secs_f64();
    let latency = percentiles(&mut out.latencies_us);
    let report = Report {
        args,
        setup: &setup,
        controller: &controller,
        nozzles,
        threshold_pct: settings.threshold_pct,
        canopy_m,
        green_mask: settings.green_mask,
        elapsed_s,
        latency_us: latency,
        interrupted,
        error: result.as_ref().err().map(|e| DisplayChain(e).to_string()),
    };
    if !args.quiet {
        print!("{}", report.text());
    }
    if let Some(dir) = &args.report {
        report.write(dir)?;
    }
    result.context("running the controller")?;
    if interrupted {
        eprintln!("interrupted: stopped cleanly, logs and report written");
    }
    Ok(interrupted)
}

/// A `LoopError` with its sources, for the report.
struct DisplayChain<'a>(&'a sflm_control::LoopError);

impl std::fmt::Display for DisplayChain<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut e: Option<&dyn std::error::Error> = Some(self.0);
        let mut first = true;
        while let Some(err) = e {
            if !first {
                f.write_str(": ")?;
            }
            write!(f, "{err}")?;
            first = false;
            e = err.source();
        }
        Ok(())
    }
}

/// A source with no frames (a placeholder while wrapping).
struct Empty;

impl FrameSource for Empty {
    fn next_frame(&mut self) -> Result<Option<sflm_control::FrameRef<'_>>, SourceError> {
        Ok(None)
    }
}

/// The nozzle zones: explicit rows from the config, else from the camera geometry, else the
/// image height split evenly.
fn zones(setup: &Setup, file: &SprayerFile, nozzles: usize) -> Result<Zones> {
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
    let mount = match (file.camera.height_m, file.row.wall_distance_m, setup.mount) {
        (Some(camera_height_m), Some(wall_distance_m), _) => Some(Mount {
            camera_height_m,
            wall_distance_m,
        }),
        (c, w, Some(m)) => Some(Mount {
            camera_height_m: c.unwrap_or(m.camera_height_m),
            wall_distance_m: w.unwrap_or(m.wall_distance_m),
        }),
        _ => None,
    };
    let heights = match (file.row.canopy_bottom_m, file.row.canopy_top_m, setup.heights_m) {
        (Some(b), Some(t), _) => Some((b, t)),
        (b, t, Some((sb, st))) => Some((b.unwrap_or(sb), t.unwrap_or(st))),
        _ => None,
    };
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

/// The end of a run: the table and `summary.json`.
struct Report<'a> {
    args: &'a RunArgs,
    setup: &'a Setup,
    controller: &'a Controller,
    nozzles: usize,
    threshold_pct: f64,
    canopy_m: (f64, f64),
    green_mask: bool,
    elapsed_s: f64,
    latency_us: Option<(f32, f32, f32)>,
    interrupted: bool,
    error: Option<String>,
}

impl Report<'_> {
    fn text(&self) -> String {
        let stats = self.controller.stats();
        let counters = self.controller.counters();
        let mut out = String::new();
        let _ = writeln!(out, "sflm run: {}", self.setup.what);
        let _ = writeln!(
            out,
            "{} frames ({} matched, {} below the minimum speed, {} unpaired, {} too fast for the overlap, {} skipped), \
             {:.2} m in {:.2} s, {} nozzles, threshold {} %, canopy {:.2}..{:.2} m; {:.2} s wall time",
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
            self.canopy_m.0,
            self.canopy_m.1,
            self.elapsed_s
        );
        if counters.fail_safes > 0 {
            let _ = writeln!(out, "the fail-safe engaged {} times", counters.fail_safes);
        }
        if let Some((median, p99, _)) = self.latency_us {
            let _ = writeln!(
                out,
                "latency from frame arrival to nozzle commands: median {median:.0} µs, p99 {p99:.0} µs"
            );
        }
        let _ = writeln!(out, "nozzle   open_m   open_s   saving_by_distance   saving_by_time");
        for (i, n) in stats.nozzles().iter().enumerate().rev() {
            let _ = writeln!(
                out,
                "{:>6} {:8.2} {:8.2} {:>18.1} % {:>14.1} %",
                i + 1,
                n.open_m,
                n.open_s,
                100.0 * stats.saving_by_distance(i),
                100.0 * stats.saving_by_time(i)
            );
        }
        let _ = writeln!(
            out,
            "overall saving against continuous spraying: {:.1} % by distance, {:.1} % by time",
            100.0 * stats.overall_by_distance(),
            100.0 * stats.overall_by_time()
        );
        out
    }

    fn write(&self, dir: &Path) -> Result<()> {
        fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let stats = self.controller.stats();
        let counters = self.controller.counters();
        let per_nozzle: Vec<serde_json::Value> = stats
            .nozzles()
            .iter()
            .enumerate()
            .map(|(i, n)| {
                serde_json::json!({
                    "nozzle": i + 1,
                    "open_m": n.open_m,
                    "open_s": n.open_s,
                    "saving_by_distance": stats.saving_by_distance(i),
                    "saving_by_time": stats.saving_by_time(i),
                })
            })
            .collect();
        let config = self.controller.config();
        let summary = serde_json::json!({
            "input": self.setup.what,
            "frames": counters.frames,
            "frames_matched": counters.matched,
            "frames_below_min_speed": counters.below_min_speed,
            "frames_unpaired": counters.no_pair,
            "frames_no_overlap": counters.no_overlap,
            "frames_skipped": counters.bad_frames,
            "fail_safes": counters.fail_safes,
            "ticks": counters.ticks,
            "late_transitions": self.controller.late_transitions(),
            "nozzles": self.nozzles,
            "threshold_pct": self.threshold_pct,
            "canopy_min_m": self.canopy_m.0,
            "canopy_max_m": self.canopy_m.1,
            "green_mask": self.green_mask,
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
            },
            "per_nozzle": per_nozzle,
        });
        let path = dir.join("summary.json");
        let text = serde_json::to_string_pretty(&summary).context("summary.json")?;
        fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    }
}
