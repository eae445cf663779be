//! The block matcher: the prototype's 2-D variant (paper §4.1).
//!
//! Square blocks (20×20 px) on a grid (10 px) inside the band are compared with frame B shifted
//! by each candidate, cost = 2-D mean absolute error, best shift = argmin; the same selection,
//! refinements and median as the projection matcher follow.
//!
//! Blocks overlap, so the work is done once per tile of `t × t` pixels, `t` the largest divisor
//! of `gcd(block, grid)` not above 16 (10 for the prototype's 20/10): each block's cost is the sum
//! of its `(block / t)²` tiles. Frame B's rows are stored reversed for leftward motion so that the
//! candidate shifts of one pixel are adjacent bytes; the SIMD kernel takes 32 at once.

use crate::image::{LumaView, check_same_size};
use crate::kernels::{self, TileGeometry, gcd};
use crate::median::{MedianScratch, median_map};
use crate::params::{BlockParams, MAX_BLOCK, MatchConfig, SearchRange, check_param};
use crate::select::Selector;
use crate::shiftmap::{GridGeometry, ShiftMap};
use crate::{Direction, Error, Matcher};

/// Where a block match reads in a frame of a given size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlockLayout {
    /// Band columns of frame A, `x0..x1`.
    pub band: (usize, usize),
    /// Columns of frame B the search reads.
    pub b_cols: (usize, usize),
    /// Blocks per row.
    pub cols: usize,
    /// Rows of blocks.
    pub rows: usize,
}

/// The 2-D block matcher, with its reusable buffers.
#[derive(Debug, Clone)]
pub struct BlockMatcher {
    params: BlockParams,
    config: MatchConfig,
    scratch: Scratch,
    median: MedianScratch,
}

#[derive(Debug, Clone, Default)]
struct Scratch {
    /// `t` rows of frame A over the tiled columns.
    a_rows: Vec<u8>,
    /// `t` rows of frame B over the searched columns (reversed when leftward), padded.
    b_rows: Vec<u8>,
    /// Tile costs, `tile_rows × tiles_x × lanes`.
    tiles: Vec<u16>,
    /// Tile texture sums, `tile_rows × tiles_x`.
    tile_texture: Vec<u32>,
    /// Costs of one row of blocks, `cols × lanes`.
    costs: Vec<u32>,
}

/// Tile side: the largest divisor of `gcd(block, grid)` whose tile sums fit 16 bits.
fn tile_side(block: usize, grid: usize) -> usize {
    let g = gcd(block, grid);
    (1..=g.min(16)).rev().find(|&t| g.is_multiple_of(t)).unwrap_or(1)
}

impl BlockMatcher {
    /// A matcher for `params` and `config`.
    pub fn new(params: BlockParams, config: MatchConfig) -> Result<Self, Error> {
        check_param("block", params.block, 1, MAX_BLOCK)?;
        check_param("grid", params.grid, 1, usize::MAX)?;
        config.validate()?;
        Ok(Self {
            params,
            config,
            scratch: Scratch::default(),
            median: MedianScratch::default(),
        })
    }

    /// The block size and grid pitch.
    pub fn params(&self) -> &BlockParams {
        &self.params
    }

    /// Where a match reads in a `width × height` frame, or why it cannot.
    pub fn layout(&self, width: usize, height: usize) -> Result<BlockLayout, Error> {
        let p = &self.params;
        check_param("block", p.block, 1, height)?;
        let (band, b_cols) = self.config.columns(width, "block", p.block)?;
        Ok(BlockLayout {
            band,
            b_cols,
            cols: (band.1 - band.0 - p.block) / p.grid + 1,
            rows: (height - p.block) / p.grid + 1,
        })
    }
}

impl Matcher for BlockMatcher {
    fn grid(&self, width: usize, height: usize) -> Result<GridGeometry, Error> {
        let (l, p) = (self.layout(width, height)?, &self.params);
        Ok(GridGeometry::regular(
            l.cols,
            l.rows,
            l.band.0,
            (p.block, p.block),
            (p.grid, p.grid),
        ))
    }

    fn config(&self) -> &MatchConfig {
        &self.config
    }

    fn set_search(&mut self, search: SearchRange) {
        self.config.search = search;
    }

    fn match_pair(&mut self, a: &LumaView<'_>, b: &LumaView<'_>, out: &mut ShiftMap) -> Result<(), Error> {
        check_same_size(a, b)?;
        let (width, height) = (a.width(), a.height());
        let layout = self.layout(width, height)?;
        out.reset(self.grid(width, height)?);

        let p = self.params;
        let config = self.config;
        let (x0, x1) = layout.band;
        let (bx0, bx1) = layout.b_cols;
        let b_len = bx1 - bx0;
        let t = tile_side(p.block, p.grid);
        let reversed = config.direction == Direction::Leftward;
        let g = TileGeometry::new(
            t,
            p.block / t,
            p.grid / t,
            layout.cols,
            x1 - x0,
            config.search.len(),
            reversed,
        );
        debug_assert_eq!(b_len, g.band + g.n - 1, "frame B's columns: the band and the search");
        let TileGeometry {
            a_len,
            b_stride,
            lanes,
            tiles_x,
            step,
            per_block,
            ..
        } = g;
        let tiles_y = (layout.rows - 1) * step + per_block;
        let cpu = config.cpu.clamp_to_supported();
        let want_texture = config.refine.confidence.is_some();
        let selector = Selector::new(&config, p.block * p.block);

        let s = &mut self.scratch;
        s.a_rows.resize(t * a_len, 0);
        s.b_rows.resize(t * b_stride, 0);
        s.tiles.resize(tiles_y * tiles_x * lanes, 0);
        s.tile_texture.resize(tiles_y * tiles_x, 0);
        for ty in 0..tiles_y {
            for r in 0..t {
                let y = ty * t + r;
                s.a_rows[r * a_len..(r + 1) * a_len].copy_from_slice(&a.row(y)[x0..x0 + a_len]);
                let dst = &mut s.b_rows[r * b_stride..(r + 1) * b_stride];
                let src = &b.row(y)[bx0..bx1];
                if reversed {
                    for (d, &v) in dst[..b_len].iter_mut().zip(src.iter().rev()) {
                        *d = v;
                    }
                } else {
                    dst[..b_len].copy_from_slice(src);
                }
                dst[b_len..].fill(0);
                if want_texture {
                    let row = a.row(y);
                    for tx in 0..tiles_x {
                        let c0 = x0 + tx * t;
                        let sum: u32 = (c0..c0 + t)
                            .map(|x| {
                                if x + 1 < width {
                                    row[x + 1].abs_diff(row[x]) as u32
                                } else {
                                    0
                                }
                            })
                            .sum();
                        if r == 0 {
                            s.tile_texture[ty * tiles_x + tx] = 0;
                        }
                        s.tile_texture[ty * tiles_x + tx] += sum;
                    }
                }
            }
            kernels::tile_costs(
                cpu,
                &g,
                &s.a_rows,
                &s.b_rows,
                &mut s.tiles[ty * tiles_x * lanes..(ty + 1) * tiles_x * lanes],
            );
        }

        s.costs.resize(layout.cols * lanes, 0);
        for row in 0..layout.rows {
            kernels::block_costs(cpu, &g, &s.tiles, row * step, &mut s.costs);
            for col in 0..layout.cols {
                let texture = if want_texture {
                    let mut sum = 0;
                    for dy in 0..per_block {
                        for dx in 0..per_block {
                            sum += s.tile_texture[(row * step + dy) * tiles_x + col * step + dx];
                        }
                    }
                    sum
                } else {
                    0
                };
                let cell = kernels::select_u32(cpu, &selector, &mut s.costs[col * lanes..(col + 1) * lanes], texture);
                out.cells_mut(row * layout.cols + col..row * layout.cols + col + 1)
                    .set(0, cell);
            }
        }
        if config.refine.median {
            median_map(out, &mut self.median, cpu);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tile_side_divides_block_and_grid() {
        assert_eq!(tile_side(20, 10), 10);
        assert_eq!(tile_side(16, 4), 4);
        assert_eq!(tile_side(15, 10), 5);
        assert_eq!(tile_side(64, 32), 16);
        assert_eq!(tile_side(7, 3), 1);
        assert_eq!(tile_side(40, 20), 10);
    }
}
