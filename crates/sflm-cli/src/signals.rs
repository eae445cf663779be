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
/// (`sflm_io::catch_decoder_panic`): it closes nothing. Nor does a panic on a thread beside the
/// loop ([`beside_the_loop`], the live monitor's): that thread ends, the loop goes on driving
/// the valves.
pub fn install_panic_hook() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if sflm_io::panic_is_contained() {
            return default(info);
        }
        if is_beside_the_loop() {
            default(info);
            let name = std::thread::current().name().unwrap_or("?").to_owned();
            let _ = writeln!(
                std::io::stderr(),
                "sflm: internal error on the thread {name}, beside the loop: no valve was touched, the loop goes on"
            );
            return;
        }
        let closed = sflm_io::valves::close_all_now();
        default(info);
        let _ = writeln!(
            std::io::stderr(),
            "sflm: internal error; {closed} valve outputs were sent all-closed"
        );
    }));
}

thread_local! {
    static BESIDE_THE_LOOP: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Marks the calling thread as one beside the loop, which neither drives nor holds a valve
/// (the live monitor's drawer and server): a panic on it ends it alone, and the panic hook
/// closes no valve (the loop's valve ticks go on as they were).
pub fn beside_the_loop() {
    BESIDE_THE_LOOP.with(|b| b.set(true));
}

/// The calling thread was marked by [`beside_the_loop`].
fn is_beside_the_loop() -> bool {
    BESIDE_THE_LOOP.with(std::cell::Cell::get)
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};

    use super::*;

    #[test]
    fn a_panic_beside_the_loop_closes_no_valve_and_one_elsewhere_closes_them() {
        install_panic_hook();
        let closes = Arc::new(AtomicUsize::new(0));
        let counted = closes.clone();
        let _closer = sflm_io::valves::EmergencyClose::register(move || {
            counted.fetch_add(1, Ordering::SeqCst);
        });
        let beside = std::thread::Builder::new()
            .name("sflm-test-beside".into())
            .spawn(|| {
                beside_the_loop();
                panic!("a monitor's bug");
            })
            .unwrap()
            .join();
        assert!(beside.is_err());
        assert_eq!(
            closes.load(Ordering::SeqCst),
            0,
            "a panic beside the loop sent all-closed"
        );
        let elsewhere = std::thread::spawn(|| panic!("the loop's bug")).join();
        assert!(elsewhere.is_err());
        assert!(
            closes.load(Ordering::SeqCst) >= 1,
            "a panic elsewhere did not send all-closed"
        );
    }
}
