//! GPS speed sources (`docs/GPS.md`): NMEA and gpsd decoders with plausibility checks, the URIs
//! that name a receiver, and the backends (serial port, UDP, gpsd) that run on their own
//! threads and send [`SensorMessage`]s to the fusion.
//!
//! Every reading is stamped with the time it was **received** on the shared [`Clock`]: a GPS
//! reports the speed of a fix some 0.1–1 s old, and that latency stays visible in the readings
//! (the fusion leans on GPS for the long-term scale only).
//!
//! No cargo feature gates these backends (a serial port and a socket need no extra library), so
//! this folder has no disabled twin, unlike `valves/gpio`.
//!
//! # What each file holds
//!
//! * `limits` — [`GpsLimits`] and the plausibility check both decoders apply to a speed.
//! * [`nmea`] — NMEA 0183 sentences (`RMC`, `VTG`, `GGA`), parsed field by field.
//! * `nmea_decoder` — [`NmeaDecoder`]: an NMEA byte stream → readings and rejections.
//! * [`gpsd`] — gpsd's JSON reports: [`gpsd::GpsdDecoder`] and the TCP backend.
//! * `uri` — [`parse_gps_uri`] → [`GpsUri`] ([`GpsDevice`], [`UdpSender`], [`BAUD_RATES`]).
//! * `error` — [`GpsError`], and the schemes it lists ([`GPS_SCHEMES`]).
//! * `runtime` — what every backend thread shares: its [`GpsHandle`], the link it reports
//!   through, the retry backoff after a lost device.
//! * `serial`, `udp` — the NMEA backends; this
//!   file's [`spawn_gps`] starts whichever a [`GpsUri`] names.

use std::sync::mpsc::Sender;

use sflm_control::{Clock, SensorMessage};

mod error;
pub mod gpsd;
mod limits;
pub mod nmea;
mod nmea_decoder;
mod runtime;
mod serial;
mod udp;
mod uri;

pub use error::{GPS_SCHEMES, GpsError};
pub use limits::GpsLimits;
pub use nmea_decoder::NmeaDecoder;
pub use runtime::GpsHandle;
pub use uri::{BAUD_RATES, GpsDevice, GpsUri, UdpSender, parse_gps_uri};

/// Starts the backend `uri` names, sending its events as sensor number `sensor`.
///
/// A device that cannot be opened or reached is not an error here: the backend sends
/// [`SensorEvent::Lost`](sflm_control::SensorEvent::Lost) and retries (0.5 s doubling to 5 s), then [`SensorEvent::Restored`](sflm_control::SensorEvent::Restored).
/// Errors are what no retry mends: a UDP address that cannot be bound, a thread that cannot be
/// started.
pub fn spawn_gps(uri: &GpsUri, sensor: usize, clock: Clock, tx: Sender<SensorMessage>) -> Result<GpsHandle, GpsError> {
    let (name, link) = (uri.to_string(), runtime::Link::new(sensor, clock, tx));
    match &uri.device {
        GpsDevice::Serial { path, baud } => serial::spawn(name, link, path, *baud, uri.limits),
        GpsDevice::Udp { bind, from } => udp::spawn(name, link, *bind, *from, uri.limits),
        GpsDevice::Gpsd { host, port } => gpsd::spawn(name, link, host, *port, uri.limits),
    }
}
