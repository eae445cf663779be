//! The per-frame pictures of a run: each frame's canopy mask (`--mask-out`) and its overlay
//! (`--overlay`, the paper's Figs. 15–16) as PNGs or one Y4M video. A frame's canopy belongs to
//! the frame it was decided on, which with the default profile is the frame a gap back.
//!
//! The pictures are drawn on the loop's thread (from the step's borrowed maps) and encoded and
//! written by a thread of their own through a bounded [`Queue`]: a slow or stalled disk costs
//! pictures (counted), never a late valve command.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use sflm_control::{RowSpan, Step};
use sflm_io::{Colorspace, FrameRate, Y4mWriter};

use crate::overlay::{Depth, OverlayInput, caption, mask_image, overlay_image};
use crate::queue::Queue;
use crate::{Context, Result};

/// Where the overlay goes.
pub(crate) enum OverlaySink {
    /// A PNG per frame.
    Dir(PathBuf),
    /// One Y4M video, opened at the first frame (its size) by the writer.
    Y4m(PathBuf),
}

/// A picture for the writer.
pub(crate) enum Job {
    /// A PNG to write.
    Png(PathBuf, image::DynamicImage),
    /// A frame of the overlay video.
    Y4m {
        path: PathBuf,
        width_px: usize,
        height_px: usize,
        fps: f64,
        rgb: Vec<u8>,
    },
}

/// The writer's side: the open video, the pictures it could not write and the first error.
#[derive(Default)]
pub(crate) struct Written {
    y4m: Option<(PathBuf, Y4mWriter<BufWriter<File>>)>,
    lost: u64,
    first_error: Option<String>,
}

impl Written {
    fn write(&mut self, job: Job) {
        let result = match job {
            Job::Png(path, img) => img.save(&path).with_context(|| format!("writing {}", path.display())),
            Job::Y4m {
                path,
                width_px,
                height_px,
                fps,
                rgb,
            } => self.video_frame(path, width_px, height_px, fps, &rgb),
        };
        if let Err(e) = result {
            self.lost += 1;
            self.first_error.get_or_insert_with(|| format!("{e:#}"));
        }
    }

    fn video_frame(&mut self, path: PathBuf, w: usize, h: usize, fps: f64, rgb: &[u8]) -> Result<()> {
        if self.y4m.is_none() {
            let rate = FrameRate::from_fps(fps).with_context(|| format!("the overlay {}", path.display()))?;
            let writer = Y4mWriter::create(&path, w, h, rate, Colorspace::C420jpeg)
                .with_context(|| format!("creating the overlay {}", path.display()))?;
            self.y4m = Some((path, writer));
        }
        if let Some((path, wr)) = self.y4m.as_mut() {
            // A frame of another size would corrupt the video: the loop refuses it first.
            wr.write_frame(rgb)
                .with_context(|| format!("writing the overlay {}", path.display()))?;
        }
        Ok(())
    }
}

/// Pictures queued at most before they are dropped (a few seconds of frames).
const PICTURE_QUEUE: usize = 64;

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
    /// The writer thread, started at the first picture.
    pub(crate) writer: Option<Queue<Job, Written>>,
}

impl Pictures {
    /// The file name of frame `k`'s picture: the frame's own name as PNG, or `00042.png`.
    fn name(&self, k: u64) -> String {
        match self.names.as_ref().and_then(|n| n.get(k as usize)) {
            Some(name) => Path::new(name).with_extension("png").to_string_lossy().into_owned(),
            None => format!("{k:05}.png"),
        }
    }

    /// Queues `job` for the writer (started at the first); a full queue drops it (counted).
    fn send(&mut self, job: Job) -> Result<()> {
        if self.writer.is_none() {
            let q = Queue::spawn("sflm-pictures", PICTURE_QUEUE, Written::default(), Written::write)
                .context("starting the pictures' writer")?;
            self.writer = Some(q);
        }
        if let Some(q) = self.writer.as_mut() {
            q.send(job);
        }
        Ok(())
    }

    /// Draws the step's mask and overlay, if asked, and queues them.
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
            self.send(Job::Png(path, mask.into()))?;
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
        let job = match &self.overlay {
            Some(OverlaySink::Dir(dir)) => Job::Png(dir.join(name), img.into()),
            Some(OverlaySink::Y4m(path)) => Job::Y4m {
                path: path.clone(),
                width_px: w,
                height_px: h,
                fps: self.fps,
                rgb: img.into_raw(),
            },
            None => return Ok(()),
        };
        self.send(job)
    }

    /// Queues the masks of the frames never decided, waits up to `wait` for the writer and
    /// closes the overlay video: the pictures lost (not written, or dropped by the queue) and
    /// the first error.
    pub(crate) fn finish(&mut self, wait: std::time::Duration) -> (u64, Option<String>) {
        // The last frames were never decided (no frame after them): "not analysed".
        if let Some(dir) = self.masks.clone() {
            let pending = std::mem::take(&mut self.pending);
            for (k, (w, h)) in pending {
                let path = dir.join(self.name(k));
                let img = image::GrayImage::from_pixel(w as u32, h as u32, image::Luma([128]));
                if let Err(e) = self.send(Job::Png(path, img.into())) {
                    return (1, Some(format!("{e:#}")));
                }
            }
        }
        let Some(mut q) = self.writer.take() else {
            return (0, None);
        };
        let dropped = q.dropped();
        let Some(mut written) = q.finish(wait) else {
            return (
                dropped,
                Some(
                    "the pictures' writer was still blocked at the end (a stalled disk): its last pictures are lost"
                        .into(),
                ),
            );
        };
        if let Some((path, w)) = written.y4m.take() {
            let end = w
                .finish()
                .map_err(crate::Error::from)
                .and_then(|mut inner| inner.flush().map_err(crate::Error::from))
                .with_context(|| format!("writing the overlay {}", path.display()));
            if let Err(e) = end {
                written.first_error.get_or_insert_with(|| format!("{e:#}"));
            }
        }
        (dropped + written.lost, written.first_error)
    }
}
