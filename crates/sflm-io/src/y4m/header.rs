//! What a YUV4MPEG2 stream's header says: [`Y4mHeader`] (size, [`FrameRate`], [`Colorspace`])
//! and its parsing, field by field, with errors naming the tag and what it may be.

use std::fmt;

use sflm_core::check_range;

use crate::error::Error;
use crate::yuv::Chroma;
use crate::{MAX_PIXELS, MAX_SIDE_PX};

/// The signature a stream begins with.
pub(super) const MAGIC: &[u8] = b"YUV4MPEG2";

/// The colour spaces read and written: all 8 bits per sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Colorspace {
    /// `C420jpeg`: 4:2:0, chroma centred between luma samples (the default when a header has no
    /// `C` tag, and what ffmpeg writes for `yuv420p`).
    C420jpeg,
    /// `C420paldv`: 4:2:0, PAL-DV chroma siting.
    C420paldv,
    /// `C420mpeg2`: 4:2:0, MPEG-2 chroma siting.
    C420mpeg2,
    /// `C420`: 4:2:0, chroma co-sited with luma.
    C420,
    /// `C422`: chroma halved horizontally.
    C422,
    /// `C444`: full-resolution chroma.
    C444,
    /// `Cmono`: luma only.
    Mono,
}

impl Colorspace {
    /// Every colour space, in the order their tags are listed in errors.
    pub const ALL: [Colorspace; 7] = [
        Colorspace::C420jpeg,
        Colorspace::C420paldv,
        Colorspace::C420mpeg2,
        Colorspace::C420,
        Colorspace::C422,
        Colorspace::C444,
        Colorspace::Mono,
    ];

    /// The header tag's value (after `C`).
    pub fn tag(self) -> &'static str {
        match self {
            Colorspace::C420jpeg => "420jpeg",
            Colorspace::C420paldv => "420paldv",
            Colorspace::C420mpeg2 => "420mpeg2",
            Colorspace::C420 => "420",
            Colorspace::C422 => "422",
            Colorspace::C444 => "444",
            Colorspace::Mono => "mono",
        }
    }

    /// Bytes of one frame's planes (without its `FRAME` line).
    pub fn frame_bytes(self, width_px: usize, height_px: usize) -> usize {
        let (cw, ch) = self.chroma().plane(width_px, height_px);
        width_px * height_px + 2 * cw * ch
    }

    /// The chroma siting is ignored: every 4:2:0 variant is read as one sample per 2 × 2 pixels.
    pub(super) fn chroma(self) -> Chroma {
        match self {
            Colorspace::C420jpeg | Colorspace::C420paldv | Colorspace::C420mpeg2 | Colorspace::C420 => {
                Chroma::Sub { sx: 1, sy: 1 }
            }
            Colorspace::C422 => Chroma::Sub { sx: 1, sy: 0 },
            Colorspace::C444 => Chroma::Sub { sx: 0, sy: 0 },
            Colorspace::Mono => Chroma::None,
        }
    }
}

/// A frame rate as the header writes it, `num / den` frames per second.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameRate {
    /// Numerator, `>= 1`.
    pub num: u32,
    /// Denominator, `>= 1`.
    pub den: u32,
}

impl FrameRate {
    /// `num / den` frames per second, both `>= 1`, the rate in
    /// [`FrameRate::MIN_FPS`]` ..= `[`FrameRate::MAX_FPS`].
    pub fn new(num: u32, den: u32) -> Result<Self, Error> {
        check_range("frame_rate_num", f64::from(num), 1.0, f64::from(u32::MAX))?;
        check_range("frame_rate_den", f64::from(den), 1.0, f64::from(u32::MAX))?;
        let rate = Self { num, den };
        check_range("frame_rate", rate.fps(), Self::MIN_FPS, Self::MAX_FPS)?;
        Ok(rate)
    }

    /// The nearest rate of `fps` (`0.001 ..= 100000`) as a ratio: whole numbers over 1, the NTSC
    /// rates over 1001 (`29.97` is `30000:1001`), anything else in thousandths.
    pub fn from_fps(fps: f64) -> Result<Self, Error> {
        check_range("fps", fps, Self::MIN_FPS, Self::MAX_FPS)?;
        let near = |x: f64| (x - x.round()).abs() < 1e-6;
        let (num, den) = if near(fps) {
            (fps.round(), 1.0)
        } else if near(fps * 1.001) {
            ((fps * 1.001).round() * 1000.0, 1001.0)
        } else {
            ((fps * 1000.0).round(), 1000.0)
        };
        let (num, den) = (num as u64, den as u64);
        let g = gcd(num, den);
        Ok(Self {
            num: (num / g) as u32,
            den: (den / g) as u32,
        })
    }

    /// The lowest frame rate read or written, frames per second.
    pub const MIN_FPS: f64 = 0.001;
    /// The highest frame rate read or written, frames per second.
    pub const MAX_FPS: f64 = 100_000.0;

    /// Whether `fps` lies in `MIN_FPS ..= MAX_FPS`.
    fn fps_in_range(fps: f64) -> bool {
        (Self::MIN_FPS..=Self::MAX_FPS).contains(&fps)
    }

    /// Frames per second.
    pub fn fps(self) -> f64 {
        f64::from(self.num) / f64::from(self.den)
    }
}

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a.max(1)
}

impl fmt::Display for FrameRate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.num, self.den)
    }
}

/// What a stream's header says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Y4mHeader {
    /// Width, pixels (`1 ..= MAX_SIDE_PX`).
    pub width_px: usize,
    /// Height, pixels (`1 ..= MAX_SIDE_PX`).
    pub height_px: usize,
    /// The `F` tag; `None` when absent or written `F0:0` ("unknown").
    pub frame_rate: Option<FrameRate>,
    /// The `C` tag; [`Colorspace::C420jpeg`] when absent, as the format specifies.
    pub colorspace: Colorspace,
}

impl Y4mHeader {
    /// Parses a header line without its newline. `I` (interlacing), `A` (pixel aspect) and `X`
    /// (comments, extensions) are accepted and ignored, as is the chroma siting of 4:2:0.
    pub fn parse(line: &[u8], what: &str) -> Result<Self, Error> {
        let rest = line
            .strip_prefix(MAGIC)
            .filter(|r| r.is_empty() || r[0] == b' ')
            .ok_or_else(|| Error::NotY4m {
                what: what.to_owned(),
                found: lossy(&line[..line.len().min(16)]),
            })?;
        let (mut width_px, mut height_px, mut frame_rate, mut colorspace) = (None, None, None, Colorspace::C420jpeg);
        for field in rest.split(|&b| b == b' ').filter(|f| !f.is_empty()) {
            let (tag, value) = (field[0], &field[1..]);
            let bad = |expected| Error::BadTag {
                what: what.to_owned(),
                tag: char::from(tag),
                value: lossy(value),
                expected,
            };
            match tag {
                b'W' | b'H' => {
                    let n = parse_u32(value)
                        .map(|n| n as usize)
                        .filter(|n| (1..=MAX_SIDE_PX).contains(n))
                        .ok_or_else(|| bad("1 ..= 16384 pixels"))?;
                    *if tag == b'W' { &mut width_px } else { &mut height_px } = Some(n);
                }
                b'F' => {
                    const EXPECTED: &str =
                        "num:den, both 1 ..= 4294967295, giving 0.001 ..= 100000 fps, or 0:0 for unknown";
                    let mut parts = value.splitn(2, |&b| b == b':');
                    let (num, den) = match (parts.next().and_then(parse_u32), parts.next().and_then(parse_u32)) {
                        (Some(n), Some(d)) => (n, d),
                        _ => return Err(bad(EXPECTED)),
                    };
                    frame_rate = match (num, den) {
                        (0, 0) => None,
                        (0, _) | (_, 0) => return Err(bad(EXPECTED)),
                        // The rate every reader of the project accepts (`--fps`, `set_fps`):
                        // a rate outside it would only fail later, at the first frame.
                        (num, den) if !FrameRate::fps_in_range(FrameRate { num, den }.fps()) => {
                            return Err(bad(EXPECTED));
                        }
                        (num, den) => Some(FrameRate { num, den }),
                    };
                }
                b'C' => {
                    colorspace = Colorspace::ALL
                        .into_iter()
                        .find(|c| c.tag().as_bytes() == value)
                        .ok_or_else(|| bad("one of 420jpeg, 420paldv, 420mpeg2, 420, 422, 444, mono"))?;
                }
                b'I' | b'A' | b'X' => {}
                _ => {
                    return Err(Error::UnknownTag {
                        what: what.to_owned(),
                        field: lossy(field),
                    });
                }
            }
        }
        let missing = |tag| Error::MissingTag {
            what: what.to_owned(),
            tag,
        };
        let width_px = width_px.ok_or_else(|| missing('W'))?;
        let height_px = height_px.ok_or_else(|| missing('H'))?;
        if width_px * height_px > MAX_PIXELS {
            return Err(Error::TooLarge {
                what: what.to_owned(),
                width_px,
                height_px,
                max_pixels: MAX_PIXELS,
            });
        }
        Ok(Self {
            width_px,
            height_px,
            frame_rate,
            colorspace,
        })
    }

    /// Bytes of one frame's planes.
    pub fn frame_bytes(&self) -> usize {
        self.colorspace.frame_bytes(self.width_px, self.height_px)
    }
}

/// Digits only (no sign, no spaces), at most `u32::MAX`.
fn parse_u32(s: &[u8]) -> Option<u32> {
    if s.is_empty() || !s.iter().all(u8::is_ascii_digit) {
        return None;
    }
    std::str::from_utf8(s).ok()?.parse().ok()
}

/// `b` as text, invalid UTF-8 replaced.
pub(super) fn lossy(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_rates_round_to_their_usual_ratios() {
        let r = |fps| FrameRate::from_fps(fps).unwrap();
        assert_eq!(r(25.0), FrameRate { num: 25, den: 1 });
        assert_eq!(r(30000.0 / 1001.0), FrameRate { num: 30000, den: 1001 });
        assert_eq!(r(12.5), FrameRate { num: 25, den: 2 });
        assert_eq!(r(0.1), FrameRate { num: 1, den: 10 });
        assert!(FrameRate::from_fps(0.0).is_err());
        assert!(FrameRate::from_fps(f64::NAN).is_err());
        assert!(FrameRate::new(0, 1).is_err());
    }

    #[test]
    fn y4m_header_with_absurd_frame_rate_is_refused() {
        for line in [
            "YUV4MPEG2 W2 H2 F1:99999999",
            "YUV4MPEG2 W2 H2 F4294967295:1",
            "YUV4MPEG2 W2 H2 F1:1001",
        ] {
            let e = Y4mHeader::parse(line.as_bytes(), "s.y4m").expect_err(line).to_string();
            let tag = line.rsplit(' ').next().unwrap();
            assert!(
                e.contains("s.y4m") && e.contains(tag) && e.contains("0.001 ..= 100000 fps"),
                "{line}: {e}"
            );
        }
        // The ends of the range are rates.
        for (line, fps) in [
            ("YUV4MPEG2 W2 H2 F1:1000", 0.001),
            ("YUV4MPEG2 W2 H2 F100000:1", 100_000.0),
        ] {
            let h = Y4mHeader::parse(line.as_bytes(), "s.y4m").unwrap();
            assert_eq!(h.frame_rate.map(FrameRate::fps), Some(fps), "{line}");
        }
    }

    #[test]
    fn frame_bytes_round_odd_sizes_up() {
        assert_eq!(Colorspace::C420jpeg.frame_bytes(5, 3), 15 + 2 * 3 * 2);
        assert_eq!(Colorspace::C422.frame_bytes(5, 3), 15 + 2 * 3 * 3);
        assert_eq!(Colorspace::C444.frame_bytes(5, 3), 45);
        assert_eq!(Colorspace::Mono.frame_bytes(5, 3), 15);
    }
}
