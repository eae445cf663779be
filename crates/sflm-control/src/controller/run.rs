//! The run loop: [`Controller::run`] and [`Controller::run_paced`] read frames and speeds from
//! their sources and give out every step in time order — each frame, each skipped or stalled
//! frame, each step without a speed, and the valve ticks between frames.
//!
//! Kept apart from the pipeline of one frame ([`Controller::process`]), which it drives; it
//! only adds the sources' failures and the ticks' timing.

use super::{Controller, LoopError, Step};
use crate::device::NoSpeed;
use crate::source::{BadFrame, FrameRef, FrameSource, SourceError, SpeedSource, Stalled};

impl Controller {
    /// Runs the loop to the end of `frames`, calling `on_step` after every step: each frame,
    /// each skipped frame and each valve tick between frames, in time order.
    pub fn run(
        &mut self,
        frames: &mut dyn FrameSource,
        speed: &mut dyn SpeedSource,
        on_step: &mut dyn FnMut(&Step<'_>) -> Result<(), SourceError>,
    ) -> Result<(), LoopError> {
        self.run_paced(frames, speed, &mut |_| {}, on_step)
    }

    /// [`Controller::run`], calling `pace(t_s)` before each step at stream time `t_s`: a
    /// pacer that sleeps until then plays a file as a camera delivers it, and applies the valve
    /// ticks at their time (the frame is read ahead, processed at its time).
    pub fn run_paced(
        &mut self,
        frames: &mut dyn FrameSource,
        speed: &mut dyn SpeedSource,
        pace: &mut dyn FnMut(f64),
        on_step: &mut dyn FnMut(&Step<'_>) -> Result<(), SourceError>,
    ) -> Result<(), LoopError> {
        loop {
            let after = self.last_index;
            let frame = match frames.next_frame() {
                Ok(Some(frame)) => frame,
                Ok(None) => return Ok(()),
                Err(source) => {
                    if let Some(stalled) = source.downcast_ref::<Stalled>() {
                        let step = self.stall(stalled.waited_s);
                        let index = step.index;
                        on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })?;
                        continue;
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
                    continue;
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
                        continue;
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
        }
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

    /// The valve ticks after the last step and before `t_s`.
    fn ticks_until(
        &mut self,
        t_s: f64,
        speed: &mut dyn SpeedSource,
        pace: &mut dyn FnMut(f64),
        on_step: &mut dyn FnMut(&Step<'_>) -> Result<(), SourceError>,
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
            on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })?;
        }
        Ok(())
    }
}
