//! Errors of the core: a bad configuration or a pair of frames that does not fit it.

use thiserror::Error;

use crate::range::OutOfRange;

/// Why a configuration, a frame or a pair of frames was refused.
///
/// Every variant names the parameter, the value given and the valid range, so a
/// message can be shown to a user as is.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum Error {
    /// A pixel buffer is shorter than its width, height and stride say.
    #[error("image buffer holds {len} bytes, but {width}x{height} with stride {stride} needs {needed}")]
    BufferTooSmall {
        /// Bytes in the buffer.
        len: usize,
        /// Bytes needed.
        needed: usize,
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// Row stride in bytes.
        stride: usize,
    },
    /// An image dimension or stride is out of range.
    #[error("invalid image {what} {value} (expected {min} ..= {max})")]
    ImageDimension {
        /// Which dimension (`width`, `height`, `stride`).
        what: &'static str,
        /// The value given.
        value: usize,
        /// Smallest valid value.
        min: usize,
        /// Largest valid value.
        max: usize,
    },
    /// The two frames of a pair differ in size.
    #[error("frames differ in size: A is {a_width}x{a_height}, B is {b_width}x{b_height}")]
    SizeMismatch {
        /// Width of frame A.
        a_width: usize,
        /// Height of frame A.
        a_height: usize,
        /// Width of frame B.
        b_width: usize,
        /// Height of frame B.
        b_height: usize,
    },
    /// A numeric parameter is outside its valid range.
    #[error(transparent)]
    Parameter(#[from] OutOfRange),
    /// The search range is empty or reversed.
    #[error("invalid search range {min}..{max} (expected MIN <= MAX, both >= 0, at most {max_candidates} candidates)")]
    SearchRange {
        /// Smallest shift given.
        min: i64,
        /// Largest shift given.
        max: i64,
        /// Most candidate shifts a matcher accepts.
        max_candidates: usize,
    },
    /// The band does not fit inside the frame.
    #[error(
        "band {x0}..{x1} does not fit a frame {width} px wide (band width must be <= {width} and start at 0 ..= {max_x0})"
    )]
    BandOutsideFrame {
        /// First column of the band.
        x0: usize,
        /// One past the last column of the band.
        x1: usize,
        /// Frame width.
        width: usize,
        /// Largest first column a band of this width may have.
        max_x0: usize,
    },
    /// Frame B lacks the columns that the search range needs for the band.
    #[error(
        "search range {min}..{max} {direction} needs frame B columns {need_x0}..{need_x1}, outside the frame (0..{width}); \
         for this band the largest shift that fits is {max_fit}"
    )]
    SearchOutsideFrame {
        /// Smallest shift.
        min: usize,
        /// Largest shift.
        max: usize,
        /// Direction of image motion.
        direction: &'static str,
        /// First column of B needed (may be negative).
        need_x0: i64,
        /// One past the last column of B needed.
        need_x1: i64,
        /// Frame width.
        width: usize,
        /// Largest shift that fits with this band.
        max_fit: i64,
    },
    /// The frames no longer overlap enough: the canopy shift leaves the band without a match.
    #[error(
        "frames do not overlap enough: the search needs shifts up to {needed_px} px, but the band leaves room for {available_px} px (slow down, raise the frame rate or narrow the band)"
    )]
    InsufficientOverlap {
        /// Largest shift the plan needs.
        needed_px: usize,
        /// Largest shift the frame leaves room for.
        available_px: usize,
    },
}

/// A value given as text (a command-line flag, a file) that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("invalid {what} {input:?} ({expected})")]
pub struct ParseError {
    /// What was being parsed (`search range`, `direction`).
    pub what: &'static str,
    /// The text given.
    pub input: String,
    /// What was expected instead.
    pub expected: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_ranges_read_as_lower_bounds() {
        let e = Error::Parameter(crate::OutOfRange {
            name: "strip_stride",
            value: 0.0,
            min: 1.0,
            max: usize::MAX as f64,
        });
        assert_eq!(e.to_string(), "invalid strip_stride 0 (expected >= 1)");
        let e = Error::Parameter(crate::OutOfRange {
            name: "window",
            value: 300.0,
            min: 1.0,
            max: 200.0,
        });
        assert_eq!(e.to_string(), "invalid window 300 (expected 1 ..= 200)");
    }
}
