//! `sflm pair A B`: the shift grid between two image files.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use sflm_core::{
    Band, BlockMatcher, BlockParams, Confidence, Direction, MAX_BLOCK, MAX_STRIP_HEIGHT, MatchConfig, Matcher,
    ProjectionMatcher, ProjectionParams, Refinements, SearchRange, ShiftMap,
};

use crate::frames::{Frame, load_pair};
use crate::render;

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
    /// The paper's exact profile: --no-subpixel --no-confidence (integer argmin, then the median).
    #[arg(long, conflicts_with_all = ["min_texture", "uniqueness"])]
    pub paper: bool,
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
        Refinements {
            subpixel: !(self.no_subpixel || self.paper),
            confidence: (!(self.no_confidence || self.paper)).then_some(confidence),
            median: !self.no_median,
        }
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
            E::Parameter { name: "band_width", .. } | E::BandOutsideFrame { .. } => {
                format!("{band} does not fit {width} px wide frames")
            }
            E::SearchOutsideFrame { .. } => format!(
                "--search {} --direction {} with {band} does not fit {width} px wide frames",
                self.search,
                Direction::from(self.direction)
            ),
            E::Parameter {
                name: "strip_height", ..
            } => {
                format!(
                    "--strip-height {} does not fit {height} px tall frames",
                    self.strip_height
                )
            }
            E::Parameter { name: "window", .. } => {
                format!("--window {} is larger than the band ({band})", self.window)
            }
            E::Parameter { name: "block", .. } => format!(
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
    let (a, b) = load_pair(&args.a, &args.b)?;
    let mut matcher = args.matcher()?;
    let (width, height) = (a.width, a.height);
    matcher.grid(width, height).map_err(|e| {
        let context = args.misfit_context(&e, width, height);
        anyhow::Error::new(e).context(context)
    })?;
    let (view_a, view_b) = (a.view()?, b.view()?);

    let mut map = ShiftMap::new();
    if args.repeat > 1 {
        // Warm-up: a processor that was idle takes tens of milliseconds to reach its clock.
        let start = Instant::now();
        while start.elapsed() < WARM_UP {
            matcher
                .match_pair(&view_a, &view_b, &mut map)
                .context("matching failed")?;
        }
    }
    let mut times_us = Vec::with_capacity(args.repeat);
    for _ in 0..args.repeat {
        let start = Instant::now();
        matcher
            .match_pair(&view_a, &view_b, &mut map)
            .context("matching failed")?;
        times_us.push(start.elapsed().as_secs_f64() * 1e6);
    }
    if args.repeat > 1 {
        let (median, min) = median_and_min(&mut times_us);
        note(format_args!("pair_time_us median={median:.1} min={min:.1}"));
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
    fn median_of_an_even_count_is_the_mean_of_the_middle_two() {
        assert_eq!(median_and_min(&mut [3.0, 1.0, 2.0]), (2.0, 1.0));
        assert_eq!(median_and_min(&mut [4.0, 1.0, 3.0, 2.0]), (2.5, 1.0));
    }
}
