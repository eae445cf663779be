//! `sflm simulate`: writes a synthetic recording (the layout of `docs/RECORDING.md`).
//!
//! The configuration is built in three layers: the preset (`--preset`), then the TOML scene
//! file (`--config`, whose own `preset` key wins over the default), then the flags. The result
//! is validated once; an error names the flag that set the bad value (or the config key when
//! no flag did) and the valid range.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use sflm_sim::{MotionProfile, Orientation, Shutter, SimConfig, SimError, write_recording};

/// The growth stage or the bench.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Preset {
    /// The paper's lab bench: 1.5 m × 7 m wall of leaf patches, magenta backdrop, hand cart.
    Lab,
    /// A few weeks after bud-break: small, sparse leaves, much open wall.
    April,
    /// Shoots half way up the trellis.
    May,
    /// A dense wall of large leaves to the top wire.
    June,
}

impl Preset {
    fn as_str(self) -> &'static str {
        match self {
            Preset::Lab => "lab",
            Preset::April => "april",
            Preset::May => "may",
            Preset::June => "june",
        }
    }
}

/// How the speed varies along the pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SpeedProfile {
    /// Constant speed from the first frame.
    Constant,
    /// From rest: accelerate (`--accel`), cruise, decelerate to rest at the end.
    Ramp,
    /// Cycles of ramp up, go `--go-s`, ramp down, stand still `--stop-s`.
    StopGo,
    /// A hand-pushed cart: uneven speed around the mean (the paper's bench).
    Hand,
}

/// Arguments of `sflm simulate`. A flag given twice takes its last value.
#[derive(Debug, Args)]
#[command(args_override_self = true)]
pub struct SimulateArgs {
    /// Output directory (created; files of the same names are overwritten).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Scene preset [default: june]; a `--config` file's `preset` key wins over it.
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// TOML scene file (keys as in `meta.json → config`; see examples/scene-june.toml).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Seed of the scene layout and the sensor noise.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Speed, m/s (cruise speed of a ramp or stop-go profile, mean speed of a hand-pushed one).
    #[arg(long, allow_negative_numbers = true, value_name = "M/S")]
    pub speed: Option<f64>,
    /// Speed profile (keeps the config's speed unless `--speed` is given).
    #[arg(long, value_enum)]
    pub speed_profile: Option<SpeedProfile>,
    /// Acceleration and deceleration of `ramp` and `stop-go`, m/s².
    #[arg(long, allow_negative_numbers = true, value_name = "M/S2")]
    pub accel: Option<f64>,
    /// Time at speed per stop-go cycle, s.
    #[arg(long, allow_negative_numbers = true, value_name = "S")]
    pub go_s: Option<f64>,
    /// Time standing still per stop-go cycle, s.
    #[arg(long, allow_negative_numbers = true, value_name = "S")]
    pub stop_s: Option<f64>,
    /// Length of the pass, metres.
    #[arg(long, allow_negative_numbers = true, value_name = "M")]
    pub length: Option<f64>,
    /// Frames per second.
    #[arg(long, allow_negative_numbers = true)]
    pub fps: Option<f64>,
    /// Sensor width in landscape, pixels.
    #[arg(long, value_name = "PX")]
    pub width: Option<usize>,
    /// Sensor height in landscape, pixels.
    #[arg(long, value_name = "PX")]
    pub height: Option<usize>,
    /// Focal length, pixels.
    #[arg(long, allow_negative_numbers = true, value_name = "PX", conflicts_with = "hfov_deg")]
    pub focal_px: Option<f64>,
    /// Horizontal field of view of the landscape sensor, degrees.
    #[arg(long, allow_negative_numbers = true, value_name = "DEG")]
    pub hfov_deg: Option<f64>,
    /// Mount the camera in portrait (rotated 90°, as on the paper's bench).
    #[arg(long, conflicts_with = "landscape")]
    pub portrait: bool,
    /// Mount the camera in landscape.
    #[arg(long)]
    pub landscape: bool,
    /// Height of the camera's optical centre above the ground, metres.
    #[arg(long, allow_negative_numbers = true, value_name = "M")]
    pub camera_height: Option<f64>,
    /// Exposure time, seconds.
    #[arg(long, allow_negative_numbers = true, value_name = "S")]
    pub exposure: Option<f64>,
    /// Smear the frames by exposure × speed.
    #[arg(long)]
    pub blur: bool,
    /// Sensor noise, standard deviation in 8-bit grey levels.
    #[arg(long, allow_negative_numbers = true, value_name = "SIGMA")]
    pub noise: Option<f64>,
    /// Vignetting: brightness lost in the corners, 0..1.
    #[arg(long, allow_negative_numbers = true)]
    pub vignetting: Option<f64>,
    /// Distance from the camera to the leaf wall's mid-plane, metres.
    #[arg(long, allow_negative_numbers = true, value_name = "M")]
    pub wall_distance: Option<f64>,
    /// Depth over which leaves spread around the wall's mid-plane, metres.
    #[arg(long, allow_negative_numbers = true, value_name = "M")]
    pub wall_thickness: Option<f64>,
    /// Distance to the next row behind the wall, metres (0 = none; field presets only).
    #[arg(long, allow_negative_numbers = true, value_name = "M")]
    pub row_spacing: Option<f64>,
    /// Wheel-encoder ticks per metre.
    #[arg(long, allow_negative_numbers = true)]
    pub ticks_per_m: Option<f64>,
    /// GPS fixes (RMC + VTG pairs) per second, 1..=10.
    #[arg(long, allow_negative_numbers = true, value_name = "HZ")]
    pub gps_rate: Option<f64>,
    /// Age of a GPS fix when it is sent, seconds.
    #[arg(long, allow_negative_numbers = true, value_name = "S")]
    pub gps_latency: Option<f64>,
    /// GPS position noise, standard deviation per axis, metres.
    #[arg(long, allow_negative_numbers = true, value_name = "M")]
    pub gps_noise: Option<f64>,
    /// GPS speed noise, standard deviation, m/s.
    #[arg(long, allow_negative_numbers = true, value_name = "M/S")]
    pub gps_speed_noise: Option<f64>,
    /// Latitude of the start of the pass, degrees north.
    #[arg(long, allow_negative_numbers = true, value_name = "DEG")]
    pub origin_lat: Option<f64>,
    /// Longitude of the start of the pass, degrees east.
    #[arg(long, allow_negative_numbers = true, value_name = "DEG")]
    pub origin_lon: Option<f64>,
    /// Row heading, degrees clockwise from true north.
    #[arg(long, allow_negative_numbers = true, value_name = "DEG")]
    pub heading: Option<f64>,
    /// IR barrier receivers, spread evenly over the canopy height.
    #[arg(long, value_name = "N")]
    pub ir_receivers: Option<usize>,
    /// IR barrier samples (pulse trains) per second.
    #[arg(long, allow_negative_numbers = true, value_name = "HZ")]
    pub ir_rate: Option<f64>,
    /// The spot an IR reading is drawn as on the wall by `sflm eval`, metres (the beam the
    /// receivers integrate is set by `[sensors.ir]` `source_half_angle_deg` and
    /// `receiver_half_angle_deg`).
    #[arg(long, allow_negative_numbers = true, value_name = "M")]
    pub ir_spot: Option<f64>,
    /// LIDAR revolutions per second.
    #[arg(long, allow_negative_numbers = true, value_name = "HZ")]
    pub lidar_rate: Option<f64>,
    /// LIDAR range noise, standard deviation, metres.
    #[arg(long, allow_negative_numbers = true, value_name = "M")]
    pub lidar_noise: Option<f64>,
    /// RGB-D stereo baseline, metres.
    #[arg(long, allow_negative_numbers = true, value_name = "M")]
    pub rgbd_baseline: Option<f64>,
    /// Do not write the IR barrier, the LIDAR nor the RGB-D depth.
    #[arg(long)]
    pub no_sensors: bool,
    /// Nozzle zones over the canopy height in gt_zones.csv.
    #[arg(long, value_name = "N")]
    pub zones: Option<usize>,
    /// Rolling shutter: sensor line l of n exposed at t + l/n · READOUT_S (seconds; 1/30 is
    /// typical). Without it the shutter is the config's (global in every preset).
    #[arg(long, allow_negative_numbers = true, value_name = "READOUT_S")]
    pub rolling_shutter: Option<f64>,
    /// Vertical bounce of the camera: amplitude in metres @ frequency in Hz (e.g. 0.01@2.5).
    #[arg(long, value_name = "AMP_M@HZ", value_parser = amplitude_at, allow_hyphen_values = true)]
    pub bounce: Option<(f64, f64)>,
    /// Pitch oscillation of the camera: amplitude in degrees @ frequency in Hz (e.g. 0.5@1.5).
    #[arg(long, value_name = "AMP_DEG@HZ", value_parser = amplitude_at, allow_hyphen_values = true)]
    pub pitch: Option<(f64, f64)>,
    /// Per-frame gain jitter: light × exp(SIGMA · N), N seeded per frame (0.05 ≈ ±5 %).
    #[arg(long, allow_negative_numbers = true, value_name = "SIGMA")]
    pub gain_jitter: Option<f64>,
    /// Periodic light flicker: relative amplitude @ frequency in Hz (e.g. 0.1@100 for lamps on
    /// 50 Hz mains), averaged over the exposure.
    #[arg(long, value_name = "AMP@HZ", value_parser = amplitude_at, allow_hyphen_values = true)]
    pub flicker: Option<(f64, f64)>,
}

/// Parses `AMP@HZ` (two numbers); the ranges are checked by `SimConfig::validate`.
fn amplitude_at(text: &str) -> std::result::Result<(f64, f64), String> {
    let (a, f) = text
        .split_once('@')
        .ok_or_else(|| format!("expected AMPLITUDE@HZ, e.g. 0.01@2.5, got {text:?}"))?;
    let number = |s: &str| {
        s.trim()
            .parse::<f64>()
            .map_err(|_| format!("{s:?} is not a number (expected AMPLITUDE@HZ, e.g. 0.01@2.5)"))
    };
    Ok((number(a)?, number(f)?))
}

/// The flag that sets a config key, for error messages.
const FLAGS: &[(&str, &str)] = &[
    ("seed", "--seed"),
    ("length_m", "--length"),
    ("camera.fps", "--fps"),
    ("camera.width_px", "--width"),
    ("camera.height_px", "--height"),
    ("camera.focal_px", "--focal-px"),
    ("camera.hfov_deg", "--hfov-deg"),
    ("camera.height_m", "--camera-height"),
    ("camera.exposure_s", "--exposure"),
    ("camera.noise_sigma", "--noise"),
    ("camera.vignetting", "--vignetting"),
    ("motion.speed_mps", "--speed"),
    ("motion.cruise_mps", "--speed"),
    ("motion.mean_mps", "--speed"),
    ("motion.accel_mps2", "--accel"),
    ("motion.decel_mps2", "--accel"),
    ("motion.go_s", "--go-s"),
    ("motion.stop_s", "--stop-s"),
    ("scene.wall_distance_m", "--wall-distance"),
    ("scene.wall_thickness_m", "--wall-thickness"),
    ("scene.layout.row_spacing_m", "--row-spacing"),
    ("encoder.ticks_per_m", "--ticks-per-m"),
    ("gps.rate_hz", "--gps-rate"),
    ("gps.latency_s", "--gps-latency"),
    ("gps.position_sigma_m", "--gps-noise"),
    ("gps.speed_sigma_mps", "--gps-speed-noise"),
    ("gps.origin_lat_deg", "--origin-lat"),
    ("gps.origin_lon_deg", "--origin-lon"),
    ("gps.heading_deg", "--heading"),
    ("sensors.ir.receivers", "--ir-receivers"),
    ("sensors.ir.rate_hz", "--ir-rate"),
    ("sensors.ir.train_s", "--ir-rate"),
    ("sensors.ir.spot_m", "--ir-spot"),
    ("sensors.lidar.rate_hz", "--lidar-rate"),
    ("sensors.lidar.range_sigma_m", "--lidar-noise"),
    ("sensors.rgbd.baseline_m", "--rgbd-baseline"),
    ("truth.zones", "--zones"),
    ("camera.readout_s", "--rolling-shutter"),
    ("vibration.bounce_m", "--bounce"),
    ("vibration.bounce_hz", "--bounce"),
    ("vibration.pitch_deg", "--pitch"),
    ("vibration.pitch_hz", "--pitch"),
    ("camera.gain_sigma", "--gain-jitter"),
    ("camera.flicker_amplitude", "--flicker"),
    ("camera.flicker_hz", "--flicker"),
];

impl SimulateArgs {
    /// The flag that names config key `key`, if the user gave it.
    fn given_flag(&self, key: &str) -> Option<&'static str> {
        let flag = FLAGS.iter().find(|(k, _)| *k == key)?.1;
        let given = match flag {
            "--seed" => self.seed.is_some(),
            "--length" => self.length.is_some(),
            "--fps" => self.fps.is_some(),
            "--width" => self.width.is_some(),
            "--height" => self.height.is_some(),
            "--focal-px" => self.focal_px.is_some(),
            "--hfov-deg" => self.hfov_deg.is_some(),
            "--camera-height" => self.camera_height.is_some(),
            "--exposure" => self.exposure.is_some(),
            "--noise" => self.noise.is_some(),
            "--vignetting" => self.vignetting.is_some(),
            "--speed" => self.speed.is_some(),
            "--accel" => self.accel.is_some(),
            "--go-s" => self.go_s.is_some(),
            "--stop-s" => self.stop_s.is_some(),
            "--wall-distance" => self.wall_distance.is_some(),
            "--wall-thickness" => self.wall_thickness.is_some(),
            "--row-spacing" => self.row_spacing.is_some(),
            "--ticks-per-m" => self.ticks_per_m.is_some(),
            "--gps-rate" => self.gps_rate.is_some(),
            "--gps-latency" => self.gps_latency.is_some(),
            "--gps-noise" => self.gps_noise.is_some(),
            "--gps-speed-noise" => self.gps_speed_noise.is_some(),
            "--origin-lat" => self.origin_lat.is_some(),
            "--origin-lon" => self.origin_lon.is_some(),
            "--heading" => self.heading.is_some(),
            "--ir-receivers" => self.ir_receivers.is_some(),
            "--ir-rate" => self.ir_rate.is_some(),
            "--ir-spot" => self.ir_spot.is_some(),
            "--lidar-rate" => self.lidar_rate.is_some(),
            "--lidar-noise" => self.lidar_noise.is_some(),
            "--rgbd-baseline" => self.rgbd_baseline.is_some(),
            "--zones" => self.zones.is_some(),
            "--rolling-shutter" => self.rolling_shutter.is_some(),
            "--bounce" => self.bounce.is_some(),
            "--pitch" => self.pitch.is_some(),
            "--gain-jitter" => self.gain_jitter.is_some(),
            "--flicker" => self.flicker.is_some(),
            _ => false,
        };
        given.then_some(flag)
    }

    /// The configuration: preset, then scene file, then flags.
    pub fn config(&self) -> Result<SimConfig> {
        let preset = self.preset.unwrap_or(Preset::June).as_str();
        let mut c = match &self.config {
            Some(path) => {
                let text = sflm_app::config::read_config_text(path, "the scene file")?;
                SimConfig::parse_toml(&text, preset)
                    .with_context(|| format!("invalid scene file {}", path.display()))?
            }
            None => SimConfig::preset(preset)?,
        };
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = self.length {
            c.length_m = v;
        }
        let cam = &mut c.camera;
        if let Some(v) = self.fps {
            cam.fps = v;
        }
        if let Some(v) = self.width {
            cam.width_px = v;
        }
        if let Some(v) = self.height {
            cam.height_px = v;
        }
        if let Some(v) = self.focal_px {
            cam.focal_px = Some(v);
        }
        if let Some(v) = self.hfov_deg {
            cam.hfov_deg = v;
            cam.focal_px = None;
        }
        if self.portrait {
            cam.orientation = Orientation::Portrait;
        }
        if self.landscape {
            cam.orientation = Orientation::Landscape;
        }
        if let Some(v) = self.camera_height {
            cam.height_m = v;
        }
        if let Some(v) = self.exposure {
            cam.exposure_s = v;
        }
        if self.blur {
            cam.motion_blur = true;
        }
        if let Some(v) = self.noise {
            cam.noise_sigma = v;
        }
        if let Some(v) = self.vignetting {
            cam.vignetting = v;
        }
        if let Some(v) = self.rolling_shutter {
            cam.shutter = Shutter::Rolling;
            cam.readout_s = v;
        }
        if let Some(v) = self.gain_jitter {
            cam.gain_sigma = v;
        }
        if let Some((a, hz)) = self.flicker {
            cam.flicker_amplitude = a;
            cam.flicker_hz = hz;
        }
        if let Some((a, hz)) = self.bounce {
            c.vibration.bounce_m = a;
            c.vibration.bounce_hz = hz;
        }
        if let Some((a, hz)) = self.pitch {
            c.vibration.pitch_deg = a;
            c.vibration.pitch_hz = hz;
        }
        if let Some(v) = self.wall_distance {
            c.scene.wall_distance_m = v;
        }
        if let Some(v) = self.wall_thickness {
            c.scene.wall_thickness_m = v;
        }
        if let Some(v) = self.row_spacing {
            match &mut c.scene.layout {
                sflm_sim::Layout::Field(f) => f.row_spacing_m = v,
                sflm_sim::Layout::Lab(_) => {
                    bail!("--row-spacing applies to the field presets (april, may, june), not lab")
                }
            }
        }
        if let Some(v) = self.ticks_per_m {
            c.encoder.ticks_per_m = v;
        }
        let gps = &mut c.gps;
        for (flag, field) in [
            (self.gps_rate, &mut gps.rate_hz),
            (self.gps_latency, &mut gps.latency_s),
            (self.gps_noise, &mut gps.position_sigma_m),
            (self.gps_speed_noise, &mut gps.speed_sigma_mps),
            (self.origin_lat, &mut gps.origin_lat_deg),
            (self.origin_lon, &mut gps.origin_lon_deg),
            (self.heading, &mut gps.heading_deg),
        ] {
            if let Some(v) = flag {
                *field = v;
            }
        }
        let sensors = &mut c.sensors;
        if let Some(n) = self.ir_receivers {
            sensors.ir.receivers = n;
            sensors.ir.heights_m.clear();
        }
        for (flag, field) in [
            (self.ir_rate, &mut sensors.ir.rate_hz),
            (self.ir_spot, &mut sensors.ir.spot_m),
            (self.lidar_rate, &mut sensors.lidar.rate_hz),
            (self.lidar_noise, &mut sensors.lidar.range_sigma_m),
            (self.rgbd_baseline, &mut sensors.rgbd.baseline_m),
        ] {
            if let Some(v) = flag {
                *field = v;
            }
        }
        if self.no_sensors {
            sensors.ir.enabled = false;
            sensors.lidar.enabled = false;
            sensors.rgbd.enabled = false;
        }
        if let Some(n) = self.zones {
            c.truth.zones = n;
        }
        c.motion = self.motion(&c.motion);
        c.validate().map_err(|e| self.explain(e))?;
        Ok(c)
    }

    /// The motion profile from `--speed-profile`, `--speed` and the ramp flags over `base`.
    fn motion(&self, base: &MotionProfile) -> MotionProfile {
        let base_speed = match *base {
            MotionProfile::Constant { speed_mps } => speed_mps,
            MotionProfile::Trapezoid { cruise_mps, .. } => cruise_mps,
            MotionProfile::StopAndGo { speed_mps, .. } => speed_mps,
            MotionProfile::HandPushed { mean_mps, .. } => mean_mps,
        };
        let base_accel = match *base {
            MotionProfile::Trapezoid { accel_mps2, .. } | MotionProfile::StopAndGo { accel_mps2, .. } => accel_mps2,
            _ => 0.5,
        };
        let (base_go, base_stop) = match *base {
            MotionProfile::StopAndGo { go_s, stop_s, .. } => (go_s, stop_s),
            _ => (4.0, 1.5),
        };
        let (variation, period_s) = match *base {
            MotionProfile::HandPushed {
                variation, period_s, ..
            } => (variation, period_s),
            _ => (0.35, 2.5),
        };
        let v = self.speed.unwrap_or(base_speed);
        let accel = self.accel.unwrap_or(base_accel);
        let profile = self.speed_profile.unwrap_or(match base {
            MotionProfile::Constant { .. } => SpeedProfile::Constant,
            MotionProfile::Trapezoid { .. } => SpeedProfile::Ramp,
            MotionProfile::StopAndGo { .. } => SpeedProfile::StopGo,
            MotionProfile::HandPushed { .. } => SpeedProfile::Hand,
        });
        match profile {
            SpeedProfile::Constant => MotionProfile::Constant { speed_mps: v },
            SpeedProfile::Ramp => MotionProfile::Trapezoid {
                cruise_mps: v,
                accel_mps2: accel,
                decel_mps2: self.accel.unwrap_or(match *base {
                    MotionProfile::Trapezoid { decel_mps2, .. } => decel_mps2,
                    _ => base_accel,
                }),
            },
            SpeedProfile::StopGo => MotionProfile::StopAndGo {
                speed_mps: v,
                accel_mps2: accel,
                go_s: self.go_s.unwrap_or(base_go),
                stop_s: self.stop_s.unwrap_or(base_stop),
            },
            SpeedProfile::Hand => MotionProfile::HandPushed {
                mean_mps: v,
                variation,
                period_s,
            },
        }
    }

    /// A validation error, naming the flag when the user set the value with one.
    fn explain(&self, e: SimError) -> anyhow::Error {
        match &e {
            SimError::Parameter(sflm_core::OutOfRange { name, value, min, max }) => match self.given_flag(name) {
                Some(flag) => anyhow::anyhow!(
                    "invalid {flag} {} (expected {}; config key {name})",
                    num(*value),
                    sflm_core::range_text(*min, *max)
                ),
                None => anyhow::anyhow!("{e} (set in the preset or the scene file)"),
            },
            _ => anyhow::Error::new(e),
        }
    }
}

/// A bound for a message: six significant digits, no trailing zeros (`0.1`, not
/// `0.10000000000000037`).
fn num(x: f64) -> String {
    if !x.is_finite() || x == 0.0 {
        return format!("{x}");
    }
    let digits = (5 - x.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let s = format!("{x:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Runs `sflm simulate`.
pub fn run(args: &SimulateArgs) -> Result<()> {
    // The preset, the scene file and the flags, checked: what is wrong there is refused (exit 2).
    let config = args.config().map_err(crate::refused)?;
    let t0 = Instant::now();
    let bar = if std::io::stderr().is_terminal() {
        ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr())
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} simulating [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let summary = write_recording(&config, &args.out, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })
    .with_context(|| format!("cannot write the recording to {}", args.out.display()))?;
    bar.finish_and_clear();
    println!(
        "wrote {} frames, {:.2} m in {:.2} s of travel, leaf cover {:.1} %, to {} ({:.1} s)",
        summary.frames,
        summary.travelled_m,
        summary.duration_s,
        100.0 * summary.mean_leaf_fraction,
        args.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
