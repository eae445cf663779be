//! What every picture sflm draws shares, so that the evaluation's plots, the run's overlays and
//! nozzle timelines and `sflm pair`'s shift picture look alike and render the same on any
//! machine.
//!
//! # Brief overview
//!
//! * [`ensure_font`] — registers the shipped DejaVu Sans (`assets/fonts/`, embedded in the
//!   binary) as plotters' `sans-serif`, once per process: no system font is needed.
//! * [`colour`] — the Turbo colour map and the part of it used for measurements.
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
