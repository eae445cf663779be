//! Errors of the evaluation bench.

use std::path::PathBuf;

use thiserror::Error;

/// Why a map, a frame, a parameter or a file was refused.
///
/// Every variant names what was refused, the value given and what would have been accepted.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A numeric parameter is outside its valid range.
    #[error(transparent)]
    Parameter(#[from] sflm_core::OutOfRange),
    /// A wall map or its geometry was refused (`sflm-sim` owns [`crate::WallMap`]).
    #[error(transparent)]
    Sim(#[from] sflm_sim::SimError),
    /// Two wall maps compared with each other do not cover the same wall with the same pixels.
    #[error(
        "wall maps differ in geometry: estimate is {estimate}, ground truth is {truth} (both must have the same size, origin and resolution)"
    )]
    GeometryMismatch {
        /// The estimate's geometry, as text.
        estimate: String,
        /// The ground truth's geometry, as text.
        truth: String,
    },
    /// A frame of a pass differs in size from the first frame.
    #[error("frame {frame} is {width}x{height}, but the pass started with {expected_width}x{expected_height} frames")]
    FrameSize {
        /// Index of the frame in the pass (0 = first).
        frame: usize,
        /// Its width in pixels.
        width: usize,
        /// Its height in pixels.
        height: usize,
        /// Width of the first frame.
        expected_width: usize,
        /// Height of the first frame.
        expected_height: usize,
    },
    /// A pass needs at least one frame.
    #[error("the pass holds no frame (a panorama needs at least 1)")]
    EmptyPass,
    /// The core refused a matcher configuration or a pair of frames.
    #[error("matching frame {frame} with frame {}", frame.saturating_sub(1))]
    Core {
        /// Index of the second frame of the pair.
        frame: usize,
        /// The core's reason.
        source: sflm_core::Error,
    },
    /// A file could not be written.
    #[error("cannot write {}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// An image could not be encoded or written.
    #[error("cannot write image {}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// The reason.
        source: image::ImageError,
    },
    /// The plotting library failed while drawing.
    #[error("cannot draw plot {what}: {message}")]
    Plot {
        /// Which plot.
        what: &'static str,
        /// The plotting library's message.
        message: String,
    },
}
