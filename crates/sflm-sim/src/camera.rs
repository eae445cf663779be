//! What the camera adds to the rendered light: motion blur, gain (exposure flicker),
//! vignetting, sensor noise. The depth and the ground truth stay those of the scene.

use sflm_core::Intrinsics;

use crate::config::CameraConfig;
use crate::render::Frame;
use crate::rng::{Rng, hash2, mix};

/// The gain of frame `index`, exposed at `t_s`: `exp(gain_sigma · N) · (1 + a · s)`, `N` a
/// bounded standard normal seeded per frame (median gain 1), `s` the mean of
/// `sin(2π·flicker_hz·t + φ)` over the exposure `[t − T/2, t + T/2]` (`sin(2π·f·t + φ) ·
/// sinc(π·f·T)`), `φ` seeded per recording. Exactly 1 when both are off.
pub fn frame_gain(camera: &CameraConfig, seed: u64, index: usize, t_s: f64) -> f64 {
    let mut gain = 1.0;
    if camera.gain_sigma > 0.0 {
        let mut rng = Rng::new(seed ^ mix(index as u64), 0x4741_494E);
        gain *= (camera.gain_sigma * rng.normal()).exp();
    }
    if camera.flicker_amplitude > 0.0 {
        let phase = Rng::new(seed, 0x464C_4943).range(0.0, std::f64::consts::TAU);
        let w = std::f64::consts::TAU * camera.flicker_hz;
        let half = 0.5 * w * camera.exposure_s;
        let sinc = if half > 1e-9 { half.sin() / half } else { 1.0 };
        gain *= 1.0 + camera.flicker_amplitude * (w * t_s + phase).sin() * sinc;
    }
    gain
}

/// Applies the camera's blur, gain, vignetting and noise to `frame.rgb`, in that order.
///
/// * Motion blur: during the exposure a point at depth `Z` sweeps `f·v·T / Z` pixels along
///   image x; each pixel becomes the mean of the span of that length centred on it (a gather
///   approximation, exact away from depth edges).
/// * Gain: brightness × `gain` (the frame's [`frame_gain`]; 1 leaves the light as it is).
/// * Vignetting: brightness × `1 − vignetting · (r / r_corner)⁴`.
/// * Noise: zero-mean, standard deviation `noise_sigma` grey levels, seeded per frame.
#[allow(clippy::too_many_arguments)]
pub fn apply_effects(
    frame: &mut Frame,
    camera: &CameraConfig,
    k: &Intrinsics,
    speed_mps: f64,
    gain: f64,
    seed: u64,
    index: usize,
    row: &mut Vec<u32>,
) {
    let (w, h) = (frame.width, frame.height);
    if camera.motion_blur && camera.exposure_s > 0.0 && speed_mps > 0.0 {
        let sweep = (k.focal_px * speed_mps * camera.exposure_s) as f32;
        row.resize((w + 1) * 3, 0);
        for y in 0..h {
            // Prefix sums of the row, per channel.
            for x in 0..w {
                for c in 0..3 {
                    row[(x + 1) * 3 + c] = row[x * 3 + c] + frame.rgb[(y * w + x) * 3 + c] as u32;
                }
            }
            for x in 0..w {
                let z = frame.depth_m[y * w + x];
                let half = (0.5 * sweep / z).round();
                if half.is_nan() || half < 1.0 {
                    continue;
                }
                let half = half as usize;
                let (a, b) = (x.saturating_sub(half), (x + half).min(w - 1));
                let n = (b - a + 1) as u32;
                for c in 0..3 {
                    let s = row[(b + 1) * 3 + c] - row[a * 3 + c];
                    frame.rgb[(y * w + x) * 3 + c] = ((s + n / 2) / n) as u8;
                }
            }
        }
    }
    let vig = camera.vignetting as f32;
    let sigma = camera.noise_sigma as f32;
    let frame_gain = gain as f32;
    if vig == 0.0 && sigma == 0.0 && frame_gain == 1.0 {
        return;
    }
    let (cx, cy) = (k.cx_px as f32, k.cy_px as f32);
    let corner = (cx.max(w as f32 - cx).powi(2) + cy.max(h as f32 - cy).powi(2)).max(1.0);
    let salt = mix(seed ^ mix(index as u64 ^ 0x4E4F_4953_4500)) as u32;
    // Sum of four uniform bytes: mean 510, standard deviation 147.8.
    let unit = sigma / 147.8;
    for y in 0..h {
        for x in 0..w {
            let r2 = ((x as f32 - cx).powi(2) + (y as f32 - cy).powi(2)) / corner;
            let gain = frame_gain * (1.0 - vig * r2 * r2);
            for c in 0..3 {
                let i = (y * w + x) * 3 + c;
                let mut v = frame.rgb[i] as f32 * gain;
                if sigma > 0.0 {
                    let hsh = hash2(x as i32, y as i32, salt.wrapping_add(c as u32 * 0x9E37_79B9));
                    let s = (hsh & 255) + ((hsh >> 8) & 255) + ((hsh >> 16) & 255) + (hsh >> 24);
                    v += (s as f32 - 510.0) * unit;
                }
                frame.rgb[i] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}
