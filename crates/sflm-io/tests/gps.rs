//! The GPS speed sources against real counterparts: pseudo-terminals for the serial port
//! (`serialport`'s pty pair and `socat`), loopback UDP, and the real `gpsd` fed by `gpsfake`
//! with a log the simulator writes. Nothing here is a mock.

use std::net::UdpSocket;
use std::path::Path;
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use proptest::prelude::*;
use sflm_control::{Clock, SensorEvent, SensorMessage, SpeedReading};
use sflm_io::nmea::{self, MPS_PER_KNOT};
use sflm_io::{GpsDevice, GpsLimits, GpsUri, NmeaDecoder, UdpSender, parse_gps_uri, spawn_gps};
use sflm_sim::{MotionProfile, SimConfig, checksum, write_recording};

/// How long to wait for an event before failing: generous, as the machine may be loaded.
const PATIENCE: Duration = Duration::from_secs(10);

fn sentence(body: &str) -> String {
    format!("${body}*{}\r\n", checksum(body))
}

/// An RMC at 10:00:00 + `t_s` with `speed_mps` (as knots, three decimals).
fn rmc(t_s: f64, speed_mps: f64) -> String {
    let s = 36_000.0 + t_s;
    let time = format!(
        "{:02}{:02}{:05.2}",
        (s / 3600.0) as u32,
        (s % 3600.0 / 60.0) as u32,
        s % 60.0
    );
    sentence(&format!(
        "GPRMC,{time},A,4448.00035,N,01018.00007,E,{:.3},40.0,150622,,,A",
        speed_mps / MPS_PER_KNOT
    ))
}

fn knots_mps(speed_mps: f64) -> f64 {
    format!("{:.3}", speed_mps / MPS_PER_KNOT).parse::<f64>().unwrap() * MPS_PER_KNOT
}

/// Every event the decoder gives for `bytes`, then the end of input.
fn decode(bytes: &[u8]) -> Vec<SensorEvent> {
    let mut d = NmeaDecoder::new(GpsLimits::default());
    let mut out = Vec::new();
    d.push(bytes, 1.0, &mut |e| out.push(e));
    d.end_of_input(1.0, &mut |e| out.push(e));
    out
}

fn reason(e: &SensorEvent) -> &str {
    match e {
        SensorEvent::Rejected { reason } => reason,
        _ => "",
    }
}

/// The next event, failing after [`PATIENCE`].
fn next(rx: &Receiver<SensorMessage>, waiting_for: &str) -> SensorEvent {
    match rx.recv_timeout(PATIENCE) {
        Ok(m) => m.event,
        Err(e) => panic!("no event within {PATIENCE:?} while waiting for {waiting_for}: {e}"),
    }
}

/// Events until one satisfies `stop` (returned last), failing after [`PATIENCE`].
fn until(rx: &Receiver<SensorMessage>, waiting_for: &str, stop: impl Fn(&SensorEvent) -> bool) -> Vec<SensorEvent> {
    let end = Instant::now() + PATIENCE;
    let mut seen = Vec::new();
    loop {
        let left = end.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(m) => {
                let done = stop(&m.event);
                seen.push(m.event);
                if done {
                    return seen;
                }
            }
            Err(_) => panic!("no {waiting_for} within {PATIENCE:?}; got {seen:?}"),
        }
    }
}

fn speed(e: &SensorEvent) -> Option<f64> {
    match e {
        SensorEvent::Reading(SpeedReading { speed_mps, .. }) => *speed_mps,
        _ => None,
    }
}

// ---------------------------------------------------------------------------------------------
// The decoder and the URIs.

#[test]
fn rmc_and_vtg_speeds_are_knots_converted_to_metres_per_second() {
    // A receiver sending VTG only (no RMC): its km/h field is used, as the finer one.
    let vtg = sentence("GPVTG,40.0,T,,M,3.888,N,7.200,K,A");
    let e = decode(vtg.as_bytes());
    assert_eq!(e.len(), 1, "{e:?}");
    assert!((speed(&e[0]).unwrap() - 2.0).abs() < 1e-12, "{e:?}");
    // Knots only.
    let e = decode(sentence("GPVTG,40.0,T,,M,3.888,N,,K,A").as_bytes());
    assert!((speed(&e[0]).unwrap() - 3.888 * 1852.0 / 3600.0).abs() < 1e-12, "{e:?}");
    // RMC then VTG of one fix: one reading, the RMC's, with its position and course.
    let e = decode(format!("{}{vtg}", rmc(0.0, 2.0)).as_bytes());
    assert_eq!(e.len(), 1, "{e:?}");
    let SensorEvent::Reading(r) = e[0] else { panic!("{e:?}") };
    assert_eq!((r.t_s, r.odometer_m), (1.0, None));
    assert!((r.speed_mps.unwrap() - knots_mps(2.0)).abs() < 1e-12);
    let fix = r.fix.unwrap();
    assert!(
        (fix.lat_deg - (44.0 + 48.00035 / 60.0)).abs() < 1e-12
            && (fix.lon_deg - (10.0 + 18.00007 / 60.0)).abs() < 1e-12
    );
    assert_eq!(fix.course_deg, Some(40.0));
}

#[test]
fn each_kind_of_bad_input_is_one_rejection_naming_it() {
    let good = rmc(0.0, 2.0);
    let star = good.find('*').unwrap();
    let bad_sum = format!(
        "{}*{}\r\n",
        &good[..star],
        if &good[star + 1..star + 3] == "00" { "FF" } else { "00" }
    );
    let cases: [(String, &str); 9] = [
        (bad_sum, "bad checksum in GPRMC sentence"),
        ("$GPRMC,100000.20,A,44".into(), "truncated sentence"),
        ("\u{1}\u{2}garbage\r\n".into(), "binary data: byte 0x01 at offset 0"),
        ("hello\r\n".into(), "not a sentence"),
        (sentence("GPRMC,100000.20,V,,,,,,,150622,,,N"), "void fix"),
        (
            sentence("GPRMC,100000.20,A,4448.0,N,01018.0,E,2.0,40.0,150622,,,N"),
            "void fix",
        ),
        (
            sentence("GPGGA,100000.20,,,,,0,00,99.9,,M,,M,,"),
            "GGA with no measured fix (quality 0)",
        ),
        (
            sentence("GPRMC,100000.20,A,4448.0,X,01018.0,E,2.0,40.0,150622"),
            "GPRMC field 4 (hemisphere): \"X\" (expected N or S)",
        ),
        (sentence("GPVTG,40.0,T,,M,1e3,N,,K"), "GPVTG field 5 (speed): \"1e3\""),
    ];
    for (input, want) in cases {
        let e = decode(input.as_bytes());
        assert_eq!(e.len(), 1, "{input:?}: {e:?}");
        assert!(
            reason(&e[0]).contains(want),
            "{input:?}: {:?} should name {want:?}",
            reason(&e[0])
        );
    }
    // Garbage binary bytes on a valid sentence's line, and a valid sentence after a cut one.
    let e = decode(format!("\u{0}\u{7f}{good}$GPRMC,1000{good}").as_bytes());
    let kinds: Vec<_> = e
        .iter()
        .map(|e| if speed(e).is_some() { "reading" } else { reason(e) })
        .collect();
    assert_eq!(kinds.len(), 4, "{kinds:?}");
    assert!(
        kinds[0].contains("binary data") && kinds[2].contains("truncated"),
        "{kinds:?}"
    );
}

#[test]
fn a_speed_jump_no_vehicle_can_make_is_rejected_and_the_next_plausible_one_passes() {
    let text = [
        rmc(0.0, 2.0),
        rmc(0.2, 2.5),
        rmc(0.4, 9.0),
        rmc(0.6, 2.6),
        rmc(60.0, 9.0),
    ]
    .concat();
    let e = decode(text.as_bytes());
    let speeds: Vec<_> = e.iter().map(speed).collect();
    assert_eq!(speeds.len(), 5, "{e:?}");
    assert_eq!(speeds[2], None);
    assert!(
        reason(&e[2]).contains("impossible speed jump 2.50 → 9.00 m/s in 0.20 s"),
        "{}",
        reason(&e[2])
    );
    assert!(speeds[3].is_some() && speeds[4].is_some(), "{e:?}");
    // A tighter limit from the URI: 1 m/s² allows 0.5 + 0.2 m/s in 0.2 s.
    let limits = parse_gps_uri("gpsd:localhost:2947?max_accel=1").unwrap().limits;
    let mut d = NmeaDecoder::new(limits);
    let mut out = Vec::new();
    d.push([rmc(0.0, 2.0), rmc(0.2, 2.8)].concat().as_bytes(), 1.0, &mut |e| {
        out.push(e)
    });
    assert!(reason(&out[1]).contains("max acceleration 1 m/s²"), "{out:?}");
}

#[test]
fn lines_longer_than_the_limit_are_rejected_once_without_growing() {
    let long = format!("${}\r\n", "A".repeat(100_000));
    let e = decode(format!("{long}{}", rmc(0.0, 2.0)).as_bytes());
    assert_eq!(e.len(), 2, "{e:?}");
    assert!(reason(&e[0]).contains("longer than 256 bytes"), "{e:?}");
    assert!(speed(&e[1]).is_some());
    // 256 bytes is still a line (a bad one here); NMEA's own maximum is 82.
    assert_eq!(nmea::MAX_LINE, 256);
    let e = decode(format!("${}\r\n", "A".repeat(255)).as_bytes());
    assert!(reason(&e[0]).contains("truncated"), "{e:?}");
}

#[test]
fn gps_uris_parse_and_their_errors_name_what_is_wrong() {
    let ok = |s: &str| parse_gps_uri(s).unwrap_or_else(|e| panic!("{s}: {e}"));
    assert_eq!(
        ok("nmea-serial:/dev/ttyUSB0?baud=4800").device,
        GpsDevice::Serial {
            path: "/dev/ttyUSB0".into(),
            baud: 4800
        }
    );
    assert_eq!(
        ok("nmea-serial:/dev/ttyACM0").device,
        GpsDevice::Serial {
            path: "/dev/ttyACM0".into(),
            baud: 4800
        }
    );
    assert_eq!(
        ok("nmea-udp:127.0.0.1:10110").device,
        GpsDevice::Udp {
            bind: "127.0.0.1:10110".parse().unwrap(),
            from: UdpSender::First,
        }
    );
    assert_eq!(
        ok("nmea-udp:[::]:10110").device,
        GpsDevice::Udp {
            bind: "[::]:10110".parse().unwrap(),
            from: UdpSender::First,
        }
    );
    assert_eq!(
        ok("gpsd://localhost:2947").device,
        GpsDevice::Gpsd {
            host: "localhost".into(),
            port: 2947
        }
    );
    assert_eq!(
        ok("gpsd:127.0.0.1:2947?max_accel=2.5").limits,
        GpsLimits {
            max_accel_mps2: 2.5,
            ..GpsLimits::default()
        }
    );
    assert_eq!(
        ok("nmea-serial:/dev/ttyUSB0?baud=9600").to_string(),
        "nmea-serial:/dev/ttyUSB0?baud=9600"
    );
    assert_eq!(ok("gpsd:[::1]:2947").to_string(), "gpsd:[::1]:2947");
    // `from=`: one sender's address and port, or any port of one host.
    for (uri, from) in [
        ("nmea-udp:0.0.0.0:10110", UdpSender::First),
        (
            "nmea-udp:0.0.0.0:10110?from=192.168.1.20:4001",
            UdpSender::Addr("192.168.1.20:4001".parse().unwrap()),
        ),
        (
            "nmea-udp:0.0.0.0:10110?from=192.168.1.20",
            UdpSender::Host("192.168.1.20".parse().unwrap()),
        ),
        (
            "nmea-udp:[::]:10110?from=[fe80::1]:4001",
            UdpSender::Addr("[fe80::1]:4001".parse().unwrap()),
        ),
        (
            "nmea-udp:[::]:10110?from=[fe80::1]",
            UdpSender::Host("fe80::1".parse().unwrap()),
        ),
    ] {
        let u = ok(uri);
        assert_eq!(
            u.device,
            GpsDevice::Udp {
                bind: match u.device {
                    GpsDevice::Udp { bind, .. } => bind,
                    _ => unreachable!(),
                },
                from
            },
            "{uri}"
        );
        assert_eq!(u.to_string(), uri);
    }
    let err = |s: &str| {
        parse_gps_uri(s)
            .map(|u| panic!("{s} parsed as {u:?}"))
            .unwrap_err()
            .to_string()
    };
    for (uri, want) in [
        (
            "nmea-tcp:1.2.3.4:10110",
            "unknown scheme \"nmea-tcp\" (expected one of nmea-serial:PATH[?baud=N], nmea-udp:IP:PORT, gpsd:HOST:PORT)",
        ),
        ("/dev/ttyUSB0", "unknown scheme \"\""),
        (
            "nmea-serial:",
            "no device path (expected e.g. nmea-serial:/dev/ttyUSB0?baud=4800)",
        ),
        ("nmea-serial:?baud=4800", "no device path"),
        ("nmea-udp:", "no host and port"),
        ("nmea-udp:127.0.0.1", "no port"),
        ("nmea-udp::10110", "no host"),
        ("gpsd:localhost:", "no port"),
        ("gpsd:localhost:99999", "invalid port \"99999\" (expected 0 ..= 65535)"),
        (
            "nmea-udp:example.org:10110",
            "invalid address to listen on \"example.org\" (expected an IP address",
        ),
        (
            "nmea-serial:/dev/ttyUSB0?baud=4801",
            "invalid baud \"4801\" (expected one of 1200, 2400, 4800, 9600",
        ),
        (
            "nmea-serial:/dev/ttyUSB0?parity=none",
            "unknown parameter \"parity\" (expected baud, max_accel)",
        ),
        (
            "gpsd:localhost:2947?baud=4800",
            "unknown parameter \"baud\" (expected max_accel)",
        ),
        (
            "gpsd:localhost:2947?max_accel=0",
            "invalid max_accel \"0\" (expected m/s², 0.1 ..= 100)",
        ),
        (
            "gpsd:localhost:2947?max_accel",
            "invalid parameter \"max_accel\" (expected name=value)",
        ),
        (
            "nmea-udp:0.0.0.0:10110?from=gps.local",
            "invalid from \"gps.local\" (expected the sender's IP address, with or without its port",
        ),
        (
            "gpsd:localhost:2947?from=127.0.0.1",
            "unknown parameter \"from\" (expected max_accel)",
        ),
        (
            "nmea-udp:0.0.0.0:10110?baud=4800",
            "unknown parameter \"baud\" (expected from, max_accel)",
        ),
    ] {
        let e = err(uri);
        assert!(e.contains(want), "{uri}: {e:?} should contain {want:?}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Arbitrary bytes: never a panic, only rejections or (rarely) readings, at most one event
    /// per line or `$` plus one.
    #[test]
    fn arbitrary_bytes_give_only_counted_rejections(bytes in proptest::collection::vec(any::<u8>(), 0..2000)) {
        let e = decode(&bytes);
        let breaks = bytes.iter().filter(|&&b| matches!(b, b'\r' | b'\n' | b'$')).count();
        prop_assert!(e.len() <= breaks + 1 + bytes.len() / nmea::MAX_LINE);
        prop_assert!(e.iter().all(|e| is_rejected(e) || speed(e).is_some()), "{:?}", e);
    }

    /// Bytes that look like NMEA (the characters of sentences) rather than noise.
    #[test]
    fn nmea_like_text_never_panics(text in "[$*,.0-9A-Z\r\n]{0,400}") {
        let e = decode(text.as_bytes());
        prop_assert!(e.iter().all(|e| is_rejected(e) || speed(e).is_some()), "{:?}", e);
    }

    /// A valid sentence with one byte between `$` and `*` changed is rejected (the checksum,
    /// or the line cut in two), and the sentence after it still reads.
    #[test]
    fn one_corrupt_byte_is_rejected(v in 0.0f64..20.0, at in 1usize..60, byte in any::<u8>()) {
        let good = rmc(0.0, v);
        let star = good.find('*').unwrap();
        let at = 1 + at % (star - 1);
        let mut bad = good.clone().into_bytes();
        prop_assume!(bad[at] != byte);
        bad[at] = byte;
        bad.extend_from_slice(rmc(0.2, v).as_bytes());
        let e = decode(&bad);
        let readings: Vec<_> = e.iter().filter_map(speed).collect();
        prop_assert_eq!(readings.len(), 1, "{:?}", e);
        prop_assert!((readings[0] - knots_mps(v)).abs() < 1e-9);
        prop_assert!(e.iter().any(is_rejected), "{:?}", e);
    }

    /// A sentence cut anywhere, then a good one: one rejection, one reading.
    #[test]
    fn a_cut_sentence_is_rejected(v in 0.0f64..20.0, cut in 1usize..70) {
        let good = rmc(0.0, v);
        let cut = 1 + cut % (good.find('*').unwrap() + 2);
        let e = decode(format!("{}{}", &good[..cut], rmc(0.2, v)).as_bytes());
        prop_assert_eq!(e.len(), 2, "{:?}", e);
        prop_assert!(reason(&e[0]).contains("truncated") || reason(&e[0]).contains("checksum"), "{:?}", e);
        prop_assert!(speed(&e[1]).is_some());
    }
}

fn is_rejected(e: &SensorEvent) -> bool {
    matches!(e, SensorEvent::Rejected { .. })
}

// ---------------------------------------------------------------------------------------------
// A log from the simulator.

/// `gps.nmea` of a short simulated pass (trapezoid to 2 m/s over 8 m; tiny frames).
fn sim_log(dir: &Path) -> String {
    let mut config = SimConfig::preset("june").unwrap();
    config.length_m = 8.0;
    config.camera.width_px = 32;
    config.camera.height_px = 24;
    config.camera.fps = 5.0;
    config.camera.exposure_s = 0.0;
    config.motion = MotionProfile::Trapezoid {
        cruise_mps: 2.0,
        accel_mps2: 1.0,
        decel_mps2: 1.0,
    };
    write_recording(&config, dir, &mut |_, _| {}).unwrap();
    std::fs::read_to_string(dir.join("gps.nmea")).unwrap()
}

/// The RMC speeds of a log, m/s, as the sentences carry them (knots, three decimals).
fn log_speeds(log: &str) -> Vec<f64> {
    log.lines()
        .filter(|l| l.starts_with("$GPRMC"))
        .map(|l| l.split(',').nth(7).unwrap().parse::<f64>().unwrap() * MPS_PER_KNOT)
        .collect()
}

#[test]
fn the_simulator_log_decodes_to_its_speeds() {
    let dir = tempfile::tempdir().unwrap();
    let log = sim_log(dir.path());
    let e = decode(log.as_bytes());
    let got: Vec<_> = e.iter().map(|e| speed(e).unwrap_or_else(|| panic!("{e:?}"))).collect();
    assert_eq!(got, log_speeds(&log));
    assert!(got.len() > 20);
}

/// The URI of `device` with the default limits.
fn gps(device: GpsDevice) -> GpsUri {
    GpsUri {
        device,
        limits: GpsLimits::default(),
    }
}

// ---------------------------------------------------------------------------------------------
// UDP.

#[test]
fn udp_datagrams_of_one_or_several_sentences_give_readings() {
    let dir = tempfile::tempdir().unwrap();
    let log = sim_log(dir.path());
    let want = log_speeds(&log);
    let (tx, rx) = channel();
    let handle = spawn_gps(
        &gps(GpsDevice::Udp {
            bind: "127.0.0.1:0".parse().unwrap(),
            from: UdpSender::First,
        }),
        3,
        Clock::new(),
        tx,
    )
    .unwrap();
    let to = handle.local_addr().unwrap();
    assert_ne!(to.port(), 0);
    let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
    let lines: Vec<&str> = log.split_inclusive('\n').collect();
    // First half: one fix (RMC + VTG) per datagram; second half: one sentence per datagram,
    // without its line end (the datagram's end ends it). A corrupt datagram in between.
    let half = (lines.len() / 2) & !1;
    for pair in lines[..half].chunks(2) {
        sender.send_to(pair.concat().as_bytes(), to).unwrap();
    }
    sender.send_to(b"$GPRMC,garbage*00", to).unwrap();
    for l in &lines[half..] {
        sender.send_to(l.trim_end().as_bytes(), to).unwrap();
    }
    let mut got = Vec::new();
    let mut rejected = Vec::new();
    while got.len() < want.len() {
        match rx.recv_timeout(PATIENCE).expect("a reading for every fix sent") {
            SensorMessage {
                sensor: 3,
                event: SensorEvent::Reading(r),
                ..
            } => {
                assert!(r.fix.is_some());
                got.push(r.speed_mps.unwrap());
            }
            SensorMessage {
                sensor: 3,
                event: SensorEvent::Rejected { reason },
                ..
            } => rejected.push(reason),
            m => panic!("{m:?}"),
        }
    }
    assert_eq!(got, want);
    assert_eq!(rejected.len(), 1, "{rejected:?}");
    assert!(rejected[0].contains("bad checksum"), "{rejected:?}");
    handle.stop();
}

/// The hostile test's lone GPS, through the decoder into the fusion: 2 m/s, then a plausible
/// 8 m/s for 5 s. The decoder's own check (5 m/s²) passes the 8 m/s after about 1.1 s; the
/// fusion's bound (2 m/s²) never takes it: no speed from then on, and the odometer never runs
/// faster than 2 m/s.
#[test]
fn a_lone_gps_jump_through_the_decoder_is_never_adopted_by_the_fusion() {
    use sflm_control::{FusionConfig, SensorConfig, SpeedFusion, SpeedSource};
    let mut decoder = NmeaDecoder::new(GpsLimits::default());
    let mut fusion = SpeedFusion::new(FusionConfig::default(), vec![SensorConfig::gps("gps")], None).unwrap();
    let (mut passed_on, mut odometer, mut none_from) = (Vec::new(), 0.0, None);
    for k in 0..500 {
        let t = k as f64 * 0.02;
        if k % 10 == 0 {
            let v = if t < 5.0 { 2.0 } else { 8.0 };
            decoder.push(rmc(t, v).as_bytes(), t, &mut |event| {
                if speed(&event).is_some_and(|s| s > 5.0) {
                    passed_on.push(t);
                }
                fusion.push(SensorMessage {
                    sensor: 0,
                    t_s: t,
                    event,
                });
            });
        }
        match fusion.at(t) {
            Ok(s) => {
                assert!(none_from.is_none(), "t {t}: {s:?} after the fail-safe");
                assert!(s.speed_mps < 2.3, "t {t}: {s:?}");
                odometer = s.odometer_m;
            }
            Err(_) if t > 1.0 => {
                none_from.get_or_insert(t);
            }
            Err(_) => {}
        }
    }
    // The decoder did pass the jump on, the fusion refused it at once, and held.
    assert!(
        passed_on.first().is_some_and(|&t| (5.9..6.5).contains(&t)),
        "{passed_on:?}"
    );
    assert_eq!(none_from, passed_on.first().copied());
    assert!(odometer <= 2.0 * 6.5, "{odometer} m");
    assert_eq!(fusion.counters(0).unwrap().beyond_bound, 1);
}

/// A UDP source on a free loopback port taking datagrams from `from`, as sensor 0.
fn udp_source(from: UdpSender) -> (sflm_io::GpsHandle, std::net::SocketAddr, Receiver<SensorMessage>) {
    let (tx, rx) = channel();
    let uri = gps(GpsDevice::Udp {
        bind: "127.0.0.1:0".parse().unwrap(),
        from,
    });
    let handle = spawn_gps(&uri, 0, Clock::new(), tx).unwrap();
    let to = handle.local_addr().unwrap();
    (handle, to, rx)
}

/// The hostile test's second sender: two programs on the same port at 2.0 and 2.4 m/s. The
/// first one heard is the source; every datagram of the other is refused, named and counted
/// by the fusion, and the reference never moves off 2.0 m/s.
#[test]
fn udp_source_refuses_a_second_sender() {
    use sflm_control::{FusionConfig, SensorConfig, SpeedFusion};
    let (handle, to, rx) = udp_source(UdpSender::First);
    let (real, spoofer) = (
        UdpSocket::bind("127.0.0.1:0").unwrap(),
        UdpSocket::bind("127.0.0.1:0").unwrap(),
    );
    let spoofer_addr = spoofer.local_addr().unwrap();
    let mut fusion = SpeedFusion::new(FusionConfig::default(), vec![SensorConfig::gps("udp")], None).unwrap();
    real.send_to(rmc(0.0, 2.0).as_bytes(), to).unwrap();
    let first = rx.recv_timeout(PATIENCE).expect("the first sender's reading");
    assert_eq!(speed(&first.event), Some(knots_mps(2.0)), "{first:?}");
    fusion.push(first);
    const FIXES: usize = 20;
    for k in 1..=FIXES {
        real.send_to(rmc(k as f64 * 0.1, 2.0).as_bytes(), to).unwrap();
        spoofer.send_to(rmc(k as f64 * 0.1 + 0.05, 2.4).as_bytes(), to).unwrap();
    }
    let (mut readings, mut refused) = (1, 0);
    while readings <= FIXES || refused < FIXES {
        let m = rx
            .recv_timeout(PATIENCE)
            .unwrap_or_else(|e| panic!("{readings} readings, {refused} refused: {e}"));
        match &m.event {
            SensorEvent::Reading(_) => {
                assert_eq!(speed(&m.event), Some(knots_mps(2.0)), "only the first sender's speeds");
                readings += 1;
            }
            SensorEvent::Rejected { reason } => {
                let want = format!(
                    "datagram from {spoofer_addr} refused: this source takes its first sender {} only",
                    real.local_addr().unwrap()
                );
                assert_eq!(reason, &want);
                refused += 1;
            }
            e => panic!("{e:?}"),
        }
        fusion.push(m);
    }
    handle.stop();
    assert_eq!((readings, refused), (FIXES + 1, FIXES));
    let mut flips = 0;
    let mut last = None;
    for k in 0..=40 {
        use sflm_control::SpeedSource;
        let v = fusion.at(k as f64 * 0.05).map(|s| s.speed_mps).unwrap_or(f64::NAN);
        if last.is_some_and(|l: f64| (l - v).abs() > 0.2) {
            flips += 1;
        }
        last = Some(v);
    }
    assert_eq!(flips, 0);
    assert_eq!(fusion.counters(0).unwrap().rejected, FIXES as u64);
    let refusals = fusion
        .drain_events()
        .iter()
        .filter(|e| e.text.contains("refused"))
        .count();
    assert_eq!(refusals, FIXES);
}

/// `from=IP:PORT`: only that sender is taken, even when another one is heard first; `from=IP`
/// takes any port of that host (an IPv4 sender on an IPv6 socket included).
#[test]
fn udp_source_pinned_to_from_address() {
    let (allowed, other) = (
        UdpSocket::bind("127.0.0.1:0").unwrap(),
        UdpSocket::bind("127.0.0.1:0").unwrap(),
    );
    let allowed_addr = allowed.local_addr().unwrap();
    let (handle, to, rx) = udp_source(UdpSender::Addr(allowed_addr));
    other.send_to(rmc(0.0, 3.0).as_bytes(), to).unwrap();
    let e = next(&rx, "the refusal of the other sender");
    assert!(
        reason(&e).contains(&format!("refused: this source takes {allowed_addr} only")),
        "{e:?}"
    );
    allowed.send_to(rmc(0.1, 2.0).as_bytes(), to).unwrap();
    other.send_to(rmc(0.2, 3.0).as_bytes(), to).unwrap();
    allowed.send_to(rmc(0.3, 2.0).as_bytes(), to).unwrap();
    let n = std::cell::Cell::new(0);
    let seen = until(&rx, "two readings", |e| {
        n.set(n.get() + usize::from(speed(e).is_some()));
        n.get() == 2
    });
    let speeds: Vec<f64> = seen.iter().filter_map(speed).collect();
    assert_eq!(speeds, [knots_mps(2.0); 2], "{seen:?}");
    assert_eq!(seen.iter().filter(|e| is_rejected(e)).count(), 1, "{seen:?}");
    handle.stop();
    // Any port of the host.
    let host = UdpSender::Host("127.0.0.1".parse().unwrap());
    assert!(host.accepts(None, "127.0.0.1:4001".parse().unwrap()));
    assert!(host.accepts(None, "[::ffff:127.0.0.1]:5000".parse().unwrap()));
    assert!(!host.accepts(None, "127.0.0.2:4001".parse().unwrap()));
    let first = UdpSender::First;
    assert!(first.accepts(None, "10.0.0.1:4001".parse().unwrap()));
    assert!(!first.accepts(Some("10.0.0.1:4001".parse().unwrap()), "10.0.0.1:4002".parse().unwrap()));
}

// ---------------------------------------------------------------------------------------------
// Serial ports on pseudo-terminals.

#[cfg(unix)]
mod serial {
    use super::*;
    use serialport::{SerialPort, TTYPort};
    use std::io::Write;
    use std::process::{Child, Command, Stdio};

    #[test]
    fn a_pty_serial_port_gives_readings_rejections_and_lost_when_closed() {
        let (mut master, slave) = TTYPort::pair().expect("a pseudo-terminal pair");
        let path = slave.name().expect("the pty's slave has a path");
        let (tx, rx) = channel();
        let handle = spawn_gps(
            &gps(GpsDevice::Serial {
                path: path.clone(),
                baud: 4800,
            }),
            0,
            Clock::new(),
            tx,
        )
        .unwrap();
        // Until the backend has opened the port, what is written may be read by nobody: send
        // a fix until the first reading comes.
        let end = Instant::now() + PATIENCE;
        let first = loop {
            master.write_all(rmc(0.0, 2.0).as_bytes()).unwrap();
            if let Ok(m) = rx.recv_timeout(Duration::from_millis(200)) {
                break m.event;
            }
            assert!(Instant::now() < end, "no event from {path}");
        };
        drop(slave);
        assert!((speed(&first).unwrap() - knots_mps(2.0)).abs() < 1e-12, "{first:?}");
        while rx.recv_timeout(Duration::from_millis(300)).is_ok() {}
        let good = rmc(0.4, 2.1);
        let mut bad_sum = good.clone().into_bytes();
        bad_sum[10] ^= 1;
        let script: Vec<(Vec<u8>, &str)> = vec![
            (bad_sum, "bad checksum"),
            (b"$GPRMC,100000.6".to_vec(), "truncated"),
            (rmc(0.8, 2.2).into_bytes(), ""),
            (b"\xff\xfe\x00\x01\r\n".to_vec(), "binary data"),
            (sentence("GPRMC,100001.00,V,,,,,,,150622,,,N").into_bytes(), "void fix"),
            (rmc(1.2, 9.0).into_bytes(), "impossible speed jump"),
            (format!("${}\r\n", "X".repeat(400)).into_bytes(), "longer than 256"),
            (rmc(1.4, 2.3).into_bytes(), ""),
        ];
        for (bytes, _) in &script {
            master.write_all(bytes).unwrap();
        }
        for (_, want) in &script {
            let e = next(&rx, if want.is_empty() { "a reading" } else { want });
            if want.is_empty() {
                assert!(speed(&e).is_some(), "{e:?}");
            } else {
                assert!(reason(&e).contains(want), "{e:?} should name {want:?}");
            }
        }
        drop(master);
        let e = next(&rx, "Lost");
        assert!(
            matches!(&e, SensorEvent::Lost { reason } if reason.contains(&path)),
            "{e:?}"
        );
        handle.stop();
    }

    /// A `socat` linking two ptys, killed on drop (also when a test fails).
    struct Socat(Child);

    impl Drop for Socat {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }

    /// `socat` on PATH, or a failure saying what to install.
    fn socat(dir: &Path) -> Socat {
        Socat(
            Command::new("socat")
                .arg(format!("pty,raw,echo=0,link={}", dir.join("gps").display()))
                .arg(format!("pty,raw,echo=0,link={}", dir.join("feed").display()))
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap_or_else(|e| panic!("cannot run socat ({e}): install it (Debian: apt-get install socat)")),
        )
    }

    fn wait_for(path: &Path) {
        let end = Instant::now() + PATIENCE;
        while !path.exists() {
            assert!(Instant::now() < end, "{} never appeared", path.display());
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Feeds fixes into `feed` until the backend reports `what`.
    fn feed_until(
        feed: &Path,
        rx: &Receiver<SensorMessage>,
        what: &str,
        t0_s: f64,
        stop: impl Fn(&SensorEvent) -> bool,
    ) -> Vec<SensorEvent> {
        let mut f = std::fs::OpenOptions::new().write(true).open(feed).unwrap();
        let end = Instant::now() + PATIENCE;
        let mut seen = Vec::new();
        for k in 0.. {
            f.write_all(rmc(t0_s + 0.2 * f64::from(k), 2.0).as_bytes()).unwrap();
            while let Ok(m) = rx.recv_timeout(Duration::from_millis(100)) {
                let done = stop(&m.event);
                seen.push(m.event);
                if done {
                    return seen;
                }
            }
            assert!(Instant::now() < end, "no {what}; got {seen:?}");
        }
        unreachable!()
    }

    #[test]
    fn a_serial_port_that_goes_away_is_lost_then_restored_when_back() {
        let dir = tempfile::tempdir().unwrap();
        let gps = dir.path().join("gps");
        let first = socat(dir.path());
        wait_for(&gps);
        wait_for(&dir.path().join("feed"));
        let (tx, rx) = channel();
        let handle = spawn_gps(
            &super::gps(GpsDevice::Serial {
                path: gps.to_str().unwrap().into(),
                baud: 9600,
            }),
            1,
            Clock::new(),
            tx,
        )
        .unwrap();
        feed_until(&dir.path().join("feed"), &rx, "reading", 0.0, |e| speed(e).is_some());
        drop(first);
        let seen = until(&rx, "Lost", |e| matches!(e, SensorEvent::Lost { .. }));
        assert!(seen.iter().all(|e| !matches!(e, SensorEvent::Restored)), "{seen:?}");
        // The port comes back under the same name: the backend reopens it.
        let _ = std::fs::remove_file(&gps);
        let _ = std::fs::remove_file(dir.path().join("feed"));
        let _second = socat(dir.path());
        wait_for(&gps);
        wait_for(&dir.path().join("feed"));
        let seen = feed_until(&dir.path().join("feed"), &rx, "reading after Restored", 100.0, |e| {
            speed(e).is_some()
        });
        let restored = seen.iter().position(|e| matches!(e, SensorEvent::Restored));
        assert!(
            restored.is_some_and(|i| i + 1 < seen.len()),
            "Restored before the reading: {seen:?}"
        );
        handle.stop();
    }
}

// ---------------------------------------------------------------------------------------------
// The real gpsd, fed by gpsfake.

#[cfg(unix)]
mod gpsd {
    use super::*;
    use std::net::{TcpListener, TcpStream};
    use std::process::{Child, Command, Stdio};

    /// A gpsfake (and its gpsd) in a process group of its own, killed as a group on drop.
    struct GpsFake {
        child: Child,
    }

    impl GpsFake {
        /// Starts `gpsfake` replaying `log` on loopback `port`, and waits until gpsd listens.
        fn start(log: &Path, port: u16) -> Self {
            use std::os::unix::process::CommandExt;
            // -n: feed without waiting for a client (this gpsfake otherwise never starts feeding
            // a JSON watcher); -1: the log once; -c 0.05: 0.1 s per fix (RMC + VTG); -q: quiet.
            let child = Command::new("gpsfake")
                .args(["-q", "-n", "-1", "-c", "0.05", "-P", &port.to_string()])
                .arg(log)
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .process_group(0)
                .spawn()
                .unwrap_or_else(|e| {
                    panic!("cannot run gpsfake ({e}): install gpsd and gpsd-clients (Debian: apt-get install gpsd gpsd-clients)")
                });
            let end = Instant::now() + PATIENCE;
            while TcpStream::connect(("127.0.0.1", port)).is_err() {
                assert!(
                    Instant::now() < end,
                    "gpsd from gpsfake never listened on 127.0.0.1:{port}"
                );
                std::thread::sleep(Duration::from_millis(20));
            }
            Self { child }
        }

        /// SIGTERM to the group, SIGKILL after 5 s if gpsfake is still there (it can outlive
        /// its gpsd), then reaps it.
        fn stop(&mut self) {
            let group = format!("-{}", self.child.id());
            let signal = |sig: &str| {
                let _ = Command::new("kill")
                    .args([sig, "--", &group])
                    .stderr(Stdio::null())
                    .status();
            };
            signal("-TERM");
            let end = Instant::now() + Duration::from_secs(5);
            while matches!(self.child.try_wait(), Ok(None)) && Instant::now() < end {
                std::thread::sleep(Duration::from_millis(20));
            }
            signal("-KILL");
            let _ = self.child.wait();
        }
    }

    impl Drop for GpsFake {
        fn drop(&mut self) {
            self.stop();
        }
    }

    fn free_port() -> u16 {
        TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
    }

    /// Whether `got` is, in order, a subsequence of `want`, each within `tol`.
    fn in_order_within(got: &[f64], want: &[f64], tol: f64) -> bool {
        let mut w = want.iter();
        got.iter().all(|g| w.any(|v| (v - g).abs() <= tol))
    }

    #[test]
    fn gpsd_fed_by_gpsfake_gives_the_logs_speeds_and_reconnects() {
        let dir = tempfile::tempdir().unwrap();
        let log = sim_log(dir.path());
        let want = log_speeds(&log);
        let path = dir.path().join("gps.nmea");
        let port = free_port();
        let mut fake = GpsFake::start(&path, port);
        let (tx, rx) = channel();
        let handle = spawn_gps(
            &super::gps(GpsDevice::Gpsd {
                host: "127.0.0.1".into(),
                port,
            }),
            2,
            Clock::new(),
            tx,
        )
        .unwrap();
        let mut got = Vec::new();
        let mut others = Vec::new();
        while got.len() < 8 {
            match next(&rx, "TPV readings from gpsd") {
                SensorEvent::Reading(r) => {
                    let fix = r.fix.expect("a TPV with a fix has a position");
                    assert!(
                        (fix.lat_deg - 44.8).abs() < 1e-3 && (fix.lon_deg - 10.3).abs() < 1e-3,
                        "{fix:?}"
                    );
                    got.push(r.speed_mps.unwrap());
                }
                e => others.push(e),
            }
        }
        // gpsd prints speeds in m/s with three decimals; the log has knots with three.
        assert!(
            in_order_within(&got, &want, 0.0011),
            "gpsd's speeds {got:?} are not the log's {want:?}"
        );
        assert!(
            others.iter().all(|e| matches!(e, SensorEvent::Rejected { .. })),
            "{others:?}"
        );
        // gpsd goes away: Lost; a new one on the same port: Restored, then readings again.
        fake.stop();
        let seen = until(&rx, "Lost", |e| matches!(e, SensorEvent::Lost { .. }));
        let SensorEvent::Lost { reason } = seen.last().unwrap() else {
            unreachable!()
        };
        assert!(reason.contains(&format!("gpsd at 127.0.0.1:{port}")), "{reason}");
        let _again = GpsFake::start(&path, port);
        let seen = until(&rx, "Restored", |e| matches!(e, SensorEvent::Restored));
        assert!(seen.iter().all(|e| !matches!(e, SensorEvent::Reading(_))), "{seen:?}");
        let seen = until(&rx, "a reading after Restored", |e| speed(e).is_some());
        assert!(in_order_within(&[speed(seen.last().unwrap()).unwrap()], &want, 0.0011));
        handle.stop();
    }
}
