//! The cost kernels: scalar specification and SIMD versions chosen at run time.
//!
//! Every SIMD function here has a scalar twin that defines its result; the equivalence tests in
//! `tests/simd_equivalence.rs` compare whole shift maps from both, bit for bit.

use crate::select::{Cost, Selector};
use crate::shiftmap::Cell;
use crate::simd::CpuLevel;

/// Index into frame B's strip of sample `i` of frame A at candidate 0 (see `projection.rs`).
#[inline(always)]
fn b_index(i: usize, band: usize, reversed: bool) -> usize {
    if reversed { band - 1 - i } else { i }
}

/// Scalar projection costs: `costs[w * n + k] = Σ_i |a[p + i] − b[b_index(p + i) + k]|`, the
/// obvious triple loop over windows, shifts and samples.
#[allow(clippy::too_many_arguments)]
pub(crate) fn projection_costs_scalar(
    a: &[u16],
    b: &[u16],
    reversed: bool,
    n: usize,
    window: usize,
    window_stride: usize,
    windows: usize,
    costs: &mut [u32],
) {
    let band = a.len();
    for w in 0..windows {
        let p = w * window_stride;
        for k in 0..n {
            let mut sum = 0u32;
            for i in p..p + window {
                sum += a[i].abs_diff(b[b_index(i, band, reversed) + k]) as u32;
            }
            costs[w * n + k] = sum;
        }
    }
}

/// Projection costs in 16-bit lanes, `lanes = n` rounded up to 16; padded lanes hold `u16::MAX`.
///
/// # Panics
/// If the buffers are shorter than the layout needs (a bug in the caller, never input).
#[allow(clippy::too_many_arguments)]
pub(crate) fn projection_costs_u16(
    cpu: CpuLevel,
    a: &[u16],
    b: &[u16],
    reversed: bool,
    n: usize,
    window: usize,
    window_stride: usize,
    windows: usize,
    partial: &mut [u16],
    costs: &mut [u16],
) {
    let lanes = crate::projection::padded_lanes(n);
    let band = a.len();
    assert!(b.len() >= band + lanes - 1 && costs.len() >= windows * lanes);
    assert!((windows - 1) * window_stride + window <= band);
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 => {
            let bw = gcd(window, window_stride);
            assert!(partial.len() >= ((windows - 1) * window_stride + window) / bw * 16);
            // SAFETY: AVX2 is present (`cpu` is clamped to what the CPU supports) and the
            // asserts above bound every load and store the kernel makes.
            unsafe { avx2::projection_costs(a, b, reversed, n, window, window_stride, windows, partial, costs) }
        }
        _ => {
            for w in 0..windows {
                let p = w * window_stride;
                for k in 0..lanes {
                    costs[w * lanes + k] = if k < n {
                        (p..p + window).map(|i| a[i].abs_diff(b[b_index(i, band, reversed) + k])).sum()
                    } else {
                        u16::MAX
                    };
                }
            }
        }
    }
}

/// Scalar tile costs: `out[tc * lanes + k] = Σ_rows Σ_cols |A − B shifted by candidate k|` over
/// tile `tc` of the `t` prepared rows; padded lanes are left at zero.
#[allow(clippy::too_many_arguments)]
fn tile_costs_scalar(
    a_rows: &[u8],
    b_rows: &[u8],
    t: usize,
    a_len: usize,
    b_stride: usize,
    band: usize,
    reversed: bool,
    n: usize,
    out: &mut [u16],
) {
    let tiles_x = a_len / t;
    let lanes = out.len() / tiles_x;
    for tc in 0..tiles_x {
        for k in 0..lanes {
            let mut sum = 0u16;
            if k < n {
                for r in 0..t {
                    let a = &a_rows[r * a_len..(r + 1) * a_len];
                    let b = &b_rows[r * b_stride..(r + 1) * b_stride];
                    for i in tc * t..(tc + 1) * t {
                        sum += a[i].abs_diff(b[b_index(i, band, reversed) + k]) as u16;
                    }
                }
            }
            out[tc * lanes + k] = sum;
        }
    }
}

/// Tile costs of one row of tiles into `out` (`tiles_x × lanes`, lanes a multiple of 32).
///
/// # Panics
/// If the buffers are shorter than the layout needs (a bug in the caller, never input).
#[allow(clippy::too_many_arguments)]
pub(crate) fn tile_costs(
    cpu: CpuLevel,
    a_rows: &[u8],
    b_rows: &[u8],
    t: usize,
    a_len: usize,
    b_stride: usize,
    band: usize,
    reversed: bool,
    n: usize,
    out: &mut [u16],
) {
    let tiles_x = a_len / t;
    let lanes = out.len() / tiles_x;
    assert!(t <= 16 && a_len % t == 0 && a_len <= band && lanes % 32 == 0 && lanes >= n);
    assert!(a_rows.len() >= t * a_len && b_rows.len() >= t * b_stride && b_stride >= band + lanes - 1);
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 => {
            // SAFETY: AVX2 is present (`cpu` is clamped to what the CPU supports); the asserts
            // bound every load (b_index(i) + lanes - 1 < b_stride) and store.
            unsafe { avx2::tile_costs(a_rows, b_rows, t, a_len, b_stride, band, reversed, out) }
        }
        _ => tile_costs_scalar(a_rows, b_rows, t, a_len, b_stride, band, reversed, n, out),
    }
}

/// Sums each block's tiles into 32-bit costs; padded lanes become `u32::MAX`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn block_costs_generic(
    tiles: &[u16],
    tiles_x: usize,
    lanes: usize,
    n: usize,
    tr0: usize,
    step: usize,
    per_block: usize,
    cols: usize,
    costs: &mut [u32],
) {
    for col in 0..cols {
        let acc = &mut costs[col * lanes..(col + 1) * lanes];
        acc.fill(0);
        for dy in 0..per_block {
            for dx in 0..per_block {
                let tile = ((tr0 + dy) * tiles_x + col * step + dx) * lanes;
                for (c, &v) in acc.iter_mut().zip(&tiles[tile..tile + lanes]) {
                    *c += v as u32;
                }
            }
        }
        acc[n..].fill(u32::MAX);
    }
}

/// Block costs of one row of blocks from the tile costs (`costs` is `cols × lanes`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn block_costs(
    cpu: CpuLevel,
    tiles: &[u16],
    tiles_x: usize,
    lanes: usize,
    n: usize,
    tr0: usize,
    step: usize,
    per_block: usize,
    cols: usize,
    costs: &mut [u32],
) {
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 => {
            // SAFETY: AVX2 is present; the function only compiles safe code for it.
            unsafe { avx2::block_costs(tiles, tiles_x, lanes, n, tr0, step, per_block, cols, costs) }
        }
        _ => block_costs_generic(tiles, tiles_x, lanes, n, tr0, step, per_block, cols, costs),
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// Turns one cell's padded 16-bit costs into a [`Cell`]; `costs` is restored before returning.
pub(crate) fn select_u16(cpu: CpuLevel, sel: &Selector, costs: &mut [u16], texture_sum: u32) -> Cell {
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 => {
            assert!(costs.len() % 16 == 0 && costs.len() >= sel.n);
            // SAFETY: AVX2 is present; `costs` holds whole 16-lane groups (asserted).
            unsafe { avx2::select_u16(sel, costs, texture_sum) }
        }
        _ => sel.select_scalar(costs, texture_sum),
    }
}

/// Turns one cell's padded 32-bit costs into a [`Cell`]; `costs` is restored before returning.
pub(crate) fn select_u32(cpu: CpuLevel, sel: &Selector, costs: &mut [u32], texture_sum: u32) -> Cell {
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 => {
            assert!(costs.len() % 8 == 0 && costs.len() >= sel.n);
            // SAFETY: AVX2 is present; `costs` holds whole 8-lane groups (asserted).
            unsafe { avx2::select_u32(sel, costs, texture_sum) }
        }
        _ => sel.select_scalar(costs, texture_sum),
    }
}

/// Second-best search by masking the best and its neighbours with `PAD` and taking the minimum
/// again; shared by the SIMD selectors. Returns `None` when no non-adjacent candidate exists.
fn second_by_masking<T: Cost>(costs: &mut [T], n: usize, best: usize, min: impl Fn(&[T]) -> T) -> Option<T> {
    let lo = best.saturating_sub(1);
    let hi = (best + 1).min(n - 1);
    let mut saved = [T::PAD; 3];
    for (s, c) in saved.iter_mut().zip(&mut costs[lo..=hi]) {
        *s = *c;
        *c = T::PAD;
    }
    let m = min(costs);
    for (s, c) in saved.iter().zip(&mut costs[lo..=hi]) {
        *c = *s;
    }
    // Real costs are always below PAD (the kernels' fit checks), so PAD means "none".
    if m == T::PAD { None } else { Some(m) }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{b_index, gcd, second_by_masking};
    use crate::select::Selector;
    use crate::shiftmap::Cell;

    /// See [`super::projection_costs_u16`]: 16 candidate shifts per vector; frame B's strip is
    /// laid out so that the 16 candidates of one sample of A are 16 adjacent values.
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn projection_costs(
        a: &[u16],
        b: &[u16],
        reversed: bool,
        n: usize,
        window: usize,
        window_stride: usize,
        windows: usize,
        partial: &mut [u16],
        costs: &mut [u16],
    ) {
        let band = a.len();
        let lanes = super::super::projection::padded_lanes(n);
        // Windows overlap: sum absolute differences in blocks of `bw` samples, then each window
        // adds its `window / bw` blocks.
        let bw = gcd(window, window_stride);
        let used = (windows - 1) * window_stride + window;
        let n_blocks = used / bw;
        let per_window = window / bw;
        let block_step = window_stride / bw;
        for g in 0..lanes / 16 {
            let k0 = g * 16;
            for j in 0..n_blocks {
                let mut acc = _mm256_setzero_si256();
                for i in j * bw..(j + 1) * bw {
                    let av = _mm256_set1_epi16(a[i] as i16);
                    // SAFETY: b_index(i) + k0 + 15 <= band + lanes - 2 < b.len() (caller's assert).
                    let bv = unsafe { _mm256_loadu_si256(b.as_ptr().add(b_index(i, band, reversed) + k0) as *const __m256i) };
                    // Column sums are < 2^15, so the difference fits i16 and its absolute value is exact.
                    acc = _mm256_add_epi16(acc, _mm256_abs_epi16(_mm256_sub_epi16(av, bv)));
                }
                // SAFETY: partial holds n_blocks * 16 values (caller's assert).
                unsafe { _mm256_storeu_si256(partial.as_mut_ptr().add(j * 16) as *mut __m256i, acc) };
            }
            // Lanes at or past `n` are padding: force them to u16::MAX so they never win.
            let pad = if k0 + 16 > n {
                let mut m = [0u16; 16];
                for (l, v) in m.iter_mut().enumerate() {
                    if k0 + l >= n {
                        *v = u16::MAX;
                    }
                }
                // SAFETY: reading 32 bytes from a 16 × u16 array.
                unsafe { _mm256_loadu_si256(m.as_ptr() as *const __m256i) }
            } else {
                _mm256_setzero_si256()
            };
            for w in 0..windows {
                let j0 = w * block_step;
                let mut sum = _mm256_setzero_si256();
                for t in 0..per_window {
                    // SAFETY: j0 + t < n_blocks, inside partial.
                    let v = unsafe { _mm256_loadu_si256(partial.as_ptr().add((j0 + t) * 16) as *const __m256i) };
                    sum = _mm256_add_epi16(sum, v);
                }
                // OR after the sum keeps padded lanes at u16::MAX whatever they summed to.
                sum = _mm256_or_si256(sum, pad);
                // SAFETY: costs holds windows * lanes values (caller's assert).
                unsafe { _mm256_storeu_si256(costs.as_mut_ptr().add(w * lanes + k0) as *mut __m256i, sum) };
            }
        }
    }


    /// See [`super::tile_costs`]: 32 candidate shifts per vector of bytes, widened to 16 bits.
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn tile_costs(
        a_rows: &[u8],
        b_rows: &[u8],
        t: usize,
        a_len: usize,
        b_stride: usize,
        band: usize,
        reversed: bool,
        out: &mut [u16],
    ) {
        let tiles_x = a_len / t;
        let lanes = out.len() / tiles_x;
        let zero = _mm256_setzero_si256();
        for g in 0..lanes / 32 {
            let k0 = g * 32;
            for tc in 0..tiles_x {
                // Unpacking interleaves within 128-bit halves: `lo` holds candidates 0..8 and
                // 16..24, `hi` 8..16 and 24..32; the permutes below restore the order.
                let mut lo = zero;
                let mut hi = zero;
                for r in 0..t {
                    let a = a_rows.as_ptr().wrapping_add(r * a_len);
                    let b = b_rows.as_ptr().wrapping_add(r * b_stride);
                    for i in tc * t..(tc + 1) * t {
                        // SAFETY: r < t and i < a_len: inside a_rows (caller's assert).
                        let av = _mm256_set1_epi8(unsafe { *a.add(i) } as i8);
                        // SAFETY: b_index(i) + k0 + 31 <= band + lanes - 2 < b_stride.
                        let bv = unsafe { _mm256_loadu_si256(b.add(b_index(i, band, reversed) + k0) as *const __m256i) };
                        let d = _mm256_or_si256(_mm256_subs_epu8(av, bv), _mm256_subs_epu8(bv, av));
                        lo = _mm256_add_epi16(lo, _mm256_unpacklo_epi8(d, zero));
                        hi = _mm256_add_epi16(hi, _mm256_unpackhi_epi8(d, zero));
                    }
                }
                let first = _mm256_permute2x128_si256(lo, hi, 0x20);
                let second = _mm256_permute2x128_si256(lo, hi, 0x31);
                let dst = out.as_mut_ptr().wrapping_add(tc * lanes + k0);
                // SAFETY: tc * lanes + k0 + 32 <= tiles_x * lanes = out.len().
                unsafe {
                    _mm256_storeu_si256(dst as *mut __m256i, first);
                    _mm256_storeu_si256(dst.add(16) as *mut __m256i, second);
                }
            }
        }
    }

    /// See [`super::block_costs`]: the generic code, compiled for AVX2.
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn block_costs(
        tiles: &[u16],
        tiles_x: usize,
        lanes: usize,
        n: usize,
        tr0: usize,
        step: usize,
        per_block: usize,
        cols: usize,
        costs: &mut [u32],
    ) {
        super::block_costs_generic(tiles, tiles_x, lanes, n, tr0, step, per_block, cols, costs)
    }

    #[target_feature(enable = "avx2")]
    unsafe fn min_u16(costs: &[u16]) -> (u16, __m256i) {
        // SAFETY (all loads): costs.len() is a multiple of 16 (caller's assert).
        let mut m = unsafe { _mm256_loadu_si256(costs.as_ptr() as *const __m256i) };
        for g in 1..costs.len() / 16 {
            m = _mm256_min_epu16(m, unsafe { _mm256_loadu_si256(costs.as_ptr().add(g * 16) as *const __m256i) });
        }
        let m128 = _mm_min_epu16(_mm256_castsi256_si128(m), _mm256_extracti128_si256(m, 1));
        let v = _mm_extract_epi16(_mm_minpos_epu16(m128), 0) as u16;
        (v, _mm256_set1_epi16(v as i16))
    }

    /// See [`super::select_u16`].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn select_u16(sel: &Selector, costs: &mut [u16], texture_sum: u32) -> Cell {
        // SAFETY: same contract as this function's.
        let (v, vb) = unsafe { min_u16(costs) };
        let mut best = 0;
        for g in 0..costs.len() / 16 {
            // SAFETY: whole 16-lane group inside costs.
            let c = unsafe { _mm256_loadu_si256(costs.as_ptr().add(g * 16) as *const __m256i) };
            let mask = _mm256_movemask_epi8(_mm256_cmpeq_epi16(c, vb)) as u32;
            if mask != 0 {
                best = g * 16 + mask.trailing_zeros() as usize / 2;
                break;
            }
        }
        let second = if sel.needs_second() {
            // SAFETY: same contract as this function's.
            second_by_masking(costs, sel.n, best, |c| unsafe { min_u16(c) }.0)
        } else {
            None
        };
        sel.finish(&costs[..sel.n], best, v, second, texture_sum)
    }

    #[target_feature(enable = "avx2")]
    unsafe fn min_u32(costs: &[u32]) -> u32 {
        // SAFETY (all loads): costs.len() is a multiple of 8 (caller's assert).
        let mut m = unsafe { _mm256_loadu_si256(costs.as_ptr() as *const __m256i) };
        for g in 1..costs.len() / 8 {
            m = _mm256_min_epu32(m, unsafe { _mm256_loadu_si256(costs.as_ptr().add(g * 8) as *const __m256i) });
        }
        let m = _mm_min_epu32(_mm256_castsi256_si128(m), _mm256_extracti128_si256(m, 1));
        let m = _mm_min_epu32(m, _mm_shuffle_epi32(m, 0b01_00_11_10));
        let m = _mm_min_epu32(m, _mm_shuffle_epi32(m, 0b10_11_00_01));
        _mm_cvtsi128_si32(m) as u32
    }

    /// See [`super::select_u32`].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn select_u32(sel: &Selector, costs: &mut [u32], texture_sum: u32) -> Cell {
        // SAFETY: same contract as this function's.
        let v = unsafe { min_u32(costs) };
        let vb = _mm256_set1_epi32(v as i32);
        let mut best = 0;
        for g in 0..costs.len() / 8 {
            // SAFETY: whole 8-lane group inside costs.
            let c = unsafe { _mm256_loadu_si256(costs.as_ptr().add(g * 8) as *const __m256i) };
            let mask = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(c, vb))) as u32;
            if mask != 0 {
                best = g * 8 + mask.trailing_zeros() as usize;
                break;
            }
        }
        let second = if sel.needs_second() {
            // SAFETY: same contract as this function's.
            second_by_masking(costs, sel.n, best, |c| unsafe { min_u32(c) })
        } else {
            None
        };
        sel.finish(&costs[..sel.n], best, v, second, texture_sum)
    }
}
