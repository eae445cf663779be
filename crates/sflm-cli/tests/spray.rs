//! Integration tests of `sflm eval spray`: one function per case, named after what it guards.
//! No input may make the binary panic: every run goes through [`run`], which checks.

mod common;

use std::fs;

use common::run;
use tempfile::TempDir;

/// Runs `sflm eval spray ARGS --out DIR`, expects success, returns stdout and `spray.json`.
fn spray(args: &[&str]) -> (String, serde_json::Value) {
    let dir = TempDir::new().unwrap();
    let out = dir.path().join("out");
    let mut all = vec!["eval", "spray"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--out", out.to_str().unwrap()]);
    let r = run(&all);
    assert_eq!(r.code, 0, "sflm {all:?} failed:\n{}", r.stderr);
    let json = common::json(&out.join("spray.json"));
    let csv = fs::read_to_string(out.join("spray.csv")).unwrap();
    assert!(csv.starts_with(sflm_eval::spray::CSV_HEADER), "{csv}");
    assert!(csv.contains("\ndepth_oracle,all,"), "{csv}");
    (r.stdout, json)
}

/// The overall figure `key` (`missed`, `wasted`, `saving`) of controller `who`.
fn overall(json: &serde_json::Value, who: &str, key: &str) -> f64 {
    json[who]["overall"][key]
        .as_f64()
        .unwrap_or_else(|| panic!("{who}.overall.{key} in {json}"))
}

#[test]
fn default_run_prints_one_row_per_nozzle_the_boom_and_the_targets() {
    let r = run(&["eval", "spray", "--length", "8"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rows = r.stdout.lines().filter(|l| l.contains(" | ")).count();
    // Header, ten nozzles, the boom.
    assert_eq!(rows, 12, "{}", r.stdout);
    for want in [
        "sflm eval spray: june seed 1, --speed-profile const:2",
        "target missed canopy <= 2 %",
        "target saving within 5 points of the oracle",
        "valve edges against the controller's plan",
        "the paper expected an overall saving of 29 % (June)",
        "| depth oracle missed %  wasted %  saving %",
        "of its depth map and timing (against the depth oracle's ",
    ] {
        assert!(r.stdout.contains(want), "{want:?} not in\n{}", r.stdout);
    }
}

#[test]
fn every_speed_profile_runs_on_a_short_pass_and_writes_its_metrics() {
    for profile in ["const:1.5", "trapezoid:2,1", "stopgo:2,1.5,1,0.5", "hand:1"] {
        let (stdout, json) = spray(&[
            "--preset",
            "april",
            "--length",
            "5",
            "--nozzles",
            "4",
            "--speed-profile",
            profile,
        ]);
        assert!(stdout.contains(&format!("--speed-profile {profile}")), "{stdout}");
        assert_eq!(json["speed_profile"], profile);
        assert_eq!(json["sflm"]["nozzles"].as_array().map(Vec::len), Some(4));
        for who in ["sflm", "sflm_planned", "oracle", "footprint_oracle", "depth_oracle"] {
            for key in ["missed", "wasted", "saving"] {
                let v = overall(&json, who, key);
                assert!((0.0..=1.0).contains(&v), "{profile}: {who}.{key} = {v}");
            }
        }
        // The depth oracle sees every leaf and some wood at canopy depth: it sprays at least
        // as long as the oracle, whose leaf area it is scored on.
        assert!(
            overall(&json, "depth_oracle", "saving") <= overall(&json, "oracle", "saving") + 1e-9,
            "{profile}"
        );
        assert_eq!(
            json["depth_oracle"]["overall"]["leaf_m2"],
            json["oracle"]["overall"]["leaf_m2"]
        );
        assert_eq!(json["schedules"]["depth_oracle"].as_array().map(Vec::len), Some(4));
        // The oracle sprays what it plans.
        assert_eq!(json["oracle_alignment"]["max_m"].as_f64(), Some(0.0), "{profile}");
        assert!(
            json["alignment"]["edges"].as_u64().unwrap() > 0,
            "{profile}: {}",
            json["alignment"]
        );
    }
}

#[test]
fn bad_flags_are_usage_errors_naming_the_flag_and_the_range() {
    let cases: &[(&[&str], &str)] = &[
        (&["--speed-profile", "const:0"], "0.1 ..= 10"),
        (&["--speed-profile", "const:-1"], "--speed-profile"),
        (
            &["--speed-profile", "stopgo:2,1"],
            "stopgo:V,ACCEL,GO_S,STOP_S: 4 values",
        ),
        (&["--speed-profile", "stopgo:2,0,3,2"], "0.05 ..= 10"),
        (&["--speed-profile", "warp:3"], "expected const:V"),
        (&["--speed-profile", "2"], "expected const:V"),
        (&["--length", "1"], "2 ..= 1000"),
        (&["--fps", "0"], "1 ..= 120"),
        (&["--threshold", "120"], "0 ..= 100"),
        (&["--nozzles", "0"], "1 ..= 64"),
        (&["--preset", "moon"], "--preset"),
    ];
    for (args, want) in cases {
        let mut all = vec!["eval", "spray"];
        all.extend_from_slice(args);
        let r = run(&all);
        assert_eq!(r.code, 2, "sflm {all:?}: {}", r.stderr);
        assert!(r.stderr.contains(want), "sflm {all:?}: {want:?} not in {}", r.stderr);
        assert!(r.stdout.is_empty(), "{}", r.stdout);
    }
    let r = run(&["eval", "spray", "--length", "4", "--lead-in", "3"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(
        r.stderr.contains("invalid --lead-in 3 (expected 0 ..= 2 m"),
        "{}",
        r.stderr
    );
    // Table 1's flags belong to plain `sflm eval`.
    let r = run(&["eval", "--preset", "lab", "spray"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
}

/// The largest distance covered between two frames of a pass at `top_mps` and `fps`, metres:
/// the delay line commands a valve at the first frame past the command point, so each edge
/// lands up to one frame of travel late.
fn one_frame_of_travel_m(top_mps: f64, fps: f64) -> f64 {
    top_mps / fps
}

/// Latency compensation at the commanding frame's speed under 1.5 m/s² over 50 ms, and the
/// stop rule's closing, add a few millimetres to the frame quantisation.
const COMPENSATION_M: f64 = 0.003;

/// The pass both stop-and-go tests drive: April, 12 m, at 2 m/s and 1.5 m/s², going 1 s and
/// stopping 1 s in turn.
const STOP_AND_GO: &[&str] = &[
    "--preset",
    "april",
    "--length",
    "12",
    "--speed-profile",
    "stopgo:2,1.5,1,1",
];

#[test]
fn stop_and_go_keeps_every_valve_edge_within_one_frame_of_travel_of_the_plan() {
    let (_, json) = spray(STOP_AND_GO);
    let a = &json["alignment"];
    let max_m = a["max_m"].as_f64().unwrap();
    assert!(a["edges"].as_u64().unwrap() >= 5, "{a}");
    assert_eq!(a["unmatched"], 0, "{a}");
    let bound = one_frame_of_travel_m(2.0, 15.0) + COMPENSATION_M;
    assert!(max_m <= bound, "max {max_m} m > {bound} m: {a}");
    // Never early by more than the compensation: the valves follow the plan, they do not lead it.
    assert!(a["mean_signed_m"].as_f64().unwrap() > -COMPENSATION_M, "{a}");
}

/// The target: the delay line aligned within 1 cm at the nozzle through stop-and-go.
/// The valves are commanded at the loop's ticks between frames (2 ms: 4 mm of travel at 2 m/s),
/// not only at frames (13 cm apart at 2 m/s and 15 fps).
#[test]
fn stop_and_go_keeps_every_valve_edge_within_1cm_of_the_plan() {
    let (_, json) = spray(STOP_AND_GO);
    let max_m = json["alignment"]["max_m"].as_f64().unwrap();
    assert!(
        max_m <= 0.01,
        "max {:.2} cm > 1 cm: {}",
        100.0 * max_m,
        json["alignment"]
    );
}
