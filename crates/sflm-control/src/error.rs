//! Errors of the controller: a configuration out of range, or inputs that do not fit it.

use thiserror::Error;

/// Why a configuration or an input of the controller was refused.
///
/// Every variant names the parameter, the value given and the valid range, so a message can be
/// shown to a user as is.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum Error {
    /// A numeric parameter is outside its valid range.
    #[error(transparent)]
    Parameter(#[from] sflm_core::OutOfRange),
    /// A nozzle zone lies entirely outside the image.
    #[error(
        "nozzle {nozzle} covers image rows {top_px} ..< {bottom_px}, outside the image (rows 0 ..< {height_px}); \
         check the camera height, wall distance and the wall's bottom and top"
    )]
    ZoneOutsideImage {
        /// Nozzle number, 1 the lowest.
        nozzle: usize,
        /// First row of the zone (may be negative).
        top_px: f64,
        /// One past the last row of the zone.
        bottom_px: f64,
        /// Image height.
        height_px: usize,
    },
    /// A nozzle zone holds the centre of no cell of the canopy map.
    #[error(
        "nozzle {nozzle} covers image rows {top_px} ..< {bottom_px}, which hold no cell centre of the canopy map \
         ({rows} rows of cells from y = {first_y_px} px, pitch {pitch_y_px} px); use fewer nozzles or a finer grid"
    )]
    EmptyZone {
        /// Nozzle number, 1 the lowest.
        nozzle: usize,
        /// First row of the zone.
        top_px: f64,
        /// One past the last row of the zone.
        bottom_px: f64,
        /// Rows of cells in the map.
        rows: usize,
        /// Centre y of the first row of cells.
        first_y_px: f32,
        /// Distance between cell centres along y.
        pitch_y_px: f32,
    },
    /// A slice holds a different number of values than there are nozzles or cells.
    #[error("{what} holds {got} values, expected {expected}")]
    Length {
        /// What the slice is (`leaf_fractions`, `canopy_states`…).
        what: &'static str,
        /// Values given.
        got: usize,
        /// Values expected.
        expected: usize,
    },
    /// A nozzle number outside `1 ..= count`.
    #[error("invalid nozzle {nozzle} (expected 1 ..= {count})")]
    Nozzle {
        /// The nozzle number given, 1 the lowest.
        nozzle: usize,
        /// Number of nozzles.
        count: usize,
    },
    /// A position went backwards: the controller only follows forward travel.
    #[error("{what} went backwards from {from_m} m to {to_m} m: reversing is not supported")]
    Reversing {
        /// Which position (`odometer_m`, `wall_position_m`).
        what: &'static str,
        /// The last position accepted.
        from_m: f64,
        /// The position given.
        to_m: f64,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use sflm_core::check_range;

    /// [`check_range`] as the controller's error.
    fn check(name: &'static str, value: f64, min: f64, max: f64) -> Result<(), Error> {
        Ok(check_range(name, value, min, max)?)
    }

    #[test]
    fn messages_name_the_parameter_value_and_range() {
        assert_eq!(
            check("on_pct", 120.0, 0.0, 100.0).unwrap_err().to_string(),
            "invalid on_pct 120 (expected 0 ..= 100)"
        );
        assert_eq!(
            check("min_on_m", -1.0, 0.0, f64::MAX).unwrap_err().to_string(),
            "invalid min_on_m -1 (expected >= 0)"
        );
        assert!(check("x", f64::NAN, 0.0, 1.0).is_err());
        let e = Error::Reversing {
            what: "odometer_m",
            from_m: 2.0,
            to_m: 1.5,
        };
        assert_eq!(
            e.to_string(),
            "odometer_m went backwards from 2 m to 1.5 m: reversing is not supported"
        );
    }
}
