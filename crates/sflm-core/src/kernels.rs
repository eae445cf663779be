//! The cost kernels: scalar specification and SIMD versions chosen at run time.
//!
//! Every SIMD function here has a scalar twin that defines its result; the equivalence tests in
//! `tests/matchers.rs` (`simd_equivalence`) compare whole shift maps from both, bit for bit.
//! The AVX-512 level runs these AVX2 kernels, except the projection matcher's cost kernel,
//! which has its own path in `strips.rs` whenever the costs fit 16 bits.

use crate::image::LumaView;
use crate::select::Selector;
use crate::shiftmap::{Cell, CellStatus, CellsMut};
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
/// When `lanes <= 64` the argmin of each window is also written to `best` (see [`Best`]), so
/// that selection need not search again, with the best non-adjacent cost when `want_second`
/// (where the kernel can); then `costs` is written only if `keep_costs` (sub-pixel reads it).
///
/// # Panics
/// If the buffers are shorter than the layout needs (a bug in the caller, never input).
#[allow(clippy::too_many_arguments)]
pub(crate) fn projection_costs_u16(
    cpu: CpuLevel,
    lanes: usize,
    a: &[u16],
    b: &[u16],
    reversed: bool,
    n: usize,
    window: usize,
    window_stride: usize,
    windows: usize,
    partial: &mut [u16],
    costs: &mut [u16],
    best: &mut [u64],
    keep_costs: bool,
    want_second: bool,
) {
    let band = a.len();
    assert!(lanes.is_multiple_of(16) && lanes >= n && lanes - n < 16);
    assert!(b.len() >= band + lanes - 1 && costs.len() >= windows * lanes && best.len() >= windows);
    assert!((windows - 1) * window_stride + window <= band);
    let bw = gcd(window, window_stride);
    let partial_needed = (((windows - 1) * window_stride + window) / bw + 1) * 64;
    match cpu {
        #[cfg(target_arch = "aarch64")]
        CpuLevel::Neon => {
            assert!(partial.len() >= partial_needed);
            // SAFETY: NEON is present (`cpu` is clamped to what the CPU supports) and the
            // asserts above bound every load and store the kernel makes.
            unsafe {
                neon::projection_costs(
                    a,
                    b,
                    &Geometry::new(band, reversed, n, lanes, window, window_stride, windows),
                    partial,
                    costs,
                    best,
                    keep_costs,
                    want_second,
                )
            }
        }
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            assert!(partial.len() >= partial_needed);
            // SAFETY: AVX2 is present (`cpu` is clamped to what the CPU supports) and the
            // asserts above bound every load and store the kernel makes.
            unsafe {
                avx2::projection_costs(
                    a,
                    b,
                    reversed,
                    n,
                    lanes,
                    window,
                    window_stride,
                    windows,
                    partial,
                    costs,
                    best,
                    keep_costs,
                    want_second,
                )
            }
        }
        _ => {
            for w in 0..windows {
                let p = w * window_stride;
                for k in 0..lanes {
                    costs[w * lanes + k] = if k < n {
                        (p..p + window)
                            .map(|i| a[i].abs_diff(b[b_index(i, band, reversed) + k]))
                            .sum()
                    } else {
                        u16::MAX
                    };
                }
                let cell = &costs[w * lanes..w * lanes + n];
                let (i, c) = crate::select::argmin(cell);
                let second = want_second.then(|| crate::select::second_non_adjacent(cell, i));
                best[w] = Best::pack(i, c, second);
            }
        }
    }
}

/// Sums `rows` rows of `view` starting at `y0` over columns `x0..x1` into `out`, in column order
/// or reversed (the projection of one row block).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn sum_rows_generic(
    view: &LumaView<'_>,
    y0: usize,
    rows: usize,
    x0: usize,
    x1: usize,
    reversed: bool,
    out: &mut [u16],
) {
    out.fill(0);
    for y in y0..y0 + rows {
        let row = &view.row(y)[x0..x1];
        if reversed {
            for (o, &p) in out.iter_mut().zip(row.iter().rev()) {
                *o += p as u16;
            }
        } else {
            for (o, &p) in out.iter_mut().zip(row) {
                *o += p as u16;
            }
        }
    }
}

/// Adds `count` consecutive row blocks of `len` values, starting at block `first`, into `out`.
#[inline(always)]
fn sum_blocks_generic(blocks: &[u16], len: usize, first: usize, count: usize, out: &mut [u16]) {
    out[..len].copy_from_slice(&blocks[first * len..(first + 1) * len]);
    for b in first + 1..first + count {
        for (o, &v) in out[..len].iter_mut().zip(&blocks[b * len..(b + 1) * len]) {
            *o += v;
        }
    }
}

/// Column sums of `n_blocks` consecutive blocks of `rb` rows over columns `x0..x1`, block `k`
/// into `out[k * len .. (k + 1) * len]`, in column order or reversed; integer sums, identical
/// at every CPU level.
#[allow(clippy::too_many_arguments)]
pub(crate) fn sum_row_blocks(
    cpu: CpuLevel,
    view: &LumaView<'_>,
    rb: usize,
    n_blocks: usize,
    x0: usize,
    x1: usize,
    reversed: bool,
    out: &mut [u16],
) {
    let len = x1 - x0;
    assert!(n_blocks * rb <= view.height() && x1 <= view.width() && out.len() >= n_blocks * len);
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 if len >= 32 && rb <= 16 => {
            // SAFETY: AVX2 is present; the assert bounds every row read and every store.
            unsafe { avx2::sum_row_blocks32(view, rb, n_blocks, x0, x1, reversed, out) }
        }
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 if len >= 16 && rb <= 16 => {
            // SAFETY: AVX2 is present; the assert bounds every row read and every store.
            unsafe { avx2::sum_row_blocks(view, rb, n_blocks, x0, x1, reversed, out) }
        }
        _ => {
            for k in 0..n_blocks {
                sum_rows_generic(view, k * rb, rb, x0, x1, reversed, &mut out[k * len..(k + 1) * len]);
            }
        }
    }
}

/// Moves a strip's sum from one set of row blocks to the next: adds blocks `add`, subtracts
/// blocks `sub`. Wrapping 16-bit arithmetic is exact because every true sum is below 2^15.
#[inline(always)]
fn slide_blocks_generic(
    blocks: &[u16],
    len: usize,
    add: std::ops::Range<usize>,
    sub: std::ops::Range<usize>,
    out: &mut [u16],
) {
    if add.len() == 1 && sub.len() == 1 {
        // One block in, one out (consecutive strips): a single pass.
        let (a, s) = (
            &blocks[add.start * len..(add.start + 1) * len],
            &blocks[sub.start * len..(sub.start + 1) * len],
        );
        for ((o, &a), &s) in out[..len].iter_mut().zip(a).zip(s) {
            *o = o.wrapping_add(a).wrapping_sub(s);
        }
        return;
    }
    for b in add {
        for (o, &v) in out[..len].iter_mut().zip(&blocks[b * len..(b + 1) * len]) {
            *o = o.wrapping_add(v);
        }
    }
    for b in sub {
        for (o, &v) in out[..len].iter_mut().zip(&blocks[b * len..(b + 1) * len]) {
            *o = o.wrapping_sub(v);
        }
    }
}

/// See [`slide_blocks_generic`]; compiled for the CPU level.
pub(crate) fn slide_blocks(
    cpu: CpuLevel,
    blocks: &[u16],
    len: usize,
    add: std::ops::Range<usize>,
    sub: std::ops::Range<usize>,
    out: &mut [u16],
) {
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            // SAFETY: AVX2 is present; the function only compiles safe code for it.
            unsafe { avx2::slide_blocks(blocks, len, add, sub, out) }
        }
        _ => slide_blocks_generic(blocks, len, add, sub, out),
    }
}

/// See [`sum_blocks_generic`]; compiled for the CPU level.
pub(crate) fn sum_blocks(cpu: CpuLevel, blocks: &[u16], len: usize, first: usize, count: usize, out: &mut [u16]) {
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            // SAFETY: AVX2 is present; the function only compiles safe code for it.
            unsafe { avx2::sum_blocks(blocks, len, first, count, out) }
        }
        _ => sum_blocks_generic(blocks, len, first, count, out),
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
    assert!(t <= 16 && a_len.is_multiple_of(t) && a_len <= band && lanes.is_multiple_of(32) && lanes >= n);
    assert!(a_rows.len() >= t * a_len && b_rows.len() >= t * b_stride && b_stride >= band + lanes - 1);
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            // SAFETY: AVX2 is present (`cpu` is clamped to what the CPU supports); the asserts
            // bound every load (b_index(i) + lanes - 1 < b_stride) and store.
            unsafe { avx2::tile_costs(a_rows, b_rows, t, a_len, b_stride, band, reversed, out) }
        }
        #[cfg(target_arch = "aarch64")]
        CpuLevel::Neon => {
            // SAFETY: NEON is present; the asserts bound every load (b_index(i) + lanes - 1 <
            // b_stride) and store.
            unsafe { neon::tile_costs(a_rows, b_rows, t, a_len, b_stride, band, reversed, out) }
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
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            // SAFETY: AVX2 is present; the function only compiles safe code for it.
            unsafe { avx2::block_costs(tiles, tiles_x, lanes, n, tr0, step, per_block, cols, costs) }
        }
        _ => block_costs_generic(tiles, tiles_x, lanes, n, tr0, step, per_block, cols, costs),
    }
}

/// A window's argmin from the kernel, packed in a `u64`: bits 0–15 the best cost, 16–31 its
/// candidate index, 32–47 the best non-adjacent cost (`u16::MAX` when there is none) and bit 48
/// set when that second cost was computed.
pub(crate) struct Best;

impl Best {
    const SECOND_DONE: u64 = 1 << 48;

    #[inline]
    pub fn pack(index: usize, cost: u16, second: Option<Option<u16>>) -> u64 {
        let mut v = cost as u64 | (index as u64) << 16;
        if let Some(second) = second {
            v |= (second.unwrap_or(u16::MAX) as u64) << 32 | Self::SECOND_DONE;
        }
        v
    }

    #[inline]
    pub fn index(v: u64) -> usize {
        (v >> 16 & 0xFFFF) as usize
    }

    #[inline]
    pub fn cost(v: u64) -> u16 {
        v as u16
    }

    /// `Some(second)` when the kernel computed it.
    #[inline]
    pub fn second(v: u64) -> Option<Option<u16>> {
        (v & Self::SECOND_DONE != 0).then(|| {
            let s = (v >> 32) as u16;
            (s != u16::MAX).then_some(s)
        })
    }
}

/// Sizes shared by the passes of the SIMD projection kernels.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    /// Samples per block: windows overlap, so absolute differences are summed per block of
    /// `gcd(window, window_stride)` samples and each window takes the difference of two prefix
    /// sums over blocks.
    bw: usize,
    n_blocks: usize,
    per_window: usize,
    block_step: usize,
    windows: usize,
    lanes: usize,
    n: usize,
    /// Index into B of sample 0 at candidate 0, and its step per sample: leftward strips of B
    /// are stored reversed, so sample i of A meets B at band − 1 − i.
    base: isize,
    step: isize,
}

impl Geometry {
    #[allow(clippy::too_many_arguments)]
    fn new(
        band: usize,
        reversed: bool,
        n: usize,
        lanes: usize,
        window: usize,
        window_stride: usize,
        windows: usize,
    ) -> Self {
        let bw = gcd(window, window_stride);
        Self {
            bw,
            n_blocks: ((windows - 1) * window_stride + window) / bw,
            per_window: window / bw,
            block_step: window_stride / bw,
            windows,
            lanes,
            n,
            base: if reversed { band as isize - 1 } else { 0 },
            step: if reversed { -1 } else { 1 },
        }
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// Turns a strip's padded 16-bit costs (`windows × lanes`) into cells; `textures` holds each
/// window's texture sum, or is empty when the confidence test is off. `best` holds the
/// kernel's argmins (see [`projection_costs_u16`]) when `lanes <= 64`.
pub(crate) fn select_strip_u16(
    cpu: CpuLevel,
    sel: &Selector,
    costs: &mut [u16],
    lanes: usize,
    textures: &[u32],
    best: &[u64],
    out: &mut CellsMut<'_>,
) {
    let windows = out.len();
    assert!(lanes.is_multiple_of(16) && lanes >= sel.n && costs.len() >= windows * lanes);
    assert!(textures.is_empty() || textures.len() >= windows);
    if lanes <= 64 && !sel.subpixel && sel.confidence.is_none() {
        // The paper's profile: the kernel's argmin is the whole answer.
        unpack_best(cpu, sel, &best[..windows], out);
        return;
    }
    if lanes <= 64 {
        assert!(best.len() >= windows);
        for w in 0..windows {
            let (i, c) = (Best::index(best[w]), Best::cost(best[w]));
            let costs = &mut costs[w * lanes..(w + 1) * lanes];
            let second = match Best::second(best[w]) {
                Some(second) => second,
                None if sel.needs_second() => second_u16(cpu, costs, sel.n, i),
                None => None,
            };
            out.set(
                w,
                sel.finish(&costs[..sel.n], i, c, second, textures.get(w).copied().unwrap_or(0)),
            );
        }
        return;
    }
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            // SAFETY: AVX2 is present; every window's costs are whole 16-lane groups (asserted).
            unsafe { avx2::select_strip_u16(sel, costs, lanes, textures, out) }
        }
        _ => {
            for w in 0..windows {
                out.set(
                    w,
                    sel.select_scalar(
                        &costs[w * lanes..(w + 1) * lanes],
                        textures.get(w).copied().unwrap_or(0),
                    ),
                );
            }
        }
    }
}

/// Cells straight from the kernel's argmins, as [`Selector::finish`] makes them without
/// sub-pixel and confidence: shift `min_px + index`, cost `cost / pixels`, valid.
fn unpack_best(cpu: CpuLevel, sel: &Selector, best: &[u64], out: &mut CellsMut<'_>) {
    let windows = out.len();
    assert!(best.len() == windows && out.costs.len() == windows);
    match cpu {
        // The vector version converts `min_px + index` as an i32 (index < 2^16).
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 if windows >= 8 && sel.min_px <= (i32::MAX - 0xFFFF) as usize => {
            // Dividing by a power of two (the paper's 16 × 16 pixels) is multiplying by its
            // reciprocal, exactly: both give cost · 2^−k (costs are integers below 2^16, so
            // neither result is subnormal while the reciprocal is normal).
            let recip = 1.0 / sel.pixels;
            let power_of_two = sel.pixels.is_normal() && sel.pixels.to_bits() & 0x807F_FFFF == 0 && recip.is_normal();
            // SAFETY: AVX2 is present; `best` and the cells hold `windows >= 8` values each.
            unsafe { avx2::unpack_best(best, sel.min_px as i32, sel.pixels, power_of_two.then_some(recip), out) }
        }
        _ => {
            for (s, &b) in out.shifts.iter_mut().zip(best) {
                *s = (sel.min_px + Best::index(b)) as f32;
            }
            for (c, &b) in out.costs.iter_mut().zip(best) {
                *c = Best::cost(b) as f32 / sel.pixels;
            }
            out.statuses.fill(CellStatus::Valid);
        }
    }
}

/// Best cost among candidates at least two away from `best` (see [`crate::select`]).
fn second_u16(cpu: CpuLevel, costs: &mut [u16], n: usize, best: usize) -> Option<u16> {
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            // SAFETY: AVX2 is present; `costs` holds whole 16-lane groups (the caller's assert).
            second_by_masking(costs, n, best, |c| unsafe { avx2::min_u16(c) }.0)
        }
        _ => crate::select::second_non_adjacent(&costs[..n], best),
    }
}

/// Turns one cell's padded 32-bit costs into a [`Cell`]; `costs` is restored before returning.
pub(crate) fn select_u32(cpu: CpuLevel, sel: &Selector, costs: &mut [u32], texture_sum: u32) -> Cell {
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            assert!(costs.len().is_multiple_of(8) && costs.len() >= sel.n);
            // SAFETY: AVX2 is present; `costs` holds whole 8-lane groups (asserted).
            unsafe { avx2::select_u32(sel, costs, texture_sum) }
        }
        _ => sel.select_scalar(costs, texture_sum),
    }
}

/// Second-best search by masking the best and its neighbours with `PAD` and taking the minimum
/// again; shared by the SIMD selectors. Returns `None` when no non-adjacent candidate exists.
#[cfg(target_arch = "x86_64")]
fn second_by_masking<T: crate::select::Cost>(
    costs: &mut [T],
    n: usize,
    best: usize,
    min: impl Fn(&[T]) -> T,
) -> Option<T> {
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

    use super::{Best, Geometry, b_index, second_by_masking};

    use crate::select::Selector;
    use crate::shiftmap::{Cell, CellsMut};

    /// See [`super::projection_costs_u16`]: 16 candidate shifts per vector, up to four vectors
    /// (64 candidates) per pass; frame B's strip is laid out so that the 16 candidates of one
    /// sample of A are 16 adjacent values.
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn projection_costs(
        a: &[u16],
        b: &[u16],
        reversed: bool,
        n: usize,
        lanes: usize,
        window: usize,
        window_stride: usize,
        windows: usize,
        partial: &mut [u16],
        costs: &mut [u16],
        best: &mut [u64],
        keep_costs: bool,
        want_second: bool,
    ) {
        let geo = Geometry::new(a.len(), reversed, n, lanes, window, window_stride, windows);
        let keep_costs = keep_costs || lanes > 64;
        let groups = lanes / 16;
        let mut g = 0;
        while g < groups {
            let chunk = (groups - g).min(4);
            // SAFETY: same contract as this function's; `g + chunk <= groups`.
            unsafe {
                match chunk {
                    4 => chunk_costs::<4>(a, b, &geo, g * 16, partial, costs, best, keep_costs, want_second),
                    3 => chunk_costs::<3>(a, b, &geo, g * 16, partial, costs, best, keep_costs, want_second),
                    2 => chunk_costs::<2>(a, b, &geo, g * 16, partial, costs, best, keep_costs, want_second),
                    _ => chunk_costs::<1>(a, b, &geo, g * 16, partial, costs, best, keep_costs, want_second),
                }
            }
            g += chunk;
        }
    }

    /// One pass over the strip for candidates `k0 .. k0 + 16 C`.
    #[target_feature(enable = "avx2")]
    #[inline]
    #[allow(clippy::too_many_arguments)]
    unsafe fn chunk_costs<const C: usize>(
        a: &[u16],
        b: &[u16],
        g: &Geometry,
        k0: usize,
        partial: &mut [u16],
        costs: &mut [u16],
        best: &mut [u64],
        keep_costs: bool,
        want_second: bool,
    ) {
        let zero = _mm256_setzero_si256();
        let pa = a.as_ptr();
        // SAFETY: base + k0 is an index inside b (base <= band - 1, k0 < lanes).
        let pb0 = unsafe { b.as_ptr().offset(g.base + k0 as isize) };
        let pp = partial.as_mut_ptr();
        // partial[j] holds the running sum of blocks 0..j (prefix sums, wrapping in 16 bits):
        // a window's cost is the difference of two, exact because every cost is < 2^16.
        let mut acc = [zero; C];
        for (c, acc) in acc.iter().enumerate() {
            // SAFETY: partial holds (n_blocks + 1) * 64 values (caller's assert), C <= 4.
            unsafe { _mm256_storeu_si256(pp.add(c * 16) as *mut __m256i, *acc) };
        }
        // One sample of A against 16 C candidates of B.
        let column = |acc: &mut [__m256i; C], i: usize| {
            // SAFETY: i < n_blocks * bw <= band = a.len().
            let av = _mm256_set1_epi16(unsafe { *pa.add(i) } as i16);
            // SAFETY: the index base + step·i + k0 + 16 C - 1 lies in 0 ..= band + lanes - 2,
            // inside b (the caller asserts b.len() >= band + lanes - 1).
            let pb = unsafe { pb0.offset(g.step * i as isize) };
            for (c, acc) in acc.iter_mut().enumerate() {
                // SAFETY: see above.
                let bv = unsafe { _mm256_loadu_si256(pb.add(16 * c) as *const __m256i) };
                // Column sums are < 2^15, so the difference fits i16 and its absolute value is exact.
                *acc = _mm256_add_epi16(*acc, _mm256_abs_epi16(_mm256_sub_epi16(av, bv)));
            }
        };
        for j in 0..g.n_blocks {
            if g.bw == 4 {
                // The paper's 16/4 windows: blocks of four samples, unrolled.
                column(&mut acc, 4 * j);
                column(&mut acc, 4 * j + 1);
                column(&mut acc, 4 * j + 2);
                column(&mut acc, 4 * j + 3);
            } else {
                for i in j * g.bw..(j + 1) * g.bw {
                    column(&mut acc, i);
                }
            }
            for (c, acc) in acc.iter().enumerate() {
                // SAFETY: (j + 1) * C + c < (n_blocks + 1) * 4: inside partial.
                unsafe { _mm256_storeu_si256(pp.add(((j + 1) * C + c) * 16) as *mut __m256i, *acc) };
            }
        }
        // Lanes at or past `n` are padding: OR-ing u16::MAX keeps them from ever winning.
        let mut pad = [zero; C];
        let lane = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        for (c, pad) in pad.iter_mut().enumerate() {
            // Candidate index of each lane, compared with n - 1 (all below 2^15: signed compare is exact).
            let k = _mm256_add_epi16(lane, _mm256_set1_epi16((k0 + 16 * c) as i16));
            *pad = _mm256_cmpgt_epi16(k, _mm256_set1_epi16((g.n - 1) as i16));
        }
        // With every candidate in this pass, the argmin is found here, in registers.
        let fused = 16 * C == g.lanes;
        let padded = k0 + 16 * C > g.n;
        let pc = costs.as_mut_ptr();
        let span = g.per_window * C * 16;
        let step = g.block_step * C * 16;
        if C == 4 && fused {
            // The common case, 64 candidates in one pass, written out so the four vectors stay
            // in registers.
            // SAFETY: same contract as this function's; C == 4.
            unsafe { windows_fused4(g, pp, span, step, padded, &pad, keep_costs, want_second, pc, best) };
            return;
        }
        for w in 0..g.windows {
            // SAFETY: window w's prefix sums lie at blocks j0 and j0 + per_window <= n_blocks,
            // inside partial.
            let lo_p = unsafe { pp.add(w * step) };
            let mut sums = [zero; C];
            for (c, sum) in sums.iter_mut().enumerate() {
                // SAFETY: see above.
                *sum = unsafe {
                    _mm256_sub_epi16(
                        _mm256_loadu_si256(lo_p.add(span + 16 * c) as *const __m256i),
                        _mm256_loadu_si256(lo_p.add(16 * c) as *const __m256i),
                    )
                };
            }
            if padded {
                for (sum, pad) in sums.iter_mut().zip(&pad) {
                    *sum = _mm256_or_si256(*sum, *pad);
                }
            }
            if keep_costs {
                for (c, sum) in sums.iter().enumerate() {
                    // SAFETY: costs holds windows * lanes values (caller's assert).
                    unsafe { _mm256_storeu_si256(pc.add(w * g.lanes + k0 + 16 * c) as *mut __m256i, *sum) };
                }
            }
            if fused {
                let mut m = sums[0];
                for sum in &sums[1..] {
                    m = _mm256_min_epu16(m, *sum);
                }
                let m128 = _mm_min_epu16(_mm256_castsi256_si128(m), _mm256_extracti128_si256(m, 1));
                let v = _mm_extract_epi16(_mm_minpos_epu16(m128), 0) as u32;
                let vb = _mm256_set1_epi16(v as i16);
                // The first lane equal to the minimum: compare masks packed to bytes (the
                // permute undoes packs' interleaving of 128-bit halves), then one bit scan.
                let mut mask = 0u64;
                for (pair, sums) in sums.chunks(2).enumerate() {
                    let e0 = _mm256_cmpeq_epi16(sums[0], vb);
                    let e1 = if sums.len() == 2 {
                        _mm256_cmpeq_epi16(sums[1], vb)
                    } else {
                        zero
                    };
                    let packed = _mm256_permute4x64_epi64(_mm256_packs_epi16(e0, e1), 0b11_01_10_00);
                    mask |= (_mm256_movemask_epi8(packed) as u32 as u64) << (32 * pair);
                }
                // SAFETY: w < windows <= best.len() (caller's assert).
                unsafe { *best.get_unchecked_mut(w) = Best::pack(mask.trailing_zeros() as usize, v as u16, None) };
            }
        }
    }

    /// See [`super::sum_row_blocks`], for rows of 16 to 31 columns (see [`sum_row_blocks32`]
    /// for wider ones): 16 columns at a time, a block's rows summed in a register, stored in
    /// order or reversed (words reversed within the vector, the vector stored mirrored).
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn sum_row_blocks(
        view: &crate::image::LumaView<'_>,
        rb: usize,
        n_blocks: usize,
        x0: usize,
        x1: usize,
        reversed: bool,
        out: &mut [u16],
    ) {
        let len = x1 - x0;
        let stride = view.stride();
        let pixels = view.rows(0, n_blocks * rb);
        let reverse_words = _mm256_setr_epi8(
            14, 15, 12, 13, 10, 11, 8, 9, 6, 7, 4, 5, 2, 3, 0, 1, 14, 15, 12, 13, 10, 11, 8, 9, 6, 7, 4, 5, 2, 3, 0, 1,
        );
        for k in 0..n_blocks {
            let first = pixels.as_ptr().wrapping_add(k * rb * stride + x0);
            let dst = out.as_mut_ptr().wrapping_add(k * len);
            let mut x = 0;
            loop {
                // The last vector overlaps the one before instead of a scalar tail: a column's
                // sum computed twice is the same.
                let xs = x.min(len - 16);
                // SAFETY (loads): row k·rb + r < n_blocks·rb rows and columns x0 + xs ..
                // x0 + xs + 16 <= x1 <= width lie inside `pixels` (the caller's assert).
                let load = |r: usize| {
                    // SAFETY: see above.
                    _mm256_cvtepu8_epi16(unsafe { _mm_loadu_si128(first.add(r * stride + xs) as *const __m128i) })
                };
                let acc = if rb == 4 {
                    // The paper's strips (16 rows every 4): blocks of four rows, unrolled.
                    _mm256_add_epi16(_mm256_add_epi16(load(0), load(1)), _mm256_add_epi16(load(2), load(3)))
                } else {
                    (0..rb).fold(_mm256_setzero_si256(), |acc, r| _mm256_add_epi16(acc, load(r)))
                };
                // SAFETY: block k's output is out[k·len .. (k+1)·len] and xs + 16 <= len.
                unsafe {
                    if reversed {
                        let r = _mm256_shuffle_epi8(_mm256_permute4x64_epi64(acc, 0b01_00_11_10), reverse_words);
                        _mm256_storeu_si256(dst.add(len - xs - 16) as *mut __m256i, r);
                    } else {
                        _mm256_storeu_si256(dst.add(xs) as *mut __m256i, acc);
                    }
                }
                x = xs + 16;
                if x >= len {
                    break;
                }
            }
        }
    }

    /// See [`super::sum_row_blocks`], for rows of at least 32 columns: 32 columns at a time,
    /// rows taken in pairs. Interleaving the bytes of two rows (`unpack`) and multiplying-adding
    /// adjacent bytes by one (`maddubs`) gives the two rows' sum of each column as a 16-bit word,
    /// so four rows cost two interleaves, two `maddubs` and an add per 16 columns, against four
    /// widening loads (a port-5 shuffle each) and three adds before. `unpack` works within
    /// 128-bit halves: `lo` holds columns 0..8 and 16..24, `hi` 8..16 and 24..32, put back in
    /// order (or reversed) by the permutes at the store.
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn sum_row_blocks32(
        view: &crate::image::LumaView<'_>,
        rb: usize,
        n_blocks: usize,
        x0: usize,
        x1: usize,
        reversed: bool,
        out: &mut [u16],
    ) {
        let len = x1 - x0;
        debug_assert!(len >= 32 && rb <= 16);
        let stride = view.stride();
        let pixels = view.rows(0, n_blocks * rb);
        let ones = _mm256_set1_epi8(1);
        let reverse_words = _mm256_setr_epi8(
            14, 15, 12, 13, 10, 11, 8, 9, 6, 7, 4, 5, 2, 3, 0, 1, 14, 15, 12, 13, 10, 11, 8, 9, 6, 7, 4, 5, 2, 3, 0, 1,
        );
        // Two rows' sums of columns 0..8 | 16..24 and 8..16 | 24..32 (each below 2^9: `maddubs`
        // cannot saturate).
        let pair = |a: __m256i, b: __m256i| {
            (
                _mm256_maddubs_epi16(_mm256_unpacklo_epi8(a, b), ones),
                _mm256_maddubs_epi16(_mm256_unpackhi_epi8(a, b), ones),
            )
        };
        for k in 0..n_blocks {
            let first = pixels.as_ptr().wrapping_add(k * rb * stride + x0);
            let dst = out.as_mut_ptr().wrapping_add(k * len);
            let mut x = 0;
            loop {
                // The last vector overlaps the one before instead of a scalar tail: a column's
                // sum computed twice is the same.
                let xs = x.min(len - 32);
                let load = |r: usize| {
                    // SAFETY: row k·rb + r < n_blocks·rb rows and columns x0 + xs .. x0 + xs + 32
                    // <= x1 <= width lie inside `pixels` (the caller's assert).
                    unsafe { _mm256_loadu_si256(first.add(r * stride + xs) as *const __m256i) }
                };
                let (lo, hi) = if rb == 4 {
                    // The paper's strips (16 rows every 4): blocks of four rows, unrolled.
                    let (l0, h0) = pair(load(0), load(1));
                    let (l1, h1) = pair(load(2), load(3));
                    (_mm256_add_epi16(l0, l1), _mm256_add_epi16(h0, h1))
                } else {
                    let (mut lo, mut hi) = (_mm256_setzero_si256(), _mm256_setzero_si256());
                    for r in (0..rb).step_by(2) {
                        // An odd last row is paired with zeros.
                        let next = if r + 1 < rb {
                            load(r + 1)
                        } else {
                            _mm256_setzero_si256()
                        };
                        let (l, h) = pair(load(r), next);
                        lo = _mm256_add_epi16(lo, l);
                        hi = _mm256_add_epi16(hi, h);
                    }
                    (lo, hi)
                };
                // SAFETY: block k's output is out[k·len .. (k+1)·len] (the caller's assert) and
                // xs + 32 <= len.
                unsafe {
                    if reversed {
                        // Words reversed within each half: columns 7..0 | 23..16 in `lo`,
                        // 15..8 | 31..24 in `hi`, stored mirrored at len − xs − 32.
                        let lo = _mm256_shuffle_epi8(lo, reverse_words);
                        let hi = _mm256_shuffle_epi8(hi, reverse_words);
                        let d = dst.add(len - xs - 32);
                        _mm256_storeu_si256(d as *mut __m256i, _mm256_permute2x128_si256(hi, lo, 0x31));
                        _mm256_storeu_si256(d.add(16) as *mut __m256i, _mm256_permute2x128_si256(hi, lo, 0x20));
                    } else {
                        let d = dst.add(xs);
                        _mm256_storeu_si256(d as *mut __m256i, _mm256_permute2x128_si256(lo, hi, 0x20));
                        _mm256_storeu_si256(d.add(16) as *mut __m256i, _mm256_permute2x128_si256(lo, hi, 0x31));
                    }
                }
                x = xs + 32;
                if x >= len {
                    break;
                }
            }
        }
    }

    /// The window loop of [`chunk_costs`] for `C == 4` with the argmin fused.
    #[target_feature(enable = "avx2")]
    #[inline]
    #[allow(clippy::too_many_arguments)]
    unsafe fn windows_fused4<const C: usize>(
        g: &Geometry,
        pp: *const u16,
        span: usize,
        step: usize,
        padded: bool,
        pad: &[__m256i; C],
        keep_costs: bool,
        want_second: bool,
        pc: *mut u16,
        best: &mut [u64],
    ) {
        let lane = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        let lanes = [
            lane,
            _mm256_add_epi16(lane, _mm256_set1_epi16(16)),
            _mm256_add_epi16(lane, _mm256_set1_epi16(32)),
            _mm256_add_epi16(lane, _mm256_set1_epi16(48)),
        ];
        let two = _mm256_set1_epi16(2);
        debug_assert!(C == 4 && best.len() >= g.windows);
        for (w, best) in best.iter_mut().enumerate().take(g.windows) {
            // SAFETY: the prefix sums of window w lie at blocks w·block_step and
            // w·block_step + per_window <= n_blocks, inside partial (the caller's contract).
            let (mut s0, mut s1, mut s2, mut s3) = unsafe {
                let lo = pp.add(w * step) as *const __m256i;
                let hi = pp.add(w * step + span) as *const __m256i;
                (
                    _mm256_sub_epi16(_mm256_loadu_si256(hi), _mm256_loadu_si256(lo)),
                    _mm256_sub_epi16(_mm256_loadu_si256(hi.add(1)), _mm256_loadu_si256(lo.add(1))),
                    _mm256_sub_epi16(_mm256_loadu_si256(hi.add(2)), _mm256_loadu_si256(lo.add(2))),
                    _mm256_sub_epi16(_mm256_loadu_si256(hi.add(3)), _mm256_loadu_si256(lo.add(3))),
                )
            };
            if padded {
                s0 = _mm256_or_si256(s0, pad[0]);
                s1 = _mm256_or_si256(s1, pad[1]);
                s2 = _mm256_or_si256(s2, pad[2]);
                s3 = _mm256_or_si256(s3, pad[3]);
            }
            if keep_costs {
                // SAFETY: costs holds windows × lanes values and lanes == 64 here.
                unsafe {
                    let out = pc.add(w * g.lanes);
                    _mm256_storeu_si256(out as *mut __m256i, s0);
                    _mm256_storeu_si256(out.add(16) as *mut __m256i, s1);
                    _mm256_storeu_si256(out.add(32) as *mut __m256i, s2);
                    _mm256_storeu_si256(out.add(48) as *mut __m256i, s3);
                }
            }
            let m = _mm256_min_epu16(_mm256_min_epu16(s0, s1), _mm256_min_epu16(s2, s3));
            let m128 = _mm_min_epu16(_mm256_castsi256_si128(m), _mm256_extracti128_si256(m, 1));
            let pos = _mm_minpos_epu16(m128);
            let v = _mm_cvtsi128_si32(pos) as u32 & 0xFFFF;
            // The minimum in every lane, broadcast from the vector (no trip through a register).
            let vb = _mm256_broadcastw_epi16(pos);
            // First lane equal to the minimum: the byte masks of the four compares (two bits per
            // lane), as two 64-bit words, then one bit scan. Port 0 only, where packing the
            // compares first took four shuffles on port 5, the window loop's bottleneck.
            let mask = |s: __m256i| _mm256_movemask_epi8(_mm256_cmpeq_epi16(s, vb)) as u32 as u64;
            let lo = mask(s0) | mask(s1) << 32;
            let hi = mask(s2) | mask(s3) << 32;
            let idx = if lo != 0 {
                lo.trailing_zeros() / 2
            } else {
                32 + hi.trailing_zeros() / 2
            };
            let second = if want_second {
                // Mask the best candidate and its neighbours (|k − idx| < 2) and take the minimum
                // again: the best non-adjacent cost (u16::MAX when every candidate is masked).
                let vi = _mm256_set1_epi16(idx as i16);
                let near = |s: __m256i, l: __m256i| {
                    _mm256_or_si256(s, _mm256_cmpgt_epi16(two, _mm256_abs_epi16(_mm256_sub_epi16(l, vi))))
                };
                let m = _mm256_min_epu16(
                    _mm256_min_epu16(near(s0, lanes[0]), near(s1, lanes[1])),
                    _mm256_min_epu16(near(s2, lanes[2]), near(s3, lanes[3])),
                );
                let m128 = _mm_min_epu16(_mm256_castsi256_si128(m), _mm256_extracti128_si256(m, 1));
                let second = _mm_extract_epi16(_mm_minpos_epu16(m128), 0) as u16;
                Some((second != u16::MAX).then_some(second))
            } else {
                None
            };
            *best = Best::pack(idx as usize, v as u16, second);
        }
    }

    /// See [`super::slide_blocks`]: the generic code, compiled for AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn slide_blocks(
        blocks: &[u16],
        len: usize,
        add: std::ops::Range<usize>,
        sub: std::ops::Range<usize>,
        out: &mut [u16],
    ) {
        super::slide_blocks_generic(blocks, len, add, sub, out)
    }

    /// See [`super::sum_blocks`]: the generic code, compiled for AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn sum_blocks(blocks: &[u16], len: usize, first: usize, count: usize, out: &mut [u16]) {
        super::sum_blocks_generic(blocks, len, first, count, out)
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
                        let bv =
                            unsafe { _mm256_loadu_si256(b.add(b_index(i, band, reversed) + k0) as *const __m256i) };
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
    pub(super) unsafe fn min_u16(costs: &[u16]) -> (u16, __m256i) {
        // SAFETY: costs.len() is a non-zero multiple of 16 (caller's assert).
        let mut m = unsafe { _mm256_loadu_si256(costs.as_ptr() as *const __m256i) };
        for g in 1..costs.len() / 16 {
            // SAFETY: group g lies inside costs.
            m = _mm256_min_epu16(m, unsafe {
                _mm256_loadu_si256(costs.as_ptr().add(g * 16) as *const __m256i)
            });
        }
        let m128 = _mm_min_epu16(_mm256_castsi256_si128(m), _mm256_extracti128_si256(m, 1));
        let v = _mm_extract_epi16(_mm_minpos_epu16(m128), 0) as u16;
        (v, _mm256_set1_epi16(v as i16))
    }

    /// See [`super::unpack_best`]: eight windows per vector, the last vector overlapping the one
    /// before instead of a scalar tail.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn unpack_best(
        best: &[u64],
        min: i32,
        pixels: f32,
        exact_recip: Option<f32>,
        out: &mut CellsMut<'_>,
    ) {
        let windows = out.len();
        debug_assert!(windows >= 8 && best.len() == windows);
        let (vmin, vpixels, low16) = (
            _mm256_set1_epi32(min),
            _mm256_set1_ps(pixels),
            _mm256_set1_epi32(0xFFFF),
        );
        let vrecip = _mm256_set1_ps(exact_recip.unwrap_or(0.0));
        let mut w = 0;
        loop {
            let ws = w.min(windows - 8);
            // SAFETY: ws + 8 <= windows = best.len().
            let (v0, v1) = unsafe {
                let p = best.as_ptr().add(ws) as *const __m256i;
                (_mm256_loadu_si256(p), _mm256_loadu_si256(p.add(1)))
            };
            // The low halves of the eight u64s, in order: the shuffle takes windows 0, 1, 4, 5 into
            // the low 128 bits and 2, 3, 6, 7 into the high ones, the permute swaps the middle pairs.
            let low = _mm256_castps_si256(_mm256_shuffle_ps(
                _mm256_castsi256_ps(v0),
                _mm256_castsi256_ps(v1),
                0b10_00_10_00,
            ));
            let low = _mm256_permute4x64_epi64(low, 0b11_01_10_00);
            let cost = _mm256_cvtepi32_ps(_mm256_and_si256(low, low16));
            // min + index < 2^31 (the caller's check): the signed conversion is the unsigned one.
            let shift = _mm256_cvtepi32_ps(_mm256_add_epi32(_mm256_srli_epi32(low, 16), vmin));
            let cost = if exact_recip.is_some() {
                _mm256_mul_ps(cost, vrecip)
            } else {
                _mm256_div_ps(cost, vpixels)
            };
            // SAFETY: ws + 8 <= windows, the length of the shifts and of the costs (caller's assert).
            unsafe {
                _mm256_storeu_ps(out.shifts.as_mut_ptr().add(ws), shift);
                _mm256_storeu_ps(out.costs.as_mut_ptr().add(ws), cost);
            }
            out.statuses[ws..ws + 8].fill(crate::shiftmap::CellStatus::Valid);
            w = ws + 8;
            if w >= windows {
                break;
            }
        }
    }

    /// See [`super::select_strip_u16`].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn select_strip_u16(
        sel: &Selector,
        costs: &mut [u16],
        lanes: usize,
        textures: &[u32],
        out: &mut CellsMut<'_>,
    ) {
        for w in 0..out.len() {
            let texture = textures.get(w).copied().unwrap_or(0);
            // SAFETY: window w's costs are whole 16-lane groups (caller's assert).
            out.set(w, unsafe {
                select_u16(sel, &mut costs[w * lanes..(w + 1) * lanes], texture)
            });
        }
    }

    /// See [`super::select_u16`].
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) unsafe fn select_u16(sel: &Selector, costs: &mut [u16], texture_sum: u32) -> Cell {
        // SAFETY: same contract as this function's.
        let (v, vb) = unsafe { min_u16(costs) };
        // The first group holding the minimum, without a data-dependent branch (the group
        // varies from cell to cell and a mispredicted branch costs more than the compares).
        let mut best = usize::MAX;
        for g in (0..costs.len() / 16).rev() {
            // SAFETY: whole 16-lane group inside costs.
            let c = unsafe { _mm256_loadu_si256(costs.as_ptr().add(g * 16) as *const __m256i) };
            let mask = _mm256_movemask_epi8(_mm256_cmpeq_epi16(c, vb)) as u32;
            let here = g * 16 + (mask.trailing_zeros() as usize) / 2;
            best = if mask != 0 { here } else { best };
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
        // SAFETY: costs.len() is a non-zero multiple of 8 (caller's assert).
        let mut m = unsafe { _mm256_loadu_si256(costs.as_ptr() as *const __m256i) };
        for g in 1..costs.len() / 8 {
            // SAFETY: group g lies inside costs.
            m = _mm256_min_epu32(m, unsafe {
                _mm256_loadu_si256(costs.as_ptr().add(g * 8) as *const __m256i)
            });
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

#[cfg(target_arch = "aarch64")]
mod neon {
    use std::arch::aarch64::*;

    use super::{Best, Geometry, b_index};

    const LANE: [u16; 8] = [0, 1, 2, 3, 4, 5, 6, 7];

    /// The NEON twin of `avx2::projection_costs`: 8 candidates per vector, up to eight vectors
    /// (64 candidates) per pass, `vaba` (absolute difference and accumulate) in the column loop.
    #[target_feature(enable = "neon")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn projection_costs(
        a: &[u16],
        b: &[u16],
        g: &Geometry,
        partial: &mut [u16],
        costs: &mut [u16],
        best: &mut [u64],
        keep_costs: bool,
        want_second: bool,
    ) {
        let keep_costs = keep_costs || g.lanes > 64;
        let groups = g.lanes / 8;
        let mut k = 0;
        while k < groups {
            // lanes is a multiple of 16: chunks of 8, 6, 4 or 2 vectors.
            let chunk = (groups - k).min(8);
            // SAFETY: same contract as this function's; k + chunk <= groups.
            unsafe {
                match chunk {
                    8 => chunk_costs::<8>(a, b, g, k * 8, partial, costs, best, keep_costs, want_second),
                    6 => chunk_costs::<6>(a, b, g, k * 8, partial, costs, best, keep_costs, want_second),
                    4 => chunk_costs::<4>(a, b, g, k * 8, partial, costs, best, keep_costs, want_second),
                    _ => chunk_costs::<2>(a, b, g, k * 8, partial, costs, best, keep_costs, want_second),
                }
            }
            k += chunk;
        }
    }

    /// One pass over the strip for candidates `k0 .. k0 + 8 C` (see the AVX2 twin: prefix sums
    /// over blocks in `partial`, each window the difference of two).
    #[target_feature(enable = "neon")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn chunk_costs<const C: usize>(
        a: &[u16],
        b: &[u16],
        g: &Geometry,
        k0: usize,
        partial: &mut [u16],
        costs: &mut [u16],
        best: &mut [u64],
        keep_costs: bool,
        want_second: bool,
    ) {
        let zero = vdupq_n_u16(0);
        let pa = a.as_ptr();
        // SAFETY: base + k0 is an index inside b (base <= band - 1, k0 < lanes).
        let pb0 = unsafe { b.as_ptr().offset(g.base + k0 as isize) };
        let pp = partial.as_mut_ptr();
        let mut acc = [zero; C];
        for (c, acc) in acc.iter().enumerate() {
            // SAFETY: partial holds (n_blocks + 1) * 64 values (caller's assert), C <= 8.
            unsafe { vst1q_u16(pp.add(c * 8), *acc) };
        }
        for j in 0..g.n_blocks {
            for i in j * g.bw..(j + 1) * g.bw {
                // SAFETY: i < n_blocks * bw <= band = a.len().
                let av = vdupq_n_u16(unsafe { *pa.add(i) });
                // SAFETY: the index base + step·i + k0 + 8 C - 1 lies in 0 ..= band + lanes - 2,
                // inside b (the caller asserts b.len() >= band + lanes - 1).
                let pb = unsafe { pb0.offset(g.step * i as isize) };
                for (c, acc) in acc.iter_mut().enumerate() {
                    // SAFETY: see above.
                    *acc = vabaq_u16(*acc, av, unsafe { vld1q_u16(pb.add(8 * c)) });
                }
            }
            for (c, acc) in acc.iter().enumerate() {
                // SAFETY: (j + 1) * C + c < (n_blocks + 1) * 8: inside partial.
                unsafe { vst1q_u16(pp.add(((j + 1) * C + c) * 8), *acc) };
            }
        }
        // SAFETY: reading 8 values from an 8-value array.
        let lane = unsafe { vld1q_u16(LANE.as_ptr()) };
        let mut index = [zero; C];
        let mut pad = [zero; C];
        for c in 0..C {
            index[c] = vaddq_u16(lane, vdupq_n_u16((k0 + 8 * c) as u16));
            // Lanes at or past `n` are padding: OR-ing u16::MAX keeps them from ever winning.
            pad[c] = vcgtq_u16(index[c], vdupq_n_u16((g.n - 1) as u16));
        }
        let fused = 8 * C == g.lanes;
        let span = g.per_window * C * 8;
        let step = g.block_step * C * 8;
        let pc = costs.as_mut_ptr();
        let none = vdupq_n_u16(u16::MAX);
        for (w, best) in best.iter_mut().enumerate().take(g.windows) {
            let mut sums = [zero; C];
            for (c, sum) in sums.iter_mut().enumerate() {
                // SAFETY: the prefix sums of window w lie at blocks w·block_step and
                // w·block_step + per_window <= n_blocks, inside partial.
                let (lo, hi) = unsafe {
                    (
                        vld1q_u16(pp.add(w * step + c * 8)),
                        vld1q_u16(pp.add(w * step + span + c * 8)),
                    )
                };
                *sum = vorrq_u16(vsubq_u16(hi, lo), pad[c]);
                if keep_costs {
                    // SAFETY: costs holds windows × lanes values (caller's assert).
                    unsafe { vst1q_u16(pc.add(w * g.lanes + k0 + 8 * c), *sum) };
                }
            }
            if fused {
                let mut m = sums[0];
                for sum in &sums[1..] {
                    m = vminq_u16(m, *sum);
                }
                let v = vminvq_u16(m);
                // The first candidate equal to the minimum: the smallest index among them.
                let vb = vdupq_n_u16(v);
                let mut first = none;
                for c in 0..C {
                    first = vminq_u16(first, vbslq_u16(vceqq_u16(sums[c], vb), index[c], none));
                }
                let idx = vminvq_u16(first);
                let second = want_second.then(|| {
                    // Mask the best and its neighbours (|k − idx| < 2), minimum again.
                    let vi = vdupq_n_u16(idx);
                    let mut m = none;
                    for c in 0..C {
                        let near = vcltq_u16(vabdq_u16(index[c], vi), vdupq_n_u16(2));
                        m = vminq_u16(m, vorrq_u16(sums[c], near));
                    }
                    let second = vminvq_u16(m);
                    (second != u16::MAX).then_some(second)
                });
                *best = Best::pack(idx as usize, v, second);
            }
        }
    }

    /// The NEON twin of `avx2::tile_costs`: 16 candidates per vector of bytes, absolute
    /// differences accumulated into 16-bit sums (`vabal`).
    #[target_feature(enable = "neon")]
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
        for k0 in (0..lanes).step_by(16) {
            for tc in 0..tiles_x {
                let mut lo = vdupq_n_u16(0);
                let mut hi = vdupq_n_u16(0);
                for r in 0..t {
                    let a = a_rows.as_ptr().wrapping_add(r * a_len);
                    let b = b_rows.as_ptr().wrapping_add(r * b_stride);
                    for i in tc * t..(tc + 1) * t {
                        // SAFETY: r < t and i < a_len: inside a_rows (caller's assert).
                        let av = vdupq_n_u8(unsafe { *a.add(i) });
                        // SAFETY: b_index(i) + k0 + 15 <= band + lanes - 2 < b_stride.
                        let bv = unsafe { vld1q_u8(b.add(b_index(i, band, reversed) + k0)) };
                        lo = vabal_u8(lo, vget_low_u8(av), vget_low_u8(bv));
                        hi = vabal_high_u8(hi, av, bv);
                    }
                }
                // SAFETY: tc * lanes + k0 + 16 <= tiles_x * lanes = out.len().
                unsafe {
                    let dst = out.as_mut_ptr().add(tc * lanes + k0);
                    vst1q_u16(dst, lo);
                    vst1q_u16(dst.add(8), hi);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The SIMD levels of this CPU, each compared with the scalar specification below.
    fn simd_levels() -> Vec<CpuLevel> {
        let levels: Vec<_> = CpuLevel::all_supported().into_iter().filter(|l| l.has_simd()).collect();
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            assert!(levels.contains(&CpuLevel::Avx2));
        }
        levels
    }

    #[test]
    fn sum_row_blocks_simd_equals_scalar() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let (width, height, stride) = (300, 40, 307);
        // Random pixels, and all 255 for the largest sums (16 rows: 4080).
        for saturated in [false, true] {
            let data: Vec<u8> = (0..stride * height)
                .map(|_| if saturated { 255 } else { rng.r#gen() })
                .collect();
            let view = LumaView::with_stride(&data, width, height, stride).unwrap();
            for len in [16, 17, 31, 32, 33, 47, 63, 64, 65, 201, 264, 300] {
                for x0 in [0, 3, width - len].into_iter().filter(|x0| x0 + len <= width) {
                    for rb in [1, 2, 3, 4, 5, 7, 16] {
                        let n_blocks = height / rb;
                        for reversed in [false, true] {
                            let run = |cpu| {
                                // A sentinel past the blocks catches stores out of place.
                                let mut out = vec![0xABCDu16; n_blocks * len + 40];
                                sum_row_blocks(cpu, &view, rb, n_blocks, x0, x0 + len, reversed, &mut out);
                                out
                            };
                            let spec = run(CpuLevel::Scalar);
                            assert!(spec[n_blocks * len..].iter().all(|&v| v == 0xABCD));
                            for cpu in simd_levels() {
                                assert_eq!(run(cpu), spec, "{cpu:?} len {len} x0 {x0} rb {rb} reversed {reversed}");
                            }
                        }
                    }
                }
            }
        }
    }

    /// The paper's profile: cells straight from the kernel's argmins, against `Selector::finish`.
    #[test]
    fn select_strip_fast_path_equals_finish() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        let (n, lanes) = (64, 64);
        // Past i32::MAX − 0xFFFF the vector version gives way to the scalar one.
        let big = (i32::MAX - 0xFFFF) as usize;
        for windows in [1, 7, 8, 9, 15, 16, 17, 47, 48] {
            for min_px in [0, 5, 1000, big, big + 1, i32::MAX as usize - 10, 1 << 40] {
                for pixels in [256.0f32, 1.0, 3.0, 91.0, 4096.0, 16_777_216.0] {
                    let sel = Selector {
                        min_px,
                        n,
                        subpixel: false,
                        confidence: None,
                        pixels,
                    };
                    let best: Vec<u64> = (0..windows)
                        .map(|w| {
                            // Extreme costs on the first windows, and a second cost on some.
                            let cost = match w {
                                0 => 0,
                                1 => u16::MAX,
                                _ => rng.r#gen(),
                            };
                            let second = rng.gen_bool(0.5).then(|| rng.gen_bool(0.5).then(|| rng.r#gen()));
                            Best::pack(rng.gen_range(0..n), cost, second)
                        })
                        .collect();
                    for cpu in std::iter::once(CpuLevel::Scalar).chain(simd_levels()) {
                        let mut costs = vec![0u16; windows * lanes];
                        let (mut shifts, mut cell_costs) = (vec![f32::NAN; windows], vec![f32::NAN; windows]);
                        let mut statuses = vec![CellStatus::Ambiguous; windows];
                        let mut out = CellsMut {
                            shifts: &mut shifts,
                            costs: &mut cell_costs,
                            statuses: &mut statuses,
                        };
                        select_strip_u16(cpu, &sel, &mut costs, lanes, &[], &best, &mut out);
                        for (w, &b) in best.iter().enumerate() {
                            let want = sel.finish(&costs[..n], Best::index(b), Best::cost(b), None, 0);
                            let what = format!("{cpu:?} windows {windows} min {min_px} pixels {pixels} window {w}");
                            assert_eq!(shifts[w].to_bits(), want.shift_px.to_bits(), "shift, {what}");
                            assert_eq!(cell_costs[w].to_bits(), want.cost.to_bits(), "cost, {what}");
                            assert_eq!(statuses[w], want.status, "status, {what}");
                        }
                    }
                }
            }
        }
    }
}
