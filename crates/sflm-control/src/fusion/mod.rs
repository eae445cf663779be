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
//!   two the one consistent with the history wins; a reading the acceleration bound refuses
//!   (below) fails the gate. A sensor whose readings keep failing for
//!   [`FusionConfig::outvote_s`] is out-voted (an event) and comes back after passing for
//!   [`FusionConfig::restore_s`]. If every fresh sensor fails for [`FusionConfig::reset_s`] the
//!   filter restarts at the weighted median ([`SensorConfig::weight`]) of those the bound does
//!   not refuse, if the bound admits it; a lone sensor restarts it at once at its own reading,
//!   if the bound admits that.
//! * **Acceleration bound.** The speeds reachable from the accepted readings at
//!   [`FusionConfig::max_accel_mps2`] are a band: every accepted reading narrows it to itself ±
//!   its margin (the gate's tolerance plus two [`SensorConfig::noise_mps`]), and it widens at
//!   the bound between readings, so small steps cannot add up to a faster ramp. A GPS or
//!   optical reading outside it is never taken, by the gate or by a restart: its sensor is
//!   refused (an event, [`SensorCounters::beyond_bound`]) until one of its readings lies in
//!   the band as last confirmed again (no widening for the time since), or reads a standstill
//!   once one is reachable (an emergency stop). Alone, that is the no-speed fail-safe. An
//!   encoder is not judged (it counts the wheel; its steps are slip or a stop), but its
//!   accepted readings narrow the band.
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
//!
//! # Files
//!
//! * `mod.rs` — [`SpeedFusion`]: messages in, the gate, out-voting, the reset, the choice of
//!   the odometer's source, and [`SpeedSource::at`], the tick path (every 2 ms in the loop,
//!   allocation-free once warmed up: `tests/no_alloc.rs`).
//! * `config.rs` — [`SensorKind`], [`SensorConfig`], [`FusionConfig`] and their checks.
//! * `bound.rs` — the acceleration bound's band of reachable speeds, and a reading's margin.
//! * `events.rs` — [`ActiveSource`], [`FusionEventKind`], [`FusionEvent`] and the log.
//! * `kalman.rs` — the reference filter.
//! * `sensor.rs` — [`SensorCounters`], [`SensorStatus`] and each sensor's state: freshness,
//!   an encoder's recent odometer, the slow slip test and the learnt scale.
//!
//! The files below `mod.rs` know nothing of [`SpeedFusion`].

mod bound;
mod config;
mod events;
mod kalman;
mod sensor;

#[cfg(test)]
mod tests;

use std::collections::VecDeque;
use std::sync::mpsc::Receiver;

use sflm_core::check_range;

pub use self::config::{
    DEFAULT_GPS_TIMEOUT_S, DEFAULT_MAX_ACCEL_MPS2, FusionConfig, SCALE_PRIOR, SensorConfig, SensorKind,
};
pub use self::events::{ActiveSource, FusionEvent, FusionEventKind};
pub use self::sensor::{SensorCounters, SensorStatus};

use self::bound::Envelope;
use self::events::EventLog;
use self::kalman::SpeedFilter;
use self::sensor::SensorState;
use crate::device::{NoSpeed, SensorEvent, SensorMessage, SpeedReading};
use crate::error::Error;
use crate::source::{SourceError, SpeedSample, SpeedSource};

/// Events the log holds between two drains before it grows (it keeps its room when drained):
/// a caller that drains at every tick, as the loop's speed source does, never makes it grow.
const EVENTS_RESERVED: usize = 256;

/// A reading at or below this speed, m/s, is a standstill (a GPS at rest reads up to about
/// 0.1 m/s of noise): a sensor refused by the acceleration bound comes back at a standstill
/// once one is reachable, so an emergency stop beyond the bound ends the fail-safe.
const STANDSTILL_MPS: f64 = 0.1;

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
    events: EventLog,
    /// Room for the weighted median of a reset: `(speed, weight)` of every sensor.
    votes: Vec<(f64, f64)>,
    /// Last answer: time, speed, odometer.
    last: Option<(f64, f64, f64)>,
    /// Since when every fresh sensor fails the gate.
    all_failing_since: Option<f64>,
    /// The speeds reachable under the acceleration bound since the accepted readings; `None`
    /// before the first.
    envelope: Option<Envelope>,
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
        let votes = Vec::with_capacity(sensors.len());
        let sensors = sensors.into_iter().map(|s| SensorState::new(s, &config)).collect();
        Ok(Self {
            config,
            sensors,
            rx,
            pending: VecDeque::new(),
            reference: SpeedFilter::default(),
            active: ActiveSource::None,
            events: EventLog::with_capacity(EVENTS_RESERVED),
            votes,
            last: None,
            all_failing_since: None,
            envelope: None,
        })
    }

    /// Queues a message, applied once an asked time reaches its `t_s`.
    pub fn push(&mut self, msg: SensorMessage) {
        self.pending.push_back(msg);
    }

    /// The log since the last call, oldest first.
    pub fn drain_events(&mut self) -> Vec<FusionEvent> {
        let sensors = &self.sensors;
        self.events.drain(|i| &sensors[i].config)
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
        self.sensors.get(i).map(SensorState::status)
    }

    /// The reference filter's speed, m/s, if it has started.
    pub fn reference_mps(&self) -> Option<f64> {
        self.reference.speed().map(|v| v.max(0.0))
    }

    fn q(&self) -> f64 {
        self.config.jerk_sigma_mps3 * self.config.jerk_sigma_mps3
    }

    /// Records an event; its text is written when the log is drained.
    fn log(&mut self, t_s: f64, sensor: Option<usize>, kind: FusionEventKind) {
        self.events.push(t_s, sensor, kind);
    }

    fn apply(&mut self, msg: SensorMessage) {
        let i = msg.sensor;
        let Some(s) = self.sensors.get_mut(i) else {
            return;
        };
        if s.config.kind.is_constant() {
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

    /// The band of reachable speeds narrowed by a reading `z` (margin `m`) the filter took.
    fn narrow(&mut self, t_s: f64, z: f64, m: f64) {
        let a = self.config.max_accel_mps2;
        match &mut self.envelope {
            Some(e) => e.narrow(t_s, a, z, m),
            None => self.envelope = Some(Envelope::new(t_s, z, m)),
        }
    }

    /// Whether sensor `i`'s reading `z` (margin `m`) of the time `tm` is refused by the
    /// acceleration bound: it is refused from a reading outside the reachable band until one
    /// lies in the band as last confirmed again, or reads a standstill that is reachable.
    ///
    /// An encoder is not judged: it counts the wheel itself and no one outside the machine can
    /// feed it; its jumps are slip (the slip test) or a stop (its speed falls to zero between
    /// ticks), which the bound would turn into false alarms. Its accepted readings narrow the
    /// band all the same.
    fn beyond_bound(&mut self, i: usize, t_msg: f64, tm: f64, z: f64, m: f64) -> bool {
        if self.sensors[i].config.kind == SensorKind::Encoder {
            return false;
        }
        let a = self.config.max_accel_mps2;
        let within = self.envelope.is_none_or(|e| e.admits(tm, a, z, m));
        let s = &mut self.sensors[i];
        if s.beyond_bound {
            let back = self.envelope.is_none_or(|e| e.holds(z, m)) || (z <= STANDSTILL_MPS && within);
            if back {
                s.beyond_bound = false;
                self.log(t_msg, Some(i), FusionEventKind::BackWithinBound { speed_mps: z });
            }
        } else if !within {
            s.beyond_bound = true;
            s.counters.beyond_bound += 1;
            let (lo_mps, hi_mps) = self.envelope.map_or((z, z), |e| e.reach(tm, a));
            self.log(
                t_msg,
                Some(i),
                FusionEventKind::BeyondBound {
                    speed_mps: z,
                    lo_mps,
                    hi_mps,
                    max_accel_mps2: a,
                },
            );
        }
        self.sensors[i].beyond_bound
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
        let m = bound::margin(&cfg, z, noise);
        // A reading beyond the acceleration bound is never taken, by the gate or a restart.
        let refused = self.beyond_bound(i, t_msg, tm, z, m);
        let pass = !refused
            && match self.reference.predict(tm, q) {
                None => true,
                Some((vh, p)) => {
                    (z - vh).abs() <= cfg.tolerance_abs_mps + cfg.tolerance_rel * vh.abs() + 2.0 * p.sqrt()
                }
            };
        // Out-voting needs a voter: with no other sensor fresh and agreeing, the filter is
        // what lags (a lone sensor, or every other one out), so it restarts at this reading —
        // which the bound has admitted as reachable.
        let voters = self
            .sensors
            .iter()
            .enumerate()
            .any(|(j, o)| j != i && o.usable() && !o.config.kind.is_constant());
        if !pass && !voters && !refused {
            self.reference.reset(tm, z, rn);
            self.narrow(tm, z, m);
            self.log(t_msg, Some(i), FusionEventKind::ReferenceReset { speed_mps: z });
        }
        let pass = !refused && (pass || !voters);
        let s = &mut self.sensors[i];
        if pass {
            s.failing_since = None;
            s.passing_since.get_or_insert(tm);
            if !s.outvoted && !s.slipping {
                s.counters.accepted += 1;
                self.reference.update(tm, z, rn, q);
                self.narrow(tm, z, m);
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
            self.sensors[i].remember(tm, odo);
        }
    }

    /// An accepted absolute reading `z` of the time `t_s` against every encoder's speed at
    /// that time: the slow slip test and the scale.
    fn compare(&mut self, t_s: f64, z: f64) {
        let cfg = self.config;
        for s in self.sensors.iter_mut().filter(|s| s.config.kind == SensorKind::Encoder) {
            s.compare(&cfg, t_s, z);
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
            if s.config.kind.is_constant() {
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
        self.reset_if_all_failing(t_s);
    }

    /// Every fresh sensor failing for [`FusionConfig::reset_s`]: the filter is what is wrong (a
    /// real change of speed faster than it allows, or a start from a wrong sensor). Restarts it
    /// at the sensors' weighted median. Allocates nothing: it runs at every tick.
    fn reset_if_all_failing(&mut self, t_s: f64) {
        let cfg = self.config;
        // The sensors that vote: fresh, not constant, with a speed, not refused by the bound.
        let votes = |s: &SensorState| s.fresh && !s.is_constant() && s.speed_scaled().is_some() && !s.beyond_bound;
        let all_failing = self.sensors.iter().any(votes)
            && self
                .sensors
                .iter()
                .filter(|s| votes(s))
                .all(|s| s.failing_since.is_some() || s.outvoted || s.slipping);
        if !all_failing {
            self.all_failing_since = None;
            return;
        }
        let since = *self.all_failing_since.get_or_insert(t_s);
        if t_s - since < cfg.reset_s {
            return;
        }
        self.votes.clear();
        self.votes.extend(
            self.sensors
                .iter()
                .filter(|s| votes(s))
                .filter_map(|s| s.speed_scaled().map(|v| (v, s.config.weight))),
        );
        let v = weighted_median(&mut self.votes);
        let noise = |fold: fn(f64, f64) -> f64, from: f64| {
            self.sensors
                .iter()
                .filter(|s| votes(s))
                .map(|s| s.config.noise_mps)
                .fold(from, fold)
        };
        let (r, m) = (
            noise(f64::min, f64::INFINITY).powi(2),
            bound::margin(&cfg, v, noise(f64::max, 0.0)),
        );
        // The restart respects the bound too (its voters each passed it; their median can lie
        // a margin further only in a split vote): else it waits, failing.
        if self.envelope.is_some_and(|e| !e.admits(t_s, cfg.max_accel_mps2, v, m)) {
            return;
        }
        self.reference.reset(t_s, v, r);
        self.narrow(t_s, v, m);
        for s in self.sensors.iter_mut().filter(|s| votes(s)) {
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
        match best(&|s| s.config.kind.is_constant()) {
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
            } else if s.beyond_bound {
                "refused: a reading beyond the acceleration bound, not back in agreement"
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

/// The weighted median of `(value, weight)` (the lower one at a tie); 0 if empty.
///
/// Sorted in place by an insertion sort: stable, so the order is the one a stable sort gives,
/// and it never allocates (at most 64 sensors vote).
fn weighted_median(votes: &mut [(f64, f64)]) -> f64 {
    for i in 1..votes.len() {
        let mut j = i;
        while j > 0 && votes[j - 1].0.total_cmp(&votes[j].0).is_gt() {
            votes.swap(j - 1, j);
            j -= 1;
        }
    }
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
