//! The one table of a run's numeric settings: each one's config key, flag, valid range and
//! unit. The flags' parsers (`--fps 15`), the config file's checks (`camera.fps = 15`) and the
//! messages of both come from here, so a range is written once; a test holds every flag's help
//! text to the range this table gives.
//!
//! Settings that are not numbers (fail-safe actions, the canopy band, URIs) parse through their
//! own `FromStr` and are named in [`crate::sprayer`].

use std::path::Path;

/// One numeric setting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setting {
    /// Its key in the sprayer configuration file (`camera.fps`).
    pub key: &'static str,
    /// Its flag of `sflm run`, if it has one (`--fps`).
    pub flag: Option<&'static str>,
    /// What it is, for messages (`frame rate`).
    pub what: &'static str,
    /// Smallest valid value.
    pub min: f64,
    /// Largest valid value.
    pub max: f64,
    /// Unit after the range in messages (`fps`, `m`, `%`), empty for a count.
    pub unit: &'static str,
    /// True for a whole number (a count).
    pub integer: bool,
}

impl Setting {
    /// The valid range as a user reads it: `0.1 ..= 1000 fps`.
    pub fn range_text(&self) -> String {
        let range = sflm_core::range_text(self.min, self.max);
        if self.unit.is_empty() {
            range
        } else {
            format!("{range} {}", self.unit)
        }
    }

    fn in_range(&self, v: f64) -> bool {
        sflm_core::check_range(self.key, v, self.min, self.max).is_ok() && (!self.integer || v.fract() == 0.0)
    }

    /// Parses a flag's value: `invalid frame rate "0" (expected 0.1 ..= 1000 fps)` when it is
    /// not a number in range.
    pub fn parse(&self, s: &str) -> Result<f64, String> {
        match s.trim().parse::<f64>() {
            Ok(v) if self.in_range(v) => Ok(v),
            _ => Err(format!("invalid {} {s:?} (expected {})", self.what, self.range_text())),
        }
    }

    /// Parses a flag's value as a count.
    pub fn parse_count<T: TryFrom<u64>>(&self, s: &str) -> Result<T, String> {
        let bad = || format!("invalid {} {s:?} (expected {})", self.what, self.range_text());
        let n: u64 = s.trim().parse().map_err(|_| bad())?;
        if !self.in_range(n as f64) {
            return Err(bad());
        }
        T::try_from(n).map_err(|_| bad())
    }

    /// Checks a config file's value: `invalid camera.fps = 0 in sprayer.toml (expected 0.1
    /// ..= 1000 fps)`.
    pub fn check(&self, file: &Path, value: Option<f64>) -> crate::Result<()> {
        match value {
            Some(v) if !self.in_range(v) => Err(crate::err!(
                "invalid {} = {v} in {} (expected {})",
                self.key,
                file.display(),
                self.range_text()
            )),
            _ => Ok(()),
        }
    }
}

/// A setting with a flag.
const fn flag(
    key: &'static str,
    flag: &'static str,
    what: &'static str,
    min: f64,
    max: f64,
    unit: &'static str,
) -> Setting {
    Setting {
        key,
        flag: Some(flag),
        what,
        min,
        max,
        unit,
        integer: false,
    }
}

/// A setting of the config file only.
const fn key(key: &'static str, what: &'static str, min: f64, max: f64, unit: &'static str) -> Setting {
    Setting {
        key,
        flag: None,
        what,
        min,
        max,
        unit,
        integer: false,
    }
}

/// A count.
const fn count(key: &'static str, flag: Option<&'static str>, what: &'static str, min: f64, max: f64) -> Setting {
    Setting {
        key,
        flag,
        what,
        min,
        max,
        unit: "",
        integer: true,
    }
}

/// `--fps`, `camera.fps`.
pub const FPS: Setting = flag("camera.fps", "--fps", "frame rate", 0.1, 1000.0, "fps");
/// `--focal-px`, `camera.focal_px`.
pub const FOCAL_PX: Setting = flag("camera.focal_px", "--focal-px", "focal length", 1.0, 1.0e6, "px");
/// `--hfov-deg`, `camera.hfov_deg`.
pub const HFOV_DEG: Setting = flag("camera.hfov_deg", "--hfov-deg", "field of view", 1.0, 179.0, "degrees");
/// `--camera-height`, `camera.height_m`.
pub const CAMERA_HEIGHT_M: Setting = flag("camera.height_m", "--camera-height", "camera height", 0.0, 20.0, "m");
/// `--wall-distance`, `row.wall_distance_m`.
pub const WALL_DISTANCE_M: Setting = flag(
    "row.wall_distance_m",
    "--wall-distance",
    "wall distance",
    0.05,
    100.0,
    "m",
);
/// `row.canopy_bottom_m`.
pub const CANOPY_BOTTOM_M: Setting = key("row.canopy_bottom_m", "canopy bottom", 0.0, 20.0, "m");
/// `row.canopy_top_m`.
pub const CANOPY_TOP_M: Setting = key("row.canopy_top_m", "canopy top", 0.0, 20.0, "m");
/// `--nozzles`, `nozzles.count`.
pub const NOZZLES: Setting = count(
    "nozzles.count",
    Some("--nozzles"),
    "nozzle count",
    1.0,
    sflm_control::MAX_NOZZLES as f64,
);
/// `--nozzle-offset`, `nozzles.offset_m`.
pub const NOZZLE_OFFSET_M: Setting = flag("nozzles.offset_m", "--nozzle-offset", "nozzle offset", 0.0, 100.0, "m");
/// `nozzles.open_latency_s`.
pub const OPEN_LATENCY_S: Setting = key("nozzles.open_latency_s", "valve opening latency", 0.0, 10.0, "s");
/// `nozzles.close_latency_s`.
pub const CLOSE_LATENCY_S: Setting = key("nozzles.close_latency_s", "valve closing latency", 0.0, 10.0, "s");
/// `--threshold`, `decision.threshold_pct`.
pub const THRESHOLD_PCT: Setting = flag("decision.threshold_pct", "--threshold", "threshold", 0.0, 100.0, "%");
/// `decision.hysteresis_pct`.
pub const HYSTERESIS_PCT: Setting = key("decision.hysteresis_pct", "hysteresis", 0.0, 100.0, "%");
/// `decision.min_on_m`.
pub const MIN_ON_M: Setting = key("decision.min_on_m", "shortest open interval", 0.0, 100.0, "m");
/// `decision.min_off_m`.
pub const MIN_OFF_M: Setting = key("decision.min_off_m", "shortest closed gap", 0.0, 100.0, "m");
/// `decision.margin_before_m`.
pub const MARGIN_BEFORE_M: Setting = key("decision.margin_before_m", "margin before the canopy", 0.0, 100.0, "m");
/// `decision.margin_after_m`.
pub const MARGIN_AFTER_M: Setting = key("decision.margin_after_m", "margin after the canopy", 0.0, 100.0, "m");
/// `proportional.zero_pct`.
pub const ZERO_PCT: Setting = key("proportional.zero_pct", "leaf percentage of duty 0", 0.0, 100.0, "%");
/// `proportional.full_pct`.
pub const FULL_PCT: Setting = key("proportional.full_pct", "leaf percentage of duty 1", 0.0, 100.0, "%");
/// `matcher.band_width_px`.
pub const BAND_WIDTH_PX: Setting = count("matcher.band_width_px", None, "band width", 16.0, 16384.0);
/// `safety.min_speed_mps`.
pub const MIN_SPEED_MPS: Setting = key("safety.min_speed_mps", "minimum speed", 0.0, 100.0, "m/s");
/// `--max-bad-frames`, `safety.max_bad_frames`.
pub const MAX_BAD_FRAMES: Setting = count(
    "safety.max_bad_frames",
    Some("--max-bad-frames"),
    "bad-frame count",
    0.0,
    1000.0,
);
/// `safety.tick_s` (0 also allowed: no ticks between frames).
pub const TICK_S: Setting = key("safety.tick_s", "valve tick", 0.0005, 1.0, "s");
/// `--frame-timeout`, `safety.frame_timeout_s`.
pub const FRAME_TIMEOUT_S: Setting = flag(
    "safety.frame_timeout_s",
    "--frame-timeout",
    "frame timeout",
    0.05,
    10.0,
    "s",
);
/// `--speed`, `speed.speed_mps`.
pub const SPEED_MPS: Setting = flag("speed.speed_mps", "--speed", "speed", 0.0, 10.0, "m/s");
/// `--gps-timeout`, `speed.gps_timeout_s`.
pub const GPS_TIMEOUT_S: Setting = flag("speed.gps_timeout_s", "--gps-timeout", "GPS timeout", 0.2, 10.0, "s");
/// `speed.max_accel_mps2`: the fusion's acceleration bound.
pub const MAX_ACCEL_MPS2: Setting = key("speed.max_accel_mps2", "acceleration bound", 0.1, 20.0, "m/s²");

/// Every numeric setting, in the order of the config file's sections.
pub const SETTINGS: &[Setting] = &[
    FPS,
    FOCAL_PX,
    HFOV_DEG,
    CAMERA_HEIGHT_M,
    WALL_DISTANCE_M,
    CANOPY_BOTTOM_M,
    CANOPY_TOP_M,
    NOZZLES,
    NOZZLE_OFFSET_M,
    OPEN_LATENCY_S,
    CLOSE_LATENCY_S,
    THRESHOLD_PCT,
    HYSTERESIS_PCT,
    MIN_ON_M,
    MIN_OFF_M,
    MARGIN_BEFORE_M,
    MARGIN_AFTER_M,
    ZERO_PCT,
    FULL_PCT,
    BAND_WIDTH_PX,
    MIN_SPEED_MPS,
    MAX_BAD_FRAMES,
    TICK_S,
    FRAME_TIMEOUT_S,
    SPEED_MPS,
    GPS_TIMEOUT_S,
    MAX_ACCEL_MPS2,
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_and_keys_name_the_same_range() {
        assert_eq!(FPS.parse("15"), Ok(15.0));
        assert_eq!(
            FPS.parse("0").unwrap_err(),
            "invalid frame rate \"0\" (expected 0.1 ..= 1000 fps)"
        );
        let e = FPS.check(Path::new("s.toml"), Some(0.0)).unwrap_err().to_string();
        assert_eq!(e, "invalid camera.fps = 0 in s.toml (expected 0.1 ..= 1000 fps)");
        assert!(FPS.check(Path::new("s.toml"), None).is_ok());
        assert_eq!(NOZZLES.parse_count::<usize>("10"), Ok(10));
        assert!(NOZZLES.parse_count::<usize>("65").unwrap_err().contains("1 ..= 64"));
        assert!(NOZZLES.parse_count::<usize>("2.5").is_err());
        assert!(NOZZLES.check(Path::new("s.toml"), Some(2.5)).is_err());
        assert!(SPEED_MPS.parse("nan").is_err());
    }

    #[test]
    fn keys_and_flags_are_unique_and_every_key_is_in_the_example_file() {
        let example = include_str!("../../../examples/sprayer.toml");
        for (i, s) in SETTINGS.iter().enumerate() {
            assert!(
                SETTINGS[i + 1..]
                    .iter()
                    .all(|o| o.key != s.key && (o.flag.is_none() || o.flag != s.flag)),
                "{} twice",
                s.key
            );
            let (section, name) = s.key.split_once('.').unwrap();
            let at = example
                .find(&format!("\n[{section}]"))
                .unwrap_or_else(|| panic!("[{section}] not in examples/sprayer.toml"));
            let body = &example[at + 1..];
            let body = &body[..body[1..].find("\n[").map_or(body.len(), |e| e + 1)];
            assert!(
                body.contains(name),
                "{} is not documented in [{section}] of examples/sprayer.toml",
                s.key
            );
        }
    }
}
