//! [`NmeaDecoder`]: an NMEA byte stream (serial port, UDP datagrams, a file) cut into sentences
//! and turned into readings and counted rejections. The sentences themselves are parsed by
//! [`super::nmea`]; the speed is judged by [`super::limits`].

use sflm_control::{GeoFix, SensorEvent, SpeedReading};

use super::limits::{GpsLimits, Plausibility, rejected};
use super::nmea::{self, MAX_LINE, MPS_PER_KNOT, Sentence};

/// How long a VTG sentence is ignored after an RMC: a receiver that sends both gives one
/// reading per fix (the RMC's, which has the position).
const RMC_PREFERRED_S: f64 = 2.0;
/// A GGA position older than this is not attached to a VTG reading.
const GGA_MAX_AGE_S: f64 = 2.0;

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
