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
        (self.first_x_px + col as f32 * self.pitch_x_px, self.first_y_px + row as f32 * self.pitch_y_px)
    }
}

/// Why a cell holds, or does not hold, a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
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
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ShiftMap {
    geometry: GridGeometry,
    cells: Vec<Cell>,
}

impl ShiftMap {
    /// An empty map; a matcher sizes it on first use and reuses its storage afterwards.
    pub fn new() -> Self {
        Self::default()
    }

    /// Resizes to `geometry`, reusing storage.
    pub(crate) fn reset(&mut self, geometry: GridGeometry) {
        self.geometry = geometry;
        self.cells.clear();
        self.cells.resize(geometry.len(), Cell::default());
    }

    /// The grid.
    pub fn geometry(&self) -> &GridGeometry {
        &self.geometry
    }

    /// The cells in row-major order (row 0 is the top of the frame).
    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    pub(crate) fn cells_mut(&mut self) -> &mut [Cell] {
        &mut self.cells
    }

    /// Cell `(col, row)`.
    ///
    /// # Panics
    /// If `col >= cols` or `row >= rows`.
    pub fn cell(&self, col: usize, row: usize) -> &Cell {
        assert!(col < self.geometry.cols && row < self.geometry.rows, "cell ({col}, {row}) outside the grid");
        &self.cells[row * self.geometry.cols + col]
    }

    /// Number of valid cells.
    pub fn valid_count(&self) -> usize {
        self.cells.iter().filter(|c| c.is_valid()).count()
    }
}
