//! The loop keeps its own clock: nothing outside it — an input that pauses, a terminal that
//! stops (XOFF), a pipe nobody reads, a writer that stalls, a signal before the first frame or
//! twice during the shutdown — can freeze the valve commands or skip the closing state. Each
//! test drives `sflm run` as a tractor would and reads the valve board's frames with their
//! arrival times; `docs/TRACTOR.md` ("Faults and their fail-safes") gives the measured bounds.

mod common;

use std::fs;
use std::io::Write as _;
use std::process::ChildStdin;
use std::time::{Duration, Instant};

use common::board::{PtyBoard, UdpBoard, longest_gap};
use common::{Sflm, recording, summary, y4m_of, y4m_sizes};
use tempfile::TempDir;

/// The heartbeat period of a link by default, and the lateness a valve frame may have on top.
const HEARTBEAT: Duration = Duration::from_millis(100);
const LATE: Duration = Duration::from_millis(5);

/// A recording as a Y4M stream: the bytes, the header's length, a frame's length, the frame
/// count, the camera's focal length and canopy band.
struct Stream {
    bytes: Vec<u8>,
    header: usize,
    frame: usize,
    n: usize,
    focal: f64,
    band: String,
}

fn stream(dir: &std::path::Path, length_m: &str) -> Stream {
    let (rec, focal, band) = recording(dir, length_m);
    let bytes = y4m_of(&rec);
    let n = fs::read_dir(rec.join("frames")).unwrap().count();
    let (header, frame) = y4m_sizes(&bytes, n);
    Stream {
        bytes,
        header,
        frame,
        n,
        focal,
        band,
    }
}

impl Stream {
    /// Writes the stream as a 15 fps camera does, with a pause of `pause` before frame `at`.
    fn feed(&self, stdin: &mut ChildStdin, at: usize, pause: Duration) {
        stdin.write_all(&self.bytes[..self.header]).unwrap();
        let start = Instant::now();
        for k in 0..self.n {
            let mut due = start + Duration::from_secs_f64(k as f64 / 15.0);
            if k >= at {
                due += pause;
            }
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
            let from = self.header + k * self.frame;
            stdin.write_all(&self.bytes[from..from + self.frame]).unwrap();
            stdin.flush().unwrap();
        }
    }
}

/// The gaps between the board's frames: every one below one heartbeat and a half (a board's
/// timeout is three), the median within a heartbeat and 5 ms. A heartbeat due while the loop
/// processes a frame goes out when it is done (the frame's latency, a few milliseconds, more
/// on the shared two-core test machine), and the next one a heartbeat after its due time: one
/// longer gap and a shorter one. The loop that waited for the frames gave gaps of 216–576 ms.
fn assert_keeps_its_period(name: &str, frames: &[(Instant, sflm_io::valves::ValveFrame)]) {
    let (longest, mask) = longest_gap(frames);
    let mut gaps: Vec<Duration> = frames.windows(2).map(|w| w[1].0 - w[0].0).collect();
    gaps.sort();
    let median = gaps[(gaps.len() - 1) / 2];
    eprintln!(
        "{name}: {} frames, gaps median {median:?}, longest {longest:?}",
        frames.len()
    );
    assert!(
        median <= HEARTBEAT + LATE && longest < HEARTBEAT * 3 / 2,
        "{name}: gaps median {median:?}, longest {longest:?} without a valve frame (mask {mask:#b} before it)"
    );
}

#[test]
fn valve_frames_keep_their_period_while_live_input_pauses() {
    let dir = TempDir::new().unwrap();
    let s = stream(dir.path(), "3");
    let (pty, udp) = (PtyBoard::plug(dir.path(), "board"), UdpBoard::bind());
    let report = dir.path().join("r");
    let mut child = Sflm::new("run -q")
        .stream(s.focal, &s.band)
        .flag("--output", pty.uri())
        .flag("--output", udp.uri())
        .report(&report)
        .spawn_fed();
    let mut stdin = child.stdin.take().unwrap();
    // A 300 ms pause, under the 0.5 s frame timeout: no fail-safe, the ticks go on.
    s.feed(&mut stdin, s.n / 2, Duration::from_millis(300));
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    std::thread::sleep(Duration::from_millis(200));
    for (name, frames) in [("pty", pty.frames()), ("udp", udp.frames())] {
        assert!(frames.len() > 20, "{name}: {} frames", frames.len());
        assert_keeps_its_period(name, &frames);
    }
    assert_eq!(summary(&report)["stalls"], 0);
}

/// Sends `signal` (`INT`, `TERM`) to `child`.
fn signal(child: &std::process::Child, name: &str) {
    let status = std::process::Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

/// The nozzle log's last row's states.
fn last_row_states(csv: &std::path::Path) -> Vec<String> {
    let text = fs::read_to_string(csv).unwrap();
    let last = text.lines().last().unwrap().to_string();
    last.split(',').skip(4).map(str::to_owned).collect()
}

#[test]
fn xoff_on_stderr_does_not_delay_valve_frames() {
    let dir = TempDir::new().unwrap();
    // The cab's terminal: a pseudo-terminal with flow control (IXON) as standard error; the
    // far end is where the operator's Ctrl-S and Ctrl-Q come from.
    let (tty, far) = (dir.path().join("tty"), dir.path().join("keys"));
    let mut socat = std::process::Command::new("socat")
        .arg(format!("pty,echo=0,ixon=1,link={}", tty.display()))
        .arg(format!("pty,raw,echo=0,link={}", far.display()))
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("socat runs");
    let start = Instant::now();
    while !(tty.exists() && far.exists()) {
        assert!(start.elapsed() < Duration::from_secs(10), "socat made no pty");
        std::thread::sleep(Duration::from_millis(10));
    }
    let board = UdpBoard::bind();
    let report = dir.path().join("r");
    let stderr = fs::OpenOptions::new().write(true).open(&tty).unwrap();
    let child = Sflm::new("run --realtime")
        .flag("--output", board.uri())
        .report(&report)
        .command()
        .stderr(stderr)
        .spawn()
        .unwrap();
    let mut keys = fs::OpenOptions::new().write(true).open(&far).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    keys.write_all(b"\x13").unwrap(); // Ctrl-S: the terminal stops
    std::thread::sleep(Duration::from_millis(3000));
    keys.write_all(b"\x11").unwrap(); // Ctrl-Q
    let out = child.wait_with_output().unwrap();
    let _ = socat.kill();
    let _ = socat.wait();
    assert_eq!(out.status.code(), Some(0));
    let frames = board.frames();
    assert!(frames.len() > 80, "{} frames", frames.len());
    assert_keeps_its_period("udp behind a stopped terminal", &frames);
    assert_eq!(summary(&report)["stopped_by"], "the end of the input");
}

#[test]
fn an_unread_pipe_on_standard_output_does_not_delay_valve_frames() {
    let dir = TempDir::new().unwrap();
    let fifo = dir.path().join("out");
    assert!(
        std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    // A reader that never reads, and the pipe already full: sflm's first write would block.
    // O_NONBLOCK (Linux): opening the read end does not wait for a writer.
    let reader = std::os::unix::fs::OpenOptionsExt::custom_flags(fs::OpenOptions::new().read(true), 0o4000)
        .open(&fifo)
        .unwrap();
    let mut filler = fs::OpenOptions::new().write(true).open(&fifo).unwrap();
    filler.write_all(&vec![b'x'; 65536]).unwrap();
    let board = UdpBoard::bind();
    let report = dir.path().join("r");
    let stdout = fs::OpenOptions::new().write(true).open(&fifo).unwrap();
    let started = Instant::now();
    let child = Sflm::new("run --realtime --output terminal")
        .flag("--output", board.uri())
        .report(&report)
        .command()
        .stdout(stdout)
        .spawn()
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    // The table could not be printed and the terminal output was blocked: degraded, named.
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("output terminal was still blocked at the end"),
        "{stderr}"
    );
    assert!(started.elapsed() < Duration::from_secs(20), "{:?}", started.elapsed());
    let frames = board.frames();
    assert!(frames.len() > 80, "{} frames", frames.len());
    assert_keeps_its_period("udp beside an unread pipe", &frames);
    let s = summary(&report);
    assert_eq!(s["frames"], 151);
    drop(reader);
}

#[test]
fn sigint_before_the_y4m_header_closes_valves_and_reports() {
    let dir = TempDir::new().unwrap();
    let board = UdpBoard::bind();
    let (csv, report) = (dir.path().join("n.csv"), dir.path().join("r"));
    // `sleep 1000 | sflm run --input - …`: standard input open, no header ever.
    let mut child = Sflm::new("run -q --input - --focal-px 560 --speed 2 --canopy 1..2")
        .flag("--output", board.uri())
        .nozzles_out(&csv)
        .report(&report)
        .spawn_fed();
    let stdin = child.stdin.take().unwrap();
    std::thread::sleep(Duration::from_millis(700));
    let sent = Instant::now();
    signal(&child, "INT");
    let out = child.wait_with_output().unwrap();
    assert!(sent.elapsed() < Duration::from_secs(5), "{:?}", sent.elapsed());
    assert_eq!(out.status.code(), Some(130), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&report);
    assert_eq!(
        (s["stopped_by"].as_str(), s["frames"].as_u64()),
        (Some("SIGINT"), Some(0))
    );
    std::thread::sleep(Duration::from_millis(100));
    let frames = board.frames();
    assert_eq!(
        frames.last().map(|(_, f)| f.mask_bits()),
        Some(Some(0)),
        "the board got all-closed"
    );
    assert!(last_row_states(&csv).iter().all(|v| v == "0"));
    drop(stdin);
}

#[test]
fn a_second_sigterm_during_the_shutdown_keeps_the_closing_rows_and_the_report() {
    let dir = TempDir::new().unwrap();
    let board = UdpBoard::bind();
    let (csv, report) = (dir.path().join("n.csv"), dir.path().join("r"));
    let child = Sflm::new("run -q --realtime")
        .flag("--output", board.uri())
        .nozzles_out(&csv)
        .report(&report)
        .spawn();
    // Into the pass, with nozzles open.
    let start = Instant::now();
    while !board
        .frames()
        .iter()
        .any(|(_, f)| f.mask_bits().is_some_and(|m| m != 0))
    {
        assert!(start.elapsed() < Duration::from_secs(20), "no nozzle opened");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    signal(&child, "TERM");
    std::thread::sleep(Duration::from_millis(3));
    signal(&child, "TERM");
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(143), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        last_row_states(&csv).iter().all(|v| v == "0"),
        "the nozzle log ends all closed"
    );
    assert_eq!(summary(&report)["stopped_by"], "SIGTERM");
    let frames = board.frames();
    assert_eq!(frames.last().unwrap().1.mask_bits(), Some(0));
}

#[test]
fn a_run_in_which_no_frame_is_usable_is_an_error_not_a_saving() {
    let dir = TempDir::new().unwrap();
    // Every frame black: each one skipped as unusable, the fail-safe drives the whole pass.
    let rate = sflm_io::FrameRate::new(15, 1).unwrap();
    let mut w = sflm_io::Y4mWriter::new(Vec::new(), "black".into(), 640, 480, rate, sflm_io::Colorspace::C444).unwrap();
    let black = vec![0u8; 640 * 480 * 3];
    for _ in 0..30 {
        w.write_frame(&black).unwrap();
    }
    let y4m = dir.path().join("black.y4m");
    fs::write(&y4m, w.finish().unwrap()).unwrap();
    let report = dir.path().join("r");
    let r = Sflm::new("run --focal-px 560 --speed 2 --canopy 1..2")
        .flag("--input", &y4m)
        .report(&report)
        .output();
    assert_ne!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains("only 0 of 30 frames were usable"), "{}", r.stderr);
    assert!(
        r.stdout.contains("no saving: only 0 of 30 frames were usable"),
        "{}",
        r.stdout
    );
    assert!(!r.stdout.contains("overall saving"), "{}", r.stdout);
    let s = summary(&report);
    assert!(s["unusable"].as_str().is_some_and(|u| u.contains("0 of 30")), "{s}");
}
