//! One speed and one odometer from several speed sensors: wheel encoders, GPS receivers, the
//! camera's own optical estimate ([`crate::optical`]) and a constant fallback (paper §4.3: the
//! speed decides whether activations line up; encoders over GPS; redundant measurements to
//! reject inconsistent ones).
//!
//! # How it decides
//!
//! * **Reference speed.** A Kalman filter on the forward speed and acceleration (constant
//!   acceleration, white jerk of [`FusionConfig::jerk_sigma_mps3`]) takes every accepted
//!   reading (encoders scaled), each with its sensor's
//!   [`SensorConfig::noise_mps`]. A reading is accepted when it lies within
//!   `tolerance_abs_mps + tolerance_rel · v̂ + 2 √P` of the filter's prediction `v̂` (variance
//!   `P`): the filter *is* the recent history the sensors are voted against, so with three
//!   sensors the two that agree keep the filter where they are and out-vote the third, and with
//!   two the one consistent with the history wins. A sensor whose readings keep failing for
//!   [`FusionConfig::outvote_s`] is out-voted (an event) and comes back after passing for
//!   [`FusionConfig::restore_s`]. If every fresh sensor fails for [`FusionConfig::reset_s`] the
//!   filter restarts at their weighted median ([`SensorConfig::weight`]).
//! * **Odometer.** While an encoder is usable (fresh, not failing, not out-voted, not slipping)
//!   the odometer advances by its own increments times its scale: encoders win on short-term
//!   accuracy. Otherwise it integrates the reference speed. It never decreases, and the speed
//!   is never below zero.
//! * **Scale.** Each accepted GPS or optical reading is paired with every encoder's speed at
//!   the reading's own time (its latency removed, so an acceleration does not bias the pair).
//!   An encoder's scale (wrong `ticks_per_m`, tyre wear) is the least-squares ratio of these
//!   pairs, forgetting with a time constant of [`FusionConfig::scale_time_s`], over pairs
//!   above [`FusionConfig::scale_min_speed_mps`] while the encoder is in use, bounded to
//!   `scale_min ..= scale_max`.
//! * **Slip.** An encoder whose smoothed excess over those pairs is above
//!   `slip_rel · v + slip_abs_mps` for [`FusionConfig::slip_confirm_s`], or out-voted while
//!   above the reference, is slipping:
//!   the odometer follows the reference until it agrees again for
//!   [`FusionConfig::slip_release_s`]. A slip onset is a step in the encoder's speed that no
//!   tractor makes, so the gate catches it at its first reading; the slow test catches slips
//!   too small for the gate.
//! * **Staleness.** A sensor whose last reading is older than its [`SensorConfig::timeout_s`]
//!   drops out (an event) until its next reading; a [`SensorEvent::Lost`] drops it at once.
//!   Between readings a sensor is extrapolated at its last speed, at most for its timeout.
//! * **Time.** A message is applied once the asked time reaches its send time
//!   ([`SensorMessage::t_s`]); a reading describes `reading.t_s − latency_s`. No usable sensor
//!   is a [`NoSpeed`] error, which the loop treats as its fail-safe.
//!
//! Every change of state is a [`FusionEvent`] in a log drained by [`SpeedFusion::drain_events`].

use std::collections::VecDeque;
use std::fmt;
use std::sync::mpsc::Receiver;

use crate::device::{NoSpeed, SensorEvent, SensorMessage, SpeedReading};
use sflm_core::check_range;

use crate::error::Error;
use crate::source::{SourceError, SpeedSample, SpeedSource};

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
    fn is_absolute(self) -> bool {
        matches!(self, SensorKind::Gps | SensorKind::Optical)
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
    /// [`SensorStatus::scale`] was at the end of the previous pass. It weighs as much as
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

    fn validate(&self) -> Result<(), Error> {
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

/// The fusion's rules; [`Default`] gives values for a tractor at 0.5–4 m/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionConfig {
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
    fn validate(&self) -> Result<(), Error> {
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

/// What the odometer follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActiveSource {
    /// Nothing usable: [`NoSpeed`].
    None,
    /// Encoder number `.0`'s increments.
    Encoder(usize),
    /// The reference filter over GPS and optical readings.
    Reference,
    /// The constant sensor number `.0`.
    Constant(usize),
}

/// What changed.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum FusionEventKind {
    /// Silent beyond its timeout, or lost: dropped.
    Dropped,
    /// A reading again after being dropped.
    Restored,
    /// Its readings disagreed with the others for `outvote_s`.
    OutVoted {
        /// Its speed, m/s.
        speed_mps: f64,
        /// The reference speed, m/s.
        reference_mps: f64,
    },
    /// Out-voted no more.
    Readmitted,
    /// An encoder faster than the ground speed.
    SlipBegins {
        /// Its speed (scaled), m/s.
        speed_mps: f64,
        /// The ground speed, m/s.
        reference_mps: f64,
    },
    /// The encoder agrees again.
    SlipEnds,
    /// The odometer follows another source.
    ActiveSource {
        /// Before.
        from: ActiveSource,
        /// After.
        to: ActiveSource,
    },
    /// Every fresh sensor disagreed with the filter: restarted at their median, or at the
    /// reading of the sensor (`sensor` set) that had no other to be out-voted by.
    ReferenceReset {
        /// The new reference, m/s.
        speed_mps: f64,
    },
    /// The backend refused input ([`SensorEvent::Rejected`]).
    DeviceRejected {
        /// The backend's reason.
        reason: String,
    },
    /// The backend lost its device ([`SensorEvent::Lost`]).
    DeviceLost {
        /// The backend's reason.
        reason: String,
    },
    /// The backend's device is back ([`SensorEvent::Restored`]).
    DeviceRestored,
    /// A reading older than the sensor's previous one, or not finite: dropped.
    BadReading {
        /// Why.
        reason: String,
    },
}

/// One entry of the fusion's log.
#[derive(Debug, Clone, PartialEq)]
pub struct FusionEvent {
    /// When, seconds (the asked time at which it was noticed).
    pub t_s: f64,
    /// The sensor, if the event concerns one.
    pub sensor: Option<usize>,
    /// What.
    pub kind: FusionEventKind,
    /// The same, for a person: `t = 3.200 s: encoder "enc" slips (2.30 m/s, ground 2.00 m/s)`.
    pub text: String,
}

/// Per-sensor counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SensorCounters {
    /// Readings received.
    pub readings: u64,
    /// Readings the filter took.
    pub accepted: u64,
    /// Readings outside the gate.
    pub gated: u64,
    /// Readings dropped (out of order, not finite, negative odometer step).
    pub bad: u64,
    /// [`SensorEvent::Rejected`] from the backend.
    pub rejected: u64,
    /// [`SensorEvent::Lost`].
    pub lost: u64,
    /// [`SensorEvent::Restored`].
    pub restored: u64,
    /// Times out-voted.
    pub outvoted: u64,
    /// Slips begun.
    pub slips: u64,
}

/// What the fusion knows of one sensor now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorStatus {
    /// A reading within its timeout, and not lost.
    pub fresh: bool,
    /// Out-voted (or slipping, for an encoder).
    pub outvoted: bool,
    /// An encoder in slip.
    pub slipping: bool,
    /// Its last reading failed the gate.
    pub failing: bool,
    /// An encoder's scale (1 for other kinds).
    pub scale: f64,
    /// Its last speed (scaled), m/s.
    pub last_speed_mps: Option<f64>,
}

/// The acceleration a reset starts from is this uncertain, m/s² (a tractor's range).
const ACCEL0_SIGMA_MPS2: f64 = 0.5;

/// A Kalman filter on speed and acceleration (constant acceleration, white jerk).
#[derive(Debug, Clone, Copy, Default)]
struct SpeedFilter {
    /// `(t_s, v, a, [P00, P01, P11])` once initialised.
    state: Option<(f64, f64, f64, [f64; 3])>,
}

impl SpeedFilter {
    fn is_some(&self) -> bool {
        self.state.is_some()
    }

    /// The speed at the last update.
    fn speed(&self) -> Option<f64> {
        self.state.map(|(_, v, _, _)| v)
    }

    fn reset(&mut self, t_s: f64, v: f64, r: f64) {
        self.state = Some((t_s, v, 0.0, [r, 0.0, ACCEL0_SIGMA_MPS2 * ACCEL0_SIGMA_MPS2]));
    }

    /// State and covariance moved to `t_s` (not backwards) under jerk intensity `q`.
    fn moved(&self, t_s: f64, q: f64) -> Option<(f64, f64, f64, [f64; 3])> {
        self.state.map(|(t0, v, a, [p00, p01, p11])| {
            let dt = (t_s - t0).max(0.0);
            let (dt2, dt3) = (dt * dt, dt * dt * dt);
            (
                t_s.max(t0),
                v + a * dt,
                a,
                [
                    p00 + 2.0 * dt * p01 + dt2 * p11 + q * dt3 / 3.0,
                    p01 + dt * p11 + q * dt2 / 2.0,
                    p11 + q * dt,
                ],
            )
        })
    }

    /// The speed predicted at `t_s` and its variance.
    fn predict(&self, t_s: f64, q: f64) -> Option<(f64, f64)> {
        self.moved(t_s, q).map(|(_, v, _, p)| (v, p[0]))
    }

    fn update(&mut self, t_s: f64, z: f64, r: f64, q: f64) {
        let Some((t, v, a, [p00, p01, p11])) = self.moved(t_s, q) else {
            return self.reset(t_s, z, r);
        };
        let s = p00 + r;
        let (k0, k1) = (p00 / s, p01 / s);
        let y = z - v;
        self.state = Some((
            t,
            v + k0 * y,
            a + k1 * y,
            [(1.0 - k0) * p00, (1.0 - k0) * p01, p11 - k1 * p01],
        ));
    }
}

#[derive(Debug, Clone)]
struct SensorState {
    config: SensorConfig,
    counters: SensorCounters,
    /// Last reading: measured time (latency removed), raw speed, raw odometer.
    last: Option<(f64, Option<f64>, Option<f64>)>,
    lost: bool,
    fresh: bool,
    failing_since: Option<f64>,
    passing_since: Option<f64>,
    outvoted: bool,
    slipping: bool,
    /// Since when an encoder runs faster than the absolute sensors.
    excess_since: Option<f64>,
    /// Since when an encoder agrees with the absolute sensors.
    agree_since: Option<f64>,
    /// An encoder's recent raw odometer `(t_s, odo)`, to compare its speed with absolute
    /// readings at their own (latency-corrected) time.
    recent: VecDeque<(f64, f64)>,
    /// Smoothed excess of the scaled encoder speed over the absolute readings, m/s.
    excess_mps: Option<f64>,
    /// Least squares of `z ≈ scale · v` with forgetting: `Σ z·v`, `Σ v²`.
    szv: f64,
    svv: f64,
    scale: f64,
    /// The raw encoder odometer the fused odometer has used up to.
    odo_used_m: Option<f64>,
    /// The time of the last pair for the scale.
    scale_t_s: Option<f64>,
}

impl SensorState {
    fn speed_scaled(&self) -> Option<f64> {
        self.last.and_then(|(_, v, _)| v).map(|v| v * self.scale)
    }

    /// The raw odometer at `t_s`, extrapolated at the last speed for at most the timeout.
    fn odometer_at(&self, t_s: f64) -> Option<f64> {
        let (t0, v, odo) = self.last?;
        let odo = odo?;
        let dt = (t_s - t0).clamp(0.0, self.config.timeout_s);
        Some(odo + v.unwrap_or(0.0).max(0.0) * dt)
    }

    fn usable(&self) -> bool {
        self.fresh && !self.outvoted && !self.slipping && self.failing_since.is_none()
    }
}

/// One speed and a non-decreasing odometer from several sensors; see the [module](self) docs.
///
/// ```
/// use sflm_control::fusion::{FusionConfig, SensorConfig, SpeedFusion};
/// use sflm_control::{SensorEvent, SensorMessage, SpeedReading, SpeedSource};
///
/// let mut fusion = SpeedFusion::new(FusionConfig::default(), vec![SensorConfig::encoder("enc")], None)?;
/// for k in 0..=10 {
///     let t_s = k as f64 * 0.1;
///     let reading = SpeedReading { t_s, speed_mps: Some(2.0), odometer_m: Some(2.0 * t_s), fix: None };
///     fusion.push(SensorMessage { sensor: 0, t_s, event: SensorEvent::Reading(reading) });
/// }
/// fusion.at(0.0)?;
/// let s = fusion.at(1.0)?;
/// assert!((s.odometer_m - 2.0).abs() < 1e-9 && s.speed_mps == 2.0);
/// # Ok::<(), sflm_control::SourceError>(())
/// ```
#[derive(Debug)]
pub struct SpeedFusion {
    config: FusionConfig,
    sensors: Vec<SensorState>,
    rx: Option<Receiver<SensorMessage>>,
    pending: VecDeque<SensorMessage>,
    reference: SpeedFilter,
    active: ActiveSource,
    events: Vec<FusionEvent>,
    /// Last answer: time, speed, odometer.
    last: Option<(f64, f64, f64)>,
    /// Since when every fresh sensor fails the gate.
    all_failing_since: Option<f64>,
}

impl SpeedFusion {
    /// A fusion of `sensors` (sensor `i` of a [`SensorMessage`] is `sensors[i]`), fed by `rx`
    /// if given and by [`SpeedFusion::push`].
    pub fn new(
        config: FusionConfig,
        sensors: Vec<SensorConfig>,
        rx: Option<Receiver<SensorMessage>>,
    ) -> Result<Self, Error> {
        config.validate()?;
        check_range("sensors", sensors.len() as f64, 1.0, 64.0)?;
        for s in &sensors {
            s.validate()?;
        }
        let config_scale = (config.scale_min, config.scale_max);
        let sensors = sensors
            .into_iter()
            .map(|config| SensorState {
                fresh: matches!(config.kind, SensorKind::Constant { .. }),
                counters: SensorCounters::default(),
                last: None,
                lost: false,
                failing_since: None,
                passing_since: None,
                outvoted: false,
                slipping: false,
                excess_since: None,
                agree_since: None,
                recent: VecDeque::new(),
                excess_mps: None,
                odo_used_m: None,
                scale_t_s: None,
                scale: config.scale.clamp(config_scale.0, config_scale.1),
                szv: SCALE_PRIOR * config.scale,
                svv: SCALE_PRIOR,
                config,
            })
            .collect();
        Ok(Self {
            config,
            sensors,
            rx,
            pending: VecDeque::new(),
            reference: SpeedFilter::default(),
            active: ActiveSource::None,
            events: Vec::new(),
            last: None,
            all_failing_since: None,
        })
    }

    /// Queues a message, applied once an asked time reaches its `t_s`.
    pub fn push(&mut self, msg: SensorMessage) {
        self.pending.push_back(msg);
    }

    /// The log since the last call, oldest first.
    pub fn drain_events(&mut self) -> Vec<FusionEvent> {
        std::mem::take(&mut self.events)
    }

    /// What the odometer follows now.
    pub fn active(&self) -> ActiveSource {
        self.active
    }

    /// Sensor `i`'s counts, if it exists.
    pub fn counters(&self, i: usize) -> Option<SensorCounters> {
        self.sensors.get(i).map(|s| s.counters)
    }

    /// Sensor `i`'s state, if it exists.
    pub fn status(&self, i: usize) -> Option<SensorStatus> {
        self.sensors.get(i).map(|s| SensorStatus {
            fresh: s.fresh,
            outvoted: s.outvoted,
            slipping: s.slipping,
            failing: s.failing_since.is_some(),
            scale: s.scale,
            last_speed_mps: s.speed_scaled(),
        })
    }

    /// The reference filter's speed, m/s, if it has started.
    pub fn reference_mps(&self) -> Option<f64> {
        self.reference.speed().map(|v| v.max(0.0))
    }

    fn q(&self) -> f64 {
        self.config.jerk_sigma_mps3 * self.config.jerk_sigma_mps3
    }

    fn log(&mut self, t_s: f64, sensor: Option<usize>, kind: FusionEventKind) {
        let who = |i: usize| {
            let s = &self.sensors[i].config;
            format!("{} \"{}\"", s.kind, s.name)
        };
        let name_of = |a: ActiveSource| match a {
            ActiveSource::None => "nothing".to_string(),
            ActiveSource::Encoder(i) | ActiveSource::Constant(i) => who(i),
            ActiveSource::Reference => "the GPS/optical reference".to_string(),
        };
        let what = match &kind {
            FusionEventKind::Dropped => "dropped: silent beyond its timeout or lost".to_string(),
            FusionEventKind::Restored => "restored: reading again".to_string(),
            FusionEventKind::OutVoted {
                speed_mps,
                reference_mps,
            } => {
                format!("out-voted: {speed_mps:.2} m/s against {reference_mps:.2} m/s")
            }
            FusionEventKind::Readmitted => "readmitted: agrees again".to_string(),
            FusionEventKind::SlipBegins {
                speed_mps,
                reference_mps,
            } => {
                format!("slips: {speed_mps:.2} m/s, ground {reference_mps:.2} m/s")
            }
            FusionEventKind::SlipEnds => "slip ends".to_string(),
            FusionEventKind::ActiveSource { from, to } => {
                format!("odometer now follows {} (was {})", name_of(*to), name_of(*from))
            }
            FusionEventKind::ReferenceReset { speed_mps } => {
                format!("disagreed with by every sensor: the reference restarts at {speed_mps:.2} m/s")
            }
            FusionEventKind::DeviceRejected { reason } => format!("input rejected: {reason}"),
            FusionEventKind::DeviceLost { reason } => format!("device lost: {reason}"),
            FusionEventKind::DeviceRestored => "device back".to_string(),
            FusionEventKind::BadReading { reason } => format!("reading dropped: {reason}"),
        };
        let text = match sensor {
            Some(i) => format!("t = {t_s:.3} s: {} {what}", who(i)),
            None => format!("t = {t_s:.3} s: {what}"),
        };
        self.events.push(FusionEvent {
            t_s,
            sensor,
            kind,
            text,
        });
    }

    fn apply(&mut self, msg: SensorMessage) {
        let i = msg.sensor;
        let Some(s) = self.sensors.get_mut(i) else {
            return;
        };
        if let SensorKind::Constant { .. } = s.config.kind {
            return;
        }
        let t = msg.t_s;
        match msg.event {
            SensorEvent::Reading(r) => self.reading(i, t, r),
            SensorEvent::Rejected { reason } => {
                s.counters.rejected += 1;
                self.log(t, Some(i), FusionEventKind::DeviceRejected { reason });
            }
            SensorEvent::Lost { reason } => {
                s.counters.lost += 1;
                s.lost = true;
                self.log(t, Some(i), FusionEventKind::DeviceLost { reason });
            }
            SensorEvent::Restored => {
                s.counters.restored += 1;
                s.lost = false;
                self.log(t, Some(i), FusionEventKind::DeviceRestored);
            }
        }
    }

    fn bad(&mut self, i: usize, t_s: f64, reason: String) {
        self.sensors[i].counters.bad += 1;
        self.log(t_s, Some(i), FusionEventKind::BadReading { reason });
    }

    fn reading(&mut self, i: usize, t_msg: f64, r: SpeedReading) {
        let q = self.q();
        let cfg = self.config;
        let s = &mut self.sensors[i];
        s.counters.readings += 1;
        let tm = r.t_s - s.config.latency_s;
        let finite = |x: Option<f64>| x.is_none_or(f64::is_finite);
        if !tm.is_finite() || !finite(r.speed_mps) || !finite(r.odometer_m) {
            return self.bad(i, t_msg, "not finite".into());
        }
        if let Some((t0, _, odo0)) = s.last {
            if tm < t0 {
                return self.bad(
                    i,
                    t_msg,
                    format!("measured at {tm:.3} s, before its previous {t0:.3} s"),
                );
            }
            if let (Some(a), Some(b)) = (odo0, r.odometer_m)
                && b < a
            {
                return self.bad(i, t_msg, format!("odometer went back from {a:.3} m to {b:.3} m"));
            }
        }
        let s = &mut self.sensors[i];
        // A reading without a speed still moves an encoder's odometer: the speed is then the
        // odometer's rate since the previous one.
        let speed = r
            .speed_mps
            .map(|v| v.max(0.0))
            .or_else(|| match (s.last, r.odometer_m) {
                (Some((t0, _, Some(a))), Some(b)) if tm > t0 => Some((b - a) / (tm - t0)),
                _ => None,
            });
        s.last = Some((tm, speed, r.odometer_m));
        let Some(v) = speed else { return };
        let z = v * s.scale;
        let (kind, noise) = (s.config.kind, s.config.noise_mps);
        let rn = noise * noise;
        let pass = match self.reference.predict(tm, q) {
            None => true,
            Some((vh, p)) => (z - vh).abs() <= cfg.tolerance_abs_mps + cfg.tolerance_rel * vh.abs() + 2.0 * p.sqrt(),
        };
        // Out-voting needs a voter: with no other sensor fresh and agreeing, the filter is
        // what lags (a lone sensor, or every other one out), so it restarts at this reading.
        let voters = self
            .sensors
            .iter()
            .enumerate()
            .any(|(j, o)| j != i && o.usable() && !matches!(o.config.kind, SensorKind::Constant { .. }));
        if !pass && !voters {
            self.reference.reset(tm, z, rn);
            self.log(t_msg, Some(i), FusionEventKind::ReferenceReset { speed_mps: z });
        }
        let pass = pass || !voters;
        let s = &mut self.sensors[i];
        if pass {
            s.failing_since = None;
            s.passing_since.get_or_insert(tm);
            if !s.outvoted && !s.slipping {
                s.counters.accepted += 1;
                self.reference.update(tm, z, rn, q);
                if kind.is_absolute() {
                    self.compare(tm, z);
                }
            }
        } else {
            s.counters.gated += 1;
            s.passing_since = None;
            s.failing_since.get_or_insert(tm);
        }
        if kind == SensorKind::Encoder
            && let Some(odo) = r.odometer_m
        {
            let s = &mut self.sensors[i];
            s.recent.push_back((tm, odo));
            while s.recent.front().is_some_and(|&(t0, _)| tm - t0 > RECENT_S) {
                s.recent.pop_front();
            }
        }
    }

    /// An accepted absolute reading `z` of the time `t_s` against every encoder's speed at
    /// that time: the slow slip test and the scale.
    fn compare(&mut self, t_s: f64, z: f64) {
        let cfg = self.config;
        for j in 0..self.sensors.len() {
            let s = &mut self.sensors[j];
            if s.config.kind != SensorKind::Encoder {
                continue;
            }
            let Some(v) = slope_at(&s.recent, t_s) else { continue };
            // Smoothed over a few readings (α = 0.3: about 0.6 s at 5 Hz) against GPS noise.
            // The onset is decided on the smoothed excess, the end on each pair: a slip ends
            // as abruptly as it starts, and the smoothing would hold it a second longer.
            let now = v * s.scale - z;
            let e = s.excess_mps.map_or(now, |p| p + 0.3 * (now - p));
            let limit = cfg.slip_rel * z + cfg.slip_abs_mps;
            s.excess_mps = Some(if now <= limit { e.min(now) } else { e });
            if e > limit {
                s.excess_since.get_or_insert(t_s);
            } else {
                s.excess_since = None;
            }
            if now > limit {
                s.agree_since = None;
            } else {
                s.agree_since.get_or_insert(t_s);
            }
            // The scale: least squares of z = scale · v, forgetting with scale_time_s, over
            // pairs at speed while the encoder is in use, from the configured scale weighing
            // SCALE_PRIOR. An over-count beyond the slip limit is not learnt: it is a slip
            // until it lasts (and a calibration that far off is reported as one).
            let prev = s.scale_t_s.replace(t_s);
            if !s.usable() || v < cfg.scale_min_speed_mps || z < cfg.scale_min_speed_mps || now > limit || e > limit {
                continue;
            }
            let forget = prev.map_or(1.0, |t0| (-(t_s - t0).max(0.0) / cfg.scale_time_s).exp());
            s.szv = forget * s.szv + z * v;
            s.svv = forget * s.svv + v * v;
            s.scale = (s.szv / s.svv).clamp(cfg.scale_min, cfg.scale_max);
        }
    }

    /// Freshness, out-voting, slip and the reset, at `t_s`.
    fn update_states(&mut self, t_s: f64) {
        let cfg = self.config;
        let q = self.q();
        let v_ref = self.reference.predict(t_s, q).map(|(v, _)| v);
        let abs_fresh = self.sensors.iter().any(|o| o.config.kind.is_absolute() && o.usable());
        for i in 0..self.sensors.len() {
            let s = &self.sensors[i];
            if let SensorKind::Constant { .. } = s.config.kind {
                continue;
            }
            let fresh = !s.lost && s.last.is_some_and(|(t0, _, _)| t_s - t0 <= s.config.timeout_s);
            if fresh != s.fresh {
                self.sensors[i].fresh = fresh;
                let kind = if fresh {
                    FusionEventKind::Restored
                } else {
                    FusionEventKind::Dropped
                };
                self.log(t_s, Some(i), kind);
            }
            let s = &self.sensors[i];
            let speed = s.speed_scaled().unwrap_or(0.0);
            let reference_mps = v_ref.unwrap_or(0.0);
            if !s.outvoted && !s.slipping && s.failing_since.is_some_and(|f| t_s - f >= cfg.outvote_s) {
                let encoder_fast = s.config.kind == SensorKind::Encoder && speed > reference_mps;
                let s = &mut self.sensors[i];
                if encoder_fast {
                    s.slipping = true;
                    s.counters.slips += 1;
                    self.log(
                        t_s,
                        Some(i),
                        FusionEventKind::SlipBegins {
                            speed_mps: speed,
                            reference_mps,
                        },
                    );
                } else {
                    s.outvoted = true;
                    s.counters.outvoted += 1;
                    self.log(
                        t_s,
                        Some(i),
                        FusionEventKind::OutVoted {
                            speed_mps: speed,
                            reference_mps,
                        },
                    );
                }
            }
            // The slow slip test against the absolute readings (see `compare`).
            let s = &mut self.sensors[i];
            if !abs_fresh {
                // Nothing to compare with: the test is void, and agreement is not required.
                s.excess_since = None;
                s.agree_since.get_or_insert(t_s);
            } else if let Some(since) = s.excess_since
                && !s.slipping
                && t_s - since >= cfg.slip_confirm_s
            {
                s.slipping = true;
                s.counters.slips += 1;
                let excess = s.excess_mps.unwrap_or(0.0);
                self.log(
                    t_s,
                    Some(i),
                    FusionEventKind::SlipBegins {
                        speed_mps: speed,
                        reference_mps: speed - excess,
                    },
                );
            }
            let s = &mut self.sensors[i];
            let passing = s.passing_since.is_some_and(|p| t_s - p >= cfg.slip_release_s);
            let agreeing = s.agree_since.is_some_and(|a| t_s - a >= cfg.slip_release_s);
            if s.slipping && passing && agreeing {
                s.slipping = false;
                s.excess_mps = None;
                s.excess_since = None;
                self.log(t_s, Some(i), FusionEventKind::SlipEnds);
            } else if s.outvoted && s.passing_since.is_some_and(|p| t_s - p >= cfg.restore_s) {
                s.outvoted = false;
                self.log(t_s, Some(i), FusionEventKind::Readmitted);
            }
        }
        // Every fresh sensor failing: the filter is what is wrong (a real change of speed
        // faster than it allows, or a start from a wrong sensor). Restart at the median.
        let fresh: Vec<usize> = (0..self.sensors.len())
            .filter(|&i| {
                let s = &self.sensors[i];
                s.fresh && !matches!(s.config.kind, SensorKind::Constant { .. }) && s.speed_scaled().is_some()
            })
            .collect();
        let all_failing = !fresh.is_empty()
            && fresh.iter().all(|&i| {
                let s = &self.sensors[i];
                s.failing_since.is_some() || s.outvoted || s.slipping
            });
        if !all_failing {
            self.all_failing_since = None;
            return;
        }
        let since = *self.all_failing_since.get_or_insert(t_s);
        if t_s - since < cfg.reset_s {
            return;
        }
        let mut votes: Vec<(f64, f64)> = fresh
            .iter()
            .filter_map(|&i| {
                self.sensors[i]
                    .speed_scaled()
                    .map(|v| (v, self.sensors[i].config.weight))
            })
            .collect();
        let v = weighted_median(&mut votes);
        let r = fresh
            .iter()
            .map(|&i| self.sensors[i].config.noise_mps.powi(2))
            .fold(f64::INFINITY, f64::min);
        self.reference.reset(t_s, v, r);
        for &i in &fresh {
            let s = &mut self.sensors[i];
            s.failing_since = None;
            s.passing_since = Some(t_s);
            s.outvoted = false;
            s.slipping = false;
        }
        self.all_failing_since = None;
        self.log(t_s, None, FusionEventKind::ReferenceReset { speed_mps: v });
    }

    fn choose(&self) -> ActiveSource {
        let best = |pred: &dyn Fn(&SensorState) -> bool| {
            self.sensors
                .iter()
                .enumerate()
                .filter(|(_, s)| pred(s))
                .max_by(|a, b| a.1.config.weight.total_cmp(&b.1.config.weight))
                .map(|(i, _)| i)
        };
        if let Some(i) = best(&|s| s.config.kind == SensorKind::Encoder && s.usable() && s.last.is_some()) {
            return ActiveSource::Encoder(i);
        }
        if self.reference.is_some() && best(&|s| s.config.kind.is_absolute() && s.usable()).is_some() {
            return ActiveSource::Reference;
        }
        match best(&|s| matches!(s.config.kind, SensorKind::Constant { .. })) {
            Some(i) => ActiveSource::Constant(i),
            None => ActiveSource::None,
        }
    }

    fn no_speed(&self, t_s: f64) -> SourceError {
        let mut why = Vec::new();
        for s in &self.sensors {
            let state = if s.last.is_none() {
                "no reading yet"
            } else if !s.fresh {
                "silent beyond its timeout or lost"
            } else if s.slipping {
                "slipping"
            } else if s.outvoted {
                "out-voted"
            } else {
                "disagreeing with the others"
            };
            why.push(format!("{} \"{}\": {state}", s.config.kind, s.config.name));
        }
        Box::new(NoSpeed {
            t_s,
            reason: why.join("; "),
        })
    }
}

/// How long an encoder's raw speeds are kept for the pairs, seconds (GPS latency up to 5 s
/// is checked in [`SensorConfig`]; later readings simply find no pair).
const RECENT_S: f64 = 3.0;

/// Half the window of the encoder's speed at an absolute reading's time, seconds.
const SLOPE_HALF_S: f64 = 0.1;

/// The odometer at `t_s` interpolated in `(t, odo)` samples (`None` outside them).
fn odo_at(recent: &VecDeque<(f64, f64)>, t_s: f64) -> Option<f64> {
    let i = recent.partition_point(|&(t, _)| t < t_s);
    let &(t1, o1) = recent.get(i)?;
    if t1 == t_s {
        return Some(o1);
    }
    let &(t0, o0) = recent.get(i.checked_sub(1)?)?;
    Some(o0 + (o1 - o0) * (t_s - t0) / (t1 - t0))
}

/// The encoder's speed at `t_s`: the odometer's slope over `t_s − h_back ..= t_s + h_fwd`,
/// each up to [`SLOPE_HALF_S`] as far as the samples reach (together at least 40 ms; a time
/// up to 50 ms past the last sample is taken as the last). Centred where the samples allow,
/// so that it does not lag in an acceleration as the speed of the last tick intervals does; a
/// reading without latency has no samples after it, and its window lags by half.
fn slope_at(recent: &VecDeque<(f64, f64)>, t_s: f64) -> Option<f64> {
    let (&(first, _), &(last, _)) = (recent.front()?, recent.back()?);
    if t_s > last + 0.05 {
        return None;
    }
    let t_s = t_s.min(last);
    let (back, fwd) = (SLOPE_HALF_S.min(t_s - first), SLOPE_HALF_S.min(last - t_s));
    let h = back.min(fwd);
    let (back, fwd) = if h >= 0.02 { (h, h) } else { (back, fwd) };
    if back + fwd < 0.04 {
        return None;
    }
    Some((odo_at(recent, t_s + fwd)? - odo_at(recent, t_s - back)?) / (back + fwd))
}

/// The weighted median of `(value, weight)` (the lower one at a tie); 0 if empty.
fn weighted_median(votes: &mut [(f64, f64)]) -> f64 {
    votes.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = votes.iter().map(|v| v.1).sum();
    let mut acc = 0.0;
    for &(v, w) in votes.iter() {
        acc += w;
        if acc >= total / 2.0 {
            return v;
        }
    }
    0.0
}

impl SpeedSource for SpeedFusion {
    /// Speed and odometer at `t_s`; a time before the previous one is answered with the
    /// previous sample (the odometer does not go back).
    fn at(&mut self, t_s: f64) -> Result<SpeedSample, SourceError> {
        if let Some((t0, v, odo)) = self.last
            && t_s < t0
        {
            return Ok(SpeedSample {
                speed_mps: v,
                odometer_m: odo,
            });
        }
        if let Some(rx) = &self.rx {
            while let Ok(m) = rx.try_recv() {
                self.pending.push_back(m);
            }
        }
        while self.pending.front().is_some_and(|m| m.t_s <= t_s) {
            if let Some(m) = self.pending.pop_front() {
                self.apply(m);
            }
        }
        self.update_states(t_s);
        let active = self.choose();
        if active != self.active {
            let from = self.active;
            self.active = active;
            self.log(t_s, None, FusionEventKind::ActiveSource { from, to: active });
        }
        if active == ActiveSource::None {
            return Err(self.no_speed(t_s));
        }
        let q = self.q();
        let v_ref = self.reference.predict(t_s, q).map(|(v, _)| v.max(0.0));
        // Every encoder's used odometer follows its own while it is not the source, so a
        // switch to it counts only what comes after.
        let mut enc_step = None;
        for (i, s) in self.sensors.iter_mut().enumerate() {
            let Some(now) = s.odometer_at(t_s) else { continue };
            let used = s.odo_used_m.unwrap_or(now);
            if active == ActiveSource::Encoder(i) {
                enc_step = Some((s.speed_scaled().unwrap_or(0.0), (now - used).max(0.0) * s.scale));
            }
            s.odo_used_m = Some(used.max(now));
        }
        let (speed, step) = match active {
            ActiveSource::None => (0.0, 0.0),
            ActiveSource::Encoder(_) => enc_step.unwrap_or((0.0, 0.0)),
            ActiveSource::Reference => {
                let v = v_ref.unwrap_or(0.0);
                let dt = self.last.map_or(0.0, |(t0, _, _)| t_s - t0);
                let v0 = self.last.map_or(v, |(_, v0, _)| v0);
                (v, 0.5 * (v + v0) * dt)
            }
            ActiveSource::Constant(i) => {
                let v = match self.sensors[i].config.kind {
                    SensorKind::Constant { speed_mps } => speed_mps,
                    _ => 0.0,
                };
                (v, v * self.last.map_or(0.0, |(t0, _, _)| t_s - t0))
            }
        };
        let odo = self.last.map_or(0.0, |(_, _, o)| o) + step.max(0.0);
        let speed = speed.max(0.0);
        self.last = Some((t_s, speed, odo));
        Ok(SpeedSample {
            speed_mps: speed,
            odometer_m: odo,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(sensor: usize, t_s: f64, speed: Option<f64>, odo: Option<f64>) -> SensorMessage {
        SensorMessage {
            sensor,
            t_s,
            event: SensorEvent::Reading(SpeedReading {
                t_s,
                speed_mps: speed,
                odometer_m: odo,
                fix: None,
            }),
        }
    }

    fn fusion(sensors: Vec<SensorConfig>) -> SpeedFusion {
        SpeedFusion::new(FusionConfig::default(), sensors, None).unwrap()
    }

    fn kinds(f: &mut SpeedFusion) -> Vec<(Option<usize>, FusionEventKind)> {
        f.drain_events().into_iter().map(|e| (e.sensor, e.kind)).collect()
    }

    /// Encoder (sensor 0) at `v_enc(t)` integrated, GPS (sensor 1) at the true `v(t)`, every
    /// 10 ms and 200 ms; asks every 20 ms; returns the fused odometer at the end.
    fn drive(
        f: &mut SpeedFusion,
        t_end: f64,
        v: &dyn Fn(f64) -> f64,
        v_enc: &dyn Fn(f64) -> f64,
        mut each: impl FnMut(f64, &SpeedSample, &SpeedFusion),
    ) -> f64 {
        let (mut enc, mut k, mut last) = (0.0, 0, 0.0);
        while (k as f64) * 0.01 <= t_end + 1e-9 {
            let t = k as f64 * 0.01;
            if k > 0 {
                enc += 0.01 * v_enc(t - 0.005);
            }
            f.push(reading(0, t, Some(v_enc(t)), Some(enc)));
            if k % 20 == 0 {
                f.push(reading(1, t, Some(v(t)), None));
            }
            if k % 2 == 0 {
                let s = f.at(t).unwrap();
                each(t, &s, f);
                last = s.odometer_m;
            }
            k += 1;
        }
        last
    }

    #[test]
    fn an_encoder_alone_gives_its_increments_and_extrapolates_boundedly() {
        let mut f = fusion(vec![SensorConfig::encoder("enc")]);
        f.push(reading(0, 0.0, Some(2.0), Some(10.0)));
        f.push(reading(0, 0.1, Some(2.0), Some(10.2)));
        assert_eq!(f.at(0.0).unwrap().odometer_m, 0.0);
        assert!((f.at(0.1).unwrap().odometer_m - 0.2).abs() < 1e-12);
        // Between readings at the last speed, at most for the timeout (0.5 s) …
        assert!((f.at(0.3).unwrap().odometer_m - 0.6).abs() < 1e-12);
        // … and a reading that shows it overshot holds the odometer, never takes it back.
        f.push(reading(0, 0.35, Some(0.0), Some(10.5)));
        let s = f.at(0.4).unwrap();
        assert!((s.odometer_m - 0.6).abs() < 1e-12 && s.speed_mps == 0.0, "{s:?}");
        assert!((f.at(0.5).unwrap().odometer_m - 0.6).abs() < 1e-12);
        // A time before the last one is answered with the last sample.
        assert!((f.at(0.1).unwrap().odometer_m - 0.6).abs() < 1e-12);
        assert_eq!(f.active(), ActiveSource::Encoder(0));
    }

    #[test]
    fn a_silent_sensor_drops_out_and_no_sensor_is_no_speed() {
        let mut f = fusion(vec![SensorConfig::encoder("enc")]);
        let e = f.at(0.0).unwrap_err();
        assert!(e.downcast_ref::<NoSpeed>().is_some(), "{e}");
        assert!(e.to_string().contains("no reading yet"), "{e}");
        f.push(reading(0, 0.0, Some(1.0), Some(0.0)));
        f.at(0.0).unwrap();
        let e = f.at(0.6).unwrap_err();
        assert!(e.to_string().contains("silent beyond its timeout"), "{e}");
        let ev = kinds(&mut f);
        assert!(ev.contains(&(Some(0), FusionEventKind::Dropped)), "{ev:?}");
        f.push(reading(0, 0.7, Some(1.0), Some(0.7)));
        let s = f.at(0.7).unwrap();
        // Back, and the encoder's own odometer covers the silence.
        assert!((s.odometer_m - 0.7).abs() < 1e-9, "{s:?}");
        assert!(kinds(&mut f).contains(&(Some(0), FusionEventKind::Restored)));
    }

    #[test]
    fn messages_wait_for_their_time_and_come_through_the_channel() {
        let (tx, rx) = std::sync::mpsc::channel();
        let mut f = SpeedFusion::new(FusionConfig::default(), vec![SensorConfig::encoder("enc")], Some(rx)).unwrap();
        tx.send(reading(0, 0.0, Some(1.0), Some(0.0))).unwrap();
        tx.send(reading(0, 1.0, Some(1.0), Some(1.0))).unwrap();
        // The second is not applied at 0.5 s: the fusion does not know the future.
        assert!((f.at(0.5).unwrap().odometer_m - 0.0).abs() < 1e-12);
        assert_eq!(f.counters(0).unwrap().readings, 1);
        assert!((f.at(1.0).unwrap().odometer_m - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_gps_alone_integrates_its_speed_shifted_by_its_latency() {
        let mut gps = SensorConfig::gps("gps");
        gps.latency_s = 0.2;
        let mut f = fusion(vec![gps]);
        for k in 0..=10 {
            f.push(reading(0, 0.2 + k as f64 * 0.2, Some(1.5), None));
        }
        f.at(0.2).unwrap();
        let s = f.at(2.2).unwrap();
        assert!(
            (s.odometer_m - 3.0).abs() < 1e-9 && (s.speed_mps - 1.5).abs() < 1e-9,
            "{s:?}"
        );
        assert_eq!(f.active(), ActiveSource::Reference);
        // The reading stamped 0.2 s described 0.0 s.
        assert_eq!(f.sensors[0].last.map(|l| l.0), Some(2.0));
    }

    #[test]
    fn of_three_sensors_the_one_that_disagrees_is_outvoted() {
        let mut f = fusion(vec![
            SensorConfig::encoder("enc"),
            SensorConfig::gps("gps"),
            SensorConfig::optical("cam"),
        ]);
        for k in 0..=300 {
            let t = k as f64 * 0.01;
            f.push(reading(0, t, Some(2.0), Some(2.0 * t)));
            if k % 20 == 0 {
                f.push(reading(1, t, Some(2.0), None));
            }
            if k % 5 == 0 {
                f.push(reading(2, t, Some(if t > 1.0 { 2.6 } else { 2.0 }), None));
            }
            let s = f.at(t).unwrap();
            assert!((s.odometer_m - 2.0 * t).abs() < 1e-9);
        }
        let ev = kinds(&mut f);
        assert!(
            ev.iter()
                .any(|e| e.0 == Some(2) && matches!(e.1, FusionEventKind::OutVoted { .. })),
            "{ev:?}"
        );
        assert!(f.status(2).unwrap().outvoted && !f.status(0).unwrap().outvoted);
        assert_eq!(f.counters(2).unwrap().outvoted, 1);
        assert!(f.counters(2).unwrap().gated >= 1);
    }

    #[test]
    fn an_encoder_step_is_slip_and_the_gps_carries_the_odometer_until_it_ends() {
        let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::gps("gps")]);
        let mut gps = SensorConfig::gps("gps");
        gps.latency_s = 0.0;
        f.sensors[1].config = gps;
        let slip = |t: f64| if (2.0..4.0).contains(&t) { 1.15 } else { 1.0 };
        let mut slipping_seen = false;
        let odo = drive(&mut f, 6.0, &|_| 2.0, &|t| 2.0 * slip(t), |t, s, f| {
            if (2.3..3.9).contains(&t) {
                slipping_seen |= f.status(0).unwrap().slipping;
                assert_eq!(f.active(), ActiveSource::Reference, "t {t}");
            }
            assert!((s.odometer_m - 2.0 * t).abs() < 0.02, "t {t}: {s:?}");
        });
        assert!(slipping_seen);
        assert!((odo - 12.0).abs() < 0.02, "{odo}");
        let ev = kinds(&mut f);
        let slip_begins = ev
            .iter()
            .filter(|e| matches!(e.1, FusionEventKind::SlipBegins { .. }))
            .count();
        assert_eq!(slip_begins, 1, "{ev:?}");
        assert!(ev.contains(&(Some(0), FusionEventKind::SlipEnds)), "{ev:?}");
        assert_eq!(f.active(), ActiveSource::Encoder(0));
    }

    #[test]
    fn a_slip_too_small_for_the_gate_is_caught_against_the_gps() {
        // 12 % at 1 m/s is 0.12 m/s: inside the gate (0.08 + 0.05 + the filter's spread),
        // beyond the slip test (0.05 + 5 %).
        let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::gps("gps")]);
        f.sensors[1].config.latency_s = 0.0;
        let mut first = None;
        drive(
            &mut f,
            5.0,
            &|_| 1.0,
            &|t| if t >= 2.0 { 1.12 } else { 1.0 },
            |t, _, f| {
                if first.is_none() && f.status(0).unwrap().slipping {
                    first = Some(t);
                }
            },
        );
        // The smoothed excess needs about five fixes to pass 0.10 m/s, then slip_confirm_s.
        let t = first.expect("slip flagged");
        assert!((2.0..4.5).contains(&t), "{t}");
        assert_eq!(f.counters(0).unwrap().slips, 1);
    }

    #[test]
    fn the_encoder_scale_follows_the_gps_slowly_and_within_bounds() {
        let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::gps("gps")]);
        f.sensors[1].config.latency_s = 0.0;
        // A wrong ticks_per_m: the encoder reads 4 % short; within the gate and the slip test.
        drive(&mut f, 120.0, &|_| 2.0, &|_| 1.92, |_, _, _| {});
        let scale = f.status(0).unwrap().scale;
        assert!((scale - 2.0 / 1.92).abs() < 0.005, "{scale}");
        // Learnt slowly: after 1 s it has moved less than a fifth of the way.
        let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::gps("gps")]);
        f.sensors[1].config.latency_s = 0.0;
        drive(&mut f, 1.0, &|_| 2.0, &|_| 1.92, |_, _, _| {});
        assert!(f.status(0).unwrap().scale < 1.0 + 0.2 * (2.0 / 1.92 - 1.0));
        // Bounded: never beyond scale_max, whatever the GPS says.
        let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::gps("gps")]);
        f.sensors[1].config.latency_s = 0.0;
        f.config.tolerance_rel = 1.0;
        f.config.slip_rel = 1.0;
        drive(&mut f, 200.0, &|_| 2.0, &|_| 1.0, |_, _, _| {});
        assert!(f.status(0).unwrap().scale <= 1.25 + 1e-12);
    }

    #[test]
    fn backend_events_are_counted_and_a_lost_device_drops_at_once() {
        let mut f = fusion(vec![SensorConfig::encoder("enc")]);
        f.push(reading(0, 0.0, Some(1.0), Some(0.0)));
        f.at(0.0).unwrap();
        let ev = |event| SensorMessage {
            sensor: 0,
            t_s: 0.05,
            event,
        };
        f.push(ev(SensorEvent::Rejected {
            reason: "bad edge".into(),
        }));
        f.push(ev(SensorEvent::Lost {
            reason: "chip gone".into(),
        }));
        assert!(f.at(0.1).is_err());
        f.push(SensorMessage {
            sensor: 0,
            t_s: 0.2,
            event: SensorEvent::Restored,
        });
        f.push(reading(0, 0.2, Some(1.0), Some(0.2)));
        assert!(f.at(0.2).is_ok());
        let c = f.counters(0).unwrap();
        assert_eq!((c.rejected, c.lost, c.restored, c.readings), (1, 1, 1, 2));
        let log = f.drain_events();
        let text: Vec<&str> = log.iter().map(|e| e.text.as_str()).collect();
        assert!(
            text.contains(&"t = 0.050 s: encoder \"enc\" input rejected: bad edge"),
            "{text:?}"
        );
        assert!(text.iter().any(|t| t.contains("device lost: chip gone")), "{text:?}");
        assert!(log.iter().any(|e| e.kind == FusionEventKind::Dropped));
    }

    #[test]
    fn bad_readings_are_dropped_and_counted() {
        let mut f = fusion(vec![SensorConfig::encoder("enc")]);
        f.push(reading(0, 0.1, Some(1.0), Some(1.0)));
        f.push(reading(0, 0.05, Some(1.0), Some(1.1)));
        f.push(reading(0, 0.15, Some(1.0), Some(0.5)));
        f.push(reading(0, 0.16, Some(f64::NAN), Some(1.2)));
        f.push(reading(0, 0.2, Some(-3.0), Some(1.1)));
        let s = f.at(0.2).unwrap();
        assert_eq!(f.counters(0).unwrap().bad, 3);
        // A negative speed reads as zero.
        assert_eq!(s.speed_mps, 0.0);
    }

    #[test]
    fn when_every_sensor_disagrees_with_the_filter_it_restarts() {
        let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::gps("gps")]);
        f.sensors[1].config.latency_s = 0.0;
        // Both jump together to 3 m/s: a real change the filter does not allow at once.
        drive(
            &mut f,
            4.0,
            &|t| if t < 1.0 { 1.0 } else { 3.0 },
            &|t| if t < 1.0 { 1.0 } else { 3.0 },
            |_, _, _| {},
        );
        let ev = kinds(&mut f);
        assert!(
            ev.iter().any(|e| matches!(e.1, FusionEventKind::ReferenceReset { .. })),
            "{ev:?}"
        );
        assert_eq!(f.active(), ActiveSource::Encoder(0));
        assert!((f.reference_mps().unwrap() - 3.0).abs() < 0.05);
    }

    #[test]
    fn a_constant_is_the_last_resort() {
        let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::constant("fixed", 1.0)]);
        assert_eq!(f.at(0.0).unwrap().speed_mps, 1.0);
        assert_eq!(f.active(), ActiveSource::Constant(1));
        f.at(0.5).unwrap();
        // The encoder's first reading: it knows nothing before, so the interval since the
        // last answer adds nothing; from then on its increments count.
        f.push(reading(0, 1.0, Some(2.0), Some(0.0)));
        f.push(reading(0, 1.5, Some(2.0), Some(1.0)));
        assert!((f.at(1.0).unwrap().odometer_m - 0.5).abs() < 1e-12);
        assert!((f.at(1.5).unwrap().odometer_m - 1.5).abs() < 1e-12);
        assert_eq!(f.active(), ActiveSource::Encoder(0));
        let ev = kinds(&mut f);
        assert!(ev.iter().any(|e| e.1
            == FusionEventKind::ActiveSource {
                from: ActiveSource::Constant(1),
                to: ActiveSource::Encoder(0)
            }));
    }

    #[test]
    fn the_most_trusted_encoder_carries_the_odometer_and_the_median_is_weighted() {
        let mut a = SensorConfig::encoder("front");
        a.weight = 1.0;
        let mut f = fusion(vec![a, SensorConfig::encoder("rear")]);
        for k in 0..=10 {
            let t = k as f64 * 0.1;
            f.push(reading(0, t, Some(2.0), Some(2.0 * t)));
            f.push(reading(1, t, Some(2.0), Some(100.0 + 2.02 * t)));
        }
        f.at(0.0).unwrap();
        let s = f.at(1.0).unwrap();
        assert_eq!(f.active(), ActiveSource::Encoder(1));
        assert!((s.odometer_m - 2.02).abs() < 1e-9, "{s:?}");
        assert_eq!(weighted_median(&mut [(1.0, 2.0), (2.0, 3.0)]), 2.0);
        assert_eq!(weighted_median(&mut [(1.0, 3.0), (2.0, 2.0), (9.0, 1.0)]), 1.0);
        assert_eq!(weighted_median(&mut []), 0.0);
    }

    #[test]
    fn configurations_out_of_range_are_refused_by_name() {
        let e = SpeedFusion::new(FusionConfig::default(), vec![], None).unwrap_err();
        assert_eq!(e.to_string(), "invalid sensors 0 (expected 1 ..= 64)");
        let mut s = SensorConfig::gps("gps");
        s.timeout_s = 0.0;
        let e = SpeedFusion::new(FusionConfig::default(), vec![s], None).unwrap_err();
        assert_eq!(e.to_string(), "invalid timeout_s 0 (expected 0.01 ..= 60)");
        let c = FusionConfig {
            scale_min: 1.5,
            ..FusionConfig::default()
        };
        assert!(SpeedFusion::new(c, vec![SensorConfig::gps("g")], None).is_err());
    }
}
