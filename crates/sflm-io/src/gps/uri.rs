//! GPS URIs: `nmea-serial:PATH[?baud=N]`, `nmea-udp:IP:PORT[?from=IP[:PORT]]`, `gpsd:HOST:PORT`
//! parsed into a [`GpsUri`] (the device and its [`GpsLimits`]) and written back for messages.

use std::fmt;
use std::net::{IpAddr, SocketAddr};

use super::error::GpsError;
use super::limits::GpsLimits;

/// Baud rates a serial GPS may be opened at.
pub const BAUD_RATES: [u32; 11] = [
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600,
];
const BAUD_EXPECTED: &str = "one of 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600";

/// Where a GPS is.
#[derive(Debug, Clone, PartialEq)]
pub enum GpsDevice {
    /// NMEA from a serial port (`nmea-serial:/dev/ttyUSB0?baud=4800`).
    Serial {
        /// The device path.
        path: String,
        /// The baud rate, one of [`BAUD_RATES`]; 4800 (NMEA 0183's) by default.
        baud: u32,
    },
    /// NMEA datagrams on a UDP port (`nmea-udp:0.0.0.0:10110`), one or more sentences each.
    Udp {
        /// The address to listen on (port 0: any free one, see [`GpsHandle::local_addr`](super::GpsHandle::local_addr)).
        bind: SocketAddr,
        /// The one sender whose datagrams are taken (`from=`); the others are refused.
        from: UdpSender,
    },
    /// A gpsd daemon's JSON reports (`gpsd:127.0.0.1:2947`).
    Gpsd {
        /// Its host name or address.
        host: String,
        /// Its TCP port (gpsd's is 2947).
        port: u16,
    },
}

/// Which sender a UDP source takes its datagrams from: one only, so that a second program on
/// the same port (a spoofer, a forgotten replay) cannot mix its speeds in. Datagrams from any
/// other sender are refused, each a [`SensorEvent::Rejected`](sflm_control::SensorEvent::Rejected)
/// naming both addresses (counted by the fusion as every rejected input is).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UdpSender {
    /// The first sender heard, by address and port (no `from=`): the source is pinned to it for
    /// the whole run, so a receiver that restarts from another port is refused too.
    #[default]
    First,
    /// This address and port only (`from=192.168.1.20:4001`).
    Addr(SocketAddr),
    /// Any port of this host (`from=192.168.1.20`): a sender that restarts from another port
    /// is still taken, and so is any other program on that host.
    Host(IpAddr),
}

impl UdpSender {
    /// The sender a `from=` value names: an address with its port (`192.168.1.20:4001`,
    /// `[::1]:4001`) or a host alone (`192.168.1.20`, `[::1]`); `None` for anything else.
    pub(crate) fn parse_from(value: &str) -> Option<Self> {
        let host = value
            .strip_prefix('[')
            .and_then(|h| h.strip_suffix(']'))
            .unwrap_or(value);
        if let Ok(a) = value.parse::<SocketAddr>() {
            Some(UdpSender::Addr(a))
        } else {
            host.parse::<IpAddr>().ok().map(UdpSender::Host)
        }
    }

    /// Whether a datagram from `peer` is taken; `pinned` is the first sender, once heard.
    pub fn accepts(&self, pinned: Option<SocketAddr>, peer: SocketAddr) -> bool {
        let same_ip = |a: IpAddr, b: IpAddr| a.to_canonical() == b.to_canonical();
        let same = |a: SocketAddr, b: SocketAddr| same_ip(a.ip(), b.ip()) && a.port() == b.port();
        match *self {
            UdpSender::First => pinned.is_none_or(|p| same(p, peer)),
            UdpSender::Addr(a) => same(a, peer),
            UdpSender::Host(ip) => same_ip(ip, peer.ip()),
        }
    }
}

impl fmt::Display for UdpSender {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            UdpSender::First => f.write_str("the first sender"),
            UdpSender::Addr(a) => write!(f, "{a}"),
            UdpSender::Host(IpAddr::V6(ip)) => write!(f, "[{ip}]"),
            UdpSender::Host(ip) => write!(f, "{ip}"),
        }
    }
}

/// A parsed GPS URI: the device and the plausibility limits.
#[derive(Debug, Clone, PartialEq)]
pub struct GpsUri {
    /// Where the GPS is.
    pub device: GpsDevice,
    /// What its readings must satisfy (`max_accel=` sets [`GpsLimits::max_accel_mps2`]).
    pub limits: GpsLimits,
}

impl fmt::Display for GpsUri {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.device {
            GpsDevice::Serial { path, baud } => write!(f, "nmea-serial:{path}?baud={baud}"),
            GpsDevice::Udp {
                bind,
                from: UdpSender::First,
            } => write!(f, "nmea-udp:{bind}"),
            GpsDevice::Udp { bind, from } => write!(f, "nmea-udp:{bind}?from={from}"),
            GpsDevice::Gpsd { host, port } if host.contains(':') => write!(f, "gpsd:[{host}]:{port}"),
            GpsDevice::Gpsd { host, port } => write!(f, "gpsd:{host}:{port}"),
        }
    }
}

const SERIAL_EXAMPLE: &str = "nmea-serial:/dev/ttyUSB0?baud=4800";
const UDP_EXAMPLE: &str = "nmea-udp:0.0.0.0:10110";
const GPSD_EXAMPLE: &str = "gpsd:127.0.0.1:2947";
const MAX_ACCEL_EXPECTED: &str = "m/s², 0.1 ..= 100";
const FROM_EXPECTED: &str = "the sender's IP address, with or without its port: 192.168.1.20 or 192.168.1.20:4001";

/// Parses `nmea-serial:PATH[?baud=N]`, `nmea-udp:IP:PORT[?from=IP[:PORT]]` or `gpsd:HOST:PORT`
/// (IPv6 in brackets; an optional `//` after the scheme), each with an optional `max_accel=M`
/// (m/s²).
///
/// Keys: `baud` (serial only, one of [`BAUD_RATES`], default 4800); `max_accel` (every scheme,
/// [`GpsLimits::max_accel_mps2`]); `from` (UDP only, [`UdpSender`]): the one sender taken,
/// `IP:PORT` or any port of `IP`; without it, the first sender heard.
///
/// ```
/// use sflm_io::{GpsDevice, parse_gps_uri};
///
/// let uri = parse_gps_uri("nmea-serial:/dev/ttyUSB0?baud=9600&max_accel=3")?;
/// assert_eq!(uri.device, GpsDevice::Serial { path: "/dev/ttyUSB0".into(), baud: 9600 });
/// assert_eq!(uri.limits.max_accel_mps2, 3.0);
/// let err = parse_gps_uri("nmea-serial:/dev/ttyUSB0?baud=1234").unwrap_err().to_string();
/// assert!(err.contains("invalid baud \"1234\" (expected one of 1200, 2400, 4800"), "{err}");
/// let uri = parse_gps_uri("nmea-udp:0.0.0.0:10110?from=192.168.1.20:4001")?;
/// assert_eq!(uri.to_string(), "nmea-udp:0.0.0.0:10110?from=192.168.1.20:4001");
/// # Ok::<(), sflm_io::GpsError>(())
/// ```
pub fn parse_gps_uri(uri: &str) -> Result<GpsUri, GpsError> {
    let owned = || uri.to_string();
    let Some((scheme, rest)) = uri.split_once(':') else {
        return Err(GpsError::UnknownScheme {
            uri: owned(),
            scheme: String::new(),
        });
    };
    let rest = rest.strip_prefix("//").unwrap_or(rest);
    let (target, query) = rest.split_once('?').unwrap_or((rest, ""));
    let (params, example) = match scheme {
        "nmea-serial" => ("baud, max_accel", SERIAL_EXAMPLE),
        "nmea-udp" => ("from, max_accel", UDP_EXAMPLE),
        "gpsd" => ("max_accel", GPSD_EXAMPLE),
        _ => {
            return Err(GpsError::UnknownScheme {
                uri: owned(),
                scheme: scheme.to_string(),
            });
        }
    };
    let mut limits = GpsLimits::default();
    let mut baud = 4800;
    let mut from = UdpSender::First;
    for pair in query.split('&').filter(|p| !p.is_empty()) {
        let Some((name, value)) = pair.split_once('=') else {
            return Err(GpsError::BadValue {
                uri: owned(),
                what: "parameter".into(),
                value: pair.into(),
                expected: "name=value",
            });
        };
        let bad = |expected| GpsError::BadValue {
            uri: owned(),
            what: name.into(),
            value: value.into(),
            expected,
        };
        match name {
            "baud" if scheme == "nmea-serial" => {
                baud = value
                    .parse()
                    .ok()
                    .filter(|b| BAUD_RATES.contains(b))
                    .ok_or_else(|| bad(BAUD_EXPECTED))?;
            }
            "from" if scheme == "nmea-udp" => {
                from = UdpSender::parse_from(value).ok_or_else(|| bad(FROM_EXPECTED))?;
            }
            "max_accel" => {
                limits.max_accel_mps2 = value
                    .parse()
                    .ok()
                    .filter(|a: &f64| (0.1..=100.0).contains(a))
                    .ok_or_else(|| bad(MAX_ACCEL_EXPECTED))?;
            }
            _ => {
                return Err(GpsError::UnknownParam {
                    uri: owned(),
                    name: name.into(),
                    expected: params,
                });
            }
        }
    }
    let missing = |what| GpsError::Missing {
        uri: owned(),
        what,
        example,
    };
    let device = if scheme == "nmea-serial" {
        if target.is_empty() {
            return Err(missing("device path"));
        }
        GpsDevice::Serial {
            path: target.to_string(),
            baud,
        }
    } else {
        if target.is_empty() {
            return Err(missing("host and port"));
        }
        let (host, port) = target.rsplit_once(':').ok_or_else(|| missing("port"))?;
        let host = host.strip_prefix('[').and_then(|h| h.strip_suffix(']')).unwrap_or(host);
        if host.is_empty() {
            return Err(missing("host"));
        }
        if port.is_empty() {
            return Err(missing("port"));
        }
        let port: u16 = port.parse().map_err(|_| GpsError::BadValue {
            uri: owned(),
            what: "port".into(),
            value: port.into(),
            expected: "0 ..= 65535",
        })?;
        if scheme == "gpsd" {
            GpsDevice::Gpsd {
                host: host.to_string(),
                port,
            }
        } else {
            let ip: IpAddr = host.parse().map_err(|_| GpsError::BadValue {
                uri: owned(),
                what: "address to listen on".into(),
                value: host.into(),
                expected: "an IP address, e.g. 0.0.0.0, 127.0.0.1 or [::]",
            })?;
            GpsDevice::Udp {
                bind: SocketAddr::new(ip, port),
                from,
            }
        }
    };
    Ok(GpsUri { device, limits })
}
