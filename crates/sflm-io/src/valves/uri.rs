//! Output URIs: `serial:PORT?baud=…`, `udp:HOST:PORT`, `gpio:CHIP:LINES`, `csv:FILE`,
//! `terminal`.

use std::fmt;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;

use sflm_control::NozzleSink;

use super::error::OutputError;
use super::frame::{FrameMode, MAX_FRAME_NOZZLES};
use super::gpio::{GpioLines, GpioSink};
use super::link::{DEFAULT_HEARTBEAT_S, FrameScheduler, HEARTBEAT_RANGE, SerialSink, UdpSink, check_nozzles};
use super::log::{CsvSink, TerminalSink};

/// The serial speed by default, baud.
pub const DEFAULT_BAUD: u32 = 115_200;

/// How a frame link (serial, UDP) sends: the frame mode and the heartbeat period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkOptions {
    /// Mask or duty frames (`mode=mask|duty`, default mask).
    pub mode: FrameMode,
    /// The heartbeat period, seconds (`heartbeat_ms=1..=60000`, default 100).
    pub heartbeat_s: f64,
}

impl Default for LinkOptions {
    fn default() -> Self {
        Self {
            mode: FrameMode::Mask,
            heartbeat_s: DEFAULT_HEARTBEAT_S,
        }
    }
}

/// A parsed nozzle output ([`parse_output_uri`]); [`open_output`] opens it.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum OutputUri {
    /// `serial:/dev/ttyUSB0?baud=115200&mode=mask&heartbeat_ms=100`.
    Serial {
        /// The port (`/dev/ttyUSB0`, `COM3`).
        path: String,
        /// Speed, baud (`300 ..= 4000000`, default 115200).
        baud: u32,
        /// Frame mode and heartbeat.
        link: LinkOptions,
    },
    /// `udp:192.168.1.50:8888?mode=duty&heartbeat_ms=50`.
    Udp {
        /// `host:port` as written (resolved when opened).
        addr: String,
        /// Frame mode and heartbeat.
        link: LinkOptions,
    },
    /// `gpio:gpiochip0:5,6,13,19,26?active=low`.
    Gpio {
        /// The chip, `gpiochip0` or a path.
        chip: String,
        /// Line offsets on the chip, one per nozzle, nozzle 1 first; all different.
        lines: Vec<u32>,
        /// Active is the low level (`active=low`; default `high`).
        active_low: bool,
    },
    /// `csv:nozzles.csv`: a row on every change.
    Csv {
        /// The file, created or truncated.
        path: PathBuf,
    },
    /// `terminal`: a line on every change, on the standard output.
    Terminal,
}

impl fmt::Display for OutputUri {
    /// The output's short name (no parameters): `serial:/dev/ttyUSB0`, `udp:…`, `gpio:gpiochip0`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            OutputUri::Serial { path, .. } => write!(f, "serial:{path}"),
            OutputUri::Udp { addr, .. } => write!(f, "udp:{addr}"),
            OutputUri::Gpio { chip, .. } => write!(f, "gpio:{chip}"),
            OutputUri::Csv { path } => write!(f, "csv:{}", path.display()),
            OutputUri::Terminal => write!(f, "terminal"),
        }
    }
}

/// The parameters after `?`, `name=value` joined by `&`.
struct Params<'a> {
    uri: &'a str,
    pairs: Vec<(&'a str, &'a str)>,
}

impl<'a> Params<'a> {
    fn parse(uri: &'a str, query: Option<&'a str>, known: &'static [&'static str]) -> Result<Self, OutputError> {
        let mut pairs: Vec<(&str, &str)> = Vec::new();
        for item in query.into_iter().flat_map(|q| q.split('&')).filter(|s| !s.is_empty()) {
            let (name, value) = item.split_once('=').ok_or_else(|| OutputError::BadParam {
                uri: uri.into(),
                name: "parameter",
                value: item.into(),
                expected: "name=value",
            })?;
            if !known.contains(&name) {
                return Err(OutputError::UnknownParam {
                    uri: uri.into(),
                    name: name.into(),
                    known,
                });
            }
            if pairs.iter().any(|(n, _)| *n == name) {
                return Err(OutputError::DuplicateParam {
                    uri: uri.into(),
                    name: name.into(),
                });
            }
            pairs.push((name, value));
        }
        Ok(Self { uri, pairs })
    }

    fn get(&self, name: &str) -> Option<&'a str> {
        self.pairs.iter().find(|(n, _)| *n == name).map(|(_, v)| *v)
    }

    fn bad(&self, name: &'static str, value: &str, expected: &'static str) -> OutputError {
        OutputError::BadParam {
            uri: self.uri.into(),
            name,
            value: value.into(),
            expected,
        }
    }

    fn link(&self) -> Result<LinkOptions, OutputError> {
        let mut link = LinkOptions::default();
        if let Some(v) = self.get("mode") {
            link.mode = match v {
                "mask" => FrameMode::Mask,
                "duty" => FrameMode::Duty,
                _ => return Err(self.bad("mode", v, "mask or duty")),
            };
        }
        if let Some(v) = self.get("heartbeat_ms") {
            let ms = v
                .parse::<u32>()
                .ok()
                .filter(|ms| (1..=60_000).contains(ms))
                .ok_or_else(|| self.bad("heartbeat_ms", v, HEARTBEAT_RANGE))?;
            link.heartbeat_s = f64::from(ms) / 1000.0;
        }
        Ok(link)
    }
}

fn missing(uri: &str, what: &'static str, example: &'static str) -> OutputError {
    OutputError::Missing {
        uri: uri.into(),
        what,
        example,
    }
}

/// Parses an output URI (see [`OutputUri`] for every form and parameter).
///
/// Errors name the URI and: an unknown scheme with the known forms, a missing part (port,
/// address, chip, lines, file) with an example, an unknown or repeated parameter with the known
/// ones, a bad value with its valid range.
pub fn parse_output_uri(uri: &str) -> Result<OutputUri, OutputError> {
    let (scheme, rest) = match uri.split_once(':') {
        Some((s, r)) => (s, r),
        None => (uri, ""),
    };
    let (body, query) = match rest.split_once('?') {
        Some((b, q)) => (b, Some(q)),
        None => (rest, None),
    };
    match scheme {
        "serial" => {
            let p = Params::parse(uri, query, &["baud", "mode", "heartbeat_ms"])?;
            if body.is_empty() {
                return Err(missing(uri, "serial port", "serial:/dev/ttyUSB0"));
            }
            let baud = match p.get("baud") {
                None => DEFAULT_BAUD,
                Some(v) => v
                    .parse::<u32>()
                    .ok()
                    .filter(|b| (300..=4_000_000).contains(b))
                    .ok_or_else(|| p.bad("baud", v, "300 ..= 4000000"))?,
            };
            Ok(OutputUri::Serial {
                path: body.into(),
                baud,
                link: p.link()?,
            })
        }
        "udp" => {
            let p = Params::parse(uri, query, &["mode", "heartbeat_ms"])?;
            let Some((host, port)) = body.rsplit_once(':').filter(|(h, _)| !h.is_empty()) else {
                return Err(missing(uri, "host and port", "udp:192.168.1.50:8888"));
            };
            if port.is_empty() {
                return Err(missing(uri, "port", "udp:192.168.1.50:8888"));
            }
            port.parse::<u16>()
                .ok()
                .filter(|&p| p != 0)
                .ok_or_else(|| p.bad("port", port, "1 ..= 65535"))?;
            if host.starts_with('[') != host.ends_with(']') {
                return Err(p.bad("host", host, "a name, an IPv4 address or [an IPv6 address]"));
            }
            Ok(OutputUri::Udp {
                addr: body.into(),
                link: p.link()?,
            })
        }
        "gpio" => {
            let p = Params::parse(uri, query, &["active"])?;
            let (chip, list) = body.split_once(':').unwrap_or((body, ""));
            if chip.is_empty() {
                return Err(missing(uri, "GPIO chip", "gpio:gpiochip0:5,6,13"));
            }
            if list.is_empty() {
                return Err(missing(uri, "GPIO lines", "gpio:gpiochip0:5,6,13"));
            }
            let mut lines = Vec::new();
            for item in list.split(',') {
                // Refused at the 65th rather than after the loop: the duplicate check below is
                // quadratic, and a list of 100 000 lines took seconds before its length was seen.
                if lines.len() == MAX_FRAME_NOZZLES {
                    return Err(p.bad("line", list, "at most 64 lines"));
                }
                let line = item
                    .trim()
                    .parse::<u32>()
                    .map_err(|_| p.bad("line", item, "a line offset 0 ..= 4294967295, as gpioinfo lists them"))?;
                if lines.contains(&line) {
                    return Err(p.bad("line", item, "each line once"));
                }
                lines.push(line);
            }
            let active_low = match p.get("active") {
                None | Some("high") => false,
                Some("low") => true,
                Some(v) => return Err(p.bad("active", v, "high or low")),
            };
            Ok(OutputUri::Gpio {
                chip: chip.into(),
                lines,
                active_low,
            })
        }
        "csv" => {
            Params::parse(uri, query, &[])?;
            if body.is_empty() {
                return Err(missing(uri, "file", "csv:nozzles.csv"));
            }
            Ok(OutputUri::Csv { path: body.into() })
        }
        "terminal" if rest.is_empty() => Ok(OutputUri::Terminal),
        "terminal" => {
            Params::parse(uri, query, &[])?;
            Err(OutputError::BadParam {
                uri: uri.into(),
                name: "terminal output",
                value: body.into(),
                expected: "nothing after \"terminal\"",
            })
        }
        _ => Err(OutputError::UnknownScheme {
            uri: uri.into(),
            scheme: scheme.into(),
        }),
    }
}

/// Opens `uri` for `nozzles` (`1 ..= 64`) states: a [`SerialSink`], [`UdpSink`],
/// [`GpioSink`] of [`GpioLines`] (the `gpio` feature; else [`OutputError::NoGpio`]),
/// [`CsvSink`] of a file, or [`TerminalSink`] on the standard output.
pub fn open_output(uri: &OutputUri, nozzles: usize) -> Result<Box<dyn NozzleSink + Send>, OutputError> {
    let name = uri.to_string();
    check_nozzles(&name, nozzles)?;
    Ok(match uri {
        OutputUri::Serial { path, baud, link } => Box::new(SerialSink::open(
            path,
            *baud,
            FrameScheduler::new(&name, nozzles, link.mode, link.heartbeat_s)?,
        )?),
        OutputUri::Udp { addr, link } => Box::new(UdpSink::open(
            addr,
            FrameScheduler::new(&name, nozzles, link.mode, link.heartbeat_s)?,
        )?),
        OutputUri::Gpio {
            chip,
            lines,
            active_low,
        } => {
            if lines.len() != nozzles {
                return Err(OutputError::LineCount {
                    output: name,
                    lines: lines.len(),
                    nozzles,
                });
            }
            Box::new(GpioSink::new(
                name,
                GpioLines::open(chip, lines, *active_low)?,
                nozzles,
            )?)
        }
        OutputUri::Csv { path } => {
            let file = File::create(path).map_err(|source| OutputError::Open {
                output: name.clone(),
                source,
            })?;
            let path = path.clone();
            Box::new(
                CsvSink::new(name, BufWriter::new(file), nozzles)?
                    .with_reopen(Box::new(move || reopen_append(&path).map(BufWriter::new))),
            )
        }
        OutputUri::Terminal => Box::new(TerminalSink::new(std::io::stdout(), nozzles)?),
    })
}

/// Opens a log file again to append to it. Non-blocking on Unix: a FIFO whose reader has gone
/// is refused at once (`ENXIO`) instead of blocking the loop until a reader comes back, and a
/// reader that stalls later makes a write fail (`EAGAIN`) rather than stop the valves' ticks.
fn reopen_append(path: &std::path::Path) -> std::io::Result<File> {
    let mut options = std::fs::OpenOptions::new();
    options.append(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NONBLOCK);
    }
    options.open(path)
}
