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
//!   the scheduler's frames.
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
mod frame;
mod gpio;
mod link;
mod log;
mod uri;

pub use board::BoardModel;
pub use emergency::{EmergencyClose, close_all_now};
pub use frame::{
    CRC_LEN, EncodedFrame, FrameError, FrameMode, HEADER_LEN, MAX_FRAME_LEN, MAX_FRAME_NOZZLES, MIN_FRAME_LEN, START,
    StreamDecoder, ValveFrame, crc16, decode, duty_byte, is_on,
};
pub use gpio::{GPIO_SUPPORTED, GpioLines, GpioSink, LineOutput};
pub use link::{
    BOARD_TIMEOUT_HEARTBEATS, DEFAULT_HEARTBEAT_S, FrameScheduler, SERIAL_WRITE_TIMEOUT, SerialSink, UdpSink,
};
pub use log::{CsvSink, Reopen, TerminalSink};
pub use uri::{DEFAULT_BAUD, KNOWN_OUTPUTS, LinkOptions, OutputUri, open_output, parse_output_uri};

/// Why an output could not be parsed, opened or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    /// The URI's scheme is none of the known ones.
    #[error("unknown output {uri:?} (expected {KNOWN_OUTPUTS})")]
    UnknownScheme {
        /// The URI.
        uri: String,
        /// Its scheme (before the first `:`).
        scheme: String,
    },
    /// A part the URI must have is missing.
    #[error("output {uri:?}: no {what} (expected e.g. {example})")]
    Missing {
        /// The URI.
        uri: String,
        /// What is missing.
        what: &'static str,
        /// An example of a whole URI.
        example: &'static str,
    },
    /// A parameter this output does not take.
    #[error("output {uri:?}: unknown parameter {name:?} ({})", expected_params(known))]
    UnknownParam {
        /// The URI.
        uri: String,
        /// The parameter.
        name: String,
        /// The parameters this output takes.
        known: &'static [&'static str],
    },
    /// A parameter given twice.
    #[error("output {uri:?}: parameter {name:?} given twice")]
    DuplicateParam {
        /// The URI.
        uri: String,
        /// The parameter.
        name: String,
    },
    /// A parameter or part of the URI with a value it cannot have.
    #[error("output {uri:?}: invalid {name} {value:?} (expected {expected})")]
    BadParam {
        /// The URI (or the output's name, for a value given in code).
        uri: String,
        /// The parameter.
        name: &'static str,
        /// Its value as written.
        value: String,
        /// The values accepted.
        expected: &'static str,
    },
    /// A nozzle count out of range.
    #[error("{output}: invalid nozzle count {nozzles} (expected 1 ..= 64)")]
    Nozzles {
        /// The output.
        output: String,
        /// The count given.
        nozzles: usize,
    },
    /// A GPIO output with another number of lines than nozzles.
    #[error("{output}: {lines} GPIO lines for {nozzles} nozzles (expected one line per nozzle)")]
    LineCount {
        /// The output.
        output: String,
        /// Lines listed.
        lines: usize,
        /// Nozzles of the controller.
        nozzles: usize,
    },
    /// States for another number of nozzles than the output was opened for.
    #[error("{output}: {got} nozzle states (expected {expected}, as opened)")]
    StateCount {
        /// The output.
        output: String,
        /// States given.
        got: usize,
        /// Nozzles of the output.
        expected: usize,
    },
    /// A GPIO output in a build without GPIO.
    #[error("this build has no GPIO support: rebuild with `--features gpio` (Linux only)")]
    NoGpio,
    /// The device, socket or file could not be opened.
    #[error("{output}: cannot open: {source}")]
    Open {
        /// The output.
        output: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// Writing to the output failed.
    #[error("{output}: write failed: {source}")]
    Write {
        /// The output.
        output: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

impl OutputError {
    /// `Ok` when `states` holds one state per nozzle of an output opened for `expected`,
    /// else [`OutputError::StateCount`] naming the output.
    pub fn check_state_count(output: &str, states: &[f32], expected: usize) -> Result<(), OutputError> {
        if states.len() == expected {
            return Ok(());
        }
        Err(OutputError::StateCount {
            output: output.to_string(),
            got: states.len(),
            expected,
        })
    }
}

fn expected_params(known: &[&str]) -> String {
    if known.is_empty() {
        "this output takes none".into()
    } else {
        format!("expected {}", known.join(", "))
    }
}
