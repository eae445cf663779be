//! Frames read on a thread of their own, so that the loop is never stuck inside a source.
//!
//! A source that blocks — a camera that stops delivering, a pipe whose writer hangs, standard
//! input waiting for `ffmpeg` — would otherwise hold the loop inside `next_frame`: no valve tick,
//! no fail-safe, and a stop request (Ctrl-C, `SIGTERM`) unheard until the next frame. [`Prefetch`]
//! runs the source on a reader thread that copies each frame into a buffer of its own (two in
//! flight, recycled: no allocation per frame in steady state) and hands it over a bounded
//! channel. The loop's side waits in slices of [`POLL`] at most, and with
//! [`Prefetch::wait_until`] no longer than its next valve tick (the loop on the wall clock,
//! [`Controller::run_live`](crate::Controller::run_live), runs its ticks between two waits):
//!
//! * a stop flag set ends the stream at once (`Ok(None)`): the run writes its records and
//!   closes the valves even while the reader is blocked;
//! * with a timeout, no frame for that long returns [`Stalled`], on which the loop engages its
//!   frame fail-safe, and again after every further timeout until a frame arrives.
//!
//! A reader still blocked when the run ends is left to the end of the process (a thread blocked
//! in `read` cannot be interrupted portably); it holds nothing the run needs.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, sync_channel};
use std::time::{Duration, Instant};

use crate::source::{FrameRef, FrameSource, SourceError, Stalled};

/// How often the waiting side looks at the stop flag.
pub const POLL: Duration = Duration::from_millis(20);

/// A frame copied out of the source.
#[derive(Debug)]
struct Owned {
    index: u64,
    t_s: f64,
    width_px: usize,
    height_px: usize,
    rgb: Vec<u8>,
}

enum Message {
    Frame(Owned),
    Error(SourceError),
    End,
}

/// A [`FrameSource`] read on its own thread ([module doc](self)).
pub struct Prefetch {
    rx: Receiver<Message>,
    recycle: SyncSender<Vec<u8>>,
    current: Option<Owned>,
    stop: Arc<AtomicBool>,
    timeout: Option<Duration>,
    waiting_since: Option<Instant>,
    /// When the next [`Stalled`] is due, while waiting with a timeout.
    stall_at: Option<Instant>,
    ended: bool,
}

impl std::fmt::Debug for Prefetch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prefetch")
            .field("timeout", &self.timeout)
            .field("ended", &self.ended)
            .finish_non_exhaustive()
    }
}

impl Prefetch {
    /// Starts reading `source` on a new thread. `stop` ends the stream when set; `timeout`, if
    /// any, is how long to wait for a frame before [`Stalled`].
    pub fn spawn(
        mut source: Box<dyn FrameSource + Send>,
        stop: Arc<AtomicBool>,
        timeout: Option<Duration>,
    ) -> std::io::Result<Self> {
        // One frame being processed, one ready, one being read.
        let (tx, rx) = sync_channel::<Message>(1);
        let (recycle, recycled) = sync_channel::<Vec<u8>>(3);
        std::thread::Builder::new().name("sflm-frames".into()).spawn(move || {
            loop {
                let message = match source.next_frame() {
                    Ok(Some(f)) => {
                        // A buffer back from the loop, or a new one (the first frames).
                        let mut rgb: Vec<u8> = recycled.try_recv().unwrap_or_default();
                        rgb.clear();
                        rgb.extend_from_slice(f.rgb);
                        Message::Frame(Owned {
                            index: f.index,
                            t_s: f.t_s,
                            width_px: f.width_px,
                            height_px: f.height_px,
                            rgb,
                        })
                    }
                    Ok(None) => Message::End,
                    Err(e) if e.is::<crate::BadFrame>() => Message::Error(e),
                    Err(e) => {
                        let _ = tx.send(Message::Error(e));
                        return;
                    }
                };
                let end = matches!(message, Message::End);
                // The loop has gone (the run ended): nothing more to read for.
                if tx.send(message).is_err() || end {
                    return;
                }
            }
        })?;
        Ok(Self {
            rx,
            recycle,
            current: None,
            stop,
            timeout,
            waiting_since: None,
            stall_at: None,
            ended: false,
        })
    }
}

/// What a [`Prefetch::wait_until`] gave.
#[derive(Debug)]
pub enum Waited<'a> {
    /// The next frame.
    Frame(FrameRef<'a>),
    /// Nothing before the deadline: the loop runs what its clock has due and waits again.
    Idle,
    /// The end of the stream, or the stop flag set.
    End,
}

impl Prefetch {
    /// The stop flag this reader ends on.
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    /// Waits for the next frame until `until` at the latest: the loop that drives the valves
    /// on its own clock calls this with its next tick's time, so it never waits longer than a
    /// tick. With a timeout, no frame for that long since the last one is [`Stalled`], and
    /// again after every further timeout until a frame arrives.
    pub fn wait_until(&mut self, until: Instant) -> Result<Waited<'_>, SourceError> {
        if let Some(done) = self.current.take() {
            let _ = self.recycle.try_send(done.rgb);
        }
        if self.ended {
            return Ok(Waited::End);
        }
        let now = Instant::now();
        let since = *self.waiting_since.get_or_insert(now);
        if let Some(timeout) = self.timeout {
            let due = *self.stall_at.get_or_insert(now + timeout);
            if now >= due {
                self.stall_at = Some(now + timeout);
                return Err(Box::new(Stalled {
                    waited_s: since.elapsed().as_secs_f64(),
                }));
            }
        }
        loop {
            if self.stop.load(Ordering::SeqCst) {
                self.ended = true;
                return Ok(Waited::End);
            }
            let now = Instant::now();
            // The stall, the deadline or the stop flag's next look, whichever comes first.
            let mut wake = until.min(now + POLL);
            if let Some(due) = self.stall_at {
                wake = wake.min(due);
            }
            match self.rx.recv_timeout(wake.saturating_duration_since(now)) {
                Ok(Message::Frame(f)) => {
                    self.waiting_since = None;
                    self.stall_at = None;
                    let f = self.current.insert(f);
                    return Ok(Waited::Frame(FrameRef {
                        index: f.index,
                        t_s: f.t_s,
                        rgb: &f.rgb,
                        width_px: f.width_px,
                        height_px: f.height_px,
                    }));
                }
                Ok(Message::Error(e)) => {
                    self.waiting_since = None;
                    self.stall_at = None;
                    return Err(e);
                }
                Ok(Message::End) => {
                    self.ended = true;
                    return Ok(Waited::End);
                }
                // The reader went without a word: it panicked (the hook has said why).
                Err(RecvTimeoutError::Disconnected) => {
                    self.ended = true;
                    return Err("the frame reader stopped without ending the stream (it panicked)".into());
                }
                Err(RecvTimeoutError::Timeout) => {
                    let now = Instant::now();
                    if self.stall_at.is_some_and(|due| now >= due) {
                        self.stall_at = self.timeout.map(|t| now + t);
                        return Err(Box::new(Stalled {
                            waited_s: since.elapsed().as_secs_f64(),
                        }));
                    }
                    if now >= until {
                        return Ok(Waited::Idle);
                    }
                }
            }
        }
    }
}

impl FrameSource for Prefetch {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        // Waits in slices until something other than "nothing yet" comes (the borrow checker
        // does not let a loop return the frame of one call and call again: hence the probe).
        loop {
            match self.wait_until(Instant::now() + POLL)? {
                Waited::Idle => continue,
                Waited::End => return Ok(None),
                Waited::Frame(_) => break,
            }
        }
        let f = self
            .current
            .as_ref()
            .ok_or("the frame reader lost the frame it handed over")?;
        Ok(Some(FrameRef {
            index: f.index,
            t_s: f.t_s,
            rgb: &f.rgb,
            width_px: f.width_px,
            height_px: f.height_px,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BadFrame;

    /// Frames 0, 1, a bad one, then a wait of `stall` before frame 3, then the end.
    struct Slow {
        next: u64,
        stall: Duration,
        rgb: Vec<u8>,
    }

    impl FrameSource for Slow {
        fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
            let k = self.next;
            self.next += 1;
            match k {
                2 => {
                    return Err(Box::new(BadFrame {
                        index: 2,
                        t_s: Some(0.2),
                        reason: "corrupt".into(),
                    }));
                }
                3 => std::thread::sleep(self.stall),
                4.. => return Ok(None),
                _ => {}
            }
            self.rgb.fill(k as u8);
            Ok(Some(FrameRef {
                index: k,
                t_s: k as f64 / 10.0,
                rgb: &self.rgb,
                width_px: 2,
                height_px: 1,
            }))
        }
    }

    fn slow(stall_ms: u64) -> Box<dyn FrameSource + Send> {
        Box::new(Slow {
            next: 0,
            stall: Duration::from_millis(stall_ms),
            rgb: vec![0; 6],
        })
    }

    #[test]
    fn frames_bad_frames_and_the_end_come_through_in_order() {
        let stop = Arc::new(AtomicBool::new(false));
        let mut p = Prefetch::spawn(slow(0), stop, None).unwrap();
        for k in 0..2u8 {
            let f = p.next_frame().unwrap().unwrap();
            assert_eq!((f.index, f.rgb), (u64::from(k), &[k; 6][..]));
        }
        let e = p.next_frame().unwrap_err();
        assert_eq!(e.downcast_ref::<BadFrame>().unwrap().index, 2);
        assert_eq!(p.next_frame().unwrap().unwrap().rgb, &[3; 6]);
        assert!(p.next_frame().unwrap().is_none());
        assert!(p.next_frame().unwrap().is_none());
    }

    #[test]
    fn a_stall_is_reported_after_the_timeout_and_again_until_a_frame_comes() {
        let stop = Arc::new(AtomicBool::new(false));
        let mut p = Prefetch::spawn(slow(400), stop, Some(Duration::from_millis(100))).unwrap();
        p.next_frame().unwrap();
        p.next_frame().unwrap();
        assert!(p.next_frame().is_err()); // the bad frame
        let mut stalls = Vec::new();
        let frame = loop {
            match p.next_frame() {
                Ok(f) => break f.map(|f| f.index),
                Err(e) => stalls.push(e.downcast_ref::<Stalled>().expect("Stalled").waited_s),
            }
        };
        assert_eq!(frame, Some(3));
        assert!((1..=4).contains(&stalls.len()), "{stalls:?}");
        assert!(
            stalls.windows(2).all(|w| w[1] > w[0]),
            "the wait accumulates: {stalls:?}"
        );
    }

    #[test]
    fn the_stop_flag_ends_the_stream_while_the_reader_is_blocked() {
        let stop = Arc::new(AtomicBool::new(false));
        let mut p = Prefetch::spawn(slow(60_000), stop.clone(), None).unwrap();
        p.next_frame().unwrap();
        p.next_frame().unwrap();
        assert!(p.next_frame().is_err());
        let flag = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(100));
            flag.store(true, Ordering::SeqCst);
        });
        let t = Instant::now();
        assert!(p.next_frame().unwrap().is_none());
        assert!(t.elapsed() < Duration::from_secs(2), "{:?}", t.elapsed());
    }

    struct Panics;

    impl FrameSource for Panics {
        fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
            panic!("a bug in a decoder");
        }
    }

    #[test]
    fn a_reader_that_panics_is_an_error_not_the_end_of_the_stream() {
        let stop = Arc::new(AtomicBool::new(false));
        let mut p = Prefetch::spawn(Box::new(Panics), stop, None).unwrap();
        let e = p.next_frame().unwrap_err();
        assert!(e.to_string().contains("panicked"), "{e}");
    }
}
