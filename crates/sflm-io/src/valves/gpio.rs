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

    /// Requests the lines again after a failure (a chip that went away and came back, a
    /// request the kernel revoked), as a serial port is opened again at its path; the lines are
    /// inactive once it succeeds. Nothing to do by default.
    fn reopen(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl<L: LineOutput + ?Sized> LineOutput for Box<L> {
    fn set_lines(&mut self, active: &[bool]) -> io::Result<()> {
        (**self).set_lines(active)
    }

    fn reopen(&mut self) -> io::Result<()> {
        (**self).reopen()
    }
}

/// Nozzle states on GPIO lines: line `i` active while nozzle `i + 1` is on ([`is_on`]: a state
/// of 0.5 or more; a proportional duty is rounded to closed or open, not pulsed).
///
/// The lines are set at the first call and whenever a nozzle changes; there is no heartbeat, a
/// line holds its level by itself (a relay board on GPIO cannot tell a stopped loop from a
/// steady state: see `docs/VALVES.md` for a watchdog). After a failed write the output bank
/// reopens the sink ([`NozzleSink::reopen`]: [`LineOutput::reopen`]) and forces a write, as it
/// does for a serial board. Dropping the sink sets every line inactive, before the kernel
/// releases them.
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

    /// Requests the lines again; the next [`apply`](NozzleSink::apply) sets them all.
    fn reopen(&mut self) -> Result<(), SourceError> {
        self.written = false;
        self.lines.reopen().map_err(|source| OutputError::Open {
            output: self.name.clone(),
            source,
        })?;
        Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;
    use sflm_control::outputs::RETRY_MAX_S;
    use sflm_control::{FailSafe, OutputBank};
    use std::sync::{Arc, Mutex};

    /// Lines that fail while `unplugged` (writes and reopens alike), recording what they were
    /// set to and how often they were reopened.
    #[derive(Debug, Default)]
    struct Chip {
        unplugged: bool,
        set: Vec<Vec<bool>>,
        reopens: u32,
    }

    #[derive(Debug, Clone, Default)]
    struct FakeLines(Arc<Mutex<Chip>>);

    impl LineOutput for FakeLines {
        fn set_lines(&mut self, active: &[bool]) -> io::Result<()> {
            let mut chip = self.0.lock().unwrap();
            if chip.unplugged {
                return Err(io::Error::other("chip gone"));
            }
            chip.set.push(active.to_vec());
            Ok(())
        }

        fn reopen(&mut self) -> io::Result<()> {
            let mut chip = self.0.lock().unwrap();
            chip.reopens += 1;
            if chip.unplugged {
                return Err(io::Error::new(io::ErrorKind::NotFound, "no such chip"));
            }
            chip.set.push(Vec::new());
            Ok(())
        }
    }

    #[test]
    fn a_gpio_output_that_failed_is_reopened_and_driven_again() {
        let lines = FakeLines::default();
        let chip = lines.0.clone();
        let sink = GpioSink::new("gpio:gpiochip0".into(), lines, 3).unwrap();
        let mut bank = OutputBank::new(3, vec![Box::new(sink)], FailSafe::Closed);
        let open = [1.0f32; 3];
        bank.send(0.0, &open);
        assert_eq!(chip.lock().unwrap().set.last().unwrap(), &[true; 3]);
        chip.lock().unwrap().unplugged = true;
        bank.send(0.002, &[0.0, 1.0, 1.0]);
        assert!(bank.valves_failing());
        // Retried while gone: every retry a reopen that fails.
        let mut t = 0.002;
        while t < 3.0 {
            t += 0.002;
            bank.send(t, &open);
        }
        let tried = chip.lock().unwrap().reopens;
        assert!(tried >= 2, "{tried} reopens");
        // Back: reopened at the next retry and set to the states of that step.
        chip.lock().unwrap().unplugged = false;
        while bank.valves_failing() {
            t += 0.002;
            assert!(t < 3.0 + RETRY_MAX_S + 0.01, "not reopened within the longest back-off");
            bank.send(t, &open);
        }
        {
            let chip = chip.lock().unwrap();
            assert_eq!(chip.reopens, tried + 1);
            // The reopen (an empty mark), then a forced write of that step's states: the output
            // fail-safe's all-closed, the bank's valve output still failing until it wrote.
            let n = chip.set.len();
            assert_eq!(
                (chip.set[n - 2].as_slice(), chip.set[n - 1].as_slice()),
                (&[][..], &[false; 3][..])
            );
        }
        // The next step drives the lines again.
        assert_eq!(bank.send(t + 0.002, &open), open);
        assert_eq!(chip.lock().unwrap().set.last().unwrap(), &[true; 3]);
    }
}
