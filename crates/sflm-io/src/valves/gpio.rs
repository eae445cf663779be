//! One GPIO output line per nozzle, through the Linux GPIO character device (`/dev/gpiochipN`).
//!
//! The states-to-lines logic ([`GpioSink`]) works on any [`LineOutput`]; the lines of a real chip
//! ([`GpioLines`]) need the `gpio` cargo feature on Linux. Without it, [`GpioLines::open`] says how
//! to rebuild (see `gpio_enabled.rs` / `gpio_disabled.rs`).

use std::io;

use sflm_control::{NozzleSink, SourceError};

use super::error::OutputError;
use super::frame::{MAX_FRAME_NOZZLES, is_on};
use super::link::check_nozzles;

#[cfg(all(feature = "gpio", target_os = "linux"))]
#[path = "gpio_enabled.rs"]
mod imp;

#[cfg(not(all(feature = "gpio", target_os = "linux")))]
#[path = "gpio_disabled.rs"]
mod imp;

pub use imp::GpioLines;

/// Whether this build can drive GPIO lines (the `gpio` feature, on Linux).
pub const GPIO_SUPPORTED: bool = cfg!(all(feature = "gpio", target_os = "linux"));

/// A set of output lines, one per nozzle, set all at once.
pub trait LineOutput {
    /// Sets line `i` active (`true`) or inactive for every `i` of `active`.
    fn set_lines(&mut self, active: &[bool]) -> io::Result<()>;
}

impl<L: LineOutput + ?Sized> LineOutput for Box<L> {
    fn set_lines(&mut self, active: &[bool]) -> io::Result<()> {
        (**self).set_lines(active)
    }
}

/// Nozzle states on GPIO lines: line `i` active while nozzle `i + 1` is on ([`is_on`]: a state
/// of 0.5 or more; a proportional duty is rounded to closed or open, not pulsed).
///
/// The lines are set at the first call and whenever a nozzle changes; there is no heartbeat, a
/// line holds its level by itself (a relay board on GPIO cannot tell a stopped loop from a
/// steady state: see `docs/VALVES.md` for a watchdog). Dropping the sink sets every line
/// inactive, before the kernel releases them.
#[derive(Debug)]
pub struct GpioSink<L: LineOutput> {
    name: String,
    lines: L,
    nozzles: usize,
    values: [bool; MAX_FRAME_NOZZLES],
    written: bool,
}

impl<L: LineOutput> GpioSink<L> {
    /// A sink of `nozzles` (`1 ..= 64`) states on `lines`; `name` names it in messages.
    pub fn new(name: String, lines: L, nozzles: usize) -> Result<Self, OutputError> {
        check_nozzles(&name, nozzles)?;
        Ok(Self {
            name,
            lines,
            nozzles,
            values: [false; MAX_FRAME_NOZZLES],
            written: false,
        })
    }

    /// The lines' values as last set, line of nozzle 1 first.
    pub fn values(&self) -> &[bool] {
        &self.values[..self.nozzles]
    }

    /// The lines.
    pub fn lines(&self) -> &L {
        &self.lines
    }
}

impl<L: LineOutput> NozzleSink for GpioSink<L> {
    fn name(&self) -> &str {
        &self.name
    }

    fn force_next(&mut self) {
        self.written = false;
    }

    fn apply(&mut self, _t_s: f64, states: &[f32]) -> Result<(), SourceError> {
        OutputError::check_state_count(&self.name, states, self.nozzles)?;
        let mut changed = !self.written;
        for (v, &s) in self.values.iter_mut().zip(states) {
            changed |= *v != is_on(s);
            *v = is_on(s);
        }
        if changed {
            self.written = false;
            self.lines
                .set_lines(&self.values[..self.nozzles])
                .map_err(|source| OutputError::Write {
                    output: self.name.clone(),
                    source,
                })?;
            self.written = true;
        }
        Ok(())
    }
}

impl<L: LineOutput> Drop for GpioSink<L> {
    fn drop(&mut self) {
        // Best effort: nothing can be reported from here, and the kernel releases the lines next.
        let _ = self.lines.set_lines(&[false; MAX_FRAME_NOZZLES][..self.nozzles]);
    }
}
