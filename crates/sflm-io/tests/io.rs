//! The frame sources and the writer, through their public API only.

use std::io::{self, Cursor, Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};

use proptest::prelude::*;
use sflm_control::FrameSource;
use sflm_io::{Colorspace, Error, FrameRate, ImageDirSource, Y4mHeader, Y4mSource, Y4mWriter};

mod support;
use support::{Event, Lcg, drain, event};

fn frames(events: &[Event]) -> Vec<&[u8]> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Frame { rgb, .. } => Some(&rgb[..]),
            _ => None,
        })
        .collect()
}

/// A `w × h` RGB frame whose colour is constant over blocks of `bw × bh` pixels.
fn blocky(w: usize, h: usize, bw: usize, bh: usize, rng: &mut Lcg) -> Vec<u8> {
    let (cols, rows) = (w.div_ceil(bw), h.div_ceil(bh));
    let colours: Vec<[u8; 3]> = (0..cols * rows).map(|_| [rng.byte(), rng.byte(), rng.byte()]).collect();
    let mut rgb = Vec::with_capacity(3 * w * h);
    for y in 0..h {
        for x in 0..w {
            rgb.extend_from_slice(&colours[(y / bh) * cols + x / bw]);
        }
    }
    rgb
}

fn write_stream(w: usize, h: usize, cs: Colorspace, rate: FrameRate, frames: &[Vec<u8>]) -> Vec<u8> {
    let mut out = Y4mWriter::new(Vec::new(), "test stream".into(), w, h, rate, cs).unwrap();
    for f in frames {
        out.write_frame(f).unwrap();
    }
    assert_eq!(out.frames(), frames.len() as u64);
    out.finish().unwrap()
}

fn source(bytes: Vec<u8>) -> Y4mSource<Cursor<Vec<u8>>> {
    Y4mSource::new(Cursor::new(bytes), "test stream".into()).unwrap()
}

fn max_diff(a: &[u8], b: &[u8]) -> u8 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0)
}

/// The worst case of BT.601 limited range 8-bit rounding: half a level of Y' and of Cb (×2.02
/// on blue) plus the final rounding.
const ROUND_TRIP_TOLERANCE: u8 = 2;

fn round_trip(w: usize, h: usize, cs: Colorspace, input: &[Vec<u8>]) -> u8 {
    let rate = FrameRate::new(30000, 1001).unwrap();
    let mut s = source(write_stream(w, h, cs, rate, input));
    assert_eq!(s.header().colorspace, cs);
    assert_eq!(s.dimensions(), (w, h));
    assert_eq!(s.header().frame_rate, Some(rate));
    let events = drain(&mut s, 100);
    let got = frames(&events);
    assert_eq!(got.len(), input.len(), "{events:?}");
    for (k, e) in events.iter().enumerate() {
        let Event::Frame { index, t_s, size, .. } = e else {
            unreachable!()
        };
        assert_eq!((*index, *size), (k as u64, (w, h)));
        assert!((t_s - k as f64 * 1001.0 / 30000.0).abs() < 1e-12);
    }
    input.iter().zip(got).map(|(a, b)| max_diff(a, b)).max().unwrap()
}

#[test]
fn round_trip_444_is_within_bt601_rounding_over_the_rgb_cube() {
    // Every (r, g) and every fifth b: 256 × 13312 pixels.
    let (w, h) = (256, 256 * 52);
    let mut rgb = Vec::with_capacity(3 * w * h);
    for y in 0..h {
        for x in 0..w {
            rgb.extend_from_slice(&[x as u8, (y % 256) as u8, (y / 256 * 5) as u8]);
        }
    }
    assert_eq!(round_trip(w, h, Colorspace::C444, &[rgb]), ROUND_TRIP_TOLERANCE);
}

#[test]
fn round_trip_420_and_422_are_within_rounding_where_chroma_is_constant_per_sample() {
    let mut rng = Lcg(7);
    // Odd sizes: the last column and row of chroma samples cover fewer pixels.
    for (w, h) in [(2, 2), (5, 3), (16, 9), (33, 17)] {
        let f420: Vec<_> = (0..3).map(|_| blocky(w, h, 2, 2, &mut rng)).collect();
        for cs in [
            Colorspace::C420jpeg,
            Colorspace::C420,
            Colorspace::C420paldv,
            Colorspace::C420mpeg2,
        ] {
            assert!(round_trip(w, h, cs, &f420) <= ROUND_TRIP_TOLERANCE, "{cs:?} {w}×{h}");
        }
        let f422: Vec<_> = (0..2).map(|_| blocky(w, h, 2, 1, &mut rng)).collect();
        assert!(
            round_trip(w, h, Colorspace::C422, &f422) <= ROUND_TRIP_TOLERANCE,
            "422 {w}×{h}"
        );
    }
}

#[test]
fn round_trip_420_keeps_luma_at_full_resolution() {
    // A grey ramp changing every pixel: no chroma, so 4:2:0 loses nothing.
    let (w, h) = (16, 6);
    let ramp: Vec<u8> = (0..w * h).flat_map(|i| [(i * 255 / (w * h - 1)) as u8; 3]).collect();
    assert!(round_trip(w, h, Colorspace::C420jpeg, std::slice::from_ref(&ramp)) <= 1);
    assert!(round_trip(w, h, Colorspace::Mono, &[ramp]) <= 1);
}

#[test]
fn subsampled_chroma_is_the_mean_of_its_pixels() {
    // Red and blue halves of one 2 × 2 chroma sample mix to purple.
    let rgb = [255, 0, 0, 0, 0, 255, 255, 0, 0, 0, 0, 255];
    let mut s = source(write_stream(
        2,
        2,
        Colorspace::C420jpeg,
        FrameRate::new(1, 1).unwrap(),
        &[rgb.to_vec()],
    ));
    let Some(Event::Frame { rgb: got, .. }) = event(s.next_frame()) else {
        panic!()
    };
    // Luma keeps red brighter than blue; both get the shared chroma (more red and blue than green).
    assert!(got[0] > got[3] && got[0] > got[1] && got[5] > got[4], "{got:?}");
}

#[test]
fn mono_writes_only_luma_and_reads_back_grey() {
    let rgb = vec![250, 10, 10, 20, 20, 20];
    let bytes = write_stream(2, 1, Colorspace::Mono, FrameRate::new(5, 1).unwrap(), &[rgb]);
    let header_len = bytes.iter().position(|&b| b == b'\n').unwrap() + 1;
    assert_eq!(bytes.len(), header_len + 6 + 2);
    assert!(String::from_utf8_lossy(&bytes[..header_len]).contains(" Cmono"));
    let Some(Event::Frame { rgb: got, .. }) = event(source(bytes).next_frame()) else {
        panic!()
    };
    assert_eq!(got[0], got[1]);
    assert_eq!(got[1], got[2]);
    assert!(max_diff(&got[3..], &[20, 20, 20]) <= 1);
}

fn header(line: &str) -> Result<Y4mHeader, Error> {
    Y4mHeader::parse(line.as_bytes(), "h.y4m")
}

#[test]
fn every_header_tag_is_read_or_refused_by_name() {
    let h = header("YUV4MPEG2 W640 H480 F30000:1001 It A1:1 C422 XYSCSS=422 XCOLORRANGE=LIMITED").unwrap();
    assert_eq!((h.width_px, h.height_px), (640, 480));
    assert_eq!(h.frame_rate, Some(FrameRate { num: 30000, den: 1001 }));
    assert_eq!(h.colorspace, Colorspace::C422);
    // I, A and X take any value; fields may be separated by several spaces.
    let h = header("YUV4MPEG2  W1  H1 Ix A0:0 X").unwrap();
    assert_eq!((h.width_px, h.height_px, h.frame_rate), (1, 1, None));
    // Without C, 4:2:0 (jpeg siting); F0:0 is "unknown".
    let h = header("YUV4MPEG2 W2 H2 F0:0").unwrap();
    assert_eq!((h.colorspace, h.frame_rate), (Colorspace::C420jpeg, None));
    for cs in Colorspace::ALL {
        assert_eq!(
            header(&format!("YUV4MPEG2 W2 H2 C{}", cs.tag())).unwrap().colorspace,
            cs
        );
    }
    assert_eq!(header("YUV4MPEG2 W16384 H4096").unwrap().width_px, 16384);

    let refused = [
        (
            "YUV4MPEG2 W2 H2 C411",
            &["h.y4m", "C411", "420jpeg, 420paldv, 420mpeg2, 420, 422, 444, mono"][..],
        ),
        ("YUV4MPEG2 W2 H2 C420p10", &["C420p10", "expected one of"]),
        ("YUV4MPEG2 W0 H2", &["W0", "1 ..= 16384"]),
        ("YUV4MPEG2 W16385 H2", &["W16385", "1 ..= 16384"]),
        ("YUV4MPEG2 W2 H-2", &["H-2"]),
        ("YUV4MPEG2 W H2", &["tag W ", "1 ..= 16384"]),
        ("YUV4MPEG2 W99999999999999 H2", &["W99999999999999"]),
        ("YUV4MPEG2 W2 H2 F25", &["F25", "num:den"]),
        ("YUV4MPEG2 W2 H2 F25:0", &["F25:0"]),
        ("YUV4MPEG2 W2 H2 F0:1", &["F0:1"]),
        ("YUV4MPEG2 W2 H2 Fx:y", &["Fx:y"]),
        ("YUV4MPEG2 W2 H2 Z9", &["\"Z9\"", "W, H, F, I, A, C, X"]),
        ("YUV4MPEG2 H2", &["no W tag"]),
        ("YUV4MPEG2 W2", &["no H tag"]),
        ("YUV4MPEG2", &["no W tag"]),
        ("YUV4MPEG2 W16384 H16384", &["too large", "67108864"]),
        ("YUV4MPEG W2 H2", &["not a YUV4MPEG2 stream"]),
        ("YUV4MPEG2W2 H2", &["not a YUV4MPEG2 stream"]),
        ("P6 2 2 255", &["not a YUV4MPEG2 stream", "h.y4m"]),
    ];
    for (line, words) in refused {
        let e = header(line).expect_err(line).to_string();
        for w in words {
            assert!(e.contains(w), "{line:?}: {e:?} lacks {w:?}");
        }
    }
}

#[test]
fn stream_headers_that_are_cut_off_too_long_or_empty_are_errors() {
    let open = |b: &[u8]| {
        Y4mSource::new(Cursor::new(b.to_vec()), "s".into())
            .unwrap_err()
            .to_string()
    };
    assert!(open(b"").contains("after 0 bytes"));
    assert!(open(b"YUV4MPEG2 W2 H2").contains("after 15 bytes"));
    assert!(open(b"GIF89a").contains("not a YUV4MPEG2"));
    let mut long = b"YUV4MPEG2 X".to_vec();
    long.resize(10_000, b'x');
    assert!(open(&long).contains("longer than 4096"));
    let e = Y4mSource::open("/nonexistent/dir/in.y4m").unwrap_err().to_string();
    assert!(e.contains("/nonexistent/dir/in.y4m"), "{e}");
}

#[test]
fn frame_lines_take_parameters_and_a_bad_marker_names_the_offset() {
    let mut bytes = b"YUV4MPEG2 W2 H1 F10:1 C444\n".to_vec();
    bytes.extend_from_slice(b"FRAME Ixyz XA=B\n");
    bytes.extend_from_slice(&[100; 6]);
    bytes.extend_from_slice(b"FRAME\n");
    bytes.extend_from_slice(&[100; 6]);
    let offset = bytes.len();
    bytes.extend_from_slice(b"FRAMEX\n");
    bytes.extend_from_slice(&[100; 6]);
    let events = drain(&mut source(bytes), 10);
    assert_eq!(frames(&events).len(), 2);
    let Event::Fatal(e) = &events[2] else {
        panic!("{events:?}")
    };
    assert!(
        e.contains("test stream") && e.contains(&format!("byte {offset}")) && e.contains("FRAMEX"),
        "{e}"
    );

    let mut bytes = b"YUV4MPEG2 W2 H1 F10:1 C444\nFRAME\n".to_vec();
    bytes.extend_from_slice(&[0; 6]);
    bytes.extend_from_slice(&[0xff; 100]);
    let events = drain(&mut source(bytes), 10);
    let Event::Fatal(e) = &events[1] else {
        panic!("{events:?}")
    };
    assert!(e.contains("byte 39") && e.contains("bad frame marker"), "{e}");
}

#[test]
fn frame_rate_comes_from_the_header_or_the_caller() {
    let bytes = b"YUV4MPEG2 W1 H1 C444\nFRAME\n\x10\x80\x80FRAME\n\x10\x80\x80".to_vec();
    let mut s = source(bytes.clone());
    assert_eq!(s.fps(), None);
    let Some(Event::Fatal(e)) = event(s.next_frame()) else {
        panic!()
    };
    assert!(e.contains("no frame rate"), "{e}");
    let mut s = source(bytes);
    s.set_fps(4.0).unwrap();
    assert!(s.set_fps(0.0).is_err());
    let times: Vec<f64> = drain(&mut s, 10)
        .iter()
        .map(|e| match e {
            Event::Frame { t_s, rgb, .. } => {
                assert_eq!(rgb, &[0, 0, 0]);
                *t_s
            }
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(times, [0.0, 0.25]);
    // The caller's rate overrides the header's.
    let mut s = source(write_stream(
        1,
        1,
        Colorspace::C444,
        FrameRate::new(25, 1).unwrap(),
        &vec![vec![0; 3]; 2],
    ));
    s.set_fps(2.0).unwrap();
    assert_eq!(s.fps(), Some(2.0));
    let Some(Event::Frame { t_s, .. }) = drain(&mut s, 5).pop() else {
        panic!()
    };
    assert_eq!(t_s, 0.5);
}

/// Checks what a stream cut after `cut` bytes delivers, against the whole stream's frames.
fn check_cut(bytes: &[u8], cut: usize, header_len: usize, frame_len: usize, whole: &[&[u8]]) {
    let r = Y4mSource::new(Cursor::new(bytes[..cut].to_vec()), "truncated".into());
    if cut < header_len {
        let e = r.expect_err("a cut header is an error").to_string();
        assert!(e.contains("cut") && e.contains("header"), "{e}");
        return;
    }
    let events = drain(&mut r.unwrap(), whole.len() + 3);
    let complete = (cut - header_len) / frame_len;
    let partial = !(cut - header_len).is_multiple_of(frame_len);
    assert_eq!(
        events.len(),
        complete + usize::from(partial),
        "cut at {cut}: {events:?}"
    );
    for (k, e) in events.iter().enumerate() {
        match e {
            Event::Frame { index, rgb, .. } if k < complete => {
                assert_eq!((*index, &rgb[..]), (k as u64, whole[k]));
            }
            Event::Bad(b) if k == complete => {
                assert_eq!(b.index, k as u64);
                assert!(b.t_s.is_some());
                assert!(b.reason.contains("cut off"), "{}", b.reason);
                let in_frame = cut - header_len - k * frame_len;
                let got = if in_frame >= 6 {
                    format!("{} of its {} bytes arrived", in_frame - 6, frame_len - 6)
                } else {
                    format!("{in_frame} of its at least {frame_len} bytes arrived, in its FRAME line")
                };
                assert!(
                    b.reason
                        .starts_with(&format!("truncated: stream cut off at byte {cut} ")),
                    "{}",
                    b.reason
                );
                assert!(b.reason.contains(&got), "{} lacks {got}", b.reason);
            }
            other => panic!("cut at {cut}: event {k} {other:?}"),
        }
    }
}

#[test]
fn a_stream_cut_at_any_byte_yields_whole_frames_then_one_bad_frame() {
    let mut rng = Lcg(3);
    let (w, h) = (3, 3);
    let input: Vec<_> = (0..3).map(|_| blocky(w, h, 1, 1, &mut rng)).collect();
    let bytes = write_stream(w, h, Colorspace::C420jpeg, FrameRate::new(10, 1).unwrap(), &input);
    let whole_events = drain(&mut source(bytes.clone()), 10);
    let whole = frames(&whole_events);
    let header_len = bytes.iter().position(|&b| b == b'\n').unwrap() + 1;
    let frame_len = 6 + Colorspace::C420jpeg.frame_bytes(w, h);
    assert_eq!(bytes.len(), header_len + 3 * frame_len);
    for cut in 0..=bytes.len() {
        check_cut(&bytes, cut, header_len, frame_len, &whole);
    }
}

fn colorspace() -> impl Strategy<Value = Colorspace> {
    proptest::sample::select(Colorspace::ALL.to_vec())
}

proptest! {
    #[test]
    fn truncated_streams_never_panic_and_end_cleanly(
        w in 1usize..9, h in 1usize..9, n in 0usize..4, cs in colorspace(), seed: u64, cut_frac in 0.0f64..=1.0,
    ) {
        let mut rng = Lcg(seed);
        let input: Vec<_> = (0..n).map(|_| blocky(w, h, 1, 1, &mut rng)).collect();
        let bytes = write_stream(w, h, cs, FrameRate::new(25, 1).unwrap(), &input);
        let whole_events = drain(&mut source(bytes.clone()), 10);
        let whole = frames(&whole_events);
        prop_assert_eq!(whole.len(), n);
        let header_len = bytes.iter().position(|&b| b == b'\n').unwrap() + 1;
        let cut = (cut_frac * bytes.len() as f64) as usize;
        check_cut(&bytes, cut, header_len, 6 + cs.frame_bytes(w, h), &whole);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        if let Ok(mut s) = Y4mSource::new(Cursor::new(bytes), "fuzz".into()) {
            let _ = s.set_fps(25.0);
            check_fuzzed(&mut s);
        }
    }

    #[test]
    fn arbitrary_frames_after_a_valid_header_never_panic(
        header in "YUV4MPEG2 W[0-9]{1,3} H[0-9]{1,2}( C(420jpeg|422|444|mono|411))?( F[0-9]:[0-9])?\n",
        body in proptest::collection::vec(prop_oneof![
            Just(b"FRAME\n".to_vec()),
            Just(b"FRAME Ix\n".to_vec()),
            Just(b"FRA".to_vec()),
            proptest::collection::vec(any::<u8>(), 0..200),
        ], 0..8),
    ) {
        let mut bytes = header.into_bytes();
        bytes.extend(body.concat());
        if let Ok(mut s) = Y4mSource::new(Cursor::new(bytes), "fuzz".into()) {
            check_fuzzed(&mut s);
        }
    }
}

/// Any stream: whole frames of the header's size at increasing indices, bad frames anywhere
/// (the reader resynchronises after damage, `tests/y4m_resync.rs`), then an end or a fatal
/// error.
fn check_fuzzed(s: &mut Y4mSource<Cursor<Vec<u8>>>) {
    let (w, h) = s.dimensions();
    let events = drain(s, 100_000);
    let mut last = None;
    for e in &events {
        match e {
            Event::Frame { size, index, .. } => {
                assert_eq!(*size, (w, h));
                assert!(last < Some(*index), "{events:?}");
                last = Some(*index);
            }
            Event::Bad(b) => assert!(last < Some(b.index), "{events:?}"),
            Event::Fatal(_) => {}
        }
    }
}

/// A reader that hands out one byte per call and is interrupted every other call, as a slow
/// pipe can be.
struct Trickle {
    bytes: Vec<u8>,
    at: usize,
    interrupt: bool,
}

impl Read for Trickle {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.interrupt = !self.interrupt;
        if self.interrupt {
            return Err(io::ErrorKind::Interrupted.into());
        }
        let Some(&b) = self.bytes.get(self.at) else {
            return Ok(0);
        };
        if buf.is_empty() {
            return Ok(0);
        }
        buf[0] = b;
        self.at += 1;
        Ok(1)
    }
}

#[test]
fn streams_read_through_a_pipe_or_a_trickle_as_from_a_file() {
    let mut rng = Lcg(11);
    let input: Vec<_> = (0..4).map(|_| blocky(7, 5, 1, 1, &mut rng)).collect();
    let bytes = write_stream(7, 5, Colorspace::C420jpeg, FrameRate::new(15, 1).unwrap(), &input);
    let expected = drain(&mut source(bytes.clone()), 10);
    assert_eq!(frames(&expected).len(), 4);

    let trickle = Trickle {
        bytes: bytes.clone(),
        at: 0,
        interrupt: false,
    };
    let mut s = Y4mSource::new(trickle, "trickle".into()).unwrap();
    assert_eq!(drain(&mut s, 10), expected);

    // A real pipe, written in small chunks by another thread, as `ffmpeg … | sflm run` would.
    let (reader, mut writer) = io::pipe().unwrap();
    let feed = bytes.clone();
    let t = std::thread::spawn(move || {
        for chunk in feed.chunks(13) {
            writer.write_all(chunk).unwrap();
            writer.flush().unwrap();
        }
    });
    let mut s = Y4mSource::new(reader, "pipe".into()).unwrap();
    assert_eq!(drain(&mut s, 10), expected);
    t.join().unwrap();

    // The writer killed mid-frame: the pipe closes and the partial frame is one bad frame.
    let (reader, mut writer) = io::pipe().unwrap();
    let cut = bytes.len() - 10;
    let feed = bytes[..cut].to_vec();
    let t = std::thread::spawn(move || writer.write_all(&feed).unwrap());
    let events = drain(&mut Y4mSource::new(reader, "pipe".into()).unwrap(), 10);
    t.join().unwrap();
    assert_eq!(events[..3], expected[..3]);
    let Event::Bad(b) = &events[3] else {
        panic!("{events:?}")
    };
    assert_eq!((b.index, b.t_s), (3, Some(0.2)));
    assert!(b.reason.starts_with("pipe: stream cut off"), "{}", b.reason);
    assert_eq!(events.len(), 4);
}

const STDIN_CHILD: &str = "SFLM_IO_TEST_STDIN_CHILD";

/// Run by [`y4m_source_stdin_reads_a_stream_piped_to_the_process`] in a child process.
#[test]
fn stdin_child() {
    if std::env::var_os(STDIN_CHILD).is_none() {
        return;
    }
    let mut s = Y4mSource::stdin().unwrap();
    let events = drain(&mut s, 100);
    let bad = events.iter().filter(|e| matches!(e, Event::Bad(_))).count();
    println!("frames={} bad={bad} what={}", frames(&events).len(), s.what());
}

#[test]
fn y4m_source_stdin_reads_a_stream_piped_to_the_process() {
    let input = vec![vec![90; 3 * 4 * 4]; 5];
    let mut bytes = write_stream(4, 4, Colorspace::C444, FrameRate::new(5, 1).unwrap(), &input);
    bytes.truncate(bytes.len() - 1);
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["stdin_child", "--exact", "--nocapture", "--test-threads=1"])
        .env(STDIN_CHILD, "1")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let t = std::thread::spawn(move || stdin.write_all(&bytes).unwrap());
    let out = child.wait_with_output().unwrap();
    t.join().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("frames=4 bad=1 what=standard input"), "{stdout}");
}

#[test]
fn writer_refuses_short_frames_and_bad_sizes_and_writes_files() {
    let mut w = Y4mWriter::new(
        Vec::new(),
        "o".into(),
        2,
        2,
        FrameRate::new(1, 1).unwrap(),
        Colorspace::C444,
    )
    .unwrap();
    let e = w.write_frame(&[0; 11]).unwrap_err().to_string();
    assert!(e.contains("11 bytes") && e.contains("expected 12"), "{e}");
    // A longer buffer is fine: its first bytes are the frame.
    w.write_frame(&[0; 20]).unwrap();
    let bytes = w.finish().unwrap();
    assert_eq!(
        &bytes[..],
        b"YUV4MPEG2 W2 H2 F1:1 Ip A1:1 C444\nFRAME\n\x10\x10\x10\x10\x80\x80\x80\x80\x80\x80\x80\x80"
    );
    let w0 = Y4mWriter::new(
        Vec::new(),
        "o".into(),
        0,
        2,
        FrameRate::new(1, 1).unwrap(),
        Colorspace::C444,
    );
    assert!(w0.unwrap_err().to_string().contains("width_px 0"));
    let big = Y4mWriter::new(
        Vec::new(),
        "o".into(),
        16384,
        16384,
        FrameRate::new(1, 1).unwrap(),
        Colorspace::C444,
    );
    assert!(big.unwrap_err().to_string().contains("too large"));

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("overlay.y4m");
    let mut w = Y4mWriter::create(&path, 3, 1, FrameRate::from_fps(12.5).unwrap(), Colorspace::C420jpeg).unwrap();
    w.write_frame(&[255, 255, 255, 0, 0, 0, 255, 255, 255]).unwrap();
    drop(w.finish().unwrap());
    let mut s = Y4mSource::open(&path).unwrap();
    assert_eq!(s.fps(), Some(12.5));
    let Some(Event::Frame { rgb, .. }) = event(s.next_frame()) else {
        panic!()
    };
    assert_eq!(rgb, [255, 255, 255, 0, 0, 0, 255, 255, 255]);
    assert_eq!(event(s.next_frame()), None);
}

// ----- image directories -----

fn save_rgb(path: &Path, w: u32, h: u32, v: u8) {
    image::RgbImage::from_pixel(w, h, image::Rgb([v, v / 2, 255 - v]))
        .save(path)
        .unwrap();
}

#[test]
fn image_dir_delivers_images_in_natural_order_and_ignores_other_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    save_rgb(&d.join("frame10.png"), 4, 3, 10);
    save_rgb(&d.join("frame2.PNG"), 4, 3, 2);
    save_rgb(&d.join("frame1.png"), 4, 3, 1);
    image::RgbImage::from_pixel(4, 3, image::Rgb([100, 100, 100]))
        .save(d.join("frame3.jpg"))
        .unwrap();
    std::fs::copy(d.join("frame3.jpg"), d.join("frame4.JpEg")).unwrap();
    std::fs::write(d.join("notes.txt"), "not a frame").unwrap();
    std::fs::write(d.join("frame0.bmp"), "not read either").unwrap();
    std::fs::create_dir(d.join("frame5.png")).unwrap();

    let mut s = ImageDirSource::open(d, 20.0).unwrap();
    assert_eq!((s.dimensions(), s.frame_count(), s.fps()), ((4, 3), 5, 20.0));
    let names: Vec<_> = (0..5)
        .map(|k| s.name(k).unwrap().to_str().unwrap().to_owned())
        .collect();
    assert_eq!(
        names,
        ["frame1.png", "frame2.PNG", "frame3.jpg", "frame4.JpEg", "frame10.png"]
    );
    assert_eq!(s.name(5), None);
    assert_eq!(s.path(1), Some(d.join("frame2.PNG").as_path()));
    let events = drain(&mut s, 10);
    assert_eq!(events.len(), 5);
    for (k, (e, v)) in events.iter().zip([1u8, 2, 100, 100, 10]).enumerate() {
        let Event::Frame { index, t_s, size, rgb } = e else {
            panic!("{e:?}")
        };
        assert_eq!((*index, *t_s, *size), (k as u64, k as f64 / 20.0, (4, 3)));
        let want = if v == 100 { [100, 100, 100] } else { [v, v / 2, 255 - v] };
        // JPEG is lossy: a flat grey comes back within a level or two.
        assert!(rgb.chunks(3).all(|p| max_diff(p, &want) <= 2), "frame {k}: {rgb:?}");
    }
}

#[test]
fn image_dir_converts_grey_alpha_and_16_bit_to_rgb() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    image::GrayImage::from_pixel(2, 2, image::Luma([77]))
        .save(d.join("a.png"))
        .unwrap();
    image::GrayAlphaImage::from_pixel(2, 2, image::LumaA([66, 0]))
        .save(d.join("b.png"))
        .unwrap();
    image::RgbaImage::from_pixel(2, 2, image::Rgba([1, 2, 3, 4]))
        .save(d.join("c.png"))
        .unwrap();
    image::ImageBuffer::<image::Rgb<u16>, _>::from_pixel(2, 2, image::Rgb([65535, 32896, 0]))
        .save(d.join("d.png"))
        .unwrap();
    image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(2, 2, image::Luma([257 * 9]))
        .save(d.join("e.png"))
        .unwrap();
    let events = drain(&mut ImageDirSource::open(d, 1.0).unwrap(), 10);
    let want = [[77, 77, 77], [66, 66, 66], [1, 2, 3], [255, 128, 0], [9, 9, 9]];
    assert_eq!(events.len(), want.len());
    for (e, want) in events.iter().zip(want) {
        let Event::Frame { rgb, .. } = e else { panic!("{e:?}") };
        assert_eq!(rgb, &want.repeat(4));
    }
}

#[test]
fn image_dir_skips_a_corrupt_file_and_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    save_rgb(&d.join("f1.png"), 4, 3, 1);
    std::fs::write(d.join("f2.png"), b"\x89PNG\r\n\x1a\n truncated").unwrap();
    save_rgb(&d.join("f3.png"), 4, 3, 3);
    save_rgb(&d.join("f4.png"), 6, 5, 4);
    let events = drain(&mut ImageDirSource::open(d, 10.0).unwrap(), 10);
    assert_eq!(events.len(), 4);
    let Event::Bad(b) = &events[1] else {
        panic!("{events:?}")
    };
    assert_eq!((b.index, b.t_s), (1, Some(0.1)));
    assert!(b.reason.contains("f2.png: "), "{}", b.reason);
    assert!(
        b.reason.len() > d.join("f2.png").to_string_lossy().len() + 4,
        "no decoder message: {}",
        b.reason
    );
    assert!(matches!(
        &events[2],
        Event::Frame {
            index: 2,
            size: (4, 3),
            ..
        }
    ));
    // A frame of another size is delivered as it is.
    assert!(matches!(
        &events[3],
        Event::Frame {
            index: 3,
            size: (6, 5),
            ..
        }
    ));

    // The first file corrupt: the size is the next one's, and frame 0 is the bad frame.
    std::fs::write(d.join("f0.jpg"), b"\xff\xd8\xff garbage").unwrap();
    let mut s = ImageDirSource::open(d, 10.0).unwrap();
    assert_eq!(s.dimensions(), (4, 3));
    let events = drain(&mut s, 10);
    assert!(
        matches!(&events[0], Event::Bad(b) if b.index == 0 && b.reason.contains("f0.jpg")),
        "{events:?}"
    );
    assert!(matches!(&events[1], Event::Frame { index: 1, .. }));
    assert_eq!(events.len(), 5);

    // Removed after opening: a bad frame too.
    let mut s = ImageDirSource::open(d, 10.0).unwrap();
    std::fs::remove_file(d.join("f1.png")).unwrap();
    let events = drain(&mut s, 10);
    assert!(
        matches!(&events[1], Event::Bad(b) if b.reason.contains("f1.png")),
        "{events:?}"
    );
}

#[test]
fn image_dir_turns_a_jpeg_the_decoder_panics_on_into_a_bad_frame() {
    // Found by fuzzing: a corrupt JPEG that trips an assertion of image's JPEG decoder.
    let crash = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fuzz/regressions/image/crash-jpeg-zune-upsampler-avx2-assert-scratch-space");
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    save_rgb(&d.join("f1.png"), 4, 3, 1);
    std::fs::copy(&crash, d.join("f2.jpg")).unwrap();
    save_rgb(&d.join("f3.png"), 4, 3, 3);
    let events = drain(&mut ImageDirSource::open(d, 10.0).unwrap(), 10);
    assert_eq!(events.len(), 3, "{events:?}");
    assert!(
        matches!(&events[1], Event::Bad(b) if b.index == 1 && b.reason.contains("f2.jpg: corrupt image")),
        "{events:?}"
    );
    assert!(matches!(&events[2], Event::Frame { index: 2, .. }));
}

#[test]
fn image_dir_refuses_what_is_not_a_directory_of_images() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let msg = |r: Result<ImageDirSource, Error>| r.unwrap_err().to_string();
    let e = msg(ImageDirSource::open(d, 10.0));
    assert!(e.contains(&d.display().to_string()) && e.contains("no image"), "{e}");
    std::fs::write(d.join("x.txt"), "").unwrap();
    assert!(msg(ImageDirSource::open(d, 10.0)).contains("no image"));
    let e = msg(ImageDirSource::open(d.join("missing"), 10.0));
    assert!(e.contains("missing") && e.contains("does not exist"), "{e}");
    let e = msg(ImageDirSource::open(d.join("x.txt"), 10.0));
    assert!(e.contains("x.txt") && e.contains("not a directory"), "{e}");
    std::fs::write(d.join("bad.png"), "not a png").unwrap();
    let e = msg(ImageDirSource::open(d, 10.0));
    assert!(
        e.contains("none of its 1 images decodes") && e.contains("bad.png"),
        "{e}"
    );
    save_rgb(&d.join("good.png"), 1, 1, 0);
    assert!(msg(ImageDirSource::open(d, 0.0)).contains("invalid fps 0"));
    assert!(msg(ImageDirSource::open(d, f64::NAN)).contains("invalid fps"));
}
