//! Where `sflm run` gets its frames: a directory of images, a YUV4MPEG2 file or pipe (a camera
//! through `ffmpeg -f yuv4mpegpipe`); and where it writes its overlay video. (Playing a file at
//! its frame rate, `--realtime`, is the loop's pacer: `sflm_control::Controller::run_live`, which holds each frame to its time with the valve ticks on the wall clock between.)
//!
//! Every source is a [`sflm_control::FrameSource`] delivering packed 8-bit RGB in a buffer it
//! reuses from frame to frame. A frame it cannot deliver while its stream goes on (a corrupt
//! file, a Y4M frame cut short or garbage in a Y4M stream, after which the reader goes on at the
//! next frame, a stream cut off mid-frame) is a [`sflm_control::BadFrame`], which the controller
//! skips and counts; anything else is an [`Error`] naming the file or stream, and, for a stream,
//! the byte offset. No input makes these panic or allocate more than its header's frame size.
//!
//! # Brief overview
//!
//! * [`ImageDirSource`] — PNG and JPEG files of a directory in the natural order of their
//!   names ([`natural_cmp`]), frame `k` at `k / fps`; [`ImageDirSource::name`] gives the file of
//!   a frame. [`decode_frame_bytes`] is its decoding of one image, from bytes in memory;
//!   [`catch_decoder_panic`] turns a panic of the image decoder on a corrupt file into an error.
//! * [`Y4mSource`] — a YUV4MPEG2 stream from a file ([`Y4mSource::open`]), the standard input
//!   ([`Y4mSource::stdin`]) or any reader; [`Y4mHeader`], [`Colorspace`], [`FrameRate`].
//! * [`Y4mWriter`] — packed RGB frames to a YUV4MPEG2 stream.
//! * [`GpioEncoder`] — a wheel encoder on a GPIO line (cargo feature `gpio`), its URI
//!   ([`EncoderConfig`]) and the device-free edge counting ([`TickCounter`]).
//! * [`Error`] — every refusal names the file or stream, the value and what was expected.
//! * [`valves`] — nozzle outputs: the valve frame and its decoders, frames to serial and UDP
//!   boards on change and as a heartbeat, GPIO lines (feature `gpio`), [`parse_output_uri`] →
//!   [`OutputUri`] → [`open_output`]; [`OutputError`] (`docs/VALVES.md`).
//! * [`switch`] — the work switch (a tractor's spray switch): a GPIO line (feature `gpio`) or
//!   `on` / `off` UDP datagrams, [`switch::parse_switch_uri`] → [`switch::SwitchUri`] →
//!   [`switch::WorkSwitch::open`], whose readings close every nozzle while it is off.
//! * GPS speed sources (`docs/GPS.md`): [`parse_gps_uri`] reads `nmea-serial:/dev/ttyUSB0?baud=4800`,
//!   `nmea-udp:0.0.0.0:10110` or `gpsd:127.0.0.1:2947` into a [`GpsUri`]; [`spawn_gps`] runs the backend it names on a thread sending
//!   [`sflm_control::SensorMessage`]s, until its [`GpsHandle`] is stopped or dropped; a lost device
//!   is retried with backoff. [`NmeaDecoder`] turns NMEA bytes into readings (m/s) and counted
//!   rejections ([`nmea`] parses the sentences, [`GpsLimits`] bounds the acceleration),
//!   [`gpsd::GpsdDecoder`] does the same for gpsd's JSON reports; [`GpsError`].
//!
//! # Colour
//!
//! YUV4MPEG2 carries no colour metadata. Both ways this crate uses ITU-R BT.601 with limited
//! range (Y' 16 ..= 235, Cb and Cr 16 ..= 240), which is what `ffmpeg -f yuv4mpegpipe` writes for
//! an RGB input by default, in 16-bit fixed point. A round trip RGB → Y'CbCr → RGB is within 2
//! levels per channel where the chroma is not subsampled away. Chroma siting (`420jpeg`,
//! `420paldv`, `420mpeg2`, `420`) is ignored: each chroma sample covers its 2 × 2 pixels.
//! Y'CbCr → RGB (Y4M and V4L2 YUYV frames) runs vectorised kernels chosen by
//! [`sflm_core::CpuLevel`] (NEON, AVX2, AVX-512), which give the same bytes as the per-pixel
//! specification that `SFLM_CPU=scalar` or [`Y4mSource::set_cpu`] selects.
//!
//! # Limits
//!
//! Frames are at most [`MAX_SIDE_PX`] on a side and [`MAX_PIXELS`] pixels; header lines at most
//! [`y4m::MAX_LINE`] bytes; only 8-bit Y4M colour spaces are read. After damage, a Y4M stream
//! is searched for its next `FRAME` line for at most [`y4m::RESYNC_FRAMES`] frames' bytes
//! ([`y4m::RESYNC_MIN_BYTES`] at least).
//!
//! # Example
//!
//! ```
//! use sflm_control::FrameSource;
//! use sflm_io::{Colorspace, FrameRate, Y4mSource, Y4mWriter};
//!
//! // Two 4 × 2 frames written as 4:2:0 …
//! let mut out = Y4mWriter::new(Vec::new(), "memory".into(), 4, 2, FrameRate::new(25, 1)?, Colorspace::C420jpeg)?;
//! out.write_frame(&[200; 3 * 4 * 2])?;
//! out.write_frame(&[10; 3 * 4 * 2])?;
//! let bytes = out.finish()?;
//!
//! // … read back as a stream would arrive on the standard input.
//! let mut source = Y4mSource::new(std::io::Cursor::new(bytes), "memory".into())?;
//! assert_eq!(source.dimensions(), (4, 2));
//! assert_eq!(source.fps(), Some(25.0));
//! let mut times = Vec::new();
//! while let Some(frame) = source.next_frame()? {
//!     let grey = [200, 10][frame.index as usize];
//!     assert!(frame.rgb.iter().all(|&v| v == grey));
//!     times.push(frame.t_s);
//! }
//! assert_eq!(times, [0.0, 0.04]);
//! # Ok::<(), sflm_control::SourceError>(())
//! ```
#![deny(missing_docs)]

mod dir;
pub mod encoder;
mod error;
mod gps;
pub mod switch;
pub mod v4l2;
pub mod valves;
pub mod y4m;
mod yuv;

pub use dir::{
    FRAME_SIZE_SAMPLE, ImageDirSource, catch_decoder_panic, decode_frame_bytes, natural_cmp, panic_is_contained,
};
pub use encoder::{EncoderConfig, EncoderError, GpioEncoder, TickCounter};
pub use error::Error;
pub use gps::{
    BAUD_RATES, GPS_SCHEMES, GpsDevice, GpsError, GpsHandle, GpsLimits, GpsUri, NmeaDecoder, UdpSender, gpsd, nmea,
    parse_gps_uri, spawn_gps,
};
pub use valves::{OutputError, OutputUri, open_output, parse_output_uri};
pub use y4m::{Colorspace, FrameRate, Y4mHeader, Y4mSource, Y4mWriter};

/// The longest side of a frame accepted, pixels.
pub const MAX_SIDE_PX: usize = 16384;

/// The most pixels in a frame accepted: 64 Mpx (8192 × 8192), about 400 MB of Y4M 4:4:4 and RGB
/// buffers. The Y4M reader's buffer grows only as a frame's bytes arrive, so a garbage header
/// alone allocates nothing.
pub const MAX_PIXELS: usize = 1 << 26;
