//! What the tractor's devices exchange with the loop, without the devices: speed readings from
//! sensors (wheel encoder, GPS, the camera itself), and the nozzle states sent to valves.
//!
//! A sensor backend (in `sflm-io`) runs on its own thread and sends [`SensorMessage`]s on a
//! channel, stamped with one [`Clock`] shared with the frames; a fusion
//! ([`crate::SpeedSource`]) reads them. A valve backend is a [`NozzleSink`], called at every
//! step of the loop (frames and valve ticks) with the states to apply.

use std::time::Instant;

// `NoSpeed` lives with the other errors a source returns; re-exported here, where it always was.
pub use crate::source::NoSpeed;
use crate::source::SourceError;

/// The monotonic clock shared by the frames and the sensors: seconds since its creation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Clock {
    epoch: Instant,
}

impl Clock {
    /// A clock starting now.
    pub fn new() -> Self {
        Self { epoch: Instant::now() }
    }

    /// Seconds since the clock started.
    pub fn now_s(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    /// The clock's time of `instant` (negative before the epoch).
    pub fn at(&self, instant: Instant) -> f64 {
        match instant.checked_duration_since(self.epoch) {
            Some(d) => d.as_secs_f64(),
            None => -self.epoch.duration_since(instant).as_secs_f64(),
        }
    }
}

impl Default for Clock {
    fn default() -> Self {
        Self::new()
    }
}

/// A position on the Earth (WGS 84), from a GPS.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoFix {
    /// Latitude, degrees north.
    pub lat_deg: f64,
    /// Longitude, degrees east.
    pub lon_deg: f64,
    /// Course over ground, degrees from true north, if known.
    pub course_deg: Option<f64>,
}

/// What one sensor measured at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedReading {
    /// When it was measured, on the shared [`Clock`] (the time of reception when the sensor
    /// gives no better one), seconds.
    pub t_s: f64,
    /// Forward speed, m/s, if the sensor measures it.
    pub speed_mps: Option<f64>,
    /// The sensor's own distance travelled since it started, metres, if it measures one (a
    /// wheel encoder does; a GPS does not).
    pub odometer_m: Option<f64>,
    /// Position, if the sensor gives one.
    pub fix: Option<GeoFix>,
}

/// What a sensor backend tells the fusion.
#[derive(Debug, Clone, PartialEq)]
pub enum SensorEvent {
    /// A reading.
    Reading(SpeedReading),
    /// Input the backend refused (bad checksum, truncated sentence, garbage, an impossible
    /// jump): counted and logged, the sensor goes on.
    Rejected {
        /// Why, naming the input.
        reason: String,
    },
    /// The device went away (port closed, connection lost); the backend retries.
    Lost {
        /// Why.
        reason: String,
    },
    /// The device is back.
    Restored,
}

/// A [`SensorEvent`] from sensor number `sensor` at `t_s` on the shared [`Clock`].
#[derive(Debug, Clone, PartialEq)]
pub struct SensorMessage {
    /// Index of the sensor in the order the user listed them (`--speed-source`), from 0.
    pub sensor: usize,
    /// When the backend sent it, seconds.
    pub t_s: f64,
    /// What happened.
    pub event: SensorEvent,
}

/// What an output is for: driving valves, or keeping a record of what they were told.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputRole {
    /// It drives valves (a board, GPIO lines): while one fails, the other valve outputs get the
    /// output fail-safe.
    Valves,
    /// It only records (a CSV file, the terminal): a failure is logged and retried, and never
    /// changes what the valves are sent.
    Log,
}

impl OutputRole {
    /// `valves` or `log`.
    pub fn as_str(self) -> &'static str {
        match self {
            OutputRole::Valves => "valves",
            OutputRole::Log => "log",
        }
    }
}

/// Where nozzle states go: a valve board, GPIO lines, a log.
///
/// Called at every step of the loop, frames and valve ticks alike (every 2 ms by default),
/// with the states every nozzle is to apply from `t_s` on (0 closed, 1 open, a duty in
/// proportional mode; index 0 for nozzle 1). A sink that talks to a device sends on change and
/// as a heartbeat, so that a device can close its valves when the heartbeat stops. A sink may
/// write nothing when nothing changed, so an `Ok` alone does not prove the output works: after a
/// failure, [`crate::OutputBank`] calls [`force_next`](Self::force_next) before it retries, so
/// that the retry's `Ok` is a real write.
pub trait NozzleSink {
    /// A short name for messages (`serial:/dev/ttyUSB0`).
    fn name(&self) -> &str;
    /// Applies `states` from `t_s` on.
    fn apply(&mut self, t_s: f64, states: &[f32]) -> Result<(), SourceError>;
    /// Valves or a log; [`OutputRole::Valves`] unless the sink says otherwise.
    fn role(&self) -> OutputRole {
        OutputRole::Valves
    }
    /// Makes the next [`apply`](Self::apply) write, whatever the states (a frame, a row).
    fn force_next(&mut self) {}
    /// Opens the device, socket or file again after a failure (an unplugged board back on the
    /// same path); nothing to do by default.
    fn reopen(&mut self) -> Result<(), SourceError> {
        Ok(())
    }
}

impl<S: NozzleSink + ?Sized> NozzleSink for Box<S> {
    fn name(&self) -> &str {
        (**self).name()
    }

    fn apply(&mut self, t_s: f64, states: &[f32]) -> Result<(), SourceError> {
        (**self).apply(t_s, states)
    }

    fn role(&self) -> OutputRole {
        (**self).role()
    }

    fn force_next(&mut self) {
        (**self).force_next()
    }

    fn reopen(&mut self) -> Result<(), SourceError> {
        (**self).reopen()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_counts_from_its_creation() {
        let c = Clock::new();
        let a = c.now_s();
        let b = c.now_s();
        assert!(a >= 0.0 && b >= a);
        assert!(c.at(Instant::now()) >= b);
        let before = c.at(c.epoch - std::time::Duration::from_millis(250));
        assert!((before + 0.25).abs() < 1e-9, "{before}");
    }
}
