//! Nozzle outputs against real counterparts: a pseudo-terminal for the serial port, a UDP
//! socket on the loopback, and the frame decoder fuzzed with proptest.

use std::io::Read;
use std::net::UdpSocket;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use proptest::prelude::*;
use sflm_control::NozzleSink;
use sflm_io::valves::{
    CsvSink, FrameError, FrameMode, FrameScheduler, GpioSink, LineOutput, MAX_FRAME_LEN, OutputError, OutputUri, START,
    StreamDecoder, TerminalSink, UdpSink, ValveFrame, crc16, decode, open_output, parse_output_uri,
};

// ---------------------------------------------------------------------------------------------
// A reference encoder, written independently of the library: the CRC as textbook long division
// of the message (its first 16 bits inverted, for the 0xFFFF initial value) followed by 16 zero
// bits, by the generator 0x11021.

fn reference_crc(message: &[u8]) -> u16 {
    assert!(message.len() >= 2);
    let mut bits: Vec<u8> = Vec::new();
    for (i, &b) in message.iter().enumerate() {
        let b = if i < 2 { b ^ 0xFF } else { b };
        bits.extend((0..8).rev().map(|k| (b >> k) & 1));
    }
    bits.extend([0; 16]);
    let generator: Vec<u8> = (0..17).rev().map(|k| ((0x11021u32 >> k) & 1) as u8).collect();
    for i in 0..bits.len() - 16 {
        if bits[i] == 1 {
            for (j, g) in generator.iter().enumerate() {
                bits[i + j] ^= g;
            }
        }
    }
    bits[bits.len() - 16..]
        .iter()
        .fold(0u16, |r, &b| (r << 1) | u16::from(b))
}

/// The bytes of a frame: start, seq, count, mode, payload, CRC high byte first.
fn reference_frame(seq: u8, nozzles: u8, mode: u8, payload: &[u8]) -> Vec<u8> {
    let mut f = vec![0xA5, seq, nozzles, mode];
    f.extend_from_slice(payload);
    let crc = reference_crc(&f[1..]);
    f.push((crc >> 8) as u8);
    f.push(crc as u8);
    f
}

fn mask_frame(seq: u8, nozzles: u8, mask: u64) -> Vec<u8> {
    let n = usize::from(nozzles).div_ceil(8);
    reference_frame(seq, nozzles, 0x00, &mask.to_le_bytes()[..n])
}

/// The frames a naive scan finds: at each position, a frame if the bytes there decode as one
/// (the length read from the header), else the next position; it stops where a frame that the
/// header allows could still be arriving.
fn naive_scan(bytes: &[u8]) -> Vec<ValveFrame> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let rest = &bytes[i..];
        if rest[0] != START {
            i += 1;
            continue;
        }
        if rest.len() < 3 {
            break;
        }
        let count = usize::from(rest[2]);
        if !(1..=64).contains(&count) {
            i += 1;
            continue;
        }
        if rest.len() < 4 {
            break;
        }
        let len = match rest[3] {
            0 => 4 + count.div_ceil(8) + 2,
            1 => 4 + count + 2,
            _ => {
                i += 1;
                continue;
            }
        };
        if rest.len() < len {
            break;
        }
        match decode(&rest[..len]) {
            Ok(f) => {
                out.push(f);
                i += len;
            }
            Err(_) => i += 1,
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// The frame

#[test]
fn the_crc_is_ccitt_false_and_agrees_with_long_division() {
    assert_eq!(crc16(b"123456789"), 0x29B1);
    assert_eq!(reference_crc(b"123456789"), 0x29B1);
}

#[test]
fn the_worked_examples_of_the_doc_encode_byte_for_byte() {
    // docs/VALVES.md: 6 nozzles, sequence 42, nozzles 1, 3, 4, 6 open.
    let f = ValveFrame::mask(42, 6, 0b10_1101).unwrap();
    assert_eq!(f.encode().as_bytes(), [0xA5, 0x2A, 0x06, 0x00, 0x2D, 0x9C, 0x4A]);
    // 3 PWM nozzles at 0, 128 and 255.
    let f = ValveFrame::duty(7, &[0, 128, 255]).unwrap();
    assert_eq!(
        f.encode().as_bytes(),
        [0xA5, 0x07, 0x03, 0x01, 0x00, 0x80, 0xFF, 0x5B, 0x5F]
    );
    assert_eq!(decode(&f.encode()).unwrap(), f);
}

#[test]
fn frame_lengths_span_one_to_sixty_four_nozzles() {
    let one = ValveFrame::mask(0, 1, 1).unwrap().encode();
    assert_eq!(one.len(), 7);
    let full = ValveFrame::mask(0, 64, u64::MAX).unwrap().encode();
    assert_eq!(full.as_bytes(), mask_frame(0, 64, u64::MAX));
    assert_eq!(ValveFrame::duty(0, &[9; 64]).unwrap().encode().len(), MAX_FRAME_LEN);
    assert_eq!(
        ValveFrame::mask(0, 9, 0x100).unwrap().encode().as_bytes(),
        mask_frame(0, 9, 0x100)
    );
}

#[test]
fn frames_that_cannot_exist_are_refused_with_what_was_wrong() {
    assert_eq!(ValveFrame::mask(0, 0, 0), Err(FrameError::Nozzles { count: 0 }));
    assert_eq!(ValveFrame::duty(0, &[0; 65]), Err(FrameError::Nozzles { count: 65 }));
    assert_eq!(
        ValveFrame::mask(0, 6, 0x40),
        Err(FrameError::UnusedBits { nozzles: 6, mask: 0x40 })
    );
    let good = mask_frame(1, 6, 0x3F);
    assert_eq!(decode(&[]), Err(FrameError::Short { len: 0, needed: 7 }));
    assert_eq!(decode(&good[..5]), Err(FrameError::Short { len: 5, needed: 7 }));
    let mut long = good.clone();
    long.push(0);
    assert_eq!(decode(&long), Err(FrameError::Long { len: 8, expected: 7 }));
    assert_eq!(decode(&[0x5A]), Err(FrameError::Start { found: 0x5A }));
    assert_eq!(decode(&[START, 0, 0]), Err(FrameError::Nozzles { count: 0 }));
    assert_eq!(decode(&[START, 0, 1, 7]), Err(FrameError::Mode { mode: 7 }));
    // Bits beyond the last nozzle, with a correct checksum.
    assert_eq!(
        decode(&mask_frame(1, 6, 0x7F)),
        Err(FrameError::UnusedBits { nozzles: 6, mask: 0x7F })
    );
    let mut bad = good;
    bad[4] ^= 0x01;
    let e = decode(&bad).unwrap_err();
    assert!(matches!(e, FrameError::Checksum { .. }), "{e:?}");
    assert!(e.to_string().contains("CRC-16/CCITT-FALSE"), "{e}");
}

#[test]
fn states_become_mask_bits_at_half_duty_and_duty_bytes_rounded() {
    let states = [0.0, 0.49, 0.5, 1.0, f32::NAN, -1.0, 2.0, 0.3];
    let m = ValveFrame::from_states(3, FrameMode::Mask, &states).unwrap();
    assert_eq!(m.mask_bits(), Some(0b0100_1100));
    let d = ValveFrame::from_states(3, FrameMode::Duty, &states).unwrap();
    assert_eq!(d.duties(), Some(&[0, 125, 128, 255, 0, 0, 255, 77][..]));
    assert_eq!(
        (d.duty_of(3), d.duty_of(8), m.duty_of(2), m.duty_of(1)),
        (255, 0, 255, 0)
    );
}

#[test]
fn the_stream_decoder_resynchronises_after_garbage_and_false_starts() {
    let a = mask_frame(1, 4, 0b1010);
    let b = reference_frame(2, 2, 1, &[10, 250]);
    let mut stream = vec![0x00, 0xFF, START, START, 0x00];
    stream.extend(&a);
    // A false start claiming 64 duties swallows frame b: b is found when the 70 bytes fail.
    stream.extend([START, 0x00, 64, 1]);
    stream.extend(&b);
    stream.extend([0x11; 80]);
    // A corrupt copy of a, then b whole.
    let mut corrupt = a.clone();
    corrupt[4] ^= 0xFF;
    stream.extend(&corrupt);
    stream.extend(&b);
    let mut d = StreamDecoder::new();
    let mut got = Vec::new();
    for chunk in stream.chunks(3) {
        d.feed(chunk, |f| got.push(f));
    }
    let (fa, fb) = (decode(&a).unwrap(), decode(&b).unwrap());
    assert_eq!(got, [fa, fb, fb]);
    assert_eq!(got, naive_scan(&stream));
    assert_eq!(d.frames(), 3);
    assert_eq!(d.rejected(), 2);
    assert_eq!(d.pending(), 0);
    assert_eq!(d.skipped_bytes() as usize, stream.len() - a.len() - 2 * b.len());
}

fn arb_frame() -> impl Strategy<Value = ValveFrame> {
    (
        any::<u8>(),
        1usize..=64,
        any::<bool>(),
        any::<u64>(),
        proptest::collection::vec(any::<u8>(), 64),
    )
        .prop_map(|(seq, n, duty, mask, duties)| {
            if duty {
                ValveFrame::duty(seq, &duties[..n]).unwrap()
            } else {
                let used = if n == 64 { u64::MAX } else { (1 << n) - 1 };
                ValveFrame::mask(seq, n, mask & used).unwrap()
            }
        })
}

/// Garbage, frames and corrupted frames, as a line might carry them.
fn arb_stream() -> impl Strategy<Value = Vec<u8>> {
    let piece = prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..12),
        arb_frame().prop_map(|f| f.encode().to_vec()),
        (arb_frame(), any::<usize>(), 1u8..=255).prop_map(|(f, i, x)| {
            let mut b = f.encode().to_vec();
            let i = i % b.len();
            b[i] ^= x;
            b
        }),
        Just(vec![START]),
    ];
    proptest::collection::vec(piece, 0..12).prop_map(|v| v.concat())
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_make_the_decoders_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let _ = decode(&bytes);
        let mut d = StreamDecoder::new();
        let mut n = 0;
        d.feed(&bytes, |_| n += 1);
        prop_assert!(d.pending() < MAX_FRAME_LEN);
    }

    #[test]
    fn the_stream_decoder_finds_what_a_naive_scan_finds(stream in arb_stream(), chunk in 1usize..80) {
        let mut d = StreamDecoder::new();
        let mut got = Vec::new();
        for c in stream.chunks(chunk) {
            d.feed(c, |f| got.push(f));
        }
        prop_assert_eq!(got, naive_scan(&stream));
    }

    #[test]
    fn encode_then_decode_gives_the_frame_back(f in arb_frame()) {
        let bytes = f.encode();
        prop_assert_eq!(bytes.len(), f.encoded_len());
        prop_assert_eq!(decode(&bytes), Ok(f));
        // The reference encoder writes the same bytes.
        let payload = &bytes[4..bytes.len() - 2];
        prop_assert_eq!(bytes.to_vec(), reference_frame(f.seq(), f.nozzles() as u8, f.mode().byte(), payload));
        // A frame after garbage without start bytes is found.
        let mut stream = vec![0x00, 0x5A, 0xFF];
        stream.extend_from_slice(&bytes);
        let mut got = Vec::new();
        StreamDecoder::new().feed(&stream, |g| got.push(g));
        prop_assert_eq!(got, vec![f]);
    }

    #[test]
    fn any_single_byte_corruption_is_detected(f in arb_frame(), at in any::<usize>(), x in 1u8..=255) {
        let mut bytes = f.encode().to_vec();
        let at = at % bytes.len();
        bytes[at] ^= x;
        prop_assert!(decode(&bytes).is_err(), "byte {} ^ {:#04x} of {:02X?} passed", at, x, bytes);
    }
}

// ---------------------------------------------------------------------------------------------
// When frames are sent

/// A call of the loop: `t_s` and the states of 4 nozzles.
type Call = (f64, [f32; 4]);

/// 5 ms ticks `0 ..= end_k`, with nozzle states for each.
fn ticks(end_k: usize, states: impl Fn(usize) -> [f32; 4]) -> Vec<Call> {
    (0..=end_k).map(|k| (k as f64 * 0.005, states(k))).collect()
}

/// The drive used for the serial and UDP tests, and the frames it must produce: nozzle 2 opens at
/// tick 7 (35 ms), nozzles 3 and 4 at tick 60, everything closes at tick 61, heartbeats of 100 ms
/// (20 ticks) since the last frame in between.
fn drive() -> (Vec<Call>, Vec<(u8, u64)>) {
    let steps = ticks(100, |k| match k {
        0..7 => [0.0; 4],
        7..60 => [0.0, 1.0, 0.0, 0.0],
        60 => [0.0, 1.0, 1.0, 0.7],
        _ => [0.0, 0.2, 0.0, 0.0],
    });
    // (sequence number, mask) of every frame: ticks 0, 7, 27, 47, 60, 61, 81 (101 is past the end).
    let frames = vec![
        (0, 0b0000), // tick 0: first call
        (1, 0b0010), // tick 7: change
        (2, 0b0010), // tick 27: heartbeat
        (3, 0b0010), // tick 47: heartbeat
        (4, 0b1110), // tick 60: change (0.7 is on)
        (5, 0b0000), // tick 61: change (0.2 is off)
        (6, 0b0000), // tick 81: heartbeat
    ];
    (steps, frames)
}

#[test]
fn frames_go_out_on_change_and_at_the_heartbeat_only() {
    let (steps, frames) = drive();
    let mut s = FrameScheduler::new("test", 4, FrameMode::Mask, 0.1).unwrap();
    let mut sent = Vec::new();
    for (t, st) in &steps {
        if let Some(f) = s.poll("test", *t, st).unwrap() {
            let f = decode(&f).unwrap();
            sent.push((f.seq(), f.mask_bits().unwrap()));
        }
    }
    assert_eq!(sent, frames);
    // A change of duty that the mask does not show sends nothing.
    assert!(s.poll("test", 0.45, &[0.0, 0.3, 0.0, 0.0]).unwrap().is_none());
    // Time going back, or not a number, is a heartbeat.
    assert!(s.poll("test", 0.1, &[0.0, 0.3, 0.0, 0.0]).unwrap().is_some());
    assert!(s.poll("test", f64::NAN, &[0.0, 0.3, 0.0, 0.0]).unwrap().is_some());
    // Sequence numbers wrap.
    let mut s = FrameScheduler::new("test", 1, FrameMode::Duty, 0.1).unwrap();
    let seqs: Vec<u8> = (0..300)
        .map(|k| {
            decode(&s.poll("test", k as f64 * 0.1, &[0.5]).unwrap().unwrap())
                .unwrap()
                .seq()
        })
        .collect();
    assert_eq!((seqs[255], seqs[256], seqs[299]), (255, 0, 43));
    let e = s.poll("test", 40.0, &[0.5, 0.5]).unwrap_err();
    assert_eq!(e.to_string(), "test: 2 nozzle states (expected 1, as opened)");
    let e = FrameScheduler::new("serial:/dev/x", 4, FrameMode::Mask, 0.0).unwrap_err();
    assert_eq!(
        e.to_string(),
        "output \"serial:/dev/x\": invalid heartbeat_ms \"0\" (expected 1 ..= 60000 ms)"
    );
}

// ---------------------------------------------------------------------------------------------
// Serial: a pseudo-terminal pair. The sink opens the slave by its path as it would a USB adapter;
// the test reads the master.

#[cfg(unix)]
mod serial {
    use super::*;
    use serialport::{SerialPort, TTYPort};
    use sflm_io::valves::SerialSink;

    fn read_all(master: &mut TTYPort, n: usize) -> Vec<u8> {
        master.set_timeout(Duration::from_secs(5)).unwrap();
        let mut buf = vec![0; n];
        master.read_exact(&mut buf).unwrap();
        buf
    }

    fn assert_nothing_more(master: &mut TTYPort) {
        master.set_timeout(Duration::from_millis(100)).unwrap();
        let mut b = [0; 16];
        match master.read(&mut b) {
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            other => panic!("expected no more bytes, got {other:?} {b:02X?}"),
        }
    }

    #[test]
    fn a_serial_board_receives_every_frame_byte_for_byte() {
        let (mut master, slave) = TTYPort::pair().unwrap();
        let path = slave.name().unwrap();
        let mut sink = SerialSink::open(
            &path,
            115_200,
            FrameScheduler::new("s", 4, FrameMode::Mask, 0.1).unwrap(),
        )
        .unwrap();
        drop(slave);
        assert_eq!(sink.name(), format!("serial:{path}"));
        let (steps, frames) = drive();
        for (t, s) in &steps {
            sink.apply(*t, s).unwrap();
        }
        let want: Vec<u8> = frames.iter().flat_map(|&(seq, m)| mask_frame(seq, 4, m)).collect();
        assert_eq!(want.len(), 7 * 7);
        let got = read_all(&mut master, want.len());
        assert_eq!(got, want, "{got:02X?}");
        assert_nothing_more(&mut master);
    }

    #[test]
    fn a_serial_board_receives_duties_including_bytes_a_terminal_would_translate() {
        let (mut master, slave) = TTYPort::pair().unwrap();
        let path = slave.name().unwrap();
        let mut sink =
            SerialSink::open(&path, 9600, FrameScheduler::new("s", 3, FrameMode::Duty, 0.05).unwrap()).unwrap();
        drop(slave);
        // 0x0A, 0x0D, 0x11, 0x13: newline, carriage return, XON, XOFF must pass untouched.
        let duties = [[10.0 / 255.0, 13.0 / 255.0, 0.0], [17.0 / 255.0, 19.0 / 255.0, 1.0]];
        sink.apply(0.0, &duties[0]).unwrap();
        sink.apply(0.01, &duties[0]).unwrap();
        sink.apply(0.02, &duties[1]).unwrap();
        sink.apply(0.07, &duties[1]).unwrap();
        let want = [
            reference_frame(0, 3, 1, &[0x0A, 0x0D, 0x00]),
            reference_frame(1, 3, 1, &[0x11, 0x13, 0xFF]),
            reference_frame(2, 3, 1, &[0x11, 0x13, 0xFF]),
        ]
        .concat();
        assert_eq!(read_all(&mut master, want.len()), want);
        assert_nothing_more(&mut master);
    }

    #[test]
    fn a_closed_far_end_is_a_write_error_naming_the_port() {
        let (master, slave) = TTYPort::pair().unwrap();
        let path = slave.name().unwrap();
        let mut sink = SerialSink::open(
            &path,
            115_200,
            FrameScheduler::new("s", 2, FrameMode::Mask, 0.1).unwrap(),
        )
        .unwrap();
        drop(slave);
        sink.apply(0.0, &[1.0, 0.0]).unwrap();
        drop(master);
        let e = sink.apply(0.005, &[1.0, 1.0]).unwrap_err();
        let text = e.to_string();
        assert!(text.starts_with(&format!("serial:{path}: write failed: ")), "{text}");
        let e = e.downcast::<OutputError>().unwrap();
        assert!(matches!(*e, OutputError::Write { .. }), "{e:?}");
        // It stays an error, and a frame is due again at the next call.
        assert!(sink.apply(0.006, &[1.0, 1.0]).is_err());
    }

    #[test]
    fn a_missing_port_is_an_open_error_naming_it() {
        let uri = parse_output_uri("serial:/dev/sflm-no-such-port?baud=9600").unwrap();
        let e = open_output(&uri, 4).err().unwrap();
        assert!(
            e.to_string()
                .starts_with("serial:/dev/sflm-no-such-port: cannot open: "),
            "{e}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// UDP on the loopback

#[test]
fn a_udp_board_receives_one_datagram_per_frame_byte_for_byte() {
    let board = UdpSocket::bind("127.0.0.1:0").unwrap();
    board.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let uri = parse_output_uri(&format!("udp:{}?heartbeat_ms=100", board.local_addr().unwrap())).unwrap();
    let mut sink = open_output(&uri, 4).unwrap();
    let (steps, frames) = drive();
    for (t, s) in &steps {
        sink.apply(*t, s).unwrap();
    }
    let mut buf = [0; 256];
    for &(seq, m) in &frames {
        let n = board.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], mask_frame(seq, 4, m), "frame {seq}");
    }
    board.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
    let e = board.recv(&mut buf).unwrap_err();
    assert!(
        matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut),
        "{e}"
    );
}

#[test]
fn a_udp_board_that_is_not_listening_is_not_an_error() {
    // A port just freed: nothing listens there.
    let port = UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let mut sink = UdpSink::open(
        &port.to_string(),
        FrameScheduler::new("u", 2, FrameMode::Duty, 0.01).unwrap(),
    )
    .unwrap();
    for k in 0..5 {
        sink.apply(k as f64 * 0.02, &[0.5, 1.0]).unwrap();
    }
    assert_eq!(sink.target(), port);
}

// ---------------------------------------------------------------------------------------------
// GPIO: the logic above the lines, through a recording `LineOutput`

#[derive(Debug, Clone, Default)]
struct Recorder {
    calls: Arc<Mutex<Vec<Vec<bool>>>>,
    fail: bool,
}

impl LineOutput for Recorder {
    fn set_lines(&mut self, active: &[bool]) -> std::io::Result<()> {
        if self.fail {
            return Err(std::io::Error::other("line request revoked"));
        }
        self.calls.lock().unwrap().push(active.to_vec());
        Ok(())
    }
}

#[test]
fn gpio_lines_follow_the_states_on_change_and_close_when_dropped() {
    let rec = Recorder::default();
    let calls = rec.calls.clone();
    let mut sink = GpioSink::new("gpio:gpiochip0".into(), rec, 3).unwrap();
    sink.apply(0.0, &[0.0, 0.0, 0.0]).unwrap();
    sink.apply(0.005, &[0.0, 0.0, 0.0]).unwrap();
    sink.apply(5.0, &[0.0, 0.0, 0.0]).unwrap(); // no heartbeat: a line holds its level
    sink.apply(5.005, &[1.0, 0.5, 0.49]).unwrap();
    sink.apply(5.010, &[0.9, 0.6, 0.3]).unwrap(); // same lines
    sink.apply(5.015, &[0.0, 0.6, f32::NAN]).unwrap();
    assert_eq!(sink.values(), [false, true, false]);
    let e = sink.apply(5.02, &[0.0]).unwrap_err();
    assert_eq!(e.to_string(), "gpio:gpiochip0: 1 nozzle states (expected 3, as opened)");
    drop(sink);
    let f = false;
    let t = true;
    assert_eq!(
        *calls.lock().unwrap(),
        [vec![f, f, f], vec![t, t, f], vec![f, t, f], vec![f, f, f]]
    );
}

#[test]
fn a_failing_gpio_line_is_a_write_error_naming_the_chip() {
    let mut sink = GpioSink::new(
        "gpio:gpiochip0".into(),
        Recorder {
            fail: true,
            ..Recorder::default()
        },
        2,
    )
    .unwrap();
    let e = sink.apply(0.0, &[1.0, 0.0]).unwrap_err();
    assert_eq!(e.to_string(), "gpio:gpiochip0: write failed: line request revoked");
}

#[test]
fn a_gpio_output_needs_one_line_per_nozzle() {
    let uri = parse_output_uri("gpio:gpiochip0:5,6,13,19,26").unwrap();
    let e = open_output(&uri, 6).err().unwrap();
    assert_eq!(
        e.to_string(),
        "gpio:gpiochip0: 5 GPIO lines for 6 nozzles (expected one line per nozzle)"
    );
}

#[cfg(not(all(feature = "gpio", target_os = "linux")))]
#[test]
fn without_the_gpio_feature_a_gpio_output_says_how_to_rebuild() {
    let uri = parse_output_uri("gpio:gpiochip0:5,6,13").unwrap();
    let e = open_output(&uri, 3).err().unwrap();
    assert!(matches!(e, OutputError::NoGpio));
    assert_eq!(
        e.to_string(),
        "this build has no GPIO support: rebuild with `--features gpio` (Linux only)"
    );
}

#[cfg(all(feature = "gpio", target_os = "linux"))]
#[test]
fn with_the_gpio_feature_a_missing_chip_is_an_open_error_naming_it() {
    let uri = parse_output_uri("gpio:/dev/sflm-no-such-chip:5,6,13").unwrap();
    let e = open_output(&uri, 3).err().unwrap();
    assert!(
        e.to_string().starts_with("gpio:/dev/sflm-no-such-chip: cannot open: "),
        "{e}"
    );
}

// ---------------------------------------------------------------------------------------------
// Text outputs

#[test]
fn the_csv_output_writes_a_row_per_change() {
    let mut sink = CsvSink::new("csv:mem".into(), Vec::new(), 3).unwrap();
    sink.apply(0.0, &[0.0, 0.0, 0.0]).unwrap();
    sink.apply(0.005, &[0.0, 0.0, 0.0]).unwrap();
    sink.apply(0.01, &[0.0, 1.0, 0.35]).unwrap();
    sink.apply(1.25, &[0.0, 0.0, 0.0]).unwrap();
    let text = String::from_utf8(sink.into_inner()).unwrap();
    assert_eq!(text, "t_s,n1,n2,n3\n0.0000,0,0,0\n0.0100,0,1,0.35\n1.2500,0,0,0\n");
}

#[test]
fn the_csv_output_opens_its_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("valves.csv");
    let uri = parse_output_uri(&format!("csv:{}", path.display())).unwrap();
    let mut sink = open_output(&uri, 2).unwrap();
    sink.apply(0.5, &[1.0, 0.0]).unwrap();
    drop(sink);
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "t_s,n1,n2\n0.5000,1,0\n");
}

#[test]
fn the_terminal_output_writes_a_compact_line_per_change() {
    let mut sink = TerminalSink::new(Vec::new(), 6).unwrap();
    sink.apply(1.5, &[0.0, 1.0, 0.45, 0.01, 0.99, 0.0]).unwrap();
    sink.apply(1.505, &[0.0, 1.0, 0.45, 0.01, 0.99, 0.0]).unwrap();
    sink.apply(12.345, &[0.0; 6]).unwrap();
    let text = String::from_utf8(sink.into_inner()).unwrap();
    assert_eq!(text, "t=   1.500s |.#519.|\nt=  12.345s |......|\n");
}

// ---------------------------------------------------------------------------------------------
// Output URIs

#[test]
fn output_uris_parse_with_their_defaults() {
    use sflm_io::valves::LinkOptions;
    let link = LinkOptions::default();
    assert_eq!(
        parse_output_uri("serial:/dev/ttyUSB0").unwrap(),
        OutputUri::Serial {
            path: "/dev/ttyUSB0".into(),
            baud: 115_200,
            link
        }
    );
    let duty = LinkOptions {
        mode: FrameMode::Duty,
        heartbeat_s: 0.05,
    };
    assert_eq!(
        parse_output_uri("serial:COM3?baud=9600&mode=duty&heartbeat_ms=50").unwrap(),
        OutputUri::Serial {
            path: "COM3".into(),
            baud: 9600,
            link: duty
        }
    );
    assert_eq!(
        parse_output_uri("udp:127.0.0.1:8888").unwrap(),
        OutputUri::Udp {
            addr: "127.0.0.1:8888".into(),
            link
        }
    );
    assert_eq!(
        parse_output_uri("udp:[::1]:8888?mode=duty&heartbeat_ms=50").unwrap(),
        OutputUri::Udp {
            addr: "[::1]:8888".into(),
            link: duty
        }
    );
    assert_eq!(
        parse_output_uri("gpio:gpiochip0:5,6,13,19,26?active=low").unwrap(),
        OutputUri::Gpio {
            chip: "gpiochip0".into(),
            lines: vec![5, 6, 13, 19, 26],
            active_low: true
        }
    );
    assert_eq!(
        parse_output_uri("csv:out/valves.csv").unwrap(),
        OutputUri::Csv {
            path: "out/valves.csv".into()
        }
    );
    assert_eq!(parse_output_uri("terminal").unwrap(), OutputUri::Terminal);
    assert_eq!(
        parse_output_uri("serial:/dev/ttyUSB0?baud=9600").unwrap().to_string(),
        "serial:/dev/ttyUSB0"
    );
}

#[test]
fn bad_output_uris_say_what_is_wrong_and_what_is_expected() {
    let cases = [
        (
            "can:can0",
            "unknown output \"can:can0\" (expected serial:PORT[?baud=N], udp:HOST:PORT, gpio:CHIP:LINE,LINE,…, csv:FILE or terminal)",
        ),
        (
            "",
            "unknown output \"\" (expected serial:PORT[?baud=N], udp:HOST:PORT, gpio:CHIP:LINE,LINE,…, csv:FILE or terminal)",
        ),
        (
            "serial:",
            "output \"serial:\": no serial port (expected e.g. serial:/dev/ttyUSB0)",
        ),
        (
            "serial:?baud=9600",
            "output \"serial:?baud=9600\": no serial port (expected e.g. serial:/dev/ttyUSB0)",
        ),
        (
            "serial:/dev/ttyUSB0?baud=12",
            "output \"serial:/dev/ttyUSB0?baud=12\": invalid baud \"12\" (expected 300 ..= 4000000)",
        ),
        (
            "serial:/dev/ttyUSB0?baud=fast",
            "output \"serial:/dev/ttyUSB0?baud=fast\": invalid baud \"fast\" (expected 300 ..= 4000000)",
        ),
        (
            "serial:/dev/ttyUSB0?parity=even",
            "output \"serial:/dev/ttyUSB0?parity=even\": unknown parameter \"parity\" (expected baud, mode, heartbeat_ms)",
        ),
        (
            "serial:/dev/ttyUSB0?baud=9600&baud=4800",
            "output \"serial:/dev/ttyUSB0?baud=9600&baud=4800\": parameter \"baud\" given twice",
        ),
        (
            "serial:/dev/ttyUSB0?baud",
            "output \"serial:/dev/ttyUSB0?baud\": invalid parameter \"baud\" (expected name=value)",
        ),
        (
            "udp:10.0.0.2:8888?mode=pwm",
            "output \"udp:10.0.0.2:8888?mode=pwm\": invalid mode \"pwm\" (expected mask or duty)",
        ),
        (
            "udp:10.0.0.2:8888?heartbeat_ms=0",
            "output \"udp:10.0.0.2:8888?heartbeat_ms=0\": invalid heartbeat_ms \"0\" (expected 1 ..= 60000 ms)",
        ),
        (
            "udp:10.0.0.2",
            "output \"udp:10.0.0.2\": no host and port (expected e.g. udp:192.168.1.50:8888)",
        ),
        (
            "udp:10.0.0.2:",
            "output \"udp:10.0.0.2:\": no port (expected e.g. udp:192.168.1.50:8888)",
        ),
        (
            "udp:10.0.0.2:0",
            "output \"udp:10.0.0.2:0\": invalid port \"0\" (expected 1 ..= 65535)",
        ),
        (
            "udp:10.0.0.2:70000",
            "output \"udp:10.0.0.2:70000\": invalid port \"70000\" (expected 1 ..= 65535)",
        ),
        (
            "gpio:",
            "output \"gpio:\": no GPIO chip (expected e.g. gpio:gpiochip0:5,6,13)",
        ),
        (
            "gpio:gpiochip0",
            "output \"gpio:gpiochip0\": no GPIO lines (expected e.g. gpio:gpiochip0:5,6,13)",
        ),
        (
            "gpio:gpiochip0:5,x",
            "output \"gpio:gpiochip0:5,x\": invalid line \"x\" (expected a line offset 0 ..= 4294967295, as gpioinfo lists them)",
        ),
        (
            "gpio:gpiochip0:5,6,5",
            "output \"gpio:gpiochip0:5,6,5\": invalid line \"5\" (expected each line once)",
        ),
        (
            "gpio:gpiochip0:5?active=1",
            "output \"gpio:gpiochip0:5?active=1\": invalid active \"1\" (expected high or low)",
        ),
        ("csv:", "output \"csv:\": no file (expected e.g. csv:nozzles.csv)"),
        (
            "csv:a.csv?x=1",
            "output \"csv:a.csv?x=1\": unknown parameter \"x\" (this output takes none)",
        ),
        (
            "terminal:color",
            "output \"terminal:color\": invalid terminal output \"color\" (expected nothing after \"terminal\")",
        ),
    ];
    for (uri, want) in cases {
        match parse_output_uri(uri) {
            Ok(u) => panic!("{uri:?} parsed as {u:?}"),
            Err(e) => assert_eq!(e.to_string(), want, "{uri:?}"),
        }
    }
    let many: Vec<String> = (0..65).map(|i| i.to_string()).collect();
    let e = parse_output_uri(&format!("gpio:gpiochip0:{}", many.join(","))).unwrap_err();
    assert!(e.to_string().ends_with("(expected at most 64 lines)"), "{e}");
    // Refused at the 65th line, before the rest is read: a duplicate after it is not what is
    // reported (the duplicate check is quadratic; fuzz/regressions/uris/hang-gpio-…).
    let e = parse_output_uri(&format!("gpio:gpiochip0:{},0", many.join(","))).unwrap_err();
    assert!(e.to_string().ends_with("(expected at most 64 lines)"), "{e}");
    let e = open_output(&OutputUri::Terminal, 65).err().unwrap();
    assert_eq!(e.to_string(), "terminal: invalid nozzle count 65 (expected 1 ..= 64)");
}
