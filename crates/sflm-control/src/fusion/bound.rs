//! The acceleration bound: the band of speeds the tractor can be driving at, given the readings
//! the fusion accepted and [`FusionConfig::max_accel_mps2`](super::FusionConfig::max_accel_mps2)
//! ([`Envelope`]), and the margin a reading is allowed around it for its noise ([`margin`]).
//!
//! The band is narrowed by every accepted reading (its value ± its margin) and widens at the
//! bound between them, so noise never adds up: a ramp faster than the bound leaves the band
//! after at most one margin, however small its steps and however often they come.

use super::config::FusionConfig;

/// The speeds reachable at `t_s`: `lo ..= hi`, m/s, never below zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Envelope {
    t_s: f64,
    lo: f64,
    hi: f64,
}

/// How far a reading `z` of a sensor with `noise_mps` may lie outside the band, m/s: the gate's
/// tolerance (`tolerance_abs_mps + tolerance_rel · z`) plus two standard deviations.
pub(super) fn margin(cfg: &FusionConfig, z: f64, noise_mps: f64) -> f64 {
    cfg.tolerance_abs_mps + cfg.tolerance_rel * z.abs() + 2.0 * noise_mps
}

impl Envelope {
    /// The band a first accepted reading `z` (margin `m`) of the time `t_s` starts.
    pub(super) fn new(t_s: f64, z: f64, m: f64) -> Self {
        Self {
            t_s,
            lo: (z - m).max(0.0),
            hi: z + m,
        }
    }

    /// The band at `t_s` (before or after its own time): widened by `a · |Δt|`.
    pub(super) fn reach(&self, t_s: f64, a: f64) -> (f64, f64) {
        let w = a * (t_s - self.t_s).abs();
        ((self.lo - w).max(0.0), self.hi + w)
    }

    /// Whether `z` of the time `t_s` lies within `m` of the band reachable then.
    pub(super) fn admits(&self, t_s: f64, a: f64, z: f64, m: f64) -> bool {
        let (lo, hi) = self.reach(t_s, a);
        (lo - m..=hi + m).contains(&z)
    }

    /// Whether `z` lies within `m` of the band as the last accepted reading left it, with no
    /// widening for the time since: the agreement a sensor that jumped must come back to.
    pub(super) fn holds(&self, z: f64, m: f64) -> bool {
        (self.lo - m..=self.hi + m).contains(&z)
    }

    /// Narrowed by an accepted reading `z` (margin `m`) of the time `t_s`: both moved to the
    /// later of the two times, and intersected.
    pub(super) fn narrow(&mut self, t_s: f64, a: f64, z: f64, m: f64) {
        let t = self.t_s.max(t_s);
        let (lo, hi) = self.reach(t, a);
        let w = a * (t - t_s);
        let (lo, hi) = (lo.max(z - m - w), hi.min(z + m + w));
        // Empty only for a reading the band did not admit (a restart): it starts the band.
        *self = if lo <= hi {
            Self { t_s: t, lo, hi }
        } else {
            Self::new(t_s, z, m)
        };
    }

    /// `lo`, `hi` at the band's own time.
    #[cfg(test)]
    fn band(&self) -> (f64, f64) {
        (self.lo, self.hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_band_widens_at_the_bound_and_noise_does_not_add_up() {
        let mut e = Envelope::new(0.0, 2.0, 0.3);
        assert_eq!(e.reach(1.0, 2.0), (0.0, 4.3));
        assert!(e.admits(0.1, 2.0, 2.79, 0.3) && !e.admits(0.1, 2.0, 2.81, 0.3));
        // A spoofer's ramp at 10 m/s² in steps of 1 ms, each within the margin of the last:
        // the band moves at 2 m/s² only, so the ramp is out of it after 0.3 m/s of lead.
        let mut refused_at = None;
        for k in 1..=1000 {
            let t = k as f64 * 0.001;
            let z = 2.0 + 10.0 * t;
            if !e.admits(t, 2.0, z, 0.3) {
                refused_at = Some(t);
                break;
            }
            e.narrow(t, 2.0, z, 0.3);
        }
        let t = refused_at.expect("a ramp beyond the bound leaves the band");
        assert!((0.07..0.08).contains(&t), "{t}");
    }

    #[test]
    fn an_earlier_reading_is_judged_at_its_own_time() {
        let mut e = Envelope::new(1.0, 2.0, 0.1);
        // 0.5 s before: 1 m/s further is reachable at 2 m/s².
        assert!(e.admits(0.5, 2.0, 3.05, 0.1));
        e.narrow(0.5, 2.0, 2.9, 0.1);
        assert_eq!(e.t_s, 1.0);
        let (lo, hi) = e.band();
        assert!((lo - 1.9).abs() < 1e-12 && (hi - 2.1).abs() < 1e-12, "{lo} {hi}");
    }
}
