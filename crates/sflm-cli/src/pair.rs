//! `sflm pair A B`: the shift grid between two image files, and optionally the canopy mask the
//! controller would act on for that pair (`--canopy-shifts MIN..MAX --mask FILE`), and the shift
//! of every pixel (`--disparity FILE`, [`sflm_core::DisparityMatcher`]).

use std::fmt;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use image::GrayImage;
use sflm_core::{
    Band, BlockMatcher, BlockParams, CanopyEstimator, CanopyMap, CanopyThreshold, Confidence, Direction,
    DisparityMatcher, DisparityParams, InvalidPolicy, LumaView, MAX_BLOCK, MAX_STRIP_HEIGHT, MatchConfig, Matcher,
    ProjectionMatcher, ProjectionParams, Refinements, SearchRange, SflmProfile, ShiftMap,
};

use crate::frames::{Frame, load_pair};
use crate::render;
use sflm_app::overlay::{MASK_CANOPY, MASK_CLEAR, MASK_UNKNOWN, mask_image};

/// Which matcher measures the shifts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// The paper's 1-D projection matcher: strips, column sums, 1-D windows (§3.5).
    Projection,
    /// The prototype's 2-D block matcher: square blocks on a grid (§4.1).
    Block,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Projection => "projection",
            Mode::Block => "block",
        }
    }
}

/// Direction of image motion from frame A to frame B.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DirectionArg {
    /// Content moves to smaller x: A(x) = B(x - d).
    Leftward,
    /// Content moves to larger x: A(x) = B(x + d).
    Rightward,
}

impl From<DirectionArg> for Direction {
    fn from(d: DirectionArg) -> Self {
        match d {
            DirectionArg::Leftward => Direction::Leftward,
            DirectionArg::Rightward => Direction::Rightward,
        }
    }
}

/// A count or size that must be at least 1 (clap names the flag before this message).
///
/// A hand-written parser rather than clap's `range(1..)`, whose message would print the upper
/// bound as `18446744073709551615`.
fn positive(s: &str) -> Result<usize, String> {
    bounded(s, usize::MAX)
}

/// `--strip-height`: column sums of the strip must fit 15 bits.
fn strip_height(s: &str) -> Result<usize, String> {
    bounded(s, MAX_STRIP_HEIGHT)
}

/// `--block`: a block's cost must fit 32 bits.
fn block_side(s: &str) -> Result<usize, String> {
    bounded(s, MAX_BLOCK)
}

fn bounded(s: &str, max: usize) -> Result<usize, String> {
    let expected = if max == usize::MAX {
        "a whole number >= 1".to_string()
    } else {
        format!("a whole number in 1 ..= {max}")
    };
    match s.parse::<usize>() {
        Ok(v) if (1..=max).contains(&v) => Ok(v),
        _ => Err(format!("expected {expected}")),
    }
}

/// `--min-texture`: a finite number >= 0.
fn parse_min_texture(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!(
            "invalid texture {s:?} (expected a number >= 0, in grey levels per pixel)"
        )),
    }
}

/// `--uniqueness`: a ratio in `0..=1`.
fn parse_uniqueness(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!(
            "invalid ratio {s:?} (expected a number in 0 ..= 1; 1 turns the test off)"
        )),
    }
}

/// `--canopy-shifts MIN..MAX`: the shifts that are canopy, pixels, both ends included.
///
/// The pair has no focal length or baseline, so the canopy band is given as shifts (`f·b / far
/// ..= f·b / near`) rather than distances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShiftBand {
    /// Smallest shift that is canopy (the far edge of the band), `>= 0`.
    pub min_px: f64,
    /// Largest shift that is canopy (the near edge), `>= min_px` and `> 0`.
    pub max_px: f64,
}

impl fmt::Display for ShiftBand {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}..{}", self.min_px, self.max_px)
    }
}

impl FromStr for ShiftBand {
    type Err = String;

    /// `MIN..MAX` with `0 <= MIN <= MAX`, `MAX > 0`, both finite; fractions allowed (`20.5..60`).
    fn from_str(s: &str) -> Result<Self, String> {
        const EXPECTED: &str = "expected MIN..MAX in pixels, 0 <= MIN <= MAX, e.g. 20.5..60";
        let Some((a, b)) = s.split_once("..") else {
            return Err(format!("invalid shift band {s:?} ({EXPECTED})"));
        };
        let parse = |t: &str| -> Result<f64, String> {
            match t.trim().parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                Ok(_) => Err(format!("invalid shift band {s:?} ({t:?} is not finite; {EXPECTED})")),
                Err(_) => Err(format!("invalid shift band {s:?} ({t:?} is not a number; {EXPECTED})")),
            }
        };
        let (min_px, max_px) = (parse(a)?, parse(b)?);
        if min_px < 0.0 {
            return Err(format!(
                "invalid shift band {s:?} (MIN {min_px} is negative; {EXPECTED})"
            ));
        }
        if min_px > max_px {
            return Err(format!(
                "invalid shift band {s:?} (MIN {min_px} > MAX {max_px}; {EXPECTED})"
            ));
        }
        if max_px == 0.0 {
            // The core never counts a zero shift (a point at infinity) as canopy.
            return Err(format!(
                "invalid shift band {s:?} (MAX must be > 0: a zero shift is a point at infinity, never canopy)"
            ));
        }
        Ok(Self { min_px, max_px })
    }
}

impl ShiftBand {
    /// The band as the core's distance test: `(focal_px, baseline_m, threshold)` such that
    /// [`CanopyMap::update`] keeps exactly the shifts `s > 0` with `min_px <= s <= max_px`.
    ///
    /// With `f·b = max_px` and `near = 1 m` the upper edge `f·b / near` is `max_px` exactly. The
    /// lower edge `f·b / far` is `min_px` up to rounding, so `far` is stepped (an ulp at a time)
    /// to the nearest value whose edge is at or just below `min_px`: no f32 shift lies between
    /// the two. The core needs `far > near`, which `MIN == MAX` meets with `far` one ulp above
    /// 1; `MIN == 0` takes the largest finite `far`, whose edge lies below every positive f32
    /// (for `MAX` up to 1e260, beyond any shift a frame can hold).
    fn threshold(&self) -> (f64, f64, CanopyThreshold) {
        let (focal_px, baseline_m, near_m) = (self.max_px, 1.0, 1.0);
        let lower = |far: f64| focal_px * baseline_m / far;
        let mut far_m = (self.max_px / self.min_px).clamp(f64::next_up(near_m), f64::MAX);
        // The quotient is within an ulp or two of the answer: a few steps either way suffice.
        for _ in 0..8 {
            if lower(far_m) > self.min_px && far_m < f64::MAX {
                far_m = far_m.next_up();
            } else if far_m.next_down() > near_m && lower(far_m.next_down()) <= self.min_px {
                far_m = far_m.next_down();
            } else {
                break;
            }
        }
        let threshold = CanopyThreshold::new(near_m, far_m).expect("1 < far_m <= f64::MAX by construction");
        (focal_px, baseline_m, threshold)
    }
}

/// `--canopy-shifts` (clap names the flag before the message).
fn parse_shift_band(s: &str) -> Result<ShiftBand, String> {
    s.parse()
}

/// The per-pixel canopy mask of frame A (`width × height`) for the shifts in `band`:
/// 255 canopy, 0 not canopy (an invalid cell is not canopy, [`InvalidPolicy::Clear`]), 128 not
/// analysed. Each cell stands for its pitch tile around its centre, the outermost cells also for
/// the footprint's overhang: the same picture as `sflm run --mask-out` (see `overlay.rs`).
///
/// Takes the shift map rather than a canopy map so that a finer per-pixel map can replace the
/// cell grid here without touching the callers.
pub fn canopy_mask(shifts: &ShiftMap, band: ShiftBand, width: usize, height: usize) -> GrayImage {
    let (focal_px, baseline_m, threshold) = band.threshold();
    let mut canopy = CanopyMap::new();
    canopy.update(shifts, focal_px, baseline_m, threshold, InvalidPolicy::Clear);
    mask_image(&canopy, width, height)
}

/// Arguments of `sflm pair`.
#[derive(Debug, Clone, Args)]
#[command(
    about = "Measure the shift grid between two frames",
    long_about = "Measure the shift grid between two frames (PNG or JPEG; colour is converted to luma).\n\n\
                  Writes one CSV row per cell: x,y (cell centre in frame A pixels), shift (px, in the \
                  direction of motion), cost (mean absolute error, grey levels), valid (0/1)."
)]
pub struct PairArgs {
    /// Frame A, the earlier frame.
    #[arg(value_name = "A")]
    pub a: PathBuf,
    /// Frame B, the later frame.
    #[arg(value_name = "B")]
    pub b: PathBuf,

    /// Matcher.
    #[arg(long, value_enum, default_value_t = Mode::Projection)]
    pub mode: Mode,
    /// Candidate shifts in whole pixels, both ends included.
    #[arg(long, value_name = "MIN..MAX", default_value = "0..63", allow_hyphen_values = true)]
    pub search: SearchRange,
    /// Direction of image motion from A to B.
    #[arg(long, value_enum, default_value_t = DirectionArg::Leftward)]
    pub direction: DirectionArg,
    /// Width of the analysed vertical band, px (paper §3.5: 200).
    #[arg(long, value_name = "PX", default_value_t = 200, value_parser = positive)]
    pub band_width: usize,
    /// First column of the band, px [default: centred].
    #[arg(long, value_name = "PX")]
    pub band_x: Option<usize>,

    /// Projection: height of each strip, px (paper: 16).
    #[arg(long, value_name = "PX", default_value_t = 16,
          value_parser = strip_height)]
    pub strip_height: usize,
    /// Projection: vertical step between strips, px (paper: 4).
    #[arg(long, value_name = "PX", default_value_t = 4, value_parser = positive)]
    pub strip_stride: usize,
    /// Projection: length of each 1-D window, px (paper: 16).
    #[arg(long, value_name = "PX", default_value_t = 16, value_parser = positive)]
    pub window: usize,
    /// Projection: horizontal step between windows, px (paper: 4).
    #[arg(long, value_name = "PX", default_value_t = 4, value_parser = positive)]
    pub window_stride: usize,
    /// Block: side of each square block, px (prototype: 20).
    #[arg(long, value_name = "PX", default_value_t = 20,
          value_parser = block_side)]
    pub block: usize,
    /// Block: step between blocks on both axes, px (prototype: 10).
    #[arg(long, value_name = "PX", default_value_t = 10, value_parser = positive)]
    pub grid: usize,

    /// Keep the integer argmin (no parabola through the cost minimum).
    #[arg(long)]
    pub no_subpixel: bool,
    /// Keep every cell (no texture or uniqueness test).
    #[arg(long, conflicts_with_all = ["min_texture", "uniqueness"])]
    pub no_confidence: bool,
    /// No 3x3 median over the valid cells.
    #[arg(long)]
    pub no_median: bool,
    /// The paper's exact profile: --no-subpixel --no-confidence, cells only (integer argmin,
    /// then the median).
    #[arg(long, conflicts_with_all = ["min_texture", "uniqueness", "full"])]
    pub paper: bool,
    /// The cells with every refinement of the core (sub-pixel, texture and uniqueness tests),
    /// cells only: the default before the per-pixel decision.
    #[arg(long)]
    pub full: bool,
    /// Least texture of a valid cell, grey levels per pixel [default: 1 projection, 3 block].
    #[arg(long, value_name = "F", value_parser = parse_min_texture, allow_hyphen_values = true)]
    pub min_texture: Option<f32>,
    /// Largest ratio of the best cost to the best non-adjacent one for a valid cell [default: 0.9].
    #[arg(long, value_name = "F", value_parser = parse_uniqueness, allow_hyphen_values = true)]
    pub uniqueness: Option<f32>,

    /// Write the CSV to FILE instead of standard output (`-`: standard output).
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Also write a picture of the shift map over frame A.
    #[arg(long, value_name = "FILE")]
    pub png: Option<PathBuf>,
    /// Shifts that are canopy, px, both ends included (fractions allowed: 20.5..60); prints the
    /// canopy share of the analysed pixels on standard error. A zero shift is never canopy.
    #[arg(long, value_name = "MIN..MAX", value_parser = parse_shift_band, allow_hyphen_values = true)]
    pub canopy_shifts: Option<ShiftBand>,
    /// Write the canopy mask for --canopy-shifts: 8-bit grey PNG of frame A's size, 255 canopy,
    /// 0 not canopy (invalid cells too), 128 not analysed; with the default profile decided pixel
    /// by pixel (depth, and on a colour frame A the vegetation index).
    #[arg(long, value_name = "FILE.png", requires = "canopy_shifts")]
    pub mask: Option<PathBuf>,
    /// With --canopy-shifts and the default profile: decide on depth alone, without the
    /// per-pixel vegetation index of a colour frame A (as `sflm run --no-colour`).
    #[arg(long, visible_alias = "no-color")]
    pub no_colour: bool,
    /// Also write the shift of every pixel of frame A, searched over every shift of --search
    /// (x-Sobel prefilter, 11x11 box of absolute differences, texture and uniqueness tests,
    /// sub-pixel parabola): 16-bit grey PNG of frame A's size, value = shift x 256, 0 = not
    /// measured (the KITTI disparity convention; a measured shift below 1/512 px is written 1).
    /// Measured are the columns whose every candidate lies in frame B (leftward: MAX.., rightward:
    /// ..width-MAX); --search MAX at most 255. For a rectified stereo pair give the left image as
    /// A, the right one as B and keep --direction leftward: the shift is then the left view's
    /// disparity. With --repeat N, prints `disparity_time_us median=… min=…` too.
    #[arg(long, value_name = "FILE.png")]
    pub disparity: Option<PathBuf>,
    /// Match the loaded pair N times and print `pair_time_us median=… min=…` on standard error
    /// (with N > 1, after matching it untimed for a quarter of a second, so the processor has
    /// clocked up and the caches are warm).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = positive)]
    pub repeat: usize,
}

impl PairArgs {
    fn refinements(&self) -> Refinements {
        let defaults = match self.mode {
            Mode::Projection => Confidence::PROJECTION,
            Mode::Block => Confidence::BLOCK,
        };
        let confidence = Confidence {
            min_texture: self.min_texture.unwrap_or(defaults.min_texture),
            max_uniqueness_ratio: self.uniqueness.unwrap_or(defaults.max_uniqueness_ratio),
        };
        // The default profile's cells are the paper's: integer argmin, every cell kept (the
        // per-pixel decision refuses what they cannot tell, see `SflmProfile::standard`).
        let cells_refined = self.full || (self.mode == Mode::Block && !self.paper);
        let tested = self.min_texture.is_some() || self.uniqueness.is_some();
        Refinements {
            subpixel: cells_refined && !self.no_subpixel,
            confidence: ((cells_refined || tested) && !self.no_confidence).then_some(confidence),
            median: !self.no_median,
        }
    }

    /// The profile of the default (projection, neither `--paper` nor `--full`): the controller's
    /// [`SflmProfile::standard`] with the sizes and band of the flags.
    fn standard(&self) -> Option<SflmProfile> {
        (self.mode == Mode::Projection && !self.paper && !self.full).then(|| SflmProfile {
            projection: ProjectionParams {
                strip_height: self.strip_height,
                strip_stride: self.strip_stride,
                window: self.window,
                window_stride: self.window_stride,
            },
            band_width_px: self.band_width,
            band_x0_px: self.band_x,
            refine: self.refinements(),
            ..SflmProfile::standard()
        })
    }

    fn config(&self) -> MatchConfig {
        MatchConfig {
            search: self.search,
            direction: self.direction.into(),
            band: Band {
                x0_px: self.band_x,
                width_px: self.band_width,
            },
            refine: self.refinements(),
            ..MatchConfig::default()
        }
    }

    fn matcher(&self) -> Result<Box<dyn Matcher>> {
        let config = self.config();
        Ok(match self.mode {
            Mode::Projection => {
                let params = ProjectionParams {
                    strip_height: self.strip_height,
                    strip_stride: self.strip_stride,
                    window: self.window,
                    window_stride: self.window_stride,
                };
                Box::new(ProjectionMatcher::new(params, config).context("invalid projection parameters")?)
            }
            Mode::Block => {
                let params = BlockParams {
                    block: self.block,
                    grid: self.grid,
                };
                Box::new(BlockMatcher::new(params, config).context("invalid block parameters")?)
            }
        })
    }

    /// `--band-width 200` or `--band-x 10 --band-width 200`.
    fn band_flags(&self) -> String {
        match self.band_x {
            Some(x) => format!("--band-x {x} --band-width {}", self.band_width),
            None => format!("--band-width {}", self.band_width),
        }
    }

    /// What to say before the core's message when the configuration does not fit the frames.
    fn misfit_context(&self, err: &sflm_core::Error, width: usize, height: usize) -> String {
        use sflm_core::Error as E;
        let band = self.band_flags();
        match err {
            E::Parameter(sflm_core::OutOfRange { name: "band_width", .. }) | E::BandOutsideFrame { .. } => {
                format!("{band} does not fit {width} px wide frames")
            }
            E::SearchOutsideFrame { .. } => format!(
                "--search {} --direction {} with {band} does not fit {width} px wide frames",
                self.search,
                Direction::from(self.direction)
            ),
            E::Parameter(sflm_core::OutOfRange {
                name: "strip_height", ..
            }) => {
                format!(
                    "--strip-height {} does not fit {height} px tall frames",
                    self.strip_height
                )
            }
            E::Parameter(sflm_core::OutOfRange { name: "window", .. }) => {
                format!("--window {} is larger than the band ({band})", self.window)
            }
            E::Parameter(sflm_core::OutOfRange { name: "block", .. }) => format!(
                "--block {} does not fit the band ({band}) of {width}x{height} frames",
                self.block
            ),
            _ => format!("the parameters do not fit {width}x{height} frames"),
        }
    }
}

/// How long `--repeat` matches untimed before it times.
const WARM_UP: Duration = Duration::from_millis(250);

/// Runs `sflm pair`.
pub fn run(args: &PairArgs) -> Result<()> {
    if args.disparity.is_some() && args.search.max_px() > KITTI_MAX_SEARCH_PX {
        anyhow::bail!(
            "--disparity writes shift x 256 in 16 bits: --search {} must end at {KITTI_MAX_SEARCH_PX} or below",
            args.search
        );
    }
    let (a, b) = load_pair(&args.a, &args.b)?;
    let mut matcher = args.matcher()?;
    let (width, height) = (a.width, a.height);
    matcher.grid(width, height).map_err(|e| {
        let context = args.misfit_context(&e, width, height);
        anyhow::Error::new(e).context(context)
    })?;
    let (view_a, view_b) = (a.view()?, b.view()?);

    let mut map = ShiftMap::new();
    let mut estimator = args
        .standard()
        .map(|p| if args.no_colour { p.without_colour() } else { p })
        .map(|p| CanopyEstimator::new(p, args.direction.into()))
        .transpose()
        .context("invalid profile")?;
    // One pass: the shifts (the default profile: frame B aligned on A first), and with
    // `--canopy-shifts` the canopy map the controller would act on.
    let band = args.canopy_shifts;
    let mut once = |map: &mut ShiftMap| -> Result<()> {
        match &mut estimator {
            Some(e) => {
                e.match_pair(&view_a, &view_b, args.search).context("matching failed")?;
                if let Some(band) = band {
                    let (focal_px, baseline_m, threshold) = band.threshold();
                    let rgb = a.rgb.as_deref();
                    e.classify(&view_a, &view_b, focal_px, baseline_m, threshold, rgb, None)
                        .context("canopy map failed")?;
                }
            }
            None => matcher.match_pair(&view_a, &view_b, map).context("matching failed")?,
        }
        Ok(())
    };
    let mut times_us = timed(args.repeat, || once(&mut map))?;
    if let Some(e) = &estimator {
        map = e.shifts().clone();
        let (dy, gain) = e.correction();
        if (dy, gain) != (0, 64) {
            note(format_args!(
                "frame B aligned on frame A before matching: moved {dy} rows, gain {:.3}",
                gain as f64 / 64.0
            ));
        }
    }
    if args.repeat > 1 {
        let (median, min) = median_and_min(&mut times_us);
        note(format_args!("pair_time_us median={median:.1} min={min:.1}"));
    }
    if let Some(path) = &args.disparity {
        write_disparity(args, &view_a, &view_b, path)?;
    }

    match &args.csv {
        Some(path) if path != Path::new("-") => {
            let file = File::create(path).with_context(|| format!("cannot create CSV file '{}'", path.display()))?;
            write_csv(BufWriter::new(file), &map)
                .with_context(|| format!("cannot write CSV file '{}'", path.display()))?;
            note(format_args!("{}", summary(args, &map, path)));
        }
        _ => write_csv(BufWriter::new(io::stdout().lock()), &map).context("cannot write CSV to standard output")?,
    }

    if let Some(path) = &args.png {
        write_png(args, &a, &map, path)?;
    }
    if let Some(band) = args.canopy_shifts {
        let mask = match &estimator {
            Some(e) => pixel_mask(e, a.width, a.height),
            None => canopy_mask(&map, band, a.width, a.height),
        };
        write_mask(band, mask, args.mask.as_deref())?;
    }
    Ok(())
}

/// The canopy mask of the default profile: its canopy pixels (depth, colour and opening) where
/// the cells analyse the frame, the cells' states elsewhere.
fn pixel_mask(e: &CanopyEstimator, width: usize, height: usize) -> GrayImage {
    let mut mask = mask_image(e.canopy(), width, height);
    if let (Some(pixels), Some((_, x0, bw, h))) = (e.canopy_pixels(), e.labels()) {
        for y in 0..h.min(height) {
            for i in 0..bw.min(width.saturating_sub(x0)) {
                let m = mask.get_pixel_mut((x0 + i) as u32, y as u32);
                if m.0[0] != MASK_UNKNOWN {
                    m.0[0] = if pixels[y * bw + i] != 0 {
                        MASK_CANOPY
                    } else {
                        MASK_CLEAR
                    };
                }
            }
        }
    }
    mask
}

/// Runs `once` `repeat` times and returns each run's time, µs; with `repeat > 1` after running
/// it untimed for [`WARM_UP`] (a processor that was idle takes tens of milliseconds to reach its
/// clock).
fn timed(repeat: usize, mut once: impl FnMut() -> Result<()>) -> Result<Vec<f64>> {
    if repeat > 1 {
        let start = Instant::now();
        while start.elapsed() < WARM_UP {
            once()?;
        }
    }
    let mut times_us = Vec::with_capacity(repeat);
    for _ in 0..repeat {
        let start = Instant::now();
        once()?;
        times_us.push(start.elapsed().as_secs_f64() * 1e6);
    }
    Ok(times_us)
}

/// Largest shift `--disparity` writes: KITTI's `shift × 256` must fit 16 bits.
const KITTI_MAX_SEARCH_PX: usize = 255;

/// `--disparity`: the shift of every pixel (timed like the cells with `--repeat`), as a KITTI
/// disparity PNG (`run` has checked that `--search` ends at [`KITTI_MAX_SEARCH_PX`] or below).
fn write_disparity(args: &PairArgs, a: &LumaView<'_>, b: &LumaView<'_>, path: &Path) -> Result<()> {
    let mut matcher = DisparityMatcher::new(DisparityParams::default()).context("invalid disparity parameters")?;
    let direction = Direction::from(args.direction);
    let mut times_us = timed(args.repeat, || {
        matcher
            .compute(a, b, args.search, direction)
            .with_context(|| format!("--disparity with --search {}", args.search))
    })?;
    if args.repeat > 1 {
        let (median, min) = median_and_min(&mut times_us);
        note(format_args!("disparity_time_us median={median:.1} min={min:.1}"));
    }
    let values: Vec<u16> = matcher.shifts().iter().map(|&s| kitti(s)).collect();
    let (measured, pixels) = (values.iter().filter(|&&v| v != 0).count(), values.len());
    let picture = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(a.width() as u32, a.height() as u32, values)
        .context("disparity picture of frame A's size")?;
    picture
        .save_with_format(path, image::ImageFormat::Png)
        .with_context(|| format!("cannot write disparity file '{}'", path.display()))?;
    note(format_args!(
        "disparity: {measured} of {} pixels measured ({:.1} %); wrote '{}' (16-bit, shift x 256, 0 not measured)",
        pixels,
        100.0 * measured as f64 / pixels as f64,
        path.display()
    ));
    Ok(())
}

/// A shift in KITTI's 16-bit disparity units: `round(shift × 256)`, 0 for not measured (`NaN`),
/// a measured shift that would round to 0 written 1 so that it stays measured.
fn kitti(shift_px: f32) -> u16 {
    if shift_px.is_nan() {
        0
    } else {
        (shift_px as f64 * 256.0).round().clamp(1.0, u16::MAX as f64) as u16
    }
}

/// The canopy mask of `--canopy-shifts`: its share on standard error, the PNG to `path` if given.
fn write_mask(band: ShiftBand, mask: GrayImage, path: Option<&Path>) -> Result<()> {
    let analysed = mask.as_raw().iter().filter(|&&v| v != MASK_UNKNOWN).count();
    let canopy = mask.as_raw().iter().filter(|&&v| v == MASK_CANOPY).count();
    let share = if analysed == 0 {
        "n/a".to_string()
    } else {
        format!("{:.1} %", 100.0 * canopy as f64 / analysed as f64)
    };
    let wrote = match path {
        Some(path) => {
            mask.save_with_format(path, image::ImageFormat::Png)
                .with_context(|| format!("cannot write mask file '{}'", path.display()))?;
            format!("; wrote '{}'", path.display())
        }
        None => String::new(),
    };
    note(format_args!(
        "canopy shifts {band} px: {canopy} of {analysed} analysed pixels canopy ({share}){wrote}"
    ));
    Ok(())
}

fn write_png(args: &PairArgs, a: &Frame, map: &ShiftMap, path: &Path) -> Result<()> {
    let band = Band {
        x0_px: args.band_x,
        width_px: args.band_width,
    }
    .resolve(a.width)
    .context("band does not fit frame A")?;
    let picture = render::shift_picture(a, map, band, args.search);
    picture
        .save_with_format(path, image::ImageFormat::Png)
        .with_context(|| format!("cannot write PNG file '{}'", path.display()))?;
    note(format_args!(
        "png: {}; wrote '{}'",
        render::legend(args.search),
        path.display()
    ));
    Ok(())
}

/// Median (mean of the two middle values for an even count) and minimum; `values` is sorted.
fn median_and_min(values: &mut [f64]) -> (f64, f64) {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let median = if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    };
    (median, values[0])
}

/// The CSV of the shift map: header, then one row per cell, top row first, left to right.
fn write_csv(mut out: impl Write, map: &ShiftMap) -> io::Result<()> {
    let g = map.geometry();
    writeln!(out, "x,y,shift,cost,valid")?;
    for row in 0..g.rows {
        for col in 0..g.cols {
            let (x, y) = g.centre(col, row);
            let cell = map.get(row * g.cols + col);
            writeln!(
                out,
                "{},{},{:.3},{:.3},{}",
                coordinate(x),
                coordinate(y),
                cell.shift_px,
                cell.cost,
                u8::from(cell.is_valid())
            )?;
        }
    }
    out.flush()
}

/// A cell coordinate with at most two decimals and no trailing zeros: `148`, `148.5`.
fn coordinate(v: f32) -> String {
    let s = format!("{v:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".to_string() } else { s.to_string() }
}

/// The one-line summary printed when the CSV goes to a file.
fn summary(args: &PairArgs, map: &ShiftMap, path: &Path) -> String {
    let mut valid: Vec<f64> = map.iter().filter(|c| c.is_valid()).map(|c| c.shift_px as f64).collect();
    let median = if valid.is_empty() {
        "n/a".to_string()
    } else {
        format!("{:.2} px", median_and_min(&mut valid).0)
    };
    format!(
        "wrote '{}': {} cells, {} valid, median shift {median} (mode {}, search {} {})",
        path.display(),
        map.len(),
        valid.len(),
        args.mode.as_str(),
        args.search,
        Direction::from(args.direction),
    )
}

/// A line on standard error; a closed standard error is not worth failing for.
fn note(line: std::fmt::Arguments<'_>) {
    let _ = writeln!(io::stderr(), "{line}");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coordinates_have_no_trailing_noise() {
        assert_eq!(coordinate(148.0), "148");
        assert_eq!(coordinate(148.5), "148.5");
        assert_eq!(coordinate(8.25), "8.25");
        assert_eq!(coordinate(10.0), "10");
        assert_eq!(coordinate(0.0), "0");
        assert_eq!(coordinate(100.004), "100");
    }

    #[test]
    fn kitti_values_are_shift_times_256_and_zero_only_when_not_measured() {
        assert_eq!(kitti(f32::NAN), 0);
        assert_eq!(kitti(0.0), 1);
        assert_eq!(kitti(1.0), 256);
        assert_eq!(kitti(12.25), 3136);
        assert_eq!(kitti(300.0), u16::MAX);
    }

    #[test]
    fn median_of_an_even_count_is_the_mean_of_the_middle_two() {
        assert_eq!(median_and_min(&mut [3.0, 1.0, 2.0]), (2.0, 1.0));
        assert_eq!(median_and_min(&mut [4.0, 1.0, 3.0, 2.0]), (2.5, 1.0));
    }

    #[test]
    fn shift_bands_parse_with_fractions_and_refuse_what_is_not_a_band() {
        assert_eq!(
            "20.5..60".parse::<ShiftBand>(),
            Ok(ShiftBand {
                min_px: 20.5,
                max_px: 60.0
            })
        );
        assert!("0..0.5".parse::<ShiftBand>().is_ok());
        assert!("7..7".parse::<ShiftBand>().is_ok());
        for (bad, why) in [
            ("60..20", "MIN 60 > MAX 20"),
            ("-1..20", "negative"),
            ("nan..20", "not finite"),
            ("0..inf", "not finite"),
            ("a..20", "not a number"),
            ("20", "expected MIN..MAX"),
            ("0..0", "MAX must be > 0"),
        ] {
            let err = bad.parse::<ShiftBand>().unwrap_err();
            assert!(err.contains(why), "{bad}: {err}");
        }
    }

    /// The reference, as simple as possible: what `--canopy-shifts` promises.
    fn in_band(s: f32, band: ShiftBand) -> bool {
        s > 0.0 && band.min_px <= s as f64 && s as f64 <= band.max_px
    }

    #[test]
    fn canopy_map_of_a_shift_band_keeps_exactly_the_shifts_in_it() {
        let bands = [
            (20.5, 60.0),
            (0.0, 63.0),
            (7.0, 7.0),
            (0.1, 0.3),
            (1.0 / 3.0, 100.0 / 3.0),
            (24.0, 24.000001),
            (5e-46, 1e-45),
            (1e-300, 1e200),
        ];
        let mut canopy = CanopyMap::new();
        for (min_px, max_px) in bands {
            let band = ShiftBand { min_px, max_px };
            let mut shifts = vec![0.0f32, -0.0, 1e-45, f32::MAX, f32::NAN, -1.0, 30.0];
            for edge in [min_px, max_px] {
                let r = edge as f32;
                shifts.extend([r.next_down(), r, r.next_up(), r.next_up().next_up()]);
            }
            let n = shifts.len();
            let geometry = sflm_core::GridGeometry {
                cols: n,
                rows: 1,
                ..Default::default()
            };
            let statuses = vec![sflm_core::CellStatus::Valid; n];
            let map = ShiftMap::from_parts(geometry, shifts.clone(), vec![0.0; n], statuses).unwrap();
            let (focal_px, baseline_m, threshold) = band.threshold();
            canopy.update(&map, focal_px, baseline_m, threshold, InvalidPolicy::Clear);
            for (&s, &state) in shifts.iter().zip(canopy.states()) {
                assert_eq!(
                    state == sflm_core::CanopyState::Canopy,
                    in_band(s, band),
                    "{band}: shift {s:e}"
                );
            }
        }
    }
}
