//! [`Y4mWriter`]: packed RGB frames written as a YUV4MPEG2 stream (the overlay video).

use std::fmt;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

use sflm_core::check_range;

use super::header::{Colorspace, FrameRate};
use crate::error::Error;
use crate::yuv;
use crate::{MAX_PIXELS, MAX_SIDE_PX};

/// Writes packed RGB frames as a YUV4MPEG2 stream (BT.601 limited range), e.g. the overlay of
/// `sflm run --overlay out.y4m`. Subsampled chroma is the mean of the pixels a sample covers.
///
/// [`Colorspace::C444`] keeps a mask's pixel-sharp edges in colour; [`Colorspace::C420jpeg`] is
/// half the size and what every player reads.
pub struct Y4mWriter<W: Write> {
    out: W,
    what: String,
    width_px: usize,
    height_px: usize,
    colorspace: Colorspace,
    y: Vec<u8>,
    cb: Vec<u8>,
    cr: Vec<u8>,
    frames: u64,
}

impl<W: Write> fmt::Debug for Y4mWriter<W> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Y4mWriter")
            .field("what", &self.what)
            .field("width_px", &self.width_px)
            .field("height_px", &self.height_px)
            .field("colorspace", &self.colorspace)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl Y4mWriter<BufWriter<File>> {
    /// Creates (or truncates) the file `path` and writes the header.
    pub fn create(
        path: impl AsRef<Path>,
        width_px: usize,
        height_px: usize,
        rate: FrameRate,
        colorspace: Colorspace,
    ) -> Result<Self, Error> {
        let path = path.as_ref();
        let what = path.display().to_string();
        let file = File::create(path).map_err(|source| Error::Io {
            what: what.clone(),
            source,
        })?;
        Self::new(BufWriter::new(file), what, width_px, height_px, rate, colorspace)
    }
}

impl<W: Write> Y4mWriter<W> {
    /// Writes the header of a `width_px × height_px` stream (each `1 ..= MAX_SIDE_PX`, at most
    /// [`MAX_PIXELS`] pixels, as the reader accepts) to `out`; `what` names it in errors.
    pub fn new(
        mut out: W,
        what: String,
        width_px: usize,
        height_px: usize,
        rate: FrameRate,
        colorspace: Colorspace,
    ) -> Result<Self, Error> {
        let side = |name, v: usize| check_range(name, v as f64, 1.0, MAX_SIDE_PX as f64);
        side("width_px", width_px)?;
        side("height_px", height_px)?;
        if width_px * height_px > MAX_PIXELS {
            return Err(Error::TooLarge {
                what,
                width_px,
                height_px,
                max_pixels: MAX_PIXELS,
            });
        }
        let rate = FrameRate::new(rate.num, rate.den)?;
        writeln!(
            out,
            "YUV4MPEG2 W{width_px} H{height_px} F{rate} Ip A1:1 C{}",
            colorspace.tag()
        )
        .map_err(|source| Error::Io {
            what: what.clone(),
            source,
        })?;
        Ok(Self {
            out,
            what,
            width_px,
            height_px,
            colorspace,
            y: Vec::new(),
            cb: Vec::new(),
            cr: Vec::new(),
            frames: 0,
        })
    }

    /// Writes one frame: packed RGB, at least `3 × width_px × height_px` bytes (the first ones
    /// are used, as in a [`FrameRef`](sflm_control::FrameRef)).
    pub fn write_frame(&mut self, rgb: &[u8]) -> Result<(), Error> {
        let (w, h) = (self.width_px, self.height_px);
        let need = 3 * w * h;
        if rgb.len() < need {
            return Err(Error::ShortFrame {
                what: self.what.clone(),
                got: rgb.len(),
                expected: need,
                width_px: w,
                height_px: h,
            });
        }
        let chroma = self.colorspace.chroma();
        yuv::from_rgb(&rgb[..need], w, h, chroma, &mut self.y, &mut self.cb, &mut self.cr);
        let mut write = || -> io::Result<()> {
            self.out.write_all(b"FRAME\n")?;
            self.out.write_all(&self.y)?;
            self.out.write_all(&self.cb)?;
            self.out.write_all(&self.cr)
        };
        write().map_err(|source| Error::Io {
            what: self.what.clone(),
            source,
        })?;
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Flushes and hands back the writer.
    pub fn finish(mut self) -> Result<W, Error> {
        self.out.flush().map_err(|source| Error::Io {
            what: self.what.clone(),
            source,
        })?;
        Ok(self.out)
    }
}
