//! Why a pass could not be scored against the truth.

use thiserror::Error;

use crate::error::SimError;

/// Why a valve schedule, a truth or a score was refused.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum TruthError {
    /// A numeric parameter is outside its valid range.
    #[error(transparent)]
    Parameter(#[from] sflm_core::OutOfRange),
    /// Two inputs disagree (a truth and a schedule, or two schedules, of different nozzle counts…).
    #[error("{what} holds {got} nozzles, expected {expected}")]
    Nozzles {
        /// Which input.
        what: &'static str,
        /// Nozzles it holds.
        got: usize,
        /// Nozzles expected.
        expected: usize,
    },
    /// A nozzle zone's height band holds no row of the wall map.
    #[error(
        "nozzle {nozzle}'s zone {bottom_m} ..< {top_m} m holds no row of the truth map ({rows} rows of {cell_m} m from {origin_m} m); use fewer nozzles"
    )]
    EmptyZone {
        /// Nozzle number, 1 the lowest.
        nozzle: usize,
        /// Bottom of the zone, metres above the ground.
        bottom_m: f64,
        /// Top of the zone.
        top_m: f64,
        /// Rows of the map.
        rows: usize,
        /// Height of one row.
        cell_m: f64,
        /// Height of the map's bottom edge.
        origin_m: f64,
    },
    /// The simulator refused the pass or its truth.
    #[error("the simulator refused the pass")]
    Sim(#[from] SimError),
    /// The controller refused its configuration or an input.
    #[error("the controller")]
    Control(#[from] sflm_control::Error),
}

/// [`sflm_core::check_range`] in this module's error.
pub(crate) fn check(name: &'static str, value: f64, min: f64, max: f64) -> Result<(), TruthError> {
    Ok(sflm_core::check_range(name, value, min, max)?)
}
