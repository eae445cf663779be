//! GPS speed sources: an NMEA stream decoder with plausibility checks, the URIs that name a
//! receiver, and the backends (serial port, UDP, gpsd) that run on their own threads and send
//! [`SensorMessage`]s to the fusion.
//!
//! Every reading is stamped with the time it was **received** on the shared [`Clock`]: a GPS
//! reports the speed of a fix some 0.1–1 s old, and that latency stays visible in the readings
//! (the fusion leans on GPS for the long-term scale only).

use std::fmt;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;
use std::thread::JoinHandle;
use std::time::Duration;

use sflm_control::{Clock, GeoFix, SensorEvent, SensorMessage, SpeedReading};

use crate::nmea::{self, MAX_LINE, MPS_PER_KNOT, Sentence};

/// The URI schemes [`parse_gps_uri`] knows, for messages.
pub const GPS_SCHEMES: &str = "nmea-serial:PATH[?baud=N], nmea-udp:IP:PORT, gpsd:HOST:PORT";

/// Baud rates a serial GPS may be opened at.
pub const BAUD_RATES: [u32; 11] = [
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600,
];
const BAUD_EXPECTED: &str = "one of 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600";

/// How long a VTG sentence is ignored after an RMC: a receiver that sends both gives one
/// reading per fix (the RMC's, which has the position).
const RMC_PREFERRED_S: f64 = 2.0;
/// A GGA position older than this is not attached to a VTG reading.
const GGA_MAX_AGE_S: f64 = 2.0;
/// How long a blocking read waits before the thread looks at its stop flag.
pub(crate) const POLL: Duration = Duration::from_millis(100);

/// What a reading must satisfy to be passed on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsLimits {
    /// The largest change of speed a vehicle can make, m/s²: a reading that differs from the
    /// last one passed on by more than `max_accel_mps2 · Δt + jump_tolerance_mps` is rejected.
    /// Δt is the difference of the fixes' own UTC times where both carry one (so a burst of
    /// buffered sentences is judged by when they were measured), else of the reception times.
    pub max_accel_mps2: f64,
    /// The speed noise allowed on top of the acceleration, m/s.
    pub jump_tolerance_mps: f64,
    /// The highest speed accepted, m/s.
    pub max_speed_mps: f64,
}

impl Default for GpsLimits {
    /// 5 m/s² (a tractor brakes at 2–4), 0.5 m/s of noise, 30 m/s.
    fn default() -> Self {
        Self {
            max_accel_mps2: 5.0,
            jump_tolerance_mps: 0.5,
            max_speed_mps: 30.0,
        }
    }
}

/// The speed of the last reading passed on, for the jump check.
#[derive(Debug, Clone, Copy)]
struct Last {
    utc_s: Option<f64>,
    t_s: f64,
    speed_mps: f64,
}

/// The plausibility checks of [`GpsLimits`], with the last reading passed on.
#[derive(Debug, Clone)]
pub(crate) struct Plausibility {
    limits: GpsLimits,
    last: Option<Last>,
}

impl Plausibility {
    pub(crate) fn new(limits: GpsLimits) -> Self {
        Self { limits, last: None }
    }

    pub(crate) fn reset(&mut self) {
        self.last = None;
    }

    /// `Err(reason)` if `speed_mps` measured at `utc_s` (seconds after midnight) and received
    /// at `t_s` is not plausible; else remembers it.
    pub(crate) fn check(&mut self, utc_s: Option<f64>, t_s: f64, speed_mps: f64) -> Result<(), String> {
        let l = &self.limits;
        if !(speed_mps.is_finite() && (0.0..=l.max_speed_mps).contains(&speed_mps)) {
            return Err(format!(
                "speed {speed_mps:.2} m/s out of range (expected 0 ..= {} m/s)",
                l.max_speed_mps
            ));
        }
        if let Some(last) = self.last {
            let dt_s = match (utc_s, last.utc_s) {
                // Midnight wraps around.
                (Some(now), Some(then)) => (now - then).rem_euclid(86_400.0),
                _ => (t_s - last.t_s).max(0.0),
            };
            let allowed = l.max_accel_mps2 * dt_s + l.jump_tolerance_mps;
            if (speed_mps - last.speed_mps).abs() > allowed {
                return Err(format!(
                    "impossible speed jump {:.2} → {speed_mps:.2} m/s in {dt_s:.2} s (allowed {allowed:.2} m/s: \
                     max acceleration {} m/s² plus {} m/s)",
                    last.speed_mps, l.max_accel_mps2, l.jump_tolerance_mps
                ));
            }
        }
        self.last = Some(Last { utc_s, t_s, speed_mps });
        Ok(())
    }
}

/// Cuts an NMEA byte stream into sentences and turns them into [`SensorEvent`]s: a
/// [`SensorEvent::Reading`] per valid RMC (or per VTG from a receiver that sends no RMC), a
/// [`SensorEvent::Rejected`] naming what was wrong with every other line but the valid
/// sentences it does not use (`GSV`, `GSA`, a valid `GGA`, a VTG next to RMCs).
///
/// Lines end at CR or LF; a `$` also ends the line before it (a sentence cut off by the next
/// one). A line longer than [`nmea::MAX_LINE`] is rejected once and skipped to its end, so the
/// decoder's memory is fixed.
///
/// ```
/// use sflm_control::SensorEvent;
/// use sflm_io::{GpsLimits, NmeaDecoder};
///
/// let mut decoder = NmeaDecoder::new(GpsLimits::default());
/// let mut events = Vec::new();
/// let text = b"$GPRMC,100000.20,A,4448.00035,N,01018.00007,E,2.945,40.0,150622,,,A*64\r\n$GPRMC,1000";
/// decoder.push(text, 0.25, &mut |e| events.push(e));
/// let SensorEvent::Reading(r) = &events[0] else { panic!() };
/// assert!((r.speed_mps.unwrap() - 2.945 * 1852.0 / 3600.0).abs() < 1e-12);
/// assert_eq!((r.t_s, events.len()), (0.25, 1)); // the cut-off RMC waits for more bytes
/// decoder.end_of_input(0.3, &mut |e| events.push(e));
/// assert!(matches!(&events[1], SensorEvent::Rejected { reason } if reason.contains("truncated")));
/// ```
#[derive(Debug, Clone)]
pub struct NmeaDecoder {
    line: [u8; MAX_LINE],
    len: usize,
    overflow: bool,
    check: Plausibility,
    last_rmc_t_s: Option<f64>,
    last_gga: Option<(f64, f64, f64)>,
}

impl NmeaDecoder {
    /// A decoder passing on readings within `limits`.
    pub fn new(limits: GpsLimits) -> Self {
        Self {
            line: [0; MAX_LINE],
            len: 0,
            overflow: false,
            check: Plausibility::new(limits),
            last_rmc_t_s: None,
            last_gga: None,
        }
    }

    /// Forgets the partial line and the last reading (after the device was lost).
    pub fn reset(&mut self) {
        self.len = 0;
        self.overflow = false;
        self.check.reset();
        self.last_rmc_t_s = None;
        self.last_gga = None;
    }

    /// Decodes `bytes` received at `t_s` on the shared clock, calling `emit` for every event.
    pub fn push(&mut self, bytes: &[u8], t_s: f64, emit: &mut dyn FnMut(SensorEvent)) {
        for &b in bytes {
            match b {
                b'\r' | b'\n' => self.end_line(t_s, emit),
                b'$' => {
                    self.end_line(t_s, emit);
                    self.put(b, emit);
                }
                _ => self.put(b, emit),
            }
        }
    }

    /// Ends the current line as if a line end had arrived (the end of a datagram or a file).
    pub fn end_of_input(&mut self, t_s: f64, emit: &mut dyn FnMut(SensorEvent)) {
        self.end_line(t_s, emit);
    }

    fn put(&mut self, b: u8, emit: &mut dyn FnMut(SensorEvent)) {
        if self.overflow {
            return;
        }
        if self.len == MAX_LINE {
            self.overflow = true;
            self.len = 0;
            emit(rejected(nmea::NmeaError::TooLong { max: MAX_LINE }.to_string()));
            return;
        }
        self.line[self.len] = b;
        self.len += 1;
    }

    fn end_line(&mut self, t_s: f64, emit: &mut dyn FnMut(SensorEvent)) {
        let len = std::mem::take(&mut self.len);
        if std::mem::take(&mut self.overflow) || len == 0 {
            return;
        }
        let sentence = match nmea::parse(&self.line[..len]) {
            Ok(s) => s,
            Err(e) => return emit(rejected(e.to_string())),
        };
        let event = match sentence {
            Sentence::Rmc(r) if !r.valid => Some(rejected("RMC with a void fix (status V or mode N/E/M/S)".into())),
            Sentence::Rmc(r) => {
                self.last_rmc_t_s = Some(t_s);
                let fix = match (r.lat_deg, r.lon_deg) {
                    (Some(lat_deg), Some(lon_deg)) => Some(GeoFix {
                        lat_deg,
                        lon_deg,
                        course_deg: r.course_deg,
                    }),
                    _ => None,
                };
                match r.speed_knots {
                    Some(knots) => Some(self.reading(r.utc_s, t_s, knots * MPS_PER_KNOT, fix)),
                    None => Some(rejected("RMC without a speed".into())),
                }
            }
            Sentence::Vtg(v) if !v.valid => Some(rejected("VTG with a void fix (mode N/E/M/S)".into())),
            Sentence::Vtg(_) if self.last_rmc_t_s.is_some_and(|t| t_s - t <= RMC_PREFERRED_S) => None,
            Sentence::Vtg(v) => {
                let fix = self
                    .last_gga
                    .filter(|g| t_s - g.0 <= GGA_MAX_AGE_S)
                    .map(|(_, lat_deg, lon_deg)| GeoFix {
                        lat_deg,
                        lon_deg,
                        course_deg: v.course_deg,
                    });
                match v.speed_mps() {
                    Some(speed) => Some(self.reading(None, t_s, speed, fix)),
                    None => Some(rejected("VTG without a speed".into())),
                }
            }
            Sentence::Gga(g) if !g.valid() => {
                Some(rejected(format!("GGA with no measured fix (quality {})", g.quality)))
            }
            Sentence::Gga(g) => {
                if let (Some(lat), Some(lon)) = (g.lat_deg, g.lon_deg) {
                    self.last_gga = Some((t_s, lat, lon));
                }
                None
            }
            _ => None,
        };
        if let Some(e) = event {
            emit(e);
        }
    }

    fn reading(&mut self, utc_s: Option<f64>, t_s: f64, speed_mps: f64, fix: Option<GeoFix>) -> SensorEvent {
        match self.check.check(utc_s, t_s, speed_mps) {
            Ok(()) => SensorEvent::Reading(SpeedReading {
                t_s,
                speed_mps: Some(speed_mps),
                odometer_m: None,
                fix,
            }),
            Err(reason) => rejected(reason),
        }
    }
}

pub(crate) fn rejected(reason: String) -> SensorEvent {
    SensorEvent::Rejected { reason }
}

/// Why a GPS URI is refused or a backend cannot start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GpsError {
    /// The scheme is not one of [`GPS_SCHEMES`].
    #[error("GPS {uri:?}: unknown scheme {scheme:?} (expected one of {GPS_SCHEMES})")]
    UnknownScheme {
        /// The URI.
        uri: String,
        /// Its scheme (the text before the first `:`).
        scheme: String,
    },
    /// A part the scheme needs is missing.
    #[error("GPS {uri:?}: no {what} (expected e.g. {example})")]
    Missing {
        /// The URI.
        uri: String,
        /// The part (`device path`, `host`, `port`).
        what: &'static str,
        /// A URI that has it.
        example: &'static str,
    },
    /// A part or a query parameter has a value it cannot have.
    #[error("GPS {uri:?}: invalid {what} {value:?} (expected {expected})")]
    BadValue {
        /// The URI.
        uri: String,
        /// The part or parameter.
        what: String,
        /// Its value.
        value: String,
        /// The valid values.
        expected: &'static str,
    },
    /// A query parameter the scheme does not have.
    #[error("GPS {uri:?}: unknown parameter {name:?} (expected {expected})")]
    UnknownParam {
        /// The URI.
        uri: String,
        /// The parameter.
        name: String,
        /// The scheme's parameters.
        expected: &'static str,
    },
    /// A socket could not be made.
    #[error("GPS {what}: {source}")]
    Io {
        /// The URI.
        what: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

/// Where a GPS is.
#[derive(Debug, Clone, PartialEq)]
pub enum GpsDevice {
    /// NMEA from a serial port (`nmea-serial:/dev/ttyUSB0?baud=4800`).
    Serial {
        /// The device path.
        path: String,
        /// The baud rate, one of [`BAUD_RATES`]; 4800 (NMEA 0183's) by default.
        baud: u32,
    },
    /// NMEA datagrams on a UDP port (`nmea-udp:0.0.0.0:10110`), one or more sentences each.
    Udp {
        /// The address to listen on (port 0: any free one, see [`GpsHandle::local_addr`]).
        bind: SocketAddr,
    },
    /// A gpsd daemon's JSON reports (`gpsd:127.0.0.1:2947`).
    Gpsd {
        /// Its host name or address.
        host: String,
        /// Its TCP port (gpsd's is 2947).
        port: u16,
    },
}

/// A parsed GPS URI: the device and the plausibility limits.
#[derive(Debug, Clone, PartialEq)]
pub struct GpsUri {
    /// Where the GPS is.
    pub device: GpsDevice,
    /// What its readings must satisfy (`max_accel=` sets [`GpsLimits::max_accel_mps2`]).
    pub limits: GpsLimits,
}

impl fmt::Display for GpsUri {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.device {
            GpsDevice::Serial { path, baud } => write!(f, "nmea-serial:{path}?baud={baud}"),
            GpsDevice::Udp { bind } => write!(f, "nmea-udp:{bind}"),
            GpsDevice::Gpsd { host, port } if host.contains(':') => write!(f, "gpsd:[{host}]:{port}"),
            GpsDevice::Gpsd { host, port } => write!(f, "gpsd:{host}:{port}"),
        }
    }
}

const SERIAL_EXAMPLE: &str = "nmea-serial:/dev/ttyUSB0?baud=4800";
const UDP_EXAMPLE: &str = "nmea-udp:0.0.0.0:10110";
const GPSD_EXAMPLE: &str = "gpsd:127.0.0.1:2947";
const MAX_ACCEL_EXPECTED: &str = "m/s², 0.1 ..= 100";

/// Parses `nmea-serial:PATH[?baud=N]`, `nmea-udp:IP:PORT` or `gpsd:HOST:PORT` (IPv6 in
/// brackets; an optional `//` after the scheme), each with an optional `max_accel=M` (m/s²).
///
/// ```
/// use sflm_io::{GpsDevice, parse_gps_uri};
///
/// let uri = parse_gps_uri("nmea-serial:/dev/ttyUSB0?baud=9600&max_accel=3")?;
/// assert_eq!(uri.device, GpsDevice::Serial { path: "/dev/ttyUSB0".into(), baud: 9600 });
/// assert_eq!(uri.limits.max_accel_mps2, 3.0);
/// let err = parse_gps_uri("nmea-serial:/dev/ttyUSB0?baud=1234").unwrap_err().to_string();
/// assert!(err.contains("invalid baud \"1234\" (expected one of 1200, 2400, 4800"), "{err}");
/// # Ok::<(), sflm_io::GpsError>(())
/// ```
pub fn parse_gps_uri(uri: &str) -> Result<GpsUri, GpsError> {
    let owned = || uri.to_string();
    let Some((scheme, rest)) = uri.split_once(':') else {
        return Err(GpsError::UnknownScheme {
            uri: owned(),
            scheme: String::new(),
        });
    };
    let rest = rest.strip_prefix("//").unwrap_or(rest);
    let (target, query) = rest.split_once('?').unwrap_or((rest, ""));
    let (params, example) = match scheme {
        "nmea-serial" => ("baud, max_accel", SERIAL_EXAMPLE),
        "nmea-udp" => ("max_accel", UDP_EXAMPLE),
        "gpsd" => ("max_accel", GPSD_EXAMPLE),
        _ => {
            return Err(GpsError::UnknownScheme {
                uri: owned(),
                scheme: scheme.to_string(),
            });
        }
    };
    let mut limits = GpsLimits::default();
    let mut baud = 4800;
    for pair in query.split('&').filter(|p| !p.is_empty()) {
        let Some((name, value)) = pair.split_once('=') else {
            return Err(GpsError::BadValue {
                uri: owned(),
                what: "parameter".into(),
                value: pair.into(),
                expected: "name=value",
            });
        };
        let bad = |expected| GpsError::BadValue {
            uri: owned(),
            what: name.into(),
            value: value.into(),
            expected,
        };
        match name {
            "baud" if scheme == "nmea-serial" => {
                baud = value
                    .parse()
                    .ok()
                    .filter(|b| BAUD_RATES.contains(b))
                    .ok_or_else(|| bad(BAUD_EXPECTED))?;
            }
            "max_accel" => {
                limits.max_accel_mps2 = value
                    .parse()
                    .ok()
                    .filter(|a: &f64| (0.1..=100.0).contains(a))
                    .ok_or_else(|| bad(MAX_ACCEL_EXPECTED))?;
            }
            _ => {
                return Err(GpsError::UnknownParam {
                    uri: owned(),
                    name: name.into(),
                    expected: params,
                });
            }
        }
    }
    let missing = |what| GpsError::Missing {
        uri: owned(),
        what,
        example,
    };
    let device = if scheme == "nmea-serial" {
        if target.is_empty() {
            return Err(missing("device path"));
        }
        GpsDevice::Serial {
            path: target.to_string(),
            baud,
        }
    } else {
        if target.is_empty() {
            return Err(missing("host and port"));
        }
        let (host, port) = target.rsplit_once(':').ok_or_else(|| missing("port"))?;
        let host = host.strip_prefix('[').and_then(|h| h.strip_suffix(']')).unwrap_or(host);
        if host.is_empty() {
            return Err(missing("host"));
        }
        if port.is_empty() {
            return Err(missing("port"));
        }
        let port: u16 = port.parse().map_err(|_| GpsError::BadValue {
            uri: owned(),
            what: "port".into(),
            value: port.into(),
            expected: "0 ..= 65535",
        })?;
        if scheme == "gpsd" {
            GpsDevice::Gpsd {
                host: host.to_string(),
                port,
            }
        } else {
            let ip: IpAddr = host.parse().map_err(|_| GpsError::BadValue {
                uri: owned(),
                what: "address to listen on".into(),
                value: host.into(),
                expected: "an IP address, e.g. 0.0.0.0, 127.0.0.1 or [::]",
            })?;
            GpsDevice::Udp {
                bind: SocketAddr::new(ip, port),
            }
        }
    };
    Ok(GpsUri { device, limits })
}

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
pub(crate) struct Link {
    pub(crate) sensor: usize,
    pub(crate) clock: Clock,
    pub(crate) tx: Sender<SensorMessage>,
    pub(crate) stop: Arc<AtomicBool>,
}

impl Link {
    /// Sends `event` now; `false` when nobody listens any more.
    pub(crate) fn send(&self, event: SensorEvent) -> bool {
        self.tx
            .send(SensorMessage {
                sensor: self.sensor,
                t_s: self.clock.now_s(),
                event,
            })
            .is_ok()
    }

    pub(crate) fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

/// Retry delays after a device is lost: 0.5 s doubling to 5 s.
#[derive(Debug)]
pub(crate) struct Backoff {
    next_s: f64,
}

impl Backoff {
    const FIRST_S: f64 = 0.5;
    const MAX_S: f64 = 5.0;

    pub(crate) fn new() -> Self {
        Self { next_s: Self::FIRST_S }
    }

    pub(crate) fn reset(&mut self) {
        self.next_s = Self::FIRST_S;
    }

    /// The next delay, seconds, doubling the one after.
    fn advance(&mut self) -> f64 {
        let now = self.next_s;
        self.next_s = (self.next_s * 2.0).min(Self::MAX_S);
        now
    }

    /// Sleeps the next delay; `false` if the backend was stopped meanwhile.
    pub(crate) fn wait(&mut self, link: &Link) -> bool {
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

fn start(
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

/// Starts the backend `uri` names, sending its events as sensor number `sensor`.
///
/// A device that cannot be opened or reached is not an error here: the backend sends
/// [`SensorEvent::Lost`] and retries (0.5 s doubling to 5 s), then [`SensorEvent::Restored`].
/// Errors are what no retry mends: a UDP address that cannot be bound, a serial port in a
/// build without the `serial` feature.
pub fn spawn_gps(uri: &GpsUri, sensor: usize, clock: Clock, tx: Sender<SensorMessage>) -> Result<GpsHandle, GpsError> {
    match &uri.device {
        GpsDevice::Serial { path, baud } => spawn_nmea_serial(path, *baud, uri.limits, sensor, clock, tx),
        GpsDevice::Udp { bind } => spawn_nmea_udp(*bind, uri.limits, sensor, clock, tx),
        GpsDevice::Gpsd { host, port } => spawn_gpsd(host, *port, uri.limits, sensor, clock, tx),
    }
}

fn link(sensor: usize, clock: Clock, tx: Sender<SensorMessage>) -> Link {
    Link {
        sensor,
        clock,
        tx,
        stop: Arc::new(AtomicBool::new(false)),
    }
}

/// Starts reading NMEA from the serial port `path` at `baud`.
///
/// A port that cannot be opened, or fails or hangs up while read (a USB receiver unplugged),
/// is [`SensorEvent::Lost`]; the port is opened again with backoff, and
/// [`SensorEvent::Restored`] follows once it opens.
pub fn spawn_nmea_serial(
    path: &str,
    baud: u32,
    limits: GpsLimits,
    sensor: usize,
    clock: Clock,
    tx: Sender<SensorMessage>,
) -> Result<GpsHandle, GpsError> {
    let name = GpsUri {
        device: GpsDevice::Serial {
            path: path.into(),
            baud,
        },
        limits,
    }
    .to_string();
    let path = path.to_string();
    start(name, None, link(sensor, clock, tx), move |link| {
        serial::run(&path, baud, limits, &link)
    })
}

mod serial {
    use std::io::{ErrorKind, Read};

    use super::{Backoff, GpsLimits, Link, NmeaDecoder, POLL};
    use sflm_control::SensorEvent;

    pub(super) fn run(path: &str, baud: u32, limits: GpsLimits, link: &Link) {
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
}

/// The largest datagram read; longer ones are cut by the socket (and their last line then
/// rejected as truncated).
const MAX_DATAGRAM: usize = 65_536;

/// Starts listening for NMEA datagrams on `bind` (port 0: a free port, see
/// [`GpsHandle::local_addr`]). Each datagram holds one or more sentences; its end ends its last
/// line. A UDP source has no connection to lose: a silent sender is the fusion's timeout.
pub fn spawn_nmea_udp(
    bind: SocketAddr,
    limits: GpsLimits,
    sensor: usize,
    clock: Clock,
    tx: Sender<SensorMessage>,
) -> Result<GpsHandle, GpsError> {
    let name = GpsUri {
        device: GpsDevice::Udp { bind },
        limits,
    }
    .to_string();
    let io = |source| GpsError::Io {
        what: name.clone(),
        source,
    };
    let socket = UdpSocket::bind(bind).map_err(io)?;
    socket.set_read_timeout(Some(POLL)).map_err(io)?;
    let local = socket.local_addr().map_err(io)?;
    start(name.clone(), Some(local), link(sensor, clock, tx), move |link| {
        let mut decoder = NmeaDecoder::new(limits);
        let mut buf = vec![0u8; MAX_DATAGRAM];
        let mut backoff = Backoff::new();
        let mut lost = false;
        while !link.stopped() {
            match socket.recv(&mut buf) {
                Ok(n) => {
                    if std::mem::take(&mut lost) && !link.send(SensorEvent::Restored) {
                        return;
                    }
                    backoff.reset();
                    let t_s = link.clock.now_s();
                    let mut alive = true;
                    decoder.push(&buf[..n], t_s, &mut |e| alive &= link.send(e));
                    decoder.end_of_input(t_s, &mut |e| alive &= link.send(e));
                    if !alive {
                        return;
                    }
                }
                Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    if !std::mem::take(&mut lost) {
                        decoder.reset();
                        if !link.send(SensorEvent::Lost {
                            reason: format!("{name}: {e}"),
                        }) {
                            return;
                        }
                    }
                    lost = true;
                    if !backoff.wait(&link) {
                        return;
                    }
                }
            }
        }
    })
}

/// Starts reading gpsd's reports from `host:port`: see [`crate::gpsd`].
pub fn spawn_gpsd(
    host: &str,
    port: u16,
    limits: GpsLimits,
    sensor: usize,
    clock: Clock,
    tx: Sender<SensorMessage>,
) -> Result<GpsHandle, GpsError> {
    let name = GpsUri {
        device: GpsDevice::Gpsd {
            host: host.into(),
            port,
        },
        limits,
    }
    .to_string();
    let host = host.to_string();
    start(name, None, link(sensor, clock, tx), move |link| {
        crate::gpsd::run(&host, port, limits, &link)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_jump_check_uses_the_fix_times_and_wraps_at_midnight() {
        let mut p = Plausibility::new(GpsLimits::default());
        assert!(p.check(Some(86_399.9), 10.0, 2.0).is_ok());
        // 0.2 s later by the fixes, though received at once: 5 · 0.2 + 0.5 = 1.5 m/s allowed.
        assert!(p.check(Some(0.1), 10.0, 3.4).is_ok());
        let e = p.check(Some(0.3), 10.0, 5.0).unwrap_err();
        assert!(e.contains("impossible speed jump 3.40 → 5.00 m/s in 0.20 s"), "{e}");
        assert!(p.check(None, 11.0, 40.0).unwrap_err().contains("out of range"));
    }

    #[test]
    fn backoff_doubles_to_five_seconds() {
        let mut b = Backoff::new();
        let seen: Vec<f64> = (0..6).map(|_| b.advance()).collect();
        assert_eq!(seen, [0.5, 1.0, 2.0, 4.0, 5.0, 5.0]);
        b.reset();
        assert_eq!(b.advance(), 0.5);
    }
}
