//! `sflm run`: the sprayer controller — frames and speed in, nozzle commands out, savings report.
//!
//! With no `--input` it runs the built-in default: a simulated `june` pass of 20 m at a constant
//! 2 m/s, 15 fps, rendered in memory. With `--input DIR` it plays a recording directory (the
//! simulator's format), the speed from its `trajectory.csv` (or `--speed`). It prints a live line
//! of nozzle states when standard error is a terminal, and at the end each nozzle's and the whole
//! boom's product savings against continuous spraying, by distance and by time.

use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use sflm_control::{
    ConstantSpeed, Controller, ControllerConfig, FrameRef, FrameSource, Mount, RowSpan, SourceError, SpeedSource, Step,
    TrajectoryPoint, TrajectorySpeed, ZoneLayout, Zones,
};
use sflm_core::{CanopyThreshold, Direction, GreenMask, Intrinsics};
use sflm_eval::Recording;
use sflm_sim::{Frame, MotionProfile, Renderer, Scene, SimConfig, TrajectorySample, image_direction};

/// Arguments of `sflm run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Recording directory to play (`sflm simulate --out DIR`); without it, a simulated `june`
    /// pass (20 m at 2 m/s, 15 fps) rendered in memory.
    #[arg(long, value_name = "DIR")]
    pub input: Option<PathBuf>,
    /// Number of nozzles, equally spaced over the canopy's height (1 ..= 64).
    #[arg(long, default_value_t = 10, value_parser = parse_nozzles)]
    pub nozzles: usize,
    /// A closed nozzle opens when its zone's leaf percentage exceeds this (0 ..= 100); it closes
    /// 5 points below (hysteresis).
    #[arg(long, default_value_t = 15.0, value_parser = parse_threshold, value_name = "PCT")]
    pub threshold: f64,
    /// Canopy distance band, metres from the camera (default: the recording's or the scene's).
    #[arg(long, value_parser = parse_canopy, value_name = "MIN..MAX")]
    pub canopy: Option<(f64, f64)>,
    /// AND the canopy map with a green mask (excess green `2G − R − B >= 20` on at least half of
    /// each cell, paper §4.1).
    #[arg(long)]
    pub green_mask: bool,
    /// Constant speed, m/s (0 ..= 10), instead of the recording's or the simulation's.
    #[arg(long, allow_negative_numbers = true, value_parser = parse_speed, value_name = "M/S")]
    pub speed: Option<f64>,
    /// Write the nozzle log: CSV `t_s,frame,odometer_m,speed_mps,n1,…,nN`, states as applied.
    #[arg(long, value_name = "FILE")]
    pub nozzles_out: Option<PathBuf>,
    /// Write `summary.json` (per-nozzle and overall savings) into this directory.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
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

fn parse_threshold(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (0.0..=100.0).contains(&v) => Ok(v),
        _ => Err(format!("invalid threshold {s:?} (expected a percentage, 0 ..= 100)")),
    }
}

fn parse_speed(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (0.0..=10.0).contains(&v) => Ok(v),
        _ => Err(format!("invalid speed {s:?} (expected 0 ..= 10 m/s)")),
    }
}

/// `MIN..MAX` metres, `0 < MIN < MAX <= 100`.
fn parse_canopy(s: &str) -> Result<(f64, f64), String> {
    let bad = || format!("invalid canopy band {s:?} (expected MIN..MAX metres, 0 < MIN < MAX <= 100, e.g. 0.8..1.6)");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let (a, b): (f64, f64) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if !(a.is_finite() && b.is_finite() && a > 0.0 && a < b && b <= 100.0) {
        return Err(bad());
    }
    Ok((a, b))
}

/// The simulated pass: frames rendered in memory along a trajectory.
struct SimFrames {
    scene: Scene,
    renderer: Renderer,
    trajectory: Vec<TrajectorySample>,
    frame: Frame,
    next: usize,
}

impl std::fmt::Debug for SimFrames {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimFrames")
            .field("next", &self.next)
            .finish_non_exhaustive()
    }
}

impl FrameSource for SimFrames {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        let Some(sample) = self.trajectory.get(self.next) else {
            return Ok(None);
        };
        self.renderer.render(&self.scene, sample.x_m, &mut self.frame);
        self.next += 1;
        Ok(Some(FrameRef {
            index: (self.next - 1) as u64,
            t_s: sample.t_s,
            rgb: &self.frame.rgb,
            width_px: self.frame.width,
            height_px: self.frame.height,
        }))
    }
}

/// A recording's frames, decoded one at a time.
#[derive(Debug)]
struct RecordingFrames {
    rec: Recording,
    next: usize,
    rgb: Vec<u8>,
}

impl FrameSource for RecordingFrames {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        if self.next >= self.rec.frames() {
            return Ok(None);
        }
        let k = self.next;
        self.next += 1;
        let img = self.rec.frame(k)?;
        let t_s = self
            .rec
            .trajectory()
            .get(k)
            .map_or(k as f64 / self.rec.meta().camera.fps, |p| p.t_s);
        self.rgb = img.into_raw();
        Ok(Some(FrameRef {
            index: k as u64,
            t_s,
            rgb: &self.rgb,
            width_px: self.rec.meta().camera.width_px,
            height_px: self.rec.meta().camera.height_px,
        }))
    }
}

/// What the controller needs to know of the input, besides the frames.
struct Setup {
    what: String,
    frames: Box<dyn FrameSource>,
    speed: Box<dyn SpeedSource>,
    intrinsics: Intrinsics,
    direction: Direction,
    canopy_m: (f64, f64),
    mount: Mount,
    /// Canopy height range the nozzles cover, metres; `None`: the whole image height.
    heights_m: Option<(f64, f64)>,
}

/// The built-in default: `june`, 20 m at 2 m/s, 15 fps.
fn simulated(args: &RunArgs) -> Result<Setup> {
    let mut config = SimConfig::preset("june").context("the june preset")?;
    config.length_m = 20.0;
    config.camera.fps = 15.0;
    let speed_mps = args.speed.unwrap_or(2.0);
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
    let canopy_m = scene
        .canopy_band_m()
        .unwrap_or((config.scene.wall_distance_m * 0.8, config.scene.wall_distance_m * 1.2));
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
        canopy_m,
        mount: Mount {
            camera_height_m: config.camera.height_m,
            wall_distance_m: config.scene.wall_distance_m,
        },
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
        canopy_m: (meta.scene.canopy_min_m, meta.scene.canopy_max_m),
        mount: Mount {
            camera_height_m: c.position_m[1],
            wall_distance_m: meta.scene.wall_distance_m,
        },
        heights_m: meta.truth.as_ref().map(|t| (t.canopy_bottom_m, t.canopy_top_m)),
        frames: Box::new(RecordingFrames {
            rec,
            next: 0,
            rgb: Vec::new(),
        }),
    })
}

/// Runs `sflm run`.
pub fn run(args: &RunArgs) -> Result<()> {
    let started = Instant::now();
    let mut setup = match &args.input {
        Some(dir) => recording(dir)?,
        None => simulated(args)?,
    };
    if let (Some(v), Some(_)) = (args.speed, &args.input) {
        setup.speed = Box::new(ConstantSpeed::new(v, 0.0).context("--speed")?);
    }
    let canopy_m = args.canopy.unwrap_or(setup.canopy_m);
    let canopy = CanopyThreshold::new(canopy_m.0, canopy_m.1)
        .with_context(|| format!("invalid canopy band {}..{} m (--canopy)", canopy_m.0, canopy_m.1))?;
    let zones = match setup.heights_m {
        Some((bottom_m, top_m)) => Zones::from_geometry(
            &setup.intrinsics,
            &setup.mount,
            &ZoneLayout {
                nozzles: args.nozzles,
                bottom_m,
                top_m,
            },
        ),
        None => {
            let h = setup.intrinsics.height_px as f64;
            let step = h / args.nozzles as f64;
            let spans: Vec<RowSpan> = (0..args.nozzles)
                .map(|i| RowSpan {
                    top_px: h - (i + 1) as f64 * step,
                    bottom_px: h - i as f64 * step,
                })
                .collect();
            Zones::from_rows(&spans, setup.intrinsics.height_px)
        }
    }
    .context("nozzle zones (--nozzles)")?;
    let mut config = ControllerConfig::new(setup.intrinsics, setup.direction, canopy, zones);
    config.decision.on_pct = args.threshold;
    config.decision.off_pct = (args.threshold - 5.0).max(0.0);
    config.sflm.green = args.green_mask.then(GreenMask::default);
    let nozzles = args.nozzles;
    let mut controller = Controller::new(config).context("controller configuration")?;

    let mut csv = match &args.nozzles_out {
        Some(path) => {
            let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
            let mut w = BufWriter::new(file);
            let mut header = String::from("t_s,frame,odometer_m,speed_mps");
            for n in 1..=nozzles {
                let _ = write!(header, ",n{n}");
            }
            writeln!(w, "{header}").with_context(|| format!("writing {}", path.display()))?;
            Some(w)
        }
        None => None,
    };
    let live = std::io::stderr().is_terminal();
    let mut line = String::new();
    let mut on_step = |step: &Step<'_>| -> Result<(), SourceError> {
        if let Some(w) = csv.as_mut() {
            line.clear();
            let _ = write!(
                line,
                "{:.6},{},{:.6},{:.6}",
                step.t_s, step.index, step.odometer_m, step.speed_mps
            );
            for &s in step.states {
                let _ = write!(line, ",{s}");
            }
            writeln!(w, "{line}")?;
        }
        if live {
            line.clear();
            let _ = write!(
                line,
                "\rframe {:5}  {:6.2} m  {:4.2} m/s  ",
                step.index, step.odometer_m, step.speed_mps
            );
            // Nozzle N (the highest) first, as on the boom.
            for &s in step.states.iter().rev() {
                line.push(if s > 0.0 { '█' } else { '·' });
            }
            eprint!("{line}");
        }
        Ok(())
    };
    let result = controller.run(setup.frames.as_mut(), setup.speed.as_mut(), &mut on_step);
    if live {
        eprintln!();
    }
    if let Some(mut w) = csv.take() {
        w.flush().context("writing the nozzle log")?;
    }
    result.context("running the controller")?;
    let elapsed_s = started.elapsed().as_secs_f64();

    let stats = controller.stats();
    let counters = controller.counters();
    let mut out = String::new();
    let _ = writeln!(out, "sflm run: {}", setup.what);
    let _ = writeln!(
        out,
        "{} frames ({} matched, {} below the minimum speed, {} unpaired, {} too fast for the overlap), \
         {:.2} m in {:.2} s, {nozzles} nozzles, threshold {} %, canopy {:.2}..{:.2} m; {:.2} s wall time",
        counters.frames,
        counters.matched,
        counters.below_min_speed,
        counters.no_pair,
        counters.no_overlap,
        stats.total_m(),
        stats.total_s(),
        args.threshold,
        canopy_m.0,
        canopy_m.1,
        elapsed_s
    );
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
    print!("{out}");

    if let Some(dir) = &args.report {
        fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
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
        let summary = serde_json::json!({
            "input": setup.what,
            "frames": counters.frames,
            "frames_matched": counters.matched,
            "frames_below_min_speed": counters.below_min_speed,
            "frames_unpaired": counters.no_pair,
            "frames_no_overlap": counters.no_overlap,
            "late_transitions": controller.late_transitions(),
            "nozzles": nozzles,
            "threshold_pct": args.threshold,
            "canopy_min_m": canopy_m.0,
            "canopy_max_m": canopy_m.1,
            "green_mask": args.green_mask,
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
    }
    Ok(())
}
