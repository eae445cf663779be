//! The serial backend: NMEA from a serial port (`nmea-serial:/dev/ttyUSB0?baud=4800`), opened
//! again with backoff when it cannot be opened or is lost (a USB receiver unplugged).

use std::io::{ErrorKind, Read};

use sflm_control::SensorEvent;

use super::error::GpsError;
use super::limits::GpsLimits;
use super::nmea_decoder::NmeaDecoder;
use super::runtime::{Backoff, GpsHandle, Link, POLL, start};

/// Starts reading NMEA from the serial port `path` at `baud` on `link` (named `name`).
///
/// A port that cannot be opened, or fails or hangs up while read (a USB receiver unplugged),
/// is [`SensorEvent::Lost`]; the port is opened again with backoff, and
/// [`SensorEvent::Restored`] follows once it opens.
pub(super) fn spawn(name: String, link: Link, path: &str, baud: u32, limits: GpsLimits) -> Result<GpsHandle, GpsError> {
    let path = path.to_string();
    start(name, None, link, move |link| run(&path, baud, limits, &link))
}

/// The thread's loop: open, read and decode until lost, retry with backoff, until stopped.
fn run(path: &str, baud: u32, limits: GpsLimits, link: &Link) {
    let mut decoder = NmeaDecoder::new(limits);
    let mut backoff = Backoff::new();
    let mut lost = false;
    let mut buf = [0u8; 1024];
    while !link.stopped() {
        let mut port = match serialport::new(path, baud).timeout(POLL).open() {
            Ok(p) => p,
            Err(e) => {
                if !lost {
                    lost = true;
                    if !link.send(SensorEvent::Lost {
                        reason: format!("{path}: cannot open: {e}"),
                    }) {
                        return;
                    }
                }
                if !backoff.wait(link) {
                    return;
                }
                continue;
            }
        };
        if std::mem::take(&mut lost) && !link.send(SensorEvent::Restored) {
            return;
        }
        backoff.reset();
        decoder.reset();
        let reason = loop {
            if link.stopped() {
                return;
            }
            match port.read(&mut buf) {
                Ok(0) => break "the port hung up".to_string(),
                Ok(n) => {
                    let t_s = link.clock.now_s();
                    let mut alive = true;
                    decoder.push(&buf[..n], t_s, &mut |e| alive &= link.send(e));
                    if !alive {
                        return;
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                    ) => {}
                Err(e) => break e.to_string(),
            }
        };
        drop(port);
        lost = true;
        if !link.send(SensorEvent::Lost {
            reason: format!("{path}: {reason}"),
        }) || !backoff.wait(link)
        {
            return;
        }
    }
}
