//! What a GPS reading must satisfy to be passed on ([`GpsLimits`]), and the check itself
//! (`Plausibility`), shared by the NMEA decoder and the gpsd decoder so that both judge a
//! speed the same way.

use sflm_control::SensorEvent;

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
pub(super) struct Plausibility {
    limits: GpsLimits,
    last: Option<Last>,
}

impl Plausibility {
    pub(super) fn new(limits: GpsLimits) -> Self {
        Self { limits, last: None }
    }

    pub(super) fn reset(&mut self) {
        self.last = None;
    }

    /// `Err(reason)` if `speed_mps` measured at `utc_s` (seconds after midnight) and received
    /// at `t_s` is not plausible; else remembers it.
    pub(super) fn check(&mut self, utc_s: Option<f64>, t_s: f64, speed_mps: f64) -> Result<(), String> {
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

/// A [`SensorEvent::Rejected`] saying why.
pub(super) fn rejected(reason: String) -> SensorEvent {
    SensorEvent::Rejected { reason }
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
}
