//! Matcher parameters: search range, direction of motion, band, refinements.

use std::fmt;
use std::str::FromStr;

use crate::Error;
use crate::error::ParseError;
use crate::range::check_range;
use crate::simd::CpuLevel;

/// Most candidate shifts one search may hold.
pub const MAX_CANDIDATES: usize = 1024;

/// Direction in which image content moves from frame A to frame B.
///
/// `Leftward` means content moves to smaller x: `A(x) = B(x - d)` with `d > 0`
/// (the camera looks at the row on its right side, or travels the other way);
/// `Rightward` the opposite: `A(x) = B(x + d)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Direction {
    /// Content moves to smaller x.
    #[default]
    Leftward,
    /// Content moves to larger x.
    Rightward,
}

impl Direction {
    /// The name used on the command line and in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Direction::Leftward => "leftward",
            Direction::Rightward => "rightward",
        }
    }

    /// The other direction: the motion from frame B back to frame A.
    pub fn reversed(self) -> Self {
        match self {
            Direction::Leftward => Direction::Rightward,
            Direction::Rightward => Direction::Leftward,
        }
    }
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Direction {
    type Err = ParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "leftward" => Ok(Direction::Leftward),
            "rightward" => Ok(Direction::Rightward),
            _ => Err(ParseError {
                what: "direction",
                input: s.to_string(),
                expected: "leftward or rightward".into(),
            }),
        }
    }
}

/// The candidate shifts, in whole pixels, both ends included.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SearchRange {
    min_px: usize,
    max_px: usize,
}

impl SearchRange {
    /// Shifts `min_px ..= max_px`.
    pub fn new(min_px: usize, max_px: usize) -> Result<Self, Error> {
        if min_px > max_px || max_px - min_px + 1 > MAX_CANDIDATES {
            return Err(Error::SearchRange {
                min: min_px as i64,
                max: max_px as i64,
                max_candidates: MAX_CANDIDATES,
            });
        }
        Ok(Self { min_px, max_px })
    }

    /// Smallest candidate shift.
    pub fn min_px(&self) -> usize {
        self.min_px
    }

    /// Largest candidate shift.
    pub fn max_px(&self) -> usize {
        self.max_px
    }

    /// Number of candidate shifts.
    pub fn len(&self) -> usize {
        self.max_px - self.min_px + 1
    }

    /// Always false: a range holds at least one shift.
    pub fn is_empty(&self) -> bool {
        false
    }
}

impl Default for SearchRange {
    /// 64 candidates, `0 ..= 63` (paper §3.5 and the prototype).
    fn default() -> Self {
        Self { min_px: 0, max_px: 63 }
    }
}

impl fmt::Display for SearchRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}..{}", self.min_px, self.max_px)
    }
}

impl FromStr for SearchRange {
    type Err = String;
    /// Parses `MIN..MAX` (both included).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (a, b) = s
            .split_once("..")
            .ok_or_else(|| format!("invalid search range {s:?} (expected MIN..MAX in pixels, e.g. 0..63)"))?;
        let parse = |t: &str| {
            t.trim()
                .parse::<i64>()
                .map_err(|_| format!("invalid search range {s:?} (expected MIN..MAX in whole pixels, e.g. 0..63)"))
        };
        let (min, max) = (parse(a)?, parse(b)?);
        if min < 0 || max < 0 {
            return Err(format!(
                "invalid search range {s:?} (shifts are >= 0; the direction is set by --direction)"
            ));
        }
        SearchRange::new(min as usize, max as usize).map_err(|e| e.to_string())
    }
}

/// Where the analysed vertical band lies in the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Band {
    /// First column of the band; `None` centres it.
    pub x0_px: Option<usize>,
    /// Width of the band in pixels (paper §3.5: 200).
    pub width_px: usize,
}

impl Default for Band {
    fn default() -> Self {
        Self {
            x0_px: None,
            width_px: 200,
        }
    }
}

impl Band {
    /// The band's columns `x0..x1` in a frame `width` pixels wide.
    pub fn resolve(&self, width: usize) -> Result<(usize, usize), Error> {
        if self.width_px == 0 || self.width_px > width {
            return Err(Error::Parameter(crate::OutOfRange {
                name: "band_width",
                value: self.width_px as f64,
                min: 1.0,
                max: width as f64,
            }));
        }
        let max_x0 = width - self.width_px;
        let x0 = self.x0_px.unwrap_or(max_x0 / 2);
        if x0 > max_x0 {
            return Err(Error::BandOutsideFrame {
                x0,
                x1: x0 + self.width_px,
                width,
                max_x0,
            });
        }
        Ok((x0, x0 + self.width_px))
    }
}

/// Texture and uniqueness tests that mark a cell invalid instead of guessing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Confidence {
    /// Least texture for a valid cell: the mean absolute difference between horizontally
    /// adjacent samples of the cell in frame A, in grey levels per pixel.
    pub min_texture: f32,
    /// Largest ratio of the best cost to the best cost of a non-adjacent shift (`|d - d*| >= 2`)
    /// for a valid cell; 1.0 turns the test off.
    pub max_uniqueness_ratio: f32,
}

impl Confidence {
    /// Checks both thresholds: `min_texture >= 0`, `0 <= max_uniqueness_ratio <= 1`.
    pub fn validate(&self) -> Result<(), Error> {
        check_range("min_texture", self.min_texture as f64, 0.0, f32::MAX as f64)?;
        Ok(check_range(
            "max_uniqueness_ratio",
            self.max_uniqueness_ratio as f64,
            0.0,
            1.0,
        )?)
    }

    /// Defaults for the projection matcher: its samples are column sums, so sensor noise is
    /// already averaged over the strip (σ = 2 grey levels gives about 0.6 here).
    pub const PROJECTION: Confidence = Confidence {
        min_texture: 1.0,
        max_uniqueness_ratio: 0.9,
    };
    /// Defaults for the block matcher: its samples are single pixels (σ = 2 gives about 2.3).
    pub const BLOCK: Confidence = Confidence {
        min_texture: 3.0,
        max_uniqueness_ratio: 0.9,
    };
}

/// The refinements beyond the paper, each switchable, and the paper's median.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refinements {
    /// Parabola through the cost minimum and its two neighbours (beyond the paper).
    pub subpixel: bool,
    /// Texture and uniqueness tests (beyond the paper); `None` keeps every cell.
    pub confidence: Option<Confidence>,
    /// 3×3 median over valid cells (paper §3.5).
    pub median: bool,
}

impl Refinements {
    /// The paper's profile exactly: integer argmin, every cell kept, 3×3 median.
    pub fn paper() -> Self {
        Self {
            subpixel: false,
            confidence: None,
            median: true,
        }
    }

    /// Everything on: sub-pixel, the given confidence tests, median.
    pub fn full(confidence: Confidence) -> Self {
        Self {
            subpixel: true,
            confidence: Some(confidence),
            median: true,
        }
    }

    /// Nothing after the argmin: the raw matcher, for tests and diagnostics.
    pub fn none() -> Self {
        Self {
            subpixel: false,
            confidence: None,
            median: false,
        }
    }
}

/// Strip and window sizes of the projection matcher (paper §3.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProjectionParams {
    /// Height of each horizontal strip (paper: 16 px).
    pub strip_height: usize,
    /// Vertical step between strips (paper: 4 px).
    pub strip_stride: usize,
    /// Length of each 1-D window (paper: 16 samples).
    pub window: usize,
    /// Horizontal step between windows (paper: 4 px).
    pub window_stride: usize,
}

impl Default for ProjectionParams {
    fn default() -> Self {
        Self {
            strip_height: 16,
            strip_stride: 4,
            window: 16,
            window_stride: 4,
        }
    }
}

/// Largest strip height: column sums must fit 15 bits (128 × 255 < 32768).
pub const MAX_STRIP_HEIGHT: usize = 128;

/// Block size and grid pitch of the 2-D block matcher (paper §4.1 prototype).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlockParams {
    /// Side of each square block (prototype: 20 px).
    pub block: usize,
    /// Step between block origins, both axes (prototype: 10 px).
    pub grid: usize,
}

impl Default for BlockParams {
    fn default() -> Self {
        Self { block: 20, grid: 10 }
    }
}

/// Largest block side: a 2-D block cost must fit 32 bits with room to spare.
pub const MAX_BLOCK: usize = 256;

/// Everything a matcher needs besides its own sizes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchConfig {
    /// Candidate shifts.
    pub search: SearchRange,
    /// Direction of image motion.
    pub direction: Direction,
    /// The analysed band.
    pub band: Band,
    /// Refinements after the argmin.
    pub refine: Refinements,
    /// Instruction set for the kernels (default: the best this CPU has, lowered by `SFLM_CPU`).
    pub cpu: CpuLevel,
}

impl Default for MatchConfig {
    /// The paper's profile: search `0..63`, leftward, centred 200 px band, median only.
    fn default() -> Self {
        Self {
            search: SearchRange::default(),
            direction: Direction::Leftward,
            band: Band::default(),
            refine: Refinements::paper(),
            cpu: CpuLevel::detect(),
        }
    }
}

/// Columns `x0..x1` of a frame.
pub(crate) type Columns = (usize, usize);

impl MatchConfig {
    /// Checks what the matchers cannot check later: the confidence thresholds, when given.
    pub(crate) fn validate(&self) -> Result<(), Error> {
        match self.refine.confidence {
            Some(c) => c.validate(),
            None => Ok(()),
        }
    }

    /// The band's columns in a frame `width` px wide and the columns of frame B its search
    /// reads, once the band is checked to hold a cell `footprint_px` wide (named `name`).
    pub(crate) fn columns(
        &self,
        width: usize,
        name: &'static str,
        footprint_px: usize,
    ) -> Result<(Columns, Columns), Error> {
        let (x0, x1) = self.band.resolve(width)?;
        check_param(name, footprint_px, 1, x1 - x0)?;
        let b_cols = b_columns(x0, x1, width, self.search, self.direction, 0)?;
        Ok(((x0, x1), b_cols))
    }
}

pub(crate) fn check_param(name: &'static str, value: usize, min: usize, max: usize) -> Result<(), Error> {
    if value < min || value > max {
        return Err(Error::Parameter(crate::OutOfRange {
            name,
            value: value as f64,
            min: min as f64,
            max: max as f64,
        }));
    }
    Ok(())
}

/// Columns of frame B that the search needs for the band `x0..x1`, and the check that they
/// lie in the frame.
pub(crate) fn b_columns(
    x0: usize,
    x1: usize,
    width: usize,
    search: SearchRange,
    direction: Direction,
    extra_right: usize,
) -> Result<(usize, usize), Error> {
    let (need_x0, need_x1, max_fit) = match direction {
        Direction::Leftward => (
            x0 as i64 - search.max_px() as i64,
            (x1 + extra_right) as i64 - search.min_px() as i64,
            x0 as i64,
        ),
        Direction::Rightward => (
            x0 as i64 + search.min_px() as i64,
            (x1 + extra_right) as i64 + search.max_px() as i64,
            width as i64 - (x1 + extra_right) as i64,
        ),
    };
    if need_x0 < 0 || need_x1 > width as i64 {
        return Err(Error::SearchOutsideFrame {
            min: search.min_px(),
            max: search.max_px(),
            direction: direction.as_str(),
            need_x0,
            need_x1,
            width,
            max_fit,
        });
    }
    Ok((need_x0 as usize, need_x1 as usize))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn search_range_parses_and_refuses_nonsense() {
        let r: SearchRange = "4..67".parse().unwrap();
        assert_eq!((r.min_px(), r.max_px(), r.len()), (4, 67, 64));
        assert!("5..4".parse::<SearchRange>().is_err());
        assert!("-1..4".parse::<SearchRange>().is_err());
        assert!("4".parse::<SearchRange>().is_err());
        assert!("a..b".parse::<SearchRange>().is_err());
        assert!(SearchRange::new(0, MAX_CANDIDATES).is_err());
        assert!(SearchRange::new(0, MAX_CANDIDATES - 1).is_ok());
    }

    #[test]
    fn band_is_centred_by_default_and_must_fit() {
        assert_eq!(Band::default().resolve(480).unwrap(), (140, 340));
        assert_eq!(
            Band {
                x0_px: Some(0),
                width_px: 480
            }
            .resolve(480)
            .unwrap(),
            (0, 480)
        );
        assert!(matches!(
            Band {
                x0_px: Some(300),
                width_px: 200
            }
            .resolve(480),
            Err(Error::BandOutsideFrame { .. })
        ));
        assert!(matches!(
            Band {
                x0_px: None,
                width_px: 0
            }
            .resolve(480),
            Err(Error::Parameter(crate::OutOfRange { .. }))
        ));
        assert!(matches!(
            Band {
                x0_px: None,
                width_px: 481
            }
            .resolve(480),
            Err(Error::Parameter(crate::OutOfRange { .. }))
        ));
    }

    #[test]
    fn b_columns_follow_the_direction() {
        let s = SearchRange::new(2, 10).unwrap();
        assert_eq!(b_columns(20, 40, 100, s, Direction::Leftward, 0).unwrap(), (10, 38));
        assert_eq!(b_columns(20, 40, 100, s, Direction::Rightward, 0).unwrap(), (22, 50));
        let err = b_columns(5, 40, 100, s, Direction::Leftward, 0).unwrap_err();
        assert!(matches!(err, Error::SearchOutsideFrame { max_fit: 5, .. }), "{err}");
        assert!(b_columns(60, 95, 100, s, Direction::Rightward, 0).is_err());
    }

    #[test]
    fn direction_round_trips() {
        for d in [Direction::Leftward, Direction::Rightward] {
            assert_eq!(d.as_str().parse::<Direction>().unwrap(), d);
        }
        assert!("up".parse::<Direction>().is_err());
    }
}
