//! The gpsd backend: gpsd's JSON protocol over TCP.
//!
//! On connecting it sends `?WATCH={"enable":true,"json":true}` and reads one JSON report per
//! line. Only `TPV` reports are used: `mode` ≥ 2 (a 2-D or 3-D fix) with a `speed` (m/s) is a
//! reading, with `lat`, `lon` and `track` as its fix and `time` (the fix's UTC) for the jump
//! check; a TPV without a fix or a speed, or a line that is not JSON, is rejected. The other
//! classes (`VERSION`, `DEVICES`, `WATCH`, `SKY`, …) are ignored. gpsd closing the connection,
//! or not being reachable, is [`SensorEvent::Lost`]; the backend reconnects with backoff and
//! sends [`SensorEvent::Restored`] once connected.
//!
//! [`GpsdDecoder`] is the part without a socket: bytes in, events out; `spawn` (through [`super::spawn_gps`]) runs the
//! backend on its thread.

use std::io::{ErrorKind, Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::Duration;

use serde::Deserialize;
use sflm_control::{GeoFix, SensorEvent, SpeedReading};

use super::error::GpsError;
use super::limits::{GpsLimits, Plausibility, rejected};
use super::runtime::{Backoff, GpsHandle, Link, POLL, start};

/// The command that starts JSON reports.
pub const WATCH: &str = "?WATCH={\"enable\":true,\"json\":true}\n";

/// The longest report line accepted, bytes: gpsd's own limit for a response is 10 240
/// (`GPS_JSON_RESPONSE_MAX`); a longer line is rejected and skipped.
pub const MAX_REPORT: usize = 16_384;

/// How long a connection attempt may take.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(1);

/// The fields of a report this backend reads; gpsd sends many more.
#[derive(Debug, Deserialize)]
struct Report {
    class: String,
    #[serde(default)]
    mode: u8,
    time: Option<String>,
    lat: Option<f64>,
    lon: Option<f64>,
    track: Option<f64>,
    speed: Option<f64>,
}

/// Seconds after midnight of an ISO 8601 UTC time (`2022-06-15T10:00:00.200Z`).
fn seconds_of_day(time: &str) -> Option<f64> {
    let (_, clock) = time.split_once('T')?;
    let clock = clock.strip_suffix('Z').unwrap_or(clock);
    let mut it = clock.splitn(3, ':');
    let h: u8 = it.next()?.parse().ok()?;
    let m: u8 = it.next()?.parse().ok()?;
    let s: f64 = it.next()?.parse().ok()?;
    (h < 24 && m < 60 && (0.0..61.0).contains(&s)).then(|| f64::from(h) * 3600.0 + f64::from(m) * 60.0 + s)
}

/// What one line means.
fn event(line: &[u8], t_s: f64, check: &mut Plausibility) -> Option<SensorEvent> {
    let report: Report = match serde_json::from_slice(line) {
        Ok(r) => r,
        Err(e) => {
            let head: String = String::from_utf8_lossy(&line[..line.len().min(40)]).into();
            return Some(rejected(format!("gpsd report {head:?} is not JSON of a report: {e}")));
        }
    };
    if report.class != "TPV" {
        return None;
    }
    if report.mode < 2 {
        return Some(rejected(format!(
            "gpsd TPV without a fix (mode {}, expected 2 or 3)",
            report.mode
        )));
    }
    let Some(speed) = report.speed else {
        return Some(rejected("gpsd TPV without a speed".into()));
    };
    let utc_s = report.time.as_deref().and_then(seconds_of_day);
    if let Err(reason) = check.check(utc_s, t_s, speed) {
        return Some(rejected(reason));
    }
    let fix = match (report.lat, report.lon) {
        (Some(lat_deg), Some(lon_deg)) => Some(GeoFix {
            lat_deg,
            lon_deg,
            course_deg: report.track,
        }),
        _ => None,
    };
    Some(SensorEvent::Reading(SpeedReading {
        t_s,
        speed_mps: Some(speed),
        odometer_m: None,
        fix,
    }))
}

fn connect(host: &str, port: u16) -> std::io::Result<TcpStream> {
    let mut last = std::io::Error::new(ErrorKind::NotFound, "the host name resolves to no address");
    for addr in (host, port).to_socket_addrs()? {
        match TcpStream::connect_timeout(&addr, CONNECT_TIMEOUT) {
            Ok(s) => return Ok(s),
            Err(e) => last = e,
        }
    }
    Err(last)
}

/// Cuts gpsd's byte stream into report lines and turns them into [`SensorEvent`]s, as the
/// gpsd backend does with what it reads: a [`SensorEvent::Reading`] per `TPV` with a fix and a
/// speed that passes the [`GpsLimits`], a [`SensorEvent::Rejected`] per `TPV` without one and
/// per line that is not JSON of a report; the other classes give nothing.
///
/// A line longer than [`MAX_REPORT`] is rejected once and skipped to its end, so the decoder's
/// memory is fixed. An empty line gives nothing; bytes after the last newline wait for more.
///
/// ```
/// use sflm_control::SensorEvent;
/// use sflm_io::GpsLimits;
/// use sflm_io::gpsd::GpsdDecoder;
///
/// let mut decoder = GpsdDecoder::new(GpsLimits::default());
/// let mut events = Vec::new();
/// let text = b"{\"class\":\"VERSION\"}\n{\"class\":\"TPV\",\"mode\":3,\"speed\":1.5}\n{\"class\":";
/// decoder.push(text, 0.25, &mut |e| events.push(e));
/// let [SensorEvent::Reading(r)] = &events[..] else { panic!("{events:?}") };
/// assert_eq!((r.t_s, r.speed_mps), (0.25, Some(1.5)));
/// ```
#[derive(Debug, Clone)]
pub struct GpsdDecoder {
    check: Plausibility,
    line: Vec<u8>,
    overflow: bool,
}

impl GpsdDecoder {
    /// A decoder passing on readings within `limits`.
    pub fn new(limits: GpsLimits) -> Self {
        Self {
            check: Plausibility::new(limits),
            // Real reports are under 1 kB; the buffer grows to MAX_REPORT at most.
            line: Vec::with_capacity(4096),
            overflow: false,
        }
    }

    /// Decodes `bytes` received at `t_s` on the shared clock, calling `emit` for every event.
    pub fn push(&mut self, bytes: &[u8], t_s: f64, emit: &mut dyn FnMut(SensorEvent)) {
        for &b in bytes {
            if b == b'\n' {
                if !std::mem::take(&mut self.overflow)
                    && !self.line.is_empty()
                    && let Some(e) = event(&self.line, t_s, &mut self.check)
                {
                    emit(e);
                }
                self.line.clear();
            } else if self.overflow {
            } else if self.line.len() == MAX_REPORT {
                self.overflow = true;
                self.line.clear();
                emit(rejected(format!("gpsd report longer than {MAX_REPORT} bytes")));
            } else {
                self.line.push(b);
            }
        }
    }
}

/// Why a connection ended, or `None` when the backend is to stop.
fn session(stream: &mut TcpStream, limits: GpsLimits, link: &Link) -> Option<String> {
    let mut decoder = GpsdDecoder::new(limits);
    let mut buf = [0u8; 4096];
    loop {
        if link.stopped() {
            return None;
        }
        let n = match stream.read(&mut buf) {
            Ok(0) => return Some("gpsd closed the connection".into()),
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                continue;
            }
            Err(e) => return Some(e.to_string()),
        };
        let t_s = link.clock.now_s();
        let mut alive = true;
        decoder.push(&buf[..n], t_s, &mut |e| alive &= link.send(e));
        if !alive {
            return None;
        }
    }
}

/// Starts reading gpsd's reports from `host:port` on `link` (named `name`): see the
/// [module docs](self).
pub(super) fn spawn(name: String, link: Link, host: &str, port: u16, limits: GpsLimits) -> Result<GpsHandle, GpsError> {
    let host = host.to_string();
    start(name, None, link, move |link| run(&host, port, limits, &link))
}

/// The thread's loop: connect, watch and decode until lost, reconnect with backoff, until
/// stopped.
fn run(host: &str, port: u16, limits: GpsLimits, link: &Link) {
    let mut backoff = Backoff::new();
    let mut lost = false;
    let what = format!("gpsd at {host}:{port}");
    while !link.stopped() {
        let reason = match connect(host, port).and_then(|mut s| {
            s.set_read_timeout(Some(POLL))?;
            s.write_all(WATCH.as_bytes())?;
            Ok(s)
        }) {
            Ok(mut stream) => {
                if std::mem::take(&mut lost) && !link.send(SensorEvent::Restored) {
                    return;
                }
                backoff.reset();
                match session(&mut stream, limits, link) {
                    Some(reason) => reason,
                    None => return,
                }
            }
            Err(e) => format!("cannot connect: {e}"),
        };
        if !std::mem::replace(&mut lost, true)
            && !link.send(SensorEvent::Lost {
                reason: format!("{what}: {reason}"),
            })
        {
            return;
        }
        if !backoff.wait(link) {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tpv_times_are_seconds_of_day() {
        assert_eq!(seconds_of_day("2022-06-15T10:00:00.200Z"), Some(36_000.2));
        assert_eq!(seconds_of_day("2022-06-15T23:59:60Z"), Some(86_400.0));
        assert_eq!(seconds_of_day("2022-06-15"), None);
        assert_eq!(seconds_of_day("2022-06-15T24:00:00Z"), None);
    }

    #[test]
    fn tpv_reports_become_readings_or_rejections() {
        let mut check = Plausibility::new(GpsLimits::default());
        let tpv = br#"{"class":"TPV","device":"/dev/pts/3","mode":3,"time":"2022-06-15T10:00:00.200Z","lat":44.8,"lon":10.3,"track":40.0,"speed":1.515}"#;
        let Some(SensorEvent::Reading(r)) = event(tpv, 1.0, &mut check) else {
            panic!()
        };
        assert_eq!((r.speed_mps, r.t_s, r.odometer_m), (Some(1.515), 1.0, None));
        assert_eq!(
            r.fix,
            Some(GeoFix {
                lat_deg: 44.8,
                lon_deg: 10.3,
                course_deg: Some(40.0)
            })
        );
        assert_eq!(event(br#"{"class":"SKY","satellites":[]}"#, 1.0, &mut check), None);
        let no_fix = event(br#"{"class":"TPV","mode":1}"#, 1.0, &mut check);
        assert!(matches!(no_fix, Some(SensorEvent::Rejected { reason }) if reason.contains("mode 1")));
        let garbage = event(b"{\"class\":\"TPV\",\xff", 1.0, &mut check);
        assert!(matches!(garbage, Some(SensorEvent::Rejected { reason }) if reason.contains("not JSON")));
    }
}
