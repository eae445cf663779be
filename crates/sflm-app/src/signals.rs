//! Stop requests for `sflm run`: SIGINT (Ctrl-C), SIGTERM (a service manager, `kill`), SIGHUP
//! (the cab's terminal closed) and SIGQUIT (Ctrl-\) all end the run the same clean way — the
//! loop stops at its next step (or while it waits for a frame), every valve output is sent
//! all-closed, the records and the report are written — and the exit code is 128 + the signal
//! (130, 143, 129, 131), as a shell reports a process killed by it.
//!
//! A second signal while the run is ending means "now": every valve output is sent all-closed
//! from the signal thread ([`sflm_io::valves::close_all_now`]) and the process exits at once
//! with the same code; the records are whole up to their last line (they are written line by
//! line). Signals are taken on a thread of their own (`signal-hook`'s iterator), so none of this
//! runs inside a signal handler.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::{Arc, OnceLock};

use crate::{Context, Result};
use signal_hook::consts::{SIGHUP, SIGINT, SIGQUIT, SIGTERM};
use signal_hook::iterator::Signals;

static STOP: OnceLock<Arc<AtomicBool>> = OnceLock::new();
static SIGNAL: AtomicI32 = AtomicI32::new(0);

/// Starts listening for the stop signals (once per process) and returns the flag they set.
pub fn install() -> Result<Arc<AtomicBool>> {
    if let Some(stop) = STOP.get() {
        return Ok(stop.clone());
    }
    let stop = Arc::new(AtomicBool::new(false));
    let mut signals = Signals::new([SIGINT, SIGTERM, SIGHUP, SIGQUIT]).context("installing the signal handlers")?;
    let flag = stop.clone();
    std::thread::Builder::new()
        .name("sflm-signals".into())
        .spawn(move || {
            for signal in signals.forever() {
                if SIGNAL
                    .compare_exchange(0, signal, Ordering::SeqCst, Ordering::SeqCst)
                    .is_ok()
                {
                    flag.store(true, Ordering::SeqCst);
                    continue;
                }
                // The second: close the valves from here and go.
                sflm_io::valves::close_all_now();
                std::process::exit(128 + SIGNAL.load(Ordering::SeqCst));
            }
        })
        .context("starting the signal thread")?;
    Ok(STOP.get_or_init(|| stop).clone())
}

/// The first stop signal received, if any.
pub fn received() -> Option<i32> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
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
