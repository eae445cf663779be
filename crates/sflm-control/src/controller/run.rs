//! The run loops: [`Controller::run`] and [`Controller::run_paced`] read frames and speeds from
//! their sources on stream time, [`Controller::run_live`] on the wall clock; all give out every
//! step in time order — each frame, each skipped or stalled frame, each step without a speed,
//! and the valve ticks between frames.
//!
//! **Stream time** (files played as fast as possible): the ticks between two frames are run
//! when the next frame arrives, at `tick_s` steps of its time: the same input gives the same
//! steps whatever the machine does.
//!
//! **The wall clock** (a camera, a pipe, a file played in real time): the valves must not wait
//! for the frames. [`Controller::run_live`] waits for a frame ([`Prefetch::wait_until`]) only
//! until the next tick is due, runs the ticks due by the clock with the speed source's odometer
//! and waits again, so the delay line's commands and the outputs' heartbeats keep their period
//! through any pause of the input, and the frame timeout's fail-safe comes on the same clock.
//! The clock maps wall time onto the frames' time from the earliest arrival seen (a camera's
//! frames come a latency after their time; a pipe's as fast as it delivers them); a file played
//! in real time is anchored at its first frame and each later frame held until its time. A
//! frame that comes after the ticks have passed its time (it was late) is processed on its own
//! time — the ring, the pairs, the decision — while the valves stay on the clock: its plan goes
//! onto the delay line, and commands already due are applied at once.
//!
//! Kept apart from the pipeline of one frame ([`Controller::process`]), which it drives; it
//! only adds the sources' failures and the ticks' timing.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use super::{Controller, LoopError, Step};
use crate::device::NoSpeed;
use crate::prefetch::{POLL, Prefetch, Waited};
use crate::source::{BadFrame, FrameRef, FrameSource, SourceError, SpeedSource, Stalled};

/// The sink a loop gives each step to.
type OnStep<'a> = dyn FnMut(&Step<'_>) -> Result<(), SourceError> + 'a;

/// How [`Controller::run_live`] maps the wall clock onto the frames' time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LivePace {
    /// A camera or a pipe: frames are processed as they come; the clock follows the earliest
    /// arrival seen (a frame can be late, never early).
    AsTheyCome,
    /// A file played in real time: the clock starts at the first frame and every later frame
    /// is held until its time.
    Hold,
}

/// The wall clock in the frames' time: `t0` at `base`.
#[derive(Debug, Clone, Copy)]
struct WallMap {
    anchor: Option<(Instant, f64)>,
}

impl WallMap {
    /// The frames' time now, once a frame has anchored the clock.
    fn now_s(&self) -> Option<f64> {
        self.anchor.map(|(base, t0)| t0 + base.elapsed().as_secs_f64())
    }

    /// The wall instant of the frames' time `t_s`.
    fn instant(&self, t_s: f64) -> Option<Instant> {
        let (base, t0) = self.anchor?;
        let ahead = t_s - t0;
        if !ahead.is_finite() {
            return None;
        }
        Some(base + Duration::from_secs_f64(ahead.clamp(0.0, 3600.0)))
    }

    /// A frame of time `t_s` arrived at `at`: the first anchors the clock; with
    /// [`LivePace::AsTheyCome`] one that came earlier than the clock says moves it forwards.
    fn arrived(&mut self, at: Instant, t_s: f64, pace: LivePace) {
        if !t_s.is_finite() {
            return;
        }
        match self.anchor {
            None => self.anchor = Some((at, t_s)),
            Some((base, t0)) => {
                let now_s = t0 + at.saturating_duration_since(base).as_secs_f64();
                if pace == LivePace::AsTheyCome && now_s < t_s {
                    self.anchor = Some((at, t_s));
                }
            }
        }
    }
}

impl Controller {
    /// Runs the loop to the end of `frames`, calling `on_step` after every step: each frame,
    /// each skipped frame and each valve tick between frames, in time order.
    pub fn run(
        &mut self,
        frames: &mut dyn FrameSource,
        speed: &mut dyn SpeedSource,
        on_step: &mut OnStep<'_>,
    ) -> Result<(), LoopError> {
        self.run_paced(frames, speed, &mut |_| {}, on_step)
    }

    /// [`Controller::run`], calling `pace(t_s)` before each step at stream time `t_s` (a test's
    /// probe, or a pacer; the valve ticks still wait for the next frame: a live input is run
    /// with [`Controller::run_live`]).
    pub fn run_paced(
        &mut self,
        frames: &mut dyn FrameSource,
        speed: &mut dyn SpeedSource,
        pace: &mut dyn FnMut(f64),
        on_step: &mut OnStep<'_>,
    ) -> Result<(), LoopError> {
        loop {
            let got = frames.next_frame();
            if !self.take(got, speed, pace, on_step)? {
                return Ok(());
            }
        }
    }

    /// Runs the loop on the wall clock to the end of `frames` or its stop flag: it waits for a
    /// frame ([`Prefetch::wait_until`]) only until the next valve tick is due, and runs the
    /// ticks due by the clock every [`ControllerConfig::tick_s`](super::ControllerConfig::tick_s)
    /// with the speed source's odometer, whatever the frames do; `pace` maps the clock onto the
    /// frames' time ([`LivePace`]); `arrived()` is called when a frame is taken up (after a
    /// hold), to time its processing. A frame that comes after the ticks passed its time is
    /// processed on its own time while the valves stay on the clock.
    pub fn run_live(
        &mut self,
        frames: &mut Prefetch,
        speed: &mut dyn SpeedSource,
        pace: LivePace,
        arrived: &mut dyn FnMut(),
        on_step: &mut OnStep<'_>,
    ) -> Result<(), LoopError> {
        let stop = frames.stop_flag();
        let mut clock = WallMap { anchor: None };
        loop {
            // What the source has first (the end of a file is not a tick late), then the ticks.
            let until = self.next_tick_at(&clock).unwrap_or_else(|| Instant::now() + POLL);
            let got = match frames.wait_until(until) {
                Ok(Waited::Idle) => {
                    if let Some(now_s) = clock.now_s() {
                        self.ticks_due(now_s, f64::INFINITY, speed, on_step)?;
                    }
                    continue;
                }
                Ok(Waited::End) => Ok(None),
                Ok(Waited::Frame(frame)) => {
                    clock.arrived(Instant::now(), frame.t_s, pace);
                    if pace == LivePace::Hold {
                        // Held until its time, the ticks before it run on the clock meanwhile.
                        while let Some(due) = clock.instant(frame.t_s)
                            && Instant::now() < due
                        {
                            if stop.load(Ordering::SeqCst) {
                                return Ok(());
                            }
                            if let Some(now_s) = clock.now_s() {
                                self.ticks_due(now_s, frame.t_s, speed, on_step)?;
                            }
                            let wake = self.next_tick_at(&clock).unwrap_or(due).min(due);
                            let now = Instant::now();
                            std::thread::sleep(wake.saturating_duration_since(now).min(POLL));
                        }
                    }
                    arrived();
                    Ok(Some(frame))
                }
                Err(e) => Err(e),
            };
            if !self.take(got, speed, &mut |_| {}, on_step)? {
                return Ok(());
            }
        }
    }

    /// The wall instant of the next valve tick, once the valves and the clock have a time.
    fn next_tick_at(&self, clock: &WallMap) -> Option<Instant> {
        let tick_s = self.config.tick_s;
        if tick_s <= 0.0 {
            return None;
        }
        clock.instant(self.valves.actuated_s()? + tick_s)
    }

    /// One answer of the frame source through the loop: the ticks up to the frame's time, then
    /// the frame, the skipped frame or the stall. False at the end of the stream.
    fn take(
        &mut self,
        got: Result<Option<FrameRef<'_>>, SourceError>,
        speed: &mut dyn SpeedSource,
        pace: &mut dyn FnMut(f64),
        on_step: &mut OnStep<'_>,
    ) -> Result<bool, LoopError> {
        let after = self.last_index;
        let frame = match got {
            Ok(Some(frame)) => frame,
            Ok(None) => return Ok(false),
            Err(source) => {
                if let Some(stalled) = source.downcast_ref::<Stalled>() {
                    let step = self.stall(stalled.waited_s);
                    let index = step.index;
                    on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })?;
                    return Ok(true);
                }
                let Some(bad) = source.downcast_ref::<BadFrame>() else {
                    return Err(LoopError::Frame { after, source });
                };
                let sample = match bad.t_s {
                    Some(t) if self.valves.actuated_s().is_none_or(|p| t > p) => {
                        self.ticks_until(t, speed, pace, on_step)?;
                        pace(t);
                        match speed.at(t) {
                            Ok(sample) => Some(sample),
                            Err(source) if source.is::<NoSpeed>() => None,
                            Err(source) => {
                                return Err(LoopError::Speed {
                                    frame: bad.index,
                                    t_s: t,
                                    source,
                                });
                            }
                        }
                    }
                    _ => None,
                };
                let step = self.skip(bad, sample)?;
                let index = step.index;
                on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })?;
                return Ok(true);
            }
        };
        if frame.t_s.is_finite() {
            self.ticks_until(frame.t_s, speed, pace, on_step)?;
        }
        pace(frame.t_s);
        let sample = match speed.at(frame.t_s) {
            Ok(sample) => sample,
            Err(source) => match source.downcast_ref::<NoSpeed>() {
                Some(no) => {
                    let step = self.no_speed(frame.t_s, frame.index, &no.reason);
                    let index = step.index;
                    on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })?;
                    return Ok(true);
                }
                None => {
                    return Err(LoopError::Speed {
                        frame: frame.index,
                        t_s: frame.t_s,
                        source,
                    });
                }
            },
        };
        let step = match self.misfit(&frame) {
            // A frame of another size among the camera's (a stray file in a directory, a
            // stream that changes size): skipped like any unusable frame.
            Some(reason) => {
                let bad = BadFrame {
                    index: frame.index,
                    t_s: Some(frame.t_s),
                    reason,
                };
                self.skip(&bad, Some(sample))?
            }
            None => self.process(&frame, sample)?,
        };
        let index = step.index;
        on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })?;
        Ok(true)
    }

    /// Why `frame` does not fit the camera (size, buffer), if it does not.
    fn misfit(&self, frame: &FrameRef<'_>) -> Option<String> {
        let (w, h) = (self.config.intrinsics.width_px, self.config.intrinsics.height_px);
        if (frame.width_px, frame.height_px) != (w, h) {
            Some(format!(
                "{}×{} px, expected the camera's {w}×{h} px",
                frame.width_px, frame.height_px
            ))
        } else if frame.rgb.len() < 3 * w * h {
            Some(format!(
                "{} bytes, expected at least {} (packed RGB of {w}×{h} px)",
                frame.rgb.len(),
                3 * w * h
            ))
        } else {
            None
        }
    }

    /// The valve ticks after the last step and before `t_s`, on stream time.
    fn ticks_until(
        &mut self,
        t_s: f64,
        speed: &mut dyn SpeedSource,
        pace: &mut dyn FnMut(f64),
        on_step: &mut OnStep<'_>,
    ) -> Result<(), LoopError> {
        let (Some(mut t), tick_s) = (self.valves.actuated_s(), self.config.tick_s) else {
            return Ok(());
        };
        if tick_s <= 0.0 {
            return Ok(());
        }
        // At most one second of ticks per gap: a stream that pauses longer does not flood.
        let limit = (1.0 / tick_s).ceil() as usize;
        for _ in 0..limit {
            t += tick_s;
            if t >= t_s - 0.25 * tick_s {
                break;
            }
            pace(t);
            self.tick_at(t, speed, on_step)?;
        }
        Ok(())
    }

    /// The valve ticks due by the clock at `now_s` (and before `before_s`, a frame held until
    /// its time), on the wall clock: every tick since the last step, or, further behind than a
    /// second (a machine that was suspended), one tick now.
    fn ticks_due(
        &mut self,
        now_s: f64,
        before_s: f64,
        speed: &mut dyn SpeedSource,
        on_step: &mut OnStep<'_>,
    ) -> Result<(), LoopError> {
        let (Some(mut t), tick_s) = (self.valves.actuated_s(), self.config.tick_s) else {
            return Ok(());
        };
        let until = now_s.min(before_s - 0.25 * tick_s);
        if tick_s <= 0.0 || !until.is_finite() {
            return Ok(());
        }
        let due = ((until - t) / tick_s).floor();
        if due < 1.0 {
            return Ok(());
        }
        let limit = (1.0 / tick_s).ceil();
        if due > limit {
            return self.tick_at(t + due * tick_s, speed, on_step);
        }
        for _ in 0..due as usize {
            t += tick_s;
            self.tick_at(t, speed, on_step)?;
        }
        Ok(())
    }

    /// One valve tick at `t`: the delay line advanced to the speed source's odometer then (or
    /// the no-speed fail-safe), given out.
    fn tick_at(&mut self, t: f64, speed: &mut dyn SpeedSource, on_step: &mut OnStep<'_>) -> Result<(), LoopError> {
        let index = self.last_seen.unwrap_or(0);
        let step = match speed.at(t) {
            Ok(sample) => self.tick(t, sample)?,
            Err(source) => match source.downcast_ref::<NoSpeed>() {
                Some(no) => self.no_speed(t, index, &no.reason),
                None => {
                    return Err(LoopError::Speed {
                        frame: index,
                        t_s: t,
                        source,
                    });
                }
            },
        };
        on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })
    }
}
