//! The scalar kernels: the specification every SIMD version must match bit for bit.
//!
//! Written as the obvious loops. Some are `#[inline(always)]` so that the AVX2 level can
//! compile them again with AVX2 enabled (`x86/avx2.rs`): integer sums in the same order, so the
//! same results at every level.

use super::geometry::{Best, DisparityGeometry, ProjectionGeometry, RowBlocks, TileGeometry, b_index};
use crate::image::LumaView;
use crate::select::Selector;
use crate::shiftmap::{CellStatus, CellsMut};

/// Projection costs: `costs[w * n + k] = Σ_i |a[p + i] − b[b_index(p + i) + k]|`, the obvious
/// triple loop over windows, shifts and samples (`a` holds the band's samples).
pub(crate) fn projection_costs(g: &ProjectionGeometry, a: &[u16], b: &[u16], costs: &mut [u32]) {
    let (band, n) = (a.len(), g.n);
    for w in 0..g.windows {
        let p = w * g.window_stride;
        for k in 0..n {
            let mut sum = 0u32;
            for i in p..p + g.window {
                sum += a[i].abs_diff(b[b_index(i, band, g.reversed) + k]) as u32;
            }
            costs[w * n + k] = sum;
        }
    }
}

/// Projection costs in 16-bit lanes (`g.lanes` per window, padded lanes `u16::MAX`), with each
/// window's argmin in `best` (see `super::projection_costs_u16`).
pub(crate) fn projection_costs_u16(
    g: &ProjectionGeometry,
    a: &[u16],
    b: &[u16],
    costs: &mut [u16],
    best: &mut [u64],
    want_second: bool,
) {
    let (band, lanes, n) = (a.len(), g.lanes, g.n);
    for w in 0..g.windows {
        let p = w * g.window_stride;
        for k in 0..lanes {
            costs[w * lanes + k] = if k < n {
                (p..p + g.window)
                    .map(|i| a[i].abs_diff(b[b_index(i, band, g.reversed) + k]))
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

/// Sums `rows` rows of `view` starting at `y0` over columns `x0..x1` into `out`, in column order
/// or reversed (the projection of one row block).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn sum_rows(view: &LumaView<'_>, y0: usize, rows: usize, x0: usize, x1: usize, reversed: bool, out: &mut [u16]) {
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

/// Column sums of every row block of `view` (see [`RowBlocks`]), block `k` into
/// `out[k * len .. (k + 1) * len]`.
pub(crate) fn sum_row_blocks(view: &LumaView<'_>, g: &RowBlocks, out: &mut [u16]) {
    let len = g.columns();
    for k in 0..g.count {
        sum_rows(
            view,
            k * g.rows,
            g.rows,
            g.x0,
            g.x1,
            g.reversed,
            &mut out[k * len..(k + 1) * len],
        );
    }
}

/// Adds `count` consecutive row blocks of `len` values, starting at block `first`, into `out`.
#[inline(always)]
pub(crate) fn sum_blocks(blocks: &[u16], len: usize, first: usize, count: usize, out: &mut [u16]) {
    out[..len].copy_from_slice(&blocks[first * len..(first + 1) * len]);
    for b in first + 1..first + count {
        for (o, &v) in out[..len].iter_mut().zip(&blocks[b * len..(b + 1) * len]) {
            *o += v;
        }
    }
}

/// Moves a strip's sum from one set of row blocks to the next: adds blocks `add`, subtracts
/// blocks `sub`. Wrapping 16-bit arithmetic is exact because every true sum is below 2^15.
#[inline(always)]
pub(crate) fn slide_blocks(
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

/// Tile costs: `out[tc * lanes + k] = Σ_rows Σ_cols |A − B shifted by candidate k|` over tile
/// `tc` of the `t` prepared rows; padded lanes are left at zero.
pub(crate) fn tile_costs(g: &TileGeometry, a_rows: &[u8], b_rows: &[u8], out: &mut [u16]) {
    let (t, a_len, lanes) = (g.t, g.a_len, g.lanes);
    for tc in 0..g.tiles_x {
        for k in 0..lanes {
            let mut sum = 0u16;
            if k < g.n {
                for r in 0..t {
                    let a = &a_rows[r * a_len..(r + 1) * a_len];
                    let b = &b_rows[r * g.b_stride..(r + 1) * g.b_stride];
                    for i in tc * t..(tc + 1) * t {
                        sum += a[i].abs_diff(b[b_index(i, g.band, g.reversed) + k]) as u16;
                    }
                }
            }
            out[tc * lanes + k] = sum;
        }
    }
}

/// Sums each block's tiles (row of blocks from tile row `tr0`) into 32-bit costs; padded lanes
/// become `u32::MAX`.
#[inline(always)]
pub(crate) fn block_costs(g: &TileGeometry, tiles: &[u16], tr0: usize, costs: &mut [u32]) {
    let lanes = g.lanes;
    for col in 0..g.cols {
        let acc = &mut costs[col * lanes..(col + 1) * lanes];
        acc.fill(0);
        for dy in 0..g.per_block {
            for dx in 0..g.per_block {
                let tile = ((tr0 + dy) * g.tiles_x + col * g.step + dx) * lanes;
                for (c, &v) in acc.iter_mut().zip(&tiles[tile..tile + lanes]) {
                    *c += v as u32;
                }
            }
        }
        acc[g.n..].fill(u32::MAX);
    }
}

/// Cells straight from the kernel's argmins, as [`Selector::finish`] makes them without
/// sub-pixel and confidence: shift `min_px + index`, cost `cost / pixels`, valid.
pub(crate) fn unpack_best(sel: &Selector, best: &[u64], out: &mut CellsMut<'_>) {
    for (s, &b) in out.shifts.iter_mut().zip(best) {
        *s = (sel.min_px + Best::index(b)) as f32;
    }
    for (c, &b) in out.costs.iter_mut().zip(best) {
        *c = Best::cost(b) as f32 / sel.pixels;
    }
    out.statuses.fill(CellStatus::Valid);
}

/// Every window's cell from its padded 16-bit costs (`lanes` per window).
pub(crate) fn select_strip_u16(sel: &Selector, costs: &[u16], lanes: usize, textures: &[u32], out: &mut CellsMut<'_>) {
    for w in 0..out.len() {
        out.set(
            w,
            sel.select_scalar(
                &costs[w * lanes..(w + 1) * lanes],
                textures.get(w).copied().unwrap_or(0),
            ),
        );
    }
}

/// Candidates per step of the per-pixel disparity's loops: the widest vector (AVX-512's 32 × 16
/// bits). Written as fixed-size arrays so that LLVM turns each step into whole vectors at every
/// level; `DisparityGeometry::lanes` is a multiple.
const STEP: usize = 32;

/// Column sums of the per-pixel disparity, moved down one row: adds row `add` (frame A's
/// samples, frame B's row), subtracts row `sub` when given;
/// `cols[i * lanes + k] += |a[i] − r[columns − 1 − i + k]|` in wrapping 16-bit arithmetic (the
/// true sums fit 16 bits, so wrapping gives them exactly in any order). The SIMD levels compile
/// this same code for their vectors.
#[inline(always)]
pub(crate) fn disparity_columns(
    g: &DisparityGeometry,
    add: (&[u16], &[u16]),
    sub: Option<(&[u16], &[u16])>,
    cols: &mut [u16],
) {
    let (lanes, columns) = (g.lanes, g.columns);
    let cols = cols[..columns * lanes].chunks_exact_mut(lanes);
    // Frame B's candidates for column i, a step at a time.
    fn steps(r: &[u16], from: usize, lanes: usize) -> std::slice::Iter<'_, [u16; STEP]> {
        r[from..][..lanes].as_chunks::<STEP>().0.iter()
    }
    let candidates = |r, i: usize| steps(r, columns - 1 - i, lanes);
    match sub {
        Some((sa, sr)) => {
            for (i, col) in cols.enumerate() {
                let (x, s) = (add.0[i], sa[i]);
                let steps = col.as_chunks_mut::<STEP>().0.iter_mut();
                for ((c, r), q) in steps.zip(candidates(add.1, i)).zip(candidates(sr, i)) {
                    for k in 0..STEP {
                        c[k] = c[k].wrapping_add(x.abs_diff(r[k])).wrapping_sub(s.abs_diff(q[k]));
                    }
                }
            }
        }
        None => {
            for (i, col) in cols.enumerate() {
                let x = add.0[i];
                for (c, r) in col.as_chunks_mut::<STEP>().0.iter_mut().zip(candidates(add.1, i)) {
                    for k in 0..STEP {
                        c[k] = c[k].wrapping_add(x.abs_diff(r[k]));
                    }
                }
            }
        }
    }
}

/// Box costs of one row: `costs[p * lanes + k] = Σ_{i = p}^{p + 2·radius_x} cols[i * lanes + k]`
/// for every box `p < g.pixels()`, each from the one before (wrapping 16-bit sums), a step of
/// candidates at a time so that the running sum stays in registers. Compiled again by the SIMD
/// levels, as [`disparity_columns`].
#[inline(always)]
pub(crate) fn disparity_boxes(g: &DisparityGeometry, cols: &[u16], costs: &mut [u16]) {
    let (lanes, width, pixels) = (g.lanes, 2 * g.radius_x + 1, g.pixels());
    let (cols, costs) = (&cols[..g.columns * lanes], &mut costs[..pixels * lanes]);
    for j in (0..lanes).step_by(STEP) {
        let step = |col: &[u16]| -> [u16; STEP] { col[j..j + STEP].try_into().expect("a whole step") };
        let mut sum = [0u16; STEP];
        for col in cols.chunks_exact(lanes).take(width) {
            let v = step(col);
            for k in 0..STEP {
                sum[k] = sum[k].wrapping_add(v[k]);
            }
        }
        costs[j..j + STEP].copy_from_slice(&sum);
        let enter = cols.chunks_exact(lanes).skip(width);
        let leave = cols.chunks_exact(lanes);
        for ((out, e), l) in costs.chunks_exact_mut(lanes).skip(1).zip(enter).zip(leave) {
            let (e, l) = (step(e), step(l));
            for k in 0..STEP {
                sum[k] = sum[k].wrapping_add(e[k]).wrapping_sub(l[k]);
            }
            out[j..j + STEP].copy_from_slice(&sum);
        }
    }
}

/// Each box's argmin (the first minimum), packed as [`Best`] with the least cost two or more
/// candidates away from it when `want_second`; only the first `g.n` lanes of each box count.
pub(crate) fn disparity_picks(g: &DisparityGeometry, costs: &[u16], want_second: bool, best: &mut [u64]) {
    for (p, out) in best[..g.pixels()].iter_mut().enumerate() {
        let costs = &costs[p * g.lanes..][..g.n];
        let (index, cost) = crate::select::argmin(costs);
        let second = want_second.then(|| crate::select::second_non_adjacent(costs, index));
        *out = Best::pack(index, cost, second);
    }
}

/// The vegetation bins of a row of packed RGB, `out[i] = ⌊384·g / (r + g + b)⌋` of pixel `i`
/// (`VegetationIndex::bin`), as many as `out` holds.
///
/// Without the bin's branch, so that the AVX-512 and AVX2 twins compute the same: a black pixel
/// has g = 0, and 0 / 1 is its bin 0. Both operands are integers below 2^24, exact in f32, and
/// the division is correctly rounded at every level; the conversion truncates.
#[inline(always)]
pub(crate) fn vegetation_bins(rgb: &[u8], out: &mut [u16]) {
    for (o, p) in out.iter_mut().zip(rgb.chunks_exact(3)) {
        let (r, g, b) = (p[0] as u32, p[1] as u32, p[2] as u32);
        *o = ((384 * g) as f32 / (r + g + b).max(1) as f32) as u16;
    }
}
