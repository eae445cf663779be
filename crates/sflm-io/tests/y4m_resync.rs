//! Y4M streams damaged in the middle: a frame cut short, garbage between frames, `FRAME` bytes
//! inside an image, pure garbage. The reader reports the damage as bad frames and goes on at the
//! next real `FRAME` marker, delivering every frame the damage did not touch, byte-identical
//! and with its index (and so its time) when the damage is less than half a frame.

use std::cell::Cell;
use std::io::{self, Cursor, Read};
use std::rc::Rc;

use proptest::prelude::*;
use sflm_io::y4m::{RESYNC_FRAMES, RESYNC_MIN_BYTES};
use sflm_io::{Colorspace, Y4mSource};

mod support;
use support::{Event, Lcg, drain};

/// Every stream here is written at this rate, so frame `k` is due at `k / FPS`.
const FPS: f64 = 10.0;

/// Bytes an endless stream of garbage may be read beyond the search's limit: what one read of
/// the reader's buffer (64 KiB) and the look-ahead over one `FRAME` line (4 KiB) bring.
const READ_BEYOND_LIMIT: u64 = 1 << 17;

fn source(bytes: Vec<u8>) -> Y4mSource<Cursor<Vec<u8>>> {
    Y4mSource::new(Cursor::new(bytes), "damaged".into()).unwrap()
}

/// Whether `b` holds a `FRAME` marker (`FRAME` then a space or a newline).
fn has_marker(b: &[u8]) -> bool {
    b.windows(6)
        .any(|w| &w[..5] == b"FRAME" && (w[5] == b' ' || w[5] == b'\n'))
}

/// Random bytes with no `FRAME` marker in them (one by chance would be another test).
fn random_bytes(n: usize, rng: &mut Lcg) -> Vec<u8> {
    loop {
        let b = rng.bytes(n);
        if !has_marker(&b) {
            return b;
        }
    }
}

/// A valid stream and where its frames are.
#[derive(Debug, Clone)]
struct Stream {
    bytes: Vec<u8>,
    header_len: usize,
    /// Where each frame's `FRAME` line starts.
    starts: Vec<usize>,
    /// Bytes of one frame: its `FRAME` line and its planes.
    frame_len: usize,
    /// Bytes of a `FRAME` line, its newline included.
    line_len: usize,
    /// Each frame as the reader delivers it from the undamaged stream, packed RGB.
    rgb: Vec<Vec<u8>>,
}

fn header(w: usize, h: usize, cs: Colorspace) -> Vec<u8> {
    format!("YUV4MPEG2 W{w} H{h} F10:1 C{}\n", cs.tag()).into_bytes()
}

/// A stream of the given planes, each frame after the line `line`.
fn build(w: usize, h: usize, cs: Colorspace, planes: &[Vec<u8>], line: &[u8]) -> Stream {
    let mut bytes = header(w, h, cs);
    let header_len = bytes.len();
    let mut starts = Vec::new();
    for p in planes {
        assert_eq!(p.len(), cs.frame_bytes(w, h));
        starts.push(bytes.len());
        bytes.extend_from_slice(line);
        bytes.extend_from_slice(p);
    }
    let events = drain(&mut source(bytes.clone()), planes.len() + 2);
    let rgb: Vec<Vec<u8>> = events
        .iter()
        .enumerate()
        .map(|(k, e)| match e {
            Event::Frame { index, rgb, .. } if *index == k as u64 => rgb.clone(),
            other => panic!("the undamaged stream: event {k} is {other:?}"),
        })
        .collect();
    assert_eq!(rgb.len(), planes.len());
    Stream {
        bytes,
        header_len,
        starts,
        frame_len: line.len() + cs.frame_bytes(w, h),
        line_len: line.len(),
        rgb,
    }
}

/// `n` frames of random planes.
fn random_stream(w: usize, h: usize, cs: Colorspace, n: usize, line: &[u8], seed: u64) -> Stream {
    let mut rng = Lcg(seed);
    let planes: Vec<_> = (0..n).map(|_| random_bytes(cs.frame_bytes(w, h), &mut rng)).collect();
    build(w, h, cs, &planes, line)
}

/// Checks that `e` is frame `k` with its time and these pixels.
#[track_caller]
fn assert_frame(e: &Event, k: usize, rgb: &[u8], context: &str) {
    match e {
        Event::Frame {
            index, t_s, rgb: got, ..
        } => {
            assert_eq!((*index, *t_s), (k as u64, k as f64 / FPS), "{context}: frame {k}");
            assert!(got == rgb, "{context}: frame {k} delivered with other pixels");
        }
        other => panic!("{context}: expected frame {k}, got {other:?}"),
    }
}

const PLAIN: &[u8] = b"FRAME\n";
const WITH_PARAMETERS: &[u8] = b"FRAME Ip XTAKE=1\n";

#[test]
fn a_frame_short_in_the_middle_is_one_bad_frame_and_the_next_frame_is_not_lost() {
    for line in [PLAIN, WITH_PARAMETERS] {
        let s = random_stream(48, 32, Colorspace::C420jpeg, 8, line, 5);
        let planes = s.frame_len - s.line_len;
        let k = 3;
        // The first byte of frame k's planes.
        let body = s.starts[k] + s.line_len;
        let cases = [
            (1000, body + 500),
            (1000, body),
            (1000, body + planes - 1000),
            // Short by less than a FRAME line: the next marker begins inside these planes.
            (1, body + planes - 1),
            (2, body + planes - 2),
            (3, body + planes - 3),
            (5, body + planes - 5),
            (6, body + planes - 6),
            (7, body + planes - 7),
            (1, body + 10),
            // No planes at all: its FRAME line is followed by the next one.
            (planes, body),
        ];
        for (missing, from) in cases {
            let context = format!(
                "{missing} bytes missing at {from}, lines {:?}",
                String::from_utf8_lossy(line)
            );
            let mut bytes = s.bytes.clone();
            bytes.drain(from..from + missing);
            let events = drain(&mut source(bytes), 50);
            assert_eq!(events.len(), s.rgb.len(), "{context}: {events:?}");
            for (i, e) in events.iter().enumerate() {
                if i != k {
                    assert_frame(e, i, &s.rgb[i], &context);
                    continue;
                }
                let Event::Bad(b) = e else {
                    panic!("{context}: frame {k} is {e:?}")
                };
                assert_eq!((b.index, b.t_s), (k as u64, Some(k as f64 / FPS)), "{context}");
                // Where the next FRAME marker should have been, and where it was found.
                let expected_at = s.starts[k] + s.frame_len;
                let found_at = s.starts[k + 1] - missing;
                for needle in [
                    "damaged: ".to_string(),
                    format!("frame {k}"),
                    format!("byte {expected_at}"),
                    format!("byte {found_at}"),
                ] {
                    assert!(b.reason.contains(&needle), "{context}: {:?} lacks {needle:?}", b.reason);
                }
            }
        }
    }
}

#[test]
fn garbage_between_frames_is_one_bad_frame_and_no_frame_is_lost() {
    let s = random_stream(48, 32, Colorspace::C420jpeg, 8, PLAIN, 7);
    let mut rng = Lcg(99);
    let near_misses: [&[u8]; 13] = [
        b"FRAM",
        b"FRAMEX",
        b"FRAM\nFRAME",
        b"FRAMEFRAMEFRAMEF",
        b"FRAME\r\n",
        b"FRAME\t\n",
        b"frame\n",
        b"\nF\nFR\nFRA\nFRAM\n",
        b"F",
        b"FRAME",
        b"RAME\n",
        // A FRAME line whose parameters hold a control character is not one.
        b"FRAME I\x01\n",
        b"YUV4MPEG2 W48 H32\n",
    ];
    let mut garbage: Vec<Vec<u8>> = near_misses.iter().map(|g| g.to_vec()).collect();
    garbage.push(random_bytes(300, &mut rng));
    // Less than half a frame (2310 bytes): no frame could have been there.
    garbage.push(random_bytes(1100, &mut rng));
    for g in &garbage {
        for k in [0, 4, 7] {
            let context = format!(
                "{} bytes of garbage {:?} before frame {k}",
                g.len(),
                String::from_utf8_lossy(g)
            );
            let at = s.starts[k];
            let mut bytes = s.bytes.clone();
            bytes.splice(at..at, g.iter().copied());
            let events = drain(&mut source(bytes), 50);
            assert_eq!(events.len(), s.rgb.len() + 1, "{context}: {events:?}");
            for (i, e) in events.iter().enumerate() {
                match i.cmp(&k) {
                    std::cmp::Ordering::Less => assert_frame(e, i, &s.rgb[i], &context),
                    std::cmp::Ordering::Greater => assert_frame(e, i - 1, &s.rgb[i - 1], &context),
                    std::cmp::Ordering::Equal => {
                        let Event::Bad(b) = e else {
                            panic!("{context}: event {k} is {e:?}")
                        };
                        // Not a frame: it has no time, and carries the index of the frame after it.
                        assert_eq!((b.index, b.t_s), (k as u64, None), "{context}");
                        for needle in [
                            format!("{} bytes", g.len()),
                            format!("byte {at}"),
                            format!("byte {}", at + g.len()),
                            "no frame lost".to_string(),
                        ] {
                            assert!(b.reason.contains(&needle), "{context}: {:?} lacks {needle:?}", b.reason);
                        }
                    }
                }
            }
        }
    }

    // A FRAME line that never ends (longer than any real one) is garbage too.
    let big = random_stream(128, 96, Colorspace::C420jpeg, 3, PLAIN, 8);
    let mut g = b"FRAME I".to_vec();
    g.resize(5000, b'x');
    let mut bytes = big.bytes.clone();
    bytes.splice(big.starts[1]..big.starts[1], g.iter().copied());
    let events = drain(&mut source(bytes), 10);
    assert_eq!(events.len(), 4, "{events:?}");
    assert_frame(&events[0], 0, &big.rgb[0], "a long line");
    assert!(
        matches!(&events[1], Event::Bad(b) if b.index == 1 && b.reason.contains("5000 bytes")),
        "{events:?}"
    );
    assert_frame(&events[2], 1, &big.rgb[1], "a long line");
    assert_frame(&events[3], 2, &big.rgb[2], "a long line");
}

#[test]
fn garbage_after_the_last_frame_is_an_error_naming_it() {
    let s = random_stream(48, 32, Colorspace::C420jpeg, 3, PLAIN, 9);
    let mut bytes = s.bytes.clone();
    bytes.extend(random_bytes(500, &mut Lcg(1)));
    let events = drain(&mut source(bytes), 10);
    assert_eq!(events.len(), 4, "{events:?}");
    for (k, e) in events[..3].iter().enumerate() {
        assert_frame(e, k, &s.rgb[k], "garbage at the end");
    }
    let Event::Fatal(e) = &events[3] else {
        panic!("{events:?}")
    };
    let at = s.bytes.len();
    assert!(
        e.contains(&format!("bad frame marker at byte {at} after frame 2")),
        "{e}"
    );
    assert!(!e.contains("Some(") && !e.contains("None"), "{e}");
}

#[test]
fn frame_bytes_inside_an_image_do_not_split_a_good_frame() {
    let (w, h, cs) = (16, 8, Colorspace::C420jpeg);
    let len = cs.frame_bytes(w, h);
    let mut rng = Lcg(5);
    let fakes: [(usize, &[u8]); 10] = [
        (0, b"FRAME\n"),
        (50, b"FRAME\n"),
        (len - 6, b"FRAME\n"),
        (len - 5, b"FRAME"),
        (len - 1, b"F"),
        (len - 3, b"FRA"),
        (20, b"FRAME Ixyz\n"),
        (len - 11, b"FRAME Ixyz\n"),
        (len - 6, b"FRAME "),
        (len - 12, b"FRAME\nFRAME\n"),
    ];
    let mut planes: Vec<Vec<u8>> = fakes
        .iter()
        .map(|(at, fake)| {
            let mut p = random_bytes(len, &mut rng);
            p[*at..*at + fake.len()].copy_from_slice(fake);
            p
        })
        .collect();
    // An image of nothing but FRAME lines.
    planes.push(b"FRAME\n".repeat(len / 6));
    assert_eq!(planes.last().unwrap().len(), len);
    // Each image alone, as the reader delivers it when nothing follows it.
    let alone: Vec<Vec<u8>> = planes
        .iter()
        .map(|p| {
            let mut bytes = header(w, h, cs);
            bytes.extend_from_slice(PLAIN);
            bytes.extend_from_slice(p);
            match &drain(&mut source(bytes), 3)[..] {
                [Event::Frame { rgb, .. }] => rgb.clone(),
                other => panic!("one frame alone: {other:?}"),
            }
        })
        .collect();
    for line in [PLAIN, WITH_PARAMETERS] {
        let mut bytes = header(w, h, cs);
        for p in &planes {
            bytes.extend_from_slice(line);
            bytes.extend_from_slice(p);
        }
        let events = drain(&mut source(bytes.clone()), 50);
        assert_eq!(events.len(), planes.len(), "{events:?}");
        for (k, e) in events.iter().enumerate() {
            assert_frame(e, k, &alone[k], "FRAME bytes in the images");
        }
        // The same, a few bytes per read, as a slow pipe delivers it.
        let chunked = Chunked::new(bytes, 3);
        let again = drain(&mut Y4mSource::new(chunked, "damaged".into()).unwrap(), 50);
        assert_eq!(again, events);
    }
}

/// Endless bytes: a pattern repeated, or random; counts what was read from it.
struct Endless {
    pattern: Option<&'static [u8]>,
    at: usize,
    rng: Lcg,
    served: Rc<Cell<u64>>,
}

impl Read for Endless {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        for b in buf.iter_mut() {
            *b = match self.pattern {
                Some(p) => {
                    self.at = (self.at + 1) % p.len();
                    p[self.at]
                }
                None => self.rng.byte(),
            };
        }
        self.served.set(self.served.get() + buf.len() as u64);
        Ok(buf.len())
    }
}

#[test]
fn pure_garbage_after_the_header_ends_with_a_clear_error_after_bounded_reading() {
    let patterns: [Option<&'static [u8]>; 9] = [
        None,
        Some(b"\0"),
        Some(b"F"),
        Some(b"FRAM"),
        Some(b"FRAMEX"),
        Some(b"FRAME\r\n"),
        Some(b"FRAME I\x01\n"),
        Some(b"FRAME I"),
        Some(b"FRAME Ix"),
    ];
    let head = header(48, 32, Colorspace::C420jpeg);
    for pattern in patterns {
        let served = Rc::new(Cell::new(0));
        let garbage = Endless {
            pattern,
            at: 0,
            rng: Lcg(3),
            served: served.clone(),
        };
        let reader = Cursor::new(head.clone()).chain(garbage);
        let mut s = Y4mSource::new(reader, "garbage".into()).unwrap();
        // Four frames of 2310 bytes are less than the least searched.
        let limit = s.resync_limit();
        assert_eq!(limit, (RESYNC_FRAMES as u64 * 2310).max(RESYNC_MIN_BYTES as u64));
        assert_eq!(limit, 1 << 16);
        let events = drain(&mut s, 10);
        let context = format!("pattern {:?}", pattern.map(String::from_utf8_lossy));
        let [Event::Fatal(e)] = &events[..] else {
            panic!("{context}: {events:?}")
        };
        let at = head.len();
        assert!(
            e.starts_with(&format!(
                "garbage: bad frame marker at byte {at} before the first frame"
            )),
            "{context}: {e}"
        );
        assert!(
            e.contains(&format!("no FRAME marker in the next {limit} bytes")),
            "{context}: {e}"
        );
        assert!(!e.contains("Some(") && !e.contains("None"), "{context}: {e}");
        assert!(
            served.get() <= limit + READ_BEYOND_LIMIT,
            "{context}: {} bytes read",
            served.get()
        );
    }

    // After good frames, the error names the last one.
    let s = random_stream(48, 32, Colorspace::C420jpeg, 3, PLAIN, 4);
    let served = Rc::new(Cell::new(0));
    let garbage = Endless {
        pattern: None,
        at: 0,
        rng: Lcg(8),
        served: served.clone(),
    };
    let reader = Cursor::new(s.bytes.clone()).chain(garbage);
    let mut after_frames = Y4mSource::new(reader, "garbage".into()).unwrap();
    let limit = after_frames.resync_limit();
    let events = drain(&mut after_frames, 10);
    assert_eq!(events.len(), 4, "{events:?}");
    let Event::Fatal(e) = &events[3] else {
        panic!("{events:?}")
    };
    assert!(
        e.contains(&format!("bad frame marker at byte {} after frame 2", s.bytes.len())),
        "{e}"
    );
    assert!(served.get() <= limit + READ_BEYOND_LIMIT, "{} bytes read", served.get());

    // Garbage that ends before the bound: the error says the stream ended.
    let mut bytes = head.clone();
    bytes.extend(random_bytes(3000, &mut Lcg(2)));
    let events = drain(&mut source(bytes), 10);
    let [Event::Fatal(e)] = &events[..] else {
        panic!("{events:?}")
    };
    assert!(
        e.contains(&format!(
            "bad frame marker at byte {} before the first frame",
            head.len()
        )) && e.contains("3000 bytes")
            && e.contains("end of the stream"),
        "{e}"
    );
}

#[test]
fn a_stream_cut_off_in_its_last_frame_still_ends_with_one_bad_frame_saying_what_arrived() {
    let s = random_stream(48, 32, Colorspace::C420jpeg, 6, PLAIN, 6);
    let planes = s.frame_len - s.line_len;
    let last = s.rgb.len() - 1;
    // Frame 2 short by 1000 bytes, or not; the stream cut in the last frame's planes or line.
    for short in [false, true] {
        for into_last in [3, s.line_len, s.line_len + 1, s.line_len + 700, s.frame_len - 1] {
            let context = format!("frame 2 short: {short}; cut {into_last} bytes into the last frame");
            let mut bytes = s.bytes[..s.starts[last] + into_last].to_vec();
            let removed = if short {
                let from = s.starts[2] + s.line_len + 100;
                bytes.drain(from..from + 1000);
                1000
            } else {
                0
            };
            let events = drain(&mut source(bytes), 50);
            assert_eq!(events.len(), s.rgb.len(), "{context}: {events:?}");
            for (i, e) in events[..last].iter().enumerate() {
                if short && i == 2 {
                    assert!(matches!(e, Event::Bad(b) if b.index == 2), "{context}: {e:?}");
                } else {
                    assert_frame(e, i, &s.rgb[i], &context);
                }
            }
            let Event::Bad(b) = &events[last] else {
                panic!("{context}: {events:?}")
            };
            assert_eq!((b.index, b.t_s), (last as u64, Some(last as f64 / FPS)), "{context}");
            let cut = s.starts[last] + into_last - removed;
            let arrived = if into_last < s.line_len {
                format!(
                    "{into_last} of its at least {} bytes arrived, in its FRAME line",
                    s.frame_len
                )
            } else {
                format!("{} of its {planes} bytes arrived", into_last - s.line_len)
            };
            assert!(
                b.reason.starts_with(&format!(
                    "damaged: stream cut off at byte {cut} in frame {last}: {arrived}"
                )),
                "{context}: {}",
                b.reason
            );
        }
    }
}

/// A reader handing out the bytes a few at a time (1 ..= `max` per read, varying), as a pipe
/// does, so that every look-ahead meets the end of what has arrived.
struct Chunked {
    bytes: Vec<u8>,
    at: usize,
    rng: Lcg,
    max: usize,
}

impl Chunked {
    fn new(bytes: Vec<u8>, max: usize) -> Self {
        Self {
            bytes,
            at: 0,
            rng: Lcg(max as u64),
            max,
        }
    }
}

impl Read for Chunked {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = (1 + self.rng.next() as usize % self.max)
            .min(buf.len())
            .min(self.bytes.len() - self.at);
        buf[..n].copy_from_slice(&self.bytes[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

/// One damage to a stream, at byte `at` of the stream as it was before it.
#[derive(Debug, Clone)]
enum Damage {
    /// `len` bytes removed.
    Cut { at: usize, len: usize },
    /// Bytes inserted before byte `at`.
    Insert { at: usize, bytes: Vec<u8> },
    /// `len` bytes replaced by others (of another length).
    Replace { at: usize, len: usize, bytes: Vec<u8> },
}

impl Damage {
    fn at(&self) -> usize {
        match self {
            Damage::Cut { at, .. } | Damage::Insert { at, .. } | Damage::Replace { at, .. } => *at,
        }
    }

    /// Bytes of the original stream removed.
    fn removed(&self) -> usize {
        match self {
            Damage::Cut { len, .. } | Damage::Replace { len, .. } => *len,
            Damage::Insert { .. } => 0,
        }
    }

    fn size(&self) -> usize {
        match self {
            Damage::Cut { len, .. } => *len,
            Damage::Insert { bytes, .. } => bytes.len(),
            Damage::Replace { len, bytes, .. } => len + bytes.len(),
        }
    }

    fn apply(&self, stream: &mut Vec<u8>) {
        let inserted: &[u8] = match self {
            Damage::Cut { .. } => &[],
            Damage::Insert { bytes, .. } | Damage::Replace { bytes, .. } => bytes,
        };
        let at = self.at();
        stream.splice(at..at + self.removed(), inserted.iter().copied());
    }

    /// Whether frame `start .. start + len` lost or gained bytes (bytes inserted just before
    /// its FRAME line do not touch it).
    fn touches(&self, start: usize, len: usize) -> bool {
        let (at, removed) = (self.at(), self.removed());
        let cuts = removed > 0 && at < start + len && start < at + removed;
        let inserts = !matches!(self, Damage::Cut { .. }) && start < at && at < start + len;
        cuts || inserts
    }
}

/// A damage of kind `kind` at `at_frac` of the frames' bytes, of `size_frac` × 2 frames.
fn damage(s: &Stream, kind: u8, at_frac: f64, size_frac: f64, seed: u64) -> Damage {
    let body = s.bytes.len() - s.header_len;
    let at = s.header_len + ((at_frac * body as f64) as usize).min(body - 1);
    let size = 1 + (size_frac * (2 * s.frame_len - 1) as f64) as usize;
    let len = size.min(s.bytes.len() - at);
    let bytes = random_bytes(size, &mut Lcg(seed));
    match kind % 3 {
        0 => Damage::Cut { at, len },
        1 => Damage::Insert { at, bytes },
        _ => {
            let half = size.div_ceil(2);
            Damage::Replace {
                at,
                len: half.min(len),
                bytes: bytes[..size - half].to_vec(),
            }
        }
    }
}

/// Mixed into a stream's seed for the bytes a damage inserts, so that they are not its frames'.
const DAMAGE_SEED: u64 = 0x9e37_79b9_7f4a_7c15;

fn colorspace() -> impl Strategy<Value = Colorspace> {
    proptest::sample::select(Colorspace::ALL.to_vec())
}

fn line() -> impl Strategy<Value = &'static [u8]> {
    proptest::sample::select(vec![PLAIN, WITH_PARAMETERS])
}

/// The events in brief, for messages: frames by index, bad frames and errors by reason.
fn summary(events: &[Event]) -> Vec<String> {
    events
        .iter()
        .map(|e| match e {
            Event::Frame { index, .. } => format!("frame {index}"),
            Event::Bad(b) => format!("bad {} {:?}: {}", b.index, b.t_s, b.reason),
            Event::Fatal(e) => format!("error: {e}"),
        })
        .collect()
}

/// What is true of any damaged stream: no panic, an end; frames of increasing index at their
/// time; every frame the damage did not touch delivered, byte-identical and in order; every
/// other frame delivered is one of the originals or the one frame each damage began in (its
/// pixels may be altered: bytes added or lost inside the planes of a frame whose FRAME line
/// and whose next one are intact cannot be told from garbage after it). Returns the delivered
/// frames as (index, original frame if any).
fn check_damaged(s: &Stream, damages: &[Damage], bytes: Vec<u8>) -> Vec<(u64, Option<usize>)> {
    // The same bytes, a few per read: the look-ahead at the end of what has arrived changes
    // nothing.
    let events = drain(&mut source(bytes.clone()), 100_000);
    let chunked = drain(
        &mut Y4mSource::new(Chunked::new(bytes, 7), "damaged".into()).unwrap(),
        100_000,
    );
    assert_eq!(summary(&events), summary(&chunked), "read a few bytes at a time");
    assert_eq!(events, chunked, "read a few bytes at a time");

    let mut delivered = Vec::new();
    let mut last: Option<u64> = None;
    for e in &events {
        match e {
            Event::Frame { index, t_s, rgb, .. } => {
                assert!(
                    last.is_none_or(|l| *index > l),
                    "index {index} after {last:?}: {events:?}"
                );
                assert_eq!(*t_s, *index as f64 / FPS);
                last = Some(*index);
                delivered.push((*index, s.rgb.iter().position(|o| o == rgb)));
            }
            Event::Bad(b) => {
                if let Some(t) = b.t_s {
                    assert_eq!(t, b.index as f64 / FPS, "{b:?}");
                }
                assert!(last.is_none_or(|l| b.index > l), "{b:?} after frame {last:?}");
                assert!(b.reason.starts_with("damaged: "), "{b:?}");
            }
            Event::Fatal(e) => {
                assert!(e.starts_with("damaged: "), "{e}");
                assert!(!e.contains("Some(") && !e.contains("None"), "{e}");
            }
        }
    }
    let altered = delivered.iter().filter(|(_, o)| o.is_none()).count();
    assert!(
        altered <= damages.len(),
        "{altered} frames not among the originals: {delivered:?}"
    );
    let originals: Vec<usize> = delivered.iter().filter_map(|(_, o)| *o).collect();
    for i in must_deliver(s, damages) {
        assert!(
            originals.contains(&i),
            "untouched frame {i} not delivered: {delivered:?}"
        );
    }
    assert!(originals.is_sorted(), "{delivered:?}");
    delivered
}

/// The frames the damage did not touch, but one whose planes end with the beginning of a
/// `FRAME` marker (`F`, `FR`, …) when the damage took bytes at the start of the next frame's
/// `FRAME` line: `…F` + `RAME\n` is then also a frame short by a byte followed by an intact
/// marker, and the reader takes it so (a short frame must not cost the next frame too).
fn must_deliver(s: &Stream, damages: &[Damage]) -> Vec<usize> {
    let touched = |i: usize| damages.iter().any(|d| d.touches(s.starts[i], s.frame_len));
    (0..s.starts.len())
        .filter(|&i| !touched(i))
        .filter(|&i| {
            let end = s.starts[i] + s.frame_len;
            let planes = &s.bytes[s.starts[i] + s.line_len..end];
            let ends_like_marker = (1..=5).any(|n| n <= planes.len() && planes[planes.len() - n..] == b"FRAME"[..n]);
            let next_line_damaged = damages.iter().any(|d| d.at() >= end && d.at() < end + 5);
            !(ends_like_marker && next_line_damaged)
        })
        .collect()
}

proptest! {
    #[test]
    fn one_damage_anywhere_costs_only_the_frames_it_touches(
        w in 2usize..20, h in 2usize..16, cs in colorspace(), n in 3usize..7, line in line(), seed: u64,
        kind: u8, at_frac in 0.0f64..1.0, size_frac in 0.0f64..1.0,
    ) {
        let s = random_stream(w, h, cs, n, line, seed);
        let d = damage(&s, kind, at_frac, size_frac, seed ^ DAMAGE_SEED);
        let mut bytes = s.bytes.clone();
        d.apply(&mut bytes);
        let delivered = check_damaged(&s, std::slice::from_ref(&d), bytes);
        let must = must_deliver(&s, std::slice::from_ref(&d));
        // The frame the damage began in, the only one that may be delivered altered, and only
        // when its `FRAME` is intact.
        let j = s.starts.iter().rposition(|&st| st <= d.at()).unwrap();
        for (index, original) in &delivered {
            match original {
                Some(i) if must.contains(i) && d.size() < (s.frame_len - s.line_len) / 2 => {
                    // Damage of less than half a frame's planes cannot be mistaken for a lost
                    // frame (more can, in these tiny frames: a FRAME line that lost its end and
                    // the planes after it runs into the next one as a line of parameters).
                    prop_assert_eq!(*index, *i as u64, "{:?}: {:?}", d, delivered);
                }
                Some(_) => {}
                None => {
                    prop_assert!(d.at() >= s.starts[j] + 5, "{:?}: {:?}", d, delivered);
                    prop_assert_eq!(*index, j as u64, "{:?}: {:?}", d, delivered);
                }
            }
        }
        // Frames before the damage come first, as they were.
        for (k, (index, original)) in delivered.iter().enumerate().take(j) {
            if !must.contains(&k) {
                break;
            }
            prop_assert_eq!((*index, *original), (k as u64, Some(k)));
        }
    }

    #[test]
    fn several_damages_cost_only_the_frames_they_touch(
        w in 2usize..12, h in 2usize..10, cs in colorspace(), n in 4usize..10, line in line(), seed: u64,
        damages in proptest::collection::vec((any::<u8>(), 0.0f64..1.0, 0.0f64..1.0), 2..5),
    ) {
        let s = random_stream(w, h, cs, n, line, seed);
        let mut ds: Vec<Damage> = damages
            .iter()
            .enumerate()
            .map(|(k, &(kind, at, size))| damage(&s, kind, at, size, seed ^ DAMAGE_SEED.wrapping_add(k as u64)))
            .collect();
        ds.sort_by_key(Damage::at);
        // Apart, so that each is at a place of the original stream.
        ds.dedup_by(|b, a| b.at() <= a.at() + a.removed());
        let mut bytes = s.bytes.clone();
        for d in ds.iter().rev() {
            d.apply(&mut bytes);
        }
        check_damaged(&s, &ds, bytes);
    }
}
