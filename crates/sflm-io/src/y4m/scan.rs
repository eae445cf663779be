//! The Y4M reader's input: a buffer over the stream that can look ahead without consuming, take
//! bytes back, and search for the next `FRAME` line (the resynchronisation of
//! [`super::Y4mSource`]), and the bounds of lines and of that search ([`MAX_LINE`],
//! [`RESYNC_FRAMES`], [`RESYNC_MIN_BYTES`]). It depends on nothing else of the crate.
//!
//! `std::io::BufReader` can do neither of the first two: its look-ahead is whatever one read
//! returned, and what it has handed out is gone. A short frame's planes hold the start of the
//! next frame, which must be read again as that frame.

use std::io::{self, BufRead, Read};

use memchr::memmem;

/// The longest header or `FRAME` line accepted, bytes (without its newline); real ones are
/// under 100.
pub const MAX_LINE: usize = 4096;

/// Frames of a stream searched at most for a `FRAME` line where one should be: more garbage
/// than a few frames is a stream that is not Y4M any more (or not from this writer).
pub const RESYNC_FRAMES: usize = 4;

/// Bytes searched at least for a `FRAME` line where one should be, whatever the frame size:
/// room for a burst of text (a log written into the pipe) between small frames.
pub const RESYNC_MIN_BYTES: usize = 1 << 16;

/// Bytes asked of the stream per read, and the buffer's size to begin with.
pub(super) const CHUNK: usize = 1 << 16;

const MAGIC: &[u8] = b"FRAME";

/// Bytes that tell a `FRAME` line from anything else: `FRAME` and a space or a newline.
pub(super) const MARKER_LEN: usize = 6;

/// Whether `b` begins with a `FRAME` marker: `FRAME`, then a space (parameters follow) or a
/// newline. `FRAMEX` or `FRAME\r` are not one.
pub(super) fn is_marker(b: &[u8]) -> bool {
    b.len() >= MARKER_LEN && &b[..MAGIC.len()] == MAGIC && matches!(b[MAGIC.len()], b' ' | b'\n')
}

/// Where the first `FRAME` marker within `b` begins.
pub(super) fn find_marker(b: &[u8]) -> Option<usize> {
    memmem::find_iter(b, MAGIC).find(|&p| is_marker(&b[p..]))
}

/// Whether `planes` hold a `FRAME` marker or end with the beginning of one (`F`, `FR`, …,
/// `FRAME`): only then can they be a short frame's, holding the start of the next frame.
pub(super) fn may_hold_marker(planes: &[u8]) -> bool {
    let tail = (1..MARKER_LEN)
        .filter(|&n| n <= planes.len())
        .any(|n| planes[planes.len() - n..] == MAGIC[..n]);
    tail || find_marker(planes).is_some()
}

/// Where the first marker begins in `a` followed by `b`, if it begins in `a`.
pub(super) fn find_marker_across(a: &[u8], b: &[u8]) -> Option<usize> {
    if let Some(p) = find_marker(a) {
        return Some(p);
    }
    let mut joined = [0u8; MARKER_LEN];
    (a.len().saturating_sub(MARKER_LEN - 1)..a.len()).find(|&p| {
        let (head, need) = (&a[p..], MARKER_LEN - (a.len() - p));
        if b.len() < need {
            return false;
        }
        joined[..head.len()].copy_from_slice(head);
        joined[head.len()..].copy_from_slice(&b[..need]);
        is_marker(&joined)
    })
}

/// What the bytes at the reader's position are, looked at without consuming them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum FrameLine {
    /// A `FRAME` line of this many bytes, its newline included.
    Line(usize),
    /// The stream ends here.
    End,
    /// The stream ends within what can be the beginning of a `FRAME` line, after this many
    /// bytes.
    CutOff(usize),
    /// Not a `FRAME` line: not `FRAME` then a space or a newline, or parameters with a control
    /// character in them (no writer puts one there; binary planes soon do) or with a `FRAME`
    /// marker in them (two lines run together), or a line longer than [`MAX_LINE`].
    Not,
}

/// A buffer over `R` with look-ahead and take-back: the bytes not consumed are
/// `buf[start..end]`; the rest of `buf` is initialised room, kept from read to read.
pub(super) struct Input<R> {
    inner: R,
    buf: Vec<u8>,
    start: usize,
    end: usize,
}

impl<R: Read> Input<R> {
    pub(super) fn new(inner: R) -> Self {
        Self {
            inner,
            buf: vec![0; CHUNK],
            start: 0,
            end: 0,
        }
    }

    /// The bytes buffered and not consumed (no read).
    pub(super) fn available(&self) -> &[u8] {
        &self.buf[self.start..self.end]
    }

    /// The bytes not consumed, at least `n` of them unless the stream ends first. Reads only
    /// while fewer than `n` have arrived, so on a pipe it waits for no more than that.
    pub(super) fn fill(&mut self, n: usize) -> io::Result<&[u8]> {
        while self.end - self.start < n {
            if self.end == self.buf.len() || self.buf.len() - self.start < n {
                self.make_room(n);
            }
            let got = read_retrying(&mut self.inner, &mut self.buf[self.end..])?;
            if got == 0 {
                break;
            }
            self.end += got;
        }
        Ok(self.available())
    }

    /// Moves the bytes not consumed to the front, and grows the buffer if it cannot then hold
    /// `n` bytes and a read more.
    fn make_room(&mut self, n: usize) {
        self.buf.copy_within(self.start..self.end, 0);
        self.end -= self.start;
        self.start = 0;
        let need = n.max(self.end + 1).max(CHUNK);
        if self.buf.len() < need {
            self.buf.resize(need.max(2 * self.buf.len()), 0);
        }
    }

    /// Drops `n` bytes of those [`Input::fill`] or [`Input::available`] gave.
    pub(super) fn consume(&mut self, n: usize) {
        debug_assert!(n <= self.end - self.start, "consumed more than was buffered");
        self.start = (self.start + n).min(self.end);
        if self.start == self.end {
            (self.start, self.end) = (0, 0);
        }
    }

    /// Puts `bytes` back before the bytes not consumed: the next ones read.
    pub(super) fn unread(&mut self, bytes: &[u8]) {
        let n = bytes.len();
        if self.start < n {
            let kept = self.end - self.start;
            if self.buf.len() < n + kept {
                self.buf.resize(n + kept, 0);
            }
            self.buf.copy_within(self.start..self.end, n);
            self.start = n;
            self.end = n + kept;
        }
        self.start -= n;
        self.buf[self.start..self.start + n].copy_from_slice(bytes);
    }

    /// Reads into `dst` what is buffered, or else what one read of the stream gives; `Ok(0)` at
    /// its end. Large reads with nothing buffered go straight into `dst`, as `BufReader` does.
    pub(super) fn read_some(&mut self, dst: &mut [u8]) -> io::Result<usize> {
        if self.start == self.end {
            if dst.len() >= CHUNK {
                return read_retrying(&mut self.inner, dst);
            }
            self.fill(1)?;
        }
        let n = dst.len().min(self.end - self.start);
        dst[..n].copy_from_slice(&self.buf[self.start..self.start + n]);
        self.consume(n);
        Ok(n)
    }

    /// What the bytes at the position are ([`FrameLine`]), reading no further than the end of a
    /// `FRAME` line (or [`MAX_LINE`] bytes of one).
    pub(super) fn frame_line(&mut self) -> io::Result<FrameLine> {
        let head = self.fill(MARKER_LEN)?;
        if head.len() < MARKER_LEN {
            // The stream ended: within a FRAME line if what came is how one begins.
            return Ok(match head.len() {
                0 => FrameLine::End,
                n if head == &MAGIC[..n.min(MAGIC.len())] => FrameLine::CutOff(n),
                _ => FrameLine::Not,
            });
        }
        if !is_marker(head) {
            return Ok(FrameLine::Not);
        }
        if head[MAGIC.len()] == b'\n' {
            return Ok(FrameLine::Line(MARKER_LEN));
        }
        // Parameters: up to the newline, each byte looked at once, more read only as needed.
        let mut seen = MARKER_LEN;
        loop {
            let avail = self.fill(seen + 1)?;
            if avail.len() <= seen {
                return Ok(FrameLine::CutOff(avail.len()));
            }
            for (at, &b) in avail.iter().enumerate().skip(seen) {
                if b == b'\n' {
                    // A FRAME line inside: this one lost its newline (and its planes) and ran
                    // into the next frame's.
                    if find_marker(&avail[1..=at]).is_some() {
                        return Ok(FrameLine::Not);
                    }
                    return Ok(FrameLine::Line(at + 1));
                }
                if at >= MAX_LINE || b < 0x20 || b == 0x7f {
                    return Ok(FrameLine::Not);
                }
            }
            seen = avail.len();
        }
    }

    /// Consumes bytes up to the next `FRAME` line after the first byte (whose line was refused),
    /// searching at most `limit` bytes.
    pub(super) fn skip_to_frame_line(&mut self, limit: u64) -> io::Result<Skip> {
        if self.fill(1)?.is_empty() {
            return Ok(Skip::End(0));
        }
        self.consume(1);
        let mut skipped: u64 = 1;
        loop {
            let avail = self.fill(MARKER_LEN)?;
            let len = avail.len();
            if let Some(p) = find_marker(avail) {
                self.consume(p);
                skipped += p as u64;
                match self.frame_line()? {
                    FrameLine::Line(n) => return Ok(Skip::Found(skipped, Some(n))),
                    FrameLine::CutOff(_) => return Ok(Skip::Found(skipped, None)),
                    // A marker whose line is refused: search on after its first byte.
                    FrameLine::Not | FrameLine::End => {
                        self.consume(1);
                        skipped += 1;
                    }
                }
            } else if len < MARKER_LEN {
                self.consume(len);
                return Ok(Skip::End(skipped + len as u64));
            } else {
                // The last bytes may begin a marker that the next read completes.
                let n = len - (MARKER_LEN - 1);
                self.consume(n);
                skipped += n as u64;
            }
            if skipped > limit {
                return Ok(Skip::Limit);
            }
        }
    }
}

/// How [`Input::skip_to_frame_line`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Skip {
    /// At a `FRAME` line of the given length (`None`: the beginning of one cut off by the end
    /// of the stream), after skipping this many bytes.
    Found(u64, Option<usize>),
    /// At the end of the stream, after skipping this many bytes.
    End(u64),
    /// No `FRAME` line within the limit.
    Limit,
}

fn read_retrying(r: &mut impl Read, dst: &mut [u8]) -> io::Result<usize> {
    loop {
        match r.read(dst) {
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            other => return other,
        }
    }
}

impl<R: Read> Read for Input<R> {
    fn read(&mut self, dst: &mut [u8]) -> io::Result<usize> {
        self.read_some(dst)
    }
}

impl<R: Read> BufRead for Input<R> {
    fn fill_buf(&mut self) -> io::Result<&[u8]> {
        self.fill(1)
    }

    fn consume(&mut self, n: usize) {
        Input::consume(self, n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markers_are_frame_then_a_space_or_a_newline() {
        assert!(is_marker(b"FRAME\n") && is_marker(b"FRAME Ixyz\n"));
        assert!(!is_marker(b"FRAMEX") && !is_marker(b"FRAME\r\n") && !is_marker(b"FRAME"));
        assert_eq!(find_marker(b"xxFRAMEFRAME\nyy"), Some(7));
        assert_eq!(find_marker(b"FRAM FRAME"), None);
        assert!(may_hold_marker(b"abcF") && may_hold_marker(b"abFRAME") && may_hold_marker(b"FR"));
        assert!(!may_hold_marker(b"abcFRAMEX") && !may_hold_marker(b"") && !may_hold_marker(b"RAME\n"));
        assert_eq!(find_marker_across(b"abcFRA", b"ME\nxx"), Some(3));
        assert_eq!(find_marker_across(b"abcFRA", b"ME"), None);
        assert_eq!(find_marker_across(b"FRAME", b" "), Some(0));
        assert_eq!(find_marker_across(b"F", b"RAMEX"), None);
    }

    #[test]
    fn bytes_taken_back_are_read_again_first() {
        let mut input = Input::new(&b"0123456789"[..]);
        let mut got = [0; 4];
        assert_eq!(input.read_some(&mut got).unwrap(), 4);
        assert_eq!(&got, b"0123");
        input.unread(b"ab");
        input.unread(b"XYZ");
        assert_eq!(input.fill(20).unwrap(), b"XYZab456789");
        input.consume(11);
        assert_eq!(input.fill(1).unwrap(), b"");
        input.unread(&[7; 100_000]);
        assert_eq!(input.fill(1).unwrap().len(), 100_000);
    }

    #[test]
    fn frame_lines_are_recognised_without_consuming_them() {
        let line = |b: &[u8]| Input::new(b).frame_line().unwrap();
        assert_eq!(line(b"FRAME\nxx"), FrameLine::Line(6));
        assert_eq!(line(b"FRAME Ixyz XA=\xc3\xa9\nxx"), FrameLine::Line(17));
        assert_eq!(line(b""), FrameLine::End);
        assert_eq!(line(b"FRA"), FrameLine::CutOff(3));
        assert_eq!(line(b"FRAME"), FrameLine::CutOff(5));
        assert_eq!(line(b"FRAME Ix"), FrameLine::CutOff(8));
        assert_eq!(line(b"FRX"), FrameLine::Not);
        assert_eq!(line(b"FRAME I\x01\n"), FrameLine::Not);
        assert_eq!(line(b"FRAME IpFRAME Ip\n"), FrameLine::Not);
        assert_eq!(line(b"FRAME IpFRAME\n"), FrameLine::Not);
        assert_eq!(line(b"FRAME FRAMEX\n"), FrameLine::Line(13));
        let mut long = b"FRAME ".to_vec();
        long.resize(MAX_LINE, b'x');
        long.push(b'\n');
        assert_eq!(line(&long), FrameLine::Line(MAX_LINE + 1));
        long.insert(7, b'x');
        assert_eq!(line(&long), FrameLine::Not);
        let mut input = Input::new(&b"FRAME\n"[..]);
        input.frame_line().unwrap();
        assert_eq!(input.available(), b"FRAME\n");
    }

    #[test]
    fn the_search_stops_at_the_next_frame_line_the_end_or_the_limit() {
        let mut input = Input::new(&b"xFRAME I\x01\nFRAMEFRAME\nrest"[..]);
        assert_eq!(input.skip_to_frame_line(100).unwrap(), Skip::Found(15, Some(6)));
        assert_eq!(input.fill(6).unwrap(), b"FRAME\nrest");
        let mut input = Input::new(&b"xyzFRAM"[..]);
        assert_eq!(input.skip_to_frame_line(100).unwrap(), Skip::End(7));
        let garbage = vec![b'F'; 10 * CHUNK];
        let mut input = Input::new(&garbage[..]);
        assert_eq!(input.skip_to_frame_line(1000).unwrap(), Skip::Limit);
    }
}
