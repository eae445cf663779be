//! What every picture sflm draws shares, so that the evaluation's plots, the run's overlays and
//! nozzle timelines and `sflm pair`'s shift picture look alike and render the same on any
//! machine.
//!
//! # Brief overview
//!
//! * [`ensure_font`] — registers the shipped DejaVu Sans (`assets/fonts/`, embedded in the
//!   binary) as plotters' `sans-serif`, once per process: no system font is needed.
//! * [`colour`] — the Turbo colour map and the part of it used for measurements.
//! * [`draw_fitted`] — a title or subtitle line, made smaller until it fits; [`MIN_PLOT_PX`] and
//!   [`MAX_PLOT_PX`], the plot sides every plot accepts.
//!
//! # Example
//!
//! ```
//! sflm_plot::ensure_font()?;
//! assert_eq!(sflm_plot::colour::turbo_measured(0.0), sflm_plot::colour::turbo(sflm_plot::colour::TURBO_SPAN.0));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, register_font};

pub mod colour;

/// The shipped font (DejaVu Sans; licence beside it in `assets/fonts/`).
static FONT: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

/// The shipped font could not be registered.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the shipped font DejaVuSans.ttf does not parse")]
#[non_exhaustive]
pub struct FontError;

/// Registers the shipped font as plotters' `sans-serif`, once per process. Every plot drawn
/// with plotters' `("sans-serif", size)` font calls this first.
pub fn ensure_font() -> Result<(), FontError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    if *REGISTERED.get_or_init(|| register_font("sans-serif", FontStyle::Normal, FONT).is_ok()) {
        Ok(())
    } else {
        Err(FontError)
    }
}

/// Smallest plot side accepted, pixels.
pub const MIN_PLOT_PX: u32 = 200;
/// Largest plot side accepted, pixels.
pub const MAX_PLOT_PX: u32 = 8192;

/// Draws `text` centred at `x` and in the middle of `area`'s height, in `size` px, or smaller
/// (down to 8 px) if it would not fit 96 % of the area's width (a long input path).
pub fn draw_fitted<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    size: f64,
    x: i32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let room = area.dim_in_pixel().0 as f64 * 0.96;
    let mut size = size;
    while size > 8.0 {
        let (w, _) = area.estimate_text_size(text, &TextStyle::from(("sans-serif", size).into_font()))?;
        if w as f64 <= room {
            break;
        }
        size *= 0.92;
    }
    let style = ("sans-serif", size)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Center));
    area.draw(&Text::new(text, (x, area.dim_in_pixel().1 as i32 / 2), style))
}
