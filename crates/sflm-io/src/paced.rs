//! Playing a recording as a camera delivers it (`sflm run --realtime`).

use std::time::{Duration, Instant};

use sflm_control::{BadFrame, FrameRef, FrameSource, SourceError};

use crate::error::{Error, check};

/// What [`Paced`] reads the time from and sleeps on; a test gives one that records the sleeps
/// and advances by them, so it neither waits nor depends on the machine's timing.
pub trait Clock {
    /// Time since an origin of the clock's choosing; never decreases.
    fn now(&mut self) -> Duration;
    /// Sleeps for `d`.
    fn sleep(&mut self, d: Duration);
}

/// The machine's monotonic clock and `std::thread::sleep`.
#[derive(Debug, Clone, Copy)]
pub struct SystemClock {
    origin: Instant,
}

impl Default for SystemClock {
    fn default() -> Self {
        Self { origin: Instant::now() }
    }
}

impl Clock for SystemClock {
    fn now(&mut self) -> Duration {
        self.origin.elapsed()
    }

    fn sleep(&mut self, d: Duration) {
        std::thread::sleep(d);
    }
}

/// A [`FrameSource`] that delivers each frame of `S` when it is due: frame `t_s` at
/// `(t_s − t_first) / speed` after the first was delivered. A [`BadFrame`] with a time is paced
/// the same way.
///
/// A frame already late (reading or the caller's work took longer) is delivered at once, and
/// none is dropped: a slow loop falls behind instead of losing frames, and the frames after it
/// catch up, since each is due relative to the first, not to the one before.
#[derive(Debug)]
pub struct Paced<S, C = SystemClock> {
    inner: S,
    clock: C,
    speed: f64,
    /// The first frame's time and when it was delivered.
    origin: Option<(f64, Duration)>,
}

impl<S: FrameSource> Paced<S> {
    /// `inner` played in real time on the machine's clock.
    pub fn new(inner: S) -> Self {
        Self {
            inner,
            clock: SystemClock::default(),
            speed: 1.0,
            origin: None,
        }
    }
}

impl<S: FrameSource, C: Clock> Paced<S, C> {
    /// `inner` played `speed` times faster than real time (`0.001 ..= 1000`) on `clock`.
    pub fn with_clock(inner: S, clock: C, speed: f64) -> Result<Self, Error> {
        check("speed", speed, 0.001, 1000.0, "0.001 ..= 1000")?;
        Ok(Self {
            inner,
            clock,
            speed,
            origin: None,
        })
    }

    /// The source paced.
    pub fn inner(&self) -> &S {
        &self.inner
    }

    /// The source paced, mutably.
    pub fn inner_mut(&mut self) -> &mut S {
        &mut self.inner
    }

    /// The clock.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// The source back.
    pub fn into_inner(self) -> S {
        self.inner
    }
}

/// Sleeps until frame `t_s` is due; the first frame sets the origin.
fn wait<C: Clock>(clock: &mut C, origin: &mut Option<(f64, Duration)>, speed: f64, t_s: f64) {
    if !t_s.is_finite() {
        return;
    }
    let now = clock.now();
    let (t0, wall0) = *origin.get_or_insert((t_s, now));
    let Ok(offset) = Duration::try_from_secs_f64((t_s - t0) / speed) else {
        // Before the first frame (a source whose clock went back): not waited for.
        return;
    };
    if let Some(d) = wall0
        .checked_add(offset)
        .and_then(|due| due.checked_sub(now))
        .filter(|d| !d.is_zero())
    {
        clock.sleep(d);
    }
}

impl<S: FrameSource, C: Clock> FrameSource for Paced<S, C> {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        let r = self.inner.next_frame();
        let t_s = match &r {
            Ok(Some(f)) => Some(f.t_s),
            Ok(None) => None,
            Err(e) => e.downcast_ref::<BadFrame>().and_then(|b| b.t_s),
        };
        if let Some(t_s) = t_s {
            wait(&mut self.clock, &mut self.origin, self.speed, t_s);
        }
        r
    }
}
