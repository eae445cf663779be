//! The UDP backend: NMEA datagrams on a port (`nmea-udp:0.0.0.0:10110`), one or more sentences
//! each, from one sender only ([`UdpSender`]: the first heard, or `from=`). A UDP source has no
//! connection to lose: a silent sender is the fusion's timeout.

use std::net::{SocketAddr, UdpSocket};

use sflm_control::SensorEvent;

use super::error::GpsError;
use super::limits::GpsLimits;
use super::nmea_decoder::NmeaDecoder;
use super::runtime::{Backoff, GpsHandle, Link, POLL, start};
use super::uri::UdpSender;

/// The largest datagram read; longer ones are cut by the socket (and their last line then
/// rejected as truncated).
const MAX_DATAGRAM: usize = 65_536;

/// Starts listening for NMEA datagrams on `bind` on `link` (named `name`; port 0: a free port, see
/// [`GpsHandle::local_addr`]). Each datagram holds one or more sentences; its end ends its last
/// line. A UDP source has no connection to lose: a silent sender is the fusion's timeout.
///
/// Only `from`'s datagrams are decoded ([`UdpSender::First`]: the first datagram's sender, by
/// address and port, for the rest of the run); every other datagram is refused unread, one
/// [`SensorEvent::Rejected`] naming its sender, so a second sender on the port can neither mix
/// its speeds into the readings nor break the decoder's partial line.
pub(super) fn spawn(
    name: String,
    link: Link,
    bind: SocketAddr,
    from: UdpSender,
    limits: GpsLimits,
) -> Result<GpsHandle, GpsError> {
    let io = |source| GpsError::Io {
        what: name.clone(),
        source,
    };
    let socket = UdpSocket::bind(bind).map_err(io)?;
    socket.set_read_timeout(Some(POLL)).map_err(io)?;
    let local = socket.local_addr().map_err(io)?;
    start(name.clone(), Some(local), link, move |link| {
        let mut decoder = NmeaDecoder::new(limits);
        let mut buf = vec![0u8; MAX_DATAGRAM];
        let mut backoff = Backoff::new();
        let mut lost = false;
        let mut pinned: Option<SocketAddr> = None;
        while !link.stopped() {
            match socket.recv_from(&mut buf) {
                Ok((_, peer)) if !from.accepts(pinned, peer) => {
                    let taken = pinned
                        .filter(|_| from == UdpSender::First)
                        .map_or(from.to_string(), |p| format!("its first sender {p}"));
                    if !link.send(SensorEvent::Rejected {
                        reason: format!("datagram from {peer} refused: this source takes {taken} only"),
                    }) {
                        return;
                    }
                }
                Ok((n, peer)) => {
                    pinned.get_or_insert(peer);
                    if std::mem::take(&mut lost) && !link.send(SensorEvent::Restored) {
                        return;
                    }
                    backoff.reset();
                    let t_s = link.clock.now_s();
                    let mut alive = true;
                    decoder.push(&buf[..n], t_s, &mut |e| alive &= link.send(e));
                    decoder.end_of_input(t_s, &mut |e| alive &= link.send(e));
                    if !alive {
                        return;
                    }
                }
                Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    if !std::mem::take(&mut lost) {
                        decoder.reset();
                        if !link.send(SensorEvent::Lost {
                            reason: format!("{name}: {e}"),
                        }) {
                            return;
                        }
                    }
                    lost = true;
                    if !backoff.wait(&link) {
                        return;
                    }
                }
            }
        }
    })
}
