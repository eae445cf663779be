//! The frame sources a run adds to the devices' and the simulator's: a recording directory's
//! frames, and the portrait rotation every source can go through. (The simulated pass is
//! `sflm_sim::pass::SimFrames`; files, streams and cameras are `sflm-io`'s.)

use sflm_control::{FrameRef, FrameSource, SourceError};
use sflm_sim::Recording;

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
