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

#[test]
fn a_silent_udp_work_switch_closes_the_valves_of_a_run() {
    let dir = TempDir::new().unwrap();
    let board = PtyBoard::plug(dir.path(), "board");
    let port = free_port();
    let report = dir.path().join("r");
    // The simulated June pass on the wall clock: 20 m at 4 m/s, 5 s.
    let child = Sflm::new("run -q --realtime --speed 4")
        .flag("--output", board.uri())
        .flag("--work-switch", format!("udp:127.0.0.1:{port}?timeout_s=0.3"))
        .report(&report)
        .spawn();
    // The spray switch: on every 100 ms from 1 s to 3 s, then silent (a cut cable).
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
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    std::thread::sleep(Duration::from_millis(200));
    let frames = board.frames();
    assert!(frames.len() > 40, "{} frames", frames.len());
    let mask = |f: &sflm_io::valves::ValveFrame| f.mask_bits().unwrap();
    // Closed until the switch first said on (fail closed at start).
    let before: Vec<_> = frames.iter().filter(|(t, _)| *t < first_on).collect();
    assert!(
        before.len() > 5 && before.iter().all(|(_, f)| mask(f) == 0),
        "a nozzle opened before the switch said on"
    );
    // Spraying while on.
    assert!(
        frames
            .iter()
            .any(|(t, f)| *t > first_on && *t < last_on && mask(f) != 0),
        "no nozzle opened while the switch was on"
    );
    // Silent beyond its 0.3 s timeout: every nozzle closed until the end of the pass, which
    // went on for 2 s more.
    let closed_from = last_on + Duration::from_millis(300 + 100);
    let after: Vec<_> = frames.iter().filter(|(t, _)| *t > closed_from).collect();
    assert!(after.len() > 10, "{} frames after the switch fell silent", after.len());
    assert!(
        after.iter().all(|(_, f)| mask(f) == 0),
        "a nozzle open after the switch fell silent"
    );
    // The events log and the report say so.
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
fn the_work_switch_off_closes_the_valves_at_the_next_tick() {
    let dir = TempDir::new().unwrap();
    let board = PtyBoard::plug(dir.path(), "board");
    let port = free_port();
    let child = Sflm::new("run -q --realtime --speed 4")
        .flag("--output", board.uri())
        .flag("--work-switch", format!("udp:127.0.0.1:{port}?timeout_s=2"))
        .spawn();
    let switch = UdpSocket::bind("127.0.0.1:0").unwrap();
    let start = Instant::now();
    std::thread::sleep(Duration::from_millis(500));
    // On (repeated well within the timeout) until a nozzle is open and 2.5 s have passed.
    while start.elapsed() < Duration::from_millis(2500) {
        switch.send_to(b"on", ("127.0.0.1", port)).unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
    let open = |t: Instant| board.frames().iter().any(|(a, f)| *a >= t && f.mask_bits().unwrap() != 0);
    assert!(open(start), "no nozzle opened while the switch was on");
    let off = Instant::now();
    switch.send_to(b"off", ("127.0.0.1", port)).unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    std::thread::sleep(Duration::from_millis(200));
    let frames = board.frames();
    let closed = frames
        .iter()
        .find(|(a, f)| *a >= off && f.mask_bits().unwrap() == 0)
        .expect("an all-closed frame after off")
        .0;
    let latency = closed.duration_since(off);
    println!("work switch off to the all-closed valve frame: {:.1} ms", latency.as_secs_f64() * 1e3);
    // The reader's poll is 20 ms, the tick 2 ms: well within 50 ms.
    assert!(latency < Duration::from_millis(50), "{latency:?}");
    assert!(frames.iter().filter(|(a, _)| *a >= closed).all(|(_, f)| f.mask_bits().unwrap() == 0));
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
    assert!(events.lines().next().unwrap().contains("run started: "), "{events}");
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
