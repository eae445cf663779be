//! The comparison sensors' parameters (paper §3.2–3.4): what `[sensors]` of a scene file sets;
//! the sampling itself is in `crate::sensors`.

use serde::{Deserialize, Serialize};

use crate::error::{SimError, check};

/// All comparison sensors.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsConfig {
    /// The IR barrier (`ir_barrier.csv`).
    pub ir: IrBarrierConfig,
    /// The 2-D LIDAR (`lidar.csv`).
    pub lidar: LidarConfig,
    /// The RGB-D camera's depth (`rgbd/`).
    pub rgbd: RgbdConfig,
}

/// An IR barrier (§3.2): an extended source on the camera's side of the wall and receivers
/// behind it, each line of sight horizontal (along z) at its height. Every `1 / rate_hz` the
/// source sends a train of `pulses` pulses of the 38 kHz carrier spread over `train_s`, then
/// pauses `pause_s`; pulse `p` of the train starting at `t` leaves at `t + p · train_s /
/// pulses`, the vehicle wherever it is then. The receiver integrates the source over its field
/// of view (the LEDs' and the receiver's angular profiles, `source_half_angle_deg` and
/// `receiver_half_angle_deg`), so a leaf partly in that cone takes part of the power; the pulse
/// arrives when at least `arrival_fraction` of a clear line's power gets through at that
/// instant, and the line counts free when at least half of the train's pulses arrive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IrBarrierConfig {
    /// Write `ir_barrier.csv`.
    pub enabled: bool,
    /// Receivers, spread evenly over the canopy height when `heights_m` is empty.
    pub receivers: usize,
    /// Receiver heights, metres; empty = `receivers` at the centres of equal bands of the
    /// canopy height.
    pub heights_m: Vec<f64>,
    /// Readings (pulse trains) per second.
    pub rate_hz: f64,
    /// Pulses per train.
    pub pulses: usize,
    /// Duration of one train, from its first pulse to the end of its last, seconds.
    pub train_s: f64,
    /// Pause after a train, seconds (`train_s + pause_s <= 1 / rate_hz`).
    pub pause_s: f64,
    /// Carrier frequency, Hz (recorded; the carrier itself is not simulated).
    pub carrier_hz: f64,
    /// The spot a reading is drawn as on the wall, metres (recorded in `meta.json` for the
    /// bench, which paints each reading with it: the paper's "almost point-like" reading). The
    /// beam the receiver actually integrates is set by the two half-angles below.
    pub spot_m: f64,
    /// A pulse arrives when the power reaching the receiver is at least this fraction of a
    /// clear line's: the receiver's minimum irradiance over the clear line's irradiance, which
    /// the source's LED current sets.
    pub arrival_fraction: f64,
    /// Half-intensity half-angle of the source's LEDs, degrees (the paper's "illumination angle
    /// of 60°": 30°). The source is a plane of such LEDs facing the receivers.
    pub source_half_angle_deg: f64,
    /// Half-sensitivity half-angle of a receiver, degrees: the angle off its axis at which it
    /// sees half the irradiance it sees on its axis.
    pub receiver_half_angle_deg: f64,
    /// Distance of the source and the receivers from the wall's faces, metres.
    pub clearance_m: f64,
}

impl Default for IrBarrierConfig {
    /// The paper's prototype (§3.2): 4 receivers, one reading every 33 ms (30 Hz), each a train
    /// of 10 pulses of the 38 kHz carrier followed by an 18 ms pause. Each pulse is a 0.7 ms
    /// burst (27 carrier cycles; a receiver of the CHQ1838 kind needs at least 10 cycles per
    /// burst and a gap of 14 after it, so ten pulses cannot fit in 0.7 ms), so the train fills
    /// the 15.3 ms the pause leaves: a pulse every 1.53 ms (650 bursts a second within the
    /// train, under the 800 such receivers take without their gain control suppressing them).
    ///
    /// The beam: LEDs of the paper's "illumination angle of 60°" (half intensity at 30°) and a
    /// receiver whose sensitivity halves 15° off its axis (a bare CHQ1838 / TSOP1838 module
    /// halves at 45°; the paper wants the receivers' opening "as small as possible", which a
    /// module recessed in a short tube gives: a 5 mm bore 8 mm deep halves at about 15°). Half a
    /// clear line's power then comes through a core 0.47 times its distance from the receiver
    /// across: 11 cm at the lab wall's mid-plane, 24 cm from the receivers. A pulse arrives with 60 % of a clear line's power: the paper turns the
    /// LED current down until scattered light no longer triggers a receiver, which leaves a
    /// clear line at about 1.7 times a receiver's minimum irradiance. Each reading is drawn as
    /// the paper draws it, "almost point-like": a 1 cm spot.
    fn default() -> Self {
        Self {
            enabled: true,
            receivers: 4,
            heights_m: Vec::new(),
            rate_hz: 30.0,
            pulses: 10,
            train_s: 0.0153,
            pause_s: 0.018,
            carrier_hz: 38_000.0,
            spot_m: 0.01,
            arrival_fraction: 0.6,
            source_half_angle_deg: 30.0,
            receiver_half_angle_deg: 15.0,
            clearance_m: 0.1,
        }
    }
}

/// A 2-D LIDAR (§3.3) on the vehicle, rotating in the vertical plane across the row (the
/// `y`–`z` plane at the vehicle's `x`); sample `i` of a revolution is taken at angle
/// `i · 360° / samples_per_rev`, where 0° looks along +z (towards the wall) and 90° straight
/// up, at its own time, so successive samples lie on a spiral along the row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    /// Write `lidar.csv`.
    pub enabled: bool,
    /// Revolutions per second.
    pub rate_hz: f64,
    /// Samples per revolution (360 = 1°).
    pub samples_per_rev: usize,
    /// Height of the scanner's centre, metres; `None` = the camera's height.
    pub height_m: Option<f64>,
    /// Standard deviation of the range noise, metres.
    pub range_sigma_m: f64,
    /// Nearest valid range, metres.
    pub min_range_m: f64,
    /// Farthest valid range, metres.
    pub max_range_m: f64,
    /// Full beam divergence, degrees: the footprint's diameter is `range · divergence`.
    pub divergence_deg: f64,
}

impl Default for LidarConfig {
    /// A Robotis LDS-01: 360° at 1°, 5 Hz, 0.12–3.5 m, ±15 mm.
    fn default() -> Self {
        Self {
            enabled: true,
            rate_hz: 5.0,
            samples_per_rev: 360,
            height_m: None,
            range_sigma_m: 0.015,
            min_range_m: 0.12,
            max_range_m: 3.5,
            divergence_deg: 1.0,
        }
    }
}

/// The depth of an RGB-D camera (§3.4) aligned with the frames: a stereo pair whose left
/// imager is the camera and whose right imager sits `baseline_m` further along the row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RgbdConfig {
    /// Write `rgbd/`.
    pub enabled: bool,
    /// Stereo baseline, metres.
    pub baseline_m: f64,
    /// Standard deviation of the disparity error, pixels: depth noise `z² · σ_d / (f · B)`.
    pub disparity_sigma_px: f64,
    /// Nearest measured depth, metres (closer: no value).
    pub min_range_m: f64,
    /// Farthest measured depth, metres (farther: no value).
    pub max_range_m: f64,
    /// A left pixel whose point the right imager sees at a depth differing by more than this
    /// fraction is occluded there: no value.
    pub occlusion_tolerance: f64,
}

impl Default for RgbdConfig {
    /// A RealSense D435: 50 mm baseline, 0.08 px subpixel accuracy, 0.28–10 m.
    fn default() -> Self {
        Self {
            enabled: true,
            baseline_m: 0.05,
            disparity_sigma_px: 0.08,
            min_range_m: 0.28,
            max_range_m: 10.0,
            occlusion_tolerance: 0.03,
        }
    }
}

impl SensorsConfig {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        let ir = &self.ir;
        check("sensors.ir.receivers", ir.receivers as f64, 1.0, 64.0)?;
        for &h in &ir.heights_m {
            check("sensors.ir.heights_m", h, 0.0, 5.0)?;
        }
        check("sensors.ir.rate_hz", ir.rate_hz, 1.0, 1000.0)?;
        check("sensors.ir.pulses", ir.pulses as f64, 1.0, 1000.0)?;
        check("sensors.ir.train_s", ir.train_s, 1e-5, 1.0 / ir.rate_hz)?;
        check("sensors.ir.pause_s", ir.pause_s, 0.0, 1.0 / ir.rate_hz - ir.train_s)?;
        check("sensors.ir.carrier_hz", ir.carrier_hz, 1.0, 1e7)?;
        check("sensors.ir.spot_m", ir.spot_m, 0.0, 0.5)?;
        check("sensors.ir.arrival_fraction", ir.arrival_fraction, 0.01, 1.0)?;
        check("sensors.ir.source_half_angle_deg", ir.source_half_angle_deg, 0.1, 80.0)?;
        check(
            "sensors.ir.receiver_half_angle_deg",
            ir.receiver_half_angle_deg,
            0.1,
            80.0,
        )?;
        check("sensors.ir.clearance_m", ir.clearance_m, 0.0, 5.0)?;
        let l = &self.lidar;
        check("sensors.lidar.rate_hz", l.rate_hz, 0.1, 100.0)?;
        check("sensors.lidar.samples_per_rev", l.samples_per_rev as f64, 4.0, 10_000.0)?;
        if let Some(h) = l.height_m {
            check("sensors.lidar.height_m", h, 0.05, 5.0)?;
        }
        check("sensors.lidar.range_sigma_m", l.range_sigma_m, 0.0, 1.0)?;
        check("sensors.lidar.min_range_m", l.min_range_m, 0.0, 10.0)?;
        check("sensors.lidar.max_range_m", l.max_range_m, l.min_range_m, 100.0)?;
        check("sensors.lidar.divergence_deg", l.divergence_deg, 0.0, 10.0)?;
        let r = &self.rgbd;
        check("sensors.rgbd.baseline_m", r.baseline_m, 0.001, 1.0)?;
        check("sensors.rgbd.disparity_sigma_px", r.disparity_sigma_px, 0.0, 10.0)?;
        check("sensors.rgbd.min_range_m", r.min_range_m, 0.0, 10.0)?;
        check("sensors.rgbd.max_range_m", r.max_range_m, r.min_range_m, 65.0)?;
        check("sensors.rgbd.occlusion_tolerance", r.occlusion_tolerance, 0.0, 1.0)
    }
}
