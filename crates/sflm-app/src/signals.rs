//! Stop requests for a run: a [`Stop`] the run polls — in the loop's every wait, and while the
//! input opens (a Y4M header that never comes) — and, when a signal made it, which one.
//!
//! The library installs no process-wide hook: who owns the process does. `sflm run` (the
//! binary) listens for SIGINT (Ctrl-C), SIGTERM (a service manager, `kill`), SIGHUP (the cab's
//! terminal closed) and SIGQUIT (Ctrl-\) before anything is opened and calls
//! [`Stop::request`]; a cab monitor's button calls it with no signal. Every stop ends the same
//! clean way — every valve output sent all-closed, the records' closing rows, the report — and
//! the exit code is 128 + the signal (130, 143, 129, 131), as a shell reports a process killed
//! by it.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

use signal_hook::consts::{SIGHUP, SIGINT, SIGQUIT, SIGTERM};

/// The stop signals `sflm run` listens for.
pub const STOP_SIGNALS: [i32; 4] = [SIGINT, SIGTERM, SIGHUP, SIGQUIT];

/// A request to stop a run, shared between who asks and the run ([module doc](self)).
#[derive(Debug, Clone, Default)]
pub struct Stop {
    flag: Arc<AtomicBool>,
    /// The signal of the first request, 0 for none.
    signal: Arc<AtomicI32>,
}

impl Stop {
    /// Nobody has asked yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks the run to stop, because of `signal` if one: true for the first request (a second
    /// changes nothing: the first signal names the stop).
    pub fn request(&self, signal: Option<i32>) -> bool {
        let first = !self.flag.swap(true, Ordering::SeqCst);
        if first && let Some(s) = signal {
            self.signal.store(s, Ordering::SeqCst);
        }
        first
    }

    /// True once a stop was asked for.
    pub fn requested(&self) -> bool {
        self.flag.load(Ordering::SeqCst)
    }

    /// The signal that asked first, if a signal did.
    pub fn signal(&self) -> Option<i32> {
        match self.signal.load(Ordering::SeqCst) {
            0 => None,
            s => Some(s),
        }
    }

    /// The flag the frame reader ends on.
    pub(crate) fn flag(&self) -> Arc<AtomicBool> {
        self.flag.clone()
    }
}

/// `SIGINT`, `SIGTERM`, … for messages.
pub fn name(signal: i32) -> &'static str {
    match signal {
        SIGINT => "SIGINT",
        SIGTERM => "SIGTERM",
        SIGHUP => "SIGHUP",
        SIGQUIT => "SIGQUIT",
        _ => "a signal",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_request_names_the_stop() {
        let stop = Stop::new();
        assert!(!stop.requested() && stop.signal().is_none());
        assert!(stop.clone().request(Some(SIGTERM)));
        assert!(!stop.request(Some(SIGINT)));
        assert_eq!((stop.requested(), stop.signal()), (true, Some(SIGTERM)));
    }
}
