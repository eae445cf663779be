//! The comparison sensors of the paper (§3.2–3.4), each sampling the scene in time as the real
//! device does: the IR barrier, the 2-D LIDAR and the RGB-D camera's stereo depth. Formats in
//! `docs/RECORDING.md`; their parameters are `crate::config`'s (`config/sensors.rs`).

use crate::config::{IrBarrierConfig, LidarConfig, RgbdConfig};
use crate::motion::MotionProfile;
use crate::rng::{Rng, hash2, mix};
use crate::scene::Scene;

/// The vehicle's position at any time of the pass: the speed integrated on a 1 ms grid
/// (midpoint rule), interpolated linearly.
#[derive(Debug, Clone)]
pub(crate) struct Track {
    step_s: f64,
    x_m: Vec<f64>,
}

impl Track {
    pub(crate) fn new(motion: &MotionProfile, length_m: f64, duration_s: f64, seed: u64) -> Self {
        let step_s = 1e-3;
        let n = (duration_s / step_s).ceil() as usize + 2;
        let mut x_m = Vec::with_capacity(n);
        let mut x = 0.0;
        for i in 0..n {
            x_m.push(x);
            x += step_s * motion.speed_at((i as f64 + 0.5) * step_s, length_m, seed);
        }
        Self { step_s, x_m }
    }

    /// Position at `t_s` (clamped to the pass).
    pub(crate) fn x_at(&self, t_s: f64) -> f64 {
        let u = (t_s / self.step_s).max(0.0);
        let i = (u.floor() as usize).min(self.x_m.len() - 2);
        let f = (u - i as f64).min(1.0);
        self.x_m[i] + f * (self.x_m[i + 1] - self.x_m[i])
    }
}

/// The receivers' heights: given, or the centres of equal bands of `canopy` (bottom, top).
pub(crate) fn ir_heights(ir: &IrBarrierConfig, canopy: (f64, f64)) -> Vec<f64> {
    if !ir.heights_m.is_empty() {
        return ir.heights_m.clone();
    }
    let n = ir.receivers;
    (0..n)
        .map(|i| canopy.0 + (i as f64 + 0.5) * (canopy.1 - canopy.0) / n as f64)
        .collect()
}

/// Rays a beam is sampled with, each carrying an equal share of a clear line's power: the
/// received fraction is known to 1/128.
const BEAM_RAYS: usize = 128;

/// The rule of the paper's control logic (§3.2): a line of sight is free when at least half of
/// the `pulses` pulses of its train arrive (5 of 10), blocked otherwise.
pub(crate) fn line_free(arrived: usize, pulses: usize) -> bool {
    2 * arrived >= pulses
}

/// The exponent `m` of a `cos^m` angular profile that falls to half at `half_angle_deg`.
fn cos_power(half_angle_deg: f64) -> f64 {
    0.5f64.ln() / half_angle_deg.to_radians().cos().ln()
}

/// One receiver's beam: the rays from the extended source that reach the receiver. The source
/// is a plane of LEDs facing the receivers, each of radiant intensity `cos^m α` off its axis
/// (half at `source_half_angle_deg`); the receiver's sensitivity is `cos^n α` off its axis (half
/// at `receiver_half_angle_deg`). Per solid angle around the receiver the power arriving from
/// direction `α` is then proportional to `cos^(m+n) α` (the `1/r²` of a farther LED cancels the
/// larger source area a solid angle holds there), so the rays are drawn with that density and
/// each carries an equal share: a pulse's received power, as a fraction of a clear line's, is
/// the share of its rays no surface stops.
struct IrBeam {
    /// Offsets of the rays' starts on the source plane from the receiver's axis, metres (x
    /// along the row, y up).
    starts: Vec<(f64, f64)>,
    z_source: f64,
    z_receiver: f64,
}

impl IrBeam {
    fn new(ir: &IrBarrierConfig, (z_source, z_receiver): (f64, f64)) -> Self {
        let k = cos_power(ir.source_half_angle_deg) + cos_power(ir.receiver_half_angle_deg);
        let span = z_receiver - z_source;
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        // Inverse of the cumulative power `1 − cos^(k+1) α` at the middle of equal shares; the
        // azimuths on Vogel's spiral.
        let starts = (0..BEAM_RAYS)
            .map(|i| {
                let c = (1.0 - (i as f64 + 0.5) / BEAM_RAYS as f64).powf(1.0 / (k + 1.0));
                let rho = span * (1.0 - c * c).sqrt() / c;
                let a = golden * i as f64;
                (rho * a.cos(), rho * a.sin())
            })
            .collect();
        Self {
            starts,
            z_source,
            z_receiver,
        }
    }

    /// The fraction of a clear line's power that reaches the receiver at `(x_m, h_m)` past the
    /// surfaces of `scene` (which are opaque).
    fn open_fraction(&self, scene: &Scene, x_m: f64, h_m: f64) -> f64 {
        let open = self
            .starts
            .iter()
            .filter(|(dx, dy)| {
                let d = [-dx, -dy, self.z_receiver - self.z_source];
                let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                let dir = [d[0] / len, d[1] / len, d[2] / len];
                scene.cast([x_m + dx, h_m + dy, self.z_source], dir, len).is_none()
            })
            .count();
        open as f64 / self.starts.len() as f64
    }

    /// Diameter of the beam's half-power core at `distance_m` from the receiver: the cone that
    /// holds half of a clear line's power.
    #[cfg(test)]
    fn half_power_diameter_m(ir: &IrBarrierConfig, distance_m: f64) -> f64 {
        let k = cos_power(ir.source_half_angle_deg) + cos_power(ir.receiver_half_angle_deg);
        let c = 0.5f64.powf(1.0 / (k + 1.0));
        2.0 * distance_m * (1.0 - c * c).sqrt() / c
    }
}

/// `ir_barrier.csv`: header `t_s,x_m,r1,…,rN`, one row per sample, 1 = line of sight
/// blocked. Pulse `p` of the train that starts at `t` is sent at `t + p · train_s / pulses`,
/// the vehicle where it is at that instant; it arrives when at least `arrival_fraction` of the
/// receiver's beam is unobstructed then, and the line is free by [`line_free`].
pub(crate) fn ir_barrier(
    scene: &Scene,
    ir: &IrBarrierConfig,
    heights: &[f64],
    wall: (f64, f64),
    track: &Track,
    duration_s: f64,
) -> String {
    let ends = (wall.0 - ir.clearance_m, wall.1 + ir.clearance_m);
    let beam = IrBeam::new(ir, ends);
    let mut out = String::from("t_s,x_m");
    for i in 1..=heights.len() {
        out.push_str(&format!(",r{i}"));
    }
    out.push('\n');
    let mut k = 0u64;
    loop {
        let t = k as f64 / ir.rate_hz;
        if t > duration_s + 1e-9 {
            break;
        }
        out.push_str(&format!("{t:.6},{:.6}", track.x_at(t)));
        for &h in heights {
            let arrived = (0..ir.pulses)
                .filter(|&p| {
                    let x = track.x_at(t + p as f64 * ir.train_s / ir.pulses as f64);
                    beam.open_fraction(scene, x, h) >= ir.arrival_fraction
                })
                .count();
            out.push_str(if line_free(arrived, ir.pulses) { ",0" } else { ",1" });
        }
        out.push('\n');
        k += 1;
    }
    out
}

/// `lidar.csv`: header `t_s,x_m,angle_deg,range_m`, one row per sample; range 0 = no valid
/// return.
pub(crate) fn lidar(
    scene: &Scene,
    l: &LidarConfig,
    height_m: f64,
    track: &Track,
    duration_s: f64,
    seed: u64,
) -> String {
    let mut rng = Rng::new(seed, 0x4C49_4441);
    let mut out = String::from("t_s,x_m,angle_deg,range_m\n");
    let dt = 1.0 / (l.rate_hz * l.samples_per_rev as f64);
    let half_div = l.divergence_deg.to_radians() / 2.0;
    let mut i = 0u64;
    loop {
        let t = i as f64 * dt;
        if t > duration_s + 1e-9 {
            break;
        }
        let x = track.x_at(t);
        let k = (i % l.samples_per_rev as u64) as f64;
        let angle = 360.0 * k / l.samples_per_rev as f64;
        let a = angle.to_radians();
        // The footprint: the beam's axis and four rays at its edge (in the scan plane and
        // across it); the nearest return wins.
        let mut best: Option<f64> = None;
        for (da, dx) in [
            (0.0, 0.0),
            (half_div, 0.0),
            (-half_div, 0.0),
            (0.0, half_div),
            (0.0, -half_div),
        ] {
            let (s, c) = (a + da).sin_cos();
            let d = [dx.sin(), s * dx.cos(), c * dx.cos()];
            if let Some(hit) = scene.cast([x, height_m, 0.0], d, l.max_range_m) {
                best = Some(best.map_or(hit.t_m, |b: f64| b.min(hit.t_m)));
            }
        }
        let range = best
            .map(|r| r + l.range_sigma_m * rng.normal())
            .filter(|r| (l.min_range_m..=l.max_range_m).contains(r))
            .unwrap_or(0.0);
        out.push_str(&format!("{t:.6},{x:.6},{angle:.1},{range:.4}\n"));
        i += 1;
    }
    out
}

/// The RGB-D depth of frame `index` in millimetres (0 = no value) from the left imager's
/// depth and the right imager's (`baseline_m` further along +x, so a point at depth `z` seen
/// at image column `u` in the left is at `u + f·B/z` in the right).
#[allow(clippy::too_many_arguments)]
pub(crate) fn rgbd_depth(
    r: &RgbdConfig,
    focal_px: f64,
    width: usize,
    left_m: &[f32],
    right_m: &[f32],
    seed: u64,
    index: usize,
    out_mm: &mut Vec<u16>,
) {
    out_mm.clear();
    let fb = (focal_px * r.baseline_m) as f32;
    let salt = mix(seed ^ mix(index as u64 ^ 0x5247_4244)) as u32;
    let sigma_d = r.disparity_sigma_px as f32;
    for (i, &z) in left_m.iter().enumerate() {
        let (x, y) = (i % width, i / width);
        let mut v = 0u16;
        if z.is_finite() && z >= r.min_range_m as f32 && z <= r.max_range_m as f32 {
            let d = fb / z;
            let ur = x as f32 + d;
            let ui = ur.round() as isize;
            let seen = (0..width as isize).contains(&ui) && {
                let zr = right_m[y * width + ui as usize];
                (zr - z).abs() <= r.occlusion_tolerance as f32 * z
            };
            if seen {
                // Disparity noise (sum of four uniform bytes: mean 510, sd 147.8).
                let h = hash2(x as i32, y as i32, salt);
                let u = (h & 255) + ((h >> 8) & 255) + ((h >> 16) & 255) + (h >> 24);
                let nd = (u as f32 - 510.0) / 147.8 * sigma_d;
                let zn = fb / (d + nd);
                v = (zn * 1000.0).round().clamp(1.0, 65535.0) as u16;
            }
        }
        out_mm.push(v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;
    use crate::render::{Frame, Renderer};
    use crate::scene::Material;

    fn noise_sd_mm(z: f32) -> f64 {
        let r = RgbdConfig::default();
        let (w, h) = (64, 64);
        let plane = vec![z; w * h];
        let mut out = Vec::new();
        rgbd_depth(&r, 500.0, w, &plane, &plane, 3, 0, &mut out);
        // Columns whose match falls inside the right image.
        let vals: Vec<f64> = out.iter().filter(|&&v| v != 0).map(|&v| v as f64).collect();
        assert!(vals.len() > w * h / 2, "{} valid", vals.len());
        let mean = vals.iter().sum::<f64>() / vals.len() as f64;
        assert!((mean - z as f64 * 1000.0).abs() < 2.0, "unbiased: {mean} at {z} m");
        (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64).sqrt()
    }

    #[test]
    fn rgbd_depth_noise_grows_with_distance_squared() {
        let (near, far) = (noise_sd_mm(1.0), noise_sd_mm(3.0));
        // σ_z = z² σ_d / (f B) = 3.2 mm at 1 m, 28.8 mm at 3 m.
        assert!((near - 3.2).abs() < 1.0, "{near} mm at 1 m");
        let ratio = far / near;
        assert!((7.0..11.0).contains(&ratio), "ratio {ratio}, expected ≈ 9");
    }

    #[test]
    fn rgbd_gives_no_value_below_its_minimum_range_or_for_the_sky() {
        let r = RgbdConfig::default();
        let mut out = Vec::new();
        let z = [0.2f32, f32::INFINITY, 20.0, 1.0];
        rgbd_depth(&r, 100.0, 4, &z, &z, 1, 0, &mut out);
        assert_eq!(&out[..3], &[0, 0, 0]);
    }

    #[test]
    fn rgbd_occlusion_hole_lies_beside_the_leaf_on_the_side_away_from_the_right_imager() {
        // One leaf 1 m away in front of the lab backdrop (1.7 m).
        let c = SimConfig::preset("lab").unwrap();
        let k = c.camera.intrinsics().unwrap();
        let mut scene = Scene::empty(&c).unwrap();
        scene.add_leaf(
            [0.0, c.camera.height_m - 0.05, 1.0],
            0.12,
            std::f64::consts::FRAC_PI_2,
            true,
        );
        let mut renderer = Renderer::new(k, c.camera.height_m);
        let mut frame = Frame::default();
        renderer.render(&scene, 0.0, &mut frame);
        let mut right = Vec::new();
        renderer.render_depth(&scene, c.sensors.rgbd.baseline_m, &mut right);
        let mut mm = Vec::new();
        let w = frame.width;
        rgbd_depth(&c.sensors.rgbd, k.focal_px, w, &frame.depth_m, &right, 1, 0, &mut mm);
        let y = k.cy_px.round() as usize;
        let row = |i: usize| frame.leaf_mask[y * w + i] != 0;
        let first = (0..w).find(|&i| row(i)).expect("leaf on the centre row");
        let last = (0..w).rev().find(|&i| row(i)).unwrap();
        // Expected hole width: f·B·(1/z_leaf − 1/z_backdrop).
        let hole = k.focal_px * 0.05 * (1.0 / 1.0 - 1.0 / 1.7);
        assert!(hole > 4.0);
        for i in last + 2..last + hole as usize - 1 {
            assert_eq!(mm[y * w + i], 0, "hole at column {i} right of the leaf (edge {last})");
            assert!((frame.depth_m[y * w + i] - 1.7).abs() < 0.01, "backdrop behind");
        }
        for i in first - hole as usize..first - 1 {
            let v = mm[y * w + i] as f32 / 1000.0;
            assert!((v - 1.7).abs() < 0.05, "valid backdrop left of the leaf at {i}: {v}");
        }
        // The leaf itself is measured.
        let mid = (first + last) / 2;
        assert!((mm[y * w + mid] as f32 / 1000.0 - frame.depth_m[y * w + mid]).abs() < 0.02);
    }

    #[test]
    fn a_line_is_free_when_at_least_half_of_its_pulses_arrive() {
        assert!(line_free(5, 10) && line_free(10, 10) && line_free(3, 5) && line_free(1, 1));
        assert!(!line_free(4, 10) && !line_free(0, 10) && !line_free(2, 5) && !line_free(0, 1));
    }

    /// The lab scene with one 30 cm leaf pointing up at `(x_m, 1.0 m)` on the mid-plane of a
    /// wall at z 1.2..1.4 m.
    fn one_leaf(x_m: f64) -> Scene {
        let c = SimConfig::preset("lab").unwrap();
        let mut scene = Scene::empty(&c).unwrap();
        scene.add_leaf([x_m, 1.0, 1.3], 0.3, std::f64::consts::FRAC_PI_2, true);
        scene
    }

    /// Where, moving along +x at 1.0 m, the line of sight through z 1.1..1.5 m first meets the
    /// leaf of [`one_leaf`]`(x_m)`, to 0.01 mm.
    fn leaf_edge(x_m: f64) -> f64 {
        let scene = one_leaf(x_m);
        let blocked = |x: f64| scene.cast([x, 1.0, 1.1], [0.0, 0.0, 1.0], 0.4).is_some();
        let (mut free, mut hit) = (x_m - 0.3, x_m);
        assert!(!blocked(free) && blocked(hit));
        while hit - free > 1e-5 {
            let mid = 0.5 * (free + hit);
            if blocked(mid) { hit = mid } else { free = mid }
        }
        hit
    }

    #[test]
    fn a_reading_whose_pulses_cross_a_leaf_edge_is_free_with_five_of_ten_pulses_clear() {
        // One reading at t = 0, ten pulses 0.09 s apart while the vehicle moves at 0.1 m/s:
        // pulse p sees the line at x = 9 mm · p. A beam well under 1 mm.
        let ir = IrBarrierConfig {
            rate_hz: 1.0,
            train_s: 0.9,
            pause_s: 0.1,
            source_half_angle_deg: 0.2,
            receiver_half_angle_deg: 0.2,
            ..IrBarrierConfig::default()
        };
        let track = Track::new(&MotionProfile::Constant { speed_mps: 0.1 }, 1.0, 0.5, 0);
        let offset = leaf_edge(0.5) - 0.5;
        // The leaf's edge between pulses k − 1 and k: pulses 0..k pass, k..10 are blocked.
        let reading = |k: f64| {
            let scene = one_leaf(0.009 * (k - 0.5) - offset);
            ir_barrier(&scene, &ir, &[1.0], (1.2, 1.4), &track, 0.5)
        };
        assert_eq!(
            reading(5.0),
            "t_s,x_m,r1\n0.000000,0.000000,0\n",
            "5 of 10 arrive: free"
        );
        assert_eq!(
            reading(4.0),
            "t_s,x_m,r1\n0.000000,0.000000,1\n",
            "4 of 10 arrive: blocked"
        );
        assert_eq!(reading(0.0), "t_s,x_m,r1\n0.000000,0.000000,1\n", "none arrive");
    }

    #[test]
    fn the_beam_is_the_power_of_an_extended_source_whose_half_lies_in_its_core() {
        // Source at z 1.1 m, receiver at z 1.5 m, the default 30° LEDs and 15° receivers.
        let ir = IrBarrierConfig::default();
        let beam = IrBeam::new(&ir, (1.1, 1.5));
        let c = SimConfig::preset("lab").unwrap();
        // An opaque square of the area of the half-power core at z, centred on the line.
        let square = |z: f64, core_at: f64| {
            let side = IrBeam::half_power_diameter_m(&ir, 1.5 - core_at) * std::f64::consts::PI.sqrt() / 2.0;
            let mut scene = Scene::empty(&c).unwrap();
            scene.add_quad(
                Material::Post,
                [0.5, 1.0, z],
                ((side / 2.0) as f32, (side / 2.0) as f32),
            );
            beam.open_fraction(&scene, 0.5, 1.0)
        };
        let core = IrBeam::half_power_diameter_m(&ir, 0.2);
        assert!((0.07..0.11).contains(&core), "half-power core at 20 cm: {core} m");
        let mid = square(1.3, 1.3);
        assert!((0.4..=0.6).contains(&mid), "the core's area blocks half: {mid}");
        // The same square nearer the source, where the beam is wider, blocks less of it; nearer
        // the receiver, more.
        assert!(square(1.2, 1.3) > mid + 0.1 && square(1.4, 1.3) < mid - 0.1);
        assert_eq!(
            beam.open_fraction(&Scene::empty(&c).unwrap(), 0.5, 1.0),
            1.0,
            "a clear line"
        );
        // A leaf edge across the axis cuts the beam in half (it is symmetric about its axis).
        let edge = leaf_edge(0.5);
        let half = beam.open_fraction(&one_leaf(0.5), edge, 1.0);
        assert!((0.35..=0.65).contains(&half), "half the beam on the leaf: {half}");
        // A receiver of twice the half-angle integrates a wider beam.
        let wide = IrBarrierConfig {
            receiver_half_angle_deg: 30.0,
            ..ir.clone()
        };
        assert!(IrBeam::half_power_diameter_m(&wide, 0.2) > 1.3 * core);
    }

    #[test]
    fn track_interpolates_the_integrated_speed() {
        let m = MotionProfile::Constant { speed_mps: 2.0 };
        let t = Track::new(&m, 10.0, 3.0, 0);
        assert!((t.x_at(1.2345) - 2.469).abs() < 1e-9);
        assert_eq!(t.x_at(-1.0), 0.0);
    }
}
