//! What the fusion knows of each sensor: its public [`SensorCounters`] and [`SensorStatus`],
//! and the state behind them — the last reading, freshness, the gate's history, out-voting,
//! slip, and an encoder's recent odometer and learnt scale.

use std::collections::VecDeque;

use super::config::{FusionConfig, SCALE_PRIOR, SensorConfig};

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
    /// [`SensorEvent::Rejected`](crate::SensorEvent::Rejected) from the backend.
    pub rejected: u64,
    /// [`SensorEvent::Lost`](crate::SensorEvent::Lost).
    pub lost: u64,
    /// [`SensorEvent::Restored`](crate::SensorEvent::Restored).
    pub restored: u64,
    /// Times out-voted.
    pub outvoted: u64,
    /// Slips begun.
    pub slips: u64,
    /// Times refused for a reading beyond the acceleration bound.
    pub beyond_bound: u64,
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
    /// Refused since a reading beyond the acceleration bound, until it agrees again.
    pub beyond_bound: bool,
    /// Its last reading failed the gate.
    pub failing: bool,
    /// An encoder's scale (1 for other kinds).
    pub scale: f64,
    /// Its last speed (scaled), m/s.
    pub last_speed_mps: Option<f64>,
}

/// One sensor's configuration and what the fusion knows of it.
#[derive(Debug, Clone)]
pub(super) struct SensorState {
    pub(super) config: SensorConfig,
    pub(super) counters: SensorCounters,
    /// Last reading: measured time (latency removed), raw speed, raw odometer.
    pub(super) last: Option<(f64, Option<f64>, Option<f64>)>,
    pub(super) lost: bool,
    pub(super) fresh: bool,
    pub(super) failing_since: Option<f64>,
    pub(super) passing_since: Option<f64>,
    pub(super) outvoted: bool,
    pub(super) slipping: bool,
    /// A reading beyond the acceleration bound, and none back in agreement since.
    pub(super) beyond_bound: bool,
    /// Since when an encoder runs faster than the absolute sensors.
    pub(super) excess_since: Option<f64>,
    /// Since when an encoder agrees with the absolute sensors.
    pub(super) agree_since: Option<f64>,
    /// An encoder's recent raw odometer `(t_s, odo)`, to compare its speed with absolute
    /// readings at their own (latency-corrected) time.
    pub(super) recent: VecDeque<(f64, f64)>,
    /// Smoothed excess of the scaled encoder speed over the absolute readings, m/s.
    pub(super) excess_mps: Option<f64>,
    /// Least squares of `z ≈ scale · v` with forgetting: `Σ z·v`, `Σ v²`.
    pub(super) szv: f64,
    pub(super) svv: f64,
    pub(super) scale: f64,
    /// The raw encoder odometer the fused odometer has used up to.
    pub(super) odo_used_m: Option<f64>,
    /// The time of the last pair for the scale.
    pub(super) scale_t_s: Option<f64>,
}

impl SensorState {
    pub(super) fn speed_scaled(&self) -> Option<f64> {
        self.last.and_then(|(_, v, _)| v).map(|v| v * self.scale)
    }

    /// The raw odometer at `t_s`, extrapolated at the last speed for at most the timeout.
    pub(super) fn odometer_at(&self, t_s: f64) -> Option<f64> {
        let (t0, v, odo) = self.last?;
        let odo = odo?;
        let dt = (t_s - t0).clamp(0.0, self.config.timeout_s);
        Some(odo + v.unwrap_or(0.0).max(0.0) * dt)
    }

    pub(super) fn usable(&self) -> bool {
        self.fresh && !self.outvoted && !self.slipping && !self.beyond_bound && self.failing_since.is_none()
    }

    /// A sensor as configured, nothing read yet; an encoder's starting scale is bounded to
    /// `scale_min ..= scale_max` and weighs [`SCALE_PRIOR`] in its least squares.
    pub(super) fn new(config: SensorConfig, fusion: &FusionConfig) -> Self {
        Self {
            fresh: config.kind.is_constant(),
            counters: SensorCounters::default(),
            last: None,
            lost: false,
            failing_since: None,
            passing_since: None,
            outvoted: false,
            slipping: false,
            beyond_bound: false,
            excess_since: None,
            agree_since: None,
            recent: VecDeque::new(),
            excess_mps: None,
            odo_used_m: None,
            scale_t_s: None,
            scale: config.scale.clamp(fusion.scale_min, fusion.scale_max),
            szv: SCALE_PRIOR * config.scale,
            svv: SCALE_PRIOR,
            config,
        }
    }

    /// What [`SpeedFusion::status`](crate::SpeedFusion::status) reports.
    pub(super) fn status(&self) -> SensorStatus {
        SensorStatus {
            fresh: self.fresh,
            outvoted: self.outvoted,
            slipping: self.slipping,
            beyond_bound: self.beyond_bound,
            failing: self.failing_since.is_some(),
            scale: self.scale,
            last_speed_mps: self.speed_scaled(),
        }
    }

    /// A constant speed, which takes no readings.
    pub(super) fn is_constant(&self) -> bool {
        self.config.kind.is_constant()
    }

    /// Keeps an encoder's raw odometer `odo` at `t_s` for the pairs with absolute readings,
    /// forgetting what is older than [`RECENT_S`].
    pub(super) fn remember(&mut self, t_s: f64, odo: f64) {
        self.recent.push_back((t_s, odo));
        while self.recent.front().is_some_and(|&(t0, _)| t_s - t0 > RECENT_S) {
            self.recent.pop_front();
        }
    }

    /// An accepted absolute reading `z` of the time `t_s` against this encoder's speed at that
    /// time: the slow slip test and the scale.
    pub(super) fn compare(&mut self, cfg: &FusionConfig, t_s: f64, z: f64) {
        let Some(v) = slope_at(&self.recent, t_s) else { return };
        // Smoothed over a few readings (α = 0.3: about 0.6 s at 5 Hz) against GPS noise.
        // The onset is decided on the smoothed excess, the end on each pair: a slip ends
        // as abruptly as it starts, and the smoothing would hold it a second longer.
        let now = v * self.scale - z;
        let e = self.excess_mps.map_or(now, |p| p + 0.3 * (now - p));
        let limit = cfg.slip_rel * z + cfg.slip_abs_mps;
        self.excess_mps = Some(if now <= limit { e.min(now) } else { e });
        if e > limit {
            self.excess_since.get_or_insert(t_s);
        } else {
            self.excess_since = None;
        }
        if now > limit {
            self.agree_since = None;
        } else {
            self.agree_since.get_or_insert(t_s);
        }
        // The scale: least squares of z = scale · v, forgetting with scale_time_s, over
        // pairs at speed while the encoder is in use, from the configured scale weighing
        // SCALE_PRIOR. An over-count beyond the slip limit is not learnt: it is a slip
        // until it lasts (and a calibration that far off is reported as one).
        let prev = self.scale_t_s.replace(t_s);
        if !self.usable() || v < cfg.scale_min_speed_mps || z < cfg.scale_min_speed_mps || now > limit || e > limit {
            return;
        }
        let forget = prev.map_or(1.0, |t0| (-(t_s - t0).max(0.0) / cfg.scale_time_s).exp());
        self.szv = forget * self.szv + z * v;
        self.svv = forget * self.svv + v * v;
        self.scale = (self.szv / self.svv).clamp(cfg.scale_min, cfg.scale_max);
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
