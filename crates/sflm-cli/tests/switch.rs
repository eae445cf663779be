//! The work switch and the service's configuration, through `sflm run` as a tractor runs it:
//! the spray switch closes a relay board on a pseudo-terminal pair (`socat`, as the board's
//! serial port) until it says on and again once it falls silent; one config file alone runs a
//! pass into a dated report directory whose logs carry UTC wall-clock time.

mod common;

use std::fs;
use std::net::UdpSocket;
use std::time::{Duration, Instant};

use common::board::PtyBoard;
use common::{Sflm, summary};
use tempfile::TempDir;

/// A UDP port free on loopback now.
fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A `--realtime` run of the simulated June pass (20 m at 4 m/s, 5 s) onto a board on a
/// pseudo-terminal pair, with a UDP work switch (timeout 0.3 s) that says on every 100 ms from
/// 1 s to 3 s, then falls silent (a cut cable). `records` sets up the run's records.
struct SilentPass {
    frames: Vec<(Instant, sflm_io::valves::ValveFrame)>,
    first_on: Instant,
    last_on: Instant,
    out: std::process::Output,
    port: u16,
}

fn silent_pass(dir: &std::path::Path, records: impl FnOnce(Sflm) -> Sflm) -> SilentPass {
    let board = PtyBoard::plug(dir, "board");
    let port = free_port();
    let child = records(
        Sflm::new("run -q --realtime --speed 4")
            .flag("--output", board.uri())
            .flag("--work-switch", format!("udp:127.0.0.1:{port}?timeout_s=0.3")),
    )
    .spawn();
    let switch = UdpSocket::bind("127.0.0.1:0").unwrap();
    let start = Instant::now();
    std::thread::sleep(Duration::from_secs(1));
    let first_on = Instant::now();
    let mut last_on = first_on;
    while start.elapsed() < Duration::from_secs(3) {
        switch.send_to(b"on\n", ("127.0.0.1", port)).unwrap();
        last_on = Instant::now();
        std::thread::sleep(Duration::from_millis(100));
    }
    let out = child.wait_with_output().unwrap();
    std::thread::sleep(Duration::from_millis(200));
    SilentPass {
        frames: board.frames(),
        first_on,
        last_on,
        out,
        port,
    }
}

impl SilentPass {
    /// Closed until the switch first said on (fail closed at start), spraying while on, every
    /// nozzle closed once it was silent beyond its timeout until the end of the pass (2 s more).
    fn assert_the_valves_follow_the_switch(&self) {
        let frames = &self.frames;
        assert!(frames.len() > 40, "{} frames", frames.len());
        let mask = |f: &sflm_io::valves::ValveFrame| f.mask_bits().unwrap();
        let before: Vec<_> = frames.iter().filter(|(t, _)| *t < self.first_on).collect();
        assert!(
            before.len() > 5 && before.iter().all(|(_, f)| mask(f) == 0),
            "a nozzle opened before the switch said on"
        );
        assert!(
            frames
                .iter()
                .any(|(t, f)| *t > self.first_on && *t < self.last_on && mask(f) != 0),
            "no nozzle opened while the switch was on"
        );
        // 0.1 s beyond the timeout for a loaded machine's scheduling.
        let closed_from = self.last_on + Duration::from_millis(300 + 100);
        let after: Vec<_> = frames.iter().filter(|(t, _)| *t > closed_from).collect();
        assert!(after.len() > 10, "{} frames after the switch fell silent", after.len());
        assert!(
            after.iter().all(|(_, f)| mask(f) == 0),
            "a nozzle open after the switch fell silent"
        );
    }
}

#[test]
fn a_silent_udp_work_switch_closes_the_valves_of_a_run() {
    let dir = TempDir::new().unwrap();
    let report = dir.path().join("r");
    let pass = silent_pass(dir.path(), |run| run.report(&report));
    let stderr = String::from_utf8_lossy(&pass.out.stderr);
    assert_eq!(pass.out.status.code(), Some(0), "{stderr}");
    pass.assert_the_valves_follow_the_switch();
    // The events log and the report say so.
    let port = pass.port;
    let events = fs::read_to_string(report.join("events.log")).unwrap();
    assert!(events.contains("every nozzle closed until it says on"), "{events}");
    assert!(
        events.contains(&format!("work switch udp:127.0.0.1:{port} on")),
        "{events}"
    );
    assert!(events.contains("lost: no datagram from 127.0.0.1:"), "{events}");
    let s = summary(&report);
    let changes = s["work_switch_changes"].as_array().unwrap();
    assert_eq!(changes.len(), 2, "{changes:?}");
    assert!(
        changes[1].as_str().unwrap().contains("for 0.3 s (timeout_s)"),
        "{changes:?}"
    );
    assert_eq!(s["work_switch"], format!("udp:127.0.0.1:{port}"));
}

#[test]
fn a_work_switch_closes_the_valves_the_same_when_its_logs_fail() {
    // The nozzle log and the events log (where the switch's changes go) on a full disk.
    let dir = TempDir::new().unwrap();
    let report = dir.path().join("r");
    fs::create_dir(&report).unwrap();
    std::os::unix::fs::symlink("/dev/full", report.join("events.log")).unwrap();
    let pass = silent_pass(dir.path(), |run| run.report(&report).flag("--nozzles-out", "/dev/full"));
    let stderr = String::from_utf8_lossy(&pass.out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    // Degraded records: exit 3, the spraying unaffected.
    assert_eq!(pass.out.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("No space left on device"), "{stderr}");
    pass.assert_the_valves_follow_the_switch();
    let s = summary(&report);
    assert!(s["records_lines_lost"].as_u64().unwrap() > 0, "{s}");
    assert_eq!(s["work_switch_changes"].as_array().unwrap().len(), 2, "{s}");
}

#[test]
fn the_work_switch_off_closes_the_valves_at_the_next_tick() {
    let dir = TempDir::new().unwrap();
    let board = PtyBoard::plug(dir.path(), "board");
    let port = free_port();
    let report = dir.path().join("r");
    let log = dir.path().join("nozzles.csv");
    let child = Sflm::new("run -q --realtime --speed 4")
        .flag("--output", board.uri())
        .flag("--work-switch", format!("udp:127.0.0.1:{port}?timeout_s=2"))
        .flag("--nozzles-out", &log)
        .report(&report)
        .spawn();
    let mask = |f: &sflm_io::valves::ValveFrame| f.mask_bits().unwrap();
    // On, repeated well within the timeout, from 0.5 s until a nozzle has been open for a
    // while (the pass sprays most of its 5 s): then off, while nozzles are open.
    let switch = UdpSocket::bind("127.0.0.1:0").unwrap();
    let start = Instant::now();
    std::thread::sleep(Duration::from_millis(500));
    let mut open_since: Option<Instant> = None;
    let off = loop {
        assert!(
            start.elapsed() < Duration::from_secs(4),
            "no nozzle open for 0.3 s while the switch was on"
        );
        switch.send_to(b"on", ("127.0.0.1", port)).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        let open_now = board.frames().last().is_some_and(|(_, f)| mask(f) != 0);
        match (open_now, open_since) {
            (true, Some(t)) if t.elapsed() > Duration::from_millis(300) => {
                switch.send_to(b"off", ("127.0.0.1", port)).unwrap();
                break Instant::now();
            }
            (true, None) => open_since = Some(Instant::now()),
            (false, _) => open_since = None,
            _ => {}
        }
    };
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    std::thread::sleep(Duration::from_millis(200));

    // In stream time, exact: the step that applied the off (the events log's line, its stream
    // second) and every row of the nozzle log from it on are all closed, to the end of the pass.
    let events = fs::read_to_string(report.join("events.log")).unwrap();
    let applied_s: f64 = events
        .lines()
        .find(|l| l.ends_with(&format!("work switch udp:127.0.0.1:{port} off (every nozzle closed)")))
        .and_then(|l| l.strip_prefix("t=")?.split_once('s')?.0.parse().ok())
        .unwrap_or_else(|| panic!("no off line in:\n{events}"));
    let rows: Vec<(f64, Vec<f64>)> = fs::read_to_string(&log)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let cells: Vec<f64> = l.split(',').map(|c| c.parse().unwrap()).collect();
            (cells[0], cells[4..].to_vec())
        })
        .collect();
    let open = |r: &&(f64, Vec<f64>)| r.1.iter().any(|&v| v > 0.0);
    let before = rows.iter().rfind(|r| r.0 < applied_s - 0.0005).unwrap();
    assert!(
        open(&before),
        "the last row before the off, at {} s, was closed already",
        before.0
    );
    let from_off: Vec<_> = rows.iter().filter(|r| r.0 >= applied_s - 0.0005).collect();
    assert!(
        // The events log writes the second to 3 decimals.
        (from_off[0].0 - applied_s).abs() <= 0.0005 + 1e-9,
        "no row at the step that applied the off ({applied_s} s): the first is at {} s",
        from_off[0].0
    );
    assert!(
        !from_off.iter().any(open),
        "a nozzle open in the nozzle log after the off"
    );
    assert!(
        rows.last().unwrap().0 > applied_s + 0.5,
        "the pass went on after the off"
    );

    // On the board, on the wall clock: the all-closed frame after the datagram, and no nozzle
    // open after it. The loop applies the switch at its next 2 ms tick; the bound is generous
    // for a loaded machine (the scheduler, the pseudo-terminal), the figure printed.
    let frames = board.frames();
    let (closed, _) = *frames
        .iter()
        .find(|(a, f)| *a >= off && mask(f) == 0)
        .expect("an all-closed frame after off");
    let latency = closed.duration_since(off);
    println!(
        "work switch off to the all-closed valve frame: {:.1} ms (stream time: the step at {applied_s:.3} s)",
        latency.as_secs_f64() * 1e3
    );
    assert!(latency < Duration::from_millis(500), "{latency:?}");
    assert!(frames.iter().filter(|(a, _)| *a >= closed).all(|(_, f)| mask(f) == 0));
}

#[test]
fn the_config_file_alone_runs_a_pass_into_a_dated_report_with_utc_in_its_logs() {
    let dir = TempDir::new().unwrap();
    let runs = dir.path().join("runs");
    let config = dir.path().join("sprayer.toml");
    fs::write(
        &config,
        format!(
            "[input]\nsource = \"sim\"\n[outputs]\nvalves = [\"csv:valves.csv\"]\n\
             [records]\nreport = {:?}\ndated = true\nnozzle_log = \"nozzles.csv\"\nquiet = true\n",
            runs.display().to_string()
        ),
    )
    .unwrap();
    let r = Sflm::new("run").flag("--config", &config).in_dir(dir.path()).ok();
    assert!(r.stdout.is_empty(), "records.quiet: {}", r.stdout);
    let dated: Vec<_> = fs::read_dir(&runs).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(dated.len(), 1, "{dated:?}");
    let name = dated[0].file_name().unwrap().to_str().unwrap().to_string();
    // 2026-12-25T13-05-00Z: the start in UTC, RFC 3339 with - for :.
    let as_rfc3339 = format!("{}:{}:{}", &name[..13], &name[14..16], &name[17..]);
    assert!(humantime::parse_rfc3339(&as_rfc3339).is_ok(), "{name}");
    for f in ["summary.json", "events.log", "nozzles.csv"] {
        assert!(dated[0].join(f).exists(), "{f} in {name}");
    }
    // Every line of the events log has both clocks: the run's seconds, the UTC time; the first
    // ties the run's second 0 to the wall clock.
    let events = fs::read_to_string(dated[0].join("events.log")).unwrap();
    let first = events.lines().next().unwrap();
    assert!(
        first.contains("run started: ") && first.ends_with("UTC from the system clock"),
        "{events}"
    );
    for line in events.lines() {
        let mut words = line.split(' ');
        let (t, utc) = (words.next().unwrap(), words.next().unwrap());
        assert!(t.starts_with("t=") && t.ends_with('s'), "{line}");
        assert!(humantime::parse_rfc3339(utc).is_ok(), "{line}");
    }
    assert!(dir.path().join("valves.csv").exists(), "outputs.valves");
    // A second run: a directory of its own.
    Sflm::new("run").flag("--config", &config).in_dir(dir.path()).ok();
    assert_eq!(fs::read_dir(&runs).unwrap().count(), 2);
}

#[test]
fn a_bad_key_of_the_service_config_names_the_file_the_key_and_the_range() {
    let dir = TempDir::new().unwrap();
    let config = dir.path().join("sprayer.toml");
    fs::write(&config, "[work_switch]\nuri = \"udp:0.0.0.0:7001?timeout_s=600\"\n").unwrap();
    let r = Sflm::new("run").flag("--config", &config).in_dir(dir.path()).fails(2);
    assert!(
        r.stderr.contains("work_switch.uri") && r.stderr.contains("sprayer.toml") && r.stderr.contains("0.05 ..= 60"),
        "{}",
        r.stderr
    );
}
