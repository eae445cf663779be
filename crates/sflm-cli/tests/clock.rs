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
    eprintln!("{name}: {} frames, gaps median {median:?}, longest {longest:?}", frames.len());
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
