//! Harnesses of the parsers in `sflm-io`: NMEA, gpsd reports, Y4M, valve frames, URIs, images.
//!
//! Each takes the fuzzer's bytes, drives the product's public API the way the product does, and
//! panics only when a property the API promises fails; the API itself must not panic. This file
//! is also compiled into `crates/sflm-io/tests/fuzz_corpus.rs`, which replays the corpus and the
//! regressions through the same functions, so it uses only `sflm-io`, `sflm-control`, `image`
//! and the standard library.

use sflm_control::{BadFrame, FrameSource, SensorEvent};
use sflm_io::gpsd::GpsdDecoder;
use sflm_io::nmea::{self, Sentence};
use sflm_io::valves::{self, MAX_FRAME_LEN, MIN_FRAME_LEN, StreamDecoder, ValveFrame};
use sflm_io::{GpsLimits, MAX_PIXELS, MAX_SIDE_PX, NmeaDecoder, Y4mSource};

/// Most frames read from one Y4M input: past a few frames the reader does nothing new.
pub const Y4M_MAX_FRAMES: usize = 64;

/// Most pixels of an image the image harness decodes, of those the product accepts. The product
/// sizes its buffers from the header (up to [`MAX_PIXELS`], 64 Mpx) before the pixels are
/// decoded; a 60-byte file claiming 8192 × 8192 would spend each run zeroing 700 MB and teach
/// the fuzzer nothing a 256 × 256 one does not. Headers the product refuses are still fed.
pub const IMAGE_MAX_PIXELS: u64 = 1 << 16;

/// Where to cut an input in two for the chunking properties: the same bytes fed in two pieces
/// must decode as in one, whatever the cut. Taken from the input itself so a replay repeats it.
fn cut(data: &[u8]) -> usize {
    let h = data
        .iter()
        .fold(0usize, |h, &b| h.wrapping_mul(31).wrapping_add(usize::from(b)));
    if data.is_empty() { 0 } else { h % (data.len() + 1) }
}

/// What a reading passed on by a GPS decoder must satisfy.
fn check_reading(e: &SensorEvent, limits: &GpsLimits) {
    if let SensorEvent::Reading(r) = e {
        let v = r.speed_mps.expect("a GPS reading has a speed");
        assert!(v.is_finite() && (0.0..=limits.max_speed_mps).contains(&v), "speed {v}");
        assert_eq!(r.odometer_m, None);
    }
}

/// `run` on the input in one piece and in two (cut at [`cut`]), which must give the same; what
/// it gave.
fn same_in_two_pieces<T: PartialEq + std::fmt::Debug>(data: &[u8], run: impl Fn(&[&[u8]]) -> T) -> T {
    let whole = run(&[data]);
    let (a, b) = data.split_at(cut(data));
    assert_eq!(whole, run(&[a, b]), "cut at {}", a.len());
    whole
}

/// A GPS decoder's `push`: bytes received at a time, events out.
type Push<D> = fn(&mut D, &[u8], f64, &mut dyn FnMut(SensorEvent));
/// A GPS decoder's `end_of_input`.
type End<D> = fn(&mut D, f64, &mut dyn FnMut(SensorEvent));

/// A GPS decoder made by `new` fed the input in one piece and in two (each piece `push`ed at
/// 1 s, then `end` if the decoder has one): the same events either way, every reading
/// plausible under the default limits.
fn check_gps_decoder<D>(data: &[u8], new: fn(GpsLimits) -> D, push: Push<D>, end: Option<End<D>>) {
    let limits = GpsLimits::default();
    let run = |pieces: &[&[u8]]| {
        let mut decoder = new(limits);
        let mut events = Vec::new();
        for piece in pieces {
            push(&mut decoder, piece, 1.0, &mut |e| events.push(e));
        }
        if let Some(end) = end {
            end(&mut decoder, 1.0, &mut |e| events.push(e));
        }
        events
    };
    for e in &same_in_two_pieces(data, run) {
        check_reading(e, &limits);
    }
}

/// `nmea::parse` on every line and on the whole input; `NmeaDecoder` on the input in one piece
/// and in two, which must give the same events.
pub fn nmea(data: &[u8]) {
    for line in data.split(|&b| b == b'\n').chain([data]) {
        match nmea::parse(line) {
            Ok(Sentence::Rmc(r)) => {
                let in_range =
                    |v: Option<f64>, lo: f64, hi: f64| v.is_none_or(|v| v.is_finite() && (lo..=hi).contains(&v));
                assert!(in_range(r.utc_s, 0.0, 86_401.0), "{r:?}");
                assert!(in_range(r.lat_deg, -90.0, 90.0), "{r:?}");
                assert!(in_range(r.lon_deg, -180.0, 180.0), "{r:?}");
                assert!(in_range(r.speed_knots, 0.0, 9999.0), "{r:?}");
                assert!(in_range(r.course_deg, 0.0, 360.0), "{r:?}");
            }
            Ok(Sentence::Vtg(v)) => {
                assert!(v.speed_mps().is_none_or(|s| s.is_finite() && s >= 0.0), "{v:?}");
            }
            Ok(Sentence::Gga(g)) => assert!(g.quality <= 8, "{g:?}"),
            Ok(_) | Err(_) => {}
        }
    }
    check_gps_decoder(
        data,
        NmeaDecoder::new,
        NmeaDecoder::push,
        Some(NmeaDecoder::end_of_input),
    );
}

/// `GpsdDecoder` on the input in one piece and in two, which must give the same events.
pub fn gpsd(data: &[u8]) {
    check_gps_decoder(data, GpsdDecoder::new, GpsdDecoder::push, None);
}

/// `Y4mSource::new` over the input, then `next_frame` until the end, an error that ends the
/// stream, or [`Y4M_MAX_FRAMES`]; a [`BadFrame`] is skipped as the controller skips it.
///
/// No dimension cap is needed here: the reader refuses a side above `MAX_SIDE_PX` or more than
/// `MAX_PIXELS` pixels, and its frame buffer grows only as a frame's bytes arrive, so what it
/// allocates is bounded by the input's length.
pub fn y4m(data: &[u8]) {
    let Ok(mut source) = Y4mSource::new(std::io::Cursor::new(data), "fuzz".into()) else {
        return;
    };
    let (w, h) = source.dimensions();
    assert!((1..=MAX_SIDE_PX).contains(&w) && (1..=MAX_SIDE_PX).contains(&h) && w * h <= MAX_PIXELS);
    if source.fps().is_none() {
        // Without a rate the reader refuses to start; the product then needs `--fps`.
        source.set_fps(25.0).expect("25 fps is in range");
    }
    let mut last_index = None;
    for _ in 0..Y4M_MAX_FRAMES {
        match source.next_frame() {
            Ok(None) => break,
            Ok(Some(f)) => {
                assert_eq!((f.width_px, f.height_px), (w, h));
                assert!(f.rgb.len() >= 3 * w * h);
                assert!(
                    last_index.is_none_or(|i| f.index > i),
                    "index {} after {last_index:?}",
                    f.index
                );
                assert!(f.t_s.is_finite() && f.t_s >= 0.0);
                last_index = Some(f.index);
            }
            Err(e) if e.is::<BadFrame>() => {}
            Err(_) => break,
        }
    }
}

/// `valves::decode` on the input (a frame it accepts re-encodes to the same bytes), then
/// `StreamDecoder::feed` on it in one piece and in two: the same frames, each of which decodes
/// back from its own encoding, and every byte accounted for as skipped, in a frame or pending.
pub fn valves(data: &[u8]) {
    if let Ok(frame) = valves::decode(data) {
        assert_eq!(frame.encode().as_bytes(), data);
    }
    let run = |pieces: &[&[u8]]| {
        let mut decoder = StreamDecoder::new();
        let mut frames: Vec<ValveFrame> = Vec::new();
        for piece in pieces {
            decoder.feed(piece, |f| frames.push(f));
        }
        (
            frames,
            decoder.skipped_bytes(),
            decoder.rejected(),
            decoder.pending(),
            decoder.frames(),
        )
    };
    let (frames, skipped, _, pending, count) = same_in_two_pieces(data, run);
    assert_eq!(count, frames.len() as u64);
    assert!(pending < MAX_FRAME_LEN);
    let mut framed = 0;
    for f in &frames {
        let bytes = f.encode();
        assert!((MIN_FRAME_LEN..=MAX_FRAME_LEN).contains(&bytes.len()));
        assert_eq!(valves::decode(&bytes), Ok(*f));
        framed += bytes.len() as u64;
    }
    assert_eq!(skipped + framed + pending as u64, data.len() as u64);
}

/// The URI parsers of `sflm-io` on the input as text (`--output`, GPS, `v4l2:`, `encoder:`).
pub fn uris(text: &str) {
    if let Ok(uri) = sflm_io::parse_output_uri(text) {
        // The short name of an output is printed in every message about it.
        let _ = uri.to_string();
    }
    if let Ok(uri) = sflm_io::parse_gps_uri(text) {
        assert!((0.1..=100.0).contains(&uri.limits.max_accel_mps2), "{uri:?}");
        let _ = uri.to_string();
    }
    if let Ok(uri) = sflm_io::v4l2::V4l2Uri::parse(text) {
        assert!((16..=8192).contains(&uri.width_px) && uri.width_px % 2 == 0, "{uri:?}");
        assert!((16..=8192).contains(&uri.height_px), "{uri:?}");
    }
    if let Ok(config) = sflm_io::EncoderConfig::parse(text) {
        assert!(config.ticks_per_m.is_finite() && config.ticks_per_m > 0.0, "{config:?}");
        // A counter for the parsed configuration is what the encoder's thread makes first.
        let _ = sflm_io::TickCounter::for_config(&config);
    }
}

/// `decode_frame_bytes` (the image directory's decoding) on the input, once its header is known
/// to need no more than [`IMAGE_MAX_PIXELS`].
pub fn image(data: &[u8]) {
    let dims = image::ImageReader::new(std::io::Cursor::new(data))
        .with_guessed_format()
        .ok()
        .and_then(|r| r.into_dimensions().ok());
    if let Some((w, h)) = dims {
        let accepted = (1..=MAX_SIDE_PX as u32).contains(&w)
            && (1..=MAX_SIDE_PX as u32).contains(&h)
            && u64::from(w) * u64::from(h) <= MAX_PIXELS as u64;
        if accepted && u64::from(w) * u64::from(h) > IMAGE_MAX_PIXELS {
            return;
        }
    }
    let (mut raw, mut rgb) = (Vec::new(), Vec::new());
    if let Ok((w, h)) = sflm_io::decode_frame_bytes(data, "fuzz", &mut raw, &mut rgb) {
        assert!((1..=MAX_SIDE_PX).contains(&w) && (1..=MAX_SIDE_PX).contains(&h) && w * h <= MAX_PIXELS);
        assert_eq!(rgb.len(), 3 * w * h);
    }
}
