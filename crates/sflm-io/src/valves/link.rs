//! Valve boards on a link: frames on every change of states and as a heartbeat, over a serial
//! port or UDP.

use std::io::{self, Write};
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::Duration;

use sflm_control::{NozzleSink, SourceError};

use super::emergency::EmergencyClose;
use super::error::OutputError;
use super::frame::{EncodedFrame, FrameMode, MAX_FRAME_NOZZLES, ValveFrame};

/// Every nozzle closed, for any count up to the frame's maximum.
const CLOSED: [f32; MAX_FRAME_NOZZLES] = [0.0; MAX_FRAME_NOZZLES];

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

    /// The all-closed frame with the next sequence number (not taken): what an emergency closer
    /// sends (a board must not require consecutive numbers).
    pub fn closed_frame(&self) -> Option<EncodedFrame> {
        ValveFrame::from_states(self.next_seq, self.mode, &CLOSED[..self.nozzles])
            .ok()
            .map(|f| f.encode())
    }

    /// The all-closed frame to send now, whatever was sent before (it takes the next number).
    pub fn poll_closed(&mut self, output: &str) -> Option<EncodedFrame> {
        self.resend();
        self.poll(output, f64::NAN, &CLOSED[..self.nozzles]).ok().flatten()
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
///
/// It sends an all-closed frame when it is dropped, and keeps an [`EmergencyClose`] that sends
/// one from a panic hook.
pub struct SerialSink {
    name: String,
    path: String,
    baud: u32,
    port: Box<dyn serialport::SerialPort>,
    scheduler: FrameScheduler,
    emergency: Option<EmergencyClose>,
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
        let port = Self::open_port(&name, path, baud)?;
        let mut sink = Self {
            name,
            path: path.to_string(),
            baud,
            port,
            scheduler,
            emergency: None,
        };
        sink.arm();
        Ok(sink)
    }

    fn open_port(name: &str, path: &str, baud: u32) -> Result<Box<dyn serialport::SerialPort>, OutputError> {
        serialport::new(path, baud)
            .timeout(SERIAL_WRITE_TIMEOUT)
            .open()
            .map_err(|e| OutputError::Open {
                output: name.to_string(),
                source: e.into(),
            })
    }

    /// Registers the emergency closer on a clone of the port (none if it cannot be cloned).
    fn arm(&mut self) {
        self.emergency = None;
        if let (Ok(mut port), Some(frame)) = (self.port.try_clone(), self.scheduler.closed_frame()) {
            self.emergency = Some(EmergencyClose::register(move || {
                let _ = port.write_all(&frame);
            }));
        }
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

    fn force_next(&mut self) {
        self.scheduler.resend();
    }

    /// Opens the port again at the same path (a USB adapter unplugged and plugged back).
    fn reopen(&mut self) -> Result<(), SourceError> {
        self.emergency = None;
        self.port = Self::open_port(&self.name, &self.path, self.baud)?;
        self.arm();
        self.scheduler.resend();
        Ok(())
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

impl Drop for SerialSink {
    fn drop(&mut self) {
        // Best effort: the orderly exit has sent all-closed already; one more frame is harmless.
        if let Some(frame) = self.scheduler.poll_closed(&self.name) {
            let _ = self.port.write_all(&frame);
        }
    }
}

/// Frames as UDP datagrams, one frame per datagram (a board on Ethernet or Wi-Fi).
///
/// The socket is not connected: a board that is not listening (rebooting, out of range) is not
/// an error here, since it closes its valves on the missing heartbeat and takes the next one
/// when it is back; an error is a local failure (no route, no interface).
///
/// It sends an all-closed frame when it is dropped, and keeps an [`EmergencyClose`] that sends
/// one from a panic hook.
#[derive(Debug)]
pub struct UdpSink {
    name: String,
    socket: UdpSocket,
    target: SocketAddr,
    scheduler: FrameScheduler,
    emergency: Option<EmergencyClose>,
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
        let socket = Self::bind(&name, target)?;
        let mut sink = Self {
            name,
            socket,
            target,
            scheduler,
            emergency: None,
        };
        sink.arm();
        Ok(sink)
    }

    /// An ephemeral local port of `target`'s address family.
    fn bind(name: &str, target: SocketAddr) -> Result<UdpSocket, OutputError> {
        let local: SocketAddr = if target.is_ipv4() {
            ([0, 0, 0, 0], 0).into()
        } else {
            ([0u16; 8], 0).into()
        };
        UdpSocket::bind(local).map_err(|source| OutputError::Open {
            output: name.to_string(),
            source,
        })
    }

    /// Registers the emergency closer on a clone of the socket.
    fn arm(&mut self) {
        self.emergency = None;
        if let (Ok(socket), Some(frame)) = (self.socket.try_clone(), self.scheduler.closed_frame()) {
            let target = self.target;
            self.emergency = Some(EmergencyClose::register(move || {
                let _ = socket.send_to(&frame, target);
            }));
        }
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

    fn force_next(&mut self) {
        self.scheduler.resend();
    }

    /// Binds a new local socket (after an interface went down and came back).
    fn reopen(&mut self) -> Result<(), SourceError> {
        self.emergency = None;
        self.socket = Self::bind(&self.name, self.target)?;
        self.arm();
        self.scheduler.resend();
        Ok(())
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

impl Drop for UdpSink {
    fn drop(&mut self) {
        // Best effort, as for the serial sink.
        if let Some(frame) = self.scheduler.poll_closed(&self.name) {
            let _ = self.socket.send_to(&frame, self.target);
        }
    }
}
