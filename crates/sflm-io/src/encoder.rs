//! The wheel encoder: edges of one GPIO line counted into an odometer and a speed.
//!
//! [`TickCounter`] is the logic, without a device: edges (with their kernel timestamps) in,
//! [`SpeedReading`]s out — the odometer is `ticks / ticks_per_m`, the speed comes from the last
//! `window` tick intervals, bounded by the time since the last tick (a wheel that stopped
//! turning cannot be faster than one tick in that time) and zero once no tick came for
//! `timeout_s`. [`GpioEncoder`] runs it on a thread over the Linux GPIO character device
//! (`gpiocdev`, uAPI v2, cargo feature `gpio`) and sends [`SensorMessage`]s to a fusion; a
//! build without the feature has the same type, whose `open` says how to get it.
//!
//! # URI
//!
//! `encoder:CHIP:LINE?ticks_per_m=…&edges=rising&window=4&timeout_s=0.5&report_hz=100&debounce_us=0`:
//! `CHIP` a name under `/dev` (`gpiochip0`) or an absolute path, `LINE` the line's offset on
//! it. Only `ticks_per_m` is required.
//!
//! # Time
//!
//! The kernel stamps each edge on `CLOCK_MONOTONIC`. The shared [`Clock`] counts from an
//! `Instant` (also `CLOCK_MONOTONIC` on Linux) that the standard library does not convert, so
//! the offset between the two is learnt from the edges themselves: every edge is read after it
//! happened, so `clock.now_s() − kernel_s` at reading is the offset plus the delay of that
//! read, and its running minimum is the offset to within the shortest delay (microseconds).

use std::fmt;
use std::sync::mpsc::Sender;

use sflm_control::{Clock, SensorEvent, SensorMessage, SpeedReading};

/// Why an encoder could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EncoderError {
    /// The URI is not `encoder:CHIP:LINE?…`.
    #[error(
        "encoder URI {uri:?}: {why} (expected encoder:CHIP:LINE?ticks_per_m=N, e.g. encoder:gpiochip0:17?ticks_per_m=200)"
    )]
    Uri {
        /// The URI given.
        uri: String,
        /// What is wrong.
        why: String,
    },
    /// A required parameter is missing.
    #[error("encoder URI {uri:?}: missing parameter {name} ({expected})")]
    Missing {
        /// The URI given.
        uri: String,
        /// The parameter.
        name: &'static str,
        /// Its valid range.
        expected: &'static str,
    },
    /// A parameter is not a number or is out of range.
    #[error("encoder URI {uri:?}: invalid {name} {value:?} (expected {expected})")]
    Parameter {
        /// The URI given.
        uri: String,
        /// The parameter.
        name: &'static str,
        /// The value given.
        value: String,
        /// Its valid range.
        expected: &'static str,
    },
    /// A parameter the encoder does not know.
    #[error("encoder URI {uri:?}: unknown parameter {name:?} (known: {KNOWN})")]
    Unknown {
        /// The URI given.
        uri: String,
        /// The parameter.
        name: String,
    },
    /// This build cannot read GPIO lines.
    #[error("{uri}: this build has no GPIO support: rebuild with `--features gpio`")]
    NoGpioSupport {
        /// The URI given.
        uri: String,
    },
    /// The GPIO chip or line could not be requested.
    #[error("{uri}: {why}")]
    Device {
        /// The URI given.
        uri: String,
        /// The driver's or the kernel's message.
        why: String,
    },
}

const KNOWN: &str = "ticks_per_m, edges, window, timeout_s, report_hz, debounce_us";

/// Which edges count as ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Edges {
    /// Rising edges (the default).
    #[default]
    Rising,
    /// Falling edges.
    Falling,
    /// Both: twice the ticks of one edge (give `ticks_per_m` for both).
    Both,
}

/// A parsed encoder URI.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderConfig {
    /// The URI as given, for messages.
    pub uri: String,
    /// The chip's device path (`/dev/gpiochip0`).
    pub chip: String,
    /// The line's offset on the chip.
    pub line: u32,
    /// Ticks per metre travelled (`0.1 ..= 100000`).
    pub ticks_per_m: f64,
    /// Which edges count.
    pub edges: Edges,
    /// Tick intervals averaged for the speed (`1 ..= 64`, default 4).
    pub window: usize,
    /// Without a tick this long, seconds, the speed is zero (`0.01 ..= 10`, default 0.5).
    pub timeout_s: f64,
    /// At most this many readings per second (`1 ..= 1000`, default 100); at least 10 per
    /// second are sent while the wheel stands, as a heartbeat.
    pub report_hz: f64,
    /// The kernel's debounce period, microseconds (`0 ..= 100000`, default 0: none).
    pub debounce_us: u32,
}

/// The GPIO chip's device path and the line offset of a `CHIP:LINE` URI path
/// (`gpiochip0:17`, `/dev/gpiochip0:17`), or why not.
pub(crate) fn chip_and_line(path: &str) -> Result<(String, u32), String> {
    let (chip, line) = path.rsplit_once(':').ok_or("no :LINE after the chip")?;
    if chip.is_empty() {
        return Err("no chip".to_string());
    }
    let line: u32 = line
        .parse()
        .map_err(|_| format!("line {line:?} is not a line offset (0, 1, 2 …)"))?;
    let chip = if chip.starts_with('/') {
        chip.to_string()
    } else {
        format!("/dev/{chip}")
    };
    Ok((chip, line))
}

impl EncoderConfig {
    /// Parses `encoder:CHIP:LINE?ticks_per_m=…[&edges=rising|falling|both][&window=N]`
    /// `[&timeout_s=S][&report_hz=H][&debounce_us=U]`.
    pub fn parse(uri: &str) -> Result<Self, EncoderError> {
        let err = |why: &str| EncoderError::Uri {
            uri: uri.to_string(),
            why: why.to_string(),
        };
        let rest = uri
            .strip_prefix("encoder:")
            .ok_or_else(|| err("does not start with encoder:"))?;
        let (path, query) = rest.split_once('?').unwrap_or((rest, ""));
        let (chip, line) = chip_and_line(path).map_err(|why| err(&why))?;
        let mut config = Self {
            uri: uri.to_string(),
            chip,
            line,
            ticks_per_m: f64::NAN,
            edges: Edges::Rising,
            window: 4,
            timeout_s: 0.5,
            report_hz: 100.0,
            debounce_us: 0,
        };
        for pair in query.split('&').filter(|p| !p.is_empty()) {
            let (name, value) = pair.split_once('=').unwrap_or((pair, ""));
            let bad = |name: &'static str, expected: &'static str| EncoderError::Parameter {
                uri: uri.to_string(),
                name,
                value: value.to_string(),
                expected,
            };
            let num = |name: &'static str, lo: f64, hi: f64, expected: &'static str| {
                value
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite() && (lo..=hi).contains(v))
                    .ok_or_else(|| bad(name, expected))
            };
            match name {
                "ticks_per_m" => config.ticks_per_m = num("ticks_per_m", 0.1, 1e5, "0.1 ..= 100000")?,
                "edges" => {
                    config.edges = match value {
                        "rising" => Edges::Rising,
                        "falling" => Edges::Falling,
                        "both" => Edges::Both,
                        _ => return Err(bad("edges", "rising, falling or both")),
                    }
                }
                "window" => {
                    config.window = value
                        .parse::<usize>()
                        .ok()
                        .filter(|w| (1..=64).contains(w))
                        .ok_or_else(|| bad("window", "an integer 1 ..= 64"))?
                }
                "timeout_s" => config.timeout_s = num("timeout_s", 0.01, 10.0, "0.01 ..= 10")?,
                "report_hz" => config.report_hz = num("report_hz", 1.0, 1000.0, "1 ..= 1000")?,
                "debounce_us" => {
                    config.debounce_us = value
                        .parse::<u32>()
                        .ok()
                        .filter(|d| *d <= 100_000)
                        .ok_or_else(|| bad("debounce_us", "an integer 0 ..= 100000"))?
                }
                other => {
                    return Err(EncoderError::Unknown {
                        uri: uri.to_string(),
                        name: other.to_string(),
                    });
                }
            }
        }
        if config.ticks_per_m.is_nan() {
            return Err(EncoderError::Missing {
                uri: uri.to_string(),
                name: "ticks_per_m",
                expected: "0.1 ..= 100000 ticks per metre travelled",
            });
        }
        Ok(config)
    }
}

/// Edges in, odometer and speed out; no device. Times in seconds on any one clock.
#[derive(Debug, Clone)]
pub struct TickCounter {
    ticks_per_m: f64,
    timeout_s: f64,
    /// The last `window + 1` tick times, oldest first.
    times: std::collections::VecDeque<f64>,
    window: usize,
    ticks: u64,
}

impl TickCounter {
    /// A counter of `ticks_per_m` (`> 0`), speed over `window` (`>= 1`) intervals, zero after
    /// `timeout_s`.
    pub fn new(ticks_per_m: f64, window: usize, timeout_s: f64) -> Self {
        let window = window.max(1);
        Self {
            ticks_per_m,
            timeout_s,
            times: std::collections::VecDeque::with_capacity(window + 1),
            window,
            ticks: 0,
        }
    }

    /// The counter for a parsed URI.
    pub fn for_config(config: &EncoderConfig) -> Self {
        Self::new(config.ticks_per_m, config.window, config.timeout_s)
    }

    /// One edge at `t_s`. An edge earlier than the last one (a clock step) counts, with the
    /// last one's time, so the speed never comes from a negative interval.
    pub fn tick(&mut self, t_s: f64) {
        let t_s = self.times.back().map_or(t_s, |&last| t_s.max(last));
        if self.times.len() == self.window + 1 {
            self.times.pop_front();
        }
        self.times.push_back(t_s);
        self.ticks += 1;
    }

    /// Ticks counted.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// The time of the last tick.
    pub fn last_tick_s(&self) -> Option<f64> {
        self.times.back().copied()
    }

    /// What the encoder says at `t_s` (not before its last tick): the odometer of the ticks so
    /// far, and the speed of the last intervals, at most one tick over the time since the last
    /// tick, zero after the timeout or before two ticks.
    pub fn reading(&self, t_s: f64) -> SpeedReading {
        let odometer_m = self.ticks as f64 / self.ticks_per_m;
        let speed_mps = match (self.times.front(), self.times.back()) {
            (Some(&first), Some(&last)) if self.times.len() >= 2 && t_s - last < self.timeout_s => {
                let span = last - first;
                let n = (self.times.len() - 1) as f64;
                let v = if span > 0.0 { n / span / self.ticks_per_m } else { 0.0 };
                let since = t_s - last;
                if since > 0.0 {
                    v.min(1.0 / (since * self.ticks_per_m))
                } else {
                    v
                }
            }
            _ => 0.0,
        };
        SpeedReading {
            t_s,
            speed_mps: Some(speed_mps),
            odometer_m: Some(odometer_m),
            fix: None,
        }
    }
}

/// Builds the messages of one sensor from tick times: one reading at the last tick of each
/// batch, at most `report_hz`, and a heartbeat reading every 0.1 s without ticks.
#[derive(Debug, Clone)]
pub struct TickReporter {
    counter: TickCounter,
    sensor: usize,
    min_interval_s: f64,
    last_report_s: Option<f64>,
    reported_ticks: u64,
}

/// The longest time between two readings while the wheel stands, seconds.
pub const HEARTBEAT_S: f64 = 0.1;

impl TickReporter {
    /// Reports for sensor `sensor` of the counter `counter`, at most `report_hz` a second.
    pub fn new(counter: TickCounter, sensor: usize, report_hz: f64) -> Self {
        Self {
            counter,
            sensor,
            min_interval_s: 1.0 / report_hz.max(1e-3),
            last_report_s: None,
            reported_ticks: 0,
        }
    }

    /// The counter.
    pub fn counter(&self) -> &TickCounter {
        &self.counter
    }

    /// An edge at `t_s`.
    pub fn tick(&mut self, t_s: f64) {
        self.counter.tick(t_s);
    }

    /// The message due at `now_s`, if one is: a reading stamped at the last tick when new
    /// ticks came and the last report is older than `1 / report_hz`, or stamped `now_s` as a
    /// heartbeat after [`HEARTBEAT_S`] without one.
    pub fn poll(&mut self, now_s: f64) -> Option<SensorMessage> {
        let since = self.last_report_s.map_or(f64::INFINITY, |t| now_s - t);
        let fresh_ticks = self.counter.ticks() > self.reported_ticks;
        let t_s = if fresh_ticks && since >= self.min_interval_s {
            self.counter.last_tick_s().unwrap_or(now_s)
        } else if since >= HEARTBEAT_S {
            // Not before the last tick reported.
            now_s.max(self.counter.last_tick_s().unwrap_or(now_s))
        } else {
            return None;
        };
        self.last_report_s = Some(now_s);
        self.reported_ticks = self.counter.ticks();
        Some(SensorMessage {
            sensor: self.sensor,
            t_s: now_s,
            event: SensorEvent::Reading(self.counter.reading(t_s)),
        })
    }
}

/// The running minimum of `clock − kernel` (see the [module](self) docs).
#[derive(Debug, Clone, Copy, Default)]
pub struct ClockOffset {
    offset_s: Option<f64>,
}

impl ClockOffset {
    /// An edge stamped `kernel_s` read at `clock_s`: returns the edge's time on the clock.
    pub fn convert(&mut self, kernel_s: f64, clock_s: f64) -> f64 {
        let o = clock_s - kernel_s;
        let o = self.offset_s.map_or(o, |p| p.min(o));
        self.offset_s = Some(o);
        kernel_s + o
    }
}

/// A wheel encoder on a GPIO line, counting on its own thread until dropped.
pub struct GpioEncoder {
    config: EncoderConfig,
    #[cfg(all(feature = "gpio", target_os = "linux"))]
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    #[cfg(all(feature = "gpio", target_os = "linux"))]
    thread: Option<std::thread::JoinHandle<()>>,
}

impl fmt::Debug for GpioEncoder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GpioEncoder")
            .field("uri", &self.config.uri)
            .finish_non_exhaustive()
    }
}

impl GpioEncoder {
    /// The URI it was opened with.
    pub fn uri(&self) -> &str {
        &self.config.uri
    }

    /// Requests the line of `config` and starts counting: messages for sensor `sensor`, on
    /// `clock`, to `tx`. A failure to read later is a [`SensorEvent::Lost`], then the thread
    /// retries every second and sends [`SensorEvent::Restored`] when the line is back.
    ///
    /// Without the `gpio` feature (or off Linux): [`EncoderError::NoGpioSupport`].
    pub fn open(
        config: &EncoderConfig,
        sensor: usize,
        clock: Clock,
        tx: Sender<SensorMessage>,
    ) -> Result<Self, EncoderError> {
        imp::open(config, sensor, clock, tx)
    }
}

#[cfg(all(feature = "gpio", target_os = "linux"))]
impl Drop for GpioEncoder {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(not(all(feature = "gpio", target_os = "linux")))]
mod imp {
    use super::*;

    pub(super) fn open(
        config: &EncoderConfig,
        _sensor: usize,
        _clock: Clock,
        _tx: Sender<SensorMessage>,
    ) -> Result<GpioEncoder, EncoderError> {
        Err(EncoderError::NoGpioSupport {
            uri: config.uri.clone(),
        })
    }
}

#[cfg(all(feature = "gpio", target_os = "linux"))]
mod imp {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::Duration;

    use gpiocdev::Request;
    use gpiocdev::line::{EdgeDetection, EventClock};

    use super::*;

    /// How long one wait for edges lasts: the heartbeat and the stop flag are checked this often.
    const WAIT: Duration = Duration::from_millis(10);

    fn request(config: &EncoderConfig) -> Result<Request, EncoderError> {
        let edges = match config.edges {
            Edges::Rising => EdgeDetection::RisingEdge,
            Edges::Falling => EdgeDetection::FallingEdge,
            Edges::Both => EdgeDetection::BothEdges,
        };
        let mut b = Request::builder();
        b.on_chip(&config.chip)
            .with_consumer("sflm-encoder")
            .with_line(config.line)
            .as_input()
            .with_edge_detection(edges)
            .with_event_clock(EventClock::Monotonic);
        if config.debounce_us > 0 {
            b.with_debounce_period(Duration::from_micros(config.debounce_us as u64));
        }
        b.request().map_err(|e| EncoderError::Device {
            uri: config.uri.clone(),
            why: format!("cannot request line {} of {}: {e}", config.line, config.chip),
        })
    }

    pub(super) fn open(
        config: &EncoderConfig,
        sensor: usize,
        clock: Clock,
        tx: Sender<SensorMessage>,
    ) -> Result<GpioEncoder, EncoderError> {
        let req = request(config)?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let cfg = config.clone();
        let thread = std::thread::Builder::new()
            .name(format!("encoder {}", config.uri))
            .spawn(move || run(req, cfg, sensor, clock, tx, flag))
            .map_err(|e| EncoderError::Device {
                uri: config.uri.clone(),
                why: format!("cannot start its thread: {e}"),
            })?;
        Ok(GpioEncoder {
            config: config.clone(),
            stop,
            thread: Some(thread),
        })
    }

    fn run(
        mut req: Request,
        cfg: EncoderConfig,
        sensor: usize,
        clock: Clock,
        tx: Sender<SensorMessage>,
        stop: Arc<AtomicBool>,
    ) {
        let mut reporter = TickReporter::new(TickCounter::for_config(&cfg), sensor, cfg.report_hz);
        let mut offset = ClockOffset::default();
        let send = |event| {
            tx.send(SensorMessage {
                sensor,
                t_s: clock.now_s(),
                event,
            })
            .is_ok()
        };
        while !stop.load(Ordering::Relaxed) {
            let failure = match req.wait_edge_event(WAIT) {
                Ok(true) => match req.read_edge_event() {
                    Ok(e) => {
                        let t = offset.convert(e.timestamp_ns as f64 * 1e-9, clock.now_s());
                        reporter.tick(t);
                        None
                    }
                    Err(e) => Some(e.to_string()),
                },
                Ok(false) => None,
                Err(e) => Some(e.to_string()),
            };
            if let Some(reason) = failure {
                if !send(SensorEvent::Lost { reason }) {
                    return;
                }
                // Retry the line every second until it is back or we are stopped.
                loop {
                    if stop.load(Ordering::Relaxed) {
                        return;
                    }
                    std::thread::sleep(Duration::from_secs(1));
                    if let Ok(r) = request(&cfg) {
                        req = r;
                        if !send(SensorEvent::Restored) {
                            return;
                        }
                        break;
                    }
                }
                continue;
            }
            if let Some(m) = reporter.poll(clock.now_s())
                && tx.send(m).is_err()
            {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_uri_parses_with_defaults_and_names_what_is_wrong() {
        let c = EncoderConfig::parse("encoder:gpiochip0:17?ticks_per_m=200").unwrap();
        assert_eq!((c.chip.as_str(), c.line, c.ticks_per_m), ("/dev/gpiochip0", 17, 200.0));
        assert_eq!(
            (c.edges, c.window, c.timeout_s, c.report_hz, c.debounce_us),
            (Edges::Rising, 4, 0.5, 100.0, 0)
        );
        let c = EncoderConfig::parse("encoder:/dev/gpiochip2:3?ticks_per_m=50.5&edges=both&window=8&debounce_us=200")
            .unwrap();
        assert_eq!(
            (c.chip.as_str(), c.edges, c.window, c.debounce_us),
            ("/dev/gpiochip2", Edges::Both, 8, 200)
        );
        let msg = |u: &str| EncoderConfig::parse(u).unwrap_err().to_string();
        assert_eq!(
            msg("encoder:gpiochip0:17"),
            "encoder URI \"encoder:gpiochip0:17\": missing parameter ticks_per_m (0.1 ..= 100000 ticks per metre travelled)"
        );
        assert_eq!(
            msg("encoder:gpiochip0:17?ticks_per_m=0"),
            "encoder URI \"encoder:gpiochip0:17?ticks_per_m=0\": invalid ticks_per_m \"0\" (expected 0.1 ..= 100000)"
        );
        assert!(msg("encoder:gpiochip0:17?ticks_per_m=abc").contains("invalid ticks_per_m \"abc\""));
        assert!(
            msg("encoder:gpiochip0:17?ticks_per_m=9&window=0")
                .contains("invalid window \"0\" (expected an integer 1 ..= 64)")
        );
        assert!(msg("encoder:gpiochip0:17?ticks_per_m=9&edges=up").contains("rising, falling or both"));
        assert!(msg("encoder:gpiochip0:17?ticks_per_m=9&speed=1").contains("unknown parameter \"speed\""));
        assert!(msg("encoder:gpiochip0:x?ticks_per_m=9").contains("is not a line offset"));
        assert!(msg("encoder:gpiochip0?ticks_per_m=9").contains("no :LINE"));
        assert!(msg("gps:/dev/ttyUSB0").contains("does not start with encoder:"));
    }

    #[test]
    fn ticks_give_the_odometer_and_the_speed_of_the_last_intervals() {
        let mut c = TickCounter::new(100.0, 4, 0.5);
        assert_eq!(c.reading(0.0).speed_mps, Some(0.0));
        // 1 m/s for 10 ticks, then 2 m/s.
        for k in 0..10 {
            c.tick(k as f64 * 0.01);
        }
        let r = c.reading(0.09);
        assert_eq!(r.odometer_m, Some(0.1));
        assert!((r.speed_mps.unwrap() - 1.0).abs() < 1e-9);
        for k in 1..=4 {
            c.tick(0.09 + k as f64 * 0.005);
        }
        assert!((c.reading(0.11).speed_mps.unwrap() - 2.0).abs() < 1e-9);
        // Without ticks the speed is bounded by one tick over the time since, then zero.
        let r = c.reading(0.11 + 0.1);
        assert!((r.speed_mps.unwrap() - 0.1).abs() < 1e-9, "{r:?}");
        assert_eq!(c.reading(0.11 + 0.5).speed_mps, Some(0.0));
        assert_eq!(c.reading(0.61).odometer_m, Some(0.14));
        // An edge stamped before the last one does not make a negative interval.
        c.tick(0.05);
        assert!(c.reading(0.11).speed_mps.unwrap().is_finite());
    }

    #[test]
    fn the_reporter_batches_ticks_and_sends_a_heartbeat() {
        let mut r = TickReporter::new(TickCounter::new(100.0, 4, 0.5), 2, 100.0);
        let mut msgs = Vec::new();
        // Ticks every 2 ms (5 m/s at 100 ticks/m) for 0.1 s, then none; polled every 1 ms.
        for k in 0..800 {
            let t = k as f64 * 0.001;
            if k % 2 == 0 && k < 100 {
                r.tick(t);
            }
            msgs.extend(r.poll(t));
        }
        let readings: Vec<SpeedReading> = msgs
            .iter()
            .map(|m| match m.event {
                SensorEvent::Reading(r) => r,
                _ => unreachable!(),
            })
            .collect();
        assert!(msgs.iter().all(|m| m.sensor == 2));
        // About 100 a second while ticking, stamped at a tick; then a heartbeat every 0.1 s.
        let moving = readings.iter().filter(|r| r.t_s < 0.1).count();
        assert!((9..=11).contains(&moving), "{moving}");
        assert!((readings[3].speed_mps.unwrap() - 5.0).abs() < 1e-6);
        let last = readings.last().unwrap();
        assert_eq!(last.odometer_m, Some(0.5));
        assert_eq!(last.speed_mps, Some(0.0));
        assert!(readings.windows(2).all(|w| w[1].t_s >= w[0].t_s));
    }

    #[test]
    fn the_clock_offset_is_the_smallest_delay_seen() {
        let mut o = ClockOffset::default();
        // Kernel clock 100 s ahead; reads late by 3 ms, then 1 ms, then 5 ms.
        assert!((o.convert(200.0, 100.003) - 100.003).abs() < 1e-9);
        assert!((o.convert(201.0, 101.001) - 101.001).abs() < 1e-9);
        assert!((o.convert(202.0, 102.005) - 102.001).abs() < 1e-9);
    }

    #[cfg(not(all(feature = "gpio", target_os = "linux")))]
    #[test]
    fn without_the_feature_open_says_how_to_get_it() {
        let c = EncoderConfig::parse("encoder:gpiochip0:17?ticks_per_m=200").unwrap();
        let (tx, _rx) = std::sync::mpsc::channel();
        let e = GpioEncoder::open(&c, 0, Clock::new(), tx).unwrap_err();
        assert_eq!(
            e.to_string(),
            "encoder:gpiochip0:17?ticks_per_m=200: this build has no GPIO support: rebuild with `--features gpio`"
        );
    }

    #[cfg(all(feature = "gpio", target_os = "linux"))]
    #[test]
    fn a_missing_chip_is_a_device_error_naming_it() {
        let c = EncoderConfig::parse("encoder:/nonexistent/gpiochip9:1?ticks_per_m=200").unwrap();
        let (tx, _rx) = std::sync::mpsc::channel();
        let e = GpioEncoder::open(&c, 0, Clock::new(), tx).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/gpiochip9"), "{e}");
    }
}
