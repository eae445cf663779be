//! Valve boards on a link: frames on every change of states and as a heartbeat, over a serial
//! port or UDP.

use std::io::{self, Write};
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::Duration;

use sflm_control::{NozzleSink, SourceError};

use super::OutputError;
use super::frame::{EncodedFrame, FrameMode, MAX_FRAME_NOZZLES, ValveFrame};

/// The heartbeat period by default: 100 ms, so a board closing its valves after
/// [`BOARD_TIMEOUT_HEARTBEATS`] silent periods closes them 0.3 s after the loop stops (60 cm at
/// 2 m/s).
pub const DEFAULT_HEARTBEAT_S: f64 = 0.1;

/// Silent heartbeat periods after which a board should close every valve: 3. One lost frame
/// (a UDP datagram, a corrupted serial frame) must not close the valves; two in a row is rare
/// enough on a working link that the third is a dead link or a stopped loop.
pub const BOARD_TIMEOUT_HEARTBEATS: u32 = 3;

/// How long a write to a serial port may wait for room in the driver's buffer before it is an
/// error: a board that has stopped reading (flow control held, USB adapter wedged) is a dead
/// output, and the loop's 5 ms ticks cannot wait long for it.
pub const SERIAL_WRITE_TIMEOUT: Duration = Duration::from_millis(100);

/// A float comparison slack for the heartbeat: times summed from 5 ms ticks land a hair below
/// the period (`0.1 + 0.005 · 20` is not `0.2`).
const HEARTBEAT_SLACK_S: f64 = 1e-9;

/// When to send a frame: when the states as encoded change, at the first call, and when a
/// heartbeat period has gone by on the `t_s` of the calls since the last frame (or time went
/// back). Every frame sent takes the next sequence number, from 0, wrapping after 255.
#[derive(Debug, Clone)]
pub struct FrameScheduler {
    nozzles: usize,
    mode: FrameMode,
    heartbeat_s: f64,
    next_seq: u8,
    last: Option<(f64, ValveFrame)>,
}

impl FrameScheduler {
    /// A scheduler for `nozzles` (`1 ..= 64`) states in `mode`, with a heartbeat every
    /// `heartbeat_s` (`0.001 ..= 60`) seconds. `output` names the output in errors.
    pub fn new(output: &str, nozzles: usize, mode: FrameMode, heartbeat_s: f64) -> Result<Self, OutputError> {
        check_nozzles(output, nozzles)?;
        if !(heartbeat_s.is_finite() && (0.001..=60.0).contains(&heartbeat_s)) {
            return Err(OutputError::BadParam {
                uri: output.to_string(),
                name: "heartbeat_ms",
                value: format!("{}", heartbeat_s * 1000.0),
                expected: HEARTBEAT_RANGE,
            });
        }
        Ok(Self {
            nozzles,
            mode,
            heartbeat_s,
            next_seq: 0,
            last: None,
        })
    }

    /// The frame to send now, if one is due.
    pub fn poll(&mut self, output: &str, t_s: f64, states: &[f32]) -> Result<Option<EncodedFrame>, OutputError> {
        OutputError::check_state_count(output, states, self.nozzles)?;
        let frame = ValveFrame::from_states(self.next_seq, self.mode, states).map_err(|_| OutputError::Nozzles {
            output: output.to_string(),
            nozzles: states.len(),
        })?;
        let due = match self.last {
            None => true,
            Some((t0, last)) => {
                // Not within the period, time gone back, or not a number: a heartbeat.
                let quiet = (0.0..self.heartbeat_s - HEARTBEAT_SLACK_S).contains(&(t_s - t0));
                last.with_seq(frame.seq()) != frame || !quiet
            }
        };
        if !due {
            return Ok(None);
        }
        self.last = Some((t_s, frame));
        self.next_seq = self.next_seq.wrapping_add(1);
        Ok(Some(frame.encode()))
    }

    /// Forgets the last frame, so the next [`poll`](Self::poll) sends one (after a failed send).
    pub fn resend(&mut self) {
        self.last = None;
    }

    /// The sequence number of the next frame.
    pub fn next_seq(&self) -> u8 {
        self.next_seq
    }

    /// The heartbeat period, seconds.
    pub fn heartbeat_s(&self) -> f64 {
        self.heartbeat_s
    }

    /// The nozzle count.
    pub fn nozzles(&self) -> usize {
        self.nozzles
    }

    /// Mask or duty.
    pub fn mode(&self) -> FrameMode {
        self.mode
    }
}

pub(crate) const HEARTBEAT_RANGE: &str = "1 ..= 60000 ms";

pub(crate) fn check_nozzles(output: &str, nozzles: usize) -> Result<(), OutputError> {
    if (1..=MAX_FRAME_NOZZLES).contains(&nozzles) {
        Ok(())
    } else {
        Err(OutputError::Nozzles {
            output: output.to_string(),
            nozzles,
        })
    }
}

/// Frames over a serial port (a USB relay board, a microcontroller on a UART): 8 data bits, no
/// parity, 1 stop bit, no flow control.
///
/// At 115200 baud a frame of 8 nozzles (7 bytes) takes 0.6 ms on the wire, 64 duties (70 bytes)
/// 6 ms; a write returns once the bytes are in the driver's buffer.
pub struct SerialSink {
    name: String,
    port: Box<dyn serialport::SerialPort>,
    scheduler: FrameScheduler,
}

impl std::fmt::Debug for SerialSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialSink")
            .field("name", &self.name)
            .field("scheduler", &self.scheduler)
            .finish_non_exhaustive()
    }
}

impl SerialSink {
    /// Opens `path` (`/dev/ttyUSB0`, `COM3`) at `baud` for `scheduler`'s frames.
    pub fn open(path: &str, baud: u32, scheduler: FrameScheduler) -> Result<Self, OutputError> {
        let name = format!("serial:{path}");
        let port = serialport::new(path, baud)
            .timeout(SERIAL_WRITE_TIMEOUT)
            .open()
            .map_err(|e| OutputError::Open {
                output: name.clone(),
                source: e.into(),
            })?;
        Ok(Self { name, port, scheduler })
    }

    /// The schedule of frames.
    pub fn scheduler(&self) -> &FrameScheduler {
        &self.scheduler
    }
}

impl NozzleSink for SerialSink {
    fn name(&self) -> &str {
        &self.name
    }

    fn apply(&mut self, t_s: f64, states: &[f32]) -> Result<(), SourceError> {
        let Some(frame) = self.scheduler.poll(&self.name, t_s, states)? else {
            return Ok(());
        };
        // No flush: it waits for the bytes to leave the wire (tcdrain).
        self.port.write_all(&frame).map_err(|source| {
            self.scheduler.resend();
            OutputError::Write {
                output: self.name.clone(),
                source,
            }
        })?;
        Ok(())
    }
}

/// Frames as UDP datagrams, one frame per datagram (a board on Ethernet or Wi-Fi).
///
/// The socket is not connected: a board that is not listening (rebooting, out of range) is not
/// an error here, since it closes its valves on the missing heartbeat and takes the next one
/// when it is back; an error is a local failure (no route, no interface).
#[derive(Debug)]
pub struct UdpSink {
    name: String,
    socket: UdpSocket,
    target: SocketAddr,
    scheduler: FrameScheduler,
}

impl UdpSink {
    /// Resolves `addr` (`192.168.1.50:8888`, `board.local:8888`, `[::1]:8888`) and binds an
    /// ephemeral local port of the same address family.
    pub fn open(addr: &str, scheduler: FrameScheduler) -> Result<Self, OutputError> {
        let name = format!("udp:{addr}");
        let open_err = |source| OutputError::Open {
            output: name.clone(),
            source,
        };
        let target = addr.to_socket_addrs().map_err(open_err)?.next().ok_or_else(|| {
            open_err(io::Error::new(
                io::ErrorKind::NotFound,
                "the name resolves to no address",
            ))
        })?;
        let local: SocketAddr = if target.is_ipv4() {
            ([0, 0, 0, 0], 0).into()
        } else {
            ([0u16; 8], 0).into()
        };
        let socket = UdpSocket::bind(local).map_err(open_err)?;
        Ok(Self {
            name,
            socket,
            target,
            scheduler,
        })
    }

    /// Where the datagrams go.
    pub fn target(&self) -> SocketAddr {
        self.target
    }

    /// The schedule of frames.
    pub fn scheduler(&self) -> &FrameScheduler {
        &self.scheduler
    }
}

impl NozzleSink for UdpSink {
    fn name(&self) -> &str {
        &self.name
    }

    fn apply(&mut self, t_s: f64, states: &[f32]) -> Result<(), SourceError> {
        let Some(frame) = self.scheduler.poll(&self.name, t_s, states)? else {
            return Ok(());
        };
        match self.socket.send_to(&frame, self.target) {
            Ok(n) if n == frame.len() => Ok(()),
            Ok(n) => {
                self.scheduler.resend();
                Err(OutputError::Write {
                    output: self.name.clone(),
                    source: io::Error::new(
                        io::ErrorKind::WriteZero,
                        format!("sent {n} of the frame's {} bytes", frame.len()),
                    ),
                }
                .into())
            }
            Err(source) => {
                self.scheduler.resend();
                Err(OutputError::Write {
                    output: self.name.clone(),
                    source,
                }
                .into())
            }
        }
    }
}
