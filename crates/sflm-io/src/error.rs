//! The crate's error type. Range checks are [`sflm_core::check_range`]'s, mapped into
//! [`Error::Invalid`] (`From<OutOfRange>`), so every crate spells a range the same way.

use std::path::PathBuf;

use sflm_core::{OutOfRange, range_text};

/// Why a source, a writer or a pacer could not be made or could not go on.
///
/// A frame that a source skips while its stream goes on is not one of these: it is a
/// [`sflm_control::BadFrame`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Reading or writing failed.
    #[error("{what}: {source}")]
    Io {
        /// The file, directory or stream.
        what: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The image directory does not exist.
    #[error("image directory {}: does not exist", dir.display())]
    DirMissing {
        /// The directory.
        dir: PathBuf,
    },
    /// The path given as an image directory is something else.
    #[error("image directory {}: not a directory", dir.display())]
    NotADirectory {
        /// The path.
        dir: PathBuf,
    },
    /// The image directory holds no PNG or JPEG file.
    #[error("image directory {}: no image in it (expected files ending in .png, .jpg or .jpeg)", dir.display())]
    NoImages {
        /// The directory.
        dir: PathBuf,
    },
    /// None of the images of the directory decodes.
    #[error("image directory {}: none of its {count} images decodes (the first: {first})", dir.display())]
    NoImageDecodes {
        /// The directory.
        dir: PathBuf,
        /// How many images it holds.
        count: usize,
        /// Why the first one failed, naming it.
        first: String,
    },
    /// An image does not decode.
    #[error("{what}: {source}")]
    Image {
        /// The image (its file).
        what: String,
        /// The decoder's error.
        #[source]
        source: image::ImageError,
    },
    /// An image's header gives a size this reader does not accept.
    #[error("{what}: image {width_px}×{height_px} (expected sides 1 ..= {max_side_px}, at most {max_pixels} pixels)")]
    ImageSize {
        /// The image (its file).
        what: String,
        /// Width, pixels.
        width_px: usize,
        /// Height, pixels.
        height_px: usize,
        /// The longest side accepted, [`crate::MAX_SIDE_PX`].
        max_side_px: usize,
        /// The most pixels accepted, [`crate::MAX_PIXELS`].
        max_pixels: usize,
    },
    /// The image decoder panicked on a corrupt file (an assertion of `image`'s JPEG decoder),
    /// caught by [`crate::catch_decoder_panic`].
    #[error("{what}: corrupt image: the decoder failed on it ({reason})")]
    DecoderPanic {
        /// The image (its file).
        what: String,
        /// The decoder's panic message.
        reason: String,
    },
    /// An image's samples are of a kind this reader does not convert.
    #[error("{what}: colour type {found} not read (expected 8 or 16-bit grey or RGB)")]
    ColourType {
        /// The image (its file).
        what: String,
        /// The decoder's name for it (`Rgb32F`).
        found: String,
    },
    /// A parameter is out of its range (from [`sflm_core::check_range`]).
    #[error("invalid {name} {value} (expected {})", range_text(*min, *max))]
    Invalid {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The smallest valid value.
        min: f64,
        /// The largest valid value.
        max: f64,
    },
    /// The stream does not begin with the YUV4MPEG2 signature.
    #[error("{what}: not a YUV4MPEG2 stream (expected \"YUV4MPEG2 \" at byte 0, found {found:?})")]
    NotY4m {
        /// The stream.
        what: String,
        /// The first bytes, as text.
        found: String,
    },
    /// The stream ended inside its header.
    #[error("{what}: stream cut off in its header after {got} bytes")]
    HeaderCutOff {
        /// The stream.
        what: String,
        /// Bytes of header that arrived.
        got: usize,
    },
    /// A stream or frame header line is longer than any real one.
    #[error("{what}: header line at byte {offset} longer than {max} bytes")]
    HeaderTooLong {
        /// The stream.
        what: String,
        /// Where the line starts, bytes from the start of the stream.
        offset: u64,
        /// The longest line accepted.
        max: usize,
    },
    /// A header tag has a value it cannot have.
    #[error("{what}: invalid header tag {tag}{value} (expected {expected})")]
    BadTag {
        /// The stream.
        what: String,
        /// The tag letter.
        tag: char,
        /// Its value as written.
        value: String,
        /// The values accepted.
        expected: &'static str,
    },
    /// A header tag this reader does not know.
    #[error("{what}: unknown header tag {field:?} (expected one of W, H, F, I, A, C, X)")]
    UnknownTag {
        /// The stream.
        what: String,
        /// The whole field as written.
        field: String,
    },
    /// A tag the header must have is missing.
    #[error("{what}: header has no {tag} tag (it is required)")]
    MissingTag {
        /// The stream.
        what: String,
        /// The tag letter.
        tag: char,
    },
    /// The frame is larger than this reader accepts.
    #[error("{what}: frame {width_px}×{height_px} too large (expected at most {max_pixels} pixels)")]
    TooLarge {
        /// The stream.
        what: String,
        /// Width, pixels.
        width_px: usize,
        /// Height, pixels.
        height_px: usize,
        /// The most pixels accepted.
        max_pixels: usize,
    },
    /// Where a frame should start there is something else, and no `FRAME` line follows it
    /// before the end of the stream.
    #[error(
        "{what}: bad frame marker at byte {offset} {} (expected \"FRAME\", found {found:?}); no FRAME marker in the {to_end} bytes to the end of the stream",
        after_frame(*.after)
    )]
    BadFrameMarker {
        /// The stream.
        what: String,
        /// Bytes from the start of the stream.
        offset: u64,
        /// The last frame delivered or reported bad; `None` before the first.
        after: Option<u64>,
        /// What was there, as text.
        found: String,
        /// Bytes from `offset` to the end of the stream.
        to_end: u64,
    },
    /// Where a frame should start there is something else, and no `FRAME` line follows it
    /// within the most bytes searched ([`crate::y4m::Y4mSource::resync_limit`]).
    #[error(
        "{what}: bad frame marker at byte {offset} {} (expected \"FRAME\", found {found:?}); no FRAME marker in the next {limit} bytes (searched at most: {resync_frames} frames of this stream, at least {resync_min_bytes} bytes)",
        after_frame(*.after)
    )]
    NoFrameMarker {
        /// The stream.
        what: String,
        /// Bytes from the start of the stream.
        offset: u64,
        /// The last frame delivered or reported bad; `None` before the first.
        after: Option<u64>,
        /// What was there, as text.
        found: String,
        /// Bytes searched.
        limit: u64,
        /// The search's bound in frames of this stream.
        resync_frames: usize,
        /// The search's bound in bytes, at least.
        resync_min_bytes: usize,
    },
    /// The stream has no frame rate and none was given.
    #[error("{what}: no frame rate (the header has no F tag; give one with set_fps)")]
    NoFrameRate {
        /// The stream.
        what: String,
    },
    /// A frame handed to the writer is smaller than its size says.
    #[error("{what}: frame of {got} bytes (expected {expected}: 3 × {width_px} × {height_px})")]
    ShortFrame {
        /// The stream.
        what: String,
        /// Bytes given.
        got: usize,
        /// Bytes needed.
        expected: usize,
        /// Width, pixels.
        width_px: usize,
        /// Height, pixels.
        height_px: usize,
    },
}

/// "after frame 10", or "before the first frame" when there was none.
fn after_frame(after: Option<u64>) -> String {
    match after {
        Some(k) => format!("after frame {k}"),
        None => "before the first frame".to_owned(),
    }
}

impl From<OutOfRange> for Error {
    fn from(e: OutOfRange) -> Self {
        let OutOfRange { name, value, min, max } = e;
        Error::Invalid { name, value, min, max }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A range error names the parameter, its value and the range (`1 ..= 16384`).
    #[test]
    fn range_errors_read_as_they_did() {
        let text = |name, v, min, max| Error::from(sflm_core::check_range(name, v, min, max).unwrap_err()).to_string();
        assert_eq!(
            text("fps", 0.0, 0.001, 100_000.0),
            "invalid fps 0 (expected 0.001 ..= 100000)"
        );
        assert_eq!(
            text("frame_rate_num", 0.0, 1.0, f64::from(u32::MAX)),
            "invalid frame_rate_num 0 (expected 1 ..= 4294967295)"
        );
        assert_eq!(
            text("width_px", 0.0, 1.0, 16384.0),
            "invalid width_px 0 (expected 1 ..= 16384)"
        );
        assert!(sflm_core::check_range("fps", f64::NAN, 0.001, 100_000.0).is_err());
    }
}
