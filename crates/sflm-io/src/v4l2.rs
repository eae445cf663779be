//! A camera through Video4Linux2: `--input v4l2:/dev/video0?width=640&height=480&fps=15`.
//!
//! The paper's prototype read a global-shutter USB or CSI camera this way (§4). The source asks
//! the driver for the size, the frame rate and the pixel format (`format=yuyv`, the default, or
//! `mjpg`), streams through memory-mapped buffers, and converts each frame to packed RGB (YUYV:
//! BT.601 limited range, as [`crate::Y4mSource`]; MJPG: decoded by `image`). Frame `k`'s time is
//! its dequeue time on the loop's [`sflm_control::Clock`] (the driver's own timestamp clock is
//! not assumed to be the same). A frame that does not arrive within `timeout_ms` (default 1000)
//! or does not decode is a [`BadFrame`](sflm_control::BadFrame): the loop counts it and, after
//! too many in a row, applies its fail-safe.
//!
//! The capture itself needs the cargo feature `v4l2` (the `v4l` crate, which needs libclang to
//! build: `apt-get install libclang-dev`). Without it [`V4l2Source::open`] says so; the URI
//! parser and the YUYV conversion are always built, and tested.

use std::path::PathBuf;

use sflm_core::CpuLevel;

use crate::yuv;

/// Pixel formats asked of the driver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// Packed 4:2:2 `Y0 Cb Y1 Cr` (fourcc `YUYV`): every webcam and CSI bridge has it.
    Yuyv,
    /// Motion JPEG (fourcc `MJPG`): higher frame rates over USB 2, a decode per frame.
    Mjpg,
}

/// A parsed `v4l2:` URI.
#[derive(Debug, Clone, PartialEq)]
pub struct V4l2Uri {
    /// The device, e.g. `/dev/video0`.
    pub device: PathBuf,
    /// Width asked, pixels (`16 ..= 8192`, default 640).
    pub width_px: usize,
    /// Height asked, pixels (`16 ..= 8192`, default 480).
    pub height_px: usize,
    /// Frame rate asked (`1 ..= 1000`, default 15).
    pub fps: u32,
    /// Pixel format asked (default YUYV).
    pub format: PixelFormat,
    /// Longest wait for a frame before it counts as missing, ms (`10 ..= 60000`, default 1000).
    pub timeout_ms: u32,
}

/// Why a `v4l2:` URI or the camera was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum V4l2Error {
    /// The URI does not parse.
    #[error("invalid camera URI {uri:?}: {reason}")]
    Uri {
        /// The URI.
        uri: String,
        /// What is wrong, naming the parameter and its valid values.
        reason: String,
    },
    /// This build has no V4L2 support.
    #[error("{device}: this build has no V4L2 support: rebuild with `--features v4l2` (needs libclang-dev)")]
    Unsupported {
        /// The device asked for.
        device: String,
    },
    /// The device refused something.
    #[error("{device}: {what}: {source}")]
    Device {
        /// The device.
        device: String,
        /// What was asked.
        what: String,
        /// The driver's error.
        #[source]
        source: std::io::Error,
    },
    /// The driver gave another size or format than asked.
    #[error("{device}: asked for {asked}, the driver gives {got}")]
    Format {
        /// The device.
        device: String,
        /// What was asked.
        asked: String,
        /// What the driver set.
        got: String,
    },
}

impl V4l2Uri {
    /// Parses `v4l2:DEVICE[?width=W&height=H&fps=F&format=yuyv|mjpg&timeout_ms=T]`.
    pub fn parse(uri: &str) -> Result<Self, V4l2Error> {
        let bad = |reason: String| V4l2Error::Uri {
            uri: uri.to_string(),
            reason,
        };
        let rest = uri
            .strip_prefix("v4l2:")
            .ok_or_else(|| bad("expected v4l2:/dev/videoN[?width=…&height=…&fps=…]".into()))?;
        let (device, query) = rest.split_once('?').unwrap_or((rest, ""));
        if device.is_empty() {
            return Err(bad("missing the device path, e.g. v4l2:/dev/video0".into()));
        }
        let mut out = V4l2Uri {
            device: PathBuf::from(device),
            width_px: 640,
            height_px: 480,
            fps: 15,
            format: PixelFormat::Yuyv,
            timeout_ms: 1000,
        };
        for pair in query.split('&').filter(|p| !p.is_empty()) {
            let (key, value) = pair
                .split_once('=')
                .ok_or_else(|| bad(format!("parameter {pair:?} has no value (expected key=value)")))?;
            let int = |min: u64, max: u64| -> Result<u64, V4l2Error> {
                match value.parse::<u64>() {
                    Ok(v) if (min..=max).contains(&v) => Ok(v),
                    _ => Err(bad(format!("invalid {key} {value:?} (expected {min} ..= {max})"))),
                }
            };
            match key {
                "width" => out.width_px = int(16, 8192)? as usize,
                "height" => out.height_px = int(16, 8192)? as usize,
                "fps" => out.fps = int(1, 1000)? as u32,
                "timeout_ms" => out.timeout_ms = int(10, 60_000)? as u32,
                "format" => {
                    out.format = match value {
                        "yuyv" => PixelFormat::Yuyv,
                        "mjpg" => PixelFormat::Mjpg,
                        _ => return Err(bad(format!("invalid format {value:?} (expected yuyv or mjpg)"))),
                    }
                }
                _ => {
                    return Err(bad(format!(
                        "unknown parameter {key:?} (expected width, height, fps, format, timeout_ms)"
                    )));
                }
            }
        }
        if !out.width_px.is_multiple_of(2) {
            return Err(bad(format!(
                "invalid width {} (YUYV needs an even width)",
                out.width_px
            )));
        }
        Ok(out)
    }
}

/// Converts one packed YUYV frame (`2 × width × height` bytes, rows `stride` bytes apart) to
/// packed RGB in `rgb` (resized), with the kernels of `cpu` (`CpuLevel::detect()` for the
/// machine's best; [`CpuLevel::Scalar`] for the specification: every level gives the same bytes).
/// `width` must be even.
pub fn yuyv_to_rgb(
    yuyv: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    cpu: CpuLevel,
    rgb: &mut Vec<u8>,
) -> Result<(), String> {
    let row = 2 * width;
    let stride = stride.max(row);
    let needed = stride * (height.max(1) - 1) + row;
    if !width.is_multiple_of(2) || yuyv.len() < needed {
        return Err(format!(
            "YUYV frame of {} bytes, expected at least {needed} for {width}×{height} (stride {stride})",
            yuyv.len()
        ));
    }
    rgb.resize(3 * width * height, 0);
    yuv::yuyv_to_rgb(yuyv, width, height, stride, cpu, rgb);
    Ok(())
}

#[cfg(feature = "v4l2")]
mod capture {
    use std::time::Duration;

    use sflm_control::{BadFrame, Clock, FrameRef, FrameSource, SourceError};
    use v4l::buffer::Type;
    use v4l::io::mmap::Stream;
    use v4l::io::traits::CaptureStream;
    use v4l::video::Capture;
    use v4l::{Device, FourCC, Fraction};

    use sflm_core::CpuLevel;

    use super::{PixelFormat, V4l2Error, V4l2Uri, yuyv_to_rgb};

    /// A V4L2 capture device as a frame source.
    pub struct V4l2Source {
        uri: V4l2Uri,
        name: String,
        stream: Stream<'static>,
        // Kept open for the stream's lifetime.
        _device: Device,
        clock: Clock,
        stride: usize,
        width: usize,
        height: usize,
        next: u64,
        /// The YUYV conversion's kernels ([`CpuLevel::detect`]).
        cpu: CpuLevel,
        /// An MJPG frame's decoded samples (a grey camera's), before RGB.
        raw: Vec<u8>,
        rgb: Vec<u8>,
    }

    impl std::fmt::Debug for V4l2Source {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("V4l2Source")
                .field("uri", &self.uri)
                .finish_non_exhaustive()
        }
    }

    impl V4l2Source {
        /// Opens the device, sets size, format and frame rate, and starts streaming.
        pub fn open(uri: &V4l2Uri, clock: Clock) -> Result<Self, V4l2Error> {
            let name = uri.device.display().to_string();
            let err = |what: &str| {
                let name = name.clone();
                let what = what.to_string();
                move |source| V4l2Error::Device {
                    device: name,
                    what,
                    source,
                }
            };
            let device = Device::with_path(&uri.device).map_err(err("opening"))?;
            let mut fmt = device.format().map_err(err("reading the format"))?;
            fmt.width = uri.width_px as u32;
            fmt.height = uri.height_px as u32;
            fmt.fourcc = FourCC::new(match uri.format {
                PixelFormat::Yuyv => b"YUYV",
                PixelFormat::Mjpg => b"MJPG",
            });
            let got = device.set_format(&fmt).map_err(err("setting the format"))?;
            if (got.width, got.height, got.fourcc) != (fmt.width, fmt.height, fmt.fourcc) {
                return Err(V4l2Error::Format {
                    device: name,
                    asked: format!("{}×{} {}", fmt.width, fmt.height, fmt.fourcc),
                    got: format!("{}×{} {}", got.width, got.height, got.fourcc),
                });
            }
            let mut params = device.params().map_err(err("reading the frame rate"))?;
            params.interval = Fraction::new(1, uri.fps);
            device.set_params(&params).map_err(err("setting the frame rate"))?;
            let mut stream = Stream::with_buffers(&device, Type::VideoCapture, 4).map_err(err("mapping buffers"))?;
            stream.set_timeout(Duration::from_millis(u64::from(uri.timeout_ms)));
            Ok(Self {
                uri: uri.clone(),
                name,
                stream,
                _device: device,
                clock,
                stride: got.stride as usize,
                width: got.width as usize,
                height: got.height as usize,
                next: 0,
                cpu: CpuLevel::detect(),
                raw: Vec::new(),
                rgb: Vec::new(),
            })
        }

        /// Width and height the driver set.
        pub fn dimensions(&self) -> (usize, usize) {
            (self.width, self.height)
        }
    }

    impl FrameSource for V4l2Source {
        fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
            let k = self.next;
            self.next += 1;
            let bad = |t_s: f64, reason: String| -> SourceError {
                Box::new(BadFrame {
                    index: k,
                    t_s: Some(t_s),
                    reason,
                })
            };
            let (data, meta) = match self.stream.next() {
                Ok(frame) => frame,
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut || e.raw_os_error() == Some(libc_eagain()) => {
                    return Err(bad(
                        self.clock.now_s(),
                        format!("{}: no frame within {} ms", self.name, self.uri.timeout_ms),
                    ));
                }
                Err(e) => return Err(format!("{}: capture failed: {e}", self.name).into()),
            };
            let t_s = self.clock.now_s();
            let used = (meta.bytesused as usize).min(data.len());
            let data = &data[..used];
            match self.uri.format {
                PixelFormat::Yuyv => {
                    yuyv_to_rgb(data, self.width, self.height, self.stride, self.cpu, &mut self.rgb)
                        .map_err(|e| bad(t_s, format!("{}: {e}", self.name)))?;
                }
                PixelFormat::Mjpg => {
                    // The image directory's decoding, fuzzed (`fuzz/`): a corrupt frame from the
                    // camera is a bad frame, even where the JPEG decoder itself panics on it.
                    let (w, h) = crate::decode_frame_bytes(data, &self.name, &mut self.raw, &mut self.rgb)
                        .map_err(|e| bad(t_s, format!("MJPG frame from {e}")))?;
                    if (w, h) != (self.width, self.height) {
                        return Err(bad(t_s, format!("{}: MJPG frame is {w}×{h}", self.name)));
                    }
                }
            }
            Ok(Some(FrameRef {
                index: k,
                t_s,
                rgb: &self.rgb,
                width_px: self.width,
                height_px: self.height,
            }))
        }
    }

    /// `EAGAIN`, what a poll timeout gives on Linux.
    fn libc_eagain() -> i32 {
        11
    }
}

#[cfg(feature = "v4l2")]
pub use capture::V4l2Source;

/// Without the `v4l2` feature: a source that cannot be opened, saying why.
#[cfg(not(feature = "v4l2"))]
#[derive(Debug)]
pub struct V4l2Source {
    _never: std::convert::Infallible,
}

#[cfg(not(feature = "v4l2"))]
impl V4l2Source {
    /// Always [`V4l2Error::Unsupported`]: this build has no V4L2 support.
    pub fn open(uri: &V4l2Uri, _clock: sflm_control::Clock) -> Result<Self, V4l2Error> {
        Err(V4l2Error::Unsupported {
            device: uri.device.display().to_string(),
        })
    }

    /// Width and height the driver set.
    pub fn dimensions(&self) -> (usize, usize) {
        match self._never {}
    }
}

#[cfg(not(feature = "v4l2"))]
impl sflm_control::FrameSource for V4l2Source {
    fn next_frame(&mut self) -> Result<Option<sflm_control::FrameRef<'_>>, sflm_control::SourceError> {
        match self._never {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_uri_gives_device_size_rate_and_format() {
        let u = V4l2Uri::parse("v4l2:/dev/video2?width=1280&height=720&fps=30&format=mjpg&timeout_ms=500").unwrap();
        assert_eq!(u.device, PathBuf::from("/dev/video2"));
        assert_eq!((u.width_px, u.height_px, u.fps, u.timeout_ms), (1280, 720, 30, 500));
        assert_eq!(u.format, PixelFormat::Mjpg);
        let d = V4l2Uri::parse("v4l2:/dev/video0").unwrap();
        assert_eq!(
            (d.width_px, d.height_px, d.fps, d.format),
            (640, 480, 15, PixelFormat::Yuyv)
        );
    }

    #[test]
    fn bad_uris_name_the_parameter_and_its_range() {
        for (uri, want) in [
            ("v4l2:", "missing the device path"),
            ("v4l2:/dev/video0?width=0", "invalid width \"0\" (expected 16 ..= 8192)"),
            (
                "v4l2:/dev/video0?fps=fast",
                "invalid fps \"fast\" (expected 1 ..= 1000)",
            ),
            ("v4l2:/dev/video0?format=rgb", "expected yuyv or mjpg"),
            ("v4l2:/dev/video0?gain=3", "unknown parameter \"gain\""),
            ("v4l2:/dev/video0?width", "has no value"),
            ("v4l2:/dev/video0?width=641", "even width"),
            ("video:/dev/video0", "expected v4l2:/dev/videoN"),
        ] {
            let e = V4l2Uri::parse(uri).unwrap_err().to_string();
            assert!(e.contains(want), "{uri}: {e}");
        }
    }

    #[test]
    fn yuyv_converts_like_the_y4m_reader() {
        // 4 × 2: grey 16 (black) and 235 (white) in Y, neutral chroma; then a red pair.
        let yuyv = [
            16, 128, 235, 128, 16, 128, 235, 128, // row 0
            81, 90, 81, 240, 126, 128, 126, 128, // row 1: BT.601 red, then mid grey
        ];
        let mut rgb = Vec::new();
        yuyv_to_rgb(&yuyv, 4, 2, 8, CpuLevel::detect(), &mut rgb).unwrap();
        assert_eq!(&rgb[..12], &[0, 0, 0, 255, 255, 255, 0, 0, 0, 255, 255, 255]);
        let red = &rgb[12..15];
        assert!(red[0] > 240 && red[1] < 10 && red[2] < 10, "{red:?}");
        assert!(
            rgb[18..24].iter().all(|&v| (v as i32 - 128).abs() <= 2),
            "{:?}",
            &rgb[18..24]
        );
        // A row stride longer than the row (driver padding) is honoured; a short buffer is not.
        let mut padded = yuyv[..8].to_vec();
        padded.extend([0; 4]);
        padded.extend(&yuyv[8..]);
        let mut rgb2 = Vec::new();
        yuyv_to_rgb(&padded, 4, 2, 12, CpuLevel::detect(), &mut rgb2).unwrap();
        assert_eq!(rgb2, rgb);
        assert!(yuyv_to_rgb(&yuyv[..10], 4, 2, 8, CpuLevel::detect(), &mut rgb).is_err());
        assert!(yuyv_to_rgb(&yuyv[..6], 3, 2, 6, CpuLevel::detect(), &mut rgb).is_err());
    }

    #[test]
    fn yuyv_converts_as_its_planes_do_in_the_y4m_reader_at_every_level() {
        let mut state = 7;
        for (width, height, stride) in [(640, 480, 1280), (2, 1, 4), (514, 3, 1030), (6, 5, 20)] {
            let yuyv = crate::yuv::tests::noise(stride * height, &mut state);
            // The 4:2:2 planes by index, converted by the Y4M reader's specification.
            let (mut y, mut cb, mut cr) = (
                vec![0; width * height],
                vec![0; width / 2 * height],
                vec![0; width / 2 * height],
            );
            for r in 0..height {
                for i in 0..width / 2 {
                    let q = &yuyv[r * stride + 4 * i..][..4];
                    (y[r * width + 2 * i], y[r * width + 2 * i + 1]) = (q[0], q[2]);
                    (cb[r * width / 2 + i], cr[r * width / 2 + i]) = (q[1], q[3]);
                }
            }
            let mut planar = vec![0; 3 * width * height];
            let chroma = crate::yuv::Chroma::Sub { sx: 1, sy: 0 };
            let planes = crate::yuv::Planes {
                y: &y,
                cb: &cb,
                cr: &cr,
                width,
                height,
                chroma,
            };
            crate::yuv::to_rgb_scalar(planes, &mut planar);
            for level in CpuLevel::all_supported() {
                let mut rgb = Vec::new();
                yuyv_to_rgb(&yuyv, width, height, stride, level, &mut rgb).unwrap();
                assert!(rgb == planar, "{level:?}: {width}×{height}, stride {stride}");
            }
        }
    }

    #[cfg(not(feature = "v4l2"))]
    #[test]
    fn without_the_feature_open_says_how_to_get_it() {
        let uri = V4l2Uri::parse("v4l2:/dev/video0").unwrap();
        let e = V4l2Source::open(&uri, sflm_control::Clock::new())
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "/dev/video0: this build has no V4L2 support: rebuild with `--features v4l2` (needs libclang-dev)"
        );
    }
}
