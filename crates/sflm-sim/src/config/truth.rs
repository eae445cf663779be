//! The ground truth's parameters: what `[truth]` of a scene file sets; the drawing itself is in
//! `crate::wall`.

use serde::{Deserialize, Serialize};

use crate::error::{SimError, check};

/// The pass's ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TruthConfig {
    /// Write `gt_wall.png` and `gt_zones.csv`.
    pub enabled: bool,
    /// Size of a wall-map cell, metres (1 cm by default).
    pub wall_cell_m: f64,
    /// Nozzle zones over the canopy height.
    pub zones: usize,
    /// Length of a `gt_zones.csv` bin along the row, metres.
    pub zone_step_m: f64,
}

impl Default for TruthConfig {
    /// 1 cm cells, 10 zones (the paper's "approximately ten nozzles", §3), 5 cm bins.
    fn default() -> Self {
        Self {
            enabled: true,
            wall_cell_m: 0.01,
            zones: 10,
            zone_step_m: 0.05,
        }
    }
}

impl TruthConfig {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        check("truth.wall_cell_m", self.wall_cell_m, 0.001, 0.5)?;
        check("truth.zones", self.zones as f64, 1.0, 100.0)?;
        check("truth.zone_step_m", self.zone_step_m, self.wall_cell_m, 100.0)
    }
}
