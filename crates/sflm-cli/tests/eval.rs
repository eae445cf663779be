//! Integration tests of `sflm eval`: one function per case, named after what it guards.

mod common;

use std::fs;

use common::run;
use tempfile::TempDir;

#[test]
fn eval_writes_the_table_maps_and_plot() {
    let tmp = TempDir::new().unwrap();
    let out = tmp.path().join("out");
    let out_s = out.to_str().unwrap();
    let r = run(&["eval", "--preset", "lab", "--speeds", "2,3", "--out", out_s]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("| system | speed (m/s) |"), "{}", r.stdout);
    assert!(r.stdout.contains("paper-style ground truth"), "{}", r.stdout);
    let csv = fs::read_to_string(out.join("table.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("system,speed_mps,vertical_res,horizontal_res_per_m,tp,fp,tn,fn,tpr,fpr,acc,protocol")
    );
    let systems: Vec<&str> = lines.map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(systems, ["ir", "lidar", "rgbd", "sflm", "ir", "lidar", "rgbd", "sflm"]);
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 12, "{line}");
        for rate in &f[8..11] {
            let v: f64 = rate.parse().unwrap();
            assert!((0.0..=1.0).contains(&v), "{line}");
        }
        assert_eq!(f[11], "paper", "the paper's protocol by default: {line}");
    }
    assert!(r.stdout.contains("\nProtocol paper: "), "{}", r.stdout);
    let md = fs::read_to_string(out.join("table.md")).unwrap();
    assert!(md.starts_with("| system | speed (m/s) |"), "{md}");
    for system in ["ir", "lidar", "rgbd", "sflm", "paper_truth"] {
        for speed in ["2", "3"] {
            let p = out.join("maps").join(format!("{system}_{speed}mps.png"));
            assert!(image::open(&p).is_ok(), "{} missing", p.display());
        }
    }
    assert!(image::open(out.join("accuracy_vs_speed.png")).is_ok());
    assert!(out.join("recordings/lab-3mps-seed1/meta.json").is_file());
}

#[test]
fn bad_speeds_are_refused_with_a_clear_error() {
    for (speeds, want) in [
        ("-1", "invalid speed -1"),
        ("0", "invalid speed 0"),
        ("0.1,abc", "invalid speed \"abc\""),
        ("11", "invalid speed 11"),
    ] {
        let r = run(&["eval", "--speeds", speeds]);
        assert_eq!(r.code, 2, "--speeds {speeds}: {}", r.stderr);
        assert!(r.stderr.contains(want), "--speeds {speeds}: {}", r.stderr);
    }
}

#[test]
fn reuse_needs_an_output_directory() {
    let r = run(&["eval", "--reuse"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("--out"), "{}", r.stderr);
}
