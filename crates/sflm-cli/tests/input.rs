//! Integration tests of bad input through the `sflm` binary: inputs that must not report a
//! success they did not have, files that must not hang it, and the one table of exit codes
//! (`docs/TRACTOR.md`, "Exit codes"). One function per case, named after what it guards.

mod common;

use std::fs;
use std::time::{Duration, Instant};

use common::{Sflm, recording, run};
use tempfile::TempDir;

#[test]
fn config_refusal_exits_2() {
    let dir = TempDir::new().unwrap();
    let config = dir.path().join("sprayer.toml");
    fs::write(&config, "[decision]\nthreshold_pct = 120\n").unwrap();
    let config = config.to_str().unwrap();
    let images = dir.path().join("images");
    fs::create_dir(&images).unwrap();
    image::RgbImage::new(64, 48).save(images.join("0.png")).unwrap();
    let images = images.to_str().unwrap();
    // Every command refuses by the same code: `sflm run`'s config file and flags together,
    // `sflm simulate`'s scene file, `sflm eval spray`'s flags together, SFLM_CPU.
    for (args, want) in [
        (&["run", "--config", config][..], "invalid decision.threshold_pct = 120"),
        (
            &[
                "run", "--input", images, "--speed", "2", "--canopy", "1..2", "--fps", "15",
            ],
            "focal length",
        ),
        (
            &["simulate", "--out", "x", "--config", "/nonexistent/scene.toml"],
            "cannot read the scene file",
        ),
        (
            &["eval", "spray", "--length", "4", "--lead-in", "3"],
            "invalid --lead-in 3",
        ),
    ] {
        let r = run(args);
        assert_eq!(r.code, 2, "sflm {args:?}: {}", r.stderr);
        assert!(r.stderr.contains(want), "sflm {args:?}: {want:?} not in {}", r.stderr);
    }
    // An error once running is 1: an input that cannot be opened.
    let r = run(&["run", "--input", "/nonexistent/recording"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
}

#[test]
fn config_file_read_is_bounded() {
    let dir = TempDir::new().unwrap();
    // A file of 2 MiB of comments: refused, naming the file and the bound.
    let big = dir.path().join("big.toml");
    fs::write(&big, "# a comment line of a config that never ends\n".repeat(48 << 10)).unwrap();
    let big = big.to_str().unwrap();
    for args in [
        &["run", "--config", "/dev/zero"][..],
        &["run", "--config", big],
        &["simulate", "--out", "x", "--config", "/dev/zero"],
    ] {
        let t0 = Instant::now();
        let r = run(args);
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "{args:?} took {:?}",
            t0.elapsed()
        );
        assert_eq!(r.code, 2, "{args:?}: {}", r.stderr);
        let file = args.last().unwrap();
        assert!(
            r.stderr.contains(file) && r.stderr.contains("larger than 1048576 bytes (1 MiB)"),
            "{args:?}: {}",
            r.stderr
        );
    }
}

#[test]
fn y4m_header_with_absurd_frame_rate_is_refused() {
    for rate in ["F1:99999999", "F4294967295:1"] {
        let header = format!("YUV4MPEG2 W64 H48 {rate} C444\nFRAME\n");
        let mut bytes = header.into_bytes();
        bytes.extend(std::iter::repeat_n(128u8, 64 * 48 * 3));
        let r = Sflm::new("run -q --input - --focal-px 60 --speed 2 --canopy 1..2")
            .stdin(bytes)
            .output();
        assert_eq!(r.code, 1, "{rate}: {}", r.stderr);
        assert!(
            r.stderr.contains(rate) && r.stderr.contains("0.001 ..= 100000 fps"),
            "{rate}: {}",
            r.stderr
        );
        assert!(!r.stderr.contains("frame 1"), "refused at the header: {}", r.stderr);
    }
}

#[test]
fn first_image_of_another_size_does_not_set_the_frame_size() {
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "3");
    let frames = rec.join("frames");
    // A thumbnail sorted first ("0" before "00000"): the camera's frames are still the frames.
    image::RgbImage::new(320, 240).save(frames.join("0.png")).unwrap();
    let report = dir.path().join("report");
    let r = Sflm::new("run").footage(&frames, focal, &band).report(&report).output();
    assert_eq!(r.code, 0, "{}", r.stderr);
    let summary = common::summary(&report);
    assert_eq!(summary["frames_skipped"], 1, "{summary}");
    assert!(r.stderr.contains("320×240"), "the odd frame is named: {}", r.stderr);
    assert!(summary["frames_matched"].as_u64().unwrap() > 10, "{summary}");
}

#[test]
fn a_recording_whose_meta_json_disagrees_with_its_frames_is_refused() {
    let dir = TempDir::new().unwrap();
    let (rec, _, _) = recording(dir.path(), "3");
    let path = rec.join("meta.json");
    let mut meta = common::json(&path);
    let width = meta["camera"]["width"].as_u64().unwrap();
    meta["camera"]["width"] = 320.into();
    fs::write(&path, meta.to_string()).unwrap();
    let r = run(&["run", "-q", "--input", rec.to_str().unwrap()]);
    assert_ne!(r.code, 0, "{}", r.stderr);
    let height = meta["camera"]["height"].as_u64().unwrap();
    for want in [
        "meta.json".to_string(),
        "camera.width says".into(),
        format!("320x{height}"),
        format!("{width}x{height}"),
    ] {
        assert!(r.stderr.contains(&want), "{want:?} not in {}", r.stderr);
    }
}

#[test]
fn the_documented_nozzle_range_runs_with_the_shipped_geometry() {
    // `--nozzles 1 ..= 64` (flags.rs) on the simulated pass (`--fps` up to 1000: the unit test
    // `input::tests::the_simulated_pass_opens_at_every_documented_frame_rate`, 2000 frames are
    // a minute here).
    for args in [
        &["run", "-q", "--nozzles", "16"][..],
        &["run", "-q", "--nozzles", "64"],
        &["run", "-q", "--nozzles", "1"],
    ] {
        let r = run(args);
        assert_eq!(r.code, 0, "sflm {args:?}: {}", r.stderr);
    }
    let r = run(&["eval", "spray", "--length", "4", "--nozzles", "64"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
}
