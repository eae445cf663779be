//! Image files in, owned 8-bit luma buffers out.
//!
//! Colour images are converted to Rec. 601 luma by `sflm_core::rgb_to_luma`, the conversion
//! `sflm run` applies to its frames (the `image` crate's `to_luma8()` uses Rec. 709 weights,
//! which would give `pair` and `run` different depths on the same colour frames); grey images
//! are used as they are, 16-bit ones scaled to 8 bits. Errors name the frame ("frame A") and the file, and tell
//! a file that cannot be read from one that cannot be decoded.

use std::fmt;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use image::{ImageFormat, ImageReader};
use sflm_core::LumaView;

/// A decoded frame: tightly packed 8-bit luma pixels and the file it came from.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Which frame of the pair, for messages: "frame A" or "frame B".
    pub label: &'static str,
    /// The file it was decoded from.
    pub path: PathBuf,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height` rows of `width` pixels, no padding.
    pub pixels: Vec<u8>,
    /// The packed RGB of a colour image (the per-pixel vegetation index reads it); `None` for a
    /// grey one.
    pub rgb: Option<Vec<u8>>,
}

impl Frame {
    /// Reads and decodes `path` (PNG or JPEG) to luma; `label` names the frame in errors.
    pub fn load(path: &Path, label: &'static str) -> Result<Frame> {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read {label} '{}'", path.display()))?;
        let decode = || -> Result<(image::GrayImage, Option<Vec<u8>>)> {
            let mut reader = ImageReader::new(Cursor::new(&bytes[..]));
            // The extension is the fallback; the file's magic bytes win when they are known.
            if let Ok(format) = ImageFormat::from_path(path) {
                reader.set_format(format);
            }
            let img = reader.with_guessed_format()?.decode()?;
            Ok(if img.color().has_color() {
                let rgb = img.into_rgb8();
                let mut luma = image::GrayImage::new(rgb.width(), rgb.height());
                sflm_core::rgb_to_luma(rgb.as_raw(), &mut luma);
                (luma, Some(rgb.into_raw()))
            } else {
                (img.into_luma8(), None)
            })
        };
        // A corrupt JPEG can trip an assertion of image's JPEG decoder (found by fuzzing): an
        // error naming the file, not a crash.
        let contained = sflm_io::catch_decoder_panic(decode)
            .unwrap_or_else(|reason| Err(anyhow::anyhow!("corrupt image: the decoder failed on it ({reason})")));
        let (luma, rgb) = contained.with_context(|| {
            format!(
                "cannot decode {label} '{}' (expected a PNG or JPEG image)",
                path.display()
            )
        })?;
        let (width, height) = (luma.width() as usize, luma.height() as usize);
        let frame = Frame {
            label,
            path: path.to_path_buf(),
            width,
            height,
            pixels: luma.into_raw(),
            rgb,
        };
        // Refuse sizes the core cannot take now, with the file's name, rather than later.
        frame.view()?;
        Ok(frame)
    }

    /// The frame as a view for the matchers.
    pub fn view(&self) -> Result<LumaView<'_>> {
        LumaView::new(&self.pixels, self.width, self.height).with_context(|| format!("{self} cannot be matched"))
    }

    /// `WIDTHxHEIGHT`.
    pub fn size(&self) -> String {
        format!("{}x{}", self.width, self.height)
    }
}

impl fmt::Display for Frame {
    /// `frame A 'a.png'`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} '{}'", self.label, self.path.display())
    }
}

/// Loads both frames of a pair and checks that they have the same size.
pub fn load_pair(a: &Path, b: &Path) -> Result<(Frame, Frame)> {
    let a = Frame::load(a, "frame A")?;
    let b = Frame::load(b, "frame B")?;
    if (a.width, a.height) != (b.width, b.height) {
        anyhow::bail!(
            "{a} is {} but {b} is {}; the two frames of a pair must have the same size",
            a.size(),
            b.size()
        );
    }
    Ok((a, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_frames_are_rec601_luma_as_the_controller_sees_them() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("green.png");
        // Saturated green, where Rec. 601 (149) and Rec. 709 (182) differ most, and a grey.
        let img = image::RgbImage::from_fn(64, 16, |x, _| {
            if x < 32 {
                image::Rgb([0, 255, 0])
            } else {
                image::Rgb([90, 90, 90])
            }
        });
        img.save(&path).unwrap();
        let f = Frame::load(&path, "frame A").unwrap();
        assert_eq!(f.pixels[0], sflm_core::luma601(0, 255, 0));
        assert_eq!(f.pixels[0], 149);
        assert_eq!(f.pixels[40], 90);
        let grey = dir.path().join("grey.png");
        image::GrayImage::from_pixel(64, 16, image::Luma([77]))
            .save(&grey)
            .unwrap();
        assert!(Frame::load(&grey, "frame B").unwrap().pixels.iter().all(|&p| p == 77));
    }
}
