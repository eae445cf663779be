//! The work switch: a tractor's spray switch read from a GPIO line or from UDP datagrams, its
//! changes sent to the loop ([`sflm_control::work_switch_queue`]), which closes every nozzle
//! while it is off (`docs/TRACTOR.md`).
//!
//! # URIs
//!
//! * `gpio:CHIP:LINE[?active=high|low][&debounce_ms=20][&poll_ms=10]` — one input line (cargo
//!   feature `gpio`), `CHIP` a name under `/dev` (`gpiochip0`) or an absolute path. The line
//!   is polled every `poll_ms`; a level is taken once it held for `debounce_ms` (a mechanical
//!   switch bounces for a few milliseconds). With `active=low` the switch is on at the low
//!   level (a switch to ground with a pull-up). A read that fails is [`SwitchReading::Lost`]
//!   and the line is requested again every second.
//! * `udp:IP:PORT[?from=IP[:PORT]][&timeout_s=1]` — datagrams `on` or `off` (surrounding blanks
//!   and a line break ignored, any case) on a port, from one sender only: the first heard (by
//!   address and port), or `from=` (any port of a host, or one address and port), the way the
//!   `nmea-udp` speed source pins its sender. A datagram from another sender, or that says
//!   neither, is refused and logged (at most once a second, with a count). The sender repeats
//!   its state as a heartbeat: no datagram for `timeout_s` (`0.05 ..= 60`) after the last is
//!   [`SwitchReading::Lost`].
//!
//! Either way the reader sends a reading only when the state changes. Until the first reading
//! says on, every nozzle stays closed ([`sflm_control::Controller::attach_work_switch`]).

use std::fmt;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use sflm_control::{SwitchQueue, SwitchReading, SwitchSender, work_switch_queue};

use crate::gps::UdpSender;

mod gpio;
mod udp;

pub use gpio::{Debounce, LineInput, SWITCH_GPIO_SUPPORTED, SwitchLine, run_line};

/// Why a work switch could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SwitchError {
    /// The URI is not one of the forms.
    #[error("work switch {uri:?}: {why} (expected {EXAMPLES})")]
    Uri {
        /// The URI given.
        uri: String,
        /// What is wrong.
        why: String,
    },
    /// A parameter out of range.
    #[error("work switch {uri:?}: invalid {name} {value:?} (expected {expected})")]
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
    /// A parameter this scheme does not know.
    #[error("work switch {uri:?}: unknown parameter {name:?} (known: {known})")]
    Unknown {
        /// The URI given.
        uri: String,
        /// The parameter.
        name: String,
        /// The parameters of this scheme.
        known: &'static str,
    },
    /// This build cannot read GPIO lines.
    #[error("work switch {uri}: this build has no GPIO support: rebuild with `--features gpio`")]
    NoGpioSupport {
        /// The URI given.
        uri: String,
    },
    /// The device (line, socket, thread) could not be set up.
    #[error("work switch {uri}: {why}")]
    Device {
        /// The URI given.
        uri: String,
        /// The system's message.
        why: String,
    },
}

const EXAMPLES: &str = "gpio:CHIP:LINE[?active=low] or udp:IP:PORT[?from=IP&timeout_s=S], e.g. gpio:gpiochip0:17?active=low or udp:0.0.0.0:7001";

/// A parsed work switch URI.
#[derive(Debug, Clone, PartialEq)]
pub enum SwitchUri {
    /// A GPIO input line.
    Gpio {
        /// The chip's device path (`/dev/gpiochip0`).
        chip: String,
        /// The line's offset on it.
        line: u32,
        /// On at the low level.
        active_low: bool,
        /// A level counts once it held this long, milliseconds (`0 ..= 1000`, default 20).
        debounce_ms: u32,
        /// The line is read this often, milliseconds (`1 ..= 100`, default 10).
        poll_ms: u32,
    },
    /// `on` / `off` datagrams.
    Udp {
        /// The address to listen on (port 0: a free one, see [`WorkSwitch::local_addr`]).
        bind: SocketAddr,
        /// The one sender taken.
        from: UdpSender,
        /// No datagram this long after the last, seconds, is a lost switch (`0.05 ..= 60`,
        /// default 1).
        timeout_s: f64,
    },
}

impl fmt::Display for SwitchUri {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SwitchUri::Gpio {
                chip, line, active_low, ..
            } => {
                write!(f, "gpio:{chip}:{line}")?;
                match active_low {
                    true => f.write_str("?active=low"),
                    false => Ok(()),
                }
            }
            SwitchUri::Udp { bind, from, .. } => {
                write!(f, "udp:{bind}")?;
                match from {
                    UdpSender::First => Ok(()),
                    from => write!(f, "?from={from}"),
                }
            }
        }
    }
}

/// The default UDP timeout, seconds: a sender repeating its state every 0.2–0.5 s (a cab
/// switch's microcontroller, a script) misses a datagram or two before the nozzles close, and
/// at 2 m/s the sprayer sprays at most 2 m after a cut wire.
pub const DEFAULT_UDP_TIMEOUT_S: f64 = 1.0;

/// Parses a work switch URI (see the [module documentation](self)).
///
/// ```
/// use sflm_io::switch::{SwitchUri, parse_switch_uri};
/// let uri = parse_switch_uri("udp:127.0.0.1:7001?timeout_s=0.5")?;
/// assert!(matches!(uri, SwitchUri::Udp { timeout_s, .. } if timeout_s == 0.5));
/// assert!(parse_switch_uri("udp:127.0.0.1:7001?timeout_s=0").is_err());
/// # Ok::<(), sflm_io::switch::SwitchError>(())
/// ```
pub fn parse_switch_uri(uri: &str) -> Result<SwitchUri, SwitchError> {
    let err = |why: &str| SwitchError::Uri {
        uri: uri.to_string(),
        why: why.to_string(),
    };
    let (scheme, rest) = uri.split_once(':').ok_or_else(|| err("no scheme"))?;
    let (path, query) = rest.split_once('?').unwrap_or((rest, ""));
    let pairs: Vec<(&str, &str)> = query
        .split('&')
        .filter(|p| !p.is_empty())
        .map(|p| p.split_once('=').unwrap_or((p, "")))
        .collect();
    let bad = |name: &'static str, value: &str, expected: &'static str| SwitchError::Parameter {
        uri: uri.to_string(),
        name,
        value: value.to_string(),
        expected,
    };
    let unknown = |name: &str, known: &'static str| SwitchError::Unknown {
        uri: uri.to_string(),
        name: name.to_string(),
        known,
    };
    match scheme {
        "gpio" => {
            let (chip, line) = crate::encoder::chip_and_line(path).map_err(|why| err(&why))?;
            let (mut active_low, mut debounce_ms, mut poll_ms) = (false, 20, 10);
            for (name, value) in pairs {
                match name {
                    "active" => {
                        active_low = match value {
                            "low" => true,
                            "high" => false,
                            _ => return Err(bad("active", value, "high or low")),
                        }
                    }
                    "debounce_ms" => {
                        debounce_ms = value
                            .parse()
                            .ok()
                            .filter(|v| *v <= 1000)
                            .ok_or_else(|| bad("debounce_ms", value, "an integer 0 ..= 1000"))?
                    }
                    "poll_ms" => {
                        poll_ms = value
                            .parse()
                            .ok()
                            .filter(|v| (1..=100).contains(v))
                            .ok_or_else(|| bad("poll_ms", value, "an integer 1 ..= 100"))?
                    }
                    _ => return Err(unknown(name, "active, debounce_ms, poll_ms")),
                }
            }
            Ok(SwitchUri::Gpio {
                chip,
                line,
                active_low,
                debounce_ms,
                poll_ms,
            })
        }
        "udp" => {
            let bind: SocketAddr = path.parse().map_err(|_| {
                err(&format!(
                    "{path:?} is not an address and port to listen on (0.0.0.0:7001, 127.0.0.1:7001, [::]:7001)"
                ))
            })?;
            let (mut from, mut timeout_s) = (UdpSender::First, DEFAULT_UDP_TIMEOUT_S);
            for (name, value) in pairs {
                match name {
                    "from" => {
                        from = UdpSender::parse_from(value).ok_or_else(|| {
                            bad(
                                "from",
                                value,
                                "the sender's IP address, with or without its port: 192.168.1.20 or 192.168.1.20:4001",
                            )
                        })?;
                    }
                    "timeout_s" => {
                        timeout_s = value
                            .parse::<f64>()
                            .ok()
                            .filter(|v| (0.05..=60.0).contains(v))
                            .ok_or_else(|| bad("timeout_s", value, "seconds, 0.05 ..= 60"))?
                    }
                    _ => return Err(unknown(name, "from, timeout_s")),
                }
            }
            Ok(SwitchUri::Udp { bind, from, timeout_s })
        }
        _ => Err(err(&format!("unknown scheme {scheme:?}"))),
    }
}

/// A work switch being read on a thread of its own; dropping it stops the thread (the loop
/// then hears that its reader stopped, and closes every nozzle).
#[derive(Debug)]
pub struct WorkSwitch {
    name: String,
    local_addr: Option<SocketAddr>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl WorkSwitch {
    /// Opens the switch `uri` names and starts reading it: the switch, and the queue to attach
    /// to the controller ([`sflm_control::Controller::attach_work_switch`]).
    pub fn open(uri: &SwitchUri) -> Result<(Self, SwitchQueue), SwitchError> {
        let name = uri.to_string();
        let (tx, queue) = work_switch_queue(name.clone());
        let stop = Arc::new(AtomicBool::new(false));
        let (thread, local_addr) = match uri {
            SwitchUri::Gpio { .. } => (gpio::spawn(uri, &name, tx, stop.clone())?, None),
            SwitchUri::Udp { bind, from, timeout_s } => {
                let (t, local) = udp::spawn(&name, *bind, *from, *timeout_s, tx, stop.clone())?;
                (t, Some(local))
            }
        };
        Ok((
            Self {
                name,
                local_addr,
                stop,
                thread: Some(thread),
            },
            queue,
        ))
    }

    /// Its name, the URI (`udp:0.0.0.0:7001`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The address a UDP switch listens on (its port when it was given as 0).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.local_addr
    }
}

impl Drop for WorkSwitch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            // The reader looks at the flag at least every 50 ms (its poll), also while it
            // waits on a full queue.
            let _ = t.join();
        }
    }
}

/// Sends `reading` unless it repeats `last` (the reader sends changes only); false when the
/// reader must stop.
fn send_change(tx: &SwitchSender, last: &mut Option<SwitchReading>, reading: SwitchReading, stop: &AtomicBool) -> bool {
    let repeats = match (last.as_ref(), &reading) {
        (Some(SwitchReading::Lost(_)), SwitchReading::Lost(_)) => true,
        (Some(l), r) => l == r,
        (None, _) => false,
    };
    if repeats {
        return true;
    }
    *last = Some(reading.clone());
    tx.send(reading, stop)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn switch_uris_parse_and_bad_ones_name_the_parameter_and_its_range() {
        assert_eq!(
            parse_switch_uri("gpio:gpiochip0:17?active=low").unwrap(),
            SwitchUri::Gpio {
                chip: "/dev/gpiochip0".into(),
                line: 17,
                active_low: true,
                debounce_ms: 20,
                poll_ms: 10
            }
        );
        let u = parse_switch_uri("udp:0.0.0.0:7001?from=192.168.1.20").unwrap();
        assert_eq!(u.to_string(), "udp:0.0.0.0:7001?from=192.168.1.20");
        for (uri, says) in [
            (
                "udp:0.0.0.0:7001?timeout_s=100",
                "invalid timeout_s \"100\" (expected seconds, 0.05 ..= 60)",
            ),
            ("gpio:gpiochip0:17?active=sideways", "expected high or low"),
            ("gpio:gpiochip0:17?poll_ms=0", "1 ..= 100"),
            ("gpio:gpiochip0", "no :LINE"),
            ("udp:localhost", "not an address and port"),
            (
                "udp:0.0.0.0:7001?baud=9600",
                "unknown parameter \"baud\" (known: from, timeout_s)",
            ),
            ("serial:/dev/ttyUSB0", "unknown scheme"),
        ] {
            let e = parse_switch_uri(uri).unwrap_err().to_string();
            assert!(e.contains(says) && e.contains(uri), "{uri}: {e}");
        }
    }

    #[test]
    fn a_gpio_switch_without_the_feature_says_how_to_rebuild() {
        let uri = parse_switch_uri("gpio:/dev/gpiochip-none:3").unwrap();
        let e = WorkSwitch::open(&uri).unwrap_err().to_string();
        match SWITCH_GPIO_SUPPORTED {
            false => assert!(e.contains("--features gpio"), "{e}"),
            true => assert!(e.contains("cannot request line 3"), "{e}"),
        }
    }
}
