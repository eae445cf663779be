//! Integration tests of `sflm run`: one function per case, named after what it guards.
//! No input may make the binary panic: every run goes through [`run`], which checks.

mod common;

use std::fs;

use common::run;
use tempfile::TempDir;

#[test]
fn default_run_prints_savings_and_exits_0() {
    let r = run(&["run"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("simulated june pass"), "{}", r.stdout);
    assert!(
        r.stdout.contains("overall saving against continuous spraying:"),
        "{}",
        r.stdout
    );
    // One line per nozzle, 10 by default.
    let rows = r
        .stdout
        .lines()
        .filter(|l| l.trim_end().ends_with('%') && l.contains(" % "))
        .count();
    assert_eq!(rows, 10, "{}", r.stdout);
    // Standard error is not a terminal here: no live line.
    assert!(!r.stderr.contains("frame "), "{}", r.stderr);
}

#[test]
fn nozzle_log_has_the_contract_header_and_one_row_per_frame() {
    let dir = TempDir::new().unwrap();
    let csv = dir.path().join("nozzles.csv");
    let report = dir.path().join("report");
    let r = run(&[
        "run",
        "--nozzles",
        "4",
        "--threshold",
        "20",
        "--green-mask",
        "--nozzles-out",
        csv.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let text = fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t_s,frame,odometer_m,speed_mps,n1,n2,n3,n4"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let summary: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(report.join("summary.json")).unwrap()).unwrap();
    assert_eq!(rows.len() as u64, summary["frames"].as_u64().unwrap());
    // 20 m at 2 m/s and 15 fps: 151 frames, frame numbers in order, states 0 or 1.
    assert_eq!(rows.len(), 151);
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row.len(), 8);
        assert_eq!(row[1], k.to_string());
        assert!(row[4..].iter().all(|s| *s == "0" || *s == "1"), "{row:?}");
    }
    assert_eq!(summary["per_nozzle"].as_array().unwrap().len(), 4);
    let overall = summary["overall"]["saving_by_distance"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&overall));
}

#[test]
fn a_recording_plays_with_its_trajectory() {
    let dir = TempDir::new().unwrap();
    let rec = dir.path().join("rec");
    let r = run(&[
        "simulate",
        "--out",
        rec.to_str().unwrap(),
        "--length",
        "2",
        "--speed",
        "1.5",
        "--no-sensors",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let csv = dir.path().join("n.csv");
    let r = run(&[
        "run",
        "--input",
        rec.to_str().unwrap(),
        "--nozzles-out",
        csv.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("recording"), "{}", r.stdout);
    let text = fs::read_to_string(&csv).unwrap();
    let frames = fs::read_dir(rec.join("frames")).unwrap().count();
    assert_eq!(text.lines().count(), frames + 1);
}

/// Asserts a bad flag fails cleanly, naming the flag and the valid range.
fn assert_rejected(args: &[&str], flag: &str, range: &str) {
    let mut all = vec!["run"];
    all.extend_from_slice(args);
    let r = run(&all);
    assert_ne!(r.code, 0, "sflm {all:?} was accepted");
    assert!(r.stderr.contains(flag), "sflm {all:?}: {}", r.stderr);
    assert!(r.stderr.contains(range), "sflm {all:?}: {}", r.stderr);
}

#[test]
fn bad_flags_name_the_flag_and_range() {
    assert_rejected(&["--threshold", "150"], "--threshold", "0 ..= 100");
    assert_rejected(&["--nozzles", "0"], "--nozzles", "1 ..= 64");
    assert_rejected(&["--nozzles", "100"], "--nozzles", "1 ..= 64");
    assert_rejected(&["--canopy", "2..1"], "--canopy", "0 < MIN < MAX <= 100");
    assert_rejected(&["--canopy", "near"], "--canopy", "MIN..MAX");
    assert_rejected(&["--speed", "-1"], "--speed", "0 ..= 10");
    assert_rejected(&["--speed", "0"], "--speed", "> 0 and <= 10");
    let r = run(&["run", "--input", "/nonexistent/recording"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.starts_with("error: opening the recording"), "{}", r.stderr);
}
