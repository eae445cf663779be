//! The fusion's log: what the odometer follows ([`ActiveSource`]), what changed
//! ([`FusionEventKind`]) and the [`FusionEvent`]s handed out by
//! [`SpeedFusion::drain_events`](crate::SpeedFusion::drain_events).
//!
//! The tick path must not allocate (`tests/no_alloc.rs`), so an event is recorded as its time,
//! sensor and kind in room reserved at set-up, and its text, which names the sensor, is written
//! when the log is drained (the sensors' names and kinds never change after set-up, so the text
//! is the one the event's moment would have given).

use super::config::SensorConfig;

/// What the odometer follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActiveSource {
    /// Nothing usable: [`NoSpeed`](crate::NoSpeed).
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
    /// A reading beyond the acceleration bound: outside the speeds reachable from the accepted
    /// readings. The sensor is refused until it agrees again ([`FusionEventKind::BackWithinBound`]).
    BeyondBound {
        /// The reading, m/s.
        speed_mps: f64,
        /// The lowest speed reachable at its time, m/s.
        lo_mps: f64,
        /// The highest, m/s.
        hi_mps: f64,
        /// The bound, m/s².
        max_accel_mps2: f64,
    },
    /// A sensor refused by the bound agrees again (or reads a reachable standstill).
    BackWithinBound {
        /// The reading, m/s.
        speed_mps: f64,
    },
    /// The backend refused input ([`SensorEvent::Rejected`](crate::SensorEvent::Rejected)).
    DeviceRejected {
        /// The backend's reason.
        reason: String,
    },
    /// The backend lost its device ([`SensorEvent::Lost`](crate::SensorEvent::Lost)).
    DeviceLost {
        /// The backend's reason.
        reason: String,
    },
    /// The backend's device is back ([`SensorEvent::Restored`](crate::SensorEvent::Restored)).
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

/// Events recorded and not yet drained: time, sensor, kind.
#[derive(Debug)]
pub(super) struct EventLog {
    pending: Vec<(f64, Option<usize>, FusionEventKind)>,
}

impl EventLog {
    /// Room for `capacity` events between two drains before the log grows.
    pub(super) fn with_capacity(capacity: usize) -> Self {
        Self {
            pending: Vec::with_capacity(capacity),
        }
    }

    /// Records `kind` at `t_s`, about `sensor` if it concerns one.
    pub(super) fn push(&mut self, t_s: f64, sensor: Option<usize>, kind: FusionEventKind) {
        self.pending.push((t_s, sensor, kind));
    }

    /// The events since the last call, oldest first, with their texts; `config_of(i)` is sensor
    /// `i`'s configuration. Keeps the room for the next ones.
    pub(super) fn drain<'a>(&mut self, config_of: impl Fn(usize) -> &'a SensorConfig) -> Vec<FusionEvent> {
        let who = |i: usize| {
            let s = config_of(i);
            format!("{} \"{}\"", s.kind, s.name)
        };
        self.pending
            .drain(..)
            .map(|(t_s, sensor, kind)| FusionEvent {
                text: text(t_s, sensor, &kind, &who),
                t_s,
                sensor,
                kind,
            })
            .collect()
    }
}

/// `t = 3.200 s: encoder "enc" slips (2.30 m/s, ground 2.00 m/s)`: the event for a person,
/// naming sensor `i` as `who(i)`.
fn text(t_s: f64, sensor: Option<usize>, kind: &FusionEventKind, who: &dyn Fn(usize) -> String) -> String {
    let name_of = |a: ActiveSource| match a {
        ActiveSource::None => "nothing".to_string(),
        ActiveSource::Encoder(i) | ActiveSource::Constant(i) => who(i),
        ActiveSource::Reference => "the GPS/optical reference".to_string(),
    };
    let what = match kind {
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
        FusionEventKind::BeyondBound {
            speed_mps,
            lo_mps,
            hi_mps,
            max_accel_mps2,
        } => format!(
            "reads {speed_mps:.2} m/s, beyond what {max_accel_mps2} m/s² allows since the accepted readings \
             ({lo_mps:.2} ..= {hi_mps:.2} m/s): refused until it agrees again"
        ),
        FusionEventKind::BackWithinBound { speed_mps } => {
            format!("agrees again at {speed_mps:.2} m/s: no longer refused by the acceleration bound")
        }
        FusionEventKind::DeviceRejected { reason } => format!("input rejected: {reason}"),
        FusionEventKind::DeviceLost { reason } => format!("device lost: {reason}"),
        FusionEventKind::DeviceRestored => "device back".to_string(),
        FusionEventKind::BadReading { reason } => format!("reading dropped: {reason}"),
    };
    match sensor {
        Some(i) => format!("t = {t_s:.3} s: {} {what}", who(i)),
        None => format!("t = {t_s:.3} s: {what}"),
    }
}
