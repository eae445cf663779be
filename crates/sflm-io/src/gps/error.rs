//! [`GpsError`]: why a GPS URI is refused or a backend cannot start, and the schemes its
//! messages list ([`GPS_SCHEMES`]).

/// The URI schemes [`parse_gps_uri`](super::parse_gps_uri) knows, for messages (the
/// errors list them).
pub const GPS_SCHEMES: &str = "nmea-serial:PATH[?baud=N], nmea-udp:IP:PORT, gpsd:HOST:PORT";

/// Why a GPS URI is refused or a backend cannot start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GpsError {
    /// The scheme is not one of [`GPS_SCHEMES`].
    #[error("GPS {uri:?}: unknown scheme {scheme:?} (expected one of {GPS_SCHEMES})")]
    UnknownScheme {
        /// The URI.
        uri: String,
        /// Its scheme (the text before the first `:`).
        scheme: String,
    },
    /// A part the scheme needs is missing.
    #[error("GPS {uri:?}: no {what} (expected e.g. {example})")]
    Missing {
        /// The URI.
        uri: String,
        /// The part (`device path`, `host`, `port`).
        what: &'static str,
        /// A URI that has it.
        example: &'static str,
    },
    /// A part or a query parameter has a value it cannot have.
    #[error("GPS {uri:?}: invalid {what} {value:?} (expected {expected})")]
    BadValue {
        /// The URI.
        uri: String,
        /// The part or parameter.
        what: String,
        /// Its value.
        value: String,
        /// The valid values.
        expected: &'static str,
    },
    /// A query parameter the scheme does not have.
    #[error("GPS {uri:?}: unknown parameter {name:?} (expected {expected})")]
    UnknownParam {
        /// The URI.
        uri: String,
        /// The parameter.
        name: String,
        /// The scheme's parameters.
        expected: &'static str,
    },
    /// A socket could not be made.
    #[error("GPS {what}: {source}")]
    Io {
        /// The URI.
        what: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}
