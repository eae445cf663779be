//! The simulator's errors.

use std::path::PathBuf;

use sflm_core::check_range;

/// Why a simulation could not be configured or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A parameter lies outside its valid range.
    #[error(transparent)]
    Parameter(#[from] sflm_core::OutOfRange),
    /// A pixel buffer does not hold `width × height` pixels.
    #[error("{what} buffer holds {len} pixels, but {width}x{height} needs {needed}")]
    BufferSize {
        /// Which buffer.
        what: &'static str,
        /// Pixels in the buffer.
        len: usize,
        /// Pixels needed.
        needed: usize,
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
    },
    /// Two parameters contradict each other.
    #[error("invalid {name}: {reason}")]
    Inconsistent {
        /// The parameter to change.
        name: &'static str,
        /// What is wrong and what would fix it.
        reason: String,
    },
    /// No preset has this name.
    #[error("unknown preset {name:?} (expected one of {known})")]
    UnknownPreset {
        /// The name asked for.
        name: String,
        /// The preset names.
        known: &'static str,
    },
    /// The TOML scene file could not be parsed.
    #[error("cannot parse the simulation config")]
    Config {
        /// The parser's error, with line and column.
        #[source]
        source: toml::de::Error,
    },
    /// A file or directory could not be written.
    #[error("cannot write {path}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An image could not be encoded.
    #[error("cannot encode {path}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: image::ImageError,
    },
    /// The metadata could not be serialised.
    #[error("cannot serialise {path}")]
    Json {
        /// The metadata file.
        path: PathBuf,
        /// The serialiser's error.
        #[source]
        source: serde_json::Error,
    },
}

/// Checks `min <= value <= max` (and finite), naming the parameter otherwise
/// ([`sflm_core::check_range`] in this crate's error).
pub(crate) fn check(name: &'static str, value: f64, min: f64, max: f64) -> Result<(), SimError> {
    Ok(check_range(name, value, min, max)?)
}
