//! What every integration test of the `sflm` binary shares: running it and checking that no
//! input made it panic.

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
