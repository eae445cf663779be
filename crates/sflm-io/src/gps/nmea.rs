//! NMEA 0183 sentences as far as a ground speed needs them: `RMC` (position, speed, course,
//! validity), `VTG` (speed and course) and `GGA` (fix quality), checked field by field.
//!
//! [`parse`] reads one sentence; [`NmeaDecoder`](crate::NmeaDecoder) cuts a byte stream into
//! sentences. Every malformed input is an [`NmeaError`] naming what was wrong; nothing here
//! panics or allocates on the way to a valid sentence.
//!
//! Written by hand rather than with the `nmea` crate (0.8): that crate's VTG parser skips the
//! km/h field (a comma is missing between the `N` and the km/h value), it gives speeds as `f32`,
//! its errors name neither the field nor the value, and it brings `nom`, `chrono`, `heapless`,
//! `arrayvec` and `num-traits` for three sentences.

/// Metres per second in one knot (1852 m per hour): NMEA speeds over ground are in knots.
pub const MPS_PER_KNOT: f64 = 1852.0 / 3600.0;

/// The longest line accepted, bytes, line end excluded. NMEA 0183 allows 82 characters with
/// `$` and CR LF; some receivers write longer proprietary sentences, so this leaves room.
pub const MAX_LINE: usize = 256;

/// Why a line is not a usable sentence.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum NmeaError {
    /// The line is longer than [`MAX_LINE`].
    #[error("line longer than {max} bytes (NMEA 0183 allows 82)")]
    TooLong {
        /// The longest line accepted.
        max: usize,
    },
    /// The line holds a byte that is not printable ASCII: binary data, a wrong baud rate.
    #[error("binary data: byte 0x{byte:02X} at offset {offset} (expected printable ASCII)")]
    NotText {
        /// The byte.
        byte: u8,
        /// Where it is in the line.
        offset: usize,
    },
    /// The line does not start with `$`.
    #[error("not a sentence: {found:?} (expected '$' first)")]
    NoStart {
        /// The start of the line.
        found: String,
    },
    /// The sentence has no `*hh` checksum: it was cut off (or the receiver sends none, which
    /// this parser does not accept).
    #[error("truncated sentence {found:?} (expected it to end in \"*hh\", a checksum of two hex digits)")]
    Truncated {
        /// The start of the sentence.
        found: String,
    },
    /// The checksum does not match the sentence.
    #[error("bad checksum in {kind} sentence: computed {computed:02X}, found {found:?}")]
    BadChecksum {
        /// The sentence's address field (`GPRMC`).
        kind: String,
        /// The XOR of the bytes between `$` and `*`.
        computed: u8,
        /// What the sentence carries.
        found: String,
    },
    /// The sentence has fewer fields than its type needs.
    #[error("{kind} sentence with {got} fields (expected at least {expected})")]
    TooFewFields {
        /// The sentence's address field.
        kind: String,
        /// Fields after the address.
        got: usize,
        /// Fields needed.
        expected: usize,
    },
    /// A field has a value it cannot have.
    #[error("{kind} field {index} ({field}): {value:?} (expected {expected})")]
    BadField {
        /// The sentence's address field.
        kind: String,
        /// The field's number, 1 for the first after the address.
        index: usize,
        /// What the field holds.
        field: &'static str,
        /// Its text.
        value: String,
        /// What is accepted.
        expected: &'static str,
    },
}

/// A recommended-minimum sentence (`$--RMC`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rmc {
    /// UTC time of the fix, seconds after midnight.
    pub utc_s: Option<f64>,
    /// Status `A` and, where the sentence has one, a mode other than `N` (no fix), `E`
    /// (estimated), `M` (manual) or `S` (simulator).
    pub valid: bool,
    /// Latitude, degrees north.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees east.
    pub lon_deg: Option<f64>,
    /// Speed over ground, knots.
    pub speed_knots: Option<f64>,
    /// Course over ground, degrees from true north.
    pub course_deg: Option<f64>,
}

/// A course and speed sentence (`$--VTG`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vtg {
    /// Whether the mode (NMEA 2.3 and later) is not `N`, `E`, `M` or `S`; `true` without one.
    pub valid: bool,
    /// Course over ground, degrees from true north.
    pub course_deg: Option<f64>,
    /// Speed over ground, knots.
    pub speed_knots: Option<f64>,
    /// Speed over ground, km/h.
    pub speed_kmh: Option<f64>,
}

impl Vtg {
    /// The speed in m/s: from the km/h field if present (its three decimals are the finer
    /// step), else from the knots.
    pub fn speed_mps(&self) -> Option<f64> {
        self.speed_kmh
            .map(|v| v / 3.6)
            .or(self.speed_knots.map(|v| v * MPS_PER_KNOT))
    }
}

/// A fix sentence (`$--GGA`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gga {
    /// UTC time of the fix, seconds after midnight.
    pub utc_s: Option<f64>,
    /// Latitude, degrees north.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees east.
    pub lon_deg: Option<f64>,
    /// Fix quality: 0 none, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float, 6 estimated, …
    pub quality: u8,
}

impl Gga {
    /// Whether the quality is a measured fix (not 0 none, 6 estimated, 7 manual or 8
    /// simulator).
    pub fn valid(&self) -> bool {
        !matches!(self.quality, 0 | 6 | 7 | 8)
    }
}

/// One checked sentence.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Sentence {
    /// `$--RMC`.
    Rmc(Rmc),
    /// `$--VTG`.
    Vtg(Vtg),
    /// `$--GGA`.
    Gga(Gga),
    /// Any other sentence with a good checksum (`GSV`, `GSA`, proprietary ones): not used.
    Other,
}

/// Parses one line (a trailing CR LF is allowed): checks length, bytes, `$`, checksum, then
/// the fields of RMC, VTG and GGA.
pub fn parse(line: &[u8]) -> Result<Sentence, NmeaError> {
    let mut line = line;
    while let [rest @ .., b'\r' | b'\n'] = line {
        line = rest;
    }
    if line.len() > MAX_LINE {
        return Err(NmeaError::TooLong { max: MAX_LINE });
    }
    if let Some(offset) = line.iter().position(|b| !(0x20..=0x7E).contains(b)) {
        return Err(NmeaError::NotText {
            byte: line[offset],
            offset,
        });
    }
    // Printable ASCII only from here, so every byte offset is a char boundary.
    let text = std::str::from_utf8(line).unwrap_or_default();
    let Some(body_and_sum) = text.strip_prefix('$') else {
        return Err(NmeaError::NoStart { found: head(text) });
    };
    let Some((body, sum)) = body_and_sum.rsplit_once('*') else {
        return Err(NmeaError::Truncated { found: head(text) });
    };
    let kind = body.split(',').next().unwrap_or_default();
    let computed = body.bytes().fold(0u8, |a, b| a ^ b);
    if sum.is_empty() || sum.len() == 1 && sum.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(NmeaError::Truncated { found: head(text) });
    }
    let found = match sum.as_bytes() {
        [a, b] if a.is_ascii_hexdigit() && b.is_ascii_hexdigit() => u8::from_str_radix(sum, 16).ok(),
        _ => None,
    };
    if found != Some(computed) {
        return Err(NmeaError::BadChecksum {
            kind: kind.to_string(),
            computed,
            found: sum.to_string(),
        });
    }
    let fields = Fields { kind, rest: body };
    match kind.get(kind.len().saturating_sub(3)..) {
        Some("RMC") if kind.len() == 5 => rmc(&fields).map(Sentence::Rmc),
        Some("VTG") if kind.len() == 5 => vtg(&fields).map(Sentence::Vtg),
        Some("GGA") if kind.len() == 5 => gga(&fields).map(Sentence::Gga),
        _ => Ok(Sentence::Other),
    }
}

/// The first 24 characters of a line, for messages.
fn head(text: &str) -> String {
    text.chars().take(24).collect()
}

/// The fields of a sentence after its address.
struct Fields<'a> {
    kind: &'a str,
    rest: &'a str,
}

impl<'a> Fields<'a> {
    /// Fields `1 ..= n` (field 0 is the address), or `TooFewFields`.
    fn take<const N: usize>(&self) -> Result<[&'a str; N], NmeaError> {
        let mut out = [""; N];
        let mut it = self.rest.split(',').skip(1);
        for (i, slot) in out.iter_mut().enumerate() {
            *slot = it.next().ok_or_else(|| NmeaError::TooFewFields {
                kind: self.kind.to_string(),
                got: i,
                expected: N,
            })?;
        }
        Ok(out)
    }

    /// The optional field `index` (1-based) beyond the required ones.
    fn optional(&self, index: usize) -> Option<&'a str> {
        self.rest.split(',').nth(index).filter(|s| !s.is_empty())
    }

    fn bad(&self, index: usize, field: &'static str, value: &str, expected: &'static str) -> NmeaError {
        NmeaError::BadField {
            kind: self.kind.to_string(),
            index,
            field,
            value: value.to_string(),
            expected,
        }
    }

    /// A plain decimal number (digits, one optional point, no sign unless `signed`) or empty.
    fn number(
        &self,
        index: usize,
        value: &str,
        field: &'static str,
        lo: f64,
        hi: f64,
        expected: &'static str,
    ) -> Result<Option<f64>, NmeaError> {
        if value.is_empty() {
            return Ok(None);
        }
        let digits = value.strip_prefix('-').filter(|_| lo < 0.0).unwrap_or(value);
        let plain = !digits.is_empty()
            && digits.bytes().all(|b| b.is_ascii_digit() || b == b'.')
            && digits.bytes().filter(|&b| b == b'.').count() <= 1
            && digits != ".";
        match value.parse::<f64>() {
            Ok(v) if plain && v.is_finite() && (lo..=hi).contains(&v) => Ok(Some(v)),
            _ => Err(self.bad(index, field, value, expected)),
        }
    }

    /// `hhmmss` or `hhmmss.s…` as seconds after midnight, or empty.
    fn time(&self, index: usize, value: &str) -> Result<Option<f64>, NmeaError> {
        const EXPECTED: &str = "UTC hhmmss or hhmmss.ss";
        if value.is_empty() {
            return Ok(None);
        }
        let b = value.as_bytes();
        let ok = b.len() >= 6 && b[..6].iter().all(u8::is_ascii_digit) && (b.len() == 6 || b[6] == b'.');
        let frac = if b.len() > 7 {
            self.number(index, &value[6..], "time", 0.0, 1.0, EXPECTED)?
        } else {
            Some(0.0)
        };
        let num = |i: usize| f64::from((b[i] - b'0') * 10 + (b[i + 1] - b'0'));
        if !ok || frac.is_none() || num(0) >= 24.0 || num(2) >= 60.0 || num(4) >= 61.0 {
            return Err(self.bad(index, "time", value, EXPECTED));
        }
        Ok(Some(num(0) * 3600.0 + num(2) * 60.0 + num(4) + frac.unwrap_or(0.0)))
    }

    /// `ddmm.mmmm` (latitude, `max_deg` 90) or `dddmm.mmmm` (longitude, 180) with its
    /// hemisphere letter, as signed degrees, or both empty.
    fn angle(
        &self,
        index: usize,
        value: &str,
        hemi: &str,
        letters: [&str; 2],
        max_deg: f64,
    ) -> Result<Option<f64>, NmeaError> {
        let (field, expected, hemi_expected) = if max_deg < 100.0 {
            ("latitude", "ddmm.mmmm, at most 90°", "N or S")
        } else {
            ("longitude", "dddmm.mmmm, at most 180°", "E or W")
        };
        let Some(v) = self.number(index, value, field, 0.0, max_deg * 100.0, expected)? else {
            return match hemi {
                "" => Ok(None),
                _ => Err(self.bad(index, field, value, expected)),
            };
        };
        let deg = (v / 100.0).floor();
        let min = v - deg * 100.0;
        if min >= 60.0 || deg + min / 60.0 > max_deg {
            return Err(self.bad(index, field, value, expected));
        }
        let a = deg + min / 60.0;
        match hemi {
            h if h == letters[0] => Ok(Some(a)),
            h if h == letters[1] => Ok(Some(-a)),
            h => Err(self.bad(index + 1, "hemisphere", h, hemi_expected)),
        }
    }

    /// A unit letter: `want` or empty.
    fn unit(&self, index: usize, value: &str, want: &'static str, field: &'static str) -> Result<(), NmeaError> {
        if value.is_empty() || value == want {
            Ok(())
        } else {
            Err(self.bad(index, field, value, want))
        }
    }

    /// The FAA mode indicator (NMEA 2.3): `true` unless it says the fix is not measured.
    fn mode(&self, index: usize) -> Result<bool, NmeaError> {
        match self.optional(index) {
            None => Ok(true),
            Some("A" | "D" | "P" | "R" | "F") => Ok(true),
            Some("N" | "E" | "M" | "S") => Ok(false),
            Some(m) => Err(self.bad(index, "mode", m, "one of A, D, P, R, F, E, M, S, N")),
        }
    }
}

const SPEED_KNOTS: &str = "knots, 0 ..= 9999";
const COURSE: &str = "degrees, 0 ..= 360";

fn rmc(f: &Fields<'_>) -> Result<Rmc, NmeaError> {
    let [time, status, lat, ns, lon, ew, speed, course] = f.take::<8>()?;
    let utc_s = f.time(1, time)?;
    let status_ok = match status {
        "A" => true,
        "V" => false,
        s => return Err(f.bad(2, "status", s, "A (valid) or V (void)")),
    };
    let lat_deg = f.angle(3, lat, ns, ["N", "S"], 90.0)?;
    let lon_deg = f.angle(5, lon, ew, ["E", "W"], 180.0)?;
    let speed_knots = f.number(7, speed, "speed", 0.0, 9999.0, SPEED_KNOTS)?;
    let course_deg = f.number(8, course, "course", 0.0, 360.0, COURSE)?;
    let valid = status_ok && f.mode(12)?;
    Ok(Rmc {
        utc_s,
        valid,
        lat_deg,
        lon_deg,
        speed_knots,
        course_deg,
    })
}

fn vtg(f: &Fields<'_>) -> Result<Vtg, NmeaError> {
    let [course, t, _magnetic, m, knots, n, kmh, k] = f.take::<8>()?;
    let course_deg = f.number(1, course, "course", 0.0, 360.0, COURSE)?;
    f.unit(2, t, "T", "true-course letter")?;
    f.unit(4, m, "M", "magnetic-course letter")?;
    let speed_knots = f.number(5, knots, "speed", 0.0, 9999.0, SPEED_KNOTS)?;
    f.unit(6, n, "N", "knots letter")?;
    let speed_kmh = f.number(7, kmh, "speed", 0.0, 18518.0, "km/h, 0 ..= 18518")?;
    f.unit(8, k, "K", "km/h letter")?;
    let valid = f.mode(9)?;
    Ok(Vtg {
        valid,
        course_deg,
        speed_knots,
        speed_kmh,
    })
}

fn gga(f: &Fields<'_>) -> Result<Gga, NmeaError> {
    let [time, lat, ns, lon, ew, quality] = f.take::<6>()?;
    let utc_s = f.time(1, time)?;
    let lat_deg = f.angle(2, lat, ns, ["N", "S"], 90.0)?;
    let lon_deg = f.angle(4, lon, ew, ["E", "W"], 180.0)?;
    let quality = match quality.as_bytes() {
        [q @ b'0'..=b'8'] => q - b'0',
        _ => return Err(f.bad(6, "fix quality", quality, "0 ..= 8")),
    };
    Ok(Gga {
        utc_s,
        lat_deg,
        lon_deg,
        quality,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_classic_rmc_example_parses() {
        let s = parse(b"$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\r\n").unwrap();
        let Sentence::Rmc(r) = s else { panic!("{s:?}") };
        assert!(r.valid);
        assert_eq!(r.utc_s, Some(12.0 * 3600.0 + 35.0 * 60.0 + 19.0));
        assert!((r.lat_deg.unwrap() - (48.0 + 7.038 / 60.0)).abs() < 1e-12);
        assert!((r.lon_deg.unwrap() - (11.0 + 31.0 / 60.0)).abs() < 1e-12);
        assert_eq!((r.speed_knots, r.course_deg), (Some(22.4), Some(84.4)));
    }

    #[test]
    fn numbers_are_plain_decimals() {
        let f = Fields {
            kind: "GPRMC",
            rest: "GPRMC",
        };
        for bad in ["inf", "NaN", "1e3", "+1", "-1", ".", "1.2.3", " 1"] {
            assert!(f.number(7, bad, "speed", 0.0, 9999.0, SPEED_KNOTS).is_err(), "{bad}");
        }
        assert_eq!(f.number(7, "0.5", "speed", 0.0, 9999.0, SPEED_KNOTS), Ok(Some(0.5)));
        assert_eq!(f.number(7, "", "speed", 0.0, 9999.0, SPEED_KNOTS), Ok(None));
        assert_eq!(f.time(1, "235960.5"), Ok(Some(86400.5)));
        assert!(f.time(1, "2400").is_err() && f.time(1, "246000").is_err() && f.time(1, "120000.x").is_err());
    }
}
