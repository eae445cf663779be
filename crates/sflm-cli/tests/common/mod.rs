//! What every integration test of the `sflm` binary shares: running it and checking that no
//! input made it panic ([`run_in`], [`run`]), building up a command line ([`Sflm`]: the flags
//! that play a recording as footage or as a stream, written once), reading what a run wrote
//! ([`json`], [`summary`]), and the recordings to play ([`recording`], [`y4m_of`]).

use std::ffi::OsStr;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use assert_cmd::cargo::cargo_bin_cmd;

#[allow(dead_code)] // not every test binary drives a board
pub mod board;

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
    let mut cmd = cargo_bin_cmd!("sflm");
    cmd.current_dir(dir).args(args);
    finish(cmd, args, None)
}

/// Runs `cmd` (standard input `stdin`, if any) to its end and checks it did not panic.
fn finish(mut cmd: assert_cmd::Command, args: &[&str], stdin: Option<Vec<u8>>) -> Run {
    if let Some(bytes) = stdin {
        cmd.write_stdin(bytes);
    }
    let out = cmd.output().expect("sflm runs");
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

/// A command line of `sflm`, built up a flag at a time, then run to its end ([`Sflm::ok`],
/// [`Sflm::fails`], [`Sflm::output`]: each checks it did not panic) or spawned
/// ([`Sflm::command`]). Paths go in as they are (`flag("--report", &dir)`); literal words as
/// one string, split at white space (`words("run -q --nozzles 4")`: no literal here has any).
#[allow(dead_code)] // not every test binary uses every method
#[derive(Debug, Clone)]
pub struct Sflm {
    dir: PathBuf,
    args: Vec<String>,
    stdin: Option<Vec<u8>>,
}

#[allow(dead_code)] // not every test binary uses every method
impl Sflm {
    /// `sflm WORDS`, e.g. `Sflm::new("run")`, run in the current directory (the crate's).
    pub fn new(words: &str) -> Self {
        Self {
            dir: PathBuf::from("."),
            args: Vec::new(),
            stdin: None,
        }
        .words(words)
    }

    /// Runs it in `dir` instead.
    pub fn in_dir(mut self, dir: &Path) -> Self {
        self.dir = dir.to_owned();
        self
    }

    /// Adds the literal words, split at white space.
    pub fn words(mut self, words: &str) -> Self {
        self.args.extend(words.split_whitespace().map(str::to_owned));
        self
    }

    /// Adds one argument (a path, a formatted value) as it is.
    pub fn arg(mut self, arg: impl AsRef<OsStr>) -> Self {
        let arg = arg.as_ref();
        self.args
            .push(arg.to_str().expect("test arguments are UTF-8").to_owned());
        self
    }

    /// Adds `NAME VALUE`.
    pub fn flag(self, name: &str, value: impl AsRef<OsStr>) -> Self {
        self.arg(name).arg(value)
    }

    /// Adds `--report DIR`.
    pub fn report(self, dir: &Path) -> Self {
        self.flag("--report", dir)
    }

    /// Adds `--nozzles-out CSV`.
    pub fn nozzles_out(self, csv: &Path) -> Self {
        self.flag("--nozzles-out", csv)
    }

    /// Adds the camera and the pass of [`recording`]: `--focal-px FOCAL --speed 1.5 --canopy
    /// BAND`.
    pub fn camera(self, focal_px: f64, band: &str) -> Self {
        self.flag("--focal-px", focal_px.to_string())
            .words("--speed 1.5")
            .flag("--canopy", band)
    }

    /// Adds the flags that play a directory of frames of [`recording`] as footage from a camera:
    /// `--input FRAMES --fps 15` and [`Sflm::camera`].
    pub fn footage(self, frames: &Path, focal_px: f64, band: &str) -> Self {
        self.flag("--input", frames).words("--fps 15").camera(focal_px, band)
    }

    /// Adds the flags that play a Y4M stream of [`recording`] from standard input: `--input -`
    /// and [`Sflm::camera`].
    pub fn stream(self, focal_px: f64, band: &str) -> Self {
        self.words("--input -").camera(focal_px, band)
    }

    /// Feeds `bytes` to standard input ([`Sflm::output`] and what calls it).
    pub fn stdin(mut self, bytes: Vec<u8>) -> Self {
        self.stdin = Some(bytes);
        self
    }

    /// The same command line without `flag` and the value after it.
    pub fn without(&self, flag: &str) -> Self {
        let mut fewer = self.clone();
        let i = fewer
            .args
            .iter()
            .position(|a| a == flag)
            .unwrap_or_else(|| panic!("{flag} in {:?}", self.args));
        fewer.args.drain(i..i + 2);
        fewer
    }

    /// The arguments so far.
    pub fn args(&self) -> Vec<&str> {
        self.args.iter().map(String::as_str).collect()
    }

    /// Runs it to its end and checks it did not panic.
    pub fn output(self) -> Run {
        let args = self.args();
        let mut cmd = cargo_bin_cmd!("sflm");
        cmd.current_dir(&self.dir).args(&args);
        finish(cmd, &args, self.stdin.clone())
    }

    /// Runs it, expects success, returns the run.
    pub fn ok(self) -> Run {
        let args = self.args.clone();
        let r = self.output();
        assert_eq!(r.code, 0, "sflm {args:?} failed:\n{}", r.stderr);
        r
    }

    /// Runs it, expects exit code `code`, returns the run.
    pub fn fails(self, code: i32) -> Run {
        let args = self.args.clone();
        let r = self.output();
        assert_eq!(
            r.code, code,
            "sflm {args:?}: expected exit {code}, stderr:\n{}",
            r.stderr
        );
        r
    }

    /// The command, to spawn and drive while it runs: standard output dropped, standard error
    /// piped (set either again to change it). Standard input from [`Sflm::stdin`] is not fed.
    pub fn command(&self) -> Command {
        let mut cmd = Command::new(assert_cmd::cargo::cargo_bin!("sflm"));
        cmd.current_dir(&self.dir)
            .args(&self.args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        cmd
    }

    /// Spawns [`Sflm::command`].
    pub fn spawn(&self) -> std::process::Child {
        self.command().spawn().expect("sflm starts")
    }

    /// Spawns [`Sflm::command`] with standard input a pipe, for the test to write a stream to.
    pub fn spawn_fed(&self) -> std::process::Child {
        self.command().stdin(Stdio::piped()).spawn().expect("sflm starts")
    }
}

/// A JSON file a run wrote.
#[allow(dead_code)] // not every test binary needs it
pub fn json(path: &Path) -> serde_json::Value {
    let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("{} written: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{} is JSON: {e}", path.display()))
}

/// The `summary.json` of a run's `--report DIR`.
#[allow(dead_code)] // not every test binary needs it
pub fn summary(report: &Path) -> serde_json::Value {
    json(&report.join("summary.json"))
}

/// The nozzle log's states as masks, nozzle 1 in bit 0, repeats removed.
#[allow(dead_code)] // not every test binary needs it
pub fn logged_masks(csv: &Path) -> Vec<u64> {
    let mut masks: Vec<u64> = fs::read_to_string(csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .skip(4)
                .enumerate()
                .map(|(i, v)| u64::from(v == "1") << i)
                .sum()
        })
        .collect();
    masks.dedup();
    masks
}

/// A short recording (`sflm simulate`), and its camera's focal length and canopy band.
#[allow(dead_code)] // not every test binary needs it
pub fn recording(dir: &Path, length_m: &str) -> (PathBuf, f64, String) {
    let rec = dir.join("rec");
    Sflm::new("simulate")
        .flag("--out", &rec)
        .flag("--length", length_m)
        .words("--speed 1.5 --no-sensors")
        .ok();
    let meta = json(&rec.join("meta.json"));
    let focal = meta["camera"]["focal_px"].as_f64().unwrap();
    let band = format!(
        "{}..{}",
        meta["scene"]["canopy_min_m"].as_f64().unwrap(),
        meta["scene"]["canopy_max_m"].as_f64().unwrap()
    );
    (rec, focal, band)
}

/// The lengths of the header and of each of the `frames` frames of a Y4M stream, bytes.
#[allow(dead_code)] // not every test binary needs it
pub fn y4m_sizes(y4m: &[u8], frames: usize) -> (usize, usize) {
    let header = y4m.iter().position(|&b| b == b'\n').expect("a Y4M header line") + 1;
    (header, (y4m.len() - header) / frames)
}

/// The recording's frames as one Y4M stream (4:4:4).
#[allow(dead_code)] // not every test binary needs it
pub fn y4m_of(rec: &Path) -> Vec<u8> {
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
