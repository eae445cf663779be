//! The sprayer configuration file (`sflm run --config sprayer.toml`): every parameter of the
//! run in one documented TOML file, `examples/sprayer.toml`. Flags override the file; the file
//! overrides the defaults (and what a recording's `meta.json` says).
//!
//! Unknown sections and keys are refused (a typo must not fall back to a default silently), and
//! every value is checked against its range (the numeric ones against [`crate::settings`], the
//! table the flags use too); errors name the file, the key, the value and the valid range.

use std::io::Read;
use std::path::{Path, PathBuf};

use crate::settings;
use crate::{Context, Result, bail};
use serde::Deserialize;
use sflm_control::FailSafe;
use sflm_core::Direction;

/// The whole file; every key is optional.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SprayerFile {
    /// `monitor = "127.0.0.1:8080"` (before the first section): serve the live monitor there.
    pub monitor: Option<String>,
    /// `[camera]`.
    #[serde(default)]
    pub camera: CameraSection,
    /// `[row]`.
    #[serde(default)]
    pub row: RowSection,
    /// `[nozzles]`.
    #[serde(default)]
    pub nozzles: NozzleSection,
    /// `[decision]`.
    #[serde(default)]
    pub decision: DecisionSection,
    /// `[proportional]`.
    #[serde(default)]
    pub proportional: ProportionalSection,
    /// `[matcher]`.
    #[serde(default)]
    pub matcher: MatcherSection,
    /// `[safety]`.
    #[serde(default)]
    pub safety: SafetySection,
    /// `[speed]`.
    #[serde(default)]
    pub speed: SpeedSection,
    /// `[input]`.
    #[serde(default)]
    pub input: InputSection,
    /// `[outputs]`.
    #[serde(default)]
    pub outputs: OutputsSection,
    /// `[records]`.
    #[serde(default)]
    pub records: RecordsSection,
    /// `[work_switch]`.
    #[serde(default)]
    pub work_switch: WorkSwitchSection,
}

/// `[input]`: where the frames come from.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputSection {
    /// What `--input` takes: `sim`, a directory, a `.y4m` file, `-`, `v4l2:…`.
    pub source: Option<String>,
    /// Play files at their frame rate (`--realtime`).
    pub realtime: Option<bool>,
}

/// `[outputs]`: where the nozzle states go.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputsSection {
    /// Output URIs (`--output`): valve boards, GPIO lines, logs.
    pub valves: Option<Vec<String>>,
}

/// `[records]`: what a run writes. A relative path other than `report`'s is taken inside the
/// run's report directory (the dated one with `dated`), or, without a report, in the working
/// directory.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordsSection {
    /// The report directory (`--report`).
    pub report: Option<PathBuf>,
    /// Each run's report in a new directory under `report` named by its UTC start
    /// (`--dated-report`).
    pub dated: Option<bool>,
    /// The nozzle log (`--nozzles-out`).
    pub nozzle_log: Option<PathBuf>,
    /// The as-applied map (`--applied`).
    pub applied: Option<PathBuf>,
    /// Per-frame canopy masks (`--mask-out`).
    pub masks: Option<PathBuf>,
    /// Overlays (`--overlay`).
    pub overlay: Option<PathBuf>,
    /// No live line, no end table (`--quiet`).
    pub quiet: Option<bool>,
}

/// `[work_switch]`: the tractor's spray switch.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkSwitchSection {
    /// Its URI (`--work-switch`).
    pub uri: Option<String>,
}

/// `[camera]`: the camera and how it is mounted.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSection {
    /// Frames per second.
    pub fps: Option<f64>,
    /// Focal length, pixels of the sensor.
    pub focal_px: Option<f64>,
    /// Horizontal field of view of the sensor, degrees (instead of `focal_px`).
    pub hfov_deg: Option<f64>,
    /// `leftward` or `rightward`: how the scene moves across the image driving forwards.
    pub direction: Option<String>,
    /// `cw` or `ccw`: the camera lies on its side; frames are turned a quarter turn this way.
    pub portrait: Option<String>,
    /// Height of the camera above the ground, metres.
    pub height_m: Option<f64>,
}

/// `[row]`: the row being sprayed.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RowSection {
    /// Distance from the camera to the canopy wall, metres (maps nozzle heights to rows).
    pub wall_distance_m: Option<f64>,
    /// `"MIN..MAX"` metres from the camera, or `"auto"`.
    pub canopy: Option<String>,
    /// Bottom of the sprayed height, metres above the ground.
    pub canopy_bottom_m: Option<f64>,
    /// Top of the sprayed height, metres above the ground.
    pub canopy_top_m: Option<f64>,
}

/// `[nozzles]`: the boom.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NozzleSection {
    /// Number of nozzles.
    pub count: Option<usize>,
    /// Distance from the camera's line of sight back to the nozzles, metres.
    pub offset_m: Option<f64>,
    /// Valve opening latency, seconds.
    pub open_latency_s: Option<f64>,
    /// Valve closing latency, seconds.
    pub close_latency_s: Option<f64>,
    /// Explicit image rows per nozzle, `[[top_px, bottom_px], …]` from nozzle 1 (the lowest).
    pub rows: Option<Vec<[f64; 2]>>,
}

/// `[decision]`: when a nozzle opens.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecisionSection {
    /// Open above this leaf percentage.
    pub threshold_pct: Option<f64>,
    /// Close this many points below the threshold.
    pub hysteresis_pct: Option<f64>,
    /// Shortest open interval, metres of wall.
    pub min_on_m: Option<f64>,
    /// Shortest closed gap, metres of wall.
    pub min_off_m: Option<f64>,
    /// Open this far before the canopy, metres.
    pub margin_before_m: Option<f64>,
    /// Close this far after the canopy, metres.
    pub margin_after_m: Option<f64>,
    /// Decide each stretch of wall on the cell column that looks at it (false: on the whole
    /// band).
    pub slice: Option<bool>,
}

/// `[proportional]`: PWM valves.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProportionalSection {
    /// Duty from the leaf fraction instead of on/off.
    pub enabled: Option<bool>,
    /// Leaf percentage giving duty 0.
    pub zero_pct: Option<f64>,
    /// Leaf percentage giving duty 1.
    pub full_pct: Option<f64>,
}

/// `[matcher]`: the depth engine.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MatcherSection {
    /// Width of the centred band, pixels.
    pub band_width_px: Option<usize>,
    /// AND the canopy map with an excess-green mask.
    pub green_mask: Option<bool>,
    /// Tell leaves from wood by the per-pixel vegetation index (default true).
    pub colour: Option<bool>,
    /// `standard` (the default), `full` or `paper`.
    pub profile: Option<String>,
}

/// `[safety]`: what happens when things go wrong.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetySection {
    /// Below this speed every nozzle closes, m/s.
    pub min_speed_mps: Option<f64>,
    /// More unusable frames in a row than this engage the fail-safe.
    pub max_bad_frames: Option<u32>,
    /// `closed`, `open` or `hold`: after too many unusable frames.
    pub fail_safe: Option<String>,
    /// `closed`, `open` or `hold`: while no speed is usable.
    pub no_speed_fail_safe: Option<String>,
    /// `closed`, `open` or `hold`: what the other outputs do while one fails to write.
    pub output_fail_safe: Option<String>,
    /// Valve tick interval between frames, seconds (0: none).
    pub tick_s: Option<f64>,
    /// A live input silent this long engages the frame fail-safe, seconds.
    pub frame_timeout_s: Option<f64>,
    /// `continue` or `stop`: when a record cannot be written.
    pub record_failure: Option<String>,
}

/// `[speed]`.
#[derive(Debug, Default, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedSection {
    /// A constant speed, m/s.
    pub speed_mps: Option<f64>,
    /// Speed source URIs (`--speed-source`), fused when several.
    pub sources: Option<Vec<String>>,
    /// A GPS silent this long drops out of the fusion, seconds.
    pub gps_timeout_s: Option<f64>,
    /// The fusion's acceleration bound, m/s².
    pub max_accel_mps2: Option<f64>,
}

/// Portrait mounting: which way the frames are turned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rotation {
    /// A quarter turn clockwise.
    Cw,
    /// A quarter turn counter-clockwise.
    Ccw,
}

impl std::str::FromStr for Rotation {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "cw" => Ok(Rotation::Cw),
            "ccw" => Ok(Rotation::Ccw),
            _ => Err(format!("invalid portrait rotation {s:?} (expected cw or ccw)")),
        }
    }
}

/// The `monitor` key: `ADDR:PORT`, an IP address and a port (`127.0.0.1:8080`, `[::1]:8080`).
pub fn parse_monitor(s: &str) -> Result<std::net::SocketAddr> {
    s.trim().parse().map_err(|_| {
        crate::err!("invalid monitor = {s:?} (expected ADDR:PORT, an IP address and a port, e.g. 127.0.0.1:8080)")
    })
}

/// The canopy band: fixed, or found from the shifts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CanopyBand {
    /// `MIN..MAX` metres from the camera.
    Fixed(f64, f64),
    /// Found from the distribution of shifts and tracked.
    Auto,
}

/// `MIN..MAX` metres (`0 < MIN < MAX <= 100`) or `auto`.
pub fn parse_canopy(s: &str) -> Result<CanopyBand, String> {
    if s.trim() == "auto" {
        return Ok(CanopyBand::Auto);
    }
    let bad =
        || format!("invalid canopy band {s:?} (expected auto or MIN..MAX metres, 0 < MIN < MAX <= 100, e.g. 0.8..1.6)");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let (a, b): (f64, f64) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if !(a.is_finite() && b.is_finite() && a > 0.0 && a < b && b <= 100.0) {
        return Err(bad());
    }
    Ok(CanopyBand::Fixed(a, b))
}

impl SprayerFile {
    /// Reads, parses and checks `path`.
    pub fn load(path: &Path) -> Result<Self> {
        let text = read_config_text(path, "the config")?;
        Self::parse(&text, path)
    }

    /// Parses and checks `text`, read from `path` (for messages).
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let file: SprayerFile = toml::from_str(text)
            .map_err(|e| crate::err!("invalid config {}: {}", path.display(), e.to_string().trim()))?;
        file.validate(path)?;
        Ok(file)
    }

    /// Checks every value against its range.
    pub fn validate(&self, p: &Path) -> Result<()> {
        if let Some(m) = &self.monitor {
            parse_monitor(m).map_err(|e| crate::err!("{e} in {}", p.display()))?;
        }
        let c = &self.camera;
        settings::FPS.check(p, c.fps)?;
        settings::FOCAL_PX.check(p, c.focal_px)?;
        settings::HFOV_DEG.check(p, c.hfov_deg)?;
        if c.focal_px.is_some() && c.hfov_deg.is_some() {
            bail!("{}: give camera.focal_px or camera.hfov_deg, not both", p.display());
        }
        if let Some(d) = &c.direction {
            d.parse::<Direction>().map_err(|_| {
                crate::err!(
                    "invalid camera.direction = {d:?} in {} (expected leftward or rightward)",
                    p.display()
                )
            })?;
        }
        if let Some(r) = &c.portrait {
            r.parse::<Rotation>().map_err(|_| {
                crate::err!(
                    "invalid camera.portrait = {r:?} in {} (expected cw or ccw)",
                    p.display()
                )
            })?;
        }
        settings::CAMERA_HEIGHT_M.check(p, c.height_m)?;
        let r = &self.row;
        settings::WALL_DISTANCE_M.check(p, r.wall_distance_m)?;
        if let Some(s) = &r.canopy {
            parse_canopy(s).map_err(|e| crate::err!("row.canopy in {}: {e}", p.display()))?;
        }
        settings::CANOPY_BOTTOM_M.check(p, r.canopy_bottom_m)?;
        settings::CANOPY_TOP_M.check(p, r.canopy_top_m)?;
        if let (Some(b), Some(t)) = (r.canopy_bottom_m, r.canopy_top_m)
            && b >= t
        {
            bail!(
                "invalid row.canopy_bottom_m = {b} and row.canopy_top_m = {t} in {} (expected bottom < top)",
                p.display()
            );
        }
        let n = &self.nozzles;
        settings::NOZZLES.check(p, n.count.map(|v| v as f64))?;
        settings::NOZZLE_OFFSET_M.check(p, n.offset_m)?;
        settings::OPEN_LATENCY_S.check(p, n.open_latency_s)?;
        settings::CLOSE_LATENCY_S.check(p, n.close_latency_s)?;
        if let Some(rows) = &n.rows {
            if !(1..=sflm_control::MAX_NOZZLES).contains(&rows.len()) {
                bail!(
                    "invalid nozzles.rows in {}: {} nozzles (expected {})",
                    p.display(),
                    rows.len(),
                    settings::NOZZLES.range_text()
                );
            }
            if let Some(count) = n.count
                && count != rows.len()
            {
                bail!(
                    "{}: nozzles.count = {count} but nozzles.rows lists {} nozzles",
                    p.display(),
                    rows.len()
                );
            }
            for (i, [top, bottom]) in rows.iter().enumerate() {
                if !(top.is_finite() && bottom.is_finite() && top < bottom && *top >= 0.0) {
                    bail!(
                        "invalid nozzles.rows[{i}] = [{top}, {bottom}] in {} (expected [top_px, bottom_px], 0 <= top < bottom)",
                        p.display()
                    );
                }
            }
        }
        let d = &self.decision;
        settings::THRESHOLD_PCT.check(p, d.threshold_pct)?;
        settings::HYSTERESIS_PCT.check(p, d.hysteresis_pct)?;
        if let (Some(t), Some(h)) = (d.threshold_pct, d.hysteresis_pct)
            && h > 0.0
            && h >= t
        {
            bail!(
                "invalid decision.hysteresis_pct = {h} with decision.threshold_pct = {t} in {}: an open nozzle would never close (expected 0 <= hysteresis_pct < threshold_pct)",
                p.display()
            );
        }
        settings::MIN_ON_M.check(p, d.min_on_m)?;
        settings::MIN_OFF_M.check(p, d.min_off_m)?;
        settings::MARGIN_BEFORE_M.check(p, d.margin_before_m)?;
        settings::MARGIN_AFTER_M.check(p, d.margin_after_m)?;
        let q = &self.proportional;
        settings::ZERO_PCT.check(p, q.zero_pct)?;
        settings::FULL_PCT.check(p, q.full_pct)?;
        if let (Some(z), Some(f)) = (q.zero_pct, q.full_pct)
            && z >= f
        {
            bail!(
                "invalid proportional.zero_pct = {z} and proportional.full_pct = {f} in {} (expected zero < full)",
                p.display()
            );
        }
        settings::BAND_WIDTH_PX.check(p, self.matcher.band_width_px.map(|v| v as f64))?;
        let s = &self.safety;
        settings::MIN_SPEED_MPS.check(p, s.min_speed_mps)?;
        settings::MAX_BAD_FRAMES.check(p, s.max_bad_frames.map(f64::from))?;
        if let Some(f) = &s.fail_safe {
            f.parse::<FailSafe>().map_err(|_| {
                crate::err!(
                    "invalid safety.fail_safe = {f:?} in {} (expected closed, open or hold)",
                    p.display()
                )
            })?;
        }
        if let Some(t) = s.tick_s
            && t != 0.0
        {
            settings::TICK_S.check(p, Some(t))?;
        }
        settings::FRAME_TIMEOUT_S.check(p, s.frame_timeout_s)?;
        if let Some(r) = &s.record_failure {
            r.parse::<crate::records::RecordFailure>().map_err(|_| {
                crate::err!(
                    "invalid safety.record_failure = {r:?} in {} (expected continue or stop)",
                    p.display()
                )
            })?;
        }
        settings::SPEED_MPS.check(p, self.speed.speed_mps)?;
        settings::GPS_TIMEOUT_S.check(p, self.speed.gps_timeout_s)?;
        settings::MAX_ACCEL_MPS2.check(p, self.speed.max_accel_mps2)?;
        for (i, uri) in self.speed.sources.iter().flatten().enumerate() {
            crate::speed::parse_speed_source(uri)
                .map_err(|e| crate::err!("invalid speed.sources[{i}] in {}: {e}", p.display()))?;
        }
        if self.input.source.as_deref().is_some_and(|s| s.trim().is_empty()) {
            bail!(
                "invalid input.source = \"\" in {} (expected sim, a directory, a .y4m file, - or v4l2:…)",
                p.display()
            );
        }
        for (i, uri) in self.outputs.valves.iter().flatten().enumerate() {
            sflm_io::parse_output_uri(uri)
                .map_err(|e| crate::err!("invalid outputs.valves[{i}] = {uri:?} in {}: {e}", p.display()))?;
        }
        if let Some(uri) = &self.work_switch.uri {
            sflm_io::switch::parse_switch_uri(uri)
                .map_err(|e| crate::err!("invalid work_switch.uri = {uri:?} in {}: {e}", p.display()))?;
        }
        let r = &self.records;
        for (key, path) in [
            ("records.report", &r.report),
            ("records.nozzle_log", &r.nozzle_log),
            ("records.applied", &r.applied),
            ("records.masks", &r.masks),
            ("records.overlay", &r.overlay),
        ] {
            if path.as_ref().is_some_and(|p| p.as_os_str().is_empty()) {
                bail!("invalid {key} = \"\" in {} (expected a path)", p.display());
            }
        }
        if r.dated == Some(true) && r.report.is_none() {
            bail!(
                "records.dated = true in {} needs records.report: the directory the dated ones are made in",
                p.display()
            );
        }
        Ok(())
    }
}

/// The largest config or scene file read, bytes: a real one is a few kilobytes, and a path that
/// is no file at all (`/dev/zero`, a device) must not fill the memory.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// The text of the TOML file `path` (`--config` of `sflm run` and `sflm simulate`), read through
/// [`MAX_CONFIG_BYTES`]: a longer file is refused, naming it and the bound, before more of it is
/// read. `what` names the file in errors (`the config`, `the scene file`).
pub fn read_config_text(path: &Path, what: &str) -> Result<String> {
    let file = std::fs::File::open(path).with_context(|| format!("cannot read {what} {}", path.display()))?;
    let mut text = String::new();
    file.take(MAX_CONFIG_BYTES + 1)
        .read_to_string(&mut text)
        .with_context(|| format!("cannot read {what} {}", path.display()))?;
    if text.len() as u64 > MAX_CONFIG_BYTES {
        bail!(
            "{what} {} is larger than {MAX_CONFIG_BYTES} bytes (1 MiB), the most a config file may hold: is it a config file?",
            path.display()
        );
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<SprayerFile> {
        SprayerFile::parse(text, Path::new("sprayer.toml"))
    }

    #[test]
    fn the_monitor_key_reads_an_address_and_refuses_anything_else() {
        let f = parse("monitor = \"127.0.0.1:8080\"\n[nozzles]\ncount = 4\n").unwrap();
        assert_eq!(f.monitor.as_deref(), Some("127.0.0.1:8080"));
        for bad in ["localhost:8080", "127.0.0.1", "127.0.0.1:99999", ""] {
            let e = parse(&format!("monitor = {bad:?}\n")).unwrap_err().to_string();
            assert!(e.contains("invalid monitor") && e.contains("ADDR:PORT"), "{bad}: {e}");
        }
    }

    #[test]
    fn the_example_file_parses_and_sets_every_section() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/sprayer.toml");
        let f = SprayerFile::load(&path).unwrap();
        assert_eq!(f.camera.fps, Some(15.0));
        assert_eq!(f.nozzles.count, Some(10));
        assert_eq!(f.row.canopy.as_deref(), Some("auto"));
        assert_eq!(f.safety.fail_safe.as_deref(), Some("closed"));
        assert!(f.decision.threshold_pct.is_some() && f.proportional.enabled == Some(false));
        assert_eq!(f.safety.record_failure.as_deref(), Some("continue"));
        assert_eq!(
            (f.safety.frame_timeout_s, f.speed.gps_timeout_s),
            (Some(0.5), Some(1.5))
        );
        assert_eq!(f.input.source.as_deref(), Some("sim"));
        assert_eq!(
            (f.outputs.valves.as_deref(), f.records.quiet),
            (Some(&[][..]), Some(false))
        );
    }

    #[test]
    fn the_services_file_names_a_whole_field_pass() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/tractor.toml");
        let f = SprayerFile::load(&path).unwrap();
        assert!(f.input.source.as_deref().unwrap().starts_with("v4l2:"));
        assert_eq!(f.outputs.valves.as_ref().map(Vec::len), Some(1));
        assert!(f.work_switch.uri.is_some() && f.speed.sources.is_some());
        assert_eq!(
            (f.records.report.as_deref(), f.records.dated),
            (Some(Path::new("/var/lib/sflm/runs")), Some(true))
        );
    }

    #[test]
    fn errors_name_the_key_the_value_and_the_range() {
        let e = parse("[camera]\nfps = 0\n").unwrap_err().to_string();
        assert_eq!(e, "invalid camera.fps = 0 in sprayer.toml (expected 0.1 ..= 1000 fps)");
        let e = parse("[nozzles]\ncount = 65\n").unwrap_err().to_string();
        assert!(e.contains("nozzles.count = 65") && e.contains("1 ..= 64"), "{e}");
        let e = parse("[safety]\nfail_safe = \"maybe\"\n").unwrap_err().to_string();
        assert!(
            e.contains("safety.fail_safe") && e.contains("closed, open or hold"),
            "{e}"
        );
        let e = parse("[row]\ncanopy = \"2..1\"\n").unwrap_err().to_string();
        assert!(e.contains("row.canopy") && e.contains("MIN..MAX"), "{e}");
        let e = parse("[camera]\nfocal_px = 500\nhfov_deg = 60\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not both"), "{e}");
        let e = parse("[nozzles]\nrows = [[10, 5]]\n").unwrap_err().to_string();
        assert!(e.contains("nozzles.rows[0]"), "{e}");
        let e = parse("[decision]\nthreshold_pct = 2\nhysteresis_pct = 50\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("decision.hysteresis_pct = 50") && e.contains("never close"),
            "{e}"
        );
        let e = parse("[safety]\nrecord_failure = \"later\"\n").unwrap_err().to_string();
        assert!(e.contains("continue or stop"), "{e}");
        let e = parse("[speed]\ngps_timeout_s = 60\n").unwrap_err().to_string();
        assert!(
            e.contains("speed.gps_timeout_s = 60") && e.contains("0.2 ..= 10"),
            "{e}"
        );
        let e = parse("[outputs]\nvalves = [\"serial:\"]\n").unwrap_err().to_string();
        assert!(e.contains("outputs.valves[0]") && e.contains("sprayer.toml"), "{e}");
        let e = parse("[work_switch]\nuri = \"udp:0.0.0.0:7001?timeout_s=0\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("work_switch.uri") && e.contains("sprayer.toml") && e.contains("0.05 ..= 60"),
            "{e}"
        );
        let e = parse("[records]\ndated = true\n").unwrap_err().to_string();
        assert!(e.contains("records.dated") && e.contains("records.report"), "{e}");
        let e = parse("[input]\nsource = \"\"\n").unwrap_err().to_string();
        assert!(e.contains("input.source"), "{e}");
        let e = parse("[speed]\nmax_accel_mps2 = 0\n").unwrap_err().to_string();
        assert!(
            e.contains("speed.max_accel_mps2 = 0") && e.contains("0.1 ..= 20"),
            "{e}"
        );
    }

    #[test]
    fn unknown_keys_and_wrong_types_are_refused() {
        let e = format!("{:#}", parse("[camera]\nfsp = 15\n").unwrap_err());
        assert!(e.contains("fsp") && e.contains("sprayer.toml"), "{e}");
        let e = format!("{:#}", parse("[camera]\nfps = \"fast\"\n").unwrap_err());
        assert!(e.contains("fps") || e.contains("invalid type"), "{e}");
        let e = format!("{:#}", parse("[tractor]\nspeed = 2\n").unwrap_err());
        assert!(e.contains("tractor"), "{e}");
    }
}
