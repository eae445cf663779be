//! The matchers' common output: a grid of cells, each with a shift, a cost and a status.

/// Where the cells of a shift map lie in frame A, in pixels.
///
/// Pixel `i` covers `[i, i + 1)`, so a window of width `w` starting at column `p` has its
/// centre at `p + w / 2`. Cell `(col, row)` is centred at
/// `(first_x_px + col * pitch_x_px, first_y_px + row * pitch_y_px)` and covers a
/// `footprint_w_px × footprint_h_px` rectangle around that centre.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GridGeometry {
    /// Cells per row.
    pub cols: usize,
    /// Rows of cells.
    pub rows: usize,
    /// Centre x of the first column of cells.
    pub first_x_px: f32,
    /// Centre y of the first row of cells.
    pub first_y_px: f32,
    /// Distance between cell centres along x.
    pub pitch_x_px: f32,
    /// Distance between cell centres along y.
    pub pitch_y_px: f32,
    /// Width of the pixels a cell's cost is computed over.
    pub footprint_w_px: f32,
    /// Height of the pixels a cell's cost is computed over.
    pub footprint_h_px: f32,
}

impl GridGeometry {
    /// The grid of both matchers: `cols × rows` cells whose `footprint_px = (w, h)` rectangles
    /// start at column `x0_px`, row 0, and repeat every `pitch_px = (x, y)` pixels; each cell's
    /// centre is the centre of its footprint.
    ///
    /// ```
    /// use sflm_core::GridGeometry;
    /// // The paper's projection grid: 16 × 16 px windows every 4 px, from column 100.
    /// let g = GridGeometry::regular(3, 2, 100, (16, 16), (4, 4));
    /// assert_eq!(g.centre(0, 0), (108.0, 8.0));
    /// assert_eq!(g.centre(2, 1), (116.0, 12.0));
    /// ```
    pub fn regular(
        cols: usize,
        rows: usize,
        x0_px: usize,
        footprint_px: (usize, usize),
        pitch_px: (usize, usize),
    ) -> Self {
        let (w, h) = footprint_px;
        Self {
            cols,
            rows,
            first_x_px: x0_px as f32 + w as f32 / 2.0,
            first_y_px: h as f32 / 2.0,
            pitch_x_px: pitch_px.0 as f32,
            pitch_y_px: pitch_px.1 as f32,
            footprint_w_px: w as f32,
            footprint_h_px: h as f32,
        }
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.cols * self.rows
    }

    /// True when the grid has no cell.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Centre of cell `(col, row)` in frame-A pixels.
    pub fn centre(&self, col: usize, row: usize) -> (f32, f32) {
        (
            self.first_x_px + col as f32 * self.pitch_x_px,
            self.first_y_px + row as f32 * self.pitch_y_px,
        )
    }
}

/// Why a cell holds, or does not hold, a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum CellStatus {
    /// The shift is a measurement.
    #[default]
    Valid,
    /// Frame A has too little texture in the cell to match it.
    LowTexture,
    /// Another, non-adjacent shift matches almost as well (repeated or flat texture).
    Ambiguous,
}

/// One cell of a shift map.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Cell {
    /// Shift of the best match in pixels, in the direction of motion (`>= 0`).
    pub shift_px: f32,
    /// Mean absolute error of the best match, in grey levels per pixel.
    pub cost: f32,
    /// Whether the shift is a measurement.
    pub status: CellStatus,
}

impl Cell {
    /// True when the shift is a measurement.
    pub fn is_valid(&self) -> bool {
        self.status == CellStatus::Valid
    }
}

/// A grid of shifts measured between two frames.
///
/// Stored as three parallel arrays (shifts, costs, statuses) in row-major order, row 0 at the
/// top of the frame, so that consumers and the SIMD post-processing read them as plain slices.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ShiftMap {
    geometry: GridGeometry,
    shifts: Vec<f32>,
    costs: Vec<f32>,
    statuses: Vec<CellStatus>,
}

/// Mutable access to a run of cells, for the matchers.
pub(crate) struct CellsMut<'a> {
    pub shifts: &'a mut [f32],
    pub costs: &'a mut [f32],
    pub statuses: &'a mut [CellStatus],
}

impl CellsMut<'_> {
    #[inline]
    pub fn set(&mut self, i: usize, cell: Cell) {
        self.shifts[i] = cell.shift_px;
        self.costs[i] = cell.cost;
        self.statuses[i] = cell.status;
    }

    pub fn len(&self) -> usize {
        self.shifts.len()
    }
}

impl ShiftMap {
    /// An empty map; a matcher sizes it on first use and reuses its storage afterwards.
    pub fn new() -> Self {
        Self::default()
    }

    /// A map from its parts, for shift grids measured elsewhere (a recording, a test): each
    /// slice holds one value per cell of `geometry`, row-major.
    pub fn from_parts(
        geometry: GridGeometry,
        shifts: Vec<f32>,
        costs: Vec<f32>,
        statuses: Vec<CellStatus>,
    ) -> Result<Self, crate::Error> {
        let n = geometry.len();
        for (what, len) in [
            ("shifts", shifts.len()),
            ("costs", costs.len()),
            ("statuses", statuses.len()),
        ] {
            if len != n {
                return Err(crate::Error::Parameter(crate::OutOfRange {
                    name: what,
                    value: len as f64,
                    min: n as f64,
                    max: n as f64,
                }));
            }
        }
        Ok(Self {
            geometry,
            shifts,
            costs,
            statuses,
        })
    }

    /// Resizes to `geometry`, reusing storage.
    pub(crate) fn reset(&mut self, geometry: GridGeometry) {
        self.geometry = geometry;
        let n = geometry.len();
        self.shifts.resize(n, 0.0);
        self.costs.resize(n, 0.0);
        self.statuses.resize(n, CellStatus::Valid);
    }

    /// The grid.
    pub fn geometry(&self) -> &GridGeometry {
        &self.geometry
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.shifts.len()
    }

    /// True when the map has no cell.
    pub fn is_empty(&self) -> bool {
        self.shifts.is_empty()
    }

    /// Every cell's shift in pixels, row-major.
    pub fn shifts(&self) -> &[f32] {
        &self.shifts
    }

    /// Every cell's cost (mean absolute error, grey levels per pixel), row-major.
    pub fn costs(&self) -> &[f32] {
        &self.costs
    }

    /// Every cell's status, row-major.
    pub fn statuses(&self) -> &[CellStatus] {
        &self.statuses
    }

    /// Cell `i` in row-major order.
    ///
    /// # Panics
    /// If `i >= len()`.
    pub fn get(&self, i: usize) -> Cell {
        Cell {
            shift_px: self.shifts[i],
            cost: self.costs[i],
            status: self.statuses[i],
        }
    }

    /// Cell `(col, row)`.
    ///
    /// # Panics
    /// If `col >= cols` or `row >= rows`.
    pub fn cell(&self, col: usize, row: usize) -> Cell {
        assert!(
            col < self.geometry.cols && row < self.geometry.rows,
            "cell ({col}, {row}) outside the grid"
        );
        self.get(row * self.geometry.cols + col)
    }

    /// The cells in row-major order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Cell> + '_ {
        (0..self.len()).map(|i| self.get(i))
    }

    /// Number of valid cells.
    pub fn valid_count(&self) -> usize {
        self.statuses.iter().filter(|&&s| s == CellStatus::Valid).count()
    }

    /// Cells `range` for writing.
    pub(crate) fn cells_mut(&mut self, range: std::ops::Range<usize>) -> CellsMut<'_> {
        CellsMut {
            shifts: &mut self.shifts[range.clone()],
            costs: &mut self.costs[range.clone()],
            statuses: &mut self.statuses[range],
        }
    }

    /// Shifts for writing and statuses for reading (the median).
    pub(crate) fn shifts_mut_with_statuses(&mut self) -> (&mut [f32], &[CellStatus]) {
        (&mut self.shifts, &self.statuses)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_parts_checks_one_value_per_cell() {
        let g = GridGeometry {
            cols: 2,
            rows: 1,
            ..GridGeometry::default()
        };
        let m = ShiftMap::from_parts(g, vec![1.0, 2.0], vec![0.0; 2], vec![CellStatus::Valid; 2]).unwrap();
        assert_eq!(m.cell(1, 0).shift_px, 2.0);
        assert!(ShiftMap::from_parts(g, vec![1.0], vec![0.0; 2], vec![CellStatus::Valid; 2]).is_err());
    }
}
