//! The 3×3 median over valid cells (paper §3.5).
//!
//! Each valid cell takes the median of the valid shifts among itself and its (up to eight)
//! neighbours: the values are sorted and element `k / 2` of the `k` values is taken, the upper
//! median when `k` is even. Invalid cells stay invalid and keep their shift: the median
//! removes outliers, it does not invent measurements. Costs and statuses are untouched.
//!
//! The SIMD versions give the same value as the scalar specification (`median_at`), bit for
//! bit, for shifts that are numbers (not NaN) and not `-0.0` (a comparison network does not
//! keep the order of `-0.0` and `0.0`, which compare equal); the matchers' shifts are such.
//!
//! **General path.** The grid is first copied into a buffer with a one-cell border of invalid
//! cells, so borders need no special case. The SIMD versions (AVX2: eight cells, NEON: four)
//! sort nine neighbour vectors with a sorting network, invalid values replaced by +∞, and pick
//! element `k / 2` lane by lane (the median network alone where all nine lanes are valid).
//!
//! **All-valid path** (every cell valid, as in the paper profile; AVX2, at least 8 columns and
//! 2 rows). Every cell then takes the median of nine values: the `k` cells of its 3×3
//! neighbourhood that lie in the grid and `9 - k` border values, of which `4 - k / 2` are −∞ and the others +∞, so that element 4 of
//! the nine sorted is element `k / 2` of the `k` (`padding` places them). The median of nine
//! is computed by sorted triples: each bordered row is cut into the horizontal triples around
//! each cell, each triple sorted once (3 compare-exchanges) and kept for the three output rows
//! that use it; the median of the 3×3 cells is then the median of (the largest of the three
//! triples' minima, the median of their medians, the smallest of their maxima), exact for any
//! nine values (Paeth's median network is the same computation). Two output rows are done at
//! once: they share two of their three triple rows, so some minima and maxima too.

use crate::shiftmap::{CellStatus, ShiftMap};
use crate::simd::CpuLevel;

/// Reusable buffers of the median.
#[derive(Debug, Default, Clone)]
pub(crate) struct MedianScratch {
    /// Shifts with a border, invalid cells as +∞.
    shifts: Vec<f32>,
    /// 1.0 for a valid cell, 0.0 for an invalid or border one.
    valid: Vec<f32>,
    /// All-valid path: the border row's values along the grid.
    #[cfg(target_arch = "x86_64")]
    border: Vec<f32>,
    /// All-valid path: the sorted triples of three bordered rows (minima, medians, maxima).
    #[cfg(target_arch = "x86_64")]
    triples: Vec<f32>,
}

#[cfg(any(test, target_arch = "x86_64"))]
/// True when every cell is valid (no early exit: the loop vectorises).
fn all_valid(statuses: &[CellStatus]) -> bool {
    !statuses.iter().fold(false, |any, &s| any | (s != CellStatus::Valid))
}

#[cfg(any(test, target_arch = "x86_64"))]
/// The border value of the all-valid path at bordered index `j` (`0..n + 2`) along a side of
/// `n` cells: −∞ every third index, +∞ elsewhere and at both corners (`j = 0` and `n + 1`).
///
/// Then every three consecutive border values of a side hold exactly one −∞, and a cell of a
/// grid of at least 2×2 cells sees, with `k` cells of the grid in its 3×3 neighbourhood:
/// * `k = 9` (inner cell): no border value;
/// * `k = 6` (along a side): three consecutive border values of that side, one −∞;
/// * `k = 4` (a corner): the corner (+∞), the two values next to it on each side (one −∞
///   on each side, as the three values from the corner hold one and the corner is +∞).
///
/// That is `4 - k / 2` values −∞ in each case (checked for every cell of small grids in the
/// tests), so element 4 of the nine sorted values is element `k / 2` of the `k`.
fn padding(j: usize, n: usize) -> f32 {
    // −∞ at j ≡ phase (mod 3), with phase ≠ 0 (the corner j = 0) and phase ≢ n + 1.
    let phase = if n.is_multiple_of(3) { 2 } else { 1 };
    if j % 3 == phase {
        f32::NEG_INFINITY
    } else {
        f32::INFINITY
    }
}

#[cfg(any(test, target_arch = "x86_64", target_arch = "aarch64"))]
/// Calls `$m!` with the 25 comparators of a sorting network for nine values (each pair puts
/// the smaller value first): one list serves the table below and the unrolled SIMD code.
macro_rules! network9 {
    ($m:ident!($($args:tt)*)) => {
        $m!($($args)* (0, 3), (1, 7), (2, 5), (4, 8), (0, 7), (2, 4), (3, 8), (5, 6), (0, 2), (1, 3), (4, 5), (7, 8), (1, 4), (3, 6), (5, 7), (0, 1), (2, 4), (3, 5), (6, 8), (2, 3), (4, 5), (6, 7), (1, 2), (3, 4), (5, 6))
    };
}

#[cfg(any(test, target_arch = "x86_64", target_arch = "aarch64"))]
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

/// Applies the median in place to a matcher's map: its shifts over its grid, its statuses.
pub(crate) fn median_map(map: &mut ShiftMap, scratch: &mut MedianScratch, cpu: CpuLevel) {
    let grid = *map.geometry();
    let (shifts, statuses) = map.shifts_mut_with_statuses();
    median3x3(shifts, statuses, grid.cols, grid.rows, scratch, cpu);
}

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
    let cpu = cpu.clamp_to_supported();
    #[cfg(target_arch = "x86_64")]
    if cpu.has_avx2() && cols >= 8 && rows >= 2 && all_valid(statuses) {
        // SAFETY: AVX2 is present; the grid has at least 8 columns and 2 rows, and `shifts`
        // one value per cell (asserted above).
        unsafe { avx2::median_all_valid(shifts, cols, rows, &mut scratch.border, &mut scratch.triples) };
        return;
    }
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
        if cpu.has_avx2() {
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
        #[cfg(target_arch = "aarch64")]
        if cpu == CpuLevel::Neon {
            while col < cols && cols >= 4 {
                // As on x86-64: the last vector overlaps the one before.
                let c = col.min(cols - 4);
                // SAFETY: NEON is present; cells c..c+4 of `row` and their neighbours lie
                // inside the bordered buffers (asserted in the function).
                unsafe { neon::median4(&scratch.shifts, &scratch.valid, pc, row, c, &mut out[c..c + 4]) };
                col = c + 4;
            }
        }
        let _ = cpu; // only read on x86-64 and aarch64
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

    /// The all-valid path (see the module docs): the median of every cell of a grid whose cells
    /// are all valid, in place. `border` and `triples` are scratch.
    ///
    /// Output row `y` takes the sorted triples of bordered rows `y`, `y + 1` and `y + 2`; rows
    /// are done two at a time (they share two of their three triple rows). The triples of grid
    /// rows are kept in six slots (bordered row `r` in slot `r % 6`): rows `y + 4` and `y + 5`
    /// are sorted after output rows `y` and `y + 1` are written (their stores are not read back
    /// at once), from grid rows that no output row has overwritten yet. The two border rows
    /// are the same: their triples are sorted once, into a seventh slot.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn median_all_valid(
        shifts: &mut [f32],
        cols: usize,
        rows: usize,
        border: &mut Vec<f32>,
        triples: &mut Vec<f32>,
    ) {
        assert!(cols >= 8 && rows >= 2 && shifts.len() == cols * rows);
        let slot = 3 * cols;
        triples.resize(7 * slot, 0.0);
        border.clear();
        border.extend((1..=cols).map(|j| super::padding(j, cols)));
        let (ring, edge) = triples.split_at_mut(6 * slot);
        let (left, right) = (super::padding(0, cols), super::padding(cols + 1, cols));
        // SAFETY: AVX2 is present (this function's contract).
        unsafe { sort_triples(border, left, right, edge) };
        // Sorts bordered rows `next..=upto` that are grid rows (grid row r - 1 into slot r % 6).
        let mut next = 1;
        let mut sort_until = |upto: usize, shifts: &[f32], ring: &mut [f32]| {
            while next <= upto.min(rows) {
                let (r, pad) = (next, super::padding(next, rows));
                let k = r % 6;
                let (src, out) = (&shifts[(r - 1) * cols..r * cols], &mut ring[k * slot..(k + 1) * slot]);
                // SAFETY: AVX2 is present (this function's contract).
                unsafe { sort_triples(src, pad, pad, out) };
                next += 1;
            }
        };
        sort_until(3, shifts, ring);
        for y in (0..rows).step_by(2) {
            let part = |r: usize| {
                if r == 0 || r == rows + 1 {
                    &*edge
                } else {
                    &ring[(r % 6) * slot..(r % 6 + 1) * slot]
                }
            };
            if y + 1 < rows {
                let (out0, out1) = shifts[y * cols..(y + 2) * cols].split_at_mut(cols);
                // SAFETY: AVX2 is present (this function's contract).
                unsafe { median_rows(part(y), part(y + 1), part(y + 2), part(y + 3), out0, out1) };
            } else {
                // SAFETY: AVX2 is present (this function's contract).
                unsafe { median_row(part(y), part(y + 1), part(y + 2), &mut shifts[y * cols..(y + 1) * cols]) };
            }
            sort_until(y + 5, shifts, ring);
        }
    }

    /// Vectors of eight at `0, 8, …` and a last one ending at `n` (overlapping the one before
    /// rather than leaving a scalar tail), for `n >= 8`.
    fn starts(n: usize) -> impl Iterator<Item = usize> {
        (0..n.div_ceil(8)).map(move |i| (i * 8).min(n - 8))
    }

    /// The sorted triples around each cell of a row `src` bordered by `left` and `right`:
    /// `(src[c - 1], src[c], src[c + 1])` for `c` in `0..cols`, `left` and `right` standing for
    /// `src[-1]` and `src[cols]`. Into `out`: minima, then medians, then maxima, `cols` each.
    #[target_feature(enable = "avx2")]
    unsafe fn sort_triples(src: &[f32], left: f32, right: f32, out: &mut [f32]) {
        let cols = src.len();
        assert!(cols >= 8 && out.len() == 3 * cols);
        let p = src.as_ptr();
        for c in starts(cols) {
            // SAFETY: c + 8 <= cols: the loads read src[c - 1..c + 9] only where c >= 1 and
            // c + 9 <= cols respectively, the stores end at 2 * cols + c + 8 <= out.len().
            unsafe {
                let b = _mm256_loadu_ps(p.add(c));
                let a = if c == 0 {
                    let shifted = _mm256_permutevar8x32_ps(b, _mm256_setr_epi32(0, 0, 1, 2, 3, 4, 5, 6));
                    _mm256_blend_ps::<0x01>(shifted, _mm256_set1_ps(left))
                } else {
                    _mm256_loadu_ps(p.add(c - 1))
                };
                let d = if c + 8 == cols {
                    let shifted = _mm256_permutevar8x32_ps(b, _mm256_setr_epi32(1, 2, 3, 4, 5, 6, 7, 7));
                    _mm256_blend_ps::<0x80>(shifted, _mm256_set1_ps(right))
                } else {
                    _mm256_loadu_ps(p.add(c + 1))
                };
                let (lo, hi) = (_mm256_min_ps(a, b), _mm256_max_ps(a, b));
                let (mid, hi) = (_mm256_min_ps(hi, d), _mm256_max_ps(hi, d));
                let (lo, mid) = (_mm256_min_ps(lo, mid), _mm256_max_ps(lo, mid));
                let q = out.as_mut_ptr().add(c);
                _mm256_storeu_ps(q, lo);
                _mm256_storeu_ps(q.add(cols), mid);
                _mm256_storeu_ps(q.add(2 * cols), hi);
            }
        }
    }

    /// Median of three vectors, lane by lane.
    #[target_feature(enable = "avx2")]
    fn med3(a: __m256, b: __m256, c: __m256) -> __m256 {
        _mm256_max_ps(_mm256_min_ps(a, b), _mm256_min_ps(_mm256_max_ps(a, b), c))
    }

    /// One output row from the sorted triples of the three bordered rows around it.
    #[target_feature(enable = "avx2")]
    unsafe fn median_row(t0: &[f32], t1: &[f32], t2: &[f32], out: &mut [f32]) {
        let cols = out.len();
        assert!(cols >= 8 && t0.len() == 3 * cols && t1.len() == 3 * cols && t2.len() == 3 * cols);
        for c in starts(cols) {
            // SAFETY: c + 8 <= cols: the loads end at 2 * cols + c + 8 <= 3 * cols, the store at
            // c + 8 <= out.len().
            unsafe {
                let ld = |t: &[f32], part: usize| _mm256_loadu_ps(t.as_ptr().add(part * cols + c));
                let lo = _mm256_max_ps(_mm256_max_ps(ld(t0, 0), ld(t1, 0)), ld(t2, 0));
                let mid = med3(ld(t0, 1), ld(t1, 1), ld(t2, 1));
                let hi = _mm256_min_ps(_mm256_min_ps(ld(t0, 2), ld(t1, 2)), ld(t2, 2));
                _mm256_storeu_ps(out.as_mut_ptr().add(c), med3(lo, mid, hi));
            }
        }
    }

    /// Output rows `y` and `y + 1` from the sorted triples of bordered rows `y..y + 4`: the
    /// pairs of rows `y + 1` and `y + 2` are shared (10 minima or maxima per vector, not 12).
    #[target_feature(enable = "avx2")]
    unsafe fn median_rows(t0: &[f32], t1: &[f32], t2: &[f32], t3: &[f32], out0: &mut [f32], out1: &mut [f32]) {
        let cols = out0.len();
        assert!(cols >= 8 && out1.len() == cols);
        assert!(t0.len() == 3 * cols && t1.len() == 3 * cols && t2.len() == 3 * cols && t3.len() == 3 * cols);
        for c in starts(cols) {
            // SAFETY: c + 8 <= cols: the loads end at 2 * cols + c + 8 <= 3 * cols, the stores at
            // c + 8 <= cols.
            unsafe {
                let ld = |t: &[f32], part: usize| _mm256_loadu_ps(t.as_ptr().add(part * cols + c));
                let lo12 = _mm256_max_ps(ld(t1, 0), ld(t2, 0));
                let (mid1, mid2) = (ld(t1, 1), ld(t2, 1));
                let (mid_lo, mid_hi) = (_mm256_min_ps(mid1, mid2), _mm256_max_ps(mid1, mid2));
                let hi12 = _mm256_min_ps(ld(t1, 2), ld(t2, 2));
                // The median of (m, mid1, mid2) with mid_lo <= mid_hi: clamp m to them.
                let mid = |m| _mm256_max_ps(mid_lo, _mm256_min_ps(mid_hi, m));
                let out = |t: &[f32]| {
                    let lo = _mm256_max_ps(lo12, ld(t, 0));
                    let hi = _mm256_min_ps(hi12, ld(t, 2));
                    med3(lo, mid(ld(t, 1)), hi)
                };
                _mm256_storeu_ps(out0.as_mut_ptr().add(c), out(t0));
                _mm256_storeu_ps(out1.as_mut_ptr().add(c), out(t3));
            }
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

#[cfg(target_arch = "aarch64")]
mod neon {
    use std::arch::aarch64::*;

    /// Unrolled compare-exchanges on an array of vectors (literal indices keep it in registers).
    macro_rules! compare_exchange {
        ($v:ident; $(($i:literal, $j:literal)),*) => {
            $(
                let lo = vminq_f32($v[$i], $v[$j]);
                $v[$j] = vmaxq_f32($v[$i], $v[$j]);
                $v[$i] = lo;
            )*
        };
    }

    /// Median of four adjacent cells `col..col+4` of `row`, written into `out` where valid: the
    /// AVX2 `median8` on four lanes.
    #[target_feature(enable = "neon")]
    pub(super) unsafe fn median4(shifts: &[f32], valid: &[f32], pc: usize, row: usize, col: usize, out: &mut [f32]) {
        assert!(out.len() == 4 && (row + 2) * pc + col + 2 + 4 <= shifts.len() && shifts.len() == valid.len());
        let mut v = [vdupq_n_f32(0.0); 9];
        let mut count = vdupq_n_f32(0.0);
        // SAFETY: the centre row and column are inside the bordered buffer (asserted above).
        let v_centre = unsafe { vld1q_f32(valid.as_ptr().add((row + 1) * pc + col + 1)) };
        for dy in 0..3 {
            for dx in 0..3 {
                let j = (row + dy) * pc + col + dx;
                // SAFETY: j + 4 <= (row + 2) * pc + col + 2 + 4 <= len (asserted above).
                unsafe {
                    v[dy * 3 + dx] = vld1q_f32(shifts.as_ptr().add(j));
                    count = vaddq_f32(count, vld1q_f32(valid.as_ptr().add(j)));
                }
            }
        }
        let med = if vminvq_f32(count) == 9.0 {
            // Every lane has nine values: the median network leaves the median in v[4].
            median9!(compare_exchange!(v;));
            v[4]
        } else {
            network9!(compare_exchange!(v;));
            // Element k / 2 of the sorted values, k the number of valid ones (invalid are +∞,
            // last).
            let half = vrndmq_f32(vmulq_f32(count, vdupq_n_f32(0.5)));
            let mut med = v[0];
            for (i, vi) in v.iter().enumerate().skip(1) {
                med = vbslq_f32(vceqq_f32(half, vdupq_n_f32(i as f32)), *vi, med);
            }
            med
        };
        // Invalid centres keep their shift.
        let centre = vmvnq_u32(vceqq_f32(v_centre, vdupq_n_f32(0.0)));
        // SAFETY: `out` holds 4 floats (asserted).
        unsafe {
            let orig = vld1q_f32(out.as_ptr());
            vst1q_f32(out.as_mut_ptr(), vbslq_f32(centre, med, orig));
        }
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
        let mut next = crate::test_rng(0x9E37_79B9_7F4A_7C15);
        for (cols, rows) in [(8, 1), (9, 3), (10, 3), (17, 5), (47, 157), (3, 40), (16, 16), (11, 2)] {
            let values: Vec<(f32, bool)> = (0..cols * rows)
                .map(|_| {
                    let r = next();
                    (
                        (r % 64) as f32 + ((r >> 8) % 4) as f32 * 0.25,
                        !(r >> 20).is_multiple_of(5),
                    )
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

    #[test]
    fn all_valid_sees_every_cell() {
        assert!(all_valid(&[]));
        assert!(all_valid(&[CellStatus::Valid; 100]));
        for i in [0, 1, 31, 32, 33, 64, 99] {
            for bad in [CellStatus::LowTexture, CellStatus::Ambiguous] {
                let mut statuses = [CellStatus::Valid; 100];
                statuses[i] = bad;
                assert!(!all_valid(&statuses), "{i} {bad:?}");
            }
        }
    }

    #[test]
    fn padding_gives_each_cell_four_minus_half_k_minus_infinities() {
        // Every cell of the bordered grid of the all-valid path sees, besides its k grid cells,
        // 4 - k / 2 values −∞ and the rest +∞: element 4 of the nine is element k / 2 of the k.
        for cols in 2..=14 {
            for rows in 2..=14 {
                let pc = cols + 2;
                // The bordered grid as the all-valid path sees it: border rows padding(j, cols),
                // border columns padding(r, rows).
                let mut grid = vec![0.0f32; pc * (rows + 2)];
                for r in 0..rows + 2 {
                    for j in 0..pc {
                        grid[r * pc + j] = if r == 0 || r == rows + 1 {
                            padding(j, cols)
                        } else if j == 0 || j == cols + 1 {
                            padding(r, rows)
                        } else {
                            0.0 // a grid cell
                        };
                    }
                }
                // The corners are +∞ for the rows' pattern and for the columns' one alike.
                for (j, n) in [(0, cols), (cols + 1, cols), (0, rows), (rows + 1, rows)] {
                    assert_eq!(padding(j, n), f32::INFINITY, "{cols}x{rows}");
                }
                for y in 0..rows {
                    for x in 0..cols {
                        let k = (x.min(1) + 1 + (cols - 1 - x).min(1)) * (y.min(1) + 1 + (rows - 1 - y).min(1));
                        let window = (y..y + 3).flat_map(|r| grid[r * pc + x..r * pc + x + 3].to_vec());
                        let (mut minus, mut plus, mut inside) = (0, 0, 0);
                        for v in window {
                            match v {
                                f32::NEG_INFINITY => minus += 1,
                                f32::INFINITY => plus += 1,
                                _ => inside += 1,
                            }
                        }
                        assert_eq!(
                            (inside, minus, plus),
                            (k, 4 - k / 2, 5 - k.div_ceil(2)),
                            "{cols}x{rows} ({x}, {y})"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn median_of_the_triples_is_the_median_of_nine() {
        // The all-valid path's formula, by the 0-1 principle (min and max commute with every
        // monotone map, so a formula of them right on all 0/1 inputs is right on all inputs).
        for bits in 0u32..512 {
            let v: Vec<u32> = (0..9).map(|i| (bits >> i) & 1).collect();
            let triples: Vec<[u32; 3]> = v
                .chunks(3)
                .map(|t| {
                    let mut t = [t[0], t[1], t[2]];
                    t.sort();
                    t
                })
                .collect();
            let med3 = |a: u32, b: u32, c: u32| a.min(b).max(a.max(b).min(c));
            let lo = triples.iter().map(|t| t[0]).max().unwrap();
            let mid = med3(triples[0][1], triples[1][1], triples[2][1]);
            let hi = triples.iter().map(|t| t[2]).min().unwrap();
            let mut sorted = v.clone();
            sorted.sort();
            assert_eq!(med3(lo, mid, hi), sorted[4], "{bits:09b}");
        }
    }

    /// All-valid grids of every kind of number (ties, ±∞, extremes, subnormals; not NaN nor −0).
    fn all_valid_grid(cols: usize, rows: usize, next: &mut impl FnMut() -> u64) -> Vec<(f32, bool)> {
        const SPECIAL: [f32; 6] = [f32::INFINITY, f32::NEG_INFINITY, f32::MAX, -f32::MAX, 1e-45, -3.5];
        (0..cols * rows)
            .map(|_| {
                let r = next();
                let v = match r % 16 {
                    0 => SPECIAL[(r >> 8) as usize % SPECIAL.len()],
                    1..=4 => ((r >> 8) % 4) as f32,
                    _ => {
                        // Any finite value but −0 (the median does not order ±0, see the docs).
                        let magnitude = (r >> 12) as u32 % 0x7F80_0000;
                        let sign = if magnitude != 0 && (r >> 50) & 1 == 1 {
                            0x8000_0000
                        } else {
                            0
                        };
                        f32::from_bits(magnitude | sign)
                    }
                };
                (v, true)
            })
            .collect()
    }

    #[test]
    fn all_valid_grids_equal_the_scalar_median() {
        // The all-valid path (8 columns and 2 rows or more), and the grids too small for it.
        let mut next = crate::test_rng(0x2545_F491_4F6C_DD1D);
        let sizes = [
            (8, 2),
            (9, 2),
            (8, 3),
            (10, 4),
            (15, 3),
            (16, 2),
            (17, 5),
            (23, 7),
            (24, 9),
            (47, 157),
        ];
        let small = [(1, 1), (2, 3), (3, 2), (1, 5), (5, 1), (7, 7), (2, 2), (12, 1), (1, 12)];
        for (cols, rows) in sizes.into_iter().chain(small) {
            for _ in 0..4 {
                let values = all_valid_grid(cols, rows, &mut next);
                let scalar = run(&values, cols, rows, CpuLevel::Scalar);
                for cpu in levels() {
                    assert_eq!(scalar, run(&values, cols, rows, cpu), "{cpu:?} {cols}x{rows}");
                }
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn all_valid_path_called_directly_equals_the_scalar_median() {
        // The path itself, not only through `median3x3` (which could take another path).
        if !CpuLevel::Avx2.is_supported() {
            return;
        }
        let mut next = crate::test_rng(0xD1B5_4A32_D192_ED03);
        let mut scratch = MedianScratch::default();
        for (cols, rows) in [(8, 2), (9, 2), (8, 3), (11, 6), (16, 4), (31, 3), (47, 157)] {
            for _ in 0..4 {
                let values = all_valid_grid(cols, rows, &mut next);
                let scalar = run(&values, cols, rows, CpuLevel::Scalar);
                let mut shifts: Vec<f32> = values.iter().map(|v| v.0).collect();
                // SAFETY: AVX2 is present (checked above); at least 8 columns and 2 rows.
                unsafe { avx2::median_all_valid(&mut shifts, cols, rows, &mut scratch.border, &mut scratch.triples) };
                assert_eq!(scalar, shifts, "{cols}x{rows}");
            }
        }
    }
}
