//! `--speed-source URI` (repeatable): where `sflm run` gets its speed and odometer.
//!
//! * `const:V` — a constant speed, m/s (`--speed V` is the shorthand);
//! * `csv:FILE` — a trajectory, CSV `t_s,x_m,speed_mps[,…]` with a header (a recording's
//!   `trajectory.csv`);
//! * `sim` — the input's own trajectory (the simulated pass, or a recording's);
//! * `encoder:gpiochip0:17?ticks_per_m=…` — a wheel encoder on a GPIO line (feature `gpio`);
//! * `nmea-serial:/dev/ttyUSB0?baud=4800`, `nmea-udp:127.0.0.1:10110`, `gpsd:127.0.0.1:2947` — a GPS;
//! * `optical` — the speed the camera itself measures on the canopy (`Z·d / (f·Δt)`), as a
//!   cross-check: it needs another source, since the canopy's distance comes from the odometer.
//!
//! One trajectory source (`const`, `csv`, `sim`) is used as it is. Several sources, or any
//! device, go through [`SpeedFusion`]: readings on a channel from the devices' threads, outlier
//! rejection, staleness, encoder slip against GPS, every switch logged. Devices stamp their
//! readings on the run's [`Clock`]; frames from files are put on it when they are first paced,
//! so live devices need a live camera or `--realtime`.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, Sender, channel};

use crate::{Context, Result, bail};
use sflm_control::{
    Clock, FusionConfig, FusionEvent, GeoFix, SensorConfig, SensorEvent, SensorMessage, SourceError, SpeedFusion,
    SpeedReading, SpeedSample, SpeedSource, TrajectoryPoint, TrajectorySpeed,
};
use sflm_io::encoder::{EncoderConfig, GpioEncoder};
use sflm_io::{GpsHandle, GpsUri, parse_gps_uri, spawn_gps};

/// A parsed `--speed-source`.
#[derive(Debug, Clone, PartialEq)]
pub enum SpeedUri {
    /// `const:V`.
    Const(f64),
    /// `csv:FILE`.
    Csv(PathBuf),
    /// `sim`.
    Sim,
    /// `encoder:…`.
    Encoder(EncoderConfig),
    /// `nmea-serial:`, `nmea-udp:`, `gpsd:`.
    Gps(GpsUri),
    /// `optical`.
    Optical,
}

impl SpeedUri {
    /// True for a device read on its own thread (stamped on the run's clock).
    pub fn is_device(&self) -> bool {
        matches!(self, SpeedUri::Encoder(_) | SpeedUri::Gps(_))
    }

    /// A name for messages.
    pub fn name(&self) -> String {
        match self {
            SpeedUri::Const(v) => format!("const:{v}"),
            SpeedUri::Csv(p) => format!("csv:{}", p.display()),
            SpeedUri::Sim => "sim".into(),
            SpeedUri::Encoder(c) => c.uri.clone(),
            SpeedUri::Gps(g) => g.to_string(),
            SpeedUri::Optical => "optical".into(),
        }
    }
}

/// Parses one `--speed-source`.
pub fn parse_speed_source(s: &str) -> Result<SpeedUri, String> {
    let s = s.trim();
    let (scheme, rest) = s.split_once(':').unwrap_or((s, ""));
    match scheme {
        "const" => match rest.parse::<f64>() {
            Ok(v) if v.is_finite() && (0.0..=10.0).contains(&v) => Ok(SpeedUri::Const(v)),
            _ => Err(format!(
                "invalid speed source {s:?}: const:V needs a speed 0 ..= 10 m/s"
            )),
        },
        "csv" if !rest.is_empty() => Ok(SpeedUri::Csv(PathBuf::from(rest))),
        "csv" => Err(format!("invalid speed source {s:?}: csv:FILE needs a file")),
        "sim" if rest.is_empty() => Ok(SpeedUri::Sim),
        "optical" if rest.is_empty() => Ok(SpeedUri::Optical),
        "encoder" => EncoderConfig::parse(s)
            .map(SpeedUri::Encoder)
            .map_err(|e| e.to_string()),
        "nmea-serial" | "nmea-udp" | "gpsd" => parse_gps_uri(s).map(SpeedUri::Gps).map_err(|e| e.to_string()),
        _ => Err(format!(
            "unknown speed source {s:?} (expected const:V, csv:FILE, sim, encoder:CHIP:LINE?ticks_per_m=…, \
             nmea-serial:PORT, nmea-udp:HOST:PORT, gpsd:HOST:PORT or optical)"
        )),
    }
}

/// Reads a trajectory CSV (`csv:FILE`) through the recording format's reader
/// (`sflm_sim::read_trajectory`): a header naming `t_s`, `x_m` and `speed_mps` in any order,
/// then one row per sample.
pub fn read_trajectory(path: &Path) -> Result<Vec<TrajectoryPoint>> {
    let samples = sflm_sim::read_trajectory(path).with_context(|| format!("the trajectory {}", path.display()))?;
    Ok(sflm_sim::trajectory_points(&samples))
}

/// What the fused speed source tells the run's outputs between steps, on a channel (the
/// source and the outputs are driven by the same loop, one after the other).
#[derive(Debug, Clone)]
pub enum Tap {
    /// A switch or a rejection, to log.
    Event(FusionEvent),
    /// A GPS fix with the odometer at its time, for the as-applied map.
    Fix(f64, GeoFix),
    /// Clock time minus frame time (sent at the first question): where optical readings go.
    Offset(f64),
}

/// The fused speed source: a [`SpeedFusion`] fed from the devices' channel, passing its events,
/// fixes and clock offset on to the run's outputs ([`Tap`]).
#[derive(Debug)]
pub struct Fused {
    fusion: SpeedFusion,
    rx: Receiver<SensorMessage>,
    clock: Clock,
    /// Frame time → clock time, set at the first question.
    offset_s: Option<f64>,
    /// Fixes waiting for the odometer at their time: `(clock time, fix)`.
    pending_fixes: Vec<(f64, GeoFix)>,
    gps_latency_s: f64,
    taps: Sender<Tap>,
}

impl SpeedSource for Fused {
    fn at(&mut self, t_s: f64) -> Result<SpeedSample, SourceError> {
        let offset = match self.offset_s {
            Some(o) => o,
            None => {
                let o = self.clock.now_s() - t_s;
                self.offset_s = Some(o);
                // The outputs may be gone at the end of a run: nothing to tell then.
                let _ = self.taps.send(Tap::Offset(o));
                o
            }
        };
        let t = t_s + offset;
        while let Ok(msg) = self.rx.try_recv() {
            if let SensorEvent::Reading(SpeedReading {
                fix: Some(fix), t_s, ..
            }) = msg.event
            {
                self.pending_fixes.push((t_s - self.gps_latency_s, fix));
            }
            self.fusion.push(msg);
        }
        let sample = self.fusion.at(t);
        for e in self.fusion.drain_events() {
            let _ = self.taps.send(Tap::Event(e));
        }
        if let Ok(s) = &sample {
            // The odometer at a fix's time, from the speed now (fixes are a fraction of a
            // second old).
            let (now, speed) = (t, s.speed_mps);
            let odometer = s.odometer_m;
            let taps = &self.taps;
            self.pending_fixes.retain(|&(tf, fix)| {
                if tf <= now {
                    let _ = taps.send(Tap::Fix((odometer - speed * (now - tf)).max(0.0), fix));
                    false
                } else {
                    true
                }
            });
        }
        sample
    }
}

/// What [`build`] made besides the speed source: the devices' handles (dropping them stops
/// their threads), and where the optical readings go.
pub struct SpeedSetup {
    /// What it is, for the report.
    pub what: String,
    /// What the fused source tells the outputs; nothing for a single trajectory.
    pub taps: Option<Receiver<Tap>>,
    /// `(sensor index, channel)` for `optical`.
    pub optical: Option<(usize, Sender<SensorMessage>)>,
    /// True when a device feeds the fusion.
    pub live: bool,
    _gps: Vec<GpsHandle>,
    _encoders: Vec<GpioEncoder>,
}

impl std::fmt::Debug for SpeedSetup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SpeedSetup")
            .field("what", &self.what)
            .finish_non_exhaustive()
    }
}

/// Builds the speed source from the `--speed-source`s (at least one); `input` is the input's
/// own trajectory (`sim`), if it has one; a GPS drops out of the fusion after `gps_timeout_s`
/// of silence; the fusion bounds the readings' acceleration at `max_accel_mps2`.
pub fn build(
    uris: &[SpeedUri],
    input: Option<TrajectorySpeed>,
    clock: Clock,
    gps_timeout_s: f64,
    max_accel_mps2: f64,
) -> Result<(Box<dyn SpeedSource>, SpeedSetup)> {
    if uris.is_empty() {
        bail!("no speed source given");
    }
    if let [only] = uris {
        let source: Box<dyn SpeedSource> = match only {
            SpeedUri::Const(v) => Box::new(sflm_control::ConstantSpeed::new(*v, 0.0)?),
            SpeedUri::Csv(p) => Box::new(
                TrajectorySpeed::new(read_trajectory(p)?).with_context(|| format!("--speed-source {}", only.name()))?,
            ),
            SpeedUri::Sim => Box::new(input.context(
                "--speed-source sim: the input has no trajectory (only the simulated pass and recordings have one)",
            )?),
            SpeedUri::Optical => {
                bail!("--speed-source optical is a cross-check: give another speed source too (it needs the odometer)")
            }
            _ => return fused(uris, clock, gps_timeout_s, max_accel_mps2),
        };
        return Ok((
            source,
            SpeedSetup {
                what: only.name(),
                taps: None,
                optical: None,
                live: false,
                _gps: Vec::new(),
                _encoders: Vec::new(),
            },
        ));
    }
    if let Some(u) = uris.iter().find(|u| matches!(u, SpeedUri::Csv(_) | SpeedUri::Sim)) {
        bail!(
            "--speed-source {}: a recorded trajectory is used alone, not fused with other sources",
            u.name()
        );
    }
    fused(uris, clock, gps_timeout_s, max_accel_mps2)
}

fn fused(
    uris: &[SpeedUri],
    clock: Clock,
    gps_timeout_s: f64,
    max_accel_mps2: f64,
) -> Result<(Box<dyn SpeedSource>, SpeedSetup)> {
    let (tx, rx) = channel();
    let (taps_tx, taps) = channel();
    let mut sensors = Vec::new();
    let (mut gps, mut encoders, mut optical) = (Vec::new(), Vec::new(), None);
    let mut gps_latency_s = 0.0;
    for (i, u) in uris.iter().enumerate() {
        let name = u.name();
        match u {
            SpeedUri::Const(v) => sensors.push(SensorConfig::constant(name, *v)),
            SpeedUri::Encoder(c) => {
                sensors.push(SensorConfig::encoder(name.clone()));
                encoders.push(
                    GpioEncoder::open(c, i, clock, tx.clone()).with_context(|| format!("--speed-source {name}"))?,
                );
            }
            SpeedUri::Gps(g) => {
                let mut s = SensorConfig::gps(name.clone());
                s.timeout_s = gps_timeout_s;
                gps_latency_s = s.latency_s;
                sensors.push(s);
                gps.push(spawn_gps(g, i, clock, tx.clone()).with_context(|| format!("--speed-source {name}"))?);
            }
            SpeedUri::Optical => {
                sensors.push(SensorConfig::optical(name));
                optical = Some((i, tx.clone()));
            }
            SpeedUri::Csv(_) | SpeedUri::Sim => unreachable!("refused by build"),
        }
    }
    if uris.iter().all(|u| matches!(u, SpeedUri::Optical)) {
        bail!("--speed-source optical is a cross-check: give another speed source too (it needs the odometer)");
    }
    let config = FusionConfig {
        max_accel_mps2,
        ..FusionConfig::default()
    };
    let fusion = SpeedFusion::new(config, sensors, None).context("speed fusion")?;
    let what = format!(
        "fusion of {}",
        uris.iter().map(SpeedUri::name).collect::<Vec<_>>().join(", ")
    );
    let source = Box::new(Fused {
        fusion,
        rx,
        clock,
        offset_s: None,
        pending_fixes: Vec::new(),
        gps_latency_s,
        taps: taps_tx,
    });
    Ok((
        source,
        SpeedSetup {
            what,
            taps: Some(taps),
            optical,
            live: uris.iter().any(SpeedUri::is_device),
            _gps: gps,
            _encoders: encoders,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_scheme_parses_and_bad_ones_are_named() {
        assert_eq!(parse_speed_source("const:2.5"), Ok(SpeedUri::Const(2.5)));
        assert_eq!(parse_speed_source("sim"), Ok(SpeedUri::Sim));
        assert_eq!(parse_speed_source("optical"), Ok(SpeedUri::Optical));
        assert_eq!(parse_speed_source("csv:t.csv"), Ok(SpeedUri::Csv("t.csv".into())));
        assert!(matches!(
            parse_speed_source("gpsd:127.0.0.1:2947"),
            Ok(SpeedUri::Gps(_))
        ));
        assert!(matches!(
            parse_speed_source("nmea-udp:127.0.0.1:10110"),
            Ok(SpeedUri::Gps(_))
        ));
        assert!(matches!(
            parse_speed_source("encoder:gpiochip0:17?ticks_per_m=100"),
            Ok(SpeedUri::Encoder(_))
        ));
        for (s, want) in [
            ("const:-1", "0 ..= 10 m/s"),
            ("csv:", "needs a file"),
            ("radar:x", "unknown speed source"),
            ("encoder:gpiochip0:17", "ticks_per_m"),
            ("gpsd:", "gpsd"),
        ] {
            let e = parse_speed_source(s).unwrap_err();
            assert!(e.contains(want), "{s}: {e}");
        }
    }

    #[test]
    fn a_trajectory_csv_reads_by_its_header() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        std::fs::write(&p, "x_m,t_s,speed_mps,encoder_ticks\n0,0,1,0\n0.5,0.5,1,50\n").unwrap();
        let t = read_trajectory(&p).unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!((t[1].t_s, t[1].x_m, t[1].speed_mps), (0.5, 0.5, 1.0));
        std::fs::write(&p, "t_s,x_m\n0,0\n").unwrap();
        let e = format!("{:#}", read_trajectory(&p).unwrap_err());
        assert!(e.contains("t.csv") && e.contains("no column speed_mps"), "{e}");
        std::fs::write(&p, "t_s,x_m,speed_mps\n0,zero,1\n").unwrap();
        let e = format!("{:#}", read_trajectory(&p).unwrap_err());
        assert!(e.contains("line 2") && e.contains("x_m"), "{e}");
        std::fs::write(&p, "t_s,x_m,speed_mps\n").unwrap();
        let e = format!("{:#}", read_trajectory(&p).unwrap_err());
        assert!(e.contains("no samples"), "{e}");
    }

    #[test]
    fn optical_alone_and_a_trajectory_fused_are_refused() {
        let clock = Clock::new();
        let err = |uris: &[SpeedUri], input: Option<TrajectorySpeed>| match build(uris, input, clock, 1.5, 2.0) {
            Ok(_) => panic!("{uris:?} accepted"),
            Err(e) => e.to_string(),
        };
        let e = err(&[SpeedUri::Optical], None);
        assert!(e.contains("cross-check"), "{e}");
        let pass = TrajectorySpeed::new(vec![TrajectoryPoint {
            t_s: 0.0,
            x_m: 0.0,
            speed_mps: 1.0,
        }])
        .unwrap();
        let e = err(&[SpeedUri::Sim, SpeedUri::Const(1.0)], Some(pass));
        assert!(e.contains("used alone"), "{e}");
        let e = err(&[SpeedUri::Sim], None);
        assert!(e.contains("no trajectory"), "{e}");
    }

    #[test]
    fn gps_over_udp_and_a_constant_are_fused_and_the_fixes_are_tapped() {
        let clock = Clock::new();
        // A free port for the GPS backend to bind.
        let port = std::net::UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let uris = [
            parse_speed_source(&format!("nmea-udp:127.0.0.1:{port}")).unwrap(),
            SpeedUri::Const(1.0),
        ];
        let (mut source, setup) = build(
            &uris,
            None,
            clock,
            sflm_control::fusion::DEFAULT_GPS_TIMEOUT_S,
            sflm_control::fusion::DEFAULT_MAX_ACCEL_MPS2,
        )
        .unwrap();
        assert!(setup.live && setup.what.starts_with("fusion of nmea-udp"));
        let sender = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        // 3.0 knots = 1.543 m/s, a valid RMC with its checksum.
        let body = "GPRMC,120000.00,A,4300.0000,N,00300.0000,E,3.0,90.0,121226,,,A";
        let sum = body.bytes().fold(0u8, |a, b| a ^ b);
        let line = format!("${body}*{sum:02X}\r\n");
        let start = std::time::Instant::now();
        let mut t = 0.0;
        let fix = loop {
            sender.send_to(line.as_bytes(), ("127.0.0.1", port)).unwrap();
            std::thread::sleep(std::time::Duration::from_millis(100));
            t += 0.1;
            let s = source.at(t).unwrap();
            if let Some(fix) = setup.taps.as_ref().unwrap().try_iter().find_map(|tap| match tap {
                Tap::Fix(_, fix) => Some(fix),
                _ => None,
            }) {
                assert!(s.speed_mps > 1.0, "{s:?}");
                break fix;
            }
            assert!(start.elapsed().as_secs() < 20, "no fix tapped");
        };
        assert!((fix.lat_deg - 43.0).abs() < 1e-9 && (fix.lon_deg - 3.0).abs() < 1e-9);
    }
}
