//! Integration tests of the simulator: one binary, each test named after what it guards.

use std::fs;
use std::path::Path;

use sflm_core::Direction;
use sflm_sim::{
    Band, CameraPath, Frame, MotionProfile, Pose, Renderer, Scene, Shutter, SimConfig, SimError, TrajectorySample,
    frame_gain, image_direction, write_recording,
};

fn small(preset: &str) -> SimConfig {
    let mut c = SimConfig::preset(preset).unwrap();
    c.length_m = 0.3;
    c.camera.width_px = 160;
    c.camera.height_px = 120;
    c
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().display().to_string(),
                    fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_seed_gives_a_byte_identical_recording() {
    let mut c = small("june");
    c.camera.noise_sigma = 3.0;
    c.camera.vignetting = 0.3;
    c.camera.motion_blur = true;
    let (a, b, d) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    let mut calls = Vec::new();
    let s = write_recording(&c, a.path(), &mut |i, n| calls.push((i, n))).unwrap();
    write_recording(&c, b.path(), &mut |_, _| {}).unwrap();
    assert_eq!(calls.last(), Some(&(s.frames, s.frames)));
    let (fa, fb) = (files(a.path()), files(b.path()));
    assert_eq!(
        fa.len(),
        4 * s.frames + 8,
        "frames, gt, depth, rgbd, meta.json, trajectory.csv, gps.nmea, ir_barrier.csv, lidar.csv, gt_wall.png, \
         gt_depth_wall.png, gt_zones.csv"
    );
    assert!(fa == fb, "same seed, different bytes");
    c.seed += 1;
    write_recording(&c, d.path(), &mut |_, _| {}).unwrap();
    let fd = files(d.path());
    assert_ne!(
        fa.iter().find(|f| f.0 == "frames/00000.png"),
        fd.iter().find(|f| f.0 == "frames/00000.png")
    );
}

#[test]
fn recording_has_the_architecture_layout_and_meta_keys() {
    let c = small("lab");
    let dir = tempfile::tempdir().unwrap();
    let s = write_recording(&c, dir.path(), &mut |_, _| {}).unwrap();
    let meta: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(dir.path().join("meta.json")).unwrap()).unwrap();
    for key in ["focal_px", "cx", "cy", "width", "height", "fps"] {
        assert!(meta["camera"][key].is_number(), "camera.{key}");
    }
    assert_eq!(meta["camera"]["width"], 120, "portrait");
    assert_eq!(meta["scene"]["direction"], "rightward");
    assert!(meta["scene"]["canopy_min_m"].as_f64().unwrap() < meta["scene"]["canopy_max_m"].as_f64().unwrap());
    assert_eq!(meta["seed"], 1);
    assert_eq!(meta["preset"], "lab");
    let csv = fs::read_to_string(dir.path().join("trajectory.csv")).unwrap();
    assert!(csv.starts_with("t_s,x_m,speed_mps,encoder_ticks\n"));
    assert_eq!(csv.lines().count(), s.frames + 1);
    let depth = image::open(dir.path().join("depth/00000.png")).unwrap();
    assert_eq!(depth.color(), image::ColorType::L16);
    let gt = image::open(dir.path().join("gt/00000.png")).unwrap();
    assert_eq!(gt.color(), image::ColorType::L8);
    assert_eq!((gt.width(), gt.height()), (120, 160));
}

/// The pinhole projection of a camera-relative point, pixel centres at integer coordinates.
fn project(c: &SimConfig, x: f64, y: f64, z: f64) -> (f64, f64) {
    let k = c.camera.intrinsics().unwrap();
    (
        k.cx_px - k.focal_px * x / z,
        k.cy_px - k.focal_px * (y - c.camera.height_m) / z,
    )
}

fn render(c: &SimConfig, scene: &Scene, camera_x: f64) -> Frame {
    let mut r = Renderer::new(c.camera.intrinsics().unwrap(), c.camera.height_m);
    let mut f = Frame::default();
    r.render(scene, camera_x, &mut f);
    f
}

#[test]
fn leaf_at_a_known_point_appears_at_the_pinhole_pixel_and_depth() {
    let c = SimConfig::preset("june").unwrap();
    for &(x, y, z) in &[(0.3, 1.4, 1.5), (-0.5, 0.9, 1.2), (0.0, 1.25, 2.0)] {
        let mut scene = Scene::empty(&c).unwrap();
        // Tip pointing down; the blade spans 0.1 m from the junction to the tip.
        scene.add_leaf([x, y, z], 0.1, -std::f64::consts::FRAC_PI_2, true);
        let f = render(&c, &scene, 0.0);
        let (u, v) = project(&c, x, y, z);
        let i = v.round() as usize * f.width + u.round() as usize;
        assert_eq!(f.leaf_mask[i], 255, "junction at ({u:.1}, {v:.1})");
        assert!(
            (f.depth_m[i] as f64 - z).abs() < 1e-4,
            "depth {} expected {z}",
            f.depth_m[i]
        );
        // Near the tip of the middle lobe, and just beyond it.
        let (u, v) = project(&c, x, y - 0.09, z);
        assert_eq!(f.leaf_mask[v.round() as usize * f.width + u.round() as usize], 255);
        let (u, v) = project(&c, x, y - 0.12, z);
        assert_eq!(f.leaf_mask[v.round() as usize * f.width + u.round() as usize], 0);
    }
}

#[test]
fn ground_truth_mask_is_the_pixels_whose_depth_is_a_near_row_leaf() {
    let c = SimConfig::preset("june").unwrap();
    let mut scene = Scene::empty(&c).unwrap();
    let mut s = 12345u64;
    let mut next = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    for i in 0..300 {
        let near = i % 2 == 0;
        let z = if near { 1.4 + 0.2 * next() } else { 3.9 + 0.2 * next() };
        scene.add_leaf(
            [next() * 4.0 - 2.0, 0.6 + next() * 1.3, z],
            0.05 + 0.05 * next(),
            next() * std::f64::consts::TAU,
            near,
        );
    }
    let f = render(&c, &scene, 0.0);
    let mut leaves = 0;
    for (i, &m) in f.leaf_mask.iter().enumerate() {
        let d = f.depth_m[i];
        assert_eq!(m == 255, (1.39..=1.61).contains(&d), "pixel {i}: mask {m}, depth {d}");
        leaves += (m == 255) as usize;
    }
    assert!(leaves > 10_000, "{leaves}");
    // On a full preset, every mask pixel lies in the near row's canopy band.
    let c = small("june");
    let scene = Scene::generate(&c).unwrap();
    let (lo, hi) = scene.canopy_band_m().unwrap();
    let f = render(&c, &scene, 0.1);
    assert!(f.leaf_fraction() > 0.2);
    for (i, &m) in f.leaf_mask.iter().enumerate() {
        if m == 255 {
            assert!(
                (lo as f32 - 1e-3..=hi as f32 + 1e-3).contains(&f.depth_m[i]),
                "{} outside {lo}..{hi}",
                f.depth_m[i]
            );
        }
    }
}

fn centroid_x(f: &Frame) -> f64 {
    let (mut s, mut n) = (0.0, 0.0);
    for (i, &m) in f.leaf_mask.iter().enumerate() {
        if m == 255 {
            s += (i % f.width) as f64;
            n += 1.0;
        }
    }
    s / n
}

#[test]
fn parallax_shift_equals_f_v_dt_over_z() {
    let c = SimConfig::preset("june").unwrap();
    let k = c.camera.intrinsics().unwrap();
    assert_eq!(image_direction(&k), Direction::Rightward);
    for &z in &[1.2, 1.5, 4.0] {
        let mut scene = Scene::empty(&c).unwrap();
        scene.add_leaf([0.0, 1.3, z], 0.08, -1.2, true);
        let (v, dt) = (1.5, 1.0 / 15.0);
        let a = render(&c, &scene, 0.0);
        let b = render(&c, &scene, v * dt);
        let expected = k.focal_px * v * dt / z;
        let shift = centroid_x(&b) - centroid_x(&a);
        assert!(
            (shift - expected).abs() < 0.25,
            "z {z}: shift {shift:.3} px, f·v·Δt/z = {expected:.3} px"
        );
    }
}

#[test]
fn trajectory_integrates_the_speed_profile() {
    let p = MotionProfile::HandPushed {
        mean_mps: 0.4,
        variation: 0.35,
        period_s: 2.5,
    };
    let (fps, length, seed) = (30.0, 3.0, 5);
    let t = p.trajectory(length, fps, 2000.0, seed);
    assert!(t.len() > 100);
    for w in t.windows(2) {
        // Simpson's rule over the frame interval.
        let (t0, t1) = (w[0].t_s, w[1].t_s);
        let n = 200;
        let h = (t1 - t0) / n as f64;
        let mut s = p.speed_at(t0, length, seed) + p.speed_at(t1, length, seed);
        for i in 1..n {
            s += if i % 2 == 1 { 4.0 } else { 2.0 } * p.speed_at(t0 + i as f64 * h, length, seed);
        }
        let dx = s * h / 3.0;
        assert!((w[1].x_m - w[0].x_m - dx).abs() < 1e-5, "at t {t0}");
        assert_eq!(w[1].encoder_ticks, (w[1].x_m * 2000.0).floor() as i64);
        assert!(w[1].encoder_ticks >= w[0].encoder_ticks);
        assert!((w[0].speed_mps - p.speed_at(t0, length, seed)).abs() < 1e-12);
    }
    let last = t.last().unwrap();
    assert!(last.x_m <= length + 1e-9 && last.x_m > length - 0.5 / fps);
    // Stop-and-go stands still for stop_s each cycle.
    let p = MotionProfile::StopAndGo {
        speed_mps: 1.0,
        accel_mps2: 2.0,
        go_s: 1.0,
        stop_s: 1.0,
    };
    let t = p.trajectory(5.0, 10.0, 100.0, 0);
    assert!(t.iter().any(|s| s.speed_mps == 0.0 && s.t_s > 1.0));
    assert!(t.windows(2).all(|w| w[1].x_m >= w[0].x_m));
}

fn param_name(e: SimError) -> (&'static str, String) {
    let text = e.to_string();
    match e {
        SimError::Parameter(sflm_core::OutOfRange { name, .. }) => (name, text),
        other => panic!("expected a parameter error, got {other}"),
    }
}

#[test]
fn bad_parameters_name_the_parameter_and_its_range() {
    let mut c = SimConfig::preset("june").unwrap();
    c.motion = MotionProfile::Constant { speed_mps: -1.0 };
    let (name, text) = param_name(c.validate().unwrap_err());
    assert_eq!(name, "motion.speed_mps");
    assert_eq!(text, "invalid motion.speed_mps -1 (expected 0.001 ..= 50)");

    let mut c = SimConfig::preset("june").unwrap();
    c.camera.fps = 0.0;
    assert_eq!(param_name(c.validate().unwrap_err()).0, "camera.fps");

    // Looking over the top of the wall.
    let mut c = SimConfig::preset("june").unwrap();
    c.camera.height_m = 4.0;
    let (name, text) = param_name(c.validate().unwrap_err());
    assert_eq!(name, "camera.height_m");
    assert!(text.contains("(expected 0.05 ..= 2.88"), "{text}");

    // 1.5 m/s at 15 fps covers 0.1 m between frames.
    let mut c = SimConfig::preset("june").unwrap();
    c.length_m = 0.05;
    let (name, text) = param_name(c.validate().unwrap_err());
    assert_eq!(name, "length_m");
    assert!(text.contains("(expected 0.1"), "{text}");

    let mut c = SimConfig::preset("lab").unwrap();
    c.camera.width_px = 4;
    assert_eq!(param_name(c.validate().unwrap_err()).0, "camera.width_px");
    let dir = tempfile::tempdir().unwrap();
    assert!(write_recording(&c, dir.path(), &mut |_, _| {}).is_err());
    assert!(
        fs::read_dir(dir.path()).unwrap().next().is_none(),
        "nothing written for a bad config"
    );
}

#[test]
fn growth_stages_cover_more_of_the_wall() {
    let cover = |p: &str| {
        let mut c = SimConfig::preset(p).unwrap();
        c.length_m = 4.0;
        c.camera.width_px = 320;
        c.camera.height_px = 240;
        let scene = Scene::generate(&c).unwrap();
        (0..5)
            .map(|i| render(&c, &scene, i as f64 * 0.8).leaf_fraction())
            .sum::<f64>()
            / 5.0
    };
    let (a, m, j) = (cover("april"), cover("may"), cover("june"));
    assert!(a < m && m < j, "april {a:.3} may {m:.3} june {j:.3}");
    assert!(a < 0.1 && j > 0.35, "april {a:.3} june {j:.3}");
}

/// A fix parsed back from `gps.nmea`.
#[derive(Debug)]
struct Fix {
    t_s: f64,
    lat_deg: f64,
    lon_deg: f64,
    rmc_mps: f64,
    vtg_knots_mps: f64,
    vtg_kmh_mps: f64,
    course_deg: f64,
}

/// The fields of one sentence after checking its frame and checksum.
fn fields(line: &str) -> Vec<&str> {
    let body = line.strip_prefix('$').expect("starts with $");
    let (body, sum) = body.split_once('*').expect("has *checksum");
    let x = body.bytes().fold(0u8, |a, b| a ^ b);
    assert_eq!(format!("{x:02X}"), sum, "checksum of {line}");
    body.split(',').collect()
}

fn parse_angle(v: &str, hemi: &str, deg_digits: usize) -> f64 {
    let d: f64 = v[..deg_digits].parse().unwrap();
    let m: f64 = v[deg_digits..].parse().unwrap();
    let a = d + m / 60.0;
    if hemi == "S" || hemi == "W" { -a } else { a }
}

fn parse_nmea(text: &str) -> Vec<Fix> {
    assert!(text.ends_with("\r\n"));
    let lines: Vec<&str> = text.split_terminator("\r\n").collect();
    assert_eq!(lines.len() % 2, 0, "RMC + VTG pairs");
    lines
        .chunks(2)
        .map(|pair| {
            let r = fields(pair[0]);
            let v = fields(pair[1]);
            assert_eq!((r[0], r[2], r.len()), ("GPRMC", "A", 13), "{}", pair[0]);
            assert_eq!(
                (v[0], v[2], v[6], v[8], v.len()),
                ("GPVTG", "T", "N", "K", 10),
                "{}",
                pair[1]
            );
            let hms = r[1];
            let t = hms[0..2].parse::<f64>().unwrap() * 3600.0
                + hms[2..4].parse::<f64>().unwrap() * 60.0
                + hms[4..].parse::<f64>().unwrap()
                - 36_000.0;
            Fix {
                t_s: t,
                lat_deg: parse_angle(r[3], r[4], 2),
                lon_deg: parse_angle(r[5], r[6], 3),
                rmc_mps: r[7].parse::<f64>().unwrap() * 1852.0 / 3600.0,
                course_deg: r[8].parse().unwrap(),
                vtg_knots_mps: v[5].parse::<f64>().unwrap() * 1852.0 / 3600.0,
                vtg_kmh_mps: v[7].parse::<f64>().unwrap() / 3.6,
            }
        })
        .collect()
}

#[test]
fn gps_nmea_parses_back_and_agrees_with_the_trajectory_within_its_noise() {
    let mut c = small("june");
    c.length_m = 4.0;
    c.camera.width_px = 32;
    c.camera.height_px = 24;
    c.motion = MotionProfile::HandPushed {
        mean_mps: 1.2,
        variation: 0.4,
        period_s: 1.5,
    };
    c.gps.rate_hz = 10.0;
    c.gps.latency_s = 0.2;
    c.gps.speed_sigma_mps = 0.05;
    c.gps.position_sigma_m = 0.3;
    let dir = tempfile::tempdir().unwrap();
    let s = write_recording(&c, dir.path(), &mut |_, _| {}).unwrap();
    let fixes = parse_nmea(&fs::read_to_string(dir.path().join("gps.nmea")).unwrap());
    assert_eq!(fixes.len(), (s.duration_s * 10.0 + 1e-9).floor() as usize + 1);
    let r = 6_371_008.8_f64;
    let (lat0, lon0) = (c.gps.origin_lat_deg, c.gps.origin_lon_deg);
    let h = c.gps.heading_deg.to_radians();
    let (mut err_sum, mut err_lagged) = (0.0, 0.0);
    for (k, f) in fixes.iter().enumerate() {
        assert!((f.t_s - k as f64 / 10.0).abs() < 1e-6, "fix {k} at {}", f.t_s);
        assert!((f.course_deg - c.gps.heading_deg).abs() < 0.05);
        // The three speed fields agree to their printed precision.
        assert!((f.rmc_mps - f.vtg_knots_mps).abs() < 1e-9);
        assert!((f.rmc_mps - f.vtg_kmh_mps).abs() < 1e-3);
        // Against the truth one latency earlier: within the bounded noise (±3.47 σ).
        let t_fix = (f.t_s - c.gps.latency_s).max(0.0);
        let v = c.motion.speed_at(t_fix, c.length_m, c.seed);
        assert!(
            (f.rmc_mps - v).abs() <= 3.47 * 0.05 + 1e-3,
            "fix {k}: {} m/s vs {v}",
            f.rmc_mps
        );
        err_sum += (f.rmc_mps - v).abs();
        err_lagged += (f.rmc_mps - c.motion.speed_at(f.t_s, c.length_m, c.seed)).abs();
        // Position: along-row distance from the origin versus x at the fix time.
        let north = (f.lat_deg - lat0).to_radians() * r;
        let east = (f.lon_deg - lon0).to_radians() * r * lat0.to_radians().cos();
        let along = north * h.cos() + east * h.sin();
        let x = c.motion.distance_at(t_fix, c.seed);
        assert!(
            (along - x).abs() <= 3.47 * 0.3 + 0.01,
            "fix {k}: along {along} vs x {x}"
        );
    }
    // The latency is visible: the fixes match the lagged truth better than the present one.
    assert!(err_sum < err_lagged, "{err_sum} vs {err_lagged}");
    // Zero noise and latency: the speeds are exact to the printed 0.001 knot.
    c.gps.speed_sigma_mps = 0.0;
    c.gps.latency_s = 0.0;
    write_recording(&c, dir.path(), &mut |_, _| {}).unwrap();
    let fixes = parse_nmea(&fs::read_to_string(dir.path().join("gps.nmea")).unwrap());
    for f in &fixes {
        let v = c.motion.speed_at(f.t_s, c.length_m, c.seed);
        assert!((f.rmc_mps - v).abs() < 0.0006, "{} vs {v}", f.rmc_mps);
    }
}

/// A tiny-frame recording of `preset` at a constant speed, sensors on, RGB-D off.
fn sensor_pass(preset: &str, speed: f64, length: f64) -> (SimConfig, tempfile::TempDir) {
    let mut c = small(preset);
    c.camera.width_px = 32;
    c.camera.height_px = 24;
    c.length_m = length;
    c.motion = MotionProfile::Constant { speed_mps: speed };
    c.sensors.rgbd.enabled = false;
    let dir = tempfile::tempdir().unwrap();
    write_recording(&c, dir.path(), &mut |_, _| {}).unwrap();
    (c, dir)
}

fn csv_rows(path: &Path) -> (String, Vec<Vec<f64>>) {
    let text = fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

#[test]
fn ir_barrier_lines_per_metre_equal_30_hz_over_speed() {
    for &v in &[0.1, 0.6, 1.5] {
        let (c, dir) = sensor_pass("lab", v, 1.5);
        let (header, rows) = csv_rows(&dir.path().join("ir_barrier.csv"));
        assert_eq!(header, "t_s,x_m,r1,r2,r3,r4");
        let span = rows.last().unwrap()[1] - rows[0][1];
        let per_m = (rows.len() - 1) as f64 / span;
        let expected = c.sensors.ir.rate_hz / v;
        assert!(
            (per_m / expected - 1.0).abs() < 0.02,
            "{v} m/s: {per_m} lines/m, expected {expected}"
        );
        for r in &rows {
            assert!(r[2..].iter().all(|&b| b == 0.0 || b == 1.0));
        }
        // The bench wall blocks some lines and leaves some free.
        let blocked: f64 = rows.iter().map(|r| r[2..].iter().sum::<f64>()).sum();
        let total = (rows.len() * 4) as f64;
        assert!(
            blocked > 0.05 * total && blocked < 0.95 * total,
            "{v}: {blocked} of {total}"
        );
    }
}

#[test]
fn lidar_lines_per_metre_equal_5_hz_over_speed_and_samples_form_a_spiral() {
    for &v in &[0.1, 0.6] {
        let (c, dir) = sensor_pass("june", v, 1.2);
        let (header, rows) = csv_rows(&dir.path().join("lidar.csv"));
        assert_eq!(header, "t_s,x_m,angle_deg,range_m");
        // A vertical line per revolution: the samples at 0°.
        let starts: Vec<&Vec<f64>> = rows.iter().filter(|r| r[2] == 0.0).collect();
        let span = starts.last().unwrap()[1] - starts[0][1];
        let per_m = (starts.len() - 1) as f64 / span;
        let expected = c.sensors.lidar.rate_hz / v;
        assert!(
            (per_m / expected - 1.0).abs() < 0.03,
            "{v} m/s: {per_m} lines/m, expected {expected}"
        );
        // 1° steps, and x advancing within a revolution: a spiral, not a stack of circles.
        assert_eq!(rows[1][2] - rows[0][2], 1.0);
        assert!(rows[359][1] - rows[0][1] > 0.9 * v / 5.0 * 359.0 / 360.0);
        // Returns from the wall (about 1.5 m, near 0°) and nothing above the sky.
        let wall: Vec<f64> = rows
            .iter()
            .filter(|r| r[2] <= 10.0 && r[3] > 0.0)
            .map(|r| r[3])
            .collect();
        assert!(
            !wall.is_empty() && wall.iter().all(|&r| (1.0..2.0).contains(&r)),
            "{wall:?}"
        );
        assert!(
            rows.iter().filter(|r| r[2] == 90.0).all(|r| r[3] == 0.0),
            "sky: no return"
        );
    }
}

#[test]
fn wall_map_and_zones_cover_the_pass_and_agree_with_each_other() {
    let (c, dir) = sensor_pass("june", 1.5, 2.0);
    let meta: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(dir.path().join("meta.json")).unwrap()).unwrap();
    let t = &meta["truth"];
    let wall = image::open(dir.path().join("gt_wall.png")).unwrap().to_luma8();
    assert_eq!(
        (wall.width() as u64, wall.height() as u64),
        (t["width"].as_u64().unwrap(), t["height"].as_u64().unwrap())
    );
    assert_eq!(t["cell_m"], 0.01);
    assert!(t["x0_m"].as_f64().unwrap() < 0.0);
    // 1 cm cells over the pass plus a view either side, 0..top in height.
    let span = wall.width() as f64 * 0.01;
    assert!(span > 2.0 + 1.0 && span < 2.0 + 4.0, "{span}");
    assert!(wall.pixels().all(|p| p.0[0] == 0 || p.0[0] == 255));
    let cover = t["wall_cover"].as_f64().unwrap();
    assert!(cover > 0.2 && cover < 0.9, "june wall cover {cover}");
    // Zones: 10, their mean over the canopy band equals the map's leaf fraction there.
    let (header, rows) = csv_rows(&dir.path().join("gt_zones.csv"));
    assert_eq!(header.split(',').count(), 1 + c.truth.zones);
    assert_eq!(rows.len(), (wall.width() as usize).div_ceil(5));
    let (bottom, top) = c.canopy_heights_m();
    let top_m = t["top_m"].as_f64().unwrap();
    let (mut leaf, mut all) = (0.0, 0.0);
    for (_, y, p) in wall.enumerate_pixels() {
        let h = top_m - (y as f64 + 0.5) * 0.01;
        if h >= bottom && h < top {
            leaf += (p.0[0] == 255) as u8 as f64;
            all += 1.0;
        }
    }
    let zone_mean: f64 =
        rows.iter().map(|r| r[1..].iter().sum::<f64>()).sum::<f64>() / (rows.len() * c.truth.zones) as f64;
    assert!((zone_mean - leaf / all).abs() < 0.02, "{zone_mean} vs {}", leaf / all);
    // Denser in the lower half of the june canopy than in the top zone.
    let col = |z: usize| rows.iter().map(|r| r[z]).sum::<f64>() / rows.len() as f64;
    assert!(col(3) > col(10), "zone 3 {} vs zone 10 {}", col(3), col(10));
}

#[test]
fn the_example_scene_file_spells_out_the_june_preset_exactly() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/scene-june.toml");
    let text = fs::read_to_string(&path).expect("examples/scene-june.toml is shipped");
    assert_eq!(SimConfig::from_toml(&text).unwrap(), SimConfig::preset("june").unwrap());
    // Every key of the preset is present in the file (none relies on the defaults).
    let file: toml::Table = text.parse().unwrap();
    let preset: toml::Table = toml::Table::try_from(SimConfig::preset("june").unwrap()).unwrap();
    fn keys(t: &toml::Table, prefix: &str, out: &mut Vec<String>) {
        for (k, v) in t {
            match v {
                toml::Value::Table(s) => keys(s, &format!("{prefix}{k}."), out),
                _ => out.push(format!("{prefix}{k}")),
            }
        }
    }
    let (mut a, mut b) = (Vec::new(), Vec::new());
    keys(&file, "", &mut a);
    keys(&preset, "", &mut b);
    for k in b {
        assert!(a.contains(&k), "examples/scene-june.toml lacks {k}");
    }
}

/// The frame of `config` at `sample`, every band at its own pose (shutter and vibration).
fn render_at(c: &SimConfig, scene: &Scene, sample: &TrajectorySample, z_near_m: f64) -> Frame {
    let k = c.camera.intrinsics().unwrap();
    let mut bands = Vec::new();
    CameraPath::new(c).bands(&k, sample, z_near_m, &mut bands);
    let mut r = Renderer::new(k, c.camera.height_m);
    let mut f = Frame::default();
    r.render_bands(scene, &bands, &mut f);
    f
}

/// Mean column of the mask pixels of each row (`None` for rows without any).
fn row_centroids(f: &Frame) -> Vec<Option<f64>> {
    (0..f.height)
        .map(|y| {
            let row = &f.leaf_mask[y * f.width..(y + 1) * f.width];
            let (s, n) = row
                .iter()
                .enumerate()
                .filter(|(_, m)| **m == 255)
                .fold((0.0, 0.0), |(s, n), (x, _)| (s + x as f64, n + 1.0));
            (n > 0.0).then(|| s / n)
        })
        .collect()
}

/// Mean row of the mask pixels.
fn centroid_y(f: &Frame) -> f64 {
    let (mut s, mut n) = (0.0, 0.0);
    for (i, &m) in f.leaf_mask.iter().enumerate() {
        if m == 255 {
            s += (i / f.width) as f64;
            n += 1.0;
        }
    }
    s / n
}

fn at_speed(t_s: f64, x_m: f64, speed_mps: f64) -> TrajectorySample {
    TrajectorySample {
        t_s,
        x_m,
        speed_mps,
        encoder_ticks: 0,
    }
}

#[test]
fn rolling_shutter_skews_a_vertical_edge_by_f_v_readout_over_z_and_global_does_not() {
    let mut c = SimConfig::preset("june").unwrap();
    let v = 3.0;
    c.motion = MotionProfile::Constant { speed_mps: v };
    let k = c.camera.intrinsics().unwrap();
    let z = 1.5;
    // A column of facing leaves from the top of the image to the bottom, all at depth z.
    let mut scene = Scene::empty(&c).unwrap();
    for i in 0..8 {
        scene.add_leaf(
            [0.0, 0.45 + 0.21 * i as f64, z],
            0.12,
            -std::f64::consts::FRAC_PI_2,
            true,
        );
    }
    let s = at_speed(0.0, 0.5, v);
    let global = render_at(&c, &scene, &s, z);
    assert_eq!(
        global,
        render(&c, &scene, 0.5),
        "global shutter: the whole frame at one pose"
    );
    c.camera.shutter = Shutter::Rolling;
    let rolling = render_at(&c, &scene, &s, z);
    // Row r is exposed r/H · readout later: the camera has moved v·t, the scene f·v·t/z
    // pixels rightward.
    let expected_slope = k.focal_px * v * c.camera.readout_s / (k.height_px as f64 * z);
    let pairs: Vec<(f64, f64)> = row_centroids(&global)
        .into_iter()
        .zip(row_centroids(&rolling))
        .enumerate()
        .filter_map(|(r, (g, s))| Some((r as f64, s? - g?)))
        .collect();
    assert!(pairs.len() > 300, "{} rows with leaf", pairs.len());
    let n = pairs.len() as f64;
    let (mr, ms) = (
        pairs.iter().map(|p| p.0).sum::<f64>() / n,
        pairs.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let slope = pairs.iter().map(|p| (p.0 - mr) * (p.1 - ms)).sum::<f64>()
        / pairs.iter().map(|p| (p.0 - mr).powi(2)).sum::<f64>();
    let intercept = ms - slope * mr;
    let total = expected_slope * k.height_px as f64;
    assert!(
        (slope - expected_slope).abs() < 0.02 * expected_slope,
        "skew {slope:.5} px/row, f·v·readout/(z·H) = {expected_slope:.5} ({total:.1} px over the frame)"
    );
    assert!(intercept.abs() < 0.3, "row 0 is exposed at t: offset {intercept:.3} px");
    // Rows through a lobe's tip gain or lose a few pixels as it shifts: the residual is
    // the outline's sampling, small on average.
    let rms = (pairs
        .iter()
        .map(|&(r, s)| (s - expected_slope * r).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    assert!(rms < 0.35, "residual {rms:.3} px rms");
    // Depth and mask follow the same per-row pose as the colour.
    for (i, &m) in rolling.leaf_mask.iter().enumerate() {
        assert_eq!(m == 255, (rolling.depth_m[i] - z as f32).abs() < 1e-3, "pixel {i}");
    }
}

#[test]
fn a_bounce_moves_a_leaf_by_f_dy_over_z_and_a_pitch_by_f_tan_theta() {
    let c = SimConfig::preset("june").unwrap();
    let k = c.camera.intrinsics().unwrap();
    let mut r = Renderer::new(k, c.camera.height_m);
    let mut f = Frame::default();
    let mut at = |scene: &Scene, pose: Pose| {
        let band = Band {
            rows: 0..k.height_px,
            cols: 0..k.width_px,
            pose,
        };
        r.render_bands(scene, &[band], &mut f);
        f.clone()
    };
    for &z in &[1.2, 1.5, 3.0] {
        let mut scene = Scene::empty(&c).unwrap();
        scene.add_leaf(
            [0.0, c.camera.height_m + 0.04, z],
            0.08,
            -std::f64::consts::FRAC_PI_2,
            true,
        );
        let still = centroid_y(&at(&scene, Pose::at(0.0)));
        for dy in [0.01, -0.02] {
            let moved = at(
                &scene,
                Pose {
                    bounce_m: dy,
                    ..Pose::at(0.0)
                },
            );
            // The camera rises by dy: the scene moves down the image by f·dy/z.
            let shift = centroid_y(&moved) - still;
            let expected = k.focal_px * dy / z;
            assert!(
                (shift - expected).abs() < 0.2,
                "z {z} dy {dy}: {shift:.3} px, expected {expected:.3}"
            );
        }
        for deg in [0.5f64, -1.5] {
            let theta = deg.to_radians();
            let pitched = at(
                &scene,
                Pose {
                    pitch_rad: theta,
                    ..Pose::at(0.0)
                },
            );
            // Optical axis tilted up by θ: the scene near the axis moves down by ≈ f·tan θ.
            let shift = centroid_y(&pitched) - still;
            let expected = k.focal_px * theta.tan();
            assert!(
                (shift - expected).abs() < 0.3 + 0.02 * expected.abs(),
                "z {z} pitch {deg}°: {shift:.3} px, f·tan θ = {expected:.3}"
            );
            for (i, &m) in pitched.leaf_mask.iter().enumerate() {
                if m == 255 {
                    // Depth along the tilted optical axis of a point on the plane z.
                    assert!(pitched.depth_m[i] > z as f32 * 0.99 && pitched.depth_m[i] < z as f32 * 1.03);
                }
            }
        }
    }
}

#[test]
fn vibration_and_rolling_shutter_keep_the_mask_the_pixels_whose_depth_is_a_near_leaf() {
    let mut c = small("june");
    c.motion = MotionProfile::Constant { speed_mps: 3.0 };
    c.camera.shutter = Shutter::Rolling;
    c.vibration.bounce_m = 0.02;
    c.vibration.pitch_deg = 1.0;
    let mut scene = Scene::empty(&c).unwrap();
    for i in 0..120 {
        let near = i % 2 == 0;
        let (a, b) = ((i * 37 % 101) as f64 / 101.0, (i * 53 % 89) as f64 / 89.0);
        let z = if near { 1.4 + 0.2 * a } else { 3.9 + 0.2 * b };
        scene.add_leaf([a * 3.0 - 1.5, 0.6 + b * 1.3, z], 0.06 + 0.04 * b, a * 6.0, near);
    }
    let f = render_at(&c, &scene, &at_speed(0.4, 0.0, 3.0), 1.4);
    let mut leaves = 0;
    for (i, &m) in f.leaf_mask.iter().enumerate() {
        // Depth along a pitched axis of a point at world z: within a few % of z.
        let d = f.depth_m[i];
        assert_eq!(m == 255, (1.35..=1.66).contains(&d), "pixel {i}: mask {m}, depth {d}");
        leaves += (m == 255) as usize;
    }
    assert!(leaves > 1000, "{leaves}");
}

#[test]
fn vibration_is_recorded_in_poses_csv_and_meta() {
    let mut c = small("june");
    c.vibration.bounce_m = 0.01;
    c.vibration.pitch_deg = 0.5;
    let dir = tempfile::tempdir().unwrap();
    let s = write_recording(&c, dir.path(), &mut |_, _| {}).unwrap();
    let meta: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(dir.path().join("meta.json")).unwrap()).unwrap();
    let v = &meta["vibration"];
    assert_eq!(v["file"], "poses.csv");
    let path = CameraPath::new(&c);
    assert_eq!(v["bounce_phase_rad"].as_f64(), Some(path.bounce_phase_rad));
    let (head, rows) = csv_rows(&dir.path().join("poses.csv"));
    assert_eq!(head, "t_s,x_m,y_m,pitch_deg");
    assert_eq!(rows.len(), s.frames);
    for r in &rows {
        // y(t) = height + A·sin(2π f t + φ), as meta.json describes it.
        let y = c.camera.height_m
            + 0.01 * (std::f64::consts::TAU * v["bounce_hz"].as_f64().unwrap() * r[0] + path.bounce_phase_rad).sin();
        assert!((r[2] - y).abs() < 2e-6, "{r:?} y {y}");
        assert!(r[3].abs() <= 0.5 + 1e-6);
    }
    assert!(rows.iter().any(|r| (r[2] - c.camera.height_m).abs() > 1e-3));
    // Off: no file, null in meta.
    let dir = tempfile::tempdir().unwrap();
    write_recording(&small("june"), dir.path(), &mut |_, _| {}).unwrap();
    assert!(!dir.path().join("poses.csv").exists());
    assert!(!dir.path().join("frames_gain.csv").exists());
}

fn read_rgb(path: &Path) -> Vec<u8> {
    image::open(path).unwrap().to_rgb8().into_raw()
}

#[test]
fn frame_brightness_follows_the_recorded_gain_and_off_is_gain_one() {
    let mut c = small("june");
    c.length_m = 1.0;
    assert!(
        (0..10).all(|i| frame_gain(&c.camera, c.seed, i, i as f64 / 15.0) == 1.0),
        "off: exactly 1"
    );
    let off = tempfile::tempdir().unwrap();
    write_recording(&c, off.path(), &mut |_, _| {}).unwrap();
    c.camera.gain_sigma = 0.08;
    c.camera.flicker_amplitude = 0.1;
    let on = tempfile::tempdir().unwrap();
    let s = write_recording(&c, on.path(), &mut |_, _| {}).unwrap();
    let (head, rows) = csv_rows(&on.path().join("frames_gain.csv"));
    assert_eq!(head, "t_s,gain");
    assert_eq!(rows.len(), s.frames);
    let gains: Vec<f64> = rows.iter().map(|r| r[1]).collect();
    let spread = gains.iter().cloned().fold(f64::MIN, f64::max) - gains.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread > 0.05, "gains vary: {gains:?}");
    for (i, g) in gains.iter().enumerate() {
        let name = format!("{i:05}.png");
        let (a, b) = (
            read_rgb(&off.path().join("frames").join(&name)),
            read_rgb(&on.path().join("frames").join(&name)),
        );
        // Brightness ratio over the pixels the gain does not saturate.
        let (mut sa, mut sb) = (0.0, 0.0);
        for (&x, &y) in a.iter().zip(&b) {
            if (x as f64) * g < 250.0 && x > 10 {
                sa += x as f64;
                sb += y as f64;
            }
        }
        let ratio = sb / sa;
        assert!(
            (ratio - g).abs() < 0.005 * g,
            "frame {i}: brightness ratio {ratio:.4}, gain {g:.4}"
        );
        // Depth and mask are those of the scene.
        assert_eq!(
            fs::read(off.path().join("gt").join(&name)).unwrap(),
            fs::read(on.path().join("gt").join(&name)).unwrap()
        );
    }
    let meta: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(on.path().join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["camera"]["gain"]["file"], "frames_gain.csv");
}

#[test]
fn new_camera_parameters_are_validated_naming_key_and_range() {
    let check = |edit: &dyn Fn(&mut SimConfig), key: &str| {
        let mut c = SimConfig::preset("june").unwrap();
        edit(&mut c);
        let (name, msg) = param_name(c.validate().unwrap_err());
        assert_eq!(name, key, "{msg}");
        assert!(msg.contains("(expected ") && msg.contains(" ..= "), "{msg}");
    };
    check(
        &|c| {
            c.camera.shutter = Shutter::Rolling;
            c.camera.readout_s = 0.5;
        },
        "camera.readout_s",
    );
    check(&|c| c.camera.gain_sigma = -0.1, "camera.gain_sigma");
    check(&|c| c.camera.flicker_amplitude = 1.5, "camera.flicker_amplitude");
    check(&|c| c.camera.flicker_hz = 0.0, "camera.flicker_hz");
    check(&|c| c.vibration.bounce_m = 0.5, "vibration.bounce_m");
    check(&|c| c.vibration.bounce_hz = -1.0, "vibration.bounce_hz");
    check(&|c| c.vibration.pitch_deg = f64::NAN, "vibration.pitch_deg");
    check(&|c| c.vibration.pitch_hz = 0.0, "vibration.pitch_hz");
    // A global shutter ignores the readout time.
    let mut c = SimConfig::preset("june").unwrap();
    c.camera.readout_s = 0.5;
    c.validate().unwrap();
}

#[test]
fn the_truth_in_memory_is_the_recordings_gt_wall_and_its_meta_reads_back() {
    let mut c = small("june");
    c.length_m = 2.0;
    let dir = tempfile::tempdir().unwrap();
    write_recording(&c, dir.path(), &mut |_, _| {}).unwrap();
    let rec = sflm_sim::Recording::open(dir.path()).unwrap();
    // The writer's pass covers the same wall as truth_wall's few-step copy of it.
    let from_file = rec.gt_wall().unwrap();
    let (in_memory, depth) = sflm_sim::truth_walls(&c).unwrap();
    assert_eq!(in_memory, from_file);
    assert!(in_memory.leaf_count() > 0);
    // The depth map too (gt_depth_wall.png); at canopy depth it holds every leaf, and more.
    assert_eq!(rec.gt_depth_wall().unwrap().as_ref(), Some(&depth));
    let band = rec.meta().scene.canopy_min_m..=rec.meta().scene.canopy_max_m;
    let at_canopy = depth.in_band(*band.start(), *band.end()).unwrap();
    assert!(
        (in_memory.leaves().iter().zip(at_canopy.leaves())).all(|(&leaf, &seen)| seen || !leaf),
        "a leaf cell outside the canopy band"
    );
    assert!(at_canopy.leaf_count() > in_memory.leaf_count());
    let m = rec.meta();
    assert_eq!(
        (m.camera.width_px, m.camera.height_px, m.frames),
        (160, 120, rec.trajectory().len())
    );
    assert_eq!(m.camera.position_m, [0.0, c.camera.height_m, 0.0]);
    let t = rec.trajectory();
    let written = c
        .motion
        .trajectory(c.length_m, c.camera.fps, c.encoder.ticks_per_m, c.seed);
    assert_eq!(t.last().unwrap().encoder_ticks, written.last().unwrap().encoder_ticks);
}

/// `truth_wall` once wrote a three-frame recording and read `gt_wall.png` back (through the
/// JSON of `meta.json → truth`); the map in memory must be that map, cell for cell and to the
/// last bit of its geometry, or the scores `sflm run` prints would move.
#[test]
fn truth_wall_is_the_map_its_three_frame_recording_held() {
    for preset in sflm_sim::PRESETS {
        let mut c = SimConfig::preset(preset).unwrap();
        c.length_m = 20.0;
        c.motion = MotionProfile::Constant { speed_mps: 2.0 };
        let mut three = c.clone();
        three.camera.fps = 1.0;
        three.camera.exposure_s = three.camera.exposure_s.min(1.0);
        three.camera.readout_s = three.camera.readout_s.min(1.0);
        three.motion = MotionProfile::Constant { speed_mps: 10.0 };
        three.sensors.ir.enabled = false;
        three.sensors.lidar.enabled = false;
        three.sensors.rgbd.enabled = false;
        three.truth.enabled = true;
        let dir = tempfile::tempdir().unwrap();
        write_recording(&three, dir.path(), &mut |_, _| {}).unwrap();
        let read = sflm_sim::Recording::open(dir.path()).unwrap().gt_wall().unwrap();
        assert_eq!(sflm_sim::truth_wall(&c).unwrap(), read, "{preset}");
    }
}
