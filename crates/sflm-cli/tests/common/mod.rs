//! What every integration test of the `sflm` binary shares: running it and checking that no
//! input made it panic.

use std::fs;
use std::path::Path;

use assert_cmd::cargo::cargo_bin_cmd;

/// What a run of `sflm` gave.
#[derive(Debug)]
pub struct Run {
    /// Exit code.
    pub code: i32,
    /// Standard output.
    #[allow(dead_code)] // not every test binary reads it
    pub stdout: String,
    /// Standard error.
    pub stderr: String,
}

/// Runs `sflm ARGS` in `dir` and checks it did not panic, whatever it was given.
pub fn run_in(dir: &Path, args: &[&str]) -> Run {
    let out = cargo_bin_cmd!("sflm")
        .current_dir(dir)
        .args(args)
        .output()
        .expect("sflm runs");
    let run = Run {
        code: out.status.code().expect("sflm exits with a code, not a signal"),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    };
    assert!(
        !run.stderr.contains("panicked"),
        "sflm {args:?} panicked:\n{}",
        run.stderr
    );
    run
}

/// Runs `sflm ARGS` in the current directory and checks it did not panic.
#[allow(dead_code)] // not every test binary needs it
pub fn run(args: &[&str]) -> Run {
    run_in(Path::new("."), args)
}

/// A short recording (`sflm simulate`), and its camera's focal length and canopy band.
#[allow(dead_code)] // not every test binary needs it
pub fn recording(dir: &std::path::Path, length_m: &str) -> (std::path::PathBuf, f64, String) {
    let rec = dir.join("rec");
    let r = run(&[
        "simulate",
        "--out",
        rec.to_str().unwrap(),
        "--length",
        length_m,
        "--speed",
        "1.5",
        "--no-sensors",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let meta: serde_json::Value = serde_json::from_str(&fs::read_to_string(rec.join("meta.json")).unwrap()).unwrap();
    let focal = meta["camera"]["focal_px"].as_f64().unwrap();
    let band = format!(
        "{}..{}",
        meta["scene"]["canopy_min_m"].as_f64().unwrap(),
        meta["scene"]["canopy_max_m"].as_f64().unwrap()
    );
    (rec, focal, band)
}

/// The recording's frames as one Y4M stream (4:4:4).
#[allow(dead_code)] // not every test binary needs it
pub fn y4m_of(rec: &std::path::Path) -> Vec<u8> {
    let mut paths: Vec<_> = fs::read_dir(rec.join("frames"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    paths.sort();
    let first = image::open(&paths[0]).unwrap().to_rgb8();
    let rate = sflm_io::FrameRate::new(15, 1).unwrap();
    let mut w = sflm_io::Y4mWriter::new(
        Vec::new(),
        "test".into(),
        first.width() as usize,
        first.height() as usize,
        rate,
        sflm_io::Colorspace::C444,
    )
    .unwrap();
    for p in &paths {
        w.write_frame(image::open(p).unwrap().to_rgb8().as_raw()).unwrap();
    }
    w.finish().unwrap()
}
