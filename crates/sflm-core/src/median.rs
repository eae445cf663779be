//! The 3×3 median over valid cells (paper §3.5).
//!
//! Each valid cell takes the median of the valid shifts among itself and its (up to eight)
//! neighbours: the values are sorted and element `k / 2` of the `k` values is taken, the upper
//! median when `k` is even. Invalid cells stay invalid and keep their shift: the median
//! removes outliers, it does not invent measurements. Costs and statuses are untouched.

use crate::shiftmap::Cell;

/// Reusable buffers of the median.
#[derive(Debug, Default, Clone)]
pub(crate) struct MedianScratch {
    shifts: Vec<f32>,
    valid: Vec<bool>,
}

/// Applies the median in place to a `cols × rows` grid of cells.
pub(crate) fn median3x3(cells: &mut [Cell], cols: usize, rows: usize, scratch: &mut MedianScratch) {
    debug_assert_eq!(cells.len(), cols * rows);
    scratch.shifts.clear();
    scratch.valid.clear();
    scratch.shifts.extend(cells.iter().map(|c| c.shift_px));
    scratch.valid.extend(cells.iter().map(|c| c.is_valid()));
    let (shifts, valid) = (&scratch.shifts, &scratch.valid);
    for row in 0..rows {
        let r0 = row.saturating_sub(1);
        let r1 = (row + 1).min(rows - 1);
        for col in 0..cols {
            let i = row * cols + col;
            if !valid[i] {
                continue;
            }
            let c0 = col.saturating_sub(1);
            let c1 = (col + 1).min(cols - 1);
            let mut values = [0f32; 9];
            let mut k = 0;
            for r in r0..=r1 {
                for c in c0..=c1 {
                    let j = r * cols + c;
                    if valid[j] {
                        // Insertion sort as the values arrive: at most nine of them.
                        let v = shifts[j];
                        let mut pos = k;
                        while pos > 0 && values[pos - 1] > v {
                            values[pos] = values[pos - 1];
                            pos -= 1;
                        }
                        values[pos] = v;
                        k += 1;
                    }
                }
            }
            cells[i].shift_px = values[k / 2];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shiftmap::CellStatus;

    fn grid(values: &[(f32, bool)]) -> Vec<Cell> {
        values
            .iter()
            .map(|&(s, v)| Cell {
                shift_px: s,
                cost: 0.0,
                status: if v { CellStatus::Valid } else { CellStatus::LowTexture },
            })
            .collect()
    }

    #[test]
    fn removes_a_lone_outlier() {
        let mut cells = grid(&[(5.0, true); 9]);
        cells[4].shift_px = 40.0;
        median3x3(&mut cells, 3, 3, &mut MedianScratch::default());
        assert!(cells.iter().all(|c| c.shift_px == 5.0));
    }

    #[test]
    fn ignores_invalid_cells_and_takes_the_upper_median() {
        // 2×2 grid: every cell sees all four; one is invalid, so valid cells see {1, 2, 3}
        // → 2; with the invalid one valid it would see 4 values and take the upper median.
        let mut cells = grid(&[(1.0, true), (2.0, true), (3.0, true), (100.0, false)]);
        median3x3(&mut cells, 2, 2, &mut MedianScratch::default());
        assert_eq!(cells.iter().map(|c| c.shift_px).collect::<Vec<_>>(), [2.0, 2.0, 2.0, 100.0]);
        let mut cells = grid(&[(1.0, true), (2.0, true), (3.0, true), (4.0, true)]);
        median3x3(&mut cells, 2, 2, &mut MedianScratch::default());
        assert!(cells.iter().all(|c| c.shift_px == 3.0));
    }

    #[test]
    fn borders_use_the_neighbours_they_have() {
        // 1×3 row: ends see two values (upper median = the larger), the middle sees three.
        let mut cells = grid(&[(1.0, true), (7.0, true), (3.0, true)]);
        median3x3(&mut cells, 3, 1, &mut MedianScratch::default());
        assert_eq!(cells.iter().map(|c| c.shift_px).collect::<Vec<_>>(), [7.0, 3.0, 7.0]);
    }
}
