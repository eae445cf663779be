//! A GPS receiver on the vehicle: NMEA 0183 `RMC` and `VTG` sentences at a fixed rate, with
//! seeded position and speed noise and a latency (documented in `docs/RECORDING.md`).
//!
//! The fix sent at `t` describes the vehicle at `t − latency_s` (clamped to the start): the
//! sentence's UTC time is the time it is sent, so the latency shows only as the lag of position
//! and speed behind the truth, as on a real receiver. Positions are the row's origin moved
//! `x` metres along the row heading on a spherical Earth.

use serde::{Deserialize, Serialize};

use crate::error::{SimError, check};
use crate::motion::MotionProfile;
use crate::rng::Rng;

/// Mean Earth radius, metres (IUGG).
const EARTH_RADIUS_M: f64 = 6_371_008.8;
/// Metres per second in one knot (1852 m per hour).
pub const MPS_PER_KNOT: f64 = 1852.0 / 3600.0;
/// Date of every recording's fixes (`ddmmyy`): fixed, so recordings are reproducible.
const DATE: &str = "150622";
/// UTC time of `t = 0`, seconds after midnight (10:00:00).
const START_UTC_S: f64 = 36_000.0;

/// The GPS receiver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpsConfig {
    /// Sentence pairs (RMC + VTG) per second, 1..=10 Hz.
    pub rate_hz: f64,
    /// Latitude of the vehicle at `x = 0`, degrees north.
    pub origin_lat_deg: f64,
    /// Longitude of the vehicle at `x = 0`, degrees east.
    pub origin_lon_deg: f64,
    /// Row heading: direction of travel, degrees clockwise from true north.
    pub heading_deg: f64,
    /// Standard deviation of the position error, metres, per axis (independent per fix).
    pub position_sigma_m: f64,
    /// Standard deviation of the speed error, m/s (independent per fix).
    pub speed_sigma_mps: f64,
    /// Age of a fix when it is sent, seconds.
    pub latency_s: f64,
}

impl Default for GpsConfig {
    /// A consumer receiver: 5 Hz, 0.5 m, 0.05 m/s, 0.1 s latency; a row heading north-east
    /// in the Po valley.
    fn default() -> Self {
        Self {
            rate_hz: 5.0,
            origin_lat_deg: 44.8,
            origin_lon_deg: 10.3,
            heading_deg: 40.0,
            position_sigma_m: 0.5,
            speed_sigma_mps: 0.05,
            latency_s: 0.1,
        }
    }
}

impl GpsConfig {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        check("gps.rate_hz", self.rate_hz, 1.0, 10.0)?;
        check("gps.origin_lat_deg", self.origin_lat_deg, -85.0, 85.0)?;
        check("gps.origin_lon_deg", self.origin_lon_deg, -180.0, 180.0)?;
        check("gps.heading_deg", self.heading_deg, 0.0, 360.0)?;
        check("gps.position_sigma_m", self.position_sigma_m, 0.0, 100.0)?;
        check("gps.speed_sigma_mps", self.speed_sigma_mps, 0.0, 10.0)?;
        check("gps.latency_s", self.latency_s, 0.0, 5.0)
    }
}

/// The XOR of the bytes between `$` and `*`, as two hex digits.
pub fn checksum(body: &str) -> String {
    format!("{:02X}", body.bytes().fold(0u8, |a, b| a ^ b))
}

fn sentence(body: &str) -> String {
    format!("${body}*{}\r\n", checksum(body))
}

/// `ddmm.mmmmm` or `dddmm.mmmmm` and the hemisphere letter.
fn angle(deg: f64, width: usize, pos: char, neg: char) -> (String, char) {
    let hemi = if deg < 0.0 { neg } else { pos };
    let a = deg.abs();
    let mut d = a.floor();
    let mut m = (a - d) * 60.0;
    // Rounding to 5 decimals may carry into the degrees.
    if (m * 1e5).round() >= 60.0 * 1e5 {
        d += 1.0;
        m = 0.0;
    }
    (format!("{:0width$}{:08.5}", d as u32, m, width = width), hemi)
}

fn utc(t_s: f64) -> String {
    let c = ((START_UTC_S + t_s) * 100.0).round() as u64;
    let (h, m, s, cs) = (c / 360_000 % 24, c / 6000 % 60, c / 100 % 60, c % 100);
    format!("{h:02}{m:02}{s:02}.{cs:02}")
}

/// The `gps.nmea` text for a pass of `duration_s` seconds (fixes at `k / rate_hz` while
/// `<= duration_s`), RMC then VTG per fix, CRLF line ends.
pub(crate) fn nmea(gps: &GpsConfig, motion: &MotionProfile, length_m: f64, duration_s: f64, seed: u64) -> String {
    let mut rng = Rng::new(seed, 0x4750_5300);
    let mut out = String::new();
    let dt = 1.0 / gps.rate_hz;
    let heading = gps.heading_deg.to_radians();
    let lat0 = gps.origin_lat_deg.to_radians();
    let course = gps.heading_deg.rem_euclid(360.0);
    // The truth at the fix times, integrated on a fine grid (midpoint rule).
    let mut x = 0.0;
    let mut t_int = 0.0;
    let step = 1e-3;
    let mut k = 0u64;
    loop {
        let t = k as f64 * dt;
        if t > duration_s + 1e-9 {
            break;
        }
        let t_fix = (t - gps.latency_s).max(0.0);
        while t_int + step <= t_fix {
            x += step * motion.speed_at(t_int + step / 2.0, length_m, seed);
            t_int += step;
        }
        let x_fix = x + (t_fix - t_int) * motion.speed_at((t_int + t_fix) / 2.0, length_m, seed);
        let v = motion.speed_at(t_fix, length_m, seed);
        let along = x_fix + gps.position_sigma_m * rng.normal();
        let across = gps.position_sigma_m * rng.normal();
        let v_meas = (v + gps.speed_sigma_mps * rng.normal()).max(0.0);
        let north = along * heading.cos() - across * heading.sin();
        let east = along * heading.sin() + across * heading.cos();
        let lat = gps.origin_lat_deg + (north / EARTH_RADIUS_M).to_degrees();
        let lon = gps.origin_lon_deg + (east / (EARTH_RADIUS_M * lat0.cos())).to_degrees();
        let (lat_s, ns) = angle(lat, 2, 'N', 'S');
        let (lon_s, ew) = angle(lon, 3, 'E', 'W');
        let knots = v_meas / MPS_PER_KNOT;
        let time = utc(t);
        out.push_str(&sentence(&format!(
            "GPRMC,{time},A,{lat_s},{ns},{lon_s},{ew},{knots:.3},{course:.1},{DATE},,,A"
        )));
        out.push_str(&sentence(&format!(
            "GPVTG,{course:.1},T,,M,{knots:.3},N,{:.3},K,A",
            v_meas * 3.6
        )));
        k += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksum_and_angles_follow_nmea_0183() {
        // The classic example sentence.
        assert_eq!(
            checksum("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W"),
            "6A"
        );
        assert_eq!(angle(44.5, 2, 'N', 'S'), ("4430.00000".to_string(), 'N'));
        assert_eq!(angle(-10.25, 3, 'E', 'W'), ("01015.00000".to_string(), 'W'));
        assert_eq!(angle(9.9999999999, 3, 'E', 'W').0, "01000.00000");
        assert_eq!(utc(0.0), "100000.00");
        assert_eq!(utc(3661.25), "110101.25");
    }
}
