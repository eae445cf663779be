//! The per-frame pictures of a run: each frame's canopy mask (`--mask-out`) and its overlay
//! (`--overlay`, the paper's Figs. 15–16) as PNGs or one Y4M video. A frame's canopy belongs to
//! the frame it was decided on, which with the default profile is the frame a gap back.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use sflm_control::{RowSpan, Step};
use sflm_io::{Colorspace, FrameRate, Y4mWriter};

use crate::overlay::{Depth, OverlayInput, caption, mask_image, overlay_image};
use crate::{Context, Result};

/// Where the overlay goes.
pub(crate) enum OverlaySink {
    /// A PNG per frame.
    Dir(PathBuf),
    /// One Y4M video, opened at the first frame (its size).
    Y4m(PathBuf, Option<Y4mWriter<BufWriter<File>>>),
}

/// The per-frame pictures: masks and overlays.
pub(crate) struct Pictures {
    pub(crate) masks: Option<PathBuf>,
    pub(crate) overlay: Option<OverlaySink>,
    pub(crate) names: Option<Vec<String>>,
    pub(crate) fps: f64,
    pub(crate) focal_px: f64,
    pub(crate) depth_range_m: (f64, f64),
    pub(crate) threshold_pct: f64,
    pub(crate) zones: Vec<RowSpan>,
    /// Frames seen whose mask is not written yet (the default profile decides a frame once the
    /// next one arrived), with their sizes: written "not analysed" at the end.
    pub(crate) pending: std::collections::BTreeMap<u64, (usize, usize)>,
}

impl Pictures {
    /// The file name of frame `k`'s picture: the frame's own name as PNG, or `00042.png`.
    fn name(&self, k: u64) -> String {
        match self.names.as_ref().and_then(|n| n.get(k as usize)) {
            Some(name) => Path::new(name).with_extension("png").to_string_lossy().into_owned(),
            None => format!("{k:05}.png"),
        }
    }

    /// Writes the step's mask and overlay, if asked.
    pub(crate) fn frame(&mut self, step: &Step<'_>) -> Result<()> {
        let Some(frame) = step.frame else {
            return Ok(());
        };
        let (w, h) = (frame.width_px, frame.height_px);
        // The canopy belongs to the frame it was decided on (with the default profile the frame
        // a gap back, decided once the frame after it arrived).
        let decided = step.decided_frame.filter(|_| step.gap_frames.is_some());
        if let Some(dir) = &self.masks {
            let (index, mask) = match decided {
                Some(d) => (d.index, mask_image(step.canopy, w, h)),
                // Not matched: nothing analysed.
                None => (
                    step.index,
                    image::GrayImage::from_pixel(w as u32, h as u32, image::Luma([128])),
                ),
            };
            self.pending.insert(step.index, (w, h));
            self.pending.remove(&index);
            let path = dir.join(self.name(index));
            mask.save(&path)
                .with_context(|| format!("writing the mask {}", path.display()))?;
        }
        if self.overlay.is_none() {
            return Ok(());
        }
        let depth = step.baseline_m.map(|baseline_m| Depth {
            shifts: step.shifts,
            canopy: step.canopy,
            focal_px: self.focal_px,
            baseline_m,
            range_m: self.depth_range_m,
        });
        let text = caption(step);
        let img = overlay_image(&OverlayInput {
            rgb: decided.map_or(frame.rgb, |d| d.rgb),
            width_px: w,
            height_px: h,
            depth,
            zones: &self.zones,
            states: step.states,
            fractions: step.leaf_fractions,
            threshold_pct: Some(self.threshold_pct),
            caption: &text,
        })?;
        let name = self.name(step.index);
        match self.overlay.as_mut() {
            Some(OverlaySink::Dir(dir)) => {
                let path = dir.join(name);
                img.save(&path)
                    .with_context(|| format!("writing the overlay {}", path.display()))?;
            }
            Some(OverlaySink::Y4m(path, writer)) => {
                if writer.is_none() {
                    let rate =
                        FrameRate::from_fps(self.fps).with_context(|| format!("the overlay {}", path.display()))?;
                    *writer = Some(
                        Y4mWriter::create(&*path, w, h, rate, Colorspace::C420jpeg)
                            .with_context(|| format!("creating the overlay {}", path.display()))?,
                    );
                }
                if let Some(wr) = writer.as_mut() {
                    // A frame of another size would corrupt the video: the loop refuses it first.
                    wr.write_frame(img.as_raw())
                        .with_context(|| format!("writing the overlay {}", path.display()))?;
                }
            }
            None => {}
        }
        Ok(())
    }

    /// Writes the masks of the frames never decided and closes the overlay video.
    pub(crate) fn finish(&mut self) -> Result<()> {
        // The last frames were never decided (no frame after them): "not analysed".
        if let Some(dir) = &self.masks {
            for (&k, &(w, h)) in &self.pending {
                let path = dir.join(self.name(k));
                image::GrayImage::from_pixel(w as u32, h as u32, image::Luma([128]))
                    .save(&path)
                    .with_context(|| format!("writing the mask {}", path.display()))?;
            }
            self.pending.clear();
        }
        if let Some(OverlaySink::Y4m(path, writer)) = self.overlay.as_mut()
            && let Some(w) = writer.take()
        {
            let mut inner = w
                .finish()
                .with_context(|| format!("writing the overlay {}", path.display()))?;
            inner
                .flush()
                .with_context(|| format!("writing the overlay {}", path.display()))?;
        }
        Ok(())
    }
}
