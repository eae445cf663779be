//! The work switch's way into the loop: a tractor's spray switch (a GPIO line, a UDP message;
//! `sflm_io::switch` reads them) whose readings a thread of its own sends, and which the
//! controller applies at every step as the closing layer of the overrides (`overrides.rs`).
//!
//! **Fail closed.** [`Controller::attach_work_switch`] closes every nozzle at once: until the
//! switch first says *on*, the run does not spray. A switch read at start-up that is off, a
//! wire that is cut, a sender on the wrong port all look the same from here — no *on* — and a
//! sprayer that sprayed through any of them would spray where the driver had switched it off.
//! A reader that stops answering says so ([`SwitchReading::Lost`]: a GPIO read error, a UDP
//! sender silent beyond its timeout) and counts as off; so does a reader whose thread is gone.
//!
//! **In order, bounded.** The reader sends only changes, through a bounded queue
//! ([`work_switch_queue`]): when the loop falls behind, the reader waits, so that no change is
//! lost and the state applied is always the last one sent. The loop takes at most the queue's
//! capacity of readings per step ([`SWITCH_QUEUE`]), so a flapping switch cannot hold up a
//! tick. Each change is a line of the events log ([`Step::commands`](crate::Step::commands))
//! and an entry of the report ([`Controller::work_switch_changes`]).
//!
//! [`Controller::attach_work_switch`]: crate::Controller::attach_work_switch
//! [`Controller::work_switch_changes`]: crate::Controller::work_switch_changes

use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError, TrySendError};
use std::time::Duration;

use super::overrides::WorkState;

/// Readings waiting for the loop, at most; the loop takes as many per step.
pub const SWITCH_QUEUE: usize = 64;

/// What a work switch's reader says.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum SwitchReading {
    /// The switch is on: the other layers decide the nozzles.
    On,
    /// The switch is off: every nozzle closed.
    Off,
    /// The switch cannot be read (why, for the log): counted as off.
    Lost(String),
    /// Something for the log that changes nothing (a datagram refused: from another sender,
    /// or neither `on` nor `off`).
    Note(String),
}

impl SwitchReading {
    /// The state it puts the overrides in; `None` for a [`SwitchReading::Note`].
    pub fn state(&self) -> Option<WorkState> {
        match self {
            SwitchReading::On => Some(WorkState::On),
            SwitchReading::Off | SwitchReading::Lost(_) => Some(WorkState::Off),
            SwitchReading::Note(_) => None,
        }
    }
}

/// The reader's side of a [`work_switch_queue`]: for the thread that reads the switch.
#[derive(Debug, Clone)]
pub struct SwitchSender {
    tx: SyncSender<SwitchReading>,
}

impl SwitchSender {
    /// Sends a change; waits while the queue is full (the loop takes [`SWITCH_QUEUE`] per
    /// step), looking at `stop` every millisecond. False when the controller's side is gone
    /// (the run ended) or `stop` is set: stop reading.
    pub fn send(&self, reading: SwitchReading, stop: &AtomicBool) -> bool {
        let mut reading = reading;
        loop {
            match self.tx.try_send(reading) {
                Ok(()) => return true,
                Err(TrySendError::Disconnected(_)) => return false,
                Err(TrySendError::Full(r)) if !stop.load(Ordering::Relaxed) => {
                    reading = r;
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(TrySendError::Full(_)) => return false,
            }
        }
    }
}

/// The loop's side of a [`work_switch_queue`], attached with
/// [`Controller::attach_work_switch`](crate::Controller::attach_work_switch).
#[derive(Debug)]
pub struct SwitchQueue {
    name: String,
    rx: Receiver<SwitchReading>,
    /// The reader's side went away (its thread ended): reported once.
    gone: bool,
}

impl SwitchQueue {
    /// The switch's name, as the log writes it (`udp:0.0.0.0:7001`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The next reading waiting, if any (never waits); once the reader is gone, one
    /// [`SwitchReading::Lost`] saying so, then nothing. The controller takes them at every
    /// step once attached.
    pub fn try_next(&mut self) -> Option<SwitchReading> {
        match self.rx.try_recv() {
            Ok(r) => Some(r),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) if !self.gone => {
                self.gone = true;
                Some(SwitchReading::Lost("its reader stopped".into()))
            }
            Err(TryRecvError::Disconnected) => None,
        }
    }
}

/// A work switch's queue: the sender for its reader's thread, the queue the loop takes from.
/// `name` names the switch in the log.
pub fn work_switch_queue(name: impl Into<String>) -> (SwitchSender, SwitchQueue) {
    let (tx, rx) = mpsc::sync_channel(SWITCH_QUEUE);
    let queue = SwitchQueue {
        name: name.into(),
        rx,
        gone: false,
    };
    (SwitchSender { tx }, queue)
}

/// A change of the work switch applied (or a note of its reader), for the events log and the
/// report.
#[derive(Debug, Clone, PartialEq)]
pub struct SwitchChange {
    /// The stream time it was applied at, seconds (the step's).
    pub t_s: f64,
    /// The odometer then, metres.
    pub odometer_m: f64,
    /// The switch's name.
    pub name: String,
    /// What the reader said.
    pub reading: SwitchReading,
}

impl fmt::Display for SwitchChange {
    /// `12.345 s, 24.69 m: work switch udp:0.0.0.0:7001 off (every nozzle closed)`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:.3} s, {:.2} m: work switch {} ",
            self.t_s, self.odometer_m, self.name
        )?;
        match &self.reading {
            SwitchReading::On => f.write_str("on"),
            SwitchReading::Off => f.write_str("off (every nozzle closed)"),
            SwitchReading::Lost(why) => write!(f, "lost: {why} (fail closed: every nozzle closed)"),
            SwitchReading::Note(text) => f.write_str(text),
        }
    }
}
