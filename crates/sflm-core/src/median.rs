//! The 3×3 median over valid cells (paper §3.5).
//!
//! Each valid cell takes the median of the valid shifts among itself and its (up to eight)
//! neighbours: the values are sorted and element `k / 2` of the `k` values is taken, the upper
//! median when `k` is even. Invalid cells stay invalid and keep their shift: the median
//! removes outliers, it does not invent measurements. Costs and statuses are untouched.
//!
//! The grid is first copied into a buffer with a one-cell border of invalid cells, so borders
//! need no special case. The SIMD version sorts nine neighbour vectors of eight cells with a
//! sorting network, invalid values replaced by +∞, and picks element `k / 2` lane by lane: the
//! same value as the scalar specification, bit for bit.

use crate::shiftmap::CellStatus;
use crate::simd::CpuLevel;

/// Reusable buffers of the median.
#[derive(Debug, Default, Clone)]
pub(crate) struct MedianScratch {
    /// Shifts with a border, invalid cells as +∞.
    shifts: Vec<f32>,
    /// 1.0 for a valid cell, 0.0 for an invalid or border one.
    valid: Vec<f32>,
}

#[cfg(any(test, target_arch = "x86_64"))]
/// Calls `$m!` with the 25 comparators of a sorting network for nine values (each pair puts
/// the smaller value first): one list serves the table below and the unrolled SIMD code.
macro_rules! network9 {
    ($m:ident!($($args:tt)*)) => {
        $m!($($args)* (0, 3), (1, 7), (2, 5), (4, 8), (0, 7), (2, 4), (3, 8), (5, 6), (0, 2), (1, 3), (4, 5), (7, 8), (1, 4), (3, 6), (5, 7), (0, 1), (2, 4), (3, 5), (6, 8), (2, 3), (4, 5), (6, 7), (1, 2), (3, 4), (5, 6))
    };
}

#[cfg(any(test, target_arch = "x86_64"))]
/// Calls `$m!` with the 19 comparators of Paeth's median-of-nine network: afterwards element 4
/// is the median.
macro_rules! median9 {
    ($m:ident!($($args:tt)*)) => {
        $m!($($args)* (1, 2), (4, 5), (7, 8), (0, 1), (3, 4), (6, 7), (1, 2), (4, 5), (7, 8), (0, 3), (5, 8), (4, 7), (3, 6), (1, 4), (2, 5), (4, 7), (4, 2), (6, 4), (4, 2))
    };
}

#[cfg(test)]
macro_rules! as_array {
    ($(($i:literal, $j:literal)),*) => {
        [$(($i, $j)),*]
    };
}

/// The sorting network as a table (for the 0-1 tests).
#[cfg(test)]
const NETWORK9: [(usize, usize); 25] = network9!(as_array!());

/// The median network as a table (for the 0-1 tests).
#[cfg(test)]
const MEDIAN9: [(usize, usize); 19] = median9!(as_array!());

/// Applies the median in place to the shifts of a `cols × rows` grid.
pub(crate) fn median3x3(
    shifts: &mut [f32],
    statuses: &[CellStatus],
    cols: usize,
    rows: usize,
    scratch: &mut MedianScratch,
    cpu: CpuLevel,
) {
    assert!(shifts.len() == cols * rows && statuses.len() == cols * rows);
    let pc = cols + 2;
    // Border and invalid cells: +∞ and not counted. Rows 1..=rows are rewritten in full below,
    // so only the first and last rows need filling.
    let len = pc * (rows + 2);
    scratch.shifts.resize(len, f32::INFINITY);
    scratch.valid.resize(len, 0.0);
    scratch.shifts[..pc].fill(f32::INFINITY);
    scratch.valid[..pc].fill(0.0);
    scratch.shifts[len - pc..].fill(f32::INFINITY);
    scratch.valid[len - pc..].fill(0.0);
    for row in 0..rows {
        let base = (row + 1) * pc;
        let dst_s = &mut scratch.shifts[base..base + pc];
        let dst_v = &mut scratch.valid[base..base + pc];
        (dst_s[0], dst_v[0], dst_s[pc - 1], dst_v[pc - 1]) = (f32::INFINITY, 0.0, f32::INFINITY, 0.0);
        let src_s = &shifts[row * cols..(row + 1) * cols];
        let src_v = &statuses[row * cols..(row + 1) * cols];
        for ((d, &s), &st) in dst_s[1..=cols].iter_mut().zip(src_s).zip(src_v) {
            *d = if st == CellStatus::Valid { s } else { f32::INFINITY };
        }
        for (d, &st) in dst_v[1..=cols].iter_mut().zip(src_v) {
            *d = if st == CellStatus::Valid { 1.0 } else { 0.0 };
        }
    }
    for row in 0..rows {
        let out = &mut shifts[row * cols..(row + 1) * cols];
        #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
        let mut col = 0;
        #[cfg(target_arch = "x86_64")]
        if cpu.clamp_to_supported().has_avx2() {
            while col < cols && cols >= 8 {
                // The last vector overlaps the one before rather than leaving a scalar tail:
                // the median reads only the scratch copy, so cells computed twice agree.
                let c = col.min(cols - 8);
                // SAFETY: AVX2 is present; cells c..c+8 of `row` and their neighbours lie
                // inside the bordered buffers (asserted in the function).
                unsafe { avx2::median8(&scratch.shifts, &scratch.valid, pc, row, c, &mut out[c..c + 8]) };
                col = c + 8;
            }
        }
        let _ = cpu; // only read on x86-64
        for (c, shift) in out.iter_mut().enumerate().skip(col) {
            if scratch.valid[(row + 1) * pc + c + 1] != 0.0 {
                *shift = median_at(&scratch.shifts, &scratch.valid, pc, row, c);
            }
        }
    }
}

/// The scalar specification: the median of the valid values around bordered cell `(row+1, col+1)`.
fn median_at(shifts: &[f32], valid: &[f32], pc: usize, row: usize, col: usize) -> f32 {
    let mut values = [0f32; 9];
    let mut k = 0;
    for r in row..row + 3 {
        for c in col..col + 3 {
            let j = r * pc + c;
            if valid[j] != 0.0 {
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
    values[k / 2]
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// Unrolled compare-exchanges on an array of vectors (literal indices keep it in registers).
    macro_rules! compare_exchange {
        ($v:ident; $(($i:literal, $j:literal)),*) => {
            $(
                let lo = _mm256_min_ps($v[$i], $v[$j]);
                $v[$j] = _mm256_max_ps($v[$i], $v[$j]);
                $v[$i] = lo;
            )*
        };
    }

    /// Median of eight adjacent cells `col..col+8` of `row`, written into `out` where valid.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn median8(shifts: &[f32], valid: &[f32], pc: usize, row: usize, col: usize, out: &mut [f32]) {
        assert!(out.len() == 8 && (row + 2) * pc + col + 2 + 8 <= shifts.len() && shifts.len() == valid.len());
        let mut v = [_mm256_setzero_ps(); 9];
        let mut count = _mm256_setzero_ps();
        // SAFETY: the centre row and column are inside the bordered buffer (asserted above).
        let v_centre = unsafe { _mm256_loadu_ps(valid.as_ptr().add((row + 1) * pc + col + 1)) };
        for dy in 0..3 {
            for dx in 0..3 {
                let j = (row + dy) * pc + col + dx;
                // SAFETY: j + 8 <= (row + 2) * pc + col + 2 + 8 <= len (asserted above).
                unsafe {
                    v[dy * 3 + dx] = _mm256_loadu_ps(shifts.as_ptr().add(j));
                    count = _mm256_add_ps(count, _mm256_loadu_ps(valid.as_ptr().add(j)));
                }
            }
        }
        let all_valid = _mm256_movemask_ps(_mm256_cmp_ps(count, _mm256_set1_ps(9.0), _CMP_EQ_OQ)) == 0xFF;
        let med = if all_valid {
            // Every lane has nine values: the median network (19 comparators) leaves the
            // median, element 4 of the sorted nine, in v[4].
            median9!(compare_exchange!(v;));
            v[4]
        } else {
            // SAFETY: AVX2 is present (this function's contract).
            unsafe { select_sorted(&mut v, count) }
        };
        // Invalid centres keep their shift.
        let centre = _mm256_cmp_ps(v_centre, _mm256_setzero_ps(), _CMP_NEQ_OQ);
        // SAFETY: `out` holds 8 floats (asserted).
        unsafe {
            let orig = _mm256_loadu_ps(out.as_ptr());
            _mm256_storeu_ps(out.as_mut_ptr(), _mm256_blendv_ps(orig, med, centre));
        }
    }

    /// Sorts the nine vectors (invalid values are +∞) and takes element `k / 2` lane by lane.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn select_sorted(v: &mut [__m256; 9], count: __m256) -> __m256 {
        network9!(compare_exchange!(v;));
        // Element k / 2 of the sorted values, k the number of valid ones (invalid are +∞, last).
        let half = _mm256_floor_ps(_mm256_mul_ps(count, _mm256_set1_ps(0.5)));
        let mut med = v[0];
        for (i, vi) in v.iter().enumerate().skip(1) {
            med = _mm256_blendv_ps(med, *vi, _mm256_cmp_ps(half, _mm256_set1_ps(i as f32), _CMP_EQ_OQ));
        }
        med
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(values: &[(f32, bool)], cols: usize, rows: usize, cpu: CpuLevel) -> Vec<f32> {
        let mut shifts: Vec<f32> = values.iter().map(|v| v.0).collect();
        let statuses: Vec<CellStatus> = values
            .iter()
            .map(|v| if v.1 { CellStatus::Valid } else { CellStatus::LowTexture })
            .collect();
        median3x3(&mut shifts, &statuses, cols, rows, &mut MedianScratch::default(), cpu);
        shifts
    }

    fn levels() -> Vec<CpuLevel> {
        CpuLevel::all_supported()
    }

    #[test]
    fn network_sorts_every_zero_one_input() {
        // The 0-1 principle: a comparator network sorts everything iff it sorts all 0/1 inputs.
        for bits in 0u32..512 {
            let mut v: Vec<u32> = (0..9).map(|i| (bits >> i) & 1).collect();
            for &(i, j) in &NETWORK9 {
                if v[i] > v[j] {
                    v.swap(i, j);
                }
            }
            assert!(v.windows(2).all(|w| w[0] <= w[1]), "{bits:09b}");
        }
    }

    #[test]
    fn median_network_finds_the_median_of_every_zero_one_input() {
        for bits in 0u32..512 {
            let mut v: Vec<u32> = (0..9).map(|i| (bits >> i) & 1).collect();
            let mut sorted = v.clone();
            sorted.sort();
            for &(i, j) in &MEDIAN9 {
                if v[i] > v[j] {
                    v.swap(i, j);
                }
            }
            assert_eq!(v[4], sorted[4], "{bits:09b}");
        }
    }

    #[test]
    fn removes_a_lone_outlier() {
        for cpu in levels() {
            let mut values = [(5.0, true); 9];
            values[4].0 = 40.0;
            assert!(run(&values, 3, 3, cpu).iter().all(|&s| s == 5.0));
        }
    }

    #[test]
    fn ignores_invalid_cells_and_takes_the_upper_median() {
        for cpu in levels() {
            // 2×2 grid: every cell sees all four; one is invalid, so valid cells see {1, 2, 3}
            // → 2; with the invalid one valid it would see 4 values and take the upper median.
            assert_eq!(
                run(&[(1.0, true), (2.0, true), (3.0, true), (100.0, false)], 2, 2, cpu),
                [2.0, 2.0, 2.0, 100.0]
            );
            assert_eq!(
                run(&[(1.0, true), (2.0, true), (3.0, true), (4.0, true)], 2, 2, cpu),
                [3.0; 4]
            );
        }
    }

    #[test]
    fn borders_use_the_neighbours_they_have() {
        for cpu in levels() {
            // 1×3 row: ends see two values (upper median = the larger), the middle sees three.
            assert_eq!(
                run(&[(1.0, true), (7.0, true), (3.0, true)], 3, 1, cpu),
                [7.0, 3.0, 7.0]
            );
        }
    }

    #[test]
    fn simd_equals_scalar_on_random_grids() {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for (cols, rows) in [(8, 1), (9, 3), (10, 3), (17, 5), (47, 157), (3, 40), (16, 16), (11, 2)] {
            let values: Vec<(f32, bool)> = (0..cols * rows)
                .map(|_| {
                    let r = next();
                    ((r % 64) as f32 + ((r >> 8) % 4) as f32 * 0.25, (r >> 20) % 5 != 0)
                })
                .collect();
            // With some cells invalid, and with all valid (the SIMD all-valid path).
            let all_valid: Vec<(f32, bool)> = values.iter().map(|&(s, _)| (s, true)).collect();
            for values in [values, all_valid] {
                let scalar = run(&values, cols, rows, CpuLevel::Scalar);
                for cpu in levels() {
                    assert_eq!(scalar, run(&values, cols, rows, cpu), "{cpu:?} {cols}x{rows}");
                }
            }
        }
    }
}
