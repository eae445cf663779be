//! What `sflm run` installs for the whole process before anything is opened (the library
//! installs nothing): the stop signals and the panic hook.
//!
//! SIGINT, SIGTERM, SIGHUP and SIGQUIT ask the run to stop ([`sflm_app::signals::Stop`]); it
//! ends the clean way — all-closed, the closing rows, the report — and exits with 128 + the
//! signal. A second signal while it ends means "close now": every valve output is sent
//! all-closed from the signal thread at once ([`sflm_io::valves::close_all_now`]), and the run
//! is given [`GRACE`] to finish its closing rows and its report before the process exits with
//! the first signal's code. Signals are taken on a thread of their own (`signal-hook`'s
//! iterator), so none of this runs inside a signal handler.

use std::io::Write;
use std::time::Duration;

use anyhow::Context;
use sflm_app::signals::{STOP_SIGNALS, Stop};
use signal_hook::iterator::Signals;

/// How long a run that got a second signal has to finish its records and report.
pub const GRACE: Duration = Duration::from_secs(3);

/// Listens for the stop signals, asking `stop` at the first.
pub fn install(stop: &Stop) -> anyhow::Result<()> {
    let mut signals = Signals::new(STOP_SIGNALS).context("installing the signal handlers")?;
    let stop = stop.clone();
    std::thread::Builder::new()
        .name("sflm-signals".into())
        .spawn(move || {
            for signal in signals.forever() {
                if stop.request(Some(signal)) {
                    continue;
                }
                // The second: the valves close now; the records and the report get their time.
                sflm_io::valves::close_all_now();
                let code = 128 + stop.signal().unwrap_or(signal);
                std::thread::spawn(move || {
                    std::thread::sleep(GRACE);
                    std::process::exit(code);
                });
            }
        })
        .context("starting the signal thread")?;
    Ok(())
}

/// On a panic, every valve output is sent all-closed before anything else (the unwinding that
/// follows drops the outputs, which close them again): a bug must not leave nozzles open. A
/// panic the image decoder raises on a corrupt file is caught and skipped as a bad frame
/// (`sflm_io::catch_decoder_panic`): it closes nothing.
pub fn install_panic_hook() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if sflm_io::panic_is_contained() {
            return default(info);
        }
        let closed = sflm_io::valves::close_all_now();
        default(info);
        let _ = writeln!(
            std::io::stderr(),
            "sflm: internal error; {closed} valve outputs were sent all-closed"
        );
    }));
}
