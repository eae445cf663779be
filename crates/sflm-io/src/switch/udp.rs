//! The UDP work switch: `on` / `off` datagrams from one sender, a heartbeat with a timeout.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sflm_control::{SwitchReading, SwitchSender};

use super::{SwitchError, send_change};
use crate::gps::UdpSender;

/// How long one wait for a datagram lasts: the stop flag and the timeout are looked at this
/// often.
const POLL: Duration = Duration::from_millis(20);

/// Refusals are logged at most this often (the rest counted in the next).
const NOTE_EVERY: Duration = Duration::from_secs(1);

/// A datagram longer than this is no `on` / `off`.
const MAX_DATAGRAM: usize = 64;

/// What a datagram says: `on`, `off` (blanks around and any case), or neither.
pub(super) fn parse_datagram(bytes: &[u8]) -> Option<bool> {
    let text = std::str::from_utf8(bytes).ok()?.trim();
    match () {
        _ if text.eq_ignore_ascii_case("on") => Some(true),
        _ if text.eq_ignore_ascii_case("off") => Some(false),
        _ => None,
    }
}

/// Binds `bind` and starts the reader: its thread and the address bound.
pub(super) fn spawn(
    name: &str,
    bind: SocketAddr,
    from: UdpSender,
    timeout_s: f64,
    tx: SwitchSender,
    stop: Arc<AtomicBool>,
) -> Result<(JoinHandle<()>, SocketAddr), SwitchError> {
    let device = |why: String| SwitchError::Device {
        uri: name.to_string(),
        why,
    };
    let socket = UdpSocket::bind(bind).map_err(|e| device(format!("cannot listen on {bind}: {e}")))?;
    socket.set_read_timeout(Some(POLL)).map_err(|e| device(e.to_string()))?;
    let local = socket.local_addr().map_err(|e| device(e.to_string()))?;
    let timeout = Duration::from_secs_f64(timeout_s);
    let thread = std::thread::Builder::new()
        .name("sflm-switch".into())
        .spawn(move || run(socket, from, timeout, timeout_s, tx, &stop))
        .map_err(|e| device(format!("cannot start its thread: {e}")))?;
    Ok((thread, local))
}

fn run(socket: UdpSocket, from: UdpSender, timeout: Duration, timeout_s: f64, tx: SwitchSender, stop: &AtomicBool) {
    let mut buf = [0u8; MAX_DATAGRAM + 1];
    let mut pinned: Option<SocketAddr> = None;
    let mut heard: Option<Instant> = None;
    let mut last: Option<SwitchReading> = None;
    let mut refused = Refusals::default();
    while !stop.load(Ordering::Relaxed) {
        let reading = match socket.recv_from(&mut buf) {
            Ok((_, peer)) if !from.accepts(pinned, peer) => {
                let taken = pinned
                    .filter(|_| from == UdpSender::First)
                    .map_or(from.to_string(), |p| format!("its first sender {p}"));
                refused.note(format!("datagram from {peer} refused: this switch takes {taken} only"))
            }
            Ok((n, peer)) => {
                pinned.get_or_insert(peer);
                match (n <= MAX_DATAGRAM).then(|| parse_datagram(&buf[..n])).flatten() {
                    Some(on) => {
                        heard = Some(Instant::now());
                        Some(match on {
                            true => SwitchReading::On,
                            false => SwitchReading::Off,
                        })
                    }
                    None => refused.note(format!(
                        "datagram from {peer} refused: {:?} is neither on nor off",
                        String::from_utf8_lossy(&buf[..n.min(MAX_DATAGRAM)])
                    )),
                }
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => None,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => None,
            Err(e) => {
                std::thread::sleep(POLL);
                Some(SwitchReading::Lost(format!("reading the socket: {e}")))
            }
        };
        let alive = match reading {
            Some(r @ SwitchReading::Note(_)) => tx.send(r, stop),
            Some(r) => send_change(&tx, &mut last, r, stop),
            None => true,
        };
        if !alive {
            return;
        }
        // Silent beyond the timeout since the last datagram that said on or off.
        if let Some(at) = heard
            && at.elapsed() > timeout
        {
            heard = None;
            let why = format!(
                "no datagram from {} for {timeout_s} s (timeout_s)",
                pinned.map_or("its sender".to_string(), |p| p.to_string())
            );
            if !send_change(&tx, &mut last, SwitchReading::Lost(why), stop) {
                return;
            }
        }
    }
}

/// Refusals logged at most once per [`NOTE_EVERY`], the others counted.
#[derive(Debug, Default)]
struct Refusals {
    last: Option<Instant>,
    unlogged: u64,
}

impl Refusals {
    /// The note to log now, if it is time.
    fn note(&mut self, text: String) -> Option<SwitchReading> {
        if self.last.is_some_and(|t| t.elapsed() < NOTE_EVERY) {
            self.unlogged += 1;
            return None;
        }
        self.last = Some(Instant::now());
        let text = match std::mem::take(&mut self.unlogged) {
            0 => text,
            n => format!("{text} ({n} more refused since the last note)"),
        };
        Some(SwitchReading::Note(text))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::switch::{SwitchUri, WorkSwitch, parse_switch_uri};
    use sflm_control::{SwitchQueue, WorkState};

    /// Waits up to 3 s for the next reading of `queue`.
    fn next(queue: &mut SwitchQueue) -> SwitchReading {
        let until = Instant::now() + Duration::from_secs(3);
        loop {
            if let Some(r) = queue.try_next() {
                return r;
            }
            assert!(Instant::now() < until, "no reading within 3 s");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn open(uri: &str) -> (WorkSwitch, SwitchQueue, UdpSocket) {
        let uri = parse_switch_uri(uri).unwrap();
        let (switch, queue) = WorkSwitch::open(&uri).unwrap();
        let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
        sender.connect(switch.local_addr().unwrap()).unwrap();
        (switch, queue, sender)
    }

    #[test]
    fn datagrams_say_on_or_off_with_blanks_and_any_case() {
        assert_eq!(parse_datagram(b"on"), Some(true));
        assert_eq!(parse_datagram(b" OFF\r\n"), Some(false));
        assert_eq!(parse_datagram(b"onn"), None);
        assert_eq!(parse_datagram(&[0xff, 0x6f]), None);
    }

    #[test]
    fn a_silent_udp_work_switch_is_lost_after_its_timeout_and_counts_as_off() {
        let (_switch, mut queue, sender) = open("udp:127.0.0.1:0?timeout_s=0.2");
        sender.send(b"on\n").unwrap();
        assert_eq!(next(&mut queue), SwitchReading::On);
        let t = Instant::now();
        let lost = next(&mut queue);
        let waited = t.elapsed();
        assert!(
            matches!(&lost, SwitchReading::Lost(why) if why.contains("for 0.2 s")),
            "{lost:?}"
        );
        assert_eq!(lost.state(), Some(WorkState::Off));
        assert!(waited >= Duration::from_millis(150), "{waited:?}");
        // Back: on again.
        sender.send(b"on").unwrap();
        assert_eq!(next(&mut queue), SwitchReading::On);
    }

    #[test]
    fn a_second_sender_and_a_bad_datagram_are_refused_and_change_nothing() {
        let (_switch, mut queue, sender) = open("udp:127.0.0.1:0?timeout_s=5");
        sender.send(b"on").unwrap();
        assert_eq!(next(&mut queue), SwitchReading::On);
        let other = UdpSocket::bind("127.0.0.1:0").unwrap();
        other.send_to(b"off", sender.peer_addr().unwrap()).unwrap();
        let note = next(&mut queue);
        assert!(
            matches!(&note, SwitchReading::Note(t) if t.contains("refused") && t.contains("its first sender")),
            "{note:?}"
        );
        assert_eq!(note.state(), None);
        // Within the second: counted, not logged; the pinned sender is still heard.
        other.send_to(b"off", sender.peer_addr().unwrap()).unwrap();
        sender.send(b"off").unwrap();
        assert_eq!(next(&mut queue), SwitchReading::Off);
        // A repeated state is no change: nothing is sent.
        sender.send(b"off").unwrap();
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(queue.try_next(), None);
    }

    #[test]
    fn a_from_address_takes_that_sender_only() {
        let listener = UdpSocket::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        drop(listener);
        let me = UdpSocket::bind("127.0.0.1:0").unwrap();
        let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
        let uri = format!("udp:127.0.0.1:{port}?from={}", me.local_addr().unwrap());
        let (switch, mut queue) = WorkSwitch::open(&parse_switch_uri(&uri).unwrap()).unwrap();
        let to = switch.local_addr().unwrap();
        stranger.send_to(b"on", to).unwrap();
        assert!(matches!(next(&mut queue), SwitchReading::Note(_)));
        me.send_to(b"on", to).unwrap();
        assert_eq!(next(&mut queue), SwitchReading::On);
        assert!(matches!(
            parse_switch_uri(&uri).unwrap(),
            SwitchUri::Udp {
                from: UdpSender::Addr(_),
                ..
            }
        ));
    }
}
