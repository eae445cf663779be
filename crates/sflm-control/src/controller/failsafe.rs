//! [`FailSafe`]: what every nozzle does while the loop cannot trust its frames or its speed.

/// What every nozzle does while the fail-safe is engaged; below the minimum speed they close
/// whatever this says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FailSafe {
    /// Close every nozzle (no product on what was not seen). The default.
    #[default]
    Closed,
    /// Open every nozzle fully (never miss canopy: continuous spraying).
    Open,
    /// Keep every nozzle as it was when the fail-safe engaged.
    Hold,
}

impl FailSafe {
    /// Sets `states` to what this fail-safe applies: all 0, all 1, or (hold) as they are.
    pub fn apply(self, states: &mut [f32]) {
        match self {
            FailSafe::Closed => states.fill(0.0),
            FailSafe::Open => states.fill(1.0),
            FailSafe::Hold => {}
        }
    }

    /// The name used in configuration files and flags: `closed`, `open`, `hold`.
    pub fn as_str(self) -> &'static str {
        match self {
            FailSafe::Closed => "closed",
            FailSafe::Open => "open",
            FailSafe::Hold => "hold",
        }
    }
}

impl std::str::FromStr for FailSafe {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "closed" => Ok(FailSafe::Closed),
            "open" => Ok(FailSafe::Open),
            "hold" => Ok(FailSafe::Hold),
            _ => Err(format!("invalid fail-safe {s:?} (expected closed, open or hold)")),
        }
    }
}
