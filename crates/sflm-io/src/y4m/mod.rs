//! YUV4MPEG2 (`.y4m`): uncompressed planar video with a one-line text header, what
//! `ffmpeg -f yuv4mpegpipe` and most camera tools can write to a file or a pipe.
//!
//! A stream is the header line `YUV4MPEG2 W<width> H<height> F<num>:<den> …\n`, then for each
//! frame a line `FRAME[ params]\n` and the Y', Cb, Cr planes. Only 8-bit colour spaces are read.
//! The reader is written here rather than taken from the `y4m` crate because that crate reads a
//! frame with `read_exact`: a stream cut off mid-frame is indistinguishable from its end, the
//! bytes that arrived are not counted, errors name neither the tag nor the byte offset, and it
//! allocates the whole frame buffer from the header before any pixel arrives.
//!
//! # Damage
//!
//! A pipe or a damaged file can lose bytes or carry foreign ones, and Y4M has no checksum and no
//! length but the header's, so the reader judges frames by their `FRAME` lines: `FRAME` and a
//! newline, or a space and parameters up to one (at most [`MAX_LINE`] bytes, no control
//! character, no `FRAME` marker inside: a damaged line that runs into planes soon breaks these).
//! A sprayer must not stop over one corrupt frame, so where a `FRAME` line should be and is not:
//!
//! * **A frame cut short**, its planes holding the next `FRAME` line: the frame is a [`BadFrame`](sflm_control::BadFrame)
//!   (index, time, the byte where a `FRAME` line was expected and the one where it was found),
//!   and the next frame starts at the line found, with the next index (the short frame counts
//!   as one frame, whatever it lost), so it is neither lost too nor shifted in time. Planes are
//!   taken for a short frame's only when the bytes after them are not a `FRAME` line: an image
//!   can hold these bytes by chance, and a frame whose next line is in place is delivered whole.
//!   Every frame's planes are searched for a marker, or its beginning at their end (`memchr`'s
//!   `memmem`: a fraction of a millisecond for 640 × 480); the bytes after them, which on a pipe
//!   come with the next frame, are waited for only when the search finds one.
//! * **Anything else** (garbage, a damaged `FRAME` line): the reader skips to the next `FRAME`
//!   line. The bytes since the last `FRAME` line read are counted in frames of the stream, to the
//!   nearest, so that the frames after the damage keep their index and their time (`index /
//!   fps`, by which the controller pairs frames with the odometer). Less than half a frame (text
//!   written into the pipe) costs no index: it is reported once, as a [`BadFrame`](sflm_control::BadFrame) with no time
//!   (it is no frame, so the valves' clock is not moved) and the index of the frame after it,
//!   saying how many bytes were skipped and "no frame lost". It is reported rather than skipped
//!   in silence so that the log shows a link that damages its stream; it counts towards the
//!   fail-safe like a bad frame, and the good frame after it ends the run. A frame's bytes or
//!   more (a damaged `FRAME` line skips its whole frame) are frames lost, one [`BadFrame`](sflm_control::BadFrame) each
//!   at its time, so the fail-safe sees how long the stream was blind.
//! * The search is bounded ([`Y4mSource::resync_limit`]: [`RESYNC_FRAMES`] frames, at least
//!   [`RESYNC_MIN_BYTES`]). No `FRAME` line within it, or before the end of the stream, is an
//!   [`Error`](crate::Error) naming the offset and the last frame: that stream is not Y4M, or no longer.
//!
//! A stream cut off inside a frame ends with one [`BadFrame`](sflm_control::BadFrame) saying how many of its bytes came.
//!
//! What cannot be told apart: bytes added inside a frame's planes, or lost at their end with the
//! next `FRAME` line, look like garbage after an intact frame. That frame is delivered (with its
//! last bytes wrong, as a flipped bit, which no Y4M reader can see, would leave them), so that
//! garbage between two frames costs no good frame. Planes that end in `F` (`FR`, …) before a
//! `FRAME` line that lost as many bytes read as a short frame before an intact one: the frame
//! lost is then that one rather than the next. Damage of more than half a frame's planes can
//! shift the index of the frames after it by one.
//!
//! # What each file holds
//!
//! * `header` — [`Y4mHeader`], [`FrameRate`], [`Colorspace`]: the header line parsed.
//! * `reader` — [`Y4mSource`]: the frames read and converted, the resynchronisation after
//!   damage.
//! * `scan` — the reader's input buffer: look-ahead, take-back, the search for `FRAME` lines
//!   and its bounds ([`MAX_LINE`], [`RESYNC_FRAMES`], [`RESYNC_MIN_BYTES`]).
//! * `writer` — [`Y4mWriter`].

mod header;
mod reader;
mod scan;
mod writer;

pub use header::{Colorspace, FrameRate, Y4mHeader};
pub use reader::Y4mSource;
pub use scan::{MAX_LINE, RESYNC_FRAMES, RESYNC_MIN_BYTES};
pub use writer::Y4mWriter;
