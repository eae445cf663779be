//! The frame sources of `sflm run` that live in the command: a recording directory, and the
//! wrappers every source goes through (portrait rotation, the clean stop on Ctrl-C). The
//! simulated pass is `sflm_eval::spray::SimFrames`.

use std::sync::atomic::{AtomicBool, Ordering};

use sflm_control::{FrameRef, FrameSource, SourceError};
use sflm_eval::Recording;

use crate::sprayer::Rotation;

/// A recording's frames, decoded one at a time.
#[derive(Debug)]
pub struct RecordingFrames {
    /// The recording.
    pub rec: Recording,
    /// The next frame.
    pub next: usize,
    /// The frame buffer, reused.
    pub rgb: Vec<u8>,
}

impl FrameSource for RecordingFrames {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        if self.next >= self.rec.frames() {
            return Ok(None);
        }
        let k = self.next;
        self.next += 1;
        let t_nominal = k as f64 / self.rec.meta().camera.fps;
        let img = match self.rec.frame(k) {
            Ok(img) => img,
            // A frame file missing or corrupt: skip it, the loop counts it.
            Err(e) => {
                return Err(Box::new(sflm_control::BadFrame {
                    index: k as u64,
                    t_s: Some(self.rec.trajectory().get(k).map_or(t_nominal, |p| p.t_s)),
                    reason: e.to_string(),
                }));
            }
        };
        let t_s = self.rec.trajectory().get(k).map_or(t_nominal, |p| p.t_s);
        self.rgb = img.into_raw();
        Ok(Some(FrameRef {
            index: k as u64,
            t_s,
            rgb: &self.rgb,
            width_px: self.rec.meta().camera.width_px,
            height_px: self.rec.meta().camera.height_px,
        }))
    }
}

/// Turns every frame of `inner` a quarter turn (a camera on its side delivering landscape
/// frames), into its own buffer.
pub struct Rotated<S> {
    /// The source.
    pub inner: S,
    /// Which way.
    pub rotation: Rotation,
    /// The turned frame.
    pub rgb: Vec<u8>,
}

impl<S> std::fmt::Debug for Rotated<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rotated")
            .field("rotation", &self.rotation)
            .finish_non_exhaustive()
    }
}

/// Turns the packed RGB image `src` (`w × h`) a quarter turn into `dst` (`h × w`).
pub fn rotate(src: &[u8], w: usize, h: usize, rotation: Rotation, dst: &mut Vec<u8>) {
    dst.resize(w * h * 3, 0);
    // Output is h wide and w tall. Clockwise: out(x', y') = in(x = y', y = h − 1 − x').
    for yo in 0..w {
        for xo in 0..h {
            let (xi, yi) = match rotation {
                Rotation::Cw => (yo, h - 1 - xo),
                Rotation::Ccw => (w - 1 - yo, xo),
            };
            let i = (yi * w + xi) * 3;
            let o = (yo * h + xo) * 3;
            dst[o..o + 3].copy_from_slice(&src[i..i + 3]);
        }
    }
}

impl<S: FrameSource> FrameSource for Rotated<S> {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        let Some(f) = self.inner.next_frame()? else {
            return Ok(None);
        };
        let (w, h) = (f.width_px, f.height_px);
        if f.rgb.len() < w * h * 3 {
            return Err(format!(
                "frame {} holds {} bytes, expected {} (packed RGB)",
                f.index,
                f.rgb.len(),
                w * h * 3
            )
            .into());
        }
        rotate(f.rgb, w, h, self.rotation, &mut self.rgb);
        Ok(Some(FrameRef {
            rgb: &self.rgb,
            width_px: h,
            height_px: w,
            ..f
        }))
    }
}

/// Ends the stream cleanly when `stop` is set (Ctrl-C): the loop returns and every log and
/// report is written.
pub struct Stoppable<'a> {
    /// The source.
    pub inner: &'a mut dyn FrameSource,
    /// Set by the signal handler.
    pub stop: &'a AtomicBool,
}

impl std::fmt::Debug for Stoppable<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Stoppable").finish_non_exhaustive()
    }
}

impl FrameSource for Stoppable<'_> {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        if self.stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        self.inner.next_frame()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quarter_turn_each_way_and_back() {
        // 3 × 2 image, pixel value = its index.
        let src: Vec<u8> = (0..6).flat_map(|i| [i, i, i]).collect();
        let mut cw = Vec::new();
        rotate(&src, 3, 2, Rotation::Cw, &mut cw);
        // Clockwise: the left column (0, 3) read bottom-up becomes the top row.
        let grey: Vec<u8> = cw.chunks(3).map(|p| p[0]).collect();
        assert_eq!(grey, vec![3, 0, 4, 1, 5, 2]);
        let mut back = Vec::new();
        rotate(&cw, 2, 3, Rotation::Ccw, &mut back);
        assert_eq!(back, src);
    }
}
