//! Integration tests of `sflm simulate`: one function per case, named after what it guards.
//! No input may make the binary panic: every run goes through [`run`], which checks.

mod common;

use std::fs;
use std::path::{Path, PathBuf};

use common::run;
use tempfile::TempDir;

/// A small, fast recording's flags (160×120, 0.3 m).
fn small<'a>(out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "simulate", "--out", out, "--width", "160", "--height", "120", "--length", "0.3",
    ];
    v.extend_from_slice(extra);
    v
}

fn count(dir: &Path) -> usize {
    fs::read_dir(dir).map(|d| d.count()).unwrap_or(0)
}

fn example_scene() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/scene-june.toml")
}

/// Asserts a bad parameter fails cleanly: exit 1, one `error:` line naming the flag and a range.
fn assert_rejected(args: &[&str], flag: &str) {
    let dir = TempDir::new().unwrap();
    let out = dir.path().join("rec");
    let out = out.to_str().unwrap();
    let mut all = small(out, &[]);
    all.extend_from_slice(args);
    let r = run(&all);
    assert_eq!(r.code, 1, "{args:?}: {}", r.stderr);
    assert!(r.stderr.starts_with("error: "), "{}", r.stderr);
    assert!(r.stderr.contains(flag), "{args:?} should name {flag}: {}", r.stderr);
    assert!(
        r.stderr.contains("(expected ") && r.stderr.contains(" ..= "),
        "{args:?} should give the range: {}",
        r.stderr
    );
    assert!(!Path::new(out).join("frames").exists(), "nothing written on error");
}

#[test]
fn simulate_writes_the_recording_layout_and_a_summary_line() {
    let dir = TempDir::new().unwrap();
    let out = dir.path().join("rec");
    let r = run(&small(
        out.to_str().unwrap(),
        &["--preset", "june", "--speed", "1.5", "--fps", "15", "--seed", "4"],
    ));
    assert_eq!(r.code, 0, "{}", r.stderr);
    // 0.3 m at 1.5 m/s and 15 fps: frames at 0, 0.1, 0.2, 0.3 m.
    for d in ["frames", "gt", "depth"] {
        assert_eq!(count(&out.join(d)), 4, "{d}");
    }
    for f in [
        "meta.json",
        "trajectory.csv",
        "gps.nmea",
        "ir_barrier.csv",
        "lidar.csv",
        "rgbd/00003.png",
        "gt_wall.png",
        "gt_depth_wall.png",
        "gt_zones.csv",
        "frames/00003.png",
        "depth/00000.png",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let meta = common::json(&out.join("meta.json"));
    assert_eq!(meta["seed"], 4);
    assert_eq!(meta["camera"]["width"], 160);
    assert_eq!(meta["camera"]["fps"], 15.0);
    let last = r.stdout.lines().last().unwrap_or_default();
    assert!(last.starts_with("wrote 4 frames, 0.30 m"), "{last}");
    assert!(
        last.contains("leaf cover") && last.contains(out.to_str().unwrap()),
        "{last}"
    );
    // Not a terminal: no progress bar on stderr.
    assert!(r.stderr.is_empty(), "{}", r.stderr);
}

#[test]
fn flags_override_the_scene_file_which_overrides_the_preset() {
    let dir = TempDir::new().unwrap();
    let cfg = dir.path().join("scene.toml");
    fs::write(
        &cfg,
        "preset = \"may\"\nseed = 9\n[camera]\nfps = 30.0\nnoise_sigma = 2.0\n",
    )
    .unwrap();
    let out = dir.path().join("rec");
    let r = run(&small(
        out.to_str().unwrap(),
        &[
            "--config",
            cfg.to_str().unwrap(),
            "--fps",
            "10",
            "--portrait",
            "--speed-profile",
            "hand",
            "--blur",
        ],
    ));
    assert_eq!(r.code, 0, "{}", r.stderr);
    let meta = common::json(&out.join("meta.json"));
    assert_eq!(meta["preset"], "may");
    assert_eq!(meta["seed"], 9);
    assert_eq!(meta["camera"]["fps"], 10.0);
    assert_eq!(meta["camera"]["noise_sigma"], 2.0);
    assert_eq!(meta["camera"]["orientation"], "portrait");
    assert_eq!(meta["camera"]["width"], 120);
    assert_eq!(meta["camera"]["motion_blur"], true);
    assert_eq!(meta["config"]["motion"]["profile"], "hand-pushed");
    // The preset's own speed is kept as the hand cart's mean.
    assert_eq!(meta["config"]["motion"]["mean_mps"], 1.5);
}

#[test]
fn every_preset_and_speed_profile_writes_a_recording() {
    for preset in ["lab", "april", "may", "june"] {
        for profile in ["constant", "ramp", "stop-go", "hand"] {
            let dir = TempDir::new().unwrap();
            let out = dir.path().join("rec");
            let r = run(&small(
                out.to_str().unwrap(),
                &[
                    "--preset",
                    preset,
                    "--speed-profile",
                    profile,
                    "--speed",
                    "0.5",
                    "--width",
                    "64",
                    "--height",
                    "48",
                    "--fps",
                    "5",
                ],
            ));
            assert_eq!(r.code, 0, "{preset} {profile}: {}", r.stderr);
            assert!(count(&out.join("frames")) >= 2, "{preset} {profile}");
        }
    }
}

#[test]
fn the_example_scene_file_is_the_june_preset_and_runs() {
    let dir = TempDir::new().unwrap();
    let out = dir.path().join("rec");
    let scene = example_scene();
    let r = run(&small(out.to_str().unwrap(), &["--config", scene.to_str().unwrap()]));
    assert_eq!(r.code, 0, "{}", r.stderr);
    let meta = common::json(&out.join("meta.json"));
    assert_eq!(meta["preset"], "june");
}

#[test]
fn negative_speed_is_rejected_naming_the_flag() {
    assert_rejected(&["--speed", "-1"], "--speed");
    assert_rejected(&["--speed=-0.5", "--speed-profile", "ramp"], "--speed");
    assert_rejected(&["--speed", "-1", "--speed-profile", "hand"], "--speed");
}

#[test]
fn zero_fps_is_rejected_naming_the_flag() {
    assert_rejected(&["--fps", "0"], "--fps");
}

#[test]
fn a_length_too_short_for_one_frame_is_rejected_naming_the_flag() {
    assert_rejected(&["--length", "0.01"], "--length");
    assert_rejected(&["--length", "-3"], "--length");
}

#[test]
fn a_camera_that_sees_no_wall_is_rejected_naming_the_flag() {
    assert_rejected(&["--camera-height", "4.5"], "--camera-height");
    assert_rejected(&["--hfov-deg", "0"], "--hfov-deg");
    assert_rejected(&["--noise", "-2"], "--noise");
}

#[test]
fn gps_flags_reach_the_recording_and_a_bad_rate_is_rejected() {
    let dir = TempDir::new().unwrap();
    let out = dir.path().join("rec");
    let r = run(&small(
        out.to_str().unwrap(),
        &[
            "--gps-rate",
            "2",
            "--gps-latency",
            "0",
            "--gps-noise",
            "0",
            "--heading",
            "90",
            "--origin-lat=-33.5",
        ],
    ));
    assert_eq!(r.code, 0, "{}", r.stderr);
    let nmea = fs::read_to_string(out.join("gps.nmea")).unwrap();
    // 0.2 s of travel at 2 Hz: one fix, RMC + VTG, in the southern hemisphere, heading east.
    assert_eq!(nmea.lines().count(), 2, "{nmea}");
    assert!(nmea.starts_with("$GPRMC,100000.00,A,3330.00000,S,"), "{nmea}");
    assert!(nmea.contains(",90.0,T,"), "{nmea}");
    assert_rejected(&["--gps-rate", "20"], "--gps-rate");
    assert_rejected(&["--gps-latency", "-1"], "--gps-latency");
}

#[test]
fn a_bad_value_from_the_scene_file_names_its_key() {
    let dir = TempDir::new().unwrap();
    let cfg = dir.path().join("scene.toml");
    fs::write(&cfg, "[camera]\nfps = 0.0\n").unwrap();
    let out = dir.path().join("rec");
    let r = run(&small(out.to_str().unwrap(), &["--config", cfg.to_str().unwrap()]));
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("camera.fps"), "{}", r.stderr);
    fs::write(&cfg, "[camera]\nfsp = 3\n").unwrap();
    let r = run(&small(out.to_str().unwrap(), &["--config", cfg.to_str().unwrap()]));
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("fsp"), "unknown key named: {}", r.stderr);
    let r = run(&small(out.to_str().unwrap(), &["--config", "/nonexistent/scene.toml"]));
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("cannot read"), "{}", r.stderr);
}

#[test]
fn usage_errors_exit_2() {
    let r = run(&["simulate", "--out", "/tmp/x", "--preset", "july"]);
    assert_eq!(r.code, 2);
    let r = run(&["simulate", "--out", "/tmp/x", "--focal-px", "400", "--hfov-deg", "60"]);
    assert_eq!(r.code, 2);
    let r = run(&["simulate", "--preset", "june"]);
    assert_eq!(r.code, 2, "--out is required");
}

#[test]
fn sensor_flags_reach_the_recording_and_no_sensors_leaves_them_out() {
    let dir = TempDir::new().unwrap();
    let out = dir.path().join("rec");
    let r = run(&small(out.to_str().unwrap(), &["--ir-receivers", "6", "--zones", "4"]));
    assert_eq!(r.code, 0, "{}", r.stderr);
    let ir = fs::read_to_string(out.join("ir_barrier.csv")).unwrap();
    assert!(ir.starts_with("t_s,x_m,r1,r2,r3,r4,r5,r6\n"), "{ir}");
    let zones = fs::read_to_string(out.join("gt_zones.csv")).unwrap();
    assert!(zones.starts_with("x_m,z1,z2,z3,z4\n"));
    let out2 = dir.path().join("bare");
    let r = run(&small(out2.to_str().unwrap(), &["--no-sensors"]));
    assert_eq!(r.code, 0, "{}", r.stderr);
    for f in ["ir_barrier.csv", "lidar.csv", "rgbd"] {
        assert!(!out2.join(f).exists(), "{f}");
    }
    assert_rejected(&["--ir-rate", "0"], "--ir-rate");
    assert_rejected(&["--rgbd-baseline", "-0.05"], "--rgbd-baseline");
}

#[test]
fn shutter_vibration_and_flicker_flags_reach_the_recording() {
    let dir = TempDir::new().unwrap();
    let out = dir.path().join("rec");
    let r = run(&small(
        out.to_str().unwrap(),
        &[
            "--rolling-shutter",
            "0.03",
            "--bounce",
            "0.01@2.5",
            "--pitch",
            "0.5@1.5",
            "--gain-jitter",
            "0.05",
            "--flicker",
            "0.1@100",
        ],
    ));
    assert_eq!(r.code, 0, "{}", r.stderr);
    let meta = common::json(&out.join("meta.json"));
    assert_eq!(meta["camera"]["shutter"], "rolling");
    assert_eq!(meta["camera"]["readout_s"], 0.03);
    assert_eq!(meta["camera"]["readout_axis"], "rows");
    assert_eq!(meta["camera"]["gain"]["flicker_hz"], 100.0);
    assert_eq!(meta["config"]["camera"]["gain_sigma"], 0.05);
    assert_eq!(meta["vibration"]["bounce_m"], 0.01);
    assert_eq!(meta["vibration"]["pitch_hz"], 1.5);
    assert!(out.join("poses.csv").is_file() && out.join("frames_gain.csv").is_file());
    // Off by default: no extra files, a global shutter.
    let plain = dir.path().join("plain");
    let r = run(&small(plain.to_str().unwrap(), &[]));
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(!plain.join("poses.csv").exists() && !plain.join("frames_gain.csv").exists());
    let meta = common::json(&plain.join("meta.json"));
    assert_eq!(meta["camera"]["shutter"], "global");
    assert!(meta["vibration"].is_null());
}

#[test]
fn bad_shutter_vibration_and_flicker_values_are_rejected_naming_the_flag() {
    // Readout longer than the 1/15 s frame interval.
    assert_rejected(&["--rolling-shutter", "0.1"], "--rolling-shutter");
    assert_rejected(&["--rolling-shutter", "-0.01"], "--rolling-shutter");
    assert_rejected(&["--bounce", "0.5@2"], "--bounce");
    assert_rejected(&["--bounce", "0.01@0"], "--bounce");
    assert_rejected(&["--pitch=-1@2"], "--pitch");
    assert_rejected(&["--gain-jitter", "-0.1"], "--gain-jitter");
    assert_rejected(&["--flicker", "2@100"], "--flicker");
    // Not AMPLITUDE@HZ: a usage error.
    let r = run(&["simulate", "--out", "/tmp/x", "--bounce", "0.01"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("AMPLITUDE@HZ"), "{}", r.stderr);
}
