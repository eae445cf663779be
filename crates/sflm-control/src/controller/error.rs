//! [`LoopError`]: why the loop stopped, naming the frame it stopped at (or set-up).
//!
//! Kept apart from the loop so that the loop reads as its steps; every variant carries what a
//! user needs to find the frame or the parameter.

use thiserror::Error;

use crate::error::Error;
use crate::source::SourceError;

/// Why the loop stopped.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum LoopError {
    /// The frame source failed.
    #[error("the frame source failed {}", after_frame(*after))]
    Frame {
        /// The last frame processed, if any.
        after: Option<u64>,
        /// The source's error.
        #[source]
        source: SourceError,
    },
    /// The speed source failed.
    #[error("the speed source failed at frame {frame} (t = {t_s} s)")]
    Speed {
        /// The frame whose speed was asked.
        frame: u64,
        /// Its time.
        t_s: f64,
        /// The source's error.
        #[source]
        source: SourceError,
    },
    /// A frame of another size than the camera's.
    #[error("frame {frame} is {width_px}×{height_px} px, expected {expected_width_px}×{expected_height_px} px")]
    FrameSize {
        /// The frame.
        frame: u64,
        /// Its width.
        width_px: usize,
        /// Its height.
        height_px: usize,
        /// The camera's width.
        expected_width_px: usize,
        /// The camera's height.
        expected_height_px: usize,
    },
    /// A frame buffer shorter than its size says.
    #[error("frame {frame} holds {len} bytes, expected at least {needed} (packed RGB)")]
    FrameBuffer {
        /// The frame.
        frame: u64,
        /// Bytes given.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// Frame times must increase.
    #[error("frame {frame} at t = {t_s} s does not follow the previous frame at t = {previous_s} s")]
    Time {
        /// The frame.
        frame: u64,
        /// Its time.
        t_s: f64,
        /// The previous frame's time.
        previous_s: f64,
    },
    /// The core refused the configuration (at `frame`, or at construction when `None`).
    #[error("matching failed {}", at_frame(*frame))]
    Core {
        /// The frame, `None` at construction.
        frame: Option<u64>,
        /// The core's error.
        #[source]
        source: sflm_core::Error,
    },
    /// The controller's logic refused a configuration or an input.
    #[error("the controller failed {}", at_frame(*frame))]
    Control {
        /// The frame, `None` at construction.
        frame: Option<u64>,
        /// The controller's error.
        #[source]
        source: Error,
    },
    /// The camera's frames are too small for the matcher's band and strips.
    #[error(
        "the camera's frames are {width_px}×{height_px} px, too small for the matcher (expected at least {min_width_px}×{min_height_px} px: the band is {min_width_px} px wide, matcher.band_width_px, and a strip {min_height_px} px tall)"
    )]
    FrameTooSmall {
        /// Width of the camera's frames.
        width_px: usize,
        /// Their height.
        height_px: usize,
        /// The narrowest frame the band fits in.
        min_width_px: usize,
        /// The lowest frame a strip fits in.
        min_height_px: usize,
    },
    /// The caller's step handler (a nozzle bank, a log) failed.
    #[error("the output failed at frame {frame}")]
    Sink {
        /// The frame.
        frame: u64,
        /// The handler's error.
        #[source]
        source: SourceError,
    },
}

/// `after frame 10`, or `before the first frame`.
fn after_frame(frame: Option<u64>) -> String {
    match frame {
        Some(k) => format!("after frame {k}"),
        None => "before the first frame".into(),
    }
}

/// `at frame 10`, or `at set-up`.
fn at_frame(frame: Option<u64>) -> String {
    match frame {
        Some(k) => format!("at frame {k}"),
        None => "at set-up".into(),
    }
}
