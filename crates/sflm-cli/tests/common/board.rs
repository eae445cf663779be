//! Valve boards for the tests that drive `sflm run` as a tractor would: a serial board on a
//! pseudo-terminal pair (`socat`) and a UDP board on loopback, each decoding every frame (CRC
//! checked) and stamping it with its time of arrival, so a test can read the gaps between them.

use std::fs;
use std::io::Read as _;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sflm_io::valves::{StreamDecoder, ValveFrame};

/// Frames as they arrived.
pub type Arrivals = Arc<Mutex<Vec<(Instant, ValveFrame)>>>;

/// A serial valve board: the far end of a `socat` pseudo-terminal pair.
pub struct PtyBoard {
    socat: Child,
    path: PathBuf,
    frames: Arrivals,
}

impl PtyBoard {
    /// A pair in `dir`, named after `name`.
    pub fn plug(dir: &Path, name: &str) -> Self {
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
        let frames = Arrivals::default();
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

    /// `serial:PATH`.
    pub fn uri(&self) -> String {
        format!("serial:{}", self.path.display())
    }

    /// Every frame so far.
    pub fn frames(&self) -> Vec<(Instant, ValveFrame)> {
        self.frames.lock().unwrap().clone()
    }
}

impl Drop for PtyBoard {
    fn drop(&mut self) {
        let _ = self.socat.kill();
        let _ = self.socat.wait();
    }
}

/// A UDP valve board on loopback.
pub struct UdpBoard {
    addr: std::net::SocketAddr,
    frames: Arrivals,
}

impl UdpBoard {
    /// Bound to a free port; receives until the test ends.
    pub fn bind() -> Self {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = socket.local_addr().unwrap();
        let frames = Arrivals::default();
        let sink = frames.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 256];
            while let Ok(n) = socket.recv(&mut buf) {
                let now = Instant::now();
                let f = sflm_io::valves::decode(&buf[..n]).expect("every datagram is a valve frame");
                sink.lock().unwrap().push((now, f));
            }
        });
        Self { addr, frames }
    }

    /// `udp:ADDR`.
    pub fn uri(&self) -> String {
        format!("udp:{}", self.addr)
    }

    /// Every frame so far.
    pub fn frames(&self) -> Vec<(Instant, ValveFrame)> {
        self.frames.lock().unwrap().clone()
    }
}

/// The longest time between two frames that arrived, and the mask sent before it.
pub fn longest_gap(frames: &[(Instant, ValveFrame)]) -> (Duration, u64) {
    frames
        .windows(2)
        .map(|w| (w[1].0 - w[0].0, w[0].1.mask_bits().unwrap_or(0)))
        .max()
        .unwrap_or_default()
}
