//! The matchers' kernels: the scalar specification, the SIMD versions, and the one place that
//! picks between them.
//!
//! Every function of this module takes the [`CpuLevel`] (clamped by the matcher to what the
//! CPU supports, cached once by [`CpuLevel::detect`]) and runs the version of that level; no
//! other module chooses an instruction set for the matchers' kernels, nor for the per-pixel
//! decision's box residuals and vegetation bins ([`tile_box`], [`vegetation_bins`]). (The
//! filters after matching — the 3×3 median, the canopy classification — keep their AVX2 twins
//! beside their scalar code in `median.rs` and `canopy.rs`; `pixel.rs` keeps the generic box
//! code for tiles whose columns leave the frame.) The files, by concern (as rav1e's
//! `src/asm/{x86,aarch64}/`):
//!
//! - `geometry.rs` — the sizes each kernel family reads (one type per family, see its table),
//!   the packed argmin [`Best`] and [`gcd`];
//! - `scalar.rs` — the specification, plain loops;
//! - `x86/avx2.rs` — AVX2: 16 candidate shifts per vector (32 for the block matcher's bytes);
//!   the per-pixel decision's tile residuals (two vectors of 16 column sums, `vpalignr` taps)
//!   and vegetation bins; the AVX-512 level runs these too, except the kernels below;
//! - `x86/avx512.rs` — AVX-512: the projection matcher's strips 32 at a time, transposed, a
//!   whole band per call ([`projection_batches`]) whenever the costs fit 16 bits; the per-pixel
//!   disparity's column and box sums (the scalar code compiled for 32-lane vectors); the
//!   per-pixel decision's tile residuals (32 column sums in one vector, two tile rows' taps per
//!   `vpermt2w`) and vegetation bins (16 divisions per vector);
//! - `aarch64/neon.rs` — NEON: the projection and tile costs, the per-pixel disparity's
//!   argmins and the per-pixel decision's tile residuals (the other families run the scalar
//!   code on aarch64, which LLVM vectorises for NEON, the baseline there);
//! - `tests.rs` — unit tests of each SIMD level against the scalar one.
//!
//! Every SIMD function has a scalar twin that defines its result: the unit tests here and the
//! equivalence tests of `tests/matchers.rs` (`simd_equivalence`) compare them bit for bit over
//! sizes with odd tails.

mod geometry;
mod scalar;

#[cfg(target_arch = "aarch64")]
mod aarch64;
#[cfg(target_arch = "x86_64")]
mod x86;

#[cfg(test)]
mod tests;

pub(crate) use geometry::{Best, DisparityGeometry, ProjectionGeometry, RowBlocks, TileGeometry, gcd};

use crate::image::LumaView;
use crate::select::Selector;
use crate::shiftmap::{Cell, CellsMut, ShiftMap};
use crate::simd::CpuLevel;

#[cfg(target_arch = "aarch64")]
use aarch64::neon;
#[cfg(target_arch = "x86_64")]
use x86::{avx2, avx512};

/// The projection costs of one strip in 32-bit sums, `costs[w * n + k]` (the scalar
/// specification, for configurations whose costs do not fit 16 bits).
pub(crate) fn projection_costs_scalar(g: &ProjectionGeometry, a: &[u16], b: &[u16], costs: &mut [u32]) {
    scalar::projection_costs(g, a, b, costs)
}

/// Projection costs of one strip in 16-bit lanes, `g.lanes` per window (a multiple of 16);
/// padded lanes hold `u16::MAX`. `a` holds the band's samples, `b` frame B's strip padded with
/// `lanes - n` values.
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
    g: &ProjectionGeometry,
    a: &[u16],
    b: &[u16],
    partial: &mut [u16],
    costs: &mut [u16],
    best: &mut [u64],
    keep_costs: bool,
    want_second: bool,
) {
    let (band, lanes, n, windows) = (a.len(), g.lanes, g.n, g.windows);
    assert!(band == g.band && lanes.is_multiple_of(16) && lanes >= n && lanes - n < 16);
    assert!(b.len() >= band + lanes - 1 && costs.len() >= windows * lanes && best.len() >= windows);
    assert!((windows - 1) * g.window_stride + g.window <= band);
    match cpu {
        #[cfg(target_arch = "aarch64")]
        CpuLevel::Neon => {
            let blocks = g.blocks();
            assert!(partial.len() >= (blocks.n_blocks + 1) * 64);
            // SAFETY: NEON is present (`cpu` is clamped to what the CPU supports) and the
            // asserts above bound every load and store the kernel makes.
            unsafe { neon::projection_costs(a, b, &blocks, partial, costs, best, keep_costs, want_second) }
        }
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            let blocks = g.blocks();
            assert!(partial.len() >= (blocks.n_blocks + 1) * 64);
            // SAFETY: AVX2 is present (`cpu` is clamped to what the CPU supports) and the
            // asserts above bound every load and store the kernel makes.
            unsafe { avx2::projection_costs(a, b, &blocks, partial, costs, best, keep_costs, want_second) }
        }
        _ => scalar::projection_costs_u16(g, a, b, costs, best, want_second),
    }
}

/// Scratch buffers of the levels that match a whole band at once ([`projection_batches`]).
#[derive(Debug, Clone, Default)]
pub(crate) struct BatchScratch {
    #[cfg(target_arch = "x86_64")]
    avx512: avx512::StripScratch,
}

/// Matches every strip of the band, `strips` of them, into `out`, when `cpu` has a kernel for
/// whole batches of strips (AVX-512: 32 strips per vector, see `x86/avx512.rs`); returns false,
/// having done nothing, when the caller must run the per-strip kernels instead. The caller
/// checks that the costs fit 16 bits; `blocks_a` and `blocks_b` are the frames' row blocks
/// (`g.a_len` and `g.b_len` values each, B's reversed when leftward).
#[allow(clippy::too_many_arguments)]
#[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))]
pub(crate) fn projection_batches(
    cpu: CpuLevel,
    g: &ProjectionGeometry,
    sel: &Selector,
    blocks_a: &[u16],
    blocks_b: &[u16],
    strips: usize,
    scratch: &mut BatchScratch,
    out: &mut ShiftMap,
) -> bool {
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx512 => {
            // AVX-512: 32 strips at a time, transposed (see `x86/avx512.rs`).
            let o = avx512::Output::new(sel);
            let s = &mut scratch.avx512;
            s.prepare(g);
            for s0 in (0..strips).step_by(avx512::LANES) {
                let count = (strips - s0).min(avx512::LANES);
                let mut cells = out.cells_mut(s0 * g.windows..(s0 + count) * g.windows);
                s.match_batch(g, blocks_a, blocks_b, s0, count, o, &mut cells);
            }
            true
        }
        _ => false,
    }
}

/// Column sums of every row block of `view` (see [`RowBlocks`]), block `k` into
/// `out[k * len .. (k + 1) * len]`, in column order or reversed; integer sums, identical at
/// every CPU level.
pub(crate) fn sum_row_blocks(cpu: CpuLevel, view: &LumaView<'_>, g: &RowBlocks, out: &mut [u16]) {
    let len = g.columns();
    assert!(g.count * g.rows <= view.height() && g.x1 <= view.width() && out.len() >= g.count * len);
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 if len >= 32 && g.rows <= 16 => {
            // SAFETY: AVX2 is present; the assert bounds every row read and every store.
            unsafe { avx2::sum_row_blocks32(view, g, out) }
        }
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 if len >= 16 && g.rows <= 16 => {
            // SAFETY: AVX2 is present; the assert bounds every row read and every store.
            unsafe { avx2::sum_row_blocks(view, g, out) }
        }
        _ => scalar::sum_row_blocks(view, g, out),
    }
}

/// Moves a strip's sum from one set of row blocks (`g.columns()` values each) to the next: adds
/// blocks `add`, subtracts blocks `sub` (see `scalar::slide_blocks`).
pub(crate) fn slide_blocks(
    cpu: CpuLevel,
    g: &RowBlocks,
    blocks: &[u16],
    add: std::ops::Range<usize>,
    sub: std::ops::Range<usize>,
    out: &mut [u16],
) {
    let len = g.columns();
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            // SAFETY: AVX2 is present; the function only compiles safe code for it.
            unsafe { avx2::slide_blocks(blocks, len, add, sub, out) }
        }
        _ => scalar::slide_blocks(blocks, len, add, sub, out),
    }
}

/// Adds `count` consecutive row blocks (`g.columns()` values each), starting at block `first`,
/// into `out`.
pub(crate) fn sum_blocks(cpu: CpuLevel, g: &RowBlocks, blocks: &[u16], first: usize, count: usize, out: &mut [u16]) {
    let len = g.columns();
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            // SAFETY: AVX2 is present; the function only compiles safe code for it.
            unsafe { avx2::sum_blocks(blocks, len, first, count, out) }
        }
        _ => scalar::sum_blocks(blocks, len, first, count, out),
    }
}

/// Tile costs of one row of tiles into `out` (`tiles_x × lanes`, lanes a multiple of 32; see
/// `scalar::tile_costs`).
///
/// # Panics
/// If the buffers are shorter than the layout needs (a bug in the caller, never input).
pub(crate) fn tile_costs(cpu: CpuLevel, g: &TileGeometry, a_rows: &[u8], b_rows: &[u8], out: &mut [u16]) {
    let (t, a_len, lanes) = (g.t, g.a_len, g.lanes);
    assert!(t <= 16 && a_len == g.tiles_x * t && a_len <= g.band && lanes.is_multiple_of(32) && lanes >= g.n);
    assert!(out.len() == g.tiles_x * lanes);
    assert!(a_rows.len() >= t * a_len && b_rows.len() >= t * g.b_stride && g.b_stride >= g.band + lanes - 1);
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            // SAFETY: AVX2 is present (`cpu` is clamped to what the CPU supports); the asserts
            // bound every load (b_index(i) + lanes - 1 < b_stride) and store.
            unsafe { avx2::tile_costs(g, a_rows, b_rows, out) }
        }
        #[cfg(target_arch = "aarch64")]
        CpuLevel::Neon => {
            // SAFETY: NEON is present; the asserts bound every load (b_index(i) + lanes - 1 <
            // b_stride) and store.
            unsafe { neon::tile_costs(g, a_rows, b_rows, out) }
        }
        _ => scalar::tile_costs(g, a_rows, b_rows, out),
    }
}

/// Block costs of the row of blocks starting at tile row `tr0`, from the tile costs (`costs` is
/// `cols × lanes`; see `scalar::block_costs`).
pub(crate) fn block_costs(cpu: CpuLevel, g: &TileGeometry, tiles: &[u16], tr0: usize, costs: &mut [u32]) {
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            // SAFETY: AVX2 is present; the function only compiles safe code for it.
            unsafe { avx2::block_costs(g, tiles, tr0, costs) }
        }
        _ => scalar::block_costs(g, tiles, tr0, costs),
    }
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
        _ => scalar::select_strip_u16(sel, costs, lanes, textures, out),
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
        _ => scalar::unpack_best(sel, best, out),
    }
}

/// Best cost among candidates at least two away from `best` (see [`crate::select`]).
fn second_u16(cpu: CpuLevel, costs: &mut [u16], n: usize, best: usize) -> Option<u16> {
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 | CpuLevel::Avx512 => {
            // SAFETY: AVX2 is present; `costs` holds whole 16-lane groups (the caller's assert).
            unsafe { avx2::second_u16(costs, n, best) }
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

/// Moves the per-pixel disparity's column sums down one row (see `scalar::disparity_columns`):
/// `add` and `sub` are (frame A's samples, frame B's row), `g.columns` and `g.b_len()` values.
///
/// # Panics
/// If the buffers are shorter than the layout needs (a bug in the caller, never input).
pub(crate) fn disparity_columns(
    cpu: CpuLevel,
    g: &DisparityGeometry,
    add: (&[u16], &[u16]),
    sub: Option<(&[u16], &[u16])>,
    cols: &mut [u16],
) {
    assert!(g.lanes.is_multiple_of(32) && g.n <= g.lanes && cols.len() >= g.columns * g.lanes);
    for (a, r) in std::iter::once(add).chain(sub) {
        assert!(a.len() >= g.columns && r.len() >= g.b_len());
    }
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx512 => {
            // SAFETY: AVX-512 F/BW are present; the function only compiles safe code for them.
            unsafe { avx512::disparity_columns(g, add, sub, cols) }
        }
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 => {
            // SAFETY: AVX2 is present; the function only compiles safe code for it.
            unsafe { avx2::disparity_columns(g, add, sub, cols) }
        }
        _ => scalar::disparity_columns(g, add, sub, cols),
    }
}

/// One row of the per-pixel disparity's box costs from its column sums (see
/// `scalar::disparity_boxes`), `g.pixels()` boxes of `g.lanes` costs.
///
/// # Panics
/// If the buffers are shorter than the layout needs (a bug in the caller, never input).
pub(crate) fn disparity_boxes(cpu: CpuLevel, g: &DisparityGeometry, cols: &[u16], costs: &mut [u16]) {
    assert!(g.columns > 2 * g.radius_x && cols.len() >= g.columns * g.lanes && costs.len() >= g.pixels() * g.lanes);
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx512 => {
            // SAFETY: AVX-512 F/BW are present; the function only compiles safe code for them.
            unsafe { avx512::disparity_boxes(g, cols, costs) }
        }
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 => {
            // SAFETY: AVX2 is present; the function only compiles safe code for it.
            unsafe { avx2::disparity_boxes(g, cols, costs) }
        }
        _ => scalar::disparity_boxes(g, cols, costs),
    }
}

/// Each box's argmin, packed as [`Best`] (with the best non-adjacent cost when `want_second`),
/// from one row of box costs; `pad` holds `g.lanes` values, 0 for the `g.n` real candidates and
/// `u16::MAX` for the padding (see `scalar::disparity_picks`).
///
/// # Panics
/// If the buffers are shorter than the layout needs (a bug in the caller, never input).
pub(crate) fn disparity_picks(
    cpu: CpuLevel,
    g: &DisparityGeometry,
    costs: &[u16],
    pad: &[u16],
    want_second: bool,
    best: &mut [u64],
) {
    assert!(g.n >= 1 && g.n <= g.lanes && g.lanes.is_multiple_of(32) && pad.len() >= g.lanes);
    assert!(costs.len() >= g.pixels() * g.lanes && best.len() >= g.pixels());
    match cpu {
        // The AVX2 kernel at the AVX-512 level too: one written with 32-lane vectors and mask
        // registers took twice as long on the AMD EPYC of docs/PERFORMANCE.md.
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx512 | CpuLevel::Avx2 => {
            // SAFETY: AVX2 is present (AVX-512 implies it); the asserts bound every load and store.
            unsafe { avx2::disparity_picks(g, costs, pad, want_second, best) }
        }
        #[cfg(target_arch = "aarch64")]
        CpuLevel::Neon => {
            // SAFETY: NEON is present; the asserts bound every load and store.
            unsafe { neon::disparity_picks(g, costs, pad, want_second, best) }
        }
        _ => scalar::disparity_picks(g, costs, want_second, best),
    }
}

/// Box residuals `Σ |A − B|` of one tile of the per-pixel decision (`pixel::tile_box`) by the
/// SIMD kernel of `cpu`, folded into `best` by minimum; false, having done nothing, at a level
/// without one (scalar), where the caller runs its generic code.
///
/// `a` and `b` start at the first of the 32 residual columns of the first row read, `stride_a`
/// and `stride_b` apart; `rows + 2·ry` rows are read, 32 bytes each, with horizontal box half
/// width `rx`: residual `(r, c)` of `best` sums columns `c .. c + 2·rx + 1` over rows
/// `r .. r + 2·ry + 1`. Every level gives the sums of the generic code, bit for bit.
///
/// # Panics
/// If a slice is shorter than the rows it must hold, `rows` is not `1 ..= 8`, or `rx` or `ry`
/// is above 7 (a bug in the caller, never input).
#[inline]
#[cfg_attr(not(any(target_arch = "x86_64", target_arch = "aarch64")), allow(unused_variables))]
pub(crate) fn tile_box(
    cpu: CpuLevel,
    (a, stride_a): (&[u8], usize),
    (b, stride_b): (&[u8], usize),
    rows: usize,
    (rx, ry): (usize, usize),
    best: &mut [[u16; 16]; 8],
) -> bool {
    // Each kernel asserts the slices' lengths (its safety contract); a radius past 7 would run
    // as 7.
    assert!((1..=8).contains(&rows) && rx <= 7 && ry <= 7);
    // The box's width a constant: the horizontal taps unrolled.
    macro_rules! by_radius {
        ($m:ident) => {
            match rx {
                0 => $m::tile_box::<0>(a, stride_a, b, stride_b, rows, ry, best),
                1 => $m::tile_box::<1>(a, stride_a, b, stride_b, rows, ry, best),
                2 => $m::tile_box::<2>(a, stride_a, b, stride_b, rows, ry, best),
                3 => $m::tile_box::<3>(a, stride_a, b, stride_b, rows, ry, best),
                4 => $m::tile_box::<4>(a, stride_a, b, stride_b, rows, ry, best),
                5 => $m::tile_box::<5>(a, stride_a, b, stride_b, rows, ry, best),
                6 => $m::tile_box::<6>(a, stride_a, b, stride_b, rows, ry, best),
                _ => $m::tile_box::<7>(a, stride_a, b, stride_b, rows, ry, best),
            }
        };
    }
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx512 => {
            // SAFETY: AVX-512 F/BW/VL are present (`cpu` is clamped to what the CPU supports);
            // the kernel asserts the rest of its contract (the slices' lengths).
            unsafe { by_radius!(avx512) };
            true
        }
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 => {
            // SAFETY: AVX2 is present; the kernel asserts the rest of its contract.
            unsafe { by_radius!(avx2) };
            true
        }
        #[cfg(target_arch = "aarch64")]
        CpuLevel::Neon => {
            // SAFETY: NEON is present; the kernel asserts the rest of its contract.
            unsafe { by_radius!(neon) };
            true
        }
        _ => false,
    }
}

/// The vegetation bins of a row of packed RGB (see `scalar::vegetation_bins`), as many as
/// `out` holds: `rgb` holds at least `3 · out.len()` bytes.
///
/// # Panics
/// If `rgb` is shorter than that (a bug in the caller, never input).
pub(crate) fn vegetation_bins(cpu: CpuLevel, rgb: &[u8], out: &mut [u16]) {
    assert!(rgb.len() >= 3 * out.len());
    match cpu {
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx512 => {
            // SAFETY: AVX-512 F/BW/VL and AVX2 are present; the kernel bounds its own loads.
            unsafe { avx512::vegetation_bins(rgb, out) }
        }
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 => {
            // SAFETY: AVX2 is present; the kernel bounds its own loads.
            unsafe { avx2::vegetation_bins(rgb, out) }
        }
        _ => scalar::vegetation_bins(rgb, out),
    }
}
