//! The optical cross-check: the camera's own speed measure, from the shifts of each matched
//! pair, sent to the speed fusion as a sensor of its own (`--speed-source optical`). Kept apart
//! from the outputs: it reads the loop's steps and feeds an input.

use std::collections::VecDeque;
use std::sync::mpsc::Sender;

use sflm_control::{SensorEvent, SensorMessage, SpeedReading, Step, StepKind, optical_speed};

/// The optical speed sensor: reads each frame step, sends a reading for each matched pair.
pub(crate) struct Optical {
    pub(crate) sensor: usize,
    pub(crate) tx: Sender<SensorMessage>,
    pub(crate) focal_px: f64,
    /// `(frame, t_s)` of the last frames, to time a pair.
    pub(crate) times: VecDeque<(u64, f64)>,
    pub(crate) scratch: Vec<f32>,
    /// Readings sent, for the report.
    pub(crate) sent: u64,
}

impl Optical {
    /// The sensor `sensor` of the fusion, reached through `tx`.
    pub(crate) fn new(sensor: usize, tx: Sender<SensorMessage>, focal_px: f64) -> Self {
        Self {
            sensor,
            tx,
            focal_px,
            times: VecDeque::with_capacity(64),
            scratch: Vec::new(),
            sent: 0,
        }
    }

    /// Reads `step`; `offset_s` is the fusion's clock minus the frames' time.
    pub(crate) fn step(&mut self, step: &Step<'_>, offset_s: f64) {
        if step.kind != StepKind::Frame {
            return;
        }
        if self.times.len() == 64 {
            self.times.pop_front();
        }
        // The frame's own time (a step on the wall clock can be later: the frame came late).
        let frame_t_s = step.frame.map_or(step.t_s, |f| f.t_s);
        self.times.push_back((step.index, frame_t_s));
        let Some(gap) = step.gap_frames else {
            return;
        };
        let older = step.index.saturating_sub(gap as u64);
        let Some(&(_, t0)) = self.times.iter().find(|(k, _)| *k == older) else {
            return;
        };
        let Some(o) = optical_speed(
            step.shifts,
            step.canopy,
            step.canopy_band,
            self.focal_px,
            frame_t_s - t0,
            &mut self.scratch,
        ) else {
            return;
        };
        let t_s = frame_t_s + offset_s;
        let reading = SpeedReading {
            t_s,
            speed_mps: Some(o.speed_mps),
            odometer_m: None,
            fix: None,
        };
        if self
            .tx
            .send(SensorMessage {
                sensor: self.sensor,
                t_s,
                event: SensorEvent::Reading(reading),
            })
            .is_ok()
        {
            self.sent += 1;
        }
    }
}
