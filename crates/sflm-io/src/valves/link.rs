//! Valve boards on a link: frames on every change of states and as a heartbeat, over a serial
//! port or UDP. One [`LinkSink`] does the scheduling, resending and closing for both; a [`Wire`]
//! (the port or the socket) only sends bytes and opens itself again.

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

/// What a [`LinkSink`] sends its frames over: a serial port ([`SerialWire`]) or a UDP socket
/// ([`UdpWire`]). The sink does the rest the same way for both: the schedule, resending after a
/// failed send, the emergency closer, the all-closed frame when dropped.
pub trait Wire: Send + Sized + 'static {
    /// The sink's type name in `Debug` output.
    const SINK: &'static str;

    /// Sends one whole frame; an error, or a frame not sent whole, fails the send.
    fn send(&mut self, frame: &[u8]) -> io::Result<()>;

    /// A second handle on the same port or socket, for the emergency closer (none if the system
    /// cannot clone it).
    fn try_clone(&self) -> Option<Self>;

    /// Opens the device again (a USB adapter unplugged and plugged back, an interface that went
    /// down and came back); `name` names the output in errors.
    fn reopen(&self, name: &str) -> Result<Self, OutputError>;
}

/// A valve board on a link: a [`FrameScheduler`]'s frames over a [`Wire`]. [`SerialSink`] and
/// [`UdpSink`] are the two there are.
///
/// It sends an all-closed frame when it is dropped, and keeps an [`EmergencyClose`] that sends
/// one from a panic hook.
pub struct LinkSink<W: Wire> {
    name: String,
    wire: W,
    scheduler: FrameScheduler,
    emergency: Option<EmergencyClose>,
}

impl<W: Wire> std::fmt::Debug for LinkSink<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct(W::SINK)
            .field("name", &self.name)
            .field("scheduler", &self.scheduler)
            .finish_non_exhaustive()
    }
}

impl<W: Wire> LinkSink<W> {
    /// A sink named `name` (`serial:PATH`, `udp:ADDR`) over `wire`, armed.
    fn new(name: String, wire: W, scheduler: FrameScheduler) -> Self {
        let mut sink = Self {
            name,
            wire,
            scheduler,
            emergency: None,
        };
        sink.arm();
        sink
    }

    /// Registers the emergency closer on a clone of the wire (none if it cannot be cloned).
    fn arm(&mut self) {
        self.emergency = None;
        if let (Some(mut wire), Some(frame)) = (self.wire.try_clone(), self.scheduler.closed_frame()) {
            self.emergency = Some(EmergencyClose::register(move || {
                let _ = wire.send(&frame);
            }));
        }
    }

    /// The schedule of frames.
    pub fn scheduler(&self) -> &FrameScheduler {
        &self.scheduler
    }
}

impl<W: Wire> NozzleSink for LinkSink<W> {
    fn name(&self) -> &str {
        &self.name
    }

    fn force_next(&mut self) {
        self.scheduler.resend();
    }

    /// Opens the port again at the same path, or binds a new local socket.
    fn reopen(&mut self) -> Result<(), SourceError> {
        self.emergency = None;
        self.wire = self.wire.reopen(&self.name)?;
        self.arm();
        self.scheduler.resend();
        Ok(())
    }

    fn apply(&mut self, t_s: f64, states: &[f32]) -> Result<(), SourceError> {
        let Some(frame) = self.scheduler.poll(&self.name, t_s, states)? else {
            return Ok(());
        };
        self.wire.send(&frame).map_err(|source| {
            self.scheduler.resend();
            OutputError::Write {
                output: self.name.clone(),
                source,
            }
        })?;
        Ok(())
    }
}

impl<W: Wire> Drop for LinkSink<W> {
    fn drop(&mut self) {
        // Best effort: the orderly exit has sent all-closed already; one more frame is harmless.
        if let Some(frame) = self.scheduler.poll_closed(&self.name) {
            let _ = self.wire.send(&frame);
        }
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
pub type SerialSink = LinkSink<SerialWire>;

/// A serial port and what opens it again: the [`Wire`] of a [`SerialSink`].
pub struct SerialWire {
    path: String,
    baud: u32,
    port: Box<dyn serialport::SerialPort>,
}

impl std::fmt::Debug for SerialWire {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialWire")
            .field("path", &self.path)
            .field("baud", &self.baud)
            .finish_non_exhaustive()
    }
}

impl SerialWire {
    /// Opens `path` at `baud`, writes waiting at most [`SERIAL_WRITE_TIMEOUT`].
    fn open(name: &str, path: &str, baud: u32) -> Result<Self, OutputError> {
        let port = serialport::new(path, baud)
            .timeout(SERIAL_WRITE_TIMEOUT)
            .open()
            .map_err(|e| OutputError::Open {
                output: name.to_string(),
                source: e.into(),
            })?;
        Ok(Self {
            path: path.to_string(),
            baud,
            port,
        })
    }
}

impl Wire for SerialWire {
    const SINK: &'static str = "SerialSink";

    fn send(&mut self, frame: &[u8]) -> io::Result<()> {
        // No flush: it waits for the bytes to leave the wire (tcdrain).
        self.port.write_all(frame)
    }

    fn try_clone(&self) -> Option<Self> {
        let port = self.port.try_clone().ok()?;
        Some(Self {
            path: self.path.clone(),
            baud: self.baud,
            port,
        })
    }

    fn reopen(&self, name: &str) -> Result<Self, OutputError> {
        Self::open(name, &self.path, self.baud)
    }
}

impl SerialSink {
    /// Opens `path` (`/dev/ttyUSB0`, `COM3`) at `baud` for `scheduler`'s frames.
    pub fn open(path: &str, baud: u32, scheduler: FrameScheduler) -> Result<Self, OutputError> {
        let name = format!("serial:{path}");
        let wire = SerialWire::open(&name, path, baud)?;
        Ok(Self::new(name, wire, scheduler))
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
pub type UdpSink = LinkSink<UdpWire>;

/// A local socket and the board's address: the [`Wire`] of a [`UdpSink`].
#[derive(Debug)]
pub struct UdpWire {
    socket: UdpSocket,
    target: SocketAddr,
}

impl UdpWire {
    /// An ephemeral local port of `target`'s address family.
    fn bind(name: &str, target: SocketAddr) -> Result<Self, OutputError> {
        let local: SocketAddr = if target.is_ipv4() {
            ([0, 0, 0, 0], 0).into()
        } else {
            ([0u16; 8], 0).into()
        };
        let socket = UdpSocket::bind(local).map_err(|source| OutputError::Open {
            output: name.to_string(),
            source,
        })?;
        Ok(Self { socket, target })
    }
}

impl Wire for UdpWire {
    const SINK: &'static str = "UdpSink";

    fn send(&mut self, frame: &[u8]) -> io::Result<()> {
        match self.socket.send_to(frame, self.target) {
            Ok(n) if n == frame.len() => Ok(()),
            Ok(n) => Err(io::Error::new(
                io::ErrorKind::WriteZero,
                format!("sent {n} of the frame's {} bytes", frame.len()),
            )),
            Err(e) => Err(e),
        }
    }

    fn try_clone(&self) -> Option<Self> {
        let socket = self.socket.try_clone().ok()?;
        Some(Self {
            socket,
            target: self.target,
        })
    }

    /// Binds a new local socket (after an interface went down and came back).
    fn reopen(&self, name: &str) -> Result<Self, OutputError> {
        Self::bind(name, self.target)
    }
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
        let wire = UdpWire::bind(&name, target)?;
        Ok(Self::new(name, wire, scheduler))
    }

    /// Where the datagrams go.
    pub fn target(&self) -> SocketAddr {
        self.wire.target
    }
}
