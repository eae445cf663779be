//! Integration tests of the simulator: one binary, each test named after what it guards.

use std::fs;
use std::path::Path;

use sflm_core::Direction;
use sflm_sim::{Frame, MotionProfile, Renderer, Scene, SimConfig, SimError, image_direction, write_recording};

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
        3 * s.frames + 2,
        "frames, gt, depth, meta.json, trajectory.csv"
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
        SimError::Parameter { name, .. } => (name, text),
        other => panic!("expected a parameter error, got {other}"),
    }
}

#[test]
fn bad_parameters_name_the_parameter_and_its_range() {
    let mut c = SimConfig::preset("june").unwrap();
    c.motion = MotionProfile::Constant { speed_mps: -1.0 };
    let (name, text) = param_name(c.validate().unwrap_err());
    assert_eq!(name, "motion.speed_mps");
    assert_eq!(text, "invalid motion.speed_mps -1 (expected >= 0.001, <= 50)");

    let mut c = SimConfig::preset("june").unwrap();
    c.camera.fps = 0.0;
    assert_eq!(param_name(c.validate().unwrap_err()).0, "camera.fps");

    // Looking over the top of the wall.
    let mut c = SimConfig::preset("june").unwrap();
    c.camera.height_m = 4.0;
    let (name, text) = param_name(c.validate().unwrap_err());
    assert_eq!(name, "camera.height_m");
    assert!(text.contains("expected >= ") && text.contains("<= 2.88"), "{text}");

    // 1.5 m/s at 15 fps covers 0.1 m between frames.
    let mut c = SimConfig::preset("june").unwrap();
    c.length_m = 0.05;
    let (name, text) = param_name(c.validate().unwrap_err());
    assert_eq!(name, "length_m");
    assert!(text.contains("expected >= 0.1"), "{text}");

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
