//! The live monitor (`sflm run --monitor`) as the cab uses it: a `--realtime` simulated pass
//! whose valves go to a serial board on a `socat` pseudo-terminal pair, and HTTP requests from
//! the test as a phone (or an intruder) would send them. What reaches the valves is read from
//! the board's frames; what reached the controller from the report's list of commands.
//!
//! The sign of a command that got through is `master all-on`: every one of the ten nozzles
//! open, which the plan of the simulated June pass never gives (its top zones see no leaf).
//! Each refusal test sends it first as the intruder, then with the token, so the same check
//! shows that it would have seen a command get through.

mod common;

use std::io::{BufRead as _, BufReader, Read as _, Write as _};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::Child;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::Sflm;
use common::board::PtyBoard;
use tempfile::TempDir;

/// Every nozzle open: master all-on with ten nozzles.
const ALL: u64 = (1 << 10) - 1;
/// What the issue allows from a press on the page to the valves.
const REACH: Duration = Duration::from_millis(100);

/// A run being watched: the process, its board, the monitor's address and token.
struct Live {
    child: Child,
    board: PtyBoard,
    addr: String,
    token: String,
    report: PathBuf,
    stderr: Arc<Mutex<String>>,
    _dir: TempDir,
}

impl Live {
    /// `sflm run --realtime --speed 1 --monitor 127.0.0.1:0 --output serial:PTY`, once it has
    /// printed its address and the board has frames with a nozzle open.
    fn start() -> Self {
        let dir = TempDir::new().unwrap();
        let board = PtyBoard::plug(dir.path(), "board");
        let report = dir.path().join("report");
        let mut child = Sflm::new("run --realtime -q --speed 1 --monitor 127.0.0.1:0")
            .flag("--output", board.uri())
            .report(&report)
            .spawn();
        let mut lines = BufReader::new(child.stderr.take().unwrap());
        let mut seen = String::new();
        let url = loop {
            let mut line = String::new();
            assert!(
                lines.read_line(&mut line).unwrap() > 0,
                "sflm ended before printing its monitor's address:\n{seen}"
            );
            seen.push_str(&line);
            if let Some(at) = line.find("http://")
                && line.contains("?token=")
            {
                break line[at..].split_whitespace().next().unwrap().to_string();
            }
        };
        let stderr = Arc::new(Mutex::new(seen));
        let sink = stderr.clone();
        std::thread::spawn(move || {
            for line in lines.lines().map_while(Result::ok) {
                sink.lock().unwrap().push_str(&(line + "\n"));
            }
        });
        let rest = url.strip_prefix("http://").unwrap();
        let (addr, token) = rest.split_once("/?token=").unwrap();
        let live = Self {
            child,
            board,
            addr: addr.to_string(),
            token: token.to_string(),
            report,
            stderr,
            _dir: dir,
        };
        let start = Instant::now();
        while !live.board.frames().iter().any(|(_, f)| f.mask_bits().unwrap_or(0) != 0) {
            assert!(
                start.elapsed() < Duration::from_secs(15),
                "no nozzle opened on the board"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        live
    }

    /// One request, `Connection: close`: the status code and the body.
    fn request(&self, method: &str, path: &str, headers: &[(&str, &str)], body: &[u8]) -> (u16, String) {
        let mut s = TcpStream::connect(&self.addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let mut head = format!(
            "{method} {path} HTTP/1.1\r\nHost: {}\r\nConnection: close\r\nContent-Length: {}\r\n",
            self.addr,
            body.len()
        );
        for (k, v) in headers {
            head.push_str(&format!("{k}: {v}\r\n"));
        }
        head.push_str("\r\n");
        s.write_all(head.as_bytes()).unwrap();
        let mut out = Vec::new();
        // A server may answer a large body (413) from its headers alone and close: the answer
        // is read before the body is sent, so that the close cannot reset it away.
        if body.len() > 4096 {
            s.set_read_timeout(Some(Duration::from_secs(1))).unwrap();
            let mut buf = [0u8; 4096];
            if let Ok(n) = s.read(&mut buf) {
                out.extend_from_slice(&buf[..n]);
            }
            s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        }
        if out.is_empty() {
            let _ = s.write_all(body);
        }
        let _ = s.read_to_end(&mut out);
        let text = String::from_utf8_lossy(&out).into_owned();
        let code = text
            .split_whitespace()
            .nth(1)
            .and_then(|c| c.parse().ok())
            .unwrap_or_else(|| panic!("not an HTTP answer: {text:?}"));
        let body = text.split_once("\r\n\r\n").map_or("", |(_, b)| b).to_string();
        (code, body)
    }

    /// `POST /api/command` with `headers`.
    fn command(&self, command: &str, headers: &[(&str, &str)]) -> (u16, String) {
        self.request("POST", "/api/command", headers, command.as_bytes())
    }

    /// The first board frame from `t0` on whose mask passes `wanted`, and when it came.
    fn wait_for(&self, t0: Instant, within: Duration, wanted: impl Fn(u64) -> bool) -> Option<Duration> {
        let end = t0 + within;
        loop {
            let hit = self
                .board
                .frames()
                .into_iter()
                .find(|(t, f)| *t >= t0 && wanted(f.mask_bits().unwrap_or(0)));
            if let Some((t, _)) = hit {
                return Some(t - t0);
            }
            if Instant::now() > end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// The intruder's `master all-on` got `expected` and opened nothing; the operator's, with
    /// the token, then opens every nozzle within [`REACH`].
    fn refused_then_allowed(&self, expected: u16, intruder: &[(&str, &str)], body: &str) {
        let t0 = Instant::now();
        let (code, text) = self.command(body, intruder);
        assert_eq!(code, expected, "{text}");
        assert_eq!(
            self.wait_for(t0, Duration::from_millis(400), |m| m == ALL),
            None,
            "a refused request opened every nozzle"
        );
        let t1 = Instant::now();
        let (code, text) = self.command("master all-on", &[("X-Sflm-Token", &self.token)]);
        assert_eq!(code, 202, "{text}");
        let took = self.wait_for(t1, Duration::from_secs(2), |m| m == ALL);
        assert!(
            took.is_some_and(|t| t <= REACH),
            "the operator's master all-on took {took:?}"
        );
    }

    /// Stops the run (SIGINT) and reads its report: the commands the controller applied.
    fn stop(mut self) -> Vec<String> {
        let status = std::process::Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let code = self.child.wait().unwrap().code();
        let stderr = self.stderr.lock().unwrap().clone();
        assert_eq!(code, Some(130), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        let frames = self.board.frames();
        assert_eq!(
            frames.last().map(|(_, f)| f.mask_bits().unwrap_or(1)),
            Some(0),
            "not closed at the end"
        );
        let summary = common::summary(&self.report);
        summary["commands"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_str().unwrap().to_string())
            .collect()
    }
}

#[test]
fn a_request_without_the_token_changes_no_valve() {
    let live = Live::start();
    let origin = format!("http://{}", live.addr);
    live.refused_then_allowed(401, &[("Origin", &origin)], "master all-on");
    let applied = live.stop();
    assert_eq!(applied.len(), 1, "{applied:?}");
}

#[test]
fn a_wrong_token_changes_no_valve() {
    let live = Live::start();
    let wrong = format!("{}0", &live.token[..31]);
    let wrong = if wrong == live.token {
        format!("{}1", &live.token[..31])
    } else {
        wrong
    };
    let bearer = format!("Bearer {wrong}");
    for (name, value) in [("X-Sflm-Token", wrong.as_str()), ("Authorization", bearer.as_str())] {
        let (code, text) = live.command("master all-on", &[(name, value)]);
        assert_eq!(code, 403, "{name}: {text}");
    }
    let (code, text) = live.request("POST", &format!("/api/command?token={wrong}"), &[], b"master all-on");
    assert_eq!(code, 403, "{text}");
    // A token's prefix, and the token with more after it.
    for near in [&live.token[..16], &format!("{}0", live.token)] {
        let (code, _) = live.command("master all-on", &[("X-Sflm-Token", near)]);
        assert_eq!(code, 403);
    }
    live.refused_then_allowed(403, &[("X-Sflm-Token", &wrong)], "master all-on");
    let applied = live.stop();
    assert_eq!(applied.len(), 1, "{applied:?}");
}

#[test]
fn a_request_from_another_origin_changes_no_valve() {
    let live = Live::start();
    let token = live.token.clone();
    // A page elsewhere that learnt the token still cannot make a browser send it.
    for (name, value) in [
        ("Origin", "http://evil.example"),
        ("Origin", "null"),
        ("Referer", "http://evil.example/page"),
    ] {
        let (code, text) = live.command("master all-on", &[("X-Sflm-Token", &token), (name, value)]);
        assert_eq!(code, 403, "{name} {value}: {text}");
        assert!(text.contains("another origin"), "{text}");
    }
    live.refused_then_allowed(
        403,
        &[("X-Sflm-Token", &token), ("Origin", "http://127.0.0.1:1")],
        "master all-on",
    );
    let applied = live.stop();
    assert_eq!(applied.len(), 1, "{applied:?}");
}

#[test]
fn an_oversized_request_gets_413_and_changes_nothing() {
    let live = Live::start();
    let token = live.token.clone();
    let huge = format!("mark {}", "x".repeat(64 * 1024));
    live.refused_then_allowed(413, &[("X-Sflm-Token", &token)], &huge);
    // Malformed, out of range, not text: 400, nothing queued.
    for bad in [
        &b"master sideways"[..],
        b"nozzle 11 on",
        b"threshold 120",
        b"canopy 2 1",
        b"\xff\xfe master all-on",
        b"",
    ] {
        let (code, text) = live.request("POST", "/api/command", &[("X-Sflm-Token", &token)], bad);
        assert_eq!(code, 400, "{:?}: {text}", String::from_utf8_lossy(bad));
    }
    // Not a route, not a method.
    assert_eq!(
        live.request("GET", "/api/command", &[("X-Sflm-Token", &token)], b"").0,
        405
    );
    assert_eq!(
        live.request("POST", "/api/nothing", &[("X-Sflm-Token", &token)], b"x")
            .0,
        404
    );
    let applied = live.stop();
    assert_eq!(applied.len(), 1, "{applied:?}");
}

#[test]
fn a_forced_nozzle_reaches_the_valves_within_100_ms() {
    let live = Live::start();
    let token = [("X-Sflm-Token", live.token.as_str())];
    // Nozzle 10 (the top, no leaf) forced on, nozzle 1 (the bottom, in leaf) forced off.
    let t0 = Instant::now();
    assert_eq!(live.command("nozzle 10 on", &token).0, 202);
    let on = live.wait_for(t0, Duration::from_secs(2), |m| m & (1 << 9) != 0);
    let t1 = Instant::now();
    assert_eq!(live.command("nozzle 1 off", &token).0, 202);
    let off = live.wait_for(t1, Duration::from_secs(2), |m| m & 1 == 0 && m & (1 << 9) != 0);
    let t2 = Instant::now();
    assert_eq!(live.command("master off", &token).0, 202);
    let master = live.wait_for(t2, Duration::from_secs(2), |m| m == 0);
    eprintln!("forced on {on:?}, forced off {off:?}, master off {master:?}");
    for (what, took) in [("nozzle 10 on", on), ("nozzle 1 off", off), ("master off", master)] {
        assert!(
            took.is_some_and(|t| t <= REACH),
            "{what} reached the valves in {took:?}"
        );
    }
    // Held while the run goes on: nozzle 10 stays closed under master off.
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        live.board
            .frames()
            .iter()
            .filter(|(t, _)| *t > t2 + REACH)
            .all(|(_, f)| f.mask_bits() == Some(0))
    );
    let (code, status) = live.request("GET", "/api/status", &[], b"");
    assert_eq!(code, 200);
    let status: serde_json::Value = serde_json::from_str(&status).unwrap();
    assert_eq!(status["status"]["master"], "off");
    assert_eq!(status["status"]["forced"][9], "force-on");
    assert_eq!(status["status"]["forced"][0], "force-off");
    let applied = live.stop();
    assert_eq!(applied.len(), 3, "{applied:?}");
    assert!(
        applied[0].contains("nozzle 10 force-on") && applied[2].contains("master off"),
        "{applied:?}"
    );
}

#[test]
fn the_page_the_status_the_picture_and_the_stream_are_open_to_view() {
    let live = Live::start();
    let (code, page) = live.request("GET", "/", &[], b"");
    assert_eq!(code, 200);
    assert!(page.contains("/page.js") && page.contains("id=\"bar\""), "{page}");
    for asset in ["/page.js", "/page.css"] {
        assert_eq!(live.request("GET", asset, &[], b"").0, 200, "{asset}");
    }
    let (code, status) = live.request("GET", "/api/status", &[], b"");
    assert_eq!(code, 200);
    let status: serde_json::Value = serde_json::from_str(&status).unwrap();
    assert_eq!(status["state"], "running");
    assert_eq!(status["run"]["nozzles"], 10);
    assert_eq!(status["status"]["sent"].as_array().unwrap().len(), 10);
    // The token tells the page it may drive; no token, or a wrong one, does not.
    let session = |h: &[(&str, &str)]| live.request("GET", "/api/session", h, b"").1;
    assert!(session(&[("X-Sflm-Token", &live.token)]).contains("\"control\":true"));
    assert!(session(&[]).contains("\"control\":false"));
    assert!(session(&[("X-Sflm-Token", "0")]).contains("\"control\":false"));
    // A picture: a JPEG of the frame's size.
    let start = Instant::now();
    loop {
        let mut s = TcpStream::connect(&live.addr).unwrap();
        write!(
            s,
            "GET /api/frame.jpg HTTP/1.1\r\nHost: {}\r\nConnection: close\r\n\r\n",
            live.addr
        )
        .unwrap();
        let mut out = Vec::new();
        s.read_to_end(&mut out).unwrap();
        if out.starts_with(b"HTTP/1.1 200") {
            let at = out.windows(4).position(|w| w == b"\r\n\r\n").unwrap() + 4;
            let img = image::load_from_memory_with_format(&out[at..], image::ImageFormat::Jpeg).unwrap();
            assert_eq!((img.width(), img.height()), (640, 480));
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "no picture");
        std::thread::sleep(Duration::from_millis(100));
    }
    // The stream: an event with the status.
    let mut s = TcpStream::connect(&live.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    write!(s, "GET /api/events HTTP/1.1\r\nHost: {}\r\n\r\n", live.addr).unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    while !String::from_utf8_lossy(&got).contains("\"nozzles\":10") {
        let n = s.read(&mut buf).unwrap();
        assert!(n > 0);
        got.extend_from_slice(&buf[..n]);
    }
    let text = String::from_utf8_lossy(&got);
    assert!(
        text.contains("text/event-stream") && text.contains("event: status"),
        "{text}"
    );
    assert!(live.stop().is_empty());
}

#[test]
fn idle_connections_and_clients_that_never_read_do_not_hold_up_the_valves() {
    let live = Live::start();
    // 1000 connections that never send a byte, one event stream that is never read, and one
    // client that asks for the picture 400 times in one go (some 20 MB of answers, pipelined)
    // with a small receive buffer and never reads: the server's send queue to it fills.
    room_for_files(1200);
    let idle: Vec<TcpStream> = (0..1000).map(|_| TcpStream::connect(&live.addr).unwrap()).collect();
    let stalled = unread_stream(&live.addr);
    wait_for_a_picture(&live.addr);
    let hostile = unread_pictures(&live.addr, 400);
    let port: u16 = live.addr.rsplit(':').next().unwrap().parse().unwrap();
    let start = Instant::now();
    let mut queued = 0;
    while queued < 64 * 1024 {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the client that never reads is not stalled: {queued} bytes queued to it"
        );
        std::thread::sleep(Duration::from_millis(50));
        queued = server_send_queue(port, &hostile);
    }
    std::thread::sleep(Duration::from_secs(1));
    let t0 = Instant::now();
    let (code, text) = live.command("master all-on", &[("X-Sflm-Token", &live.token)]);
    assert_eq!(code, 202, "{text}");
    let took = live.wait_for(t0, Duration::from_secs(2), |m| m == ALL);
    assert!(
        took.is_some_and(|t| t <= REACH),
        "master all-on under load took {took:?}"
    );
    std::thread::sleep(Duration::from_secs(1));
    // Still stalled, and the page still answers the others.
    assert!(server_send_queue(port, &hostile) > 0, "the stalled client was let go");
    assert_eq!(live.request("GET", "/api/status", &[], b"").0, 200);
    // The heartbeat never missed: no gap longer than a heartbeat and a half.
    let frames = live.board.frames();
    let (longest, _) = common::board::longest_gap(&frames);
    assert!(
        longest < Duration::from_millis(150),
        "a gap of {longest:?} between valve frames"
    );
    eprintln!(
        "{queued} bytes queued to the client that never reads; master all-on took {took:?}; longest gap {longest:?}"
    );
    drop((idle, stalled, hostile));
    assert_eq!(live.stop().len(), 1);
}

/// Raises this process's soft limit of open files towards 4096 (within the hard limit, which
/// must allow `n`): the test holds a thousand connections, the tests beside it their own.
fn room_for_files(n: u64) {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit and setrlimit read and write only this struct on the stack.
    unsafe {
        assert_eq!(libc::getrlimit(libc::RLIMIT_NOFILE, &mut r), 0);
        assert!(
            r.rlim_max >= n as libc::rlim_t,
            "the hard limit of open files is {}",
            r.rlim_max
        );
        let want = r.rlim_max.min(4096);
        if r.rlim_cur < want {
            r.rlim_cur = want;
            assert_eq!(libc::setrlimit(libc::RLIMIT_NOFILE, &r), 0);
        }
    }
}

/// An event stream opened and never read.
fn unread_stream(addr: &str) -> TcpStream {
    let mut s = TcpStream::connect(addr).unwrap();
    write!(s, "GET /api/events HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
    s
}

/// Waits until the monitor has a picture (asking for one makes it draw).
fn wait_for_a_picture(addr: &str) {
    let start = Instant::now();
    loop {
        let mut s = TcpStream::connect(addr).unwrap();
        write!(
            s,
            "GET /api/frame.jpg HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut out = Vec::new();
        let _ = s.read_to_end(&mut out);
        if out.starts_with(b"HTTP/1.1 200") {
            return;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "no picture");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// `count` picture requests sent at once on one connection with a 4 KiB receive buffer, and
/// never a byte read.
fn unread_pictures(addr: &str, count: usize) -> TcpStream {
    use std::os::fd::AsRawFd as _;
    let mut s = TcpStream::connect(addr).unwrap();
    let small: libc::c_int = 4096;
    // SAFETY: setsockopt reads one c_int from this stack for this socket.
    let r = unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&raw const small).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    assert_eq!(r, 0, "setsockopt SO_RCVBUF");
    let one = format!("GET /api/frame.jpg HTTP/1.1\r\nHost: {addr}\r\n\r\n");
    s.write_all(one.repeat(count).as_bytes()).unwrap();
    s
}

/// Bytes the server on `port` has queued and not yet had acknowledged to `client` (Linux's
/// `/proc/net/tcp`: the server's socket, whose remote port is the client's), 0 when none.
fn server_send_queue(port: u16, client: &TcpStream) -> u64 {
    let client_port = client.local_addr().unwrap().port();
    let table = std::fs::read_to_string("/proc/net/tcp").unwrap();
    let port_of = |a: &str| u16::from_str_radix(a.rsplit(':').next()?, 16).ok();
    table
        .lines()
        .skip(1)
        .find_map(|line| {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() < 5 || port_of(f[1])? != port || port_of(f[2])? != client_port {
                return None;
            }
            u64::from_str_radix(f[4].split(':').next()?, 16).ok()
        })
        .unwrap_or(0)
}

#[test]
fn a_monitor_address_that_cannot_be_bound_refuses_the_run_before_it_starts() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let dir = TempDir::new().unwrap();
    let r = Sflm::new("run -q")
        .flag("--monitor", &addr)
        .report(&dir.path().join("r"))
        .fails(2);
    assert!(
        r.stderr.contains(&format!("--monitor {addr}: cannot listen")),
        "{}",
        r.stderr
    );
    assert!(!dir.path().join("r").exists(), "the run started");
    let r = Sflm::new("run -q").flag("--monitor", "localhost:8080").fails(2);
    assert!(r.stderr.contains("--monitor"), "{}", r.stderr);
}
