//! What can be wrong with a recording: every error names the file and what is wrong with it
//! (the key, the line, the value and what was expected), so a hand-made or damaged recording is
//! easy to fix.

use std::path::PathBuf;

use thiserror::Error;

/// What can be wrong with a recording.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum RecordingError {
    /// A file cannot be read.
    #[error("cannot read {}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// `meta.json` is not JSON.
    #[error("{} is not valid JSON", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// A key `meta.json` must hold is missing.
    #[error("{}: missing key {key}", path.display())]
    MissingKey {
        /// The file.
        path: PathBuf,
        /// Dotted key, e.g. `camera.focal_px`.
        key: String,
    },
    /// A key holds a value of the wrong type or outside its range.
    #[error("{}: invalid {key} = {value} (expected {expected})", path.display())]
    BadValue {
        /// The file.
        path: PathBuf,
        /// Dotted key or column name.
        key: String,
        /// The value found, as text.
        value: String,
        /// What was expected.
        expected: String,
    },
    /// A CSV line cannot be read.
    #[error("{} line {line}: {message}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// Line number, 1-based (the header is line 1).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// An image cannot be decoded.
    #[error("cannot decode image {}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: image::ImageError,
    },
    /// An image has the wrong size.
    #[error("{} is {width}x{height}, expected {expected_width}x{expected_height}", path.display())]
    ImageSize {
        /// The file.
        path: PathBuf,
        /// Width found.
        width: u32,
        /// Height found.
        height: u32,
        /// Width expected.
        expected_width: u32,
        /// Height expected.
        expected_height: u32,
    },
    /// `meta.json`'s camera size is not the size of the recording's frames.
    #[error(
        "{}: {key} says the frames are {declared_width}x{declared_height}, but {frame} (and most of the first {sampled} frames) is {width}x{height}; correct {key} in meta.json",
        path.display(),
        frame = frame.display()
    )]
    FrameSizeDisagrees {
        /// `meta.json`.
        path: PathBuf,
        /// The keys that disagree: `camera.width`, `camera.height` or both.
        key: &'static str,
        /// Width `meta.json` gives.
        declared_width: usize,
        /// Height `meta.json` gives.
        declared_height: usize,
        /// The first frame of the size found.
        frame: PathBuf,
        /// Width most of the sampled frames have.
        width: usize,
        /// Height most of the sampled frames have.
        height: usize,
        /// Frames whose size was read.
        sampled: usize,
    },
    /// A frame index past the end.
    #[error("frame {index} does not exist (the recording holds {frames} frames, 0..{frames})")]
    FrameIndex {
        /// Index asked for.
        index: usize,
        /// Frames in the recording.
        frames: usize,
    },
    /// A sensor's data was asked for, but `meta.json` says it was not recorded.
    #[error("{}: {key} is null (the recording has no {key} data)", path.display())]
    Absent {
        /// `meta.json`.
        path: PathBuf,
        /// Key of the sensor, e.g. `sensors.lidar`.
        key: &'static str,
    },
}
