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
//! * **A frame cut short**, its planes holding the next `FRAME` line: the frame is a [`BadFrame`]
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
//!   written into the pipe) costs no index: it is reported once, as a [`BadFrame`] with no time
//!   (it is no frame, so the valves' clock is not moved) and the index of the frame after it,
//!   saying how many bytes were skipped and "no frame lost". It is reported rather than skipped
//!   in silence so that the log shows a link that damages its stream; it counts towards the
//!   fail-safe like a bad frame, and the good frame after it ends the run. A frame's bytes or
//!   more (a damaged `FRAME` line skips its whole frame) are frames lost, one [`BadFrame`] each
//!   at its time, so the fail-safe sees how long the stream was blind.
//! * The search is bounded ([`Y4mSource::resync_limit`]: [`RESYNC_FRAMES`] frames, at least
//!   [`RESYNC_MIN_BYTES`]). No `FRAME` line within it, or before the end of the stream, is an
//!   [`Error`] naming the offset and the last frame: that stream is not Y4M, or no longer.
//!
//! A stream cut off inside a frame ends with one [`BadFrame`] saying how many of its bytes came.
//!
//! What cannot be told apart: bytes added inside a frame's planes, or lost at their end with the
//! next `FRAME` line, look like garbage after an intact frame. That frame is delivered (with its
//! last bytes wrong, as a flipped bit, which no Y4M reader can see, would leave them), so that
//! garbage between two frames costs no good frame. Planes that end in `F` (`FR`, …) before a
//! `FRAME` line that lost as many bytes read as a short frame before an intact one: the frame
//! lost is then that one rather than the next. Damage of more than half a frame's planes can
//! shift the index of the frames after it by one.

use std::fmt;
use std::fs::File;
use std::io::{self, BufRead, BufWriter, Read, Stdin, Write};
use std::path::Path;

use sflm_control::{BadFrame, FrameRef, FrameSource, SourceError};

use crate::error::{Error, check};
use crate::yuv::{self, Chroma};
use crate::{MAX_PIXELS, MAX_SIDE_PX};

mod scan;

use scan::{FrameLine, Input, MARKER_LEN, Skip};

/// The longest header or `FRAME` line accepted, bytes (without its newline); real ones are
/// under 100.
pub const MAX_LINE: usize = 4096;

/// Frames of a stream searched at most for a `FRAME` line where one should be: more garbage
/// than a few frames is a stream that is not Y4M any more (or not from this writer).
pub const RESYNC_FRAMES: usize = 4;

/// Bytes searched at least for a `FRAME` line where one should be, whatever the frame size:
/// room for a burst of text (a log written into the pipe) between small frames.
pub const RESYNC_MIN_BYTES: usize = 1 << 16;

const MAGIC: &[u8] = b"YUV4MPEG2";

/// The colour spaces read and written: all 8 bits per sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Colorspace {
    /// `C420jpeg`: 4:2:0, chroma centred between luma samples (the default when a header has no
    /// `C` tag, and what ffmpeg writes for `yuv420p`).
    C420jpeg,
    /// `C420paldv`: 4:2:0, PAL-DV chroma siting.
    C420paldv,
    /// `C420mpeg2`: 4:2:0, MPEG-2 chroma siting.
    C420mpeg2,
    /// `C420`: 4:2:0, chroma co-sited with luma.
    C420,
    /// `C422`: chroma halved horizontally.
    C422,
    /// `C444`: full-resolution chroma.
    C444,
    /// `Cmono`: luma only.
    Mono,
}

impl Colorspace {
    /// Every colour space, in the order their tags are listed in errors.
    pub const ALL: [Colorspace; 7] = [
        Colorspace::C420jpeg,
        Colorspace::C420paldv,
        Colorspace::C420mpeg2,
        Colorspace::C420,
        Colorspace::C422,
        Colorspace::C444,
        Colorspace::Mono,
    ];

    /// The header tag's value (after `C`).
    pub fn tag(self) -> &'static str {
        match self {
            Colorspace::C420jpeg => "420jpeg",
            Colorspace::C420paldv => "420paldv",
            Colorspace::C420mpeg2 => "420mpeg2",
            Colorspace::C420 => "420",
            Colorspace::C422 => "422",
            Colorspace::C444 => "444",
            Colorspace::Mono => "mono",
        }
    }

    /// Bytes of one frame's planes (without its `FRAME` line).
    pub fn frame_bytes(self, width_px: usize, height_px: usize) -> usize {
        let (cw, ch) = self.chroma().plane(width_px, height_px);
        width_px * height_px + 2 * cw * ch
    }

    /// The chroma siting is ignored: every 4:2:0 variant is read as one sample per 2 × 2 pixels.
    fn chroma(self) -> Chroma {
        match self {
            Colorspace::C420jpeg | Colorspace::C420paldv | Colorspace::C420mpeg2 | Colorspace::C420 => {
                Chroma::Sub { sx: 1, sy: 1 }
            }
            Colorspace::C422 => Chroma::Sub { sx: 1, sy: 0 },
            Colorspace::C444 => Chroma::Sub { sx: 0, sy: 0 },
            Colorspace::Mono => Chroma::None,
        }
    }
}

/// A frame rate as the header writes it, `num / den` frames per second.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameRate {
    /// Numerator, `>= 1`.
    pub num: u32,
    /// Denominator, `>= 1`.
    pub den: u32,
}

impl FrameRate {
    /// `num / den` frames per second, both `>= 1`.
    pub fn new(num: u32, den: u32) -> Result<Self, Error> {
        check(
            "frame_rate_num",
            f64::from(num),
            1.0,
            f64::from(u32::MAX),
            "1 ..= 4294967295",
        )?;
        check(
            "frame_rate_den",
            f64::from(den),
            1.0,
            f64::from(u32::MAX),
            "1 ..= 4294967295",
        )?;
        Ok(Self { num, den })
    }

    /// The nearest rate of `fps` (`0.001 ..= 100000`) as a ratio: whole numbers over 1, the NTSC
    /// rates over 1001 (`29.97` is `30000:1001`), anything else in thousandths.
    pub fn from_fps(fps: f64) -> Result<Self, Error> {
        check("fps", fps, 0.001, 100_000.0, "0.001 ..= 100000")?;
        let near = |x: f64| (x - x.round()).abs() < 1e-6;
        let (num, den) = if near(fps) {
            (fps.round(), 1.0)
        } else if near(fps * 1.001) {
            ((fps * 1.001).round() * 1000.0, 1001.0)
        } else {
            ((fps * 1000.0).round(), 1000.0)
        };
        let (num, den) = (num as u64, den as u64);
        let g = gcd(num, den);
        Ok(Self {
            num: (num / g) as u32,
            den: (den / g) as u32,
        })
    }

    /// Frames per second.
    pub fn fps(self) -> f64 {
        f64::from(self.num) / f64::from(self.den)
    }
}

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a.max(1)
}

impl fmt::Display for FrameRate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.num, self.den)
    }
}

/// What a stream's header says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Y4mHeader {
    /// Width, pixels (`1 ..= MAX_SIDE_PX`).
    pub width_px: usize,
    /// Height, pixels (`1 ..= MAX_SIDE_PX`).
    pub height_px: usize,
    /// The `F` tag; `None` when absent or written `F0:0` ("unknown").
    pub frame_rate: Option<FrameRate>,
    /// The `C` tag; [`Colorspace::C420jpeg`] when absent, as the format specifies.
    pub colorspace: Colorspace,
}

impl Y4mHeader {
    /// Parses a header line without its newline. `I` (interlacing), `A` (pixel aspect) and `X`
    /// (comments, extensions) are accepted and ignored, as is the chroma siting of 4:2:0.
    pub fn parse(line: &[u8], what: &str) -> Result<Self, Error> {
        let rest = line
            .strip_prefix(MAGIC)
            .filter(|r| r.is_empty() || r[0] == b' ')
            .ok_or_else(|| Error::NotY4m {
                what: what.to_owned(),
                found: lossy(&line[..line.len().min(16)]),
            })?;
        let (mut width_px, mut height_px, mut frame_rate, mut colorspace) = (None, None, None, Colorspace::C420jpeg);
        for field in rest.split(|&b| b == b' ').filter(|f| !f.is_empty()) {
            let (tag, value) = (field[0], &field[1..]);
            let bad = |expected| Error::BadTag {
                what: what.to_owned(),
                tag: char::from(tag),
                value: lossy(value),
                expected,
            };
            match tag {
                b'W' | b'H' => {
                    let n = parse_u32(value)
                        .map(|n| n as usize)
                        .filter(|n| (1..=MAX_SIDE_PX).contains(n))
                        .ok_or_else(|| bad("1 ..= 16384 pixels"))?;
                    *if tag == b'W' { &mut width_px } else { &mut height_px } = Some(n);
                }
                b'F' => {
                    const EXPECTED: &str = "num:den, both 1 ..= 4294967295, or 0:0 for unknown";
                    let mut parts = value.splitn(2, |&b| b == b':');
                    let (num, den) = match (parts.next().and_then(parse_u32), parts.next().and_then(parse_u32)) {
                        (Some(n), Some(d)) => (n, d),
                        _ => return Err(bad(EXPECTED)),
                    };
                    frame_rate = match (num, den) {
                        (0, 0) => None,
                        (0, _) | (_, 0) => return Err(bad(EXPECTED)),
                        (num, den) => Some(FrameRate { num, den }),
                    };
                }
                b'C' => {
                    colorspace = Colorspace::ALL
                        .into_iter()
                        .find(|c| c.tag().as_bytes() == value)
                        .ok_or_else(|| bad("one of 420jpeg, 420paldv, 420mpeg2, 420, 422, 444, mono"))?;
                }
                b'I' | b'A' | b'X' => {}
                _ => {
                    return Err(Error::UnknownTag {
                        what: what.to_owned(),
                        field: lossy(field),
                    });
                }
            }
        }
        let missing = |tag| Error::MissingTag {
            what: what.to_owned(),
            tag,
        };
        let width_px = width_px.ok_or_else(|| missing('W'))?;
        let height_px = height_px.ok_or_else(|| missing('H'))?;
        if width_px * height_px > MAX_PIXELS {
            return Err(Error::TooLarge {
                what: what.to_owned(),
                width_px,
                height_px,
                max_pixels: MAX_PIXELS,
            });
        }
        Ok(Self {
            width_px,
            height_px,
            frame_rate,
            colorspace,
        })
    }

    /// Bytes of one frame's planes.
    pub fn frame_bytes(&self) -> usize {
        self.colorspace.frame_bytes(self.width_px, self.height_px)
    }
}

/// Digits only (no sign, no spaces), at most `u32::MAX`.
fn parse_u32(s: &[u8]) -> Option<u32> {
    if s.is_empty() || !s.iter().all(u8::is_ascii_digit) {
        return None;
    }
    std::str::from_utf8(s).ok()?.parse().ok()
}

fn lossy(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// How reading a line ended.
enum Line {
    /// A newline was found (not kept in the buffer).
    Complete,
    /// The stream ended first; the buffer holds what arrived.
    Eof,
    /// No newline within `max` bytes; the buffer holds `max + 1` bytes.
    TooLong,
}

/// Reads up to a newline, keeping at most `max + 1` bytes, so garbage cannot grow the buffer.
fn read_line(r: &mut impl BufRead, buf: &mut Vec<u8>, max: usize) -> io::Result<Line> {
    buf.clear();
    loop {
        let avail = match r.fill_buf() {
            Ok(b) => b,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if avail.is_empty() {
            return Ok(Line::Eof);
        }
        let window = &avail[..avail.len().min(max + 1 - buf.len())];
        if let Some(i) = window.iter().position(|&b| b == b'\n') {
            buf.extend_from_slice(&window[..i]);
            r.consume(i + 1);
            return Ok(Line::Complete);
        }
        let n = window.len();
        buf.extend_from_slice(window);
        r.consume(n);
        if buf.len() > max {
            return Ok(Line::TooLong);
        }
    }
}

/// Frames from a YUV4MPEG2 stream, converted to packed RGB (BT.601 limited range, see the
/// [crate docs](crate#colour)).
///
/// Frame `k` is at `t_s = k / fps`, `fps` from [`Y4mSource::set_fps`] or else the header; `k`
/// counts the frames the stream held, delivered or not, also across damage (see
/// [the module docs](self#damage)). A frame cut short, lost or followed by garbage is a
/// [`BadFrame`] and the stream goes on at the next `FRAME` line; a stream cut off inside a frame
/// ends with one [`BadFrame`] saying how many of its bytes arrived, then `Ok(None)`. No `FRAME`
/// line within [`Y4mSource::resync_limit`] bytes of where one should be, or before the end of
/// the stream, or an I/O error, is an [`Error`] that ends the stream (later calls return
/// `Ok(None)`).
pub struct Y4mSource<R: Read> {
    input: Input<R>,
    what: String,
    header: Y4mHeader,
    fps: Option<f64>,
    /// The planes of the frame being read: `yuv[..got]`; the length beyond is initialised room.
    yuv: Vec<u8>,
    rgb: Vec<u8>,
    /// The index the next `FRAME` line gets.
    index: u64,
    /// Bytes consumed from the start of the stream: the offset of the next byte looked at.
    offset: u64,
    /// Where the last `FRAME` line read began and the index it got (before the first: where the
    /// first is due, and 0): the bytes skipped by a resynchronisation are counted in frames
    /// from there.
    anchor: (u64, u64),
    /// Bytes of the last `FRAME` line read, its newline included.
    line_len: usize,
    /// The last frame delivered or reported bad, named by the errors.
    last: Option<u64>,
    /// Frames lost in a resynchronisation and not reported yet.
    lost: Option<Lost>,
    done: bool,
}

/// Frames `next .. end` lost in the damage at byte `at`, the first of which was `first`.
#[derive(Debug, Clone, Copy)]
struct Lost {
    next: u64,
    end: u64,
    first: u64,
    at: u64,
}

impl<R: Read> fmt::Debug for Y4mSource<R> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Y4mSource")
            .field("what", &self.what)
            .field("header", &self.header)
            .field("fps", &self.fps)
            .field("index", &self.index)
            .field("offset", &self.offset)
            .field("last", &self.last)
            .field("done", &self.done)
            .finish_non_exhaustive()
    }
}

impl Y4mSource<File> {
    /// Opens a `.y4m` file and reads its header.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, Error> {
        let path = path.as_ref();
        let what = path.display().to_string();
        let file = File::open(path).map_err(|source| Error::Io {
            what: what.clone(),
            source,
        })?;
        Self::new(file, what)
    }
}

impl Y4mSource<Stdin> {
    /// Reads the standard input (`ffmpeg … -f yuv4mpegpipe - | sflm run --y4m -`); blocks until
    /// its header has arrived.
    pub fn stdin() -> Result<Self, Error> {
        Self::new(io::stdin(), "standard input".to_owned())
    }
}

impl<R: Read> Y4mSource<R> {
    /// Reads the header from `reader` (buffered here); `what` names the stream in errors.
    pub fn new(reader: R, what: String) -> Result<Self, Error> {
        let mut input = Input::new(reader);
        let mut line = Vec::new();
        let io_err = |source| Error::Io {
            what: what.clone(),
            source,
        };
        let end = read_line(&mut input, &mut line, MAX_LINE).map_err(io_err)?;
        // A wrong signature is the more useful error whatever else is wrong.
        let seen = line.len().min(MAGIC.len());
        if line[..seen] != MAGIC[..seen] || (line.len() > MAGIC.len() && line[MAGIC.len()] != b' ') {
            return Err(Error::NotY4m {
                what,
                found: lossy(&line[..line.len().min(16)]),
            });
        }
        match end {
            Line::Complete => {}
            Line::Eof => return Err(Error::HeaderCutOff { what, got: line.len() }),
            Line::TooLong => {
                return Err(Error::HeaderTooLong {
                    what,
                    offset: 0,
                    max: MAX_LINE,
                });
            }
        }
        let header = Y4mHeader::parse(&line, &what)?;
        let offset = line.len() as u64 + 1;
        Ok(Self {
            input,
            offset,
            what,
            header,
            fps: None,
            yuv: Vec::new(),
            rgb: Vec::new(),
            index: 0,
            anchor: (offset, 0),
            line_len: MARKER_LEN,
            last: None,
            lost: None,
            done: false,
        })
    }

    /// The header.
    pub fn header(&self) -> &Y4mHeader {
        &self.header
    }

    /// Width and height, pixels.
    pub fn dimensions(&self) -> (usize, usize) {
        (self.header.width_px, self.header.height_px)
    }

    /// Frames per second: the one given to [`Y4mSource::set_fps`], else the header's, else
    /// `None` (then [`FrameSource::next_frame`] refuses to start).
    pub fn fps(&self) -> Option<f64> {
        self.fps.or(self.header.frame_rate.map(FrameRate::fps))
    }

    /// Overrides the header's frame rate (`0.001 ..= 100000` fps).
    pub fn set_fps(&mut self, fps: f64) -> Result<(), Error> {
        check("fps", fps, 0.001, 100_000.0, "0.001 ..= 100000")?;
        self.fps = Some(fps);
        Ok(())
    }

    /// The stream's name in errors.
    pub fn what(&self) -> &str {
        &self.what
    }

    /// Bytes consumed from the start of the stream: the offset of the next byte the reader
    /// looks at (bytes it read ahead are not counted).
    pub fn offset(&self) -> u64 {
        self.offset
    }

    /// The most bytes searched for a `FRAME` line where one should be before the stream is
    /// refused: [`RESYNC_FRAMES`] frames of this stream, at least [`RESYNC_MIN_BYTES`].
    pub fn resync_limit(&self) -> u64 {
        let frame = (MARKER_LEN + self.header.frame_bytes()) as u64;
        (RESYNC_FRAMES as u64 * frame).max(RESYNC_MIN_BYTES as u64)
    }

    fn consume(&mut self, n: usize) {
        self.input.consume(n);
        self.offset += n as u64;
    }

    /// Reads the next frame's planes into `self.yuv`: `Ok(Some(index))` for a frame to deliver,
    /// `Ok(None)` at a clean end, a [`BadFrame`] for a frame skipped (the stream goes on unless
    /// it ended), any other error to stop.
    fn read_frame(&mut self, fps: f64) -> Result<Option<u64>, SourceError> {
        let start = self.offset;
        let line_len = match self.input.frame_line().map_err(|e| io_error(&self.what, e))? {
            FrameLine::Line(n) => n,
            FrameLine::End => {
                self.done = true;
                return Ok(None);
            }
            FrameLine::CutOff(got) => {
                self.done = true;
                return Err(Box::new(BadFrame {
                    index: self.index,
                    t_s: Some(self.index as f64 / fps),
                    reason: format!(
                        "{}: stream cut off at byte {} in frame {}: {got} of its at least {} bytes arrived, in its FRAME line",
                        self.what,
                        start + got as u64,
                        self.index,
                        MARKER_LEN + self.header.frame_bytes(),
                    ),
                }));
            }
            FrameLine::Not => return Err(self.resync(fps)),
        };
        self.consume(line_len);
        let k = self.index;
        self.index += 1;
        self.anchor = (start, k);
        self.line_len = line_len;
        self.last = Some(k);
        let t_s = Some(k as f64 / fps);
        let planes_at = self.offset;

        let len = self.header.frame_bytes();
        let got = self.read_planes(len)?;
        if got < len {
            // The stream ended inside the planes: cut off, unless they hold the next frame's
            // FRAME line (this frame is short), which is then read again as that frame.
            if let Some(p) = scan::find_marker(&self.yuv[..got]) {
                let found_at = planes_at + p as u64;
                self.take_back(p, got);
                return Err(Box::new(BadFrame {
                    index: k,
                    t_s,
                    reason: format!(
                        "{}: frame {k} corrupt (the stream ended at byte {} before its planes did, with a FRAME marker at byte {found_at} inside them: the frame is short; resynchronised there)",
                        self.what,
                        planes_at + got as u64,
                    ),
                }));
            }
            self.done = true;
            return Err(Box::new(BadFrame {
                index: k,
                t_s,
                reason: format!(
                    "{}: stream cut off at byte {} in frame {k}: {got} of its {len} bytes arrived",
                    self.what, self.offset
                ),
            }));
        }
        // A short frame's planes hold the next FRAME line. Only planes that may (a marker or its
        // beginning at their end) are looked past, and only a frame whose next FRAME line is
        // not where it should be is taken to be short: a real image can hold these bytes.
        if scan::may_hold_marker(&self.yuv[..len]) {
            let next = self.input.frame_line().map_err(|e| io_error(&self.what, e))?;
            if next == FrameLine::Not {
                let after = self.input.fill(DESCRIBED).map_err(|e| io_error(&self.what, e))?;
                if let Some(p) = scan::find_marker_across(&self.yuv[..len], after) {
                    let (expected_at, found_at) = (self.offset, planes_at + p as u64);
                    let found = describe(after);
                    self.take_back(p, len);
                    return Err(Box::new(BadFrame {
                        index: k,
                        t_s,
                        reason: format!(
                            "{}: frame {k} corrupt (no FRAME marker at byte {expected_at} after its planes, found {found:?}; resynchronised {} bytes earlier, at the FRAME marker at byte {found_at} inside them: the frame is short)",
                            self.what,
                            expected_at - found_at,
                        ),
                    }));
                }
            }
        }
        Ok(Some(k))
    }

    /// Reads up to `len` bytes of planes into `self.yuv[..]`, growing it only as bytes arrive (a
    /// garbage header cannot allocate a huge frame it never sends); the count read.
    fn read_planes(&mut self, len: usize) -> Result<usize, SourceError> {
        let mut got = 0;
        while got < len {
            if got == self.yuv.len() {
                // Doubling: a frame's bytes are zeroed about once, whatever the reads' sizes.
                let grow = (len - got).min(self.yuv.len().max(scan::CHUNK));
                self.yuv.resize(got + grow, 0);
            }
            let room = self.yuv.len().min(len);
            let n = self
                .input
                .read_some(&mut self.yuv[got..room])
                .map_err(|e| io_error(&self.what, e))?;
            if n == 0 {
                break;
            }
            got += n;
        }
        self.offset += got as u64;
        Ok(got)
    }

    /// Puts `yuv[from..to]` back into the input: the next frame starts there.
    fn take_back(&mut self, from: usize, to: usize) {
        self.input.unread(&self.yuv[from..to]);
        self.offset -= (to - from) as u64;
    }

    /// Where a `FRAME` line should be there is none: skips to the next one and says what was
    /// lost, or ends the stream with an error if there is none within the limit.
    fn resync(&mut self, fps: f64) -> SourceError {
        let at = self.offset;
        // What a look-ahead would show is whatever had arrived: read what is described.
        let found = match self.input.fill(DESCRIBED) {
            Ok(b) => describe(b),
            Err(e) => {
                self.done = true;
                return io_error(&self.what, e);
            }
        };
        let limit = self.resync_limit();
        let skip = match self.input.skip_to_frame_line(limit) {
            Ok(skip) => skip,
            Err(e) => {
                self.done = true;
                return io_error(&self.what, e);
            }
        };
        let (skipped, line_len) = match skip {
            Skip::Found(n, line_len) => (n, line_len),
            Skip::End(to_end) => {
                self.done = true;
                return Box::new(Error::BadFrameMarker {
                    what: self.what.clone(),
                    offset: at,
                    after: self.last,
                    found,
                    to_end,
                });
            }
            Skip::Limit => {
                self.done = true;
                return Box::new(Error::NoFrameMarker {
                    what: self.what.clone(),
                    offset: at,
                    after: self.last,
                    found,
                    limit,
                });
            }
        };
        self.offset += skipped;
        let resumed_at = self.offset;
        // The frames the bytes since the last FRAME line stand for, to the nearest: less than
        // half a frame of garbage costs no index, a damaged FRAME line skips its frame's bytes.
        // A frame's length is the planes' and the line's found (before any was read, the only
        // one known).
        let line_len = line_len.unwrap_or(self.line_len);
        let frame = (line_len + self.header.frame_bytes()) as u64;
        let (anchor_at, anchor_index) = self.anchor;
        let slots = (resumed_at - anchor_at + frame / 2) / frame;
        let next = self.index.max(anchor_index + slots);
        let how = format!(
            "no FRAME marker at byte {at}, found {found:?}; resynchronised {skipped} bytes later, at the FRAME marker at byte {resumed_at}"
        );
        if next == self.index {
            return Box::new(BadFrame {
                index: next,
                t_s: None,
                reason: format!(
                    "{}: {skipped} bytes of garbage skipped before frame {next}, no frame lost ({how})",
                    self.what
                ),
            });
        }
        let first = self.index;
        self.index = next;
        self.last = Some(first);
        self.lost = Some(Lost {
            next: first + 1,
            end: next,
            first,
            at,
        });
        let frames = if next - first == 1 {
            format!("frame {first}")
        } else {
            format!("frames {first} ..= {}", next - 1)
        };
        Box::new(BadFrame {
            index: first,
            t_s: Some(first as f64 / fps),
            reason: format!(
                "{}: frame {first} lost ({how}, a frame's bytes or more: {frames} lost, the next is frame {next})",
                self.what
            ),
        })
    }

    /// The next frame lost in a resynchronisation, if one is still to be reported.
    fn next_lost(&mut self, fps: f64) -> Option<SourceError> {
        let lost = self.lost.as_mut()?;
        if lost.next >= lost.end {
            self.lost = None;
            return None;
        }
        let index = lost.next;
        lost.next += 1;
        let reason = format!(
            "{}: frame {index} lost in the damage at byte {} (see frame {})",
            self.what, lost.at, lost.first
        );
        self.last = Some(index);
        Some(Box::new(BadFrame {
            index,
            t_s: Some(index as f64 / fps),
            reason,
        }))
    }
}

fn io_error(what: &str, source: io::Error) -> SourceError {
    Box::new(Error::Io {
        what: what.to_owned(),
        source,
    })
}

/// Bytes of what was found where a `FRAME` line should be shown in reasons and errors.
const DESCRIBED: usize = 16;

/// The first bytes of `b`, to the first newline, at most [`DESCRIBED`], as text.
fn describe(b: &[u8]) -> String {
    let b = &b[..b.len().min(DESCRIBED)];
    let end = b.iter().position(|&c| c == b'\n').unwrap_or(b.len());
    lossy(&b[..end])
}

impl<R: Read> FrameSource for Y4mSource<R> {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        if self.done {
            return Ok(None);
        }
        let Some(fps) = self.fps() else {
            return Err(Box::new(Error::NoFrameRate {
                what: self.what.clone(),
            }));
        };
        if let Some(bad) = self.next_lost(fps) {
            return Err(bad);
        }
        let index = match self.read_frame(fps) {
            Ok(Some(index)) => index,
            Ok(None) => return Ok(None),
            Err(e) => {
                if !e.is::<BadFrame>() {
                    // The stream's framing is lost: nothing after it is read.
                    self.done = true;
                }
                return Err(e);
            }
        };
        let Y4mHeader {
            width_px: w,
            height_px: h,
            colorspace,
            ..
        } = self.header;
        let (cw, ch) = colorspace.chroma().plane(w, h);
        let (luma, chroma) = self.yuv[..self.header.frame_bytes()].split_at(w * h);
        let (cb, cr) = chroma.split_at(cw * ch);
        self.rgb.resize(3 * w * h, 0);
        yuv::to_rgb(luma, cb, cr, w, h, colorspace.chroma(), &mut self.rgb);
        Ok(Some(FrameRef {
            index,
            t_s: index as f64 / fps,
            rgb: &self.rgb,
            width_px: w,
            height_px: h,
        }))
    }
}

/// Writes packed RGB frames as a YUV4MPEG2 stream (BT.601 limited range), e.g. the overlay of
/// `sflm run --overlay out.y4m`. Subsampled chroma is the mean of the pixels a sample covers.
///
/// [`Colorspace::C444`] keeps a mask's pixel-sharp edges in colour; [`Colorspace::C420jpeg`] is
/// half the size and what every player reads.
pub struct Y4mWriter<W: Write> {
    out: W,
    what: String,
    width_px: usize,
    height_px: usize,
    colorspace: Colorspace,
    y: Vec<u8>,
    cb: Vec<u8>,
    cr: Vec<u8>,
    frames: u64,
}

impl<W: Write> fmt::Debug for Y4mWriter<W> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Y4mWriter")
            .field("what", &self.what)
            .field("width_px", &self.width_px)
            .field("height_px", &self.height_px)
            .field("colorspace", &self.colorspace)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl Y4mWriter<BufWriter<File>> {
    /// Creates (or truncates) the file `path` and writes the header.
    pub fn create(
        path: impl AsRef<Path>,
        width_px: usize,
        height_px: usize,
        rate: FrameRate,
        colorspace: Colorspace,
    ) -> Result<Self, Error> {
        let path = path.as_ref();
        let what = path.display().to_string();
        let file = File::create(path).map_err(|source| Error::Io {
            what: what.clone(),
            source,
        })?;
        Self::new(BufWriter::new(file), what, width_px, height_px, rate, colorspace)
    }
}

impl<W: Write> Y4mWriter<W> {
    /// Writes the header of a `width_px × height_px` stream (each `1 ..= MAX_SIDE_PX`, at most
    /// [`MAX_PIXELS`] pixels, as the reader accepts) to `out`; `what` names it in errors.
    pub fn new(
        mut out: W,
        what: String,
        width_px: usize,
        height_px: usize,
        rate: FrameRate,
        colorspace: Colorspace,
    ) -> Result<Self, Error> {
        let side = |name, v: usize| check(name, v as f64, 1.0, MAX_SIDE_PX as f64, "1 ..= 16384");
        side("width_px", width_px)?;
        side("height_px", height_px)?;
        if width_px * height_px > MAX_PIXELS {
            return Err(Error::TooLarge {
                what,
                width_px,
                height_px,
                max_pixels: MAX_PIXELS,
            });
        }
        let rate = FrameRate::new(rate.num, rate.den)?;
        writeln!(
            out,
            "YUV4MPEG2 W{width_px} H{height_px} F{rate} Ip A1:1 C{}",
            colorspace.tag()
        )
        .map_err(|source| Error::Io {
            what: what.clone(),
            source,
        })?;
        Ok(Self {
            out,
            what,
            width_px,
            height_px,
            colorspace,
            y: Vec::new(),
            cb: Vec::new(),
            cr: Vec::new(),
            frames: 0,
        })
    }

    /// Writes one frame: packed RGB, at least `3 × width_px × height_px` bytes (the first ones
    /// are used, as in a [`FrameRef`]).
    pub fn write_frame(&mut self, rgb: &[u8]) -> Result<(), Error> {
        let (w, h) = (self.width_px, self.height_px);
        let need = 3 * w * h;
        if rgb.len() < need {
            return Err(Error::ShortFrame {
                what: self.what.clone(),
                got: rgb.len(),
                expected: need,
                width_px: w,
                height_px: h,
            });
        }
        let chroma = self.colorspace.chroma();
        yuv::from_rgb(&rgb[..need], w, h, chroma, &mut self.y, &mut self.cb, &mut self.cr);
        let mut write = || -> io::Result<()> {
            self.out.write_all(b"FRAME\n")?;
            self.out.write_all(&self.y)?;
            self.out.write_all(&self.cb)?;
            self.out.write_all(&self.cr)
        };
        write().map_err(|source| Error::Io {
            what: self.what.clone(),
            source,
        })?;
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Flushes and hands back the writer.
    pub fn finish(mut self) -> Result<W, Error> {
        self.out.flush().map_err(|source| Error::Io {
            what: self.what.clone(),
            source,
        })?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_rates_round_to_their_usual_ratios() {
        let r = |fps| FrameRate::from_fps(fps).unwrap();
        assert_eq!(r(25.0), FrameRate { num: 25, den: 1 });
        assert_eq!(r(30000.0 / 1001.0), FrameRate { num: 30000, den: 1001 });
        assert_eq!(r(12.5), FrameRate { num: 25, den: 2 });
        assert_eq!(r(0.1), FrameRate { num: 1, den: 10 });
        assert!(FrameRate::from_fps(0.0).is_err());
        assert!(FrameRate::from_fps(f64::NAN).is_err());
        assert!(FrameRate::new(0, 1).is_err());
    }

    #[test]
    fn frame_bytes_round_odd_sizes_up() {
        assert_eq!(Colorspace::C420jpeg.frame_bytes(5, 3), 15 + 2 * 3 * 2);
        assert_eq!(Colorspace::C422.frame_bytes(5, 3), 15 + 2 * 3 * 3);
        assert_eq!(Colorspace::C444.frame_bytes(5, 3), 45);
        assert_eq!(Colorspace::Mono.frame_bytes(5, 3), 15);
    }

    #[test]
    fn long_lines_are_cut_at_the_limit() {
        let data = [b'x'; 100];
        let mut buf = Vec::new();
        let mut r = io::BufReader::with_capacity(7, &data[..]);
        assert!(matches!(read_line(&mut r, &mut buf, 10), Ok(Line::TooLong)));
        assert_eq!(buf.len(), 11);
        let mut r = io::BufReader::with_capacity(3, &b"abc\ndef"[..]);
        assert!(matches!(read_line(&mut r, &mut buf, 10), Ok(Line::Complete)));
        assert_eq!(buf, b"abc");
        assert!(matches!(read_line(&mut r, &mut buf, 10), Ok(Line::Eof)));
        assert_eq!(buf, b"def");
    }
}
