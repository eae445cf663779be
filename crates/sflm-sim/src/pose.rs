//! The camera's pose at any instant of a pass — the speed profile integrated, plus the mount's
//! vibration — and the bands of one frame that a rolling shutter exposes at their own poses.

use std::ops::Range;

use sflm_core::Intrinsics;

use crate::config::{Orientation, Shutter, SimConfig, VibrationConfig};
use crate::motion::{MotionProfile, TrajectorySample};
use crate::rng::Rng;

/// Largest image motion, pixels, between the first and the last line of one band of a rolling
/// shutter: the band is drawn at its middle line's pose, so no pixel is off by more than half
/// of this from its own line's pose (below the one-sample-per-pixel aliasing of the edges).
pub const BAND_TOLERANCE_PX: f64 = 0.25;

/// Where the camera is and how it is tilted, for one exposure or one band of lines.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// Position of the optical centre along the row, metres.
    pub x_m: f64,
    /// Vertical offset of the optical centre from its mounting height, metres.
    pub bounce_m: f64,
    /// Rotation about the world x axis, radians; positive tilts the optical axis up (the
    /// scene moves down in the image).
    pub pitch_rad: f64,
}

impl Pose {
    /// The unvibrated pose at `x_m`.
    pub fn at(x_m: f64) -> Self {
        Self { x_m, ..Self::default() }
    }
}

/// A rectangle of the image exposed at one pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// Image rows, top to bottom.
    pub rows: Range<usize>,
    /// Image columns, left to right.
    pub cols: Range<usize>,
    /// The camera's pose while these pixels are exposed.
    pub pose: Pose,
}

/// The camera's path through a pass: the speed profile, the vibration with its seeded phases
/// and the shutter's timing.
#[derive(Debug, Clone)]
pub struct CameraPath {
    motion: MotionProfile,
    length_m: f64,
    seed: u64,
    vibration: VibrationConfig,
    /// Phase of the bounce, radians (seeded).
    pub bounce_phase_rad: f64,
    /// Phase of the pitch oscillation, radians (seeded).
    pub pitch_phase_rad: f64,
    /// Readout time of a rolling shutter, seconds; `None` for a global shutter.
    readout_s: Option<f64>,
    portrait: bool,
}

impl CameraPath {
    /// The path `config` describes.
    pub fn new(config: &SimConfig) -> Self {
        let mut rng = Rng::new(config.seed, 0x5649_4252);
        let tau = std::f64::consts::TAU;
        let (bounce_phase_rad, pitch_phase_rad) = (rng.range(0.0, tau), rng.range(0.0, tau));
        Self {
            motion: config.motion.clone(),
            length_m: config.length_m,
            seed: config.seed,
            vibration: config.vibration.clone(),
            bounce_phase_rad,
            pitch_phase_rad,
            readout_s: (config.camera.shutter == Shutter::Rolling).then_some(config.camera.readout_s),
            portrait: config.camera.orientation == Orientation::Portrait,
        }
    }

    /// The bounce at time `t_s`, metres.
    pub fn bounce_m(&self, t_s: f64) -> f64 {
        let v = &self.vibration;
        if v.bounce_m == 0.0 {
            return 0.0;
        }
        v.bounce_m * (std::f64::consts::TAU * v.bounce_hz * t_s + self.bounce_phase_rad).sin()
    }

    /// The pitch at time `t_s`, radians.
    pub fn pitch_rad(&self, t_s: f64) -> f64 {
        let v = &self.vibration;
        if v.pitch_deg == 0.0 {
            return 0.0;
        }
        v.pitch_deg.to_radians() * (std::f64::consts::TAU * v.pitch_hz * t_s + self.pitch_phase_rad).sin()
    }

    /// The pose `dt_s` after the frame `sample` (`0 <= dt_s <= 1/fps`): the position moves on
    /// at the speed of the interval's midpoint (exact for constant speed; off by
    /// `acceleration · dt²/8` otherwise, below 0.1 mm for the profiles' ramps).
    pub fn pose(&self, sample: &TrajectorySample, dt_s: f64) -> Pose {
        let t = sample.t_s + dt_s;
        let x_m = if dt_s == 0.0 {
            sample.x_m
        } else {
            sample.x_m + dt_s * self.motion.speed_at(sample.t_s + 0.5 * dt_s, self.length_m, self.seed)
        };
        Pose {
            x_m,
            bounce_m: self.bounce_m(t),
            pitch_rad: self.pitch_rad(t),
        }
    }

    /// The bands of the frame `sample` for a camera with intrinsics `k` (delivered image),
    /// into `out` (cleared): one band of the whole image for a global shutter; for a rolling
    /// shutter, runs of sensor lines short enough that the image moves at most
    /// [`BAND_TOLERANCE_PX`] within one, for scene points no nearer than `z_near_m`. Line `l`
    /// of `n` is exposed at `t + l/n · readout_s`; a band at its middle line's time.
    pub fn bands(&self, k: &Intrinsics, sample: &TrajectorySample, z_near_m: f64, out: &mut Vec<Band>) {
        out.clear();
        let (w, h) = (k.width_px, k.height_px);
        let Some(readout_s) = self.readout_s else {
            out.push(Band {
                rows: 0..h,
                cols: 0..w,
                pose: self.pose(sample, 0.0),
            });
            return;
        };
        // Sensor lines are image rows in landscape and image columns in portrait.
        let lines = if self.portrait { w } else { h };
        let v = &self.vibration;
        let tau = std::f64::consts::TAU;
        let z = z_near_m.max(0.05);
        let f = k.focal_px;
        // Image speed bound, px/s: travel and bounce f·v/z, pitch f·ω·(1 + tan² of the
        // half field of view) at the image's edge.
        let half = (w.max(h) as f64 / 2.0) / f;
        let speed = self.motion.speed_at(sample.t_s, self.length_m, self.seed).abs();
        let px_per_s = f * (speed + v.bounce_m * tau * v.bounce_hz) / z
            + f * v.pitch_deg.to_radians() * tau * v.pitch_hz * (1.0 + half * half);
        let px_per_line = px_per_s * readout_s / lines as f64;
        let per_band = if px_per_line > 0.0 {
            ((BAND_TOLERANCE_PX / px_per_line).floor() as usize).clamp(1, lines)
        } else {
            lines
        };
        let mut start = 0;
        while start < lines {
            let end = (start + per_band).min(lines);
            let mid = 0.5 * (start + end - 1) as f64;
            let pose = self.pose(sample, mid / lines as f64 * readout_s);
            let (rows, cols) = if self.portrait {
                (0..h, start..end)
            } else {
                (start..end, 0..w)
            };
            out.push(Band { rows, cols, pose });
            start = end;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(x_m: f64) -> TrajectorySample {
        TrajectorySample {
            t_s: 0.0,
            x_m,
            speed_mps: 3.0,
            encoder_ticks: 0,
        }
    }

    #[test]
    fn a_global_shutter_is_one_band_and_a_rolling_one_tiles_the_lines() {
        let mut c = SimConfig::preset("june").unwrap();
        c.motion = MotionProfile::Constant { speed_mps: 3.0 };
        let k = c.camera.intrinsics().unwrap();
        let mut bands = Vec::new();
        CameraPath::new(&c).bands(&k, &sample(1.0), 1.2, &mut bands);
        assert_eq!(bands.len(), 1);
        assert_eq!(bands[0].pose, Pose::at(1.0));
        for portrait in [false, true] {
            c.camera.shutter = Shutter::Rolling;
            c.camera.orientation = if portrait {
                Orientation::Portrait
            } else {
                Orientation::Landscape
            };
            let k = c.camera.intrinsics().unwrap();
            CameraPath::new(&c).bands(&k, &sample(1.0), 1.2, &mut bands);
            assert!(bands.len() > 20, "{}", bands.len());
            let lines = if portrait { k.width_px } else { k.height_px };
            let mut next = 0;
            for b in &bands {
                let run = if portrait { &b.cols } else { &b.rows };
                assert_eq!(run.start, next);
                next = run.end;
                // Position = x + v · t(middle line).
                let t = 0.5 * (run.start + run.end - 1) as f64 / lines as f64 * c.camera.readout_s;
                assert!((b.pose.x_m - (1.0 + 3.0 * t)).abs() < 1e-12);
            }
            assert_eq!(next, lines);
        }
    }

    #[test]
    fn vibration_is_seeded_and_bounded_by_its_amplitudes() {
        let mut c = SimConfig::preset("june").unwrap();
        c.vibration.bounce_m = 0.01;
        c.vibration.pitch_deg = 1.0;
        let (a, b) = (CameraPath::new(&c), CameraPath::new(&c));
        assert_eq!(a.bounce_phase_rad, b.bounce_phase_rad);
        c.seed += 1;
        assert_ne!(CameraPath::new(&c).bounce_phase_rad, a.bounce_phase_rad);
        for i in 0..200 {
            let t = i as f64 * 0.013;
            assert!(a.bounce_m(t).abs() <= 0.01 && a.pitch_rad(t).abs() <= 1f64.to_radians());
        }
    }
}
