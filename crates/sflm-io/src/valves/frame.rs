//! The valve frame: what a relay or valve board receives, byte for byte (`docs/VALVES.md`).
//!
//! ```text
//! byte 0        start, 0xA5
//! byte 1        sequence number, +1 (mod 256) per frame sent
//! byte 2        nozzle count N, 1 ..= 64
//! byte 3        mode: 0x00 on/off mask, 0x01 duty
//! bytes 4 ..    mask: ceil(N / 8) bytes, nozzle 1 in bit 0 of byte 4 (unused high bits zero)
//!               duty: N bytes, nozzle 1 first, 0 closed ..= 255 fully open
//! last 2 bytes  CRC-16/CCITT-FALSE of bytes 1 .. (everything after the start byte), high byte
//!               first: polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR
//! ```
//!
//! Everything here works in fixed arrays, so a board's firmware can copy it as it is.

/// The first byte of every frame. `0xA5` (1010 0101) is neither 0x00 nor 0xFF, which a line
/// floating or held low or high produces, nor printable ASCII, which a console left on the port
/// prints.
pub const START: u8 = 0xA5;

/// Most nozzles one frame carries (the mask is a `u64`).
pub const MAX_FRAME_NOZZLES: usize = 64;

// The controller never drives more nozzles than a frame carries.
const _: () = assert!(sflm_control::MAX_NOZZLES <= MAX_FRAME_NOZZLES);

/// Start, sequence number, nozzle count, mode.
pub const HEADER_LEN: usize = 4;

/// The checksum's length, bytes.
pub const CRC_LEN: usize = 2;

/// The shortest frame: one nozzle as a mask.
pub const MIN_FRAME_LEN: usize = HEADER_LEN + 1 + CRC_LEN;

/// The longest frame: 64 duties.
pub const MAX_FRAME_LEN: usize = HEADER_LEN + MAX_FRAME_NOZZLES + CRC_LEN;

/// How the frame carries the nozzle states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum FrameMode {
    /// One bit per nozzle (mode byte `0x00`): on/off valves and relays. The default.
    #[default]
    Mask,
    /// One byte per nozzle, 0 ..= 255 (mode byte `0x01`): PWM valves.
    Duty,
}

impl FrameMode {
    /// The mode byte.
    pub const fn byte(self) -> u8 {
        match self {
            FrameMode::Mask => 0x00,
            FrameMode::Duty => 0x01,
        }
    }

    /// The mode of a mode byte, if it is one.
    pub const fn from_byte(byte: u8) -> Option<Self> {
        match byte {
            0x00 => Some(FrameMode::Mask),
            0x01 => Some(FrameMode::Duty),
            _ => None,
        }
    }

    /// The name in output URIs: `mask` or `duty`.
    pub const fn as_str(self) -> &'static str {
        match self {
            FrameMode::Mask => "mask",
            FrameMode::Duty => "duty",
        }
    }

    /// Payload bytes for `nozzles` nozzles.
    pub const fn payload_len(self, nozzles: usize) -> usize {
        match self {
            FrameMode::Mask => nozzles.div_ceil(8),
            FrameMode::Duty => nozzles,
        }
    }

    /// Whole frame bytes for `nozzles` nozzles.
    pub const fn frame_len(self, nozzles: usize) -> usize {
        HEADER_LEN + self.payload_len(nozzles) + CRC_LEN
    }
}

/// Why bytes are not a valve frame, or states cannot make one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// Fewer bytes than the frame needs.
    #[error("frame cut short: {len} bytes (expected {needed})")]
    Short {
        /// Bytes given.
        len: usize,
        /// Bytes the frame needs (at least [`MIN_FRAME_LEN`] while the header is incomplete).
        needed: usize,
    },
    /// More bytes than the frame's header says.
    #[error("{len} bytes for a frame of {expected} (expected exactly one frame)")]
    Long {
        /// Bytes given.
        len: usize,
        /// The frame's length by its header.
        expected: usize,
    },
    /// The first byte is not [`START`].
    #[error("frame starts with 0x{found:02X} (expected the start byte 0xA5)")]
    Start {
        /// The first byte.
        found: u8,
    },
    /// The nozzle count is out of range.
    #[error("invalid nozzle count {count} (expected 1 ..= 64)")]
    Nozzles {
        /// The count given.
        count: usize,
    },
    /// The mode byte is neither mask nor duty.
    #[error("invalid mode byte 0x{mode:02X} (expected 0x00 for a mask or 0x01 for duties)")]
    Mode {
        /// The mode byte.
        mode: u8,
    },
    /// A mask sets bits of nozzles that do not exist.
    #[error("mask 0x{mask:X} sets bits beyond nozzle {nozzles} (expected them zero)")]
    UnusedBits {
        /// The nozzle count.
        nozzles: usize,
        /// The mask.
        mask: u64,
    },
    /// The checksum does not match the bytes.
    #[error("checksum 0x{found:04X} does not match the bytes' CRC-16/CCITT-FALSE 0x{computed:04X}")]
    Checksum {
        /// The checksum the frame carries.
        found: u16,
        /// The checksum of its bytes.
        computed: u16,
    },
}

/// CRC-16/CCITT-FALSE (CRC-16/IBM-3740 in the reveng catalogue): polynomial 0x1021, initial value
/// 0xFFFF, MSB first, no final XOR; `crc16(b"123456789") == 0x29B1`.
///
/// Bit by bit rather than by a 512-byte table: a frame is at most 68 bytes, and this is the
/// version a board's firmware copies.
pub const fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    let mut i = 0;
    while i < bytes.len() {
        crc ^= (bytes[i] as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
            bit += 1;
        }
        i += 1;
    }
    crc
}

/// The states of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Payload {
    Mask(u64),
    /// Entries past the nozzle count are zero.
    Duty([u8; MAX_FRAME_NOZZLES]),
}

/// One decoded or to-be-encoded valve frame; always valid (1 ..= 64 nozzles, no bit of the mask
/// beyond the last nozzle).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ValveFrame {
    seq: u8,
    nozzles: u8,
    payload: Payload,
}

fn check_nozzles(count: usize) -> Result<(), FrameError> {
    if (1..=MAX_FRAME_NOZZLES).contains(&count) {
        Ok(())
    } else {
        Err(FrameError::Nozzles { count })
    }
}

/// Bits of the nozzles `1 ..= nozzles` (`nozzles <= 64`).
const fn used_bits(nozzles: usize) -> u64 {
    if nozzles >= 64 { u64::MAX } else { (1u64 << nozzles) - 1 }
}

/// The duty byte of a state: `round(255 · state)` clamped to `0 ..= 255`; not a number is 0
/// (closed).
pub fn duty_byte(state: f32) -> u8 {
    if state.is_nan() {
        0
    } else {
        // `as` saturates; NaN is handled above.
        (state.clamp(0.0, 1.0) * 255.0).round() as u8
    }
}

/// Whether an on/off output is on for a state: at half duty or more. A mask, a relay and a GPIO
/// line have no half-open position; `0.5` keeps 0/1 states exact and turns a proportional duty
/// into the nearer of closed and open. Not a number is closed.
pub fn is_on(state: f32) -> bool {
    state >= 0.5
}

impl ValveFrame {
    /// An on/off frame: bit `i` of `mask` for nozzle `i + 1`.
    pub fn mask(seq: u8, nozzles: usize, mask: u64) -> Result<Self, FrameError> {
        check_nozzles(nozzles)?;
        if mask & !used_bits(nozzles) != 0 {
            return Err(FrameError::UnusedBits { nozzles, mask });
        }
        Ok(Self {
            seq,
            nozzles: nozzles as u8,
            payload: Payload::Mask(mask),
        })
    }

    /// A duty frame: one byte per nozzle, nozzle 1 first.
    pub fn duty(seq: u8, duties: &[u8]) -> Result<Self, FrameError> {
        check_nozzles(duties.len())?;
        let mut d = [0; MAX_FRAME_NOZZLES];
        d[..duties.len()].copy_from_slice(duties);
        Ok(Self {
            seq,
            nozzles: duties.len() as u8,
            payload: Payload::Duty(d),
        })
    }

    /// The frame of the loop's states (0 closed, 1 open, a duty between): in [`FrameMode::Mask`]
    /// a nozzle is on when [`is_on`], in [`FrameMode::Duty`] its byte is [`duty_byte`].
    pub fn from_states(seq: u8, mode: FrameMode, states: &[f32]) -> Result<Self, FrameError> {
        check_nozzles(states.len())?;
        match mode {
            FrameMode::Mask => {
                let mask = states
                    .iter()
                    .enumerate()
                    .fold(0u64, |m, (i, &s)| m | (u64::from(is_on(s)) << i));
                Self::mask(seq, states.len(), mask)
            }
            FrameMode::Duty => {
                let mut d = [0; MAX_FRAME_NOZZLES];
                for (b, &s) in d.iter_mut().zip(states) {
                    *b = duty_byte(s);
                }
                Self::duty(seq, &d[..states.len()])
            }
        }
    }

    /// The sequence number.
    pub fn seq(&self) -> u8 {
        self.seq
    }

    /// The same states under another sequence number.
    pub fn with_seq(self, seq: u8) -> Self {
        Self { seq, ..self }
    }

    /// The nozzle count, `1 ..= 64`.
    pub fn nozzles(&self) -> usize {
        usize::from(self.nozzles)
    }

    /// Mask or duty.
    pub fn mode(&self) -> FrameMode {
        match self.payload {
            Payload::Mask(_) => FrameMode::Mask,
            Payload::Duty(_) => FrameMode::Duty,
        }
    }

    /// The mask of a mask frame.
    pub fn mask_bits(&self) -> Option<u64> {
        match self.payload {
            Payload::Mask(m) => Some(m),
            Payload::Duty(_) => None,
        }
    }

    /// The duties of a duty frame, nozzle 1 first.
    pub fn duties(&self) -> Option<&[u8]> {
        match &self.payload {
            Payload::Mask(_) => None,
            Payload::Duty(d) => Some(&d[..self.nozzles()]),
        }
    }

    /// The duty of nozzle `index + 1` (a mask's bit as 0 or 255), 0 past the last nozzle.
    pub fn duty_of(&self, index: usize) -> u8 {
        if index >= self.nozzles() {
            return 0;
        }
        match &self.payload {
            Payload::Mask(m) => {
                if m >> index & 1 == 1 {
                    255
                } else {
                    0
                }
            }
            Payload::Duty(d) => d[index],
        }
    }

    /// The encoded length, [`MIN_FRAME_LEN`] ..= [`MAX_FRAME_LEN`] bytes.
    pub fn encoded_len(&self) -> usize {
        self.mode().frame_len(self.nozzles())
    }

    /// The frame's bytes, in a fixed array (no allocation).
    pub fn encode(&self) -> EncodedFrame {
        let mut bytes = [0; MAX_FRAME_LEN];
        bytes[0] = START;
        bytes[1] = self.seq;
        bytes[2] = self.nozzles;
        bytes[3] = self.mode().byte();
        let payload_len = self.mode().payload_len(self.nozzles());
        let payload = &mut bytes[HEADER_LEN..HEADER_LEN + payload_len];
        match &self.payload {
            Payload::Mask(m) => payload.copy_from_slice(&m.to_le_bytes()[..payload_len]),
            Payload::Duty(d) => payload.copy_from_slice(&d[..payload_len]),
        }
        let end = HEADER_LEN + payload_len;
        let crc = crc16(&bytes[1..end]);
        bytes[end..end + CRC_LEN].copy_from_slice(&crc.to_be_bytes());
        EncodedFrame {
            bytes,
            len: (end + CRC_LEN) as u8,
        }
    }
}

/// An encoded frame: [`ValveFrame::encoded_len`] bytes in a fixed array.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct EncodedFrame {
    bytes: [u8; MAX_FRAME_LEN],
    len: u8,
}

impl EncodedFrame {
    /// The bytes to send.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

impl std::ops::Deref for EncodedFrame {
    type Target = [u8];

    fn deref(&self) -> &[u8] {
        self.as_bytes()
    }
}

impl std::fmt::Debug for EncodedFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "EncodedFrame(")?;
        for (i, b) in self.as_bytes().iter().enumerate() {
            write!(f, "{}{b:02X}", if i == 0 { "" } else { " " })?;
        }
        write!(f, ")")
    }
}

/// What the first bytes of a candidate frame say.
enum Header {
    /// Not enough bytes to tell.
    NeedMore,
    /// Not a frame's header (bad count or mode).
    Bad(FrameError),
    /// A frame of this many bytes, if the checksum agrees.
    Len(usize),
}

/// Reads the header of `bytes`, which start with [`START`].
fn header(bytes: &[u8]) -> Header {
    let Some(&count) = bytes.get(2) else {
        return Header::NeedMore;
    };
    if let Err(e) = check_nozzles(usize::from(count)) {
        return Header::Bad(e);
    }
    let Some(&mode) = bytes.get(3) else {
        return Header::NeedMore;
    };
    match FrameMode::from_byte(mode) {
        Some(m) => Header::Len(m.frame_len(usize::from(count))),
        None => Header::Bad(FrameError::Mode { mode }),
    }
}

/// Decodes exactly one frame.
///
/// Every corruption of a single byte of a frame is refused (CRC-16 detects every error burst up
/// to 16 bits; a changed start, count or mode byte is refused before the checksum).
pub fn decode(bytes: &[u8]) -> Result<ValveFrame, FrameError> {
    let Some(&first) = bytes.first() else {
        return Err(FrameError::Short {
            len: 0,
            needed: MIN_FRAME_LEN,
        });
    };
    if first != START {
        return Err(FrameError::Start { found: first });
    }
    let len = match header(bytes) {
        Header::NeedMore => {
            return Err(FrameError::Short {
                len: bytes.len(),
                needed: MIN_FRAME_LEN,
            });
        }
        Header::Bad(e) => return Err(e),
        Header::Len(len) => len,
    };
    if bytes.len() < len {
        return Err(FrameError::Short {
            len: bytes.len(),
            needed: len,
        });
    }
    if bytes.len() > len {
        return Err(FrameError::Long {
            len: bytes.len(),
            expected: len,
        });
    }
    let end = len - CRC_LEN;
    let found = u16::from_be_bytes([bytes[end], bytes[end + 1]]);
    let computed = crc16(&bytes[1..end]);
    if found != computed {
        return Err(FrameError::Checksum { found, computed });
    }
    let (seq, nozzles) = (bytes[1], usize::from(bytes[2]));
    let payload = &bytes[HEADER_LEN..end];
    if bytes[3] == FrameMode::Mask.byte() {
        let mut m = [0; 8];
        m[..payload.len()].copy_from_slice(payload);
        ValveFrame::mask(seq, nozzles, u64::from_le_bytes(m))
    } else {
        ValveFrame::duty(seq, payload)
    }
}

/// Frames out of a byte stream (a board's UART), resynchronising on the start byte after garbage.
///
/// Bytes before a start byte are skipped. A start byte whose header is impossible (nozzle count
/// 0 or above 64, unknown mode), or whose frame fails its checksum, is skipped alone and the
/// bytes after it are searched again, so a false start inside garbage or a corrupt frame never
/// hides a good frame that begins within it. Uses one [`MAX_FRAME_LEN`] buffer; no allocation.
#[derive(Debug, Clone)]
pub struct StreamDecoder {
    buf: [u8; MAX_FRAME_LEN],
    len: usize,
    frames: u64,
    skipped: u64,
    rejected: u64,
}

impl Default for StreamDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl StreamDecoder {
    /// An empty decoder.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME_LEN],
            len: 0,
            frames: 0,
            skipped: 0,
            rejected: 0,
        }
    }

    /// Takes `bytes` as they arrived and calls `on_frame` with every frame they complete, in
    /// order (after a rejected candidate, a byte can complete more than one).
    pub fn feed(&mut self, bytes: &[u8], mut on_frame: impl FnMut(ValveFrame)) {
        for &b in bytes {
            // The buffer never holds a whole candidate after `drain`, so there is room.
            self.buf[self.len] = b;
            self.len += 1;
            self.drain(&mut on_frame);
        }
    }

    /// Emits what the buffer holds until it is a strict prefix of a possible frame.
    fn drain(&mut self, on_frame: &mut impl FnMut(ValveFrame)) {
        loop {
            let skip = self.buf[..self.len]
                .iter()
                .position(|&b| b == START)
                .unwrap_or(self.len);
            self.consume(skip);
            self.skipped += skip as u64;
            if self.len == 0 {
                return;
            }
            match header(&self.buf[..self.len]) {
                Header::NeedMore => return,
                Header::Len(len) if len > self.len => return,
                Header::Bad(_) => {
                    self.consume(1);
                    self.skipped += 1;
                }
                Header::Len(len) => match decode(&self.buf[..len]) {
                    Ok(frame) => {
                        self.consume(len);
                        self.frames += 1;
                        on_frame(frame);
                    }
                    Err(_) => {
                        self.consume(1);
                        self.skipped += 1;
                        self.rejected += 1;
                    }
                },
            }
        }
    }

    fn consume(&mut self, n: usize) {
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
    }

    /// Frames decoded so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Bytes dropped so far as not part of a frame.
    pub fn skipped_bytes(&self) -> u64 {
        self.skipped
    }

    /// Candidates of a plausible header and full length refused so far (checksum, unused bits):
    /// the count of corrupted frames.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Bytes held while a frame may still be arriving.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Forgets the bytes held (after a break on the line, say).
    pub fn clear(&mut self) {
        self.len = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crc_is_ccitt_false() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
        assert_eq!(crc16(b""), 0xFFFF);
    }

    #[test]
    fn a_false_start_swallowing_a_frame_does_not_hide_it() {
        let good = ValveFrame::mask(7, 6, 0b10_1101).unwrap().encode();
        // A start byte claiming 64 duties (70 bytes) just before a real frame.
        let mut bytes = vec![0x00, START, 0x00, START, 0x00, 0x40, 0x01];
        bytes.extend_from_slice(&good);
        bytes.extend_from_slice(&[0x55; 70]);
        let mut d = StreamDecoder::new();
        let mut got = Vec::new();
        d.feed(&bytes, |f| got.push(f));
        assert_eq!(got, [ValveFrame::mask(7, 6, 0b10_1101).unwrap()]);
        assert_eq!(d.rejected(), 1);
    }
}
