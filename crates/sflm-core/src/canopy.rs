//! The canopy map: which cells see the leaf wall, by a double threshold on distance (paper §3.5).

use crate::Error;
use crate::shiftmap::{CellStatus, GridGeometry, ShiftMap};

/// The distance band of the leaf wall, metres from the camera, both ends included.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CanopyThreshold {
    /// Nearest distance that is still canopy.
    pub near_m: f64,
    /// Farthest distance that is still canopy.
    pub far_m: f64,
}

impl CanopyThreshold {
    /// A band `near_m ..= far_m`, with `0 < near_m < far_m`.
    pub fn new(near_m: f64, far_m: f64) -> Result<Self, Error> {
        if !(near_m.is_finite() && near_m > 0.0) {
            return Err(Error::Parameter {
                name: "canopy_near_m",
                value: near_m,
                min: f64::MIN_POSITIVE,
                max: far_m,
            });
        }
        if !(far_m.is_finite() && far_m > near_m) {
            return Err(Error::Parameter {
                name: "canopy_far_m",
                value: far_m,
                min: near_m,
                max: f64::MAX,
            });
        }
        Ok(Self { near_m, far_m })
    }

    /// The band as shifts: `(f·b / far, f·b / near)` pixels, for a baseline `baseline_m`.
    pub fn shift_band_px(&self, focal_px: f64, baseline_m: f64) -> (f64, f64) {
        (focal_px * baseline_m / self.far_m, focal_px * baseline_m / self.near_m)
    }
}

/// What a cell of the canopy map says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CanopyState {
    /// The cell's distance lies in the canopy band.
    Canopy,
    /// The cell's distance lies outside the band (nearer, or the row behind, or the sky).
    #[default]
    Clear,
    /// The cell holds no measurement and the policy keeps it unknown.
    Unknown,
}

/// What an invalid cell (no measurement: no texture, or an ambiguous match) becomes.
///
/// The default is [`InvalidPolicy::Clear`]: where nothing was measured the map says "no leaf",
/// as the paper's bench does, so a sensor that cannot see is charged with missed leaves rather
/// than credited with guesses. A sprayer that would rather spray when unsure uses
/// [`InvalidPolicy::Canopy`]; a consumer that fills gaps itself uses [`InvalidPolicy::Unknown`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InvalidPolicy {
    /// Invalid cells are clear (no leaf).
    #[default]
    Clear,
    /// Invalid cells are canopy (spray when unsure).
    Canopy,
    /// Invalid cells stay [`CanopyState::Unknown`].
    Unknown,
}

/// A binary (or ternary, see [`InvalidPolicy`]) map of the canopy over a shift map's grid.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CanopyMap {
    geometry: GridGeometry,
    states: Vec<CanopyState>,
}

impl CanopyMap {
    /// An empty map; its storage is reused by [`CanopyMap::update`].
    pub fn new() -> Self {
        Self::default()
    }

    /// Classifies every cell of `shifts`: canopy when `near_m <= f·b / shift <= far_m`.
    ///
    /// The test is made on shifts (`f·b / far <= shift <= f·b / near`), so a zero shift (a
    /// point at infinity) is simply clear.
    pub fn update(
        &mut self,
        shifts: &ShiftMap,
        focal_px: f64,
        baseline_m: f64,
        threshold: CanopyThreshold,
        policy: InvalidPolicy,
    ) {
        let (lo, hi) = threshold.shift_band_px(focal_px, baseline_m);
        let invalid = match policy {
            InvalidPolicy::Clear => CanopyState::Clear,
            InvalidPolicy::Canopy => CanopyState::Canopy,
            InvalidPolicy::Unknown => CanopyState::Unknown,
        };
        self.geometry = *shifts.geometry();
        self.states.clear();
        self.states
            .extend(shifts.shifts().iter().zip(shifts.statuses()).map(|(&s, &status)| {
                let s = s as f64;
                if status != CellStatus::Valid {
                    invalid
                } else if lo <= s && s <= hi {
                    CanopyState::Canopy
                } else {
                    CanopyState::Clear
                }
            }));
    }

    /// ANDs the map with a green mask (`green[i]` for cell `i`, see [`crate::GreenMask::cells`]):
    /// canopy cells that are not green become clear; other cells are left as they are.
    ///
    /// # Panics
    /// If `green` does not hold one value per cell.
    pub fn apply_green(&mut self, green: &[bool]) {
        assert_eq!(green.len(), self.states.len(), "one green value per cell");
        for (state, &g) in self.states.iter_mut().zip(green) {
            if *state == CanopyState::Canopy && !g {
                *state = CanopyState::Clear;
            }
        }
    }

    /// The grid, the same as the shift map's.
    pub fn geometry(&self) -> &GridGeometry {
        &self.geometry
    }

    /// The states in row-major order.
    pub fn states(&self) -> &[CanopyState] {
        &self.states
    }

    /// The state of cell `(col, row)`.
    ///
    /// # Panics
    /// If the cell is outside the grid.
    pub fn state(&self, col: usize, row: usize) -> CanopyState {
        assert!(
            col < self.geometry.cols && row < self.geometry.rows,
            "cell ({col}, {row}) outside the grid"
        );
        self.states[row * self.geometry.cols + col]
    }

    /// Fraction of cells that are canopy, `0..=1` (0 for an empty map).
    pub fn canopy_fraction(&self) -> f64 {
        if self.states.is_empty() {
            return 0.0;
        }
        self.states.iter().filter(|&&s| s == CanopyState::Canopy).count() as f64 / self.states.len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shiftmap::Cell;

    fn map(cells: &[(f32, CellStatus)]) -> ShiftMap {
        let mut m = ShiftMap::new();
        m.reset(GridGeometry {
            cols: cells.len(),
            rows: 1,
            ..GridGeometry::default()
        });
        let mut out = m.cells_mut(0..cells.len());
        for (i, &(s, st)) in cells.iter().enumerate() {
            out.set(
                i,
                Cell {
                    shift_px: s,
                    cost: 0.0,
                    status: st,
                },
            );
        }
        m
    }

    #[test]
    fn double_threshold_on_distance() {
        // f·b = 100 px·m: canopy 1.0..2.0 m is shifts 50..100 px.
        let t = CanopyThreshold::new(1.0, 2.0).unwrap();
        let shifts = map(&[
            (49.0, CellStatus::Valid),
            (50.0, CellStatus::Valid),
            (75.0, CellStatus::Valid),
            (100.0, CellStatus::Valid),
            (101.0, CellStatus::Valid),
            (0.0, CellStatus::Valid),
        ]);
        let mut c = CanopyMap::new();
        c.update(&shifts, 500.0, 0.2, t, InvalidPolicy::Clear);
        use CanopyState::*;
        assert_eq!(c.states(), &[Clear, Canopy, Canopy, Canopy, Clear, Clear]);
        assert!((c.canopy_fraction() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn invalid_cells_follow_the_policy() {
        let t = CanopyThreshold::new(1.0, 2.0).unwrap();
        let shifts = map(&[(75.0, CellStatus::LowTexture), (75.0, CellStatus::Ambiguous)]);
        let mut c = CanopyMap::new();
        for (policy, want) in [
            (InvalidPolicy::Clear, CanopyState::Clear),
            (InvalidPolicy::Canopy, CanopyState::Canopy),
            (InvalidPolicy::Unknown, CanopyState::Unknown),
        ] {
            c.update(&shifts, 500.0, 0.2, t, policy);
            assert_eq!(c.states(), &[want, want]);
        }
    }

    #[test]
    fn green_mask_clears_canopy_that_is_not_green() {
        let t = CanopyThreshold::new(1.0, 2.0).unwrap();
        let shifts = map(&[
            (75.0, CellStatus::Valid),
            (75.0, CellStatus::Valid),
            (10.0, CellStatus::Valid),
        ]);
        let mut c = CanopyMap::new();
        c.update(&shifts, 500.0, 0.2, t, InvalidPolicy::Clear);
        c.apply_green(&[true, false, true]);
        assert_eq!(
            c.states(),
            &[CanopyState::Canopy, CanopyState::Clear, CanopyState::Clear]
        );
    }

    #[test]
    fn thresholds_are_checked() {
        assert!(CanopyThreshold::new(0.0, 1.0).is_err());
        assert!(CanopyThreshold::new(2.0, 1.0).is_err());
        assert!(CanopyThreshold::new(1.0, f64::NAN).is_err());
    }
}
