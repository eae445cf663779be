//! The simulated pass as the controller's input: [`SimFrames`], a
//! [`sflm_control::FrameSource`] that renders each frame in memory when it is asked for.

use std::borrow::Cow;

use sflm_control::{FrameRef, FrameSource, SourceError};

use crate::recording::TrajectorySample;
use crate::render::{Frame, Renderer};
use crate::scene::Scene;

/// The simulated pass as a frame source: each frame rendered in memory when it is asked for,
/// from a scene and trajectory that are owned (`sflm run`) or borrowed (`sflm eval spray`).
pub struct SimFrames<'a> {
    scene: Cow<'a, Scene>,
    renderer: Renderer,
    trajectory: Cow<'a, [TrajectorySample]>,
    frame: Frame,
    next: usize,
    progress: Option<&'a mut (dyn FnMut(usize, usize) + Send)>,
}

impl<'a> SimFrames<'a> {
    /// One frame per trajectory sample, rendered by `renderer`.
    pub fn new(scene: Cow<'a, Scene>, renderer: Renderer, trajectory: impl Into<Cow<'a, [TrajectorySample]>>) -> Self {
        Self {
            scene,
            renderer,
            trajectory: trajectory.into(),
            frame: Frame::default(),
            next: 0,
            progress: None,
        }
    }

    /// Calls `progress(frames done, frames)` after each frame.
    pub fn with_progress(mut self, progress: &'a mut (dyn FnMut(usize, usize) + Send)) -> Self {
        self.progress = Some(progress);
        self
    }
}

impl std::fmt::Debug for SimFrames<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimFrames")
            .field("next", &self.next)
            .field("frames", &self.trajectory.len())
            .finish_non_exhaustive()
    }
}

impl FrameSource for SimFrames<'_> {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        let Some(sample) = self.trajectory.get(self.next) else {
            return Ok(None);
        };
        self.renderer.render(&self.scene, sample.x_m, &mut self.frame);
        self.next += 1;
        if let Some(progress) = self.progress.as_mut() {
            progress(self.next, self.trajectory.len());
        }
        Ok(Some(FrameRef {
            index: (self.next - 1) as u64,
            t_s: sample.t_s,
            rgb: &self.frame.rgb,
            width_px: self.frame.width,
            height_px: self.frame.height,
        }))
    }
}
