//! Golden files of what the valves are sent: the nozzle logs of the default pass, of an April
//! and a June recording, and the plan and scores of a stop-and-go `sflm eval spray`. A change
//! that moves a valve edge by one frame fails here; one that means to regenerates them with
//! `REGENERATE=1 cargo test --release -p sflm-cli --test golden` and says why in its commit.
//! A missing golden file fails (it is never silently recreated).

mod common;

use std::fs;
use std::path::{Path, PathBuf};

use common::Sflm;
use tempfile::TempDir;

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

/// Compares `produced` (a file `sflm` wrote) with the golden file `name`, or replaces the
/// golden file when `REGENERATE=1`.
fn check(produced: &Path, name: &str) {
    let golden = golden_dir().join(name);
    let got = fs::read(produced).unwrap_or_else(|e| panic!("{} was not written: {e}", produced.display()));
    if std::env::var_os("REGENERATE").is_some_and(|v| v == "1") {
        fs::create_dir_all(golden_dir()).expect("tests/golden created");
        fs::write(&golden, &got).expect("golden file written");
        return;
    }
    let fix = "if the change is meant, regenerate with `REGENERATE=1 cargo test --release -p sflm-cli --test golden` and say why";
    let want = fs::read(&golden).unwrap_or_else(|e| panic!("{} is missing ({e}); {fix}", golden.display()));
    if got != want {
        let got = String::from_utf8_lossy(&got);
        let want = String::from_utf8_lossy(&want);
        let first = got
            .lines()
            .zip(want.lines())
            .position(|(g, w)| g != w)
            .unwrap_or_else(|| got.lines().count().min(want.lines().count()));
        panic!(
            "{} differs from {} (first at line {}: got {:?}, want {:?}; {} against {} lines); {fix}",
            produced.display(),
            golden.display(),
            first + 1,
            got.lines().nth(first),
            want.lines().nth(first),
            got.lines().count(),
            want.lines().count()
        );
    }
}

#[test]
fn default_pass_nozzle_log_is_unchanged() {
    let dir = TempDir::new().unwrap();
    Sflm::new("run --nozzles-out nozzles.csv").in_dir(dir.path()).ok();
    check(&dir.path().join("nozzles.csv"), "default_nozzles.csv");
}

/// Records a pass with `sflm simulate ARGS`, runs the controller on it and checks its log.
fn recording_log_is_unchanged(simulate: &[&str], name: &str) {
    let dir = TempDir::new().unwrap();
    let sim = simulate.iter().fold(Sflm::new("simulate --out rec"), |s, a| s.arg(a));
    sim.in_dir(dir.path()).ok();
    Sflm::new("run --input rec --nozzles-out nozzles.csv")
        .in_dir(dir.path())
        .ok();
    check(&dir.path().join("nozzles.csv"), name);
}

#[test]
fn april_recording_nozzle_log_is_unchanged() {
    recording_log_is_unchanged(
        &["--preset", "april", "--length", "8", "--seed", "3"],
        "april_nozzles.csv",
    );
}

#[test]
fn june_recording_at_3_mps_nozzle_log_is_unchanged() {
    recording_log_is_unchanged(
        &["--preset", "june", "--length", "8", "--seed", "4", "--speed", "3"],
        "june_nozzles.csv",
    );
}

#[test]
fn stop_and_go_spray_plan_is_unchanged() {
    let dir = TempDir::new().unwrap();
    Sflm::new("eval spray --speed-profile stopgo:2,1.5,2,1 --length 12 --out spray")
        .in_dir(dir.path())
        .ok();
    check(&dir.path().join("spray/spray.csv"), "stopgo_spray.csv");
    check(&dir.path().join("spray/spray.json"), "stopgo_spray.json");
}
