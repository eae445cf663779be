//! [`Y4mSource`]: frames from a YUV4MPEG2 file, pipe or any reader, converted to packed RGB,
//! and how it goes on after damage (the rules are in [the module docs](super#damage)).

use std::fmt;
use std::fs::File;
use std::io::{self, BufRead, Read, Stdin};
use std::path::Path;

use sflm_control::{BadFrame, FrameRef, FrameSource, SourceError};
use sflm_core::{CpuLevel, check_range};

use super::header::{FrameRate, MAGIC, Y4mHeader, lossy};
use super::scan::{self, FrameLine, Input, MARKER_LEN, MAX_LINE, RESYNC_FRAMES, RESYNC_MIN_BYTES, Skip};
use crate::error::Error;
use crate::yuv;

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
/// [the module docs](super#damage)). A frame cut short, lost or followed by garbage is a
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
    /// The colour conversion's kernels.
    cpu: CpuLevel,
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
            cpu: CpuLevel::detect(),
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
        check_range("fps", fps, 0.001, 100_000.0)?;
        self.fps = Some(fps);
        Ok(())
    }

    /// Converts the frames to RGB with the kernels of `cpu` (by default [`CpuLevel::detect`]:
    /// the best this machine has, as `SFLM_CPU` lowers it); [`CpuLevel::Scalar`] runs the
    /// specification. Every level gives the same bytes.
    pub fn set_cpu(&mut self, cpu: CpuLevel) {
        self.cpu = cpu;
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
                    resync_frames: RESYNC_FRAMES,
                    resync_min_bytes: RESYNC_MIN_BYTES,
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
        let planes = yuv::Planes {
            y: luma,
            cb,
            cr,
            width: w,
            height: h,
            chroma: colorspace.chroma(),
        };
        yuv::to_rgb(planes, self.cpu, &mut self.rgb);
        Ok(Some(FrameRef {
            index,
            t_s: index as f64 / fps,
            rgb: &self.rgb,
            width_px: w,
            height_px: h,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
