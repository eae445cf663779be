//! Speed profiles, the trajectory sampled per frame, and the wheel encoder.
//!
//! The vehicle starts at `x = 0` at `t = 0` and travels along +x until it has covered the
//! pass length; frame `k` is exposed at `t = k / fps` (global shutter, mid-exposure; a rolling
//! shutter's first line, see `CameraPath`).

use serde::{Deserialize, Serialize};

use crate::error::{SimError, check};
use crate::rng::Rng;

/// Integration sub-steps per frame interval (midpoint rule): the trajectory's error against
/// the closed forms stays below a micrometre for the profiles below.
const SUBSTEPS: usize = 64;

/// At most this many frames in one pass: guards against a speed that never gets there.
pub const MAX_FRAMES: usize = 1_000_000;

/// How the speed varies along the pass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "profile", rename_all = "kebab-case", deny_unknown_fields)]
pub enum MotionProfile {
    /// Constant speed from the first frame on (a tractor at cruise).
    Constant {
        /// Speed, m/s.
        speed_mps: f64,
    },
    /// From rest: accelerate, cruise, decelerate to rest exactly at the end of the pass (a
    /// triangle when the pass is too short to reach the cruise speed).
    Trapezoid {
        /// Cruise speed, m/s.
        cruise_mps: f64,
        /// Acceleration, m/s².
        accel_mps2: f64,
        /// Deceleration, m/s².
        decel_mps2: f64,
    },
    /// Repeated cycles: ramp up, go, ramp down, stand still.
    StopAndGo {
        /// Speed while going, m/s.
        speed_mps: f64,
        /// Acceleration and deceleration, m/s².
        accel_mps2: f64,
        /// Time at speed per cycle, s.
        go_s: f64,
        /// Time standing still per cycle, s.
        stop_s: f64,
    },
    /// A cart pushed by hand (the paper's bench, §3): uneven speed, two seeded sinusoids
    /// around the mean after a 0.8 s start from rest, never below 15 % of the mean.
    HandPushed {
        /// Mean speed, m/s.
        mean_mps: f64,
        /// Relative amplitude of the speed variation (0.3 = ±30 %).
        variation: f64,
        /// Period of the main speed oscillation, s.
        period_s: f64,
    },
}

/// One frame's pose and odometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectorySample {
    /// Exposure time, seconds from the start.
    pub t_s: f64,
    /// Camera position along the row, metres.
    pub x_m: f64,
    /// True speed, m/s.
    pub speed_mps: f64,
    /// Wheel-encoder count: `floor(x_m · ticks_per_m)`.
    pub encoder_ticks: i64,
}

impl MotionProfile {
    /// Checks the profile's own parameters.
    pub fn validate(&self) -> Result<(), SimError> {
        match *self {
            MotionProfile::Constant { speed_mps } => check("motion.speed_mps", speed_mps, 0.001, 50.0),
            MotionProfile::Trapezoid {
                cruise_mps,
                accel_mps2,
                decel_mps2,
            } => {
                check("motion.cruise_mps", cruise_mps, 0.001, 50.0)?;
                check("motion.accel_mps2", accel_mps2, 0.001, 50.0)?;
                check("motion.decel_mps2", decel_mps2, 0.001, 50.0)
            }
            MotionProfile::StopAndGo {
                speed_mps,
                accel_mps2,
                go_s,
                stop_s,
            } => {
                check("motion.speed_mps", speed_mps, 0.001, 50.0)?;
                check("motion.accel_mps2", accel_mps2, 0.001, 50.0)?;
                check("motion.go_s", go_s, 0.01, 3600.0)?;
                check("motion.stop_s", stop_s, 0.0, 3600.0)
            }
            MotionProfile::HandPushed {
                mean_mps,
                variation,
                period_s,
            } => {
                check("motion.mean_mps", mean_mps, 0.001, 10.0)?;
                check("motion.variation", variation, 0.0, 0.85)?;
                check("motion.period_s", period_s, 0.1, 600.0)
            }
        }
    }

    /// The speed at `t_s` on a pass `length_m` long.
    pub fn speed_at(&self, t_s: f64, length_m: f64, seed: u64) -> f64 {
        if t_s < 0.0 {
            return 0.0;
        }
        match *self {
            MotionProfile::Constant { speed_mps } => speed_mps,
            MotionProfile::Trapezoid {
                cruise_mps,
                accel_mps2,
                decel_mps2,
            } => Trapezoid::new(cruise_mps, accel_mps2, decel_mps2, length_m).speed_at(t_s),
            MotionProfile::StopAndGo {
                speed_mps,
                accel_mps2,
                go_s,
                stop_s,
            } => {
                let ramp = speed_mps / accel_mps2;
                let cycle = 2.0 * ramp + go_s + stop_s;
                let t = t_s % cycle;
                if t < ramp {
                    accel_mps2 * t
                } else if t < ramp + go_s {
                    speed_mps
                } else if t < 2.0 * ramp + go_s {
                    speed_mps - accel_mps2 * (t - ramp - go_s)
                } else {
                    0.0
                }
            }
            MotionProfile::HandPushed {
                mean_mps,
                variation,
                period_s,
            } => {
                let mut rng = Rng::new(seed, 0x4841_4e44);
                let (p1, p2) = (
                    rng.range(0.0, std::f64::consts::TAU),
                    rng.range(0.0, std::f64::consts::TAU),
                );
                let w = std::f64::consts::TAU / period_s;
                let wobble = 0.65 * (w * t_s + p1).sin() + 0.35 * (w / 0.43 * t_s + p2).sin();
                let v = (mean_mps * (1.0 + variation * wobble)).max(0.15 * mean_mps);
                v * (t_s / 0.8).min(1.0)
            }
        }
    }

    /// When the pass ends, if the profile knows it in closed form (constant, trapezoid).
    fn end_time_s(&self, length_m: f64) -> Option<f64> {
        match *self {
            MotionProfile::Constant { speed_mps } => Some(length_m / speed_mps),
            MotionProfile::Trapezoid {
                cruise_mps,
                accel_mps2,
                decel_mps2,
            } => Some(Trapezoid::new(cruise_mps, accel_mps2, decel_mps2, length_m).duration_s()),
            _ => None,
        }
    }

    /// Distance travelled by `t_s` (the pass assumed long enough not to end before).
    pub fn distance_at(&self, t_s: f64, seed: u64) -> f64 {
        let (mut x, steps) = (0.0, SUBSTEPS * 4);
        let dt = t_s / steps as f64;
        for i in 0..steps {
            x += dt * self.speed_at((i as f64 + 0.5) * dt, f64::INFINITY, seed);
        }
        x
    }

    /// The camera's pose and encoder count at every frame of a pass `length_m` long at `fps`.
    ///
    /// Frames run from `t = 0` while the camera has not passed `length_m`.
    pub fn trajectory(&self, length_m: f64, fps: f64, ticks_per_m: f64, seed: u64) -> Vec<TrajectorySample> {
        let dt = 1.0 / fps;
        let end = self.end_time_s(length_m);
        let h = dt / SUBSTEPS as f64;
        let mut out = Vec::new();
        let mut x = 0.0;
        for k in 0..MAX_FRAMES {
            let t = k as f64 * dt;
            if x > length_m + 1e-9 || end.is_some_and(|e| t > e + 1e-9) {
                break;
            }
            let speed = self.speed_at(t, length_m, seed);
            out.push(TrajectorySample {
                t_s: t,
                x_m: x,
                speed_mps: speed,
                encoder_ticks: (x * ticks_per_m).floor() as i64,
            });
            // Midpoint rule over the next frame interval; the closed forms replace it where known.
            match *self {
                MotionProfile::Constant { speed_mps } => x = speed_mps * (t + dt),
                _ => {
                    for i in 0..SUBSTEPS {
                        x += h * self.speed_at(t + (i as f64 + 0.5) * h, length_m, seed);
                    }
                }
            }
        }
        out
    }
}

/// Accelerate–cruise–decelerate over a known length.
#[derive(Debug, Clone, Copy)]
struct Trapezoid {
    accel: f64,
    decel: f64,
    peak: f64,
    t_accel: f64,
    t_cruise: f64,
    t_decel: f64,
}

impl Trapezoid {
    fn new(cruise: f64, accel: f64, decel: f64, length: f64) -> Self {
        let k = 0.5 * (1.0 / accel + 1.0 / decel);
        let peak = cruise.min((length / k).sqrt());
        let ramps = peak * peak * k;
        Self {
            accel,
            decel,
            peak,
            t_accel: peak / accel,
            t_cruise: (length - ramps).max(0.0) / peak,
            t_decel: peak / decel,
        }
    }

    /// The speed at `t_s` (`t_s >= 0`): up the ramp, at the peak, down the ramp, then at rest.
    fn speed_at(&self, t_s: f64) -> f64 {
        if t_s < self.t_accel {
            self.accel * t_s
        } else if t_s < self.t_accel + self.t_cruise {
            self.peak
        } else {
            (self.peak - self.decel * (t_s - self.t_accel - self.t_cruise)).max(0.0)
        }
    }

    /// When the vehicle comes to rest at the end of the pass.
    fn duration_s(&self) -> f64 {
        self.t_accel + self.t_cruise + self.t_decel
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_speed_is_exact() {
        let t = MotionProfile::Constant { speed_mps: 1.5 }.trajectory(3.0, 15.0, 100.0, 0);
        assert_eq!(t.len(), 31);
        assert!((t[30].x_m - 3.0).abs() < 1e-12);
        assert_eq!(t[7].encoder_ticks, 70);
    }

    #[test]
    fn trapezoid_matches_its_closed_form() {
        let p = MotionProfile::Trapezoid {
            cruise_mps: 2.0,
            accel_mps2: 1.0,
            decel_mps2: 2.0,
        };
        let t = p.trajectory(10.0, 20.0, 1000.0, 0);
        // Accelerate 2 s (2 m), decelerate 1 s (1 m), cruise 7 m in 3.5 s: 6.5 s.
        assert_eq!(t.len(), 131);
        for s in &t {
            let x = if s.t_s <= 2.0 {
                0.5 * s.t_s * s.t_s
            } else if s.t_s <= 5.5 {
                2.0 + 2.0 * (s.t_s - 2.0)
            } else {
                let u = s.t_s - 5.5;
                9.0 + 2.0 * u - u * u
            };
            assert!((s.x_m - x).abs() < 1e-6, "t {} x {} expected {x}", s.t_s, s.x_m);
        }
        assert!(
            t.last()
                .is_some_and(|s| (s.x_m - 10.0).abs() < 1e-6 && s.speed_mps.abs() < 1e-9)
        );
    }
}
