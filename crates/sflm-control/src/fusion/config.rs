//! What the fusion is told: each sensor's [`SensorKind`] and [`SensorConfig`] (timeouts,
//! latency, noise, trust, a starting scale), and the [`FusionConfig`] rules (acceleration bound,
//! gate, out-voting, reset, slip, scale), with their defaults and range checks.

use std::fmt;

use sflm_core::check_range;

use crate::error::Error;

/// What a sensor measures, which decides how the fusion uses it.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum SensorKind {
    /// A wheel encoder: an odometer and a speed, accurate over short times, biased by slip and
    /// by its scale.
    Encoder,
    /// A GPS receiver: speed over ground, noisy and late, unbiased over long times.
    Gps,
    /// The camera's optical estimate ([`crate::optical`]): speed at the frame rate, biased by
    /// the canopy's distance.
    Optical,
    /// A constant speed, the last resort when no other sensor is usable (messages ignored).
    Constant {
        /// The speed, m/s.
        speed_mps: f64,
    },
}

impl SensorKind {
    /// Absolute sensors correct encoders: GPS and optical.
    pub(super) fn is_absolute(self) -> bool {
        matches!(self, SensorKind::Gps | SensorKind::Optical)
    }

    /// A constant speed: the last resort, never voted on or timed out.
    pub(super) fn is_constant(self) -> bool {
        matches!(self, SensorKind::Constant { .. })
    }
}

impl fmt::Display for SensorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SensorKind::Encoder => f.write_str("encoder"),
            SensorKind::Gps => f.write_str("GPS"),
            SensorKind::Optical => f.write_str("optical"),
            SensorKind::Constant { speed_mps } => write!(f, "constant {speed_mps} m/s"),
        }
    }
}

/// How the fusion treats one sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorConfig {
    /// A name for events (`encoder:gpiochip0:17`).
    pub name: String,
    /// What it measures.
    pub kind: SensorKind,
    /// Silent longer than this, seconds, it drops out (`0.01 ..= 60`).
    pub timeout_s: f64,
    /// Age of a reading when it is stamped, seconds (`0 ..= 5`): a GPS's fix lags.
    pub latency_s: f64,
    /// Standard deviation of one speed reading, m/s (`0.001 ..= 10`), for the filter.
    pub noise_mps: f64,
    /// Trust (`0.01 ..= 100`): which encoder is used first, and the weight in the median a
    /// reset starts from.
    pub weight: f64,
    /// An encoder's scale to start from (`0.1 ..= 10`, default 1): a calibration, or what
    /// [`SensorStatus::scale`](crate::SensorStatus::scale) was at the end of the previous pass. It weighs as much as
    /// [`SCALE_PRIOR`] in the scale's least squares, and is forgotten like the pairs.
    pub scale: f64,
}

/// The weight of [`SensorConfig::scale`] against the pairs of the scale's least squares, in
/// their unit (`Σ v²`, m²/s²): as much as 25 pairs at 2 m/s, five seconds of a 5 Hz GPS, so
/// that the first seconds' noisy fixes (and a slip not yet detected) move it little.
pub const SCALE_PRIOR: f64 = 100.0;

/// How long a GPS may be silent before it drops out of the fusion, seconds: 1.5 s.
///
/// Between its readings a sensor is extrapolated at its last speed, so this bounds the distance
/// the valves are placed by a guess: 3 m at 2 m/s, 4.5 m at 3 m/s (with the encoder fused, the
/// encoder carries on and nothing is guessed). It is 1.5 × the interval of a 1 Hz receiver, the
/// slowest in use: its fixes, ±0.2 s of jitter and 0.1 s of latency pass; a fix it misses drops
/// it for up to 0.5 s (the no-speed fail-safe when it is the only sensor, logged), rather than
/// letting the sprayer run 2–3 s on a stale speed. A 5–10 Hz receiver passes 6–14 missed fixes.
/// `--gps-timeout` / `speed.gps_timeout_s` sets it.
pub const DEFAULT_GPS_TIMEOUT_S: f64 = 1.5;

impl SensorConfig {
    /// A wheel encoder: timeout 0.5 s (its backend reports at least every 0.1 s), no latency,
    /// 0.02 m/s, weight 3.
    pub fn encoder(name: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            kind: SensorKind::Encoder,
            timeout_s: 0.5,
            latency_s: 0.0,
            noise_mps: 0.02,
            weight: 3.0,
            scale: 1.0,
        }
    }

    /// A GPS: timeout [`DEFAULT_GPS_TIMEOUT_S`], latency 0.1 s, 0.05 m/s (`sflm-sim`'s default
    /// receiver), weight 2.
    pub fn gps(name: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            kind: SensorKind::Gps,
            timeout_s: DEFAULT_GPS_TIMEOUT_S,
            latency_s: 0.1,
            noise_mps: 0.05,
            weight: 2.0,
            scale: 1.0,
        }
    }

    /// The optical estimate: timeout 1 s, no latency (stamped with frame B's time), 0.1 m/s
    /// (its error is set by the canopy's depth, see [`crate::optical`]), weight 1.
    pub fn optical(name: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            kind: SensorKind::Optical,
            timeout_s: 1.0,
            latency_s: 0.0,
            noise_mps: 0.1,
            weight: 1.0,
            scale: 1.0,
        }
    }

    /// A constant speed, used only when nothing else is: weight 0.01.
    pub fn constant(name: impl Into<String>, speed_mps: f64) -> Self {
        Self {
            name: name.into(),
            kind: SensorKind::Constant { speed_mps },
            timeout_s: 60.0,
            latency_s: 0.0,
            noise_mps: 1.0,
            weight: 0.01,
            scale: 1.0,
        }
    }

    pub(super) fn validate(&self) -> Result<(), Error> {
        check_range("timeout_s", self.timeout_s, 0.01, 60.0)?;
        check_range("latency_s", self.latency_s, 0.0, 5.0)?;
        check_range("noise_mps", self.noise_mps, 0.001, 10.0)?;
        check_range("weight", self.weight, 0.01, 100.0)?;
        check_range("scale", self.scale, 0.1, 10.0)?;
        if let SensorKind::Constant { speed_mps } = self.kind {
            check_range("constant speed_mps", speed_mps, 0.0, 100.0)?;
        }
        Ok(())
    }
}

/// The acceleration bound by default, m/s²: [`FusionConfig::max_accel_mps2`].
pub const DEFAULT_MAX_ACCEL_MPS2: f64 = 2.0;

/// The fusion's rules; [`Default`] gives values for a tractor at 0.5–4 m/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionConfig {
    /// The fastest change of speed a reading may show, m/s² (`0.1 ..= 20`; default
    /// [`DEFAULT_MAX_ACCEL_MPS2`], 2; `speed.max_accel_mps2` in the sprayer file).
    ///
    /// A tractor pulling a sprayer through a vineyard speeds up at 0.3–1 m/s² and slows at
    /// 0.5–1.5 m/s² at a row's end; 2 m/s² lets all of that through with room, while a speed
    /// moved faster than that (a spoofed or failing receiver) is refused. The speeds reachable from the accepted readings at this bound are a band
    /// (narrowed by every accepted reading ± its noise margin, widened at the bound between
    /// them). A GPS or optical reading outside it is never taken: its sensor is refused until
    /// a reading of it lies in the band as last confirmed again (no widening for the time
    /// since), or reads a standstill once a standstill is reachable; alone, that is the
    /// no-speed fail-safe. Encoders are not judged (see the [module](super) docs). An
    /// emergency stop (2–4 m/s²) is beyond the bound: the fail-safe then holds for the stop
    /// (about the speed / 2 m/s²) and releases at the standstill — the side to err on.
    pub max_accel_mps2: f64,
    /// Absolute part of the gate, m/s (`0 ..= 10`; default 0.08).
    pub tolerance_abs_mps: f64,
    /// Relative part of the gate (`0 ..= 1`; default 0.05).
    pub tolerance_rel: f64,
    /// Jerk intensity of the reference filter, m/s³ per √s (`0.001 ..= 100`; default 0.05):
    /// how fast its acceleration may change. Low, because a sprayer changes its acceleration
    /// seldom (start, stop); the filter then averages GPS noise over seconds when no encoder
    /// is usable, and follows ramps without lag. A change of acceleration shows as a short
    /// lag, and readings beyond the gate restart it (see [`FusionConfig::reset_s`]).
    pub jerk_sigma_mps3: f64,
    /// Failing this long, seconds, a sensor is out-voted (`0 ..= 10`; default 0.2).
    pub outvote_s: f64,
    /// Passing this long, seconds, an out-voted sensor is readmitted (`0 ..= 10`; default 0.5).
    pub restore_s: f64,
    /// Every fresh sensor failing this long, seconds, restarts the filter (`0.01 ..= 60`; 1.0).
    pub reset_s: f64,
    /// Slip: relative excess of the encoder over the absolute speed (`0 ..= 1`; default 0.05).
    pub slip_rel: f64,
    /// Slip: absolute excess, m/s (`0 ..= 10`; default 0.05).
    pub slip_abs_mps: f64,
    /// Slip: the excess lasts this long, seconds (`0 ..= 60`; default 0.5).
    pub slip_confirm_s: f64,
    /// Slip ends after the encoder agrees this long, seconds (`0 ..= 60`; default 0.25).
    pub slip_release_s: f64,
    /// Time constant of the encoders' scale, seconds (`1 ..= 1e5`; default 30).
    pub scale_time_s: f64,
    /// Lowest encoder scale (`0.1 ..= 1`; default 0.8).
    pub scale_min: f64,
    /// Highest encoder scale (`1 ..= 10`; default 1.25).
    pub scale_max: f64,
    /// The scale is learnt only above this speed, m/s (`0 ..= 100`; default 0.3).
    pub scale_min_speed_mps: f64,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            max_accel_mps2: DEFAULT_MAX_ACCEL_MPS2,
            tolerance_abs_mps: 0.08,
            tolerance_rel: 0.05,
            jerk_sigma_mps3: 0.02,
            outvote_s: 0.2,
            restore_s: 0.5,
            reset_s: 1.0,
            slip_rel: 0.05,
            slip_abs_mps: 0.05,
            slip_confirm_s: 0.5,
            slip_release_s: 0.25,
            scale_time_s: 30.0,
            scale_min: 0.8,
            scale_max: 1.25,
            scale_min_speed_mps: 0.3,
        }
    }
}

impl FusionConfig {
    pub(super) fn validate(&self) -> Result<(), Error> {
        check_range("max_accel_mps2", self.max_accel_mps2, 0.1, 20.0)?;
        check_range("tolerance_abs_mps", self.tolerance_abs_mps, 0.0, 10.0)?;
        check_range("tolerance_rel", self.tolerance_rel, 0.0, 1.0)?;
        check_range("jerk_sigma_mps3", self.jerk_sigma_mps3, 0.001, 100.0)?;
        check_range("outvote_s", self.outvote_s, 0.0, 10.0)?;
        check_range("restore_s", self.restore_s, 0.0, 10.0)?;
        check_range("reset_s", self.reset_s, 0.01, 60.0)?;
        check_range("slip_rel", self.slip_rel, 0.0, 1.0)?;
        check_range("slip_abs_mps", self.slip_abs_mps, 0.0, 10.0)?;
        check_range("slip_confirm_s", self.slip_confirm_s, 0.0, 60.0)?;
        check_range("slip_release_s", self.slip_release_s, 0.0, 60.0)?;
        check_range("scale_time_s", self.scale_time_s, 1.0, 1e5)?;
        check_range("scale_min", self.scale_min, 0.1, 1.0)?;
        check_range("scale_max", self.scale_max, 1.0, 10.0)?;
        check_range("scale_min_speed_mps", self.scale_min_speed_mps, 0.0, 100.0)?;
        Ok(())
    }
}
