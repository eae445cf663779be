//! Frames from a directory of PNG or JPEG files.

use std::cell::Cell;
use std::cmp::Ordering;
use std::ffi::OsStr;
use std::io::{BufRead, Cursor, Seek};
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::Once;

use image::{ColorType, ImageDecoder, ImageReader};
use sflm_control::{BadFrame, FrameRef, FrameSource, SourceError};
use sflm_core::check_range;

use crate::error::Error;
use crate::{MAX_PIXELS, MAX_SIDE_PX};

/// The extensions read, compared without regard to case.
const EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// Frames from the PNG and JPEG files of a directory, in the natural order of their names
/// (`frame2.png` before `frame10.png`, see [`natural_cmp`]); other files and subdirectories are
/// ignored. Frame `k` is the `k`-th file, at `t_s = k / fps`.
///
/// Grey, grey + alpha, RGB and RGBA images, 8 or 16 bits, are delivered as packed 8-bit RGB
/// (alpha dropped) in one buffer reused from frame to frame. A file that cannot be read or
/// decoded is a [`BadFrame`] naming it, and the next call goes on with the next file.
///
/// The frame size ([`ImageDirSource::dimensions`]) is the one most of the first
/// [`FRAME_SIZE_SAMPLE`] images that decode have (the earliest of the most common sizes on a tie), not
/// the first image's alone: one odd image at the head of a directory (a thumbnail, a test shot)
/// would otherwise make every frame of the camera "the wrong size". A frame of another size is
/// delivered as it is: the controller refuses it.
#[derive(Debug)]
pub struct ImageDirSource {
    dir: PathBuf,
    files: Vec<PathBuf>,
    fps: f64,
    next: usize,
    dimensions: (usize, usize),
    raw: Vec<u8>,
    rgb: Vec<u8>,
}

/// How many images that decode [`ImageDirSource::open`] reads to learn the frame size: an odd
/// one among them is outvoted by the others, and five decodes cost little at the start.
pub const FRAME_SIZE_SAMPLE: usize = 5;

/// The size most of `sizes` have; on a tie the one seen first. `None` when `sizes` is empty.
fn majority(sizes: &[(usize, usize)]) -> Option<(usize, usize)> {
    let count = |s: &(usize, usize)| sizes.iter().filter(|&t| t == s).count();
    // `max_by_key` keeps the last of equal keys: look from the end to keep the first.
    sizes.iter().rev().max_by_key(|s| count(s)).copied()
}

impl ImageDirSource {
    /// Lists the images of `dir`, to be delivered at `fps` (`0.001 ..= 100000`), and decodes
    /// until [`FRAME_SIZE_SAMPLE`] succeed (or the images run out) to learn
    /// [`ImageDirSource::dimensions`], their most common size. Errors when `dir` is missing, is
    /// not a directory, holds no image, or none of them decodes.
    pub fn open(dir: impl AsRef<Path>, fps: f64) -> Result<Self, Error> {
        check_range("fps", fps, 0.001, 100_000.0)?;
        let dir = dir.as_ref().to_path_buf();
        let io_err = |source| Error::Io {
            what: format!("image directory {}", dir.display()),
            source,
        };
        match std::fs::metadata(&dir) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(Error::DirMissing { dir }),
            Err(e) => return Err(io_err(e)),
            Ok(m) if !m.is_dir() => return Err(Error::NotADirectory { dir }),
            Ok(_) => {}
        }
        let mut files = Vec::new();
        for entry in std::fs::read_dir(&dir).map_err(io_err)? {
            let path = entry.map_err(io_err)?.path();
            let is_image = path
                .extension()
                .and_then(OsStr::to_str)
                .is_some_and(|e| EXTENSIONS.iter().any(|x| x.eq_ignore_ascii_case(e)));
            if is_image && path.is_file() {
                files.push(path);
            }
        }
        if files.is_empty() {
            return Err(Error::NoImages { dir });
        }
        files.sort_by(|a, b| {
            let (a, b) = (a.file_name().unwrap_or_default(), b.file_name().unwrap_or_default());
            natural_cmp(&a.to_string_lossy(), &b.to_string_lossy()).then_with(|| a.cmp(b))
        });
        let (mut raw, mut rgb) = (Vec::new(), Vec::new());
        let mut first_error = None;
        let mut sizes = Vec::with_capacity(FRAME_SIZE_SAMPLE);
        for path in &files {
            match decode_into(path, &mut raw, &mut rgb) {
                Ok(size) => sizes.push(size),
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
            if sizes.len() == FRAME_SIZE_SAMPLE {
                break;
            }
        }
        match majority(&sizes) {
            Some(dimensions) => Ok(Self {
                dir,
                fps,
                next: 0,
                dimensions,
                raw,
                rgb,
                files,
            }),
            None => Err(Error::NoImageDecodes {
                dir,
                count: files.len(),
                first: first_error.unwrap_or_default(),
            }),
        }
    }

    /// Width and height of the frames, pixels: the most common size of the first
    /// [`FRAME_SIZE_SAMPLE`] images that decode.
    pub fn dimensions(&self) -> (usize, usize) {
        self.dimensions
    }

    /// Frames per second.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// How many images the directory held when opened.
    pub fn frame_count(&self) -> usize {
        self.files.len()
    }

    /// The file name of frame `k` (to write its mask under the same name).
    pub fn name(&self, k: u64) -> Option<&OsStr> {
        self.path(k).and_then(Path::file_name)
    }

    /// The path of frame `k`.
    pub fn path(&self, k: u64) -> Option<&Path> {
        usize::try_from(k)
            .ok()
            .and_then(|k| self.files.get(k))
            .map(PathBuf::as_path)
    }
}

impl FrameSource for ImageDirSource {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        let k = self.next;
        let Some(path) = self.files.get(k) else {
            return Ok(None);
        };
        self.next += 1;
        let t_s = k as f64 / self.fps;
        let (width_px, height_px) = decode_into(path, &mut self.raw, &mut self.rgb).map_err(|reason| BadFrame {
            index: k as u64,
            t_s: Some(t_s),
            reason,
        })?;
        Ok(Some(FrameRef {
            index: k as u64,
            t_s,
            rgb: &self.rgb[..3 * width_px * height_px],
            width_px,
            height_px,
        }))
    }
}

/// Decodes `path` to packed RGB in `rgb` (through `raw` unless it already is RGB8); the error
/// names the file and gives the decoder's message.
fn decode_into(path: &Path, raw: &mut Vec<u8>, rgb: &mut Vec<u8>) -> Result<(usize, usize), String> {
    let what = path.display().to_string();
    let reader = ImageReader::open(path).map_err(|source| Error::Io {
        what: what.clone(),
        source,
    });
    reader
        .and_then(|r| decode(r, &what, raw, rgb))
        .map_err(|e| e.to_string())
}

/// Decodes one PNG or JPEG image held in memory to packed 8-bit RGB in `rgb`, exactly as
/// [`ImageDirSource`] decodes each of its files, and gives its width and height, pixels.
///
/// Grey, grey + alpha, RGB and RGBA, 8 or 16 bits, are read (alpha dropped, 16-bit samples
/// rounded to 8); the format is told by the bytes. `raw` holds the decoded samples when they are
/// not already RGB8; both buffers are resized and can be reused from image to image. `what`
/// names the image in errors.
///
/// An image whose header gives a side of 0 or above [`MAX_SIDE_PX`], or more than
/// [`MAX_PIXELS`] pixels, is refused before the buffers grow for it; within those limits
/// the buffers take the header's size before the pixels are decoded. A corrupt JPEG that makes
/// the decoder itself panic is [`Error::DecoderPanic`].
///
/// ```
/// let mut png = Vec::new();
/// image::RgbImage::from_pixel(3, 2, image::Rgb([10, 20, 30]))
///     .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
/// let (mut raw, mut rgb) = (Vec::new(), Vec::new());
/// assert_eq!(sflm_io::decode_frame_bytes(&png, "memory", &mut raw, &mut rgb)?, (3, 2));
/// assert_eq!(&rgb[..3], &[10, 20, 30]);
/// let e = sflm_io::decode_frame_bytes(b"not an image", "memory", &mut raw, &mut rgb).unwrap_err();
/// assert!(e.to_string().starts_with("memory: "), "{e}");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn decode_frame_bytes(
    bytes: &[u8],
    what: &str,
    raw: &mut Vec<u8>,
    rgb: &mut Vec<u8>,
) -> Result<(usize, usize), Error> {
    decode(ImageReader::new(Cursor::new(bytes)), what, raw, rgb)
}

/// The decoding shared by files and bytes: from the reader on, both are the same code (a file's
/// reader also knows the format its extension names, which the bytes' content overrides).
fn decode<R: BufRead + Seek>(
    reader: ImageReader<R>,
    what: &str,
    raw: &mut Vec<u8>,
    rgb: &mut Vec<u8>,
) -> Result<(usize, usize), Error> {
    let fail = |source| Error::Image {
        what: what.to_owned(),
        source,
    };
    let reader = reader.with_guessed_format().map_err(|source| Error::Io {
        what: what.to_owned(),
        source,
    })?;
    let decoder = reader.into_decoder().map_err(fail)?;
    let (w, h) = decoder.dimensions();
    let (w, h) = (w as usize, h as usize);
    if w == 0 || h == 0 || w > MAX_SIDE_PX || h > MAX_SIDE_PX || w * h > MAX_PIXELS {
        return Err(Error::ImageSize {
            what: what.to_owned(),
            width_px: w,
            height_px: h,
            max_side_px: MAX_SIDE_PX,
            max_pixels: MAX_PIXELS,
        });
    }
    let color = decoder.color_type();
    let n = w * h;
    if color == ColorType::Rgb8 {
        rgb.resize(3 * n, 0);
        read_contained(decoder, rgb, what)?;
        return Ok((w, h));
    }
    let channels = match color {
        ColorType::L8 | ColorType::L16 => 1,
        ColorType::La8 | ColorType::La16 => 2,
        ColorType::Rgb16 => 3,
        ColorType::Rgba8 | ColorType::Rgba16 => 4,
        other => {
            return Err(Error::ColourType {
                what: what.to_owned(),
                found: format!("{other:?}"),
            });
        }
    };
    let wide = matches!(
        color,
        ColorType::L16 | ColorType::La16 | ColorType::Rgb16 | ColorType::Rgba16
    );
    raw.resize(n * channels * if wide { 2 } else { 1 }, 0);
    read_contained(decoder, raw, what)?;
    rgb.resize(3 * n, 0);
    if wide {
        // Samples are native-endian u16; 65535 maps to 255, rounded.
        let narrow = |b: &[u8]| ((u32::from(u16::from_ne_bytes([b[0], b[1]])) * 255 + 32767) / 65535) as u8;
        for (out, px) in rgb.chunks_exact_mut(3).zip(raw.chunks_exact(2 * channels)) {
            spread(out, channels, |c| narrow(&px[2 * c..]));
        }
    } else {
        for (out, px) in rgb.chunks_exact_mut(3).zip(raw.chunks_exact(channels)) {
            spread(out, channels, |c| px[c]);
        }
    }
    Ok((w, h))
}

/// `decoder.read_image(buf)`, with a panic of the decoder turned into [`Error::DecoderPanic`]
/// (see [`catch_decoder_panic`]). Nothing half-decoded is seen afterwards: the decoder is
/// consumed by the call, and `buf` holds no valid image after any error.
fn read_contained(decoder: impl ImageDecoder, buf: &mut [u8], what: &str) -> Result<(), Error> {
    match catch_decoder_panic(|| decoder.read_image(buf)) {
        Ok(result) => result.map_err(|source| Error::Image {
            what: what.to_owned(),
            source,
        }),
        Err(reason) => Err(Error::DecoderPanic {
            what: what.to_owned(),
            reason,
        }),
    }
}

thread_local! {
    /// Set while this thread runs [`catch_decoder_panic`]: its panics are not printed.
    static CONTAINED: Cell<bool> = const { Cell::new(false) };
}

/// Whether this thread is inside [`catch_decoder_panic`]: a panic now is a corrupt image that
/// will be caught and skipped, not a bug. A panic hook that acts on panics (`sflm run` closes
/// every valve) asks this first.
pub fn panic_is_contained() -> bool {
    CONTAINED.with(Cell::get)
}

/// Runs `f`, an image decoder's work on untrusted bytes, and gives a panic inside it as
/// `Err(its message)` instead of unwinding further, without printing it.
///
/// `image`'s JPEG decoder (zune-jpeg, 0.5.15 when this was written) keeps assertions in its
/// upsamplers that some corrupt files reach (fuzzing found one: `fuzz/regressions/image/`);
/// such a file is a bad frame, not the end of a run, and no "panicked" line on stderr.
/// [`decode_frame_bytes`] (so [`ImageDirSource`] and V4L2's MJPG frames) decode through this;
/// `sflm pair` too.
///
/// The first call installs a panic hook that stays silent for the thread inside this function
/// and hands every other panic to the hook that was there before. A build with
/// `panic = "abort"` cannot catch anything: there, such a file still aborts.
pub fn catch_decoder_panic<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    static QUIET_HOOK: Once = Once::new();
    QUIET_HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !CONTAINED.with(Cell::get) {
                previous(info);
            }
        }));
    });
    let outer = CONTAINED.with(|c| c.replace(true));
    // The closure's captures are the caller's, handed back only on success; after a panic the
    // caller sees nothing but the message.
    let result = std::panic::catch_unwind(AssertUnwindSafe(f));
    CONTAINED.with(|c| c.set(outer));
    result.map_err(|payload| {
        payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".into())
    })
}

/// One RGB pixel from a pixel of `channels` samples: grey is copied to all three, alpha dropped.
#[inline]
fn spread(out: &mut [u8], channels: usize, sample: impl Fn(usize) -> u8) {
    if channels < 3 {
        out.fill(sample(0));
    } else {
        for (c, o) in out.iter_mut().enumerate() {
            *o = sample(c);
        }
    }
}

/// Natural order of names: runs of ASCII digits compare as numbers (`frame2` < `frame10`),
/// everything else byte by byte. Names equal but for leading zeros (`f01`, `f1`) fall back to
/// byte order, so the order is total.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (x, y) = (a.as_bytes(), b.as_bytes());
    let (mut i, mut j) = (0, 0);
    while i < x.len() && j < y.len() {
        if x[i].is_ascii_digit() && y[j].is_ascii_digit() {
            let run = |s: &[u8], k: usize| k + s[k..].iter().take_while(|c| c.is_ascii_digit()).count();
            let (ie, je) = (run(x, i), run(y, j));
            let strip = |s: &[u8]| {
                let z = s.iter().take_while(|&&c| c == b'0').count();
                s[z..].to_vec()
            };
            let (p, q) = (strip(&x[i..ie]), strip(&y[j..je]));
            let by_value = p.len().cmp(&q.len()).then_with(|| p.cmp(&q));
            if by_value != Ordering::Equal {
                return by_value;
            }
            (i, j) = (ie, je);
        } else {
            if x[i] != y[j] {
                return x[i].cmp(&y[j]);
            }
            (i, j) = (i + 1, j + 1);
        }
    }
    (x.len() - i).cmp(&(y.len() - j)).then_with(|| x.cmp(y))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes an RGB PNG of `w × h` pixels named `name` into `dir`.
    fn png(dir: &Path, name: &str, w: u32, h: u32) {
        image::RgbImage::from_pixel(w, h, image::Rgb([90, 140, 60]))
            .save(dir.join(name))
            .unwrap();
    }

    #[test]
    fn first_image_of_another_size_does_not_set_the_frame_size() {
        let tmp = tempfile::tempdir().unwrap();
        png(tmp.path(), "f0.png", 32, 24);
        for k in 1..8 {
            png(tmp.path(), &format!("f{k}.png"), 64, 48);
        }
        let mut s = ImageDirSource::open(tmp.path(), 15.0).unwrap();
        assert_eq!(s.dimensions(), (64, 48));
        // The odd frame is delivered at its own size (the controller refuses it), the others at
        // the camera's.
        let f = s.next_frame().unwrap().unwrap();
        assert_eq!(
            (f.index, f.width_px, f.height_px, f.rgb.len()),
            (0, 32, 24, 32 * 24 * 3)
        );
        let f = s.next_frame().unwrap().unwrap();
        assert_eq!(
            (f.index, f.width_px, f.height_px, f.rgb.len()),
            (1, 64, 48, 64 * 48 * 3)
        );
    }

    #[test]
    fn the_frame_size_is_the_majority_of_the_first_images_that_decode() {
        let tmp = tempfile::tempdir().unwrap();
        // Two odd images and a corrupt one among the first five that decode.
        png(tmp.path(), "f0.png", 32, 24);
        std::fs::write(tmp.path().join("f1.png"), b"not a png").unwrap();
        png(tmp.path(), "f2.png", 64, 48);
        png(tmp.path(), "f3.png", 32, 24);
        png(tmp.path(), "f4.png", 64, 48);
        png(tmp.path(), "f5.png", 64, 48);
        // Past the sample: not counted.
        for k in 6..12 {
            png(tmp.path(), &format!("f{k}.png"), 16, 12);
        }
        assert_eq!(ImageDirSource::open(tmp.path(), 15.0).unwrap().dimensions(), (64, 48));
        assert_eq!(majority(&[(1, 1), (2, 2)]), Some((1, 1)), "a tie: the first");
        assert_eq!(majority(&[(1, 1), (2, 2), (2, 2)]), Some((2, 2)));
        assert_eq!(majority(&[]), None);
    }

    #[test]
    fn natural_order_compares_numbers_by_value() {
        let mut names = vec![
            "frame10.png",
            "frame2.png",
            "frame1.png",
            "a.png",
            "frame02.png",
            "frame.png",
            "b1",
        ];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            names,
            [
                "a.png",
                "b1",
                "frame.png",
                "frame1.png",
                "frame02.png",
                "frame2.png",
                "frame10.png"
            ]
        );
        assert_eq!(natural_cmp("x9y", "x10y"), Ordering::Less);
        assert_eq!(natural_cmp("x10y", "x10z"), Ordering::Less);
        assert_eq!(natural_cmp("x", "x"), Ordering::Equal);
        assert_eq!(
            natural_cmp("99999999999999999999999", "100000000000000000000000"),
            Ordering::Less
        );
    }
}
