//! The projection matcher: the paper's Structure from Linear Motion (§3.5).
//!
//! A vertical band of frame A is cut into horizontal strips (16 px tall, every 4 px); each strip
//! is projected to a 1-D signal by column sums (kept as integer sums, never rounded means);
//! windows of 16 samples every 4 px are compared with the same strip of frame B shifted by each
//! candidate `d` in the direction of motion; the cost is the mean absolute error and the shift is
//! its argmin.
//!
//! The work is organised so that nothing is summed twice: the frame is first summed in row
//! blocks of `gcd(strip_height, strip_stride)` rows, so each strip is a few additions of row
//! blocks, and frame B's projection is stored reversed for leftward motion, so that the
//! candidate shifts of one column are adjacent in memory and the SIMD kernel takes 16 of them at
//! once.

use crate::image::{LumaView, check_same_size};
use crate::kernels::{self, ProjectionGeometry, RowBlocks, gcd};
use crate::median::{MedianScratch, median_map};
use crate::params::{MAX_STRIP_HEIGHT, MatchConfig, ProjectionParams, SearchRange, check_param};
use crate::select::Selector;
use crate::shiftmap::{GridGeometry, ShiftMap};
use crate::{Direction, Error, Matcher};

/// Where a projection match reads in a frame of a given size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProjectionLayout {
    /// Band columns of frame A, `x0..x1`.
    pub band: (usize, usize),
    /// Columns of frame B the search reads.
    pub b_cols: (usize, usize),
    /// Number of strips.
    pub strips: usize,
    /// Number of windows per strip.
    pub windows: usize,
}

/// The paper's 1-D projection matcher, with its reusable buffers.
///
/// ```
/// use sflm_core::{LumaView, Matcher, MatchConfig, ProjectionMatcher, ProjectionParams, ShiftMap};
/// // A random texture moving 5 px leftward between frames.
/// let (w, h) = (120, 40);
/// let tex: Vec<u8> = (0..(w + 5) * h).map(|i| ((i * 2654435761usize) >> 13) as u8).collect();
/// let crop = |off: usize| -> Vec<u8> {
///     (0..h).flat_map(|y| tex[y * (w + 5) + off..y * (w + 5) + off + w].to_vec()).collect()
/// };
/// let (a, b) = (crop(0), crop(5)); // A(x) = B(x - 5): content moved 5 px to the left
/// let config = MatchConfig {
///     search: "0..15".parse()?,
///     band: sflm_core::Band { x0_px: None, width_px: 64 },
///     ..MatchConfig::default()
/// };
/// let mut matcher = ProjectionMatcher::new(ProjectionParams::default(), config)?;
/// let mut map = ShiftMap::new();
/// matcher.match_pair(&LumaView::new(&a, w, h)?, &LumaView::new(&b, w, h)?, &mut map)?;
/// assert!(map.iter().all(|c| c.shift_px == 5.0));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct ProjectionMatcher {
    params: ProjectionParams,
    config: MatchConfig,
    scratch: Scratch,
    median: MedianScratch,
}

/// Buffers reused from pair to pair.
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// Row-block column sums of frame A over the band (plus one column for the texture).
    blocks_a: Vec<u16>,
    /// Row-block column sums of frame B over the searched columns, reversed when leftward.
    blocks_b: Vec<u16>,
    /// One strip's projection of A.
    strip_a: Vec<u16>,
    /// One strip's projection of B, padded for the vector loads.
    strip_b: Vec<u16>,
    /// Prefix sums of |ΔA| along the strip (texture).
    texture_prefix: Vec<u32>,
    /// Texture sum of each window of the strip (empty without the confidence test).
    textures: Vec<u32>,
    /// Costs of one strip, `windows × lanes`.
    costs16: Vec<u16>,
    costs32: Vec<u32>,
    /// Prefix sums over blocks of the SIMD kernel.
    partial: Vec<u16>,
    /// Each window's argmin from the kernel (see `kernels::Best`).
    best: Vec<u64>,
    /// The buffers of the levels that match the whole band at once (AVX-512).
    batch: kernels::BatchScratch,
}

/// Candidate lanes rounded up to the SIMD width of the 16-bit kernel.
pub(crate) fn padded_lanes(n: usize) -> usize {
    n.div_ceil(16) * 16
}

impl ProjectionMatcher {
    /// A matcher for `params` and `config`; sizes that cannot work in any frame are refused here,
    /// the rest when a frame size is known.
    pub fn new(params: ProjectionParams, config: MatchConfig) -> Result<Self, Error> {
        check_param("strip_height", params.strip_height, 1, MAX_STRIP_HEIGHT)?;
        check_param("strip_stride", params.strip_stride, 1, usize::MAX)?;
        check_param("window", params.window, 1, usize::MAX)?;
        check_param("window_stride", params.window_stride, 1, usize::MAX)?;
        config.validate()?;
        Ok(Self {
            params,
            config,
            scratch: Scratch::default(),
            median: MedianScratch::default(),
        })
    }

    /// The strip and window sizes.
    pub fn params(&self) -> &ProjectionParams {
        &self.params
    }

    /// Where a match reads in a `width × height` frame, or why it cannot.
    pub fn layout(&self, width: usize, height: usize) -> Result<ProjectionLayout, Error> {
        let p = &self.params;
        check_param("strip_height", p.strip_height, 1, height)?;
        let (band, b_cols) = self.config.columns(width, "window", p.window)?;
        Ok(ProjectionLayout {
            band,
            b_cols,
            strips: (height - p.strip_height) / p.strip_stride + 1,
            windows: (band.1 - band.0 - p.window) / p.window_stride + 1,
        })
    }

    /// Whether the 16-bit SIMD kernel can hold this configuration's costs exactly.
    fn fits_u16(&self) -> bool {
        self.params.strip_height * self.params.window * 255 < u16::MAX as usize
    }
}

impl Matcher for ProjectionMatcher {
    fn grid(&self, width: usize, height: usize) -> Result<GridGeometry, Error> {
        let (l, p) = (self.layout(width, height)?, &self.params);
        let (footprint, pitch) = ((p.window, p.strip_height), (p.window_stride, p.strip_stride));
        Ok(GridGeometry::regular(l.windows, l.strips, l.band.0, footprint, pitch))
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
        let band = x1 - x0;
        let n = config.search.len();
        let cpu = config.cpu.clamp_to_supported();
        let lanes = padded_lanes(n);
        let rb = gcd(p.strip_height, p.strip_stride);
        let blocks_per_strip = p.strip_height / rb;
        let block_step = p.strip_stride / rb;
        let n_blocks = (layout.strips - 1) * block_step + blocks_per_strip;
        // One column past the band, when the frame has it, for the texture of the last window.
        let a_len = if x1 < width { band + 1 } else { band };
        let (bx0, bx1) = layout.b_cols;
        let b_len = bx1 - bx0;
        let reversed = config.direction == Direction::Leftward;
        let selector = Selector::new(&config, p.strip_height * p.window);
        let want_texture = config.refine.confidence.is_some();
        let simd = cpu.has_simd() && self.fits_u16();

        let windows = layout.windows;
        let g = ProjectionGeometry {
            band,
            a_len,
            b_len,
            reversed,
            n,
            lanes,
            window: p.window,
            window_stride: p.window_stride,
            windows,
            row_blocks_per_strip: blocks_per_strip,
            row_block_step: block_step,
        };
        let rows_a = RowBlocks {
            rows: rb,
            count: n_blocks,
            x0,
            x1: x0 + a_len,
            reversed: false,
        };
        let rows_b = RowBlocks {
            rows: rb,
            count: n_blocks,
            x0: bx0,
            x1: bx1,
            reversed,
        };

        let s = &mut self.scratch;
        s.blocks_a.resize(n_blocks * a_len, 0);
        s.blocks_b.resize(n_blocks * b_len, 0);
        kernels::sum_row_blocks(cpu, a, &rows_a, &mut s.blocks_a);
        kernels::sum_row_blocks(cpu, b, &rows_b, &mut s.blocks_b);
        s.strip_a.resize(a_len, 0);
        // Vector loads read up to `lanes - n` values past the last real shift: keep them zero.
        s.strip_b.resize(b_len + lanes - n, 0);
        s.strip_b[b_len..].fill(0);
        s.texture_prefix.resize(band + 1, 0);

        // A level that matches the whole band at once (AVX-512) does every strip itself; the
        // loop below is the per-strip one of the other levels.
        let batched = simd
            && kernels::projection_batches(
                cpu,
                &g,
                &selector,
                &s.blocks_a,
                &s.blocks_b,
                layout.strips,
                &mut s.batch,
                out,
            );
        if !batched {
            for strip in 0..layout.strips {
                let first = strip * block_step;
                if strip == 0 || block_step >= blocks_per_strip {
                    kernels::sum_blocks(cpu, &rows_a, &s.blocks_a, first, blocks_per_strip, &mut s.strip_a);
                    kernels::sum_blocks(cpu, &rows_b, &s.blocks_b, first, blocks_per_strip, &mut s.strip_b);
                } else {
                    // Overlapping strips: add the blocks that enter, subtract those that leave.
                    let add = first - block_step + blocks_per_strip..first + blocks_per_strip;
                    let sub = first - block_step..first;
                    kernels::slide_blocks(cpu, &rows_a, &s.blocks_a, add.clone(), sub.clone(), &mut s.strip_a);
                    kernels::slide_blocks(cpu, &rows_b, &s.blocks_b, add, sub, &mut s.strip_b);
                }
                s.textures.clear();
                if want_texture {
                    // |A[i+1] − A[i]| for i in the band (0 past the frame's last column), as prefix
                    // sums, so each window's texture is one difference.
                    let mut acc = 0u32;
                    s.texture_prefix[0] = 0;
                    for (i, (pre, (&x, &y))) in s.texture_prefix[1..]
                        .iter_mut()
                        .zip(s.strip_a.iter().zip(&s.strip_a[1..]))
                        .enumerate()
                    {
                        if i < band {
                            acc += x.abs_diff(y) as u32;
                        }
                        *pre = acc;
                    }
                    if a_len == band {
                        s.texture_prefix[band] = acc;
                    }
                    let prefix = &s.texture_prefix;
                    s.textures.extend((0..windows).map(|w| {
                        let q = w * p.window_stride;
                        prefix[q + p.window] - prefix[q]
                    }));
                }
                let mut cells = out.cells_mut(strip * windows..(strip + 1) * windows);
                if simd {
                    s.costs16.resize(windows * lanes, 0);
                    s.partial.resize((band / gcd(p.window, p.window_stride) + 1) * 64, 0);
                    s.best.resize(windows, 0);
                    kernels::projection_costs_u16(
                        cpu,
                        &g,
                        &s.strip_a[..band],
                        &s.strip_b,
                        &mut s.partial,
                        &mut s.costs16,
                        &mut s.best,
                        selector.subpixel || selector.needs_second(),
                        selector.needs_second(),
                    );
                    kernels::select_strip_u16(cpu, &selector, &mut s.costs16, lanes, &s.textures, &s.best, &mut cells);
                } else {
                    s.costs32.resize(windows * n, 0);
                    kernels::projection_costs_scalar(&g, &s.strip_a[..band], &s.strip_b, &mut s.costs32);
                    for w in 0..windows {
                        cells.set(
                            w,
                            selector
                                .select_scalar(&s.costs32[w * n..(w + 1) * n], s.textures.get(w).copied().unwrap_or(0)),
                        );
                    }
                }
            }
        }
        if config.refine.median {
            median_map(out, &mut self.median, cpu);
        }
        Ok(())
    }
}
