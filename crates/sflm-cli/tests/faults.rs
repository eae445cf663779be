//! `sflm run` under faults, as a hostile tester drives it: a valve board on a pseudo-terminal
//! pair (`socat`) decoded frame by frame, log outputs that break, signals, a full disk, a closed
//! standard output, inputs that stall or end early. Each test is named after what it guards;
//! `docs/TRACTOR.md` ("Faults and their fail-safes") points here.

mod common;

use std::fs;
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{Sflm, json, logged_masks, recording, run, summary, y4m_of, y4m_sizes};
use sflm_io::valves::{StreamDecoder, ValveFrame};
use tempfile::TempDir;

/// A valve board: the far end of a `socat` pseudo-terminal pair, every frame decoded (CRC
/// checked) and stamped with its time of arrival.
struct Board {
    socat: Child,
    /// The end `sflm` opens (`--output serial:PATH`).
    path: PathBuf,
    frames: Arc<Mutex<Vec<(Instant, ValveFrame)>>>,
}

impl Board {
    fn plug(dir: &Path, name: &str) -> Self {
        let path = dir.join(format!("{name}-sflm"));
        let far = dir.join(format!("{name}-board"));
        let _ = fs::remove_file(&path);
        let _ = fs::remove_file(&far);
        let socat = Command::new("socat")
            .arg(format!("pty,raw,echo=0,link={}", path.display()))
            .arg(format!("pty,raw,echo=0,link={}", far.display()))
            .stderr(Stdio::null())
            .spawn()
            .expect("socat runs (scripts/test installs it)");
        let start = Instant::now();
        while !(path.exists() && far.exists()) {
            assert!(start.elapsed() < Duration::from_secs(10), "socat made no pty");
            std::thread::sleep(Duration::from_millis(10));
        }
        let frames = Arc::new(Mutex::new(Vec::new()));
        let sink = frames.clone();
        let mut port = fs::File::open(&far).unwrap();
        std::thread::spawn(move || {
            let mut decoder = StreamDecoder::new();
            let mut buf = [0u8; 256];
            // Ends when the pair goes away (EIO).
            while let Ok(n) = port.read(&mut buf) {
                if n == 0 {
                    break;
                }
                let now = Instant::now();
                decoder.feed(&buf[..n], |f| sink.lock().unwrap().push((now, f)));
            }
        });
        Self { socat, path, frames }
    }

    fn uri(&self) -> String {
        format!("serial:{}", self.path.display())
    }

    fn frames(&self) -> Vec<(Instant, ValveFrame)> {
        self.frames.lock().unwrap().clone()
    }

    /// Waits until `n` frames have arrived.
    fn wait_for(&self, n: usize) {
        let start = Instant::now();
        while self.frames.lock().unwrap().len() < n {
            assert!(start.elapsed() < Duration::from_secs(60), "no valve frames");
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits until no frame has come for `quiet`.
    fn wait_quiet(&self, quiet: Duration) {
        let mut last = self.frames.lock().unwrap().len();
        loop {
            std::thread::sleep(quiet);
            let now = self.frames.lock().unwrap().len();
            if now == last {
                return;
            }
            last = now;
        }
    }

    fn unplug(&mut self) {
        let _ = self.socat.kill();
        let _ = self.socat.wait();
    }
}

impl Drop for Board {
    fn drop(&mut self) {
        self.unplug();
    }
}

fn sent_masks(frames: &[(Instant, ValveFrame)]) -> Vec<u64> {
    let mut masks: Vec<u64> = frames.iter().map(|(_, f)| f.mask_bits().unwrap()).collect();
    masks.dedup();
    masks
}

fn signal(child: &Child, name: &str) {
    let status = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

#[test]
fn a_failing_log_output_never_makes_the_valves_chatter() {
    let dir = TempDir::new().unwrap();
    let board = Board::plug(dir.path(), "board");
    let (csv, report) = (dir.path().join("n.csv"), dir.path().join("r"));
    // `--output terminal` on a standard output whose reader has gone (`| head -c1`).
    let mut child = Sflm::new("run -q --output terminal")
        .flag("--output", board.uri())
        .nozzles_out(&csv)
        .report(&report)
        .command()
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    // Ended, with an output failing at the end: the degraded exit code.
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    board.wait_quiet(Duration::from_millis(300));
    let frames = board.frames();
    // 10 s of stream: a heartbeat per 100 ms and the changes, not a frame per 2 ms tick.
    assert!((100..300).contains(&frames.len()), "{} frames", frames.len());
    // The valves got what the controller commanded, and the log says so.
    assert_eq!(sent_masks(&frames), logged_masks(&csv));
    let s = summary(&report);
    let outputs = s["outputs"].as_array().unwrap();
    assert_eq!(outputs[0]["name"], "terminal");
    assert_eq!(
        (outputs[0]["episodes"].as_u64(), outputs[0]["failing_at_end"].as_bool()),
        (Some(1), Some(true))
    );
    assert_eq!(outputs[1]["episodes"], 0);
    let events = fs::read_to_string(report.join("events.log")).unwrap();
    assert_eq!(events.matches("output terminal (log) failed").count(), 1, "{events}");
    assert!(!events.contains("works again"), "{events}");
    assert!(events.contains("the valves are not affected"), "{events}");
}

#[test]
fn every_exit_path_sends_the_valves_all_closed() {
    let dir = TempDir::new().unwrap();
    // The end of the input.
    {
        let board = Board::plug(dir.path(), "end");
        Sflm::new("run -q").flag("--output", board.uri()).ok();
        board.wait_quiet(Duration::from_millis(300));
        let frames = board.frames();
        assert!(
            frames.iter().any(|(_, f)| f.mask_bits() != Some(0)),
            "the pass opens nozzles"
        );
        assert_eq!(
            frames.last().unwrap().1.mask_bits(),
            Some(0),
            "the last frame closes every valve"
        );
    }
    // Every catchable stop signal: 128 + the signal, the report and the as-applied map written.
    for (name, code) in [("INT", 130), ("TERM", 143), ("HUP", 129), ("QUIT", 131)] {
        let board = Board::plug(dir.path(), name);
        let report = dir.path().join(format!("r-{name}"));
        let applied = dir.path().join(format!("applied-{name}.geojson"));
        let child = Sflm::new("run -q --realtime")
            .flag("--output", board.uri())
            .report(&report)
            .flag("--applied", &applied)
            .spawn();
        // Once the nozzles are open (the canopy starts a metre into the pass).
        let start = Instant::now();
        while !board.frames().iter().any(|(_, f)| f.mask_bits() != Some(0)) {
            assert!(start.elapsed() < Duration::from_secs(60), "SIG{name}: no nozzle opened");
            std::thread::sleep(Duration::from_millis(20));
        }
        signal(&child, name);
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "SIG{name}: {stderr}");
        assert!(stderr.contains(&format!("stopped by SIG{name}")), "{stderr}");
        board.wait_quiet(Duration::from_millis(300));
        assert_eq!(board.frames().last().unwrap().1.mask_bits(), Some(0), "SIG{name}");
        assert_eq!(summary(&report)["stopped_by"], format!("SIG{name}"));
        let map = json(&applied);
        assert!(!map["features"].as_array().unwrap().is_empty(), "SIG{name}: {map}");
    }
}

#[test]
fn after_sigkill_the_heartbeat_stops_so_a_board_closes_within_its_timeout() {
    let dir = TempDir::new().unwrap();
    let board = Board::plug(dir.path(), "kill");
    let mut child = Sflm::new("run -q --realtime")
        .flag("--output", board.uri())
        .command()
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    board.wait_for(30);
    std::thread::sleep(Duration::from_secs(1));
    let killed = Instant::now();
    child.kill().unwrap();
    child.wait().unwrap();
    board.wait_quiet(Duration::from_millis(500));
    let frames = board.frames();
    // While the loop lives, a board that closes after 3 silent heartbeats (300 ms) never does:
    // frames come at least every heartbeat (100 ms), whatever the states.
    let gaps: Vec<Duration> = frames.windows(2).map(|w| w[1].0 - w[0].0).collect();
    let late = gaps.iter().filter(|g| **g > Duration::from_millis(150)).count();
    assert!(late * 20 <= gaps.len(), "{late} of {} gaps over 150 ms", gaps.len());
    assert!(
        gaps.iter().all(|g| *g < Duration::from_millis(300)),
        "a gap of 300 ms: {gaps:?}"
    );
    // After the kill nothing more comes, so such a board closes its valves 300 ms later.
    assert!(frames.last().unwrap().0 <= killed + Duration::from_millis(50));
}

#[test]
fn a_speed_trajectory_shorter_than_the_footage_engages_the_no_speed_fail_safe() {
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "4");
    // The first half of the trajectory only.
    let text = fs::read_to_string(rec.join("trajectory.csv")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let half = dir.path().join("half.csv");
    fs::write(&half, lines[..lines.len() / 2].join("\n") + "\n").unwrap();
    let end_t: f64 = lines[lines.len() / 2 - 1].split(',').next().unwrap().parse().unwrap();
    let (csv, report) = (dir.path().join("n.csv"), dir.path().join("r"));
    let r = Sflm::new("run")
        .footage(&rec.join("frames"), focal, &band)
        .without("--speed")
        .flag("--speed-source", format!("csv:{}", half.display()))
        .nozzles_out(&csv)
        .report(&report)
        .ok();
    assert!(
        r.stderr
            .contains("fail-safe engaged: no usable speed (the trajectory ends at t ="),
        "{}",
        r.stderr
    );
    let rows: Vec<Vec<f64>> = fs::read_to_string(&csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    let after: Vec<_> = rows.iter().filter(|r| r[0] > end_t + 1e-3).collect();
    assert!(after.len() > 10, "{} rows after the end", after.len());
    assert!(
        after.iter().all(|r| r[4..].iter().all(|&s| s == 0.0)),
        "a nozzle open after the trajectory ended"
    );
    assert!(
        rows.iter().any(|r| r[4..].contains(&1.0)),
        "the pass opens nozzles before"
    );
    assert_eq!(summary(&report)["fail_safes"], 1);
}

#[test]
fn a_log_fifo_whose_reader_quits_leaves_the_valves_alone() {
    let dir = TempDir::new().unwrap();
    let board = Board::plug(dir.path(), "fifo");
    let fifo = dir.path().join("valves.csv");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    // A reader that takes a few rows and quits.
    let reader_path = fifo.clone();
    let reader = std::thread::spawn(move || {
        let mut f = fs::File::open(&reader_path).unwrap();
        let mut buf = [0u8; 64];
        let _ = f.read(&mut buf);
    });
    let (csv, report) = (dir.path().join("n.csv"), dir.path().join("r"));
    Sflm::new("run -q --realtime")
        .flag("--output", format!("csv:{}", fifo.display()))
        .flag("--output", board.uri())
        .nozzles_out(&csv)
        .report(&report)
        .fails(3);
    reader.join().unwrap();
    board.wait_quiet(Duration::from_millis(300));
    // The serial valves followed the controller to the end: the log output's failure closed
    // nothing.
    assert_eq!(sent_masks(&board.frames()), logged_masks(&csv));
    let s = summary(&report);
    let outputs = s["outputs"].as_array().unwrap();
    assert_eq!(outputs[0]["role"], "log");
    assert!(outputs[0]["episodes"].as_u64().unwrap() >= 1, "{s}");
    assert_eq!(outputs[1]["episodes"], 0);
    assert!(s["fail_safes_outputs"].as_u64().unwrap() >= 1);
    assert!(s["fail_safes"].as_u64().unwrap() >= 1, "counted where a user reads it");
}

#[test]
fn an_unplugged_board_is_reopened_when_it_comes_back_on_the_same_path() {
    let dir = TempDir::new().unwrap();
    let mut board = Board::plug(dir.path(), "usb");
    let (csv, report) = (dir.path().join("n.csv"), dir.path().join("r"));
    let child = Sflm::new("run -q --realtime")
        .flag("--output", board.uri())
        .nozzles_out(&csv)
        .report(&report)
        .spawn();
    board.wait_for(15);
    board.unplug();
    std::thread::sleep(Duration::from_millis(1500));
    // Plugged back: a new pseudo-terminal behind the same path.
    let back = Board::plug(dir.path(), "usb");
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    back.wait_quiet(Duration::from_millis(300));
    let frames = back.frames();
    assert!(frames.len() > 20, "the board back gets frames: {}", frames.len());
    assert_eq!(frames.last().unwrap().1.mask_bits(), Some(0));
    let events = fs::read_to_string(report.join("events.log")).unwrap();
    assert!(
        events.contains(&format!("output {} (valves) failed", board.uri())),
        "{events}"
    );
    assert!(events.contains("works again after"), "{events}");
    let s = summary(&report);
    assert_eq!(s["outputs"][0]["episodes"], 1);
    assert_eq!(s["outputs"][0]["failing_at_end"], false);
    // The output's episode; on the wall clock a tick may also pass the end of the simulated
    // trajectory before the reader says the file ended (the no-speed fail-safe, at the end).
    let frames_and_speed = s["fail_safes_frames_and_speed"].as_u64().unwrap();
    assert_eq!(s["fail_safes"].as_u64(), Some(1 + frames_and_speed), "{events}");
    assert_eq!(
        events.matches("fail-safe engaged").count() as u64,
        frames_and_speed,
        "{events}"
    );
    assert!(frames_and_speed <= 1 && events.matches("the trajectory ends").count() as u64 == frames_and_speed);
    // While it was gone, the log says every valve was closed (the board's own timeout).
    let closed_rows = fs::read_to_string(&csv)
        .unwrap()
        .lines()
        .skip(1)
        .filter(|l| l.split(',').skip(4).all(|v| v == "0"))
        .count();
    assert!(closed_rows > 15, "{closed_rows}");
}

#[test]
fn a_full_disk_under_the_nozzle_log_degrades_the_records_and_spraying_goes_on() {
    let dir = TempDir::new().unwrap();
    let board = Board::plug(dir.path(), "disk");
    let report = dir.path().join("r");
    let r = Sflm::new("run -q")
        .flag("--output", board.uri())
        .words("--nozzles-out /dev/full")
        .report(&report)
        .fails(3);
    assert!(r.stderr.contains("No space left on device"), "{}", r.stderr);
    let s = summary(&report);
    assert_eq!(s["frames"], 151, "the whole pass ran");
    assert!(s["records_lines_lost"].as_u64().unwrap() > 151, "{s}");
    board.wait_quiet(Duration::from_millis(300));
    let frames = board.frames();
    assert!(frames.len() > 100);
    assert_eq!(frames.last().unwrap().1.mask_bits(), Some(0));

    // Configured to stop: the run refuses to start on a disk already full.
    let r = run(&["run", "-q", "--nozzles-out", "/dev/full", "--record-failure", "stop"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains("safety.record_failure = stop"), "{}", r.stderr);
}

#[test]
fn a_closed_or_full_standard_output_does_not_lose_the_report() {
    let dir = TempDir::new().unwrap();
    for how in ["/dev/full", "closed pipe"] {
        let report = dir.path().join(how.replace('/', "_"));
        let mut command = Sflm::new("run").report(&report).command();
        let out = if how == "/dev/full" {
            command.stdout(fs::File::create("/dev/full").unwrap()).output().unwrap()
        } else {
            let mut child = command.stdout(Stdio::piped()).spawn().unwrap();
            drop(child.stdout.take());
            child.wait_with_output().unwrap()
        };
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{how}: {stderr}");
        assert_eq!(out.status.code(), Some(3), "{how}: {stderr}");
        assert!(
            stderr.contains("printing the summary on standard output"),
            "{how}: {stderr}"
        );
        assert_eq!(summary(&report)["frames"], 151, "{how}");
    }
}

#[test]
fn a_stop_signal_is_heard_while_the_run_waits_for_frames() {
    let dir = TempDir::new().unwrap();
    let report = dir.path().join("r");
    let mut child = Sflm::new("run -q --input - --focal-px 560 --speed 2 --canopy 1..2")
        .report(&report)
        .spawn_fed();
    // A header, then nothing: the pipe stays open.
    let mut stdin = child.stdin.take().unwrap();
    std::io::Write::write_all(&mut stdin, b"YUV4MPEG2 W640 H480 F15:1 C444\n").unwrap();
    std::thread::sleep(Duration::from_millis(700));
    let sent = Instant::now();
    signal(&child, "INT");
    let out = child.wait_with_output().unwrap();
    assert!(sent.elapsed() < Duration::from_secs(5), "{:?}", sent.elapsed());
    assert_eq!(out.status.code(), Some(130), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(summary(&report)["stopped_by"], "SIGINT");
    drop(stdin);
}

#[test]
fn a_stream_that_stalls_engages_the_fail_safe_until_frames_come_again() {
    use std::io::Write as _;
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "3");
    let bytes = y4m_of(&rec);
    let n = fs::read_dir(rec.join("frames")).unwrap().count();
    let (header, frame) = y4m_sizes(&bytes, n);
    let (csv, report) = (dir.path().join("n.csv"), dir.path().join("r"));
    let mut child = Sflm::new("run -q")
        .stream(focal, &band)
        .nozzles_out(&csv)
        .report(&report)
        .spawn_fed();
    let mut stdin = child.stdin.take().unwrap();
    let split = header + frame * (n / 2);
    stdin.write_all(&bytes[..split]).unwrap();
    stdin.flush().unwrap();
    // The camera stalls for 1.5 s (three frame timeouts), then goes on.
    std::thread::sleep(Duration::from_millis(1500));
    stdin.write_all(&bytes[split..]).unwrap();
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let events = fs::read_to_string(report.join("events.log")).unwrap();
    assert_eq!(events.matches("fail-safe engaged: no frame for").count(), 1, "{events}");
    assert!(events.contains("fail-safe released"), "{events}");
    let s = summary(&report);
    assert_eq!((s["stalls"].as_u64(), s["frames"].as_u64()), (Some(1), Some(n as u64)));
}

#[test]
fn a_hysteresis_that_would_keep_a_nozzle_open_is_refused() {
    let dir = TempDir::new().unwrap();
    let config = dir.path().join("sprayer.toml");
    fs::write(&config, "[decision]\nthreshold_pct = 2\nhysteresis_pct = 50\n").unwrap();
    let r = run(&["run", "--config", config.to_str().unwrap()]);
    assert_eq!(r.code, 2);
    assert!(
        r.stderr.contains("decision.hysteresis_pct = 50") && r.stderr.contains("never close"),
        "{}",
        r.stderr
    );
    // The flag's threshold against the file's hysteresis: refused the same way.
    fs::write(&config, "[decision]\nhysteresis_pct = 5\n").unwrap();
    let r = run(&["run", "--config", config.to_str().unwrap(), "--threshold", "3"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("never close"), "{}", r.stderr);
    // A low threshold with the default hysteresis (at most half the threshold) runs.
    let r = run(&["run", "-q", "--threshold", "3"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
}

#[test]
fn errors_name_frames_and_os_errors_once() {
    use std::io::Write as _;
    // A 1×1 camera: the message names the frame size and what the matcher needs.
    let mut child = Sflm::new("run --input - --focal-px 560 --speed 2 --canopy 1..2").spawn_fed();
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(b"YUV4MPEG2 W1 H1 F15:1 C444\nFRAME\n\0\0\0").unwrap();
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("the camera's frames are 1×1 px, too small for the matcher"),
        "{stderr}"
    );
    assert!(!stderr.contains("Some(") && !stderr.contains("None"), "{stderr}");
    // An output that cannot be opened: the OS error once.
    let r = run(&["run", "--output", "serial:/dev/sflm-no-such-port"]);
    assert_eq!(r.code, 1);
    let os = "No such file or directory";
    assert_eq!(r.stderr.matches(os).count(), 1, "{}", r.stderr);
}

#[test]
fn the_gps_timeout_is_a_flag_with_its_range() {
    let r = run(&["run", "--gps-timeout", "0.1"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("0.2 ..= 10"), "{}", r.stderr);
    let r = run(&["run", "--frame-timeout", "20"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("0.05 ..= 10"), "{}", r.stderr);
}

#[test]
fn a_jpeg_that_crashes_the_decoder_is_a_skipped_frame_and_closes_no_valve() {
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "2");
    let frames = rec.join("frames");
    // A file that made the JPEG decoder assert (found by fuzzing), in place of frame 5.
    let crash = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fuzz/regressions/image/crash-jpeg-zune-upsampler-avx2-assert-scratch-space");
    fs::remove_file(frames.join("00005.png")).unwrap();
    fs::copy(&crash, frames.join("00005.jpg")).unwrap();
    let board = Board::plug(dir.path(), "jpeg");
    let (csv, report) = (dir.path().join("n.csv"), dir.path().join("r"));
    let r = Sflm::new("run -q")
        .footage(&frames, focal, &band)
        .flag("--output", board.uri())
        .nozzles_out(&csv)
        .report(&report)
        .ok();
    assert!(r.stderr.contains("frame 5 skipped"), "{}", r.stderr);
    assert!(!r.stderr.contains("internal error"), "{}", r.stderr);
    assert_eq!(summary(&report)["frames_skipped"], 1);
    board.wait_quiet(Duration::from_millis(300));
    // No emergency close from the caught panic: the board got what the log says.
    assert_eq!(sent_masks(&board.frames()), logged_masks(&csv));
}
