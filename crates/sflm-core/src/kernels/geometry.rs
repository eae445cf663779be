//! The sizes the kernels read: one type per kernel family, and the packed argmin they return.
//!
//! Every version of a family (scalar, AVX2, AVX-512, NEON) takes the same geometry, built once
//! by the matcher. The types live here rather than in `mod.rs` so that the SIMD files depend on
//! them and on the scalar specification, never on the module that dispatches to them.
//!
//! | family | geometry | kernels |
//! |---|---|---|
//! | row-block sums (projection) | [`RowBlocks`] | `sum_row_blocks`, `sum_blocks`, `slide_blocks` |
//! | projection costs | [`ProjectionGeometry`] (→ [`WindowBlocks`]) | `projection_costs_scalar`, `projection_costs_u16`, `projection_batches` |
//! | tile and block costs (block matcher) | [`TileGeometry`] | `tile_costs`, `block_costs` |
//! | selection | `crate::select::Selector` | `select_strip_u16`, `select_u32` |
//! | per-pixel disparity | [`DisparityGeometry`] | `disparity_columns`, `disparity_boxes`, `disparity_picks` |

/// Greatest common divisor: the row blocks of the projection matcher's strips, the sample
/// blocks of its windows, the block matcher's tiles.
pub(crate) fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// Index into frame B's strip of sample `i` of frame A at candidate 0: leftward strips of B are
/// stored reversed, so that the candidate shifts of one sample are adjacent in memory.
#[inline(always)]
pub(crate) fn b_index(i: usize, band: usize, reversed: bool) -> usize {
    if reversed { band - 1 - i } else { i }
}

/// Row blocks of one frame: `count` blocks of `rows` rows each, over columns `x0..x1`, stored
/// block after block (`columns()` values each), in column order or `reversed`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RowBlocks {
    /// Rows per block: `gcd(strip_height, strip_stride)`.
    pub rows: usize,
    /// Number of blocks, from the top of the frame.
    pub count: usize,
    /// First column summed.
    pub x0: usize,
    /// One past the last column summed.
    pub x1: usize,
    /// Columns stored right to left (frame B under leftward motion).
    pub reversed: bool,
}

impl RowBlocks {
    /// Values per block.
    pub fn columns(&self) -> usize {
        self.x1 - self.x0
    }
}

/// One band's projection match: the strips, their windows and the candidate shifts.
///
/// `a_len`, `b_len` and the row-block fields are read only by the levels that match a whole
/// band at once (AVX-512): unread on other architectures.
#[derive(Debug, Clone, Copy)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(crate) struct ProjectionGeometry {
    /// Samples of frame A's strip that windows cover.
    pub band: usize,
    /// Columns of frame A's row blocks: the band, plus the column past it when the frame has it
    /// (the texture of the last window reads it).
    pub a_len: usize,
    /// Columns of frame B's strip (reversed when leftward).
    pub b_len: usize,
    /// Frame B's strip is stored reversed (leftward motion).
    pub reversed: bool,
    /// Candidate shifts.
    pub n: usize,
    /// `n` rounded up to the 16-bit kernels' 16 lanes.
    pub lanes: usize,
    /// Samples per window.
    pub window: usize,
    /// Samples from one window to the next.
    pub window_stride: usize,
    /// Windows per strip.
    pub windows: usize,
    /// Strip `s` is the row blocks `s·row_block_step .. s·row_block_step + row_blocks_per_strip`.
    pub row_blocks_per_strip: usize,
    /// See `row_blocks_per_strip`.
    pub row_block_step: usize,
}

impl ProjectionGeometry {
    /// The block structure of the windows, as the SIMD cost kernels walk it.
    pub fn blocks(&self) -> WindowBlocks {
        let bw = gcd(self.window, self.window_stride);
        WindowBlocks {
            bw,
            n_blocks: ((self.windows - 1) * self.window_stride + self.window) / bw,
            per_window: self.window / bw,
            block_step: self.window_stride / bw,
            windows: self.windows,
            lanes: self.lanes,
            n: self.n,
            base: if self.reversed { self.band as isize - 1 } else { 0 },
            step: if self.reversed { -1 } else { 1 },
        }
    }
}

/// The windows of a strip cut in blocks, for the SIMD cost kernels: windows overlap, so
/// absolute differences are summed per block of `gcd(window, window_stride)` samples and each
/// window's cost is the difference of two prefix sums over blocks.
#[derive(Debug, Clone, Copy)]
pub(crate) struct WindowBlocks {
    /// Samples per block.
    pub bw: usize,
    /// Blocks the windows cover.
    pub n_blocks: usize,
    /// Blocks per window.
    pub per_window: usize,
    /// Blocks from one window to the next.
    pub block_step: usize,
    /// Windows per strip.
    pub windows: usize,
    /// Candidate lanes (a multiple of 16).
    pub lanes: usize,
    /// Real candidates.
    pub n: usize,
    /// Index into B of sample 0 at candidate 0, and its step per sample: leftward strips of B
    /// are stored reversed, so sample i of A meets B at band − 1 − i.
    pub base: isize,
    /// See `base`.
    pub step: isize,
}

/// The block matcher's tiles and blocks: `t × t` tiles of one row of tiles, blocks of
/// `per_block × per_block` tiles every `step` tiles.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TileGeometry {
    /// Tile side in pixels (at most 16, so that tile sums fit 16 bits).
    pub t: usize,
    /// Columns of frame A's prepared rows: `tiles_x · t`.
    pub a_len: usize,
    /// Row stride of frame B's prepared rows, padded for the vector loads.
    pub b_stride: usize,
    /// Columns of frame B's rows that hold pixels.
    pub band: usize,
    /// Frame B's rows are stored reversed (leftward motion).
    pub reversed: bool,
    /// Real candidates.
    pub n: usize,
    /// Candidate lanes: `n` rounded up to 32.
    pub lanes: usize,
    /// Tiles per row of tiles.
    pub tiles_x: usize,
    /// Tiles from one block to the next (`grid / t`).
    pub step: usize,
    /// Tiles per block side (`block / t`).
    pub per_block: usize,
    /// Blocks per row of blocks.
    pub cols: usize,
}

impl TileGeometry {
    /// The tiles of `cols` blocks of `per_block × per_block` tiles of side `t`, one every
    /// `step` tiles, over a band of `band` columns searched over `n` candidates (`reversed`
    /// for leftward motion): frame B's rows hold `band + n - 1` pixels (the search's columns,
    /// `crate::params::b_columns`), padded to the candidates rounded up to 32 lanes.
    pub fn new(t: usize, per_block: usize, step: usize, cols: usize, band: usize, n: usize, reversed: bool) -> Self {
        let lanes = n.div_ceil(32) * 32;
        let tiles_x = (cols - 1) * step + per_block;
        Self {
            t,
            a_len: tiles_x * t,
            b_stride: band + lanes - 1,
            band,
            reversed,
            n,
            lanes,
            tiles_x,
            step,
            per_block,
            cols,
        }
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

/// One row of the per-pixel disparity (`crate::disparity`): `columns` column sums of
/// `lanes` candidate shifts each (the first `n` real, the rest padding), boxed `2·radius_x + 1`
/// columns at a time into `pixels()` boxes of `lanes` costs.
///
/// Column `i` reads frame A's sample `a[i]` and frame B's candidates `r[columns - 1 - i ..][..lanes]`
/// (B is stored so that the candidate shifts of one column are adjacent and increasing).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct DisparityGeometry {
    /// Real candidate shifts.
    pub n: usize,
    /// Candidates per column and box, padded to a multiple of 32 (the widest vector, AVX-512's
    /// 32 × 16 bits), the same at every level.
    pub lanes: usize,
    /// Column sums per row.
    pub columns: usize,
    /// Half width of the box.
    pub radius_x: usize,
}

impl DisparityGeometry {
    /// Boxes per row: the columns less the box's overhang on both sides.
    pub fn pixels(&self) -> usize {
        self.columns - 2 * self.radius_x
    }

    /// Values of frame B's row that the column sums read.
    pub fn b_len(&self) -> usize {
        self.columns - 1 + self.lanes
    }
}
