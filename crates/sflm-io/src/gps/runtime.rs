//! The thread runtime every GPS backend shares: the [`GpsHandle`] that stops its thread, the
//! `Link` it reports through (sensor number, clock, channel, stop flag), the retry `Backoff`
//! after a lost device, and how long a blocking read waits before looking at the stop flag.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;
use std::thread::JoinHandle;
use std::time::Duration;

use sflm_control::{Clock, SensorEvent, SensorMessage};

use super::error::GpsError;

/// How long a blocking read waits before the thread looks at its stop flag.
pub(super) const POLL: Duration = Duration::from_millis(100);

/// A running GPS backend: its thread stops on [`GpsHandle::stop`] or when the handle is
/// dropped (within about 0.1 s, or the end of a connection attempt), or by itself when the
/// receiving end of its channel is gone.
#[derive(Debug)]
pub struct GpsHandle {
    name: String,
    local_addr: Option<SocketAddr>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl GpsHandle {
    /// The backend's URI, for messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The address a UDP backend listens on (the port chosen when asked for port 0).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.local_addr
    }

    /// Stops the thread and waits for it.
    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            // A backend thread has no panic reachable from input; if one panicked anyway, the
            // channel's end already told the fusion.
            let _ = t.join();
        }
    }
}

impl Drop for GpsHandle {
    fn drop(&mut self) {
        self.halt();
    }
}

/// What a backend thread needs to report: its sensor number, the clock, the channel.
#[derive(Debug, Clone)]
pub(super) struct Link {
    pub(super) sensor: usize,
    pub(super) clock: Clock,
    pub(super) tx: Sender<SensorMessage>,
    pub(super) stop: Arc<AtomicBool>,
}

impl Link {
    /// Sends `event` now; `false` when nobody listens any more.
    pub(super) fn send(&self, event: SensorEvent) -> bool {
        self.tx
            .send(SensorMessage {
                sensor: self.sensor,
                t_s: self.clock.now_s(),
                event,
            })
            .is_ok()
    }

    pub(super) fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

/// Retry delays after a device is lost: 0.5 s doubling to 5 s.
#[derive(Debug)]
pub(super) struct Backoff {
    next_s: f64,
}

impl Backoff {
    const FIRST_S: f64 = 0.5;
    const MAX_S: f64 = 5.0;

    pub(super) fn new() -> Self {
        Self { next_s: Self::FIRST_S }
    }

    pub(super) fn reset(&mut self) {
        self.next_s = Self::FIRST_S;
    }

    /// The next delay, seconds, doubling the one after.
    fn advance(&mut self) -> f64 {
        let now = self.next_s;
        self.next_s = (self.next_s * 2.0).min(Self::MAX_S);
        now
    }

    /// Sleeps the next delay; `false` if the backend was stopped meanwhile.
    pub(super) fn wait(&mut self, link: &Link) -> bool {
        let end = std::time::Instant::now() + Duration::from_secs_f64(self.advance());
        while !link.stopped() {
            let left = end.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return true;
            }
            std::thread::sleep(left.min(Duration::from_millis(50)));
        }
        false
    }
}

/// Starts `run` on a thread named after the sensor; the handle stops it.
pub(super) fn start(
    name: String,
    local_addr: Option<SocketAddr>,
    link: Link,
    run: impl FnOnce(Link) + Send + 'static,
) -> Result<GpsHandle, GpsError> {
    let stop = link.stop.clone();
    let thread = std::thread::Builder::new()
        .name(format!("gps {}", link.sensor))
        .spawn(move || run(link))
        .map_err(|source| GpsError::Io {
            what: name.clone(),
            source,
        })?;
    Ok(GpsHandle {
        name,
        local_addr,
        stop,
        thread: Some(thread),
    })
}

impl Link {
    /// A link for sensor number `sensor`, not stopped yet.
    pub(super) fn new(sensor: usize, clock: Clock, tx: Sender<SensorMessage>) -> Self {
        Self {
            sensor,
            clock,
            tx,
            stop: Arc::new(AtomicBool::new(false)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_five_seconds() {
        let mut b = Backoff::new();
        let seen: Vec<f64> = (0..6).map(|_| b.advance()).collect();
        assert_eq!(seen, [0.5, 1.0, 2.0, 4.0, 5.0, 5.0]);
        b.reset();
        assert_eq!(b.advance(), 0.5);
    }
}
