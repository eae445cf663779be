//! Nozzle outputs: the valve frame, valve boards on a serial port or UDP, GPIO lines, and text
//! logs, each a [`sflm_control::NozzleSink`] opened from a URI (`docs/VALVES.md`).
//!
//! # Brief overview
//!
//! * [`ValveFrame`] — the frame a board receives: start byte `0xA5`, sequence number, nozzle
//!   count (1 ..= 64), mode ([`FrameMode`]: on/off mask or duty bytes), the states, and a
//!   CRC-16/CCITT-FALSE ([`crc16`]). [`ValveFrame::encode`] gives an [`EncodedFrame`];
//!   [`decode`] reads one frame, [`StreamDecoder`] a byte stream, resynchronising after garbage.
//! * [`FrameScheduler`] — a frame at the first call, on every change of the encoded states, and
//!   as a heartbeat every [`DEFAULT_HEARTBEAT_S`] of the loop's `t_s`; a board should close its
//!   valves after [`BOARD_TIMEOUT_HEARTBEATS`] silent periods.
//! * [`SerialSink`] (`serial:/dev/ttyUSB0?baud=115200`) and [`UdpSink`] (`udp:HOST:PORT`) send
//!   the scheduler's frames: each a [`LinkSink`] over its [`Wire`] ([`SerialWire`], [`UdpWire`]).
//! * [`GpioSink`] (`gpio:gpiochip0:5,6,13`) — one line per nozzle, on at a state of 0.5 or
//!   more ([`is_on`]), over any [`LineOutput`]; [`GpioLines`] are a chip's lines with the `gpio`
//!   feature, and without it an error saying how to rebuild.
//! * [`CsvSink`] (`csv:FILE`) and [`TerminalSink`] (`terminal`) — a row or a line per change.
//! * [`BoardModel`] — the board's side: obeys valid frames, closes every valve after
//!   [`BOARD_TIMEOUT_HEARTBEATS`] silent heartbeats (the guard for `SIGKILL` and power loss).
//! * Every serial and UDP sink sends an all-closed frame when it is dropped and registers an
//!   [`EmergencyClose`]; [`close_all_now`] sends them from a panic hook or a signal thread.
//! * [`parse_output_uri`] → [`OutputUri`], [`open_output`] → `Box<dyn NozzleSink + Send>`;
//!   every refusal is an [`OutputError`] naming the output.
//!
//! # Example
//!
//! ```
//! use sflm_control::NozzleSink;
//! use sflm_io::valves::{FrameMode, StreamDecoder, UdpSink, FrameScheduler};
//!
//! // A "board" on a local port, and a sink of 4 nozzles sending to it.
//! let board = std::net::UdpSocket::bind("127.0.0.1:0")?;
//! let addr = board.local_addr()?.to_string();
//! let mut sink = UdpSink::open(&addr, FrameScheduler::new("udp", 4, FrameMode::Mask, 0.1)?)?;
//! sink.apply(0.000, &[0.0, 1.0, 1.0, 0.0])?; // first call: frame 0
//! sink.apply(0.005, &[0.0, 1.0, 1.0, 0.0])?; // unchanged, no heartbeat due: nothing
//! sink.apply(0.010, &[1.0, 1.0, 1.0, 0.0])?; // nozzle 1 opens: frame 1
//!
//! let mut decoder = StreamDecoder::new();
//! let mut buf = [0; 128];
//! for (seq, mask) in [(0, 0b0110), (1, 0b0111)] {
//!     let n = board.recv(&mut buf)?;
//!     let mut frames = Vec::new();
//!     decoder.feed(&buf[..n], |f| frames.push(f));
//!     assert_eq!((frames[0].seq(), frames[0].mask_bits()), (seq, Some(mask)));
//! }
//! # Ok::<(), sflm_control::SourceError>(())
//! ```

mod board;
mod emergency;
mod error;
mod frame;
mod gpio;
mod link;
mod log;
mod uri;

pub use board::BoardModel;
pub use emergency::{EmergencyClose, close_all_now};
pub use error::{KNOWN_OUTPUTS, OutputError};
pub use frame::{
    CRC_LEN, EncodedFrame, FrameError, FrameMode, HEADER_LEN, MAX_FRAME_LEN, MAX_FRAME_NOZZLES, MIN_FRAME_LEN, START,
    StreamDecoder, ValveFrame, crc16, decode, duty_byte, is_on,
};
pub use gpio::{GPIO_SUPPORTED, GpioLines, GpioSink, LineOutput};
pub use link::{
    BOARD_TIMEOUT_HEARTBEATS, DEFAULT_HEARTBEAT_S, FrameScheduler, LinkSink, SERIAL_WRITE_TIMEOUT, SerialSink,
    SerialWire, UdpSink, UdpWire, Wire,
};
pub use log::{CsvSink, Reopen, TerminalSink};
pub use uri::{DEFAULT_BAUD, LinkOptions, OutputUri, open_output, parse_output_uri};
