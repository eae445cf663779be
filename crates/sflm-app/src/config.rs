//! A run's configuration, resolved: the flags ([`RunArgs`]) over the `--config` file
//! ([`SprayerFile`]) over the defaults, each value checked once, into one typed [`RunConfig`].
//! What only the input knows (its camera, its canopy band, where the camera is mounted) is
//! merged in once the input is open ([`crate::setup`]).
//!
//! This is the project's version of ripgrep's `lowargs → hiargs`: nothing after this module
//! looks at a flag or a key again.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use sflm_control::{DecisionConfig, FailSafe, Proportional};
use sflm_core::{Direction, SflmProfile};
use sflm_io::switch::{SwitchUri, parse_switch_uri};
use sflm_io::{OutputUri, parse_output_uri};

use crate::flags::RunArgs;
use crate::records::RecordFailure;
use crate::speed::{SpeedUri, parse_speed_source};
use crate::sprayer::{CanopyBand, Rotation, SprayerFile, parse_canopy};
use crate::{Context, Result, bail};

/// How long a live input may deliver no frame before the frame fail-safe engages, seconds: 0.5 s
/// is 7 frames at 15 fps and 1 m of row at 2 m/s — longer than any hiccup of a working camera,
/// shorter than a valve board's own silence timeout would leave GPIO valves (which have none).
pub const DEFAULT_FRAME_TIMEOUT_S: f64 = 0.5;

/// The matcher's profile (`--paper`, `matcher.profile`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Profile {
    /// The default: frame B aligned on A, the background's shifts, the canopy per pixel.
    Standard,
    /// The same sizes with sub-pixel shifts and both confidence tests, the cells alone.
    Full,
    /// The paper's §3.5: integer shifts, every cell kept.
    Paper,
}

impl Profile {
    /// Its name, as `matcher.profile` spells it.
    pub fn name(self) -> &'static str {
        match self {
            Profile::Standard => "standard",
            Profile::Full => "full",
            Profile::Paper => "paper",
        }
    }

    /// The core's profile it names.
    pub fn sflm(self) -> SflmProfile {
        match self {
            Profile::Standard => SflmProfile::standard(),
            Profile::Full => SflmProfile::full(),
            Profile::Paper => SflmProfile::paper(),
        }
    }
}

/// Everything a run needs to know that the flags and the config file say, resolved and
/// checked. Options left `None` fall back on what the input says, then on the controller's
/// defaults ([`sflm_control::ControllerConfig::new`]).
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// `--input`: `sim`, a recording or image directory, a `.y4m` file, `-`, or `v4l2:…`.
    pub input: String,
    /// Files are played at their frame rate.
    pub realtime: bool,
    /// No live line, no end table.
    pub quiet: bool,
    /// Frame rate of the simulated pass or of footage.
    pub fps: Option<f64>,
    /// Focal length of footage, pixels.
    pub focal_px: Option<f64>,
    /// Field of view of footage, degrees.
    pub hfov_deg: Option<f64>,
    /// How the scene moves across the image.
    pub direction: Option<Direction>,
    /// The camera lies on its side.
    pub rotation: Option<Rotation>,
    /// Height of the camera above the ground, metres.
    pub camera_height_m: Option<f64>,
    /// Distance from the camera to the canopy wall, metres.
    pub wall_distance_m: Option<f64>,
    /// The canopy's distance band; `None`: the input's.
    pub canopy: Option<CanopyBand>,
    /// Bottom of the sprayed height, metres above the ground.
    pub canopy_bottom_m: Option<f64>,
    /// Top of the sprayed height, metres above the ground.
    pub canopy_top_m: Option<f64>,
    /// Number of nozzles.
    pub nozzles: usize,
    /// Explicit image rows per nozzle, `[top_px, bottom_px]` from nozzle 1.
    pub rows: Option<Vec<[f64; 2]>>,
    /// Open above this leaf percentage.
    pub threshold_pct: f64,
    /// Close this many points below the threshold.
    pub hysteresis_pct: f64,
    /// Shortest open interval, metres of wall.
    pub min_on_m: Option<f64>,
    /// Shortest closed gap, metres of wall.
    pub min_off_m: Option<f64>,
    /// Open this far before the canopy, metres.
    pub margin_before_m: Option<f64>,
    /// Close this far after the canopy, metres.
    pub margin_after_m: Option<f64>,
    /// Camera-to-nozzle distance, metres.
    pub nozzle_offset_m: Option<f64>,
    /// Valve opening latency, seconds.
    pub open_latency_s: Option<f64>,
    /// Valve closing latency, seconds.
    pub close_latency_s: Option<f64>,
    /// Decide each stretch of wall on the cell column that looks at it (false: on the whole
    /// band).
    pub slice: bool,
    /// PWM valves: duty from the leaf percentage.
    pub proportional: Option<Proportional>,
    /// The matcher's profile.
    pub profile: Profile,
    /// AND the canopy with an excess-green mask.
    pub green_mask: bool,
    /// The per-pixel vegetation index (off: depth alone).
    pub colour: bool,
    /// Width of the matched band, pixels; `None`: the profile's.
    pub band_width_px: Option<usize>,
    /// The simulated pass's speed (`--speed`), m/s.
    pub speed_mps: Option<f64>,
    /// Speed sources: `--speed-source`s, then the config's, with `--speed V` first as
    /// `const:V` for any input but the simulated pass. Empty: the input's trajectory.
    pub speed_sources: Vec<SpeedUri>,
    /// A GPS silent this long drops out of the fusion, seconds.
    pub gps_timeout_s: f64,
    /// The fusion's acceleration bound, m/s² (`speed.max_accel_mps2`).
    pub max_accel_mps2: f64,
    /// Below this speed every nozzle closes, m/s.
    pub min_speed_mps: Option<f64>,
    /// More unusable frames in a row than this engage the fail-safe.
    pub max_bad_frames: Option<u32>,
    /// What the nozzles do after too many unusable frames.
    pub fail_safe: Option<FailSafe>,
    /// What the nozzles do while no speed is usable.
    pub no_speed_fail_safe: Option<FailSafe>,
    /// What the other outputs do while one fails.
    pub output_fail_safe: FailSafe,
    /// Valve tick between frames, seconds (0: none).
    pub tick_s: Option<f64>,
    /// A live input silent this long engages the frame fail-safe, seconds.
    pub frame_timeout_s: f64,
    /// What the run does when a record cannot be written.
    pub record_failure: RecordFailure,
    /// Valve outputs.
    pub outputs: Vec<OutputUri>,
    /// The nozzle log.
    pub nozzles_out: Option<PathBuf>,
    /// Per-frame canopy masks.
    pub mask_out: Option<PathBuf>,
    /// Overlays: a directory of PNGs or a `.y4m` file.
    pub overlay: Option<PathBuf>,
    /// The report directory.
    pub report: Option<PathBuf>,
    /// The as-applied map.
    pub applied: Option<PathBuf>,
    /// The report went into a dated directory under the one asked for (`report` is that one).
    pub dated_report: bool,
    /// The work switch.
    pub work_switch: Option<SwitchUri>,
    /// Where the live monitor listens (`--monitor`, the `monitor` key).
    pub monitor: Option<std::net::SocketAddr>,
}

/// The name of a dated report directory for a run started at `at`: its UTC time to the
/// second, RFC 3339 with `-` for `:` (a colon is no character of a FAT file name, the USB
/// sticks records are carried on): `2026-12-25T13-05-00Z`.
pub fn dated_name(at: SystemTime) -> String {
    humantime::format_rfc3339_seconds(at).to_string().replace(':', "-")
}

/// The dated report directory under `base` for a run started at `at`: [`dated_name`], with
/// `-2`, `-3`… when one of that name is already there (two runs in one second: a service
/// restarted at once).
pub fn dated_dir(base: &Path, at: SystemTime) -> PathBuf {
    let name = dated_name(at);
    let mut dir = base.join(&name);
    let mut n = 1;
    while dir.exists() && n < 1000 {
        n += 1;
        dir = base.join(format!("{name}-{n}"));
    }
    dir
}

/// A setting from its flag, else from its config key (checked at load: a parse error here names
/// the key all the same), else `None`.
fn flag_or_key<T: std::str::FromStr>(flag: Option<T>, key: Option<&str>, name: &str) -> Result<Option<T>>
where
    T::Err: std::fmt::Display,
{
    match (flag, key) {
        (Some(v), _) => Ok(Some(v)),
        (None, Some(k)) => k.parse().map(Some).map_err(|e| crate::err!("{name}: {e}")),
        (None, None) => Ok(None),
    }
}

/// The hysteresis in points, by the one rule `sflm eval spray` follows too
/// ([`DecisionConfig::with_threshold`]): the config's, which must leave the closing point above
/// 0 % (else an open nozzle never closes), or by default 5 points, at most half the threshold.
fn hysteresis_pct(threshold_pct: f64, hysteresis_pct: Option<f64>) -> Result<f64> {
    match DecisionConfig::with_threshold(threshold_pct, hysteresis_pct) {
        Ok(d) => Ok(d.on_pct - d.off_pct),
        Err(_) => bail!(
            "invalid decision.hysteresis_pct = {} with a threshold of {threshold_pct} %: a nozzle would close only below {} %, so an open nozzle would never close (expected 0 <= hysteresis_pct < the threshold)",
            hysteresis_pct.unwrap_or_default(),
            threshold_pct - hysteresis_pct.unwrap_or_default()
        ),
    }
}

pub use crate::sprayer::{MAX_CONFIG_BYTES, read_config_text};

impl RunConfig {
    /// Resolves the flags against the `--config` file they name (read and checked here); every
    /// error is a refusal ([`crate::Exit::Refused`]).
    pub fn resolve(args: &RunArgs) -> Result<Self> {
        let file = match &args.config {
            Some(path) => SprayerFile::load(path),
            None => Ok(SprayerFile::default()),
        };
        file.and_then(|file| Self::from_parts(args, &file))
            .map_err(crate::Error::refused)
    }

    /// Resolves the flags against an already loaded sprayer file, for a run starting now.
    pub fn from_parts(args: &RunArgs, file: &SprayerFile) -> Result<Self> {
        Self::from_parts_at(args, file, SystemTime::now())
    }

    /// Resolves the flags against an already loaded sprayer file, for a run starting at `now`
    /// (the name of a dated report directory).
    ///
    /// A flag overrides its key; a list flag (`--output`, `--speed-source`) given replaces the
    /// file's list. A relative path of `[records]` (but `report`) is taken inside the report
    /// directory, the dated one with `records.dated`; a flag's path as it is given.
    pub fn from_parts_at(args: &RunArgs, file: &SprayerFile, now: SystemTime) -> Result<Self> {
        let input = args
            .input
            .clone()
            .or_else(|| file.input.source.clone())
            .unwrap_or_else(|| "sim".to_string());
        let speed_mps = args.speed.or(file.speed.speed_mps);
        // Speed: the --speed-source list (else the config's), `--speed V` as `const:V` (for the
        // simulated pass it is the pass's own speed), else the input's trajectory.
        let mut speed_sources = args.speed_sources.clone();
        if speed_sources.is_empty() {
            for s in file.speed.sources.iter().flatten() {
                speed_sources.push(parse_speed_source(s).map_err(|e| crate::err!("speed.sources in --config: {e}"))?);
            }
        }
        let mut outputs = args.outputs.clone();
        if outputs.is_empty() {
            for s in file.outputs.valves.iter().flatten() {
                outputs.push(parse_output_uri(s).map_err(|e| crate::err!("outputs.valves in --config: {e}"))?);
            }
        }
        let work_switch = match (&args.work_switch, &file.work_switch.uri) {
            (Some(w), _) => Some(w.clone()),
            (None, Some(uri)) => {
                Some(parse_switch_uri(uri).map_err(|e| crate::err!("work_switch.uri in --config: {e}"))?)
            }
            (None, None) => None,
        };
        let r = &file.records;
        let dated_report = args.dated_report || r.dated.unwrap_or(false);
        let report = match (args.report.clone().or_else(|| r.report.clone()), dated_report) {
            (Some(base), true) => Some(dated_dir(&base, now)),
            (report, false) => report,
            (None, true) => bail!("--dated-report needs a report directory (--report DIR or records.report)"),
        };
        // A record of the file: inside the report directory when relative.
        let inside = |path: &Option<PathBuf>| {
            path.as_ref().map(|p| match (&report, p.is_relative()) {
                (Some(dir), true) => dir.join(p),
                _ => p.clone(),
            })
        };
        if let (Some(v), false) = (speed_mps, input == "sim") {
            speed_sources.insert(0, SpeedUri::Const(v));
        }
        let canopy_file = match file.row.canopy.as_deref() {
            Some(s) => Some(parse_canopy(s).map_err(crate::Error::msg)?),
            None => None,
        };
        let threshold_pct = args.threshold.or(file.decision.threshold_pct).unwrap_or(15.0);
        let profile = if args.paper {
            Profile::Paper
        } else {
            match file.matcher.profile.as_deref() {
                None | Some("standard") => Profile::Standard,
                Some("full") => Profile::Full,
                Some("paper") => Profile::Paper,
                Some(other) => bail!("invalid matcher.profile = {other:?} (expected standard, full or paper)"),
            }
        };
        let p = &file.proportional;
        let proportional = if args.proportional || p.enabled.unwrap_or(false) {
            let (zero, full) = (p.zero_pct.unwrap_or(0.0), p.full_pct.unwrap_or(60.0));
            Some(
                Proportional::new(zero, full)
                    .with_context(|| format!("proportional.zero_pct = {zero}, full_pct = {full}"))?,
            )
        } else {
            None
        };
        let s = &file.safety;
        Ok(Self {
            realtime: args.realtime || file.input.realtime.unwrap_or(false),
            quiet: args.quiet || r.quiet.unwrap_or(false),
            fps: args.fps.or(file.camera.fps),
            focal_px: args.focal_px.or(file.camera.focal_px),
            hfov_deg: args.hfov_deg.or(file.camera.hfov_deg),
            direction: flag_or_key(args.direction, file.camera.direction.as_deref(), "camera.direction")?,
            rotation: flag_or_key(args.portrait, file.camera.portrait.as_deref(), "camera.portrait")?,
            camera_height_m: args.camera_height.or(file.camera.height_m),
            wall_distance_m: args.wall_distance.or(file.row.wall_distance_m),
            canopy: args.canopy.or(canopy_file),
            canopy_bottom_m: file.row.canopy_bottom_m,
            canopy_top_m: file.row.canopy_top_m,
            nozzles: args.nozzles.or(file.nozzles.count).unwrap_or(10),
            rows: file.nozzles.rows.clone(),
            threshold_pct,
            hysteresis_pct: hysteresis_pct(threshold_pct, file.decision.hysteresis_pct)?,
            min_on_m: file.decision.min_on_m,
            min_off_m: file.decision.min_off_m,
            margin_before_m: file.decision.margin_before_m,
            margin_after_m: file.decision.margin_after_m,
            nozzle_offset_m: args.nozzle_offset.or(file.nozzles.offset_m),
            open_latency_s: file.nozzles.open_latency_s,
            close_latency_s: file.nozzles.close_latency_s,
            slice: !args.whole_band && file.decision.slice.unwrap_or(true),
            proportional,
            profile,
            green_mask: args.green_mask || file.matcher.green_mask.unwrap_or(false),
            colour: !args.no_colour && file.matcher.colour.unwrap_or(true),
            band_width_px: file.matcher.band_width_px,
            speed_mps,
            speed_sources,
            gps_timeout_s: args
                .gps_timeout
                .or(file.speed.gps_timeout_s)
                .unwrap_or(sflm_control::fusion::DEFAULT_GPS_TIMEOUT_S),
            max_accel_mps2: file
                .speed
                .max_accel_mps2
                .unwrap_or(sflm_control::fusion::DEFAULT_MAX_ACCEL_MPS2),
            min_speed_mps: s.min_speed_mps,
            max_bad_frames: args.max_bad_frames.or(s.max_bad_frames),
            fail_safe: flag_or_key(args.fail_safe, s.fail_safe.as_deref(), "safety.fail_safe")?,
            no_speed_fail_safe: flag_or_key(
                args.no_speed_fail_safe,
                s.no_speed_fail_safe.as_deref(),
                "safety.no_speed_fail_safe",
            )?,
            output_fail_safe: flag_or_key(
                args.output_fail_safe,
                s.output_fail_safe.as_deref(),
                "safety.output_fail_safe",
            )?
            .unwrap_or(FailSafe::Closed),
            tick_s: s.tick_s,
            frame_timeout_s: args
                .frame_timeout
                .or(s.frame_timeout_s)
                .unwrap_or(DEFAULT_FRAME_TIMEOUT_S),
            record_failure: flag_or_key(
                args.record_failure,
                s.record_failure.as_deref(),
                "safety.record_failure",
            )?
            .unwrap_or_default(),
            outputs,
            nozzles_out: args.nozzles_out.clone().or_else(|| inside(&r.nozzle_log)),
            mask_out: args.mask_out.clone().or_else(|| inside(&r.masks)),
            overlay: args.overlay.clone().or_else(|| inside(&r.overlay)),
            applied: args.applied.clone().or_else(|| inside(&r.applied)),
            report,
            dated_report,
            work_switch,
            monitor: match (args.monitor, file.monitor.as_deref()) {
                (Some(m), _) => Some(m),
                (None, Some(m)) => Some(crate::sprayer::parse_monitor(m)?),
                (None, None) => None,
            },
            input,
        })
    }

    /// True for an input that delivers frames at its own pace: a camera, standard input, or
    /// files played with `--realtime`.
    pub fn live_input(&self) -> bool {
        self.input.starts_with("v4l2:") || self.input == "-" || self.realtime
    }
}

#[cfg(test)]
mod tests {
    use std::time::{Duration, UNIX_EPOCH};

    use super::*;

    fn file(text: &str) -> SprayerFile {
        SprayerFile::parse(text, Path::new("sprayer.toml")).unwrap()
    }

    /// 2026-12-25T13:05:00Z.
    fn christmas() -> SystemTime {
        UNIX_EPOCH + Duration::from_secs(1_798_203_900)
    }

    #[test]
    fn the_file_alone_names_a_field_pass_and_flags_override_it() {
        let f = file(
            "[input]\nsource = \"y4m/pass.y4m\"\nrealtime = true\n\
             [outputs]\nvalves = [\"udp:127.0.0.1:8888\", \"terminal\"]\n\
             [speed]\nsources = [\"const:1.5\"]\n\
             [work_switch]\nuri = \"udp:0.0.0.0:7001\"\n\
             [records]\nreport = \"/var/lib/sflm/runs\"\nnozzle_log = \"nozzles.csv\"\napplied = \"/tmp/a.geojson\"\nquiet = true\n",
        );
        let c = RunConfig::from_parts(&RunArgs::default(), &f).unwrap();
        assert_eq!((c.input.as_str(), c.realtime, c.quiet), ("y4m/pass.y4m", true, true));
        assert_eq!(c.outputs.len(), 2);
        assert_eq!(c.speed_sources, vec![SpeedUri::Const(1.5)]);
        assert_eq!(c.work_switch.as_ref().unwrap().to_string(), "udp:0.0.0.0:7001");
        // A relative record inside the report directory, an absolute one where it says.
        assert_eq!(
            c.nozzles_out.as_deref(),
            Some(Path::new("/var/lib/sflm/runs/nozzles.csv"))
        );
        assert_eq!(c.applied.as_deref(), Some(Path::new("/tmp/a.geojson")));
        // Flags override: a list flag replaces the file's list.
        let args = RunArgs {
            input: Some("sim".into()),
            outputs: vec![parse_output_uri("csv:out.csv").unwrap()],
            speed_sources: vec![SpeedUri::Const(2.0)],
            work_switch: Some(parse_switch_uri("udp:127.0.0.1:7002").unwrap()),
            nozzles_out: Some("here.csv".into()),
            ..RunArgs::default()
        };
        let c = RunConfig::from_parts(&args, &f).unwrap();
        assert_eq!(c.input, "sim");
        assert_eq!(c.outputs.len(), 1);
        assert_eq!(c.speed_sources, vec![SpeedUri::Const(2.0)]);
        assert_eq!(c.work_switch.as_ref().unwrap().to_string(), "udp:127.0.0.1:7002");
        assert_eq!(c.nozzles_out.as_deref(), Some(Path::new("here.csv")));
    }

    #[test]
    fn a_dated_report_is_a_new_directory_named_by_the_start_in_utc() {
        let base = tempfile::tempdir().unwrap();
        let text = format!(
            "[records]\nreport = {:?}\ndated = true\nnozzle_log = \"nozzles.csv\"\n",
            base.path().display().to_string()
        );
        let c = RunConfig::from_parts_at(&RunArgs::default(), &file(&text), christmas()).unwrap();
        let dir = base.path().join("2026-12-25T13-05-00Z");
        assert_eq!(c.report.as_deref(), Some(dir.as_path()));
        assert!(c.dated_report);
        assert_eq!(c.nozzles_out, Some(dir.join("nozzles.csv")));
        // Taken already (a run in the same second): the next free name.
        std::fs::create_dir(&dir).unwrap();
        let c = RunConfig::from_parts_at(&RunArgs::default(), &file(&text), christmas()).unwrap();
        assert_eq!(c.report, Some(base.path().join("2026-12-25T13-05-00Z-2")));
        // --dated-report without any report directory is refused.
        let args = RunArgs {
            dated_report: true,
            ..RunArgs::default()
        };
        let e = RunConfig::from_parts(&args, &SprayerFile::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("--dated-report needs a report directory"), "{e}");
    }
}
