//! The recording writer: a simulated pass rendered frame by frame into the directory of
//! `docs/RECORDING.md`.

use std::fs;
use std::io::BufWriter;
use std::path::Path;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ImageBuffer, Luma, Rgb};
use sflm_core::Direction;

use super::meta::{
    CameraMeta, EncoderMeta, Extrinsics, FORMAT, GainMeta, GpsMeta, IrMeta, LidarMeta, Meta, RgbdMeta, SceneMeta,
    SensorsMeta, TruthMeta, Units, VibrationMeta,
};
use super::trajectory;
use crate::camera::{apply_effects, frame_gain};
use crate::config::{Shutter, SimConfig};
use crate::error::SimError;
use crate::gps::nmea;
use crate::pose::{Band, CameraPath};
use crate::render::{Frame, Renderer, image_direction};
use crate::scene::Scene;
use crate::sensors::{Track, ir_barrier, ir_heights, lidar, rgbd_depth};
use crate::wall::pass_raster;

/// Version of the recording layout written to `meta.json`.
pub const FORMAT_VERSION: u32 = 1;

/// What [`write_recording`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Frames written.
    pub frames: usize,
    /// Time of the last frame, seconds.
    pub duration_s: f64,
    /// Camera position at the last frame, metres.
    pub travelled_m: f64,
    /// Image motion direction of the static scene.
    pub direction: Direction,
    /// Nearest and farthest z of the near row's leaves, metres.
    pub canopy_band_m: (f64, f64),
    /// Leaves in the scene (both rows).
    pub leaves: usize,
    /// Mean fraction of frame pixels that see a near-row leaf.
    pub mean_leaf_fraction: f64,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SimError + '_ {
    move |source| SimError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn png_encoder(path: &Path) -> Result<PngEncoder<BufWriter<fs::File>>, SimError> {
    let file = fs::File::create(path).map_err(io(path))?;
    // Fast compression: a recording is written once and read many times, but a 100 m pass
    // holds thousands of frames; the "fast" level keeps writing near the render speed.
    Ok(PngEncoder::new_with_quality(
        BufWriter::new(file),
        CompressionType::Fast,
        FilterType::Adaptive,
    ))
}

/// Writes the recording `config` describes into the directory `out` (created if missing;
/// files of the same names are overwritten), calling `progress(done, total)` after each
/// frame.
///
/// The same config gives a byte-identical directory.
pub fn write_recording(
    config: &SimConfig,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Summary, SimError> {
    config.validate()?;
    let k = config.camera.intrinsics()?;
    let scene = Scene::generate(config)?;
    let samples = config.motion.trajectory(
        config.length_m,
        config.camera.fps,
        config.encoder.ticks_per_m,
        config.seed,
    );
    let direction = image_direction(&k);
    let canopy = scene
        .canopy_band_m()
        .unwrap_or((config.scene.wall_distance_m, config.scene.wall_distance_m));
    let sensors = &config.sensors;
    for dir in ["frames", "gt", "depth"]
        .into_iter()
        .chain(sensors.rgbd.enabled.then_some("rgbd"))
    {
        let p = out.join(dir);
        fs::create_dir_all(&p).map_err(io(&p))?;
    }
    let mut right_m: Vec<f32> = Vec::new();
    let mut rgbd_mm: Vec<u16> = Vec::new();
    let mut renderer = Renderer::new(k, config.camera.height_m);
    let mut frame = Frame::default();
    let mut row = Vec::new();
    let mut depth_mm: Vec<u16> = Vec::new();
    let mut leaf_sum = 0.0;
    let path = CameraPath::new(config);
    // Nearest surface a band's image motion is bounded for: the canopy's near edge, or the
    // ground at the image's bottom row when that is nearer.
    let bottom_row = (k.height_px as f64 - 1.0 - k.cy_px).max(1e-9);
    let z_near_m = canopy.0.min(config.camera.height_m * k.focal_px / bottom_row);
    let (mut bands, mut right_bands): (Vec<Band>, Vec<Band>) = (Vec::new(), Vec::new());
    let has_gain = config.camera.has_gain();
    let mut gains = String::from("t_s,gain\n");
    let vibration = config.vibration.is_on();
    let mut poses = String::from("t_s,x_m,y_m,pitch_deg\n");
    for (i, s) in samples.iter().enumerate() {
        path.bands(&k, s, z_near_m, &mut bands);
        renderer.render_bands(&scene, &bands, &mut frame);
        leaf_sum += frame.leaf_fraction();
        let gain = frame_gain(&config.camera, config.seed, i, s.t_s);
        if has_gain {
            gains.push_str(&format!("{:.6},{:.6}\n", s.t_s, gain));
        }
        if vibration {
            let p = path.pose(s, 0.0);
            poses.push_str(&format!(
                "{:.6},{:.6},{:.6},{:.6}\n",
                s.t_s,
                p.x_m,
                config.camera.height_m + p.bounce_m,
                p.pitch_rad.to_degrees()
            ));
        }
        apply_effects(
            &mut frame,
            &config.camera,
            &k,
            s.speed_mps,
            gain,
            config.seed,
            i,
            &mut row,
        );
        let name = format!("{i:05}.png");
        let (w, h) = (frame.width as u32, frame.height as u32);
        let p = out.join("frames").join(&name);
        write_png(&p, ImageBuffer::<Rgb<u8>, _>::from_raw(w, h, &frame.rgb[..]))?;
        let p = out.join("gt").join(&name);
        write_png(&p, ImageBuffer::<Luma<u8>, _>::from_raw(w, h, &frame.leaf_mask[..]))?;
        depth_mm.clear();
        // Millimetres, rounded; 0 = no surface (sky), 65535 = 65.535 m or farther.
        depth_mm.extend(frame.depth_m.iter().map(|&z| {
            if z.is_finite() {
                (z * 1000.0).round().clamp(1.0, 65535.0) as u16
            } else {
                0
            }
        }));
        let p = out.join("depth").join(&name);
        write_png(&p, ImageBuffer::<Luma<u16>, _>::from_raw(w, h, &depth_mm[..]))?;
        if sensors.rgbd.enabled {
            // The right imager of the stereo pair, one baseline further along the row, on the
            // same mount (same vibration and line timing).
            right_bands.clear();
            right_bands.extend(bands.iter().map(|b| {
                let mut b = b.clone();
                b.pose.x_m += sensors.rgbd.baseline_m;
                b
            }));
            renderer.render_depth_bands(&scene, &right_bands, &mut right_m);
            rgbd_depth(
                &sensors.rgbd,
                k.focal_px,
                frame.width,
                &frame.depth_m,
                &right_m,
                config.seed,
                i,
                &mut rgbd_mm,
            );
            let p = out.join("rgbd").join(&name);
            write_png(&p, ImageBuffer::<Luma<u16>, _>::from_raw(w, h, &rgbd_mm[..]))?;
        }
        progress(i + 1, samples.len());
    }
    let p = out.join("trajectory.csv");
    let csv = trajectory::to_csv(&samples);
    fs::write(&p, csv).map_err(io(&p))?;
    if has_gain {
        let p = out.join("frames_gain.csv");
        fs::write(&p, gains).map_err(io(&p))?;
    }
    if vibration {
        let p = out.join("poses.csv");
        fs::write(&p, poses).map_err(io(&p))?;
    }
    let last = samples.last().copied();
    let p = out.join("gps.nmea");
    let duration = last.map_or(0.0, |s| s.t_s);
    let travelled_m = last.map_or(0.0, |s| s.x_m);
    let canopy_h = config.canopy_heights_m();
    let text = nmea(&config.gps, &config.motion, config.length_m, duration, config.seed);
    fs::write(&p, text).map_err(io(&p))?;
    let track = Track::new(&config.motion, config.length_m, duration, config.seed);
    let ir_heights_m = ir_heights(&sensors.ir, canopy_h);
    if sensors.ir.enabled {
        let p = out.join("ir_barrier.csv");
        let text = ir_barrier(&scene, &sensors.ir, &ir_heights_m, canopy, &track, duration);
        fs::write(&p, text).map_err(io(&p))?;
    }
    let truth = &config.truth;
    let wall = if truth.enabled {
        let m = pass_raster(config, &k, &scene, travelled_m)?;
        let p = out.join("gt_wall.png");
        write_png(
            &p,
            ImageBuffer::<Luma<u8>, _>::from_raw(m.width as u32, m.height as u32, &m.mask[..]),
        )?;
        let p = out.join("gt_depth_wall.png");
        write_png(
            &p,
            ImageBuffer::<Luma<u16>, _>::from_raw(m.width as u32, m.height as u32, &m.depth_mm[..]),
        )?;
        let p = out.join("gt_zones.csv");
        fs::write(&p, m.zones_csv(canopy_h, truth.zones, truth.zone_step_m)).map_err(io(&p))?;
        Some(TruthMeta {
            canopy_bottom_m: canopy_h.0,
            canopy_top_m: canopy_h.1,
            cell_m: m.cell_m,
            depth_wall_png: Some("gt_depth_wall.png".into()),
            height: m.height,
            top_m: m.top_m,
            wall_cover: Some(m.mask.iter().filter(|&&v| v != 0).count() as f64 / m.mask.len().max(1) as f64),
            wall_png: "gt_wall.png".into(),
            width: m.width,
            x0_m: m.x0_m,
            zone_step_m: Some(truth.zone_step_m),
            zones: Some(truth.zones),
            zones_csv: Some("gt_zones.csv".into()),
        })
    } else {
        None
    };
    let lidar_height_m = sensors.lidar.height_m.unwrap_or(config.camera.height_m);
    if sensors.lidar.enabled {
        let p = out.join("lidar.csv");
        let text = lidar(&scene, &sensors.lidar, lidar_height_m, &track, duration, config.seed);
        fs::write(&p, text).map_err(io(&p))?;
    }
    let summary = Summary {
        frames: samples.len(),
        duration_s: duration,
        travelled_m,
        direction,
        canopy_band_m: canopy,
        leaves: scene.leaf_count(),
        mean_leaf_fraction: leaf_sum / samples.len().max(1) as f64,
    };
    let rolling = config.camera.shutter == Shutter::Rolling;
    let camera = &config.camera;
    let meta = Meta {
        camera: CameraMeta {
            cx_px: k.cx_px,
            cy_px: k.cy_px,
            exposure_s: Some(camera.exposure_s),
            focal_px: k.focal_px,
            fps: camera.fps,
            gain: has_gain.then(|| GainMeta {
                file: "frames_gain.csv".into(),
                flicker_amplitude: camera.flicker_amplitude,
                flicker_hz: camera.flicker_hz,
                gain_sigma: camera.gain_sigma,
            }),
            height_px: k.height_px,
            motion_blur: Some(camera.motion_blur),
            noise_sigma: Some(camera.noise_sigma),
            orientation: Some(camera.orientation),
            readout_axis: rolling.then(|| if k.is_portrait() { "columns" } else { "rows" }.to_string()),
            readout_s: rolling.then_some(camera.readout_s),
            shutter: Some(camera.shutter),
            vignetting: Some(camera.vignetting),
            width_px: k.width_px,
            position_m: [0.0, camera.height_m, 0.0],
            image_x_sign: -1.0,
            image_y_sign: -1.0,
        },
        config: serde_json::to_value(config).map_err(|source| SimError::Json {
            path: out.join("meta.json"),
            source,
        })?,
        encoder: Some(EncoderMeta {
            ticks_per_m: config.encoder.ticks_per_m,
        }),
        extrinsics: Extrinsics {
            image_x_axis: [-1.0, 0.0, 0.0],
            image_y_axis: [0.0, -1.0, 0.0],
            optical_axis: [0.0, 0.0, 1.0],
            position_m: [0.0, camera.height_m, 0.0],
            travel_axis: [1.0, 0.0, 0.0],
        },
        format: FORMAT.into(),
        frames: samples.len(),
        gps: Some(GpsMeta {
            file: "gps.nmea".into(),
            heading_deg: config.gps.heading_deg,
            latency_s: config.gps.latency_s,
            origin_lat_deg: config.gps.origin_lat_deg,
            origin_lon_deg: config.gps.origin_lon_deg,
            position_sigma_m: config.gps.position_sigma_m,
            rate_hz: config.gps.rate_hz,
            sentences: vec!["RMC".into(), "VTG".into()],
            speed_sigma_mps: config.gps.speed_sigma_mps,
        }),
        preset: config.preset.clone(),
        scene: SceneMeta {
            canopy_max_m: canopy.1,
            canopy_min_m: canopy.0,
            direction,
            leaves: Some(scene.leaf_count()),
            mean_leaf_fraction: Some(summary.mean_leaf_fraction),
            wall_distance_m: config.scene.wall_distance_m,
            wall_thickness_m: config.scene.wall_thickness_m,
        },
        seed: config.seed,
        sensors: SensorsMeta {
            ir_barrier: sensors.ir.enabled.then(|| IrMeta {
                carrier_hz: Some(sensors.ir.carrier_hz),
                file: "ir_barrier.csv".into(),
                heights_m: ir_heights_m.clone(),
                pause_s: Some(sensors.ir.pause_s),
                pulses: Some(sensors.ir.pulses),
                rate_hz: sensors.ir.rate_hz,
                receiver_z_m: Some(canopy.1 + sensors.ir.clearance_m),
                source_z_m: Some(canopy.0 - sensors.ir.clearance_m),
                spot_m: sensors.ir.spot_m,
                train_s: Some(sensors.ir.train_s),
                source_half_angle_deg: Some(sensors.ir.source_half_angle_deg),
                receiver_half_angle_deg: Some(sensors.ir.receiver_half_angle_deg),
                arrival_fraction: Some(sensors.ir.arrival_fraction),
            }),
            lidar: sensors.lidar.enabled.then(|| LidarMeta {
                divergence_deg: sensors.lidar.divergence_deg,
                file: "lidar.csv".into(),
                max_range_m: Some(sensors.lidar.max_range_m),
                min_range_m: Some(sensors.lidar.min_range_m),
                position_m: [0.0, lidar_height_m, 0.0],
                range_sigma_m: Some(sensors.lidar.range_sigma_m),
                rate_hz: sensors.lidar.rate_hz,
                samples_per_rev: sensors.lidar.samples_per_rev,
            }),
            rgbd: sensors.rgbd.enabled.then(|| RgbdMeta {
                baseline_m: sensors.rgbd.baseline_m,
                depth_png: Some("mm".into()),
                disparity_sigma_px: Some(sensors.rgbd.disparity_sigma_px),
                folder: "rgbd".into(),
                max_range_m: Some(sensors.rgbd.max_range_m),
                min_range_m: Some(sensors.rgbd.min_range_m),
                right_imager_offset_m: Some([sensors.rgbd.baseline_m, 0.0, 0.0]),
            }),
        },
        source: Some("sflm-sim".into()),
        truth: wall,
        units: Some(Units::default()),
        version: FORMAT_VERSION,
        vibration: vibration.then(|| VibrationMeta {
            bounce_hz: config.vibration.bounce_hz,
            bounce_m: config.vibration.bounce_m,
            bounce_phase_rad: path.bounce_phase_rad,
            file: "poses.csv".into(),
            pitch_deg: config.vibration.pitch_deg,
            pitch_hz: config.vibration.pitch_hz,
            pitch_phase_rad: path.pitch_phase_rad,
        }),
    };
    let p = out.join("meta.json");
    let text = serde_json::to_string_pretty(&meta).map_err(|source| SimError::Json {
        path: p.clone(),
        source,
    })?;
    fs::write(&p, text + "\n").map_err(io(&p))?;
    Ok(summary)
}

fn write_png<P>(path: &Path, image: Option<ImageBuffer<P, &[P::Subpixel]>>) -> Result<(), SimError>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
{
    let image = image.ok_or_else(|| SimError::Inconsistent {
        name: "frame",
        reason: "buffer size does not match the image".into(),
    })?;
    let enc = png_encoder(path)?;
    image.write_with_encoder(enc).map_err(|source| SimError::Image {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(())
}
