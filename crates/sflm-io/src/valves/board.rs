//! The board's side of the link, as `docs/VALVES.md` asks a valve board to behave: a reference
//! for firmware writers, and the model the tests check the frames against.
//!
//! A [`BoardModel`] starts with every valve closed, takes the bytes of the link as they arrive
//! (with their time), obeys every valid frame, and closes every valve once no valid frame has
//! arrived for [`BOARD_TIMEOUT_HEARTBEATS`] heartbeat periods — the guard for what no process can
//! catch (`SIGKILL`, a crash, power loss, a cut cable).

use super::frame::{StreamDecoder, ValveFrame};
use super::link::BOARD_TIMEOUT_HEARTBEATS;

/// A valve board after `docs/VALVES.md`: starts closed, obeys every valid frame, closes every
/// valve after [`BOARD_TIMEOUT_HEARTBEATS`] silent heartbeat periods.
#[derive(Debug)]
pub struct BoardModel {
    decoder: StreamDecoder,
    timeout_s: f64,
    last_valid_s: Option<f64>,
    duties: Vec<u8>,
    timeouts: u64,
}

impl BoardModel {
    /// A board of `nozzles` valves whose sender's heartbeat is `heartbeat_s`.
    pub fn new(nozzles: usize, heartbeat_s: f64) -> Self {
        Self {
            decoder: StreamDecoder::new(),
            timeout_s: heartbeat_s * f64::from(BOARD_TIMEOUT_HEARTBEATS),
            last_valid_s: None,
            duties: vec![0; nozzles],
            timeouts: 0,
        }
    }

    /// Bytes that arrived at `t_s`.
    pub fn receive(&mut self, t_s: f64, bytes: &[u8]) {
        self.poll(t_s);
        let mut frames: Vec<ValveFrame> = Vec::new();
        self.decoder.feed(bytes, |f| frames.push(f));
        for f in frames {
            self.last_valid_s = Some(t_s);
            for (i, d) in self.duties.iter_mut().enumerate() {
                *d = f.duty_of(i);
            }
        }
    }

    /// Time passes: closes every valve when the link has been silent for the timeout.
    pub fn poll(&mut self, t_s: f64) {
        if let Some(last) = self.last_valid_s
            && t_s - last >= self.timeout_s
            && self.duties.iter().any(|&d| d > 0)
        {
            self.duties.fill(0);
            self.timeouts += 1;
        }
    }

    /// Each valve's duty now (0 closed, 255 fully open), valve 1 first.
    pub fn duties(&self) -> &[u8] {
        &self.duties
    }

    /// Whether every valve is closed.
    pub fn all_closed(&self) -> bool {
        self.duties.iter().all(|&d| d == 0)
    }

    /// Times the board closed its valves on a silent link.
    pub fn timeouts(&self) -> u64 {
        self.timeouts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::valves::frame::FrameMode;
    use crate::valves::link::{DEFAULT_HEARTBEAT_S, FrameScheduler};

    /// The loop's 2 ms ticks through a scheduler into the board, the link cut at `cut_s`, one
    /// frame in `lose_every` lost on the way.
    fn drive(cut_s: f64, lose_every: usize) -> (BoardModel, Vec<(f64, bool)>) {
        let mut scheduler = FrameScheduler::new("serial:test", 4, FrameMode::Mask, DEFAULT_HEARTBEAT_S).unwrap();
        let mut board = BoardModel::new(4, DEFAULT_HEARTBEAT_S);
        let mut seen = Vec::new();
        let mut sent = 0;
        let ticks = ((cut_s + 1.0) / 0.002) as usize;
        for i in 0..ticks {
            let t = i as f64 * 0.002;
            // Nozzles 1 and 2 open from 0.1 s on, and stay open.
            let states = if t >= 0.1 { [1.0, 1.0, 0.0, 0.0] } else { [0.0; 4] };
            if t < cut_s
                && let Some(frame) = scheduler.poll("serial:test", t, &states).unwrap()
            {
                sent += 1;
                if lose_every == 0 || sent % lose_every != 0 {
                    board.receive(t, &frame);
                }
            }
            board.poll(t);
            seen.push((t, board.all_closed()));
        }
        (board, seen)
    }

    #[test]
    fn a_board_closes_within_three_heartbeats_of_the_last_frame_and_never_before() {
        let (board, seen) = drive(1.0, 0);
        // Open from 0.1 s while frames come (heartbeats only: the states do not change).
        assert!(
            seen.iter()
                .filter(|(t, _)| (0.1..1.0).contains(t))
                .all(|(_, closed)| !closed)
        );
        // The link cut at 1.0 s: the last heartbeat was at 1.0 - at most 0.1 s, so the valves
        // close by 1.0 + 0.3 s.
        let closed_at = seen.iter().find(|(t, closed)| *t > 1.0 && *closed).unwrap().0;
        assert!(closed_at <= 1.0 + 0.3 + 1e-9, "closed at {closed_at}");
        assert!(
            closed_at >= 1.0 + 0.3 - DEFAULT_HEARTBEAT_S - 1e-9,
            "closed at {closed_at}"
        );
        assert_eq!(board.timeouts(), 1);
    }

    #[test]
    fn one_lost_frame_in_two_does_not_close_the_valves() {
        let (board, seen) = drive(2.0, 2);
        assert!(
            seen.iter()
                .filter(|(t, _)| (0.3..2.0).contains(t))
                .all(|(_, closed)| !closed)
        );
        assert_eq!(board.timeouts(), 1, "only the cut closes them");
    }
}
