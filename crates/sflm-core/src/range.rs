//! The one range check of the project: a numeric parameter is finite and within `min ..= max`.
//!
//! Every crate's error enum wraps it in a `Parameter(OutOfRange)` variant (`#[from]`,
//! `#[error(transparent)]`), so a check reads `check_range("fps", fps, 1.0, 120.0)?` in any
//! crate, a caller matches `Error::Parameter(OutOfRange { name, .. })` whatever the crate, and
//! every message spells the range the same way ([`range_text`]).

use thiserror::Error;

/// A numeric parameter that is not finite or lies outside its valid range.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error("invalid {name} {value} (expected {})", range_text(*min, *max))]
pub struct OutOfRange {
    /// The parameter's name as the user knows it (`window`, `camera.fps`…).
    pub name: &'static str,
    /// The value given.
    pub value: f64,
    /// Smallest valid value.
    pub min: f64,
    /// Largest valid value (`f64::INFINITY` or anything from 1e15 up reads as "no upper bound").
    pub max: f64,
}

/// `Ok` when `value` is finite and in `min ..= max`, else the [`OutOfRange`] naming `name`.
///
/// ```
/// use sflm_core::check_range;
/// assert!(check_range("fps", 15.0, 1.0, 120.0).is_ok());
/// let e = check_range("fps", 0.0, 1.0, 120.0).unwrap_err();
/// assert_eq!(e.to_string(), "invalid fps 0 (expected 1 ..= 120)");
/// assert!(check_range("fps", f64::NAN, 1.0, 120.0).is_err());
/// ```
pub fn check_range(name: &'static str, value: f64, min: f64, max: f64) -> Result<(), OutOfRange> {
    if value.is_finite() && value >= min && value <= max {
        Ok(())
    } else {
        Err(OutOfRange { name, value, min, max })
    }
}

/// A range as a user reads it: `1 ..= 120`, or `>= 1` when the upper bound is open (1e15 and
/// above, which covers `usize::MAX as f64` and infinity).
pub fn range_text(min: f64, max: f64) -> String {
    if max >= 1e15 {
        format!(">= {min}")
    } else {
        format!("{min} ..= {max}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_ranges_read_as_lower_bounds() {
        let e = check_range("strip_stride", 0.0, 1.0, usize::MAX as f64).unwrap_err();
        assert_eq!(e.to_string(), "invalid strip_stride 0 (expected >= 1)");
        let e = check_range("window", 300.0, 1.0, 200.0).unwrap_err();
        assert_eq!(e.to_string(), "invalid window 300 (expected 1 ..= 200)");
    }

    #[test]
    fn bounds_are_inclusive_and_non_finite_values_fail() {
        assert!(check_range("x", 1.0, 1.0, 2.0).is_ok());
        assert!(check_range("x", 2.0, 1.0, 2.0).is_ok());
        assert!(check_range("x", f64::INFINITY, 1.0, f64::INFINITY).is_err());
        assert!(check_range("x", 0.999, 1.0, 2.0).is_err());
    }
}
