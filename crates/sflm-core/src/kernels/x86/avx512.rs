//! The projection matcher on AVX-512: 32 strips per vector.
//!
//! The AVX2 kernel (`avx2.rs`) puts 16 candidate shifts of one strip in a vector: each
//! sample of frame A is broadcast, the loads of frame B start at every 2-byte offset (half of
//! them split a cache line) and each window's argmin is a horizontal search. Here the strips
//! are transposed instead. Lane `t` of every vector is strip `s0 + t` of a batch of 32, so:
//!
//! - a sample of A is one aligned load, and so is each row of frame B's strip;
//! - each window's argmin is kept lane by lane as the candidates go by, with a compare into a
//!   mask register and a masked move. There is no horizontal step at all. When the cells need
//!   more (the sub-pixel parabola, the uniqueness test), the same pass keeps the costs on
//!   either side of the best and the least cost two or more candidates away from it (see
//!   [`track`]), and the texture of A's strips is summed per window.
//!
//! The strips of a batch are summed in rows from the frame's row blocks, as in the AVX2 path
//! (each from the one before: the blocks that enter added, those that leave subtracted), then
//! transposed 32 × 32 at a time; each window's best cost and index are transposed back the
//! same way and written to the cells strip by strip. The costs are the same integer sums as
//! the scalar specification, and a strictly smaller cost is needed to replace the best, so the
//! first minimum wins ties. The shift maps are bit-identical (`tests/matchers.rs`).
//!
//! The cells are finished as `Selector::finish` does, lane by lane with the same float
//! operations in the same order. Every profile runs here when the costs fit 16 bits (the
//! paper's sizes do); larger strips and windows stay on the 32-bit kernels.
//!
//! [`StripScratch::match_batch`] is the safe driver, called only from `kernels::projection_batches`
//! at the AVX-512 level; the `unsafe` functions below it hold the intrinsics.
//!
//! After the projection matcher: the per-pixel disparity's sums (the scalar code compiled for
//! AVX-512), and the per-pixel decision's tile residuals ([`tile_box`], 32 column sums in one
//! vector) and vegetation bins ([`vegetation_bins`]), dispatched from `kernels::tile_box` and
//! `kernels::vegetation_bins`.

use std::arch::x86_64::*;

use crate::kernels::geometry::{DisparityGeometry, ProjectionGeometry, WindowBlocks, gcd};
use crate::kernels::scalar;
use crate::select::Selector;
use crate::shiftmap::{CellStatus, CellsMut};

const _: () =
    assert!(CellStatus::Valid as u8 == 0 && CellStatus::LowTexture as u8 == 1 && CellStatus::Ambiguous as u8 == 2);

/// Strips per batch: the lanes of a 512-bit vector of `u16`.
pub(in crate::kernels) const LANES: usize = 32;

/// One vector of 32 `u16`, aligned for 64-byte loads.
#[repr(C, align(64))]
#[derive(Debug, Clone, Copy, Default)]
struct Lanes([u16; LANES]);

/// Buffers reused from pair to pair.
#[derive(Debug, Clone, Default)]
pub(in crate::kernels) struct StripScratch {
    /// One batch of A's strips in rows (32 rows of `stage_len` values); row 31 stays for the
    /// next batch's first strip.
    stage_a: Vec<Lanes>,
    /// The same for B.
    stage_b: Vec<Lanes>,
    /// Row length of the stages, in vectors.
    stage_len: usize,
    /// A batch's strips of A, transposed: one vector per sample.
    at: Vec<Lanes>,
    /// A batch's strips of B, transposed: one vector per column of B's strip.
    bt: Vec<Lanes>,
    /// Prefix sums of the last `per_window + 1` blocks, one vector per candidate of a chunk.
    ring: Vec<Lanes>,
    /// Each window's running argmin, `fields` vectors per window (see [`track`]); the windows
    /// are rounded up to whole tiles of 32 for the transposition.
    track: Vec<Lanes>,
    /// Per window, the lanes whose best was set by the last candidate seen.
    just_set: Vec<u32>,
    /// Prefix sums of the texture of A's strips, one vector per sample, and each window's sum.
    texture_prefix: Vec<Lanes>,
    texture: Vec<Lanes>,
    /// The fields the cells need, transposed to strip-major order: field `f`, tile `q` of 32
    /// windows, strip `t` at vector `(f·tiles + q)·32 + t` holds windows `q·32 .. q·32 + 32`.
    by_strip: Vec<Lanes>,
}

/// The fields of a window's running argmin in `StripScratch::track`: the first two for the
/// argmin alone, all of them when the sub-pixel parabola or the uniqueness test needs more.
mod track {
    /// Best cost so far.
    pub const BEST: usize = 0;
    /// Its candidate index.
    pub const INDEX: usize = 1;
    /// The cost of the candidate before the best (the parabola's left point).
    pub const BEFORE: usize = 2;
    /// The cost of the candidate after the best (its right point).
    pub const AFTER: usize = 3;
    /// The least cost at least two candidates below the best; after the last candidate, the
    /// best non-adjacent cost (this and `ABOVE` merged).
    pub const BELOW: usize = 4;
    /// The least cost at least two candidates above the best.
    pub const ABOVE: usize = 5;
    /// The least cost of all candidates up to the last one seen, and up to the one before it.
    pub const PREFIX1: usize = 6;
    pub const PREFIX2: usize = 7;
    /// The cost of the last candidate seen.
    pub const PREV: usize = 8;
    /// Fields of the argmin alone, and of the full state.
    pub const ARGMIN: usize = 2;
    pub const ALL: usize = 9;
}

/// Tiles of 32 windows, for the transposition.
fn window_tiles(g: &ProjectionGeometry) -> usize {
    g.windows.div_ceil(LANES)
}

/// How a window's argmin becomes a cell: `Selector::finish`, lane by lane.
#[derive(Debug, Clone, Copy)]
pub(in crate::kernels) struct Output {
    /// Shift of candidate 0.
    pub min_px: u32,
    /// Number of candidates.
    pub n: usize,
    /// Pixels per cell, turning cost sums into means.
    pub pixels: f32,
    /// The parabola through the best cost and its two neighbours.
    pub subpixel: bool,
    /// The texture test's least texture sum (`min_texture · pixels`), when the test is on.
    pub min_texture_sum: Option<f32>,
    /// The uniqueness test's ratio, when below 1 (else the test is off).
    pub uniqueness: Option<f32>,
}

impl Output {
    /// The output of `sel`'s cells.
    pub fn new(sel: &Selector) -> Self {
        Self {
            min_px: sel.min_px as u32,
            n: sel.n,
            pixels: sel.pixels,
            subpixel: sel.subpixel,
            min_texture_sum: sel.confidence.map(|c| c.min_texture * sel.pixels),
            uniqueness: sel
                .needs_second()
                .then(|| sel.confidence.map(|c| c.max_uniqueness_ratio))
                .flatten(),
        }
    }

    /// Whether the cells need more than the argmin.
    fn full(&self) -> bool {
        self.subpixel || self.uniqueness.is_some()
    }
}

impl StripScratch {
    /// Sizes the buffers for `g` (row blocks of A `g.a_len` values long, `>= band`).
    pub fn prepare(&mut self, g: &ProjectionGeometry) {
        let a_len = g.a_len;
        assert!(a_len >= g.band);
        self.stage_len = a_len.max(g.b_len).div_ceil(LANES);
        self.stage_a.resize(LANES * self.stage_len, Lanes::default());
        self.stage_b.resize(LANES * self.stage_len, Lanes::default());
        self.at.resize(a_len.div_ceil(LANES) * LANES, Lanes::default());
        self.bt.resize(g.b_len.div_ceil(LANES) * LANES, Lanes::default());
        let bw = gcd(g.window, g.window_stride);
        self.ring.resize((g.window / bw + 1) * 16, Lanes::default());
        // Whole tiles of 32 windows, for the transposition (rows past the last window are never
        // read back).
        let tiled = window_tiles(g) * LANES;
        self.track.resize(tiled * track::ALL, Lanes::default());
        self.just_set.resize(tiled, 0);
        self.texture.resize(tiled, Lanes::default());
        self.texture_prefix.resize(a_len + 1, Lanes::default());
        self.by_strip.resize(6 * tiled, Lanes::default());
    }

    /// Sums strips `s0 .. s0 + strips` of one frame from its row blocks (`len` values each)
    /// into the rows of `stage`, and transposes their first `used` columns into `dst`.
    #[allow(clippy::too_many_arguments)]
    fn stage_strips(
        g: &ProjectionGeometry,
        blocks: &[u16],
        len: usize,
        used: usize,
        s0: usize,
        strips: usize,
        stage: &mut [Lanes],
        stage_len: usize,
        dst: &mut [Lanes],
    ) {
        let (bps, step) = (g.row_blocks_per_strip, g.row_block_step);
        assert!(len <= stage_len * LANES && used <= len && stage.len() >= LANES * stage_len);
        assert!(blocks.len() >= ((s0 + strips - 1) * step + bps) * len && dst.len() >= used.div_ceil(LANES) * LANES);
        let row_ptr = |stage: &mut [Lanes], t: usize| stage[t * stage_len..].as_mut_ptr() as *mut u16;
        for t in 0..strips {
            let s = s0 + t;
            let first = s * step;
            let (from, add, sub) = if s == 0 || step >= bps {
                (None, first..first + bps, 0..0)
            } else {
                // The strip before, in the row before (row 31 for a batch's first strip).
                let prev = (t + LANES - 1) % LANES;
                (Some(prev), first - step + bps..first + bps, first - step..first)
            };
            let dst_row = row_ptr(stage, t);
            let src_row = from.map(|prev| row_ptr(stage, prev) as *const u16);
            // SAFETY: AVX-512 is present (the caller's level). Rows t and prev of the stage hold
            // stage_len · 32 >= len values, and every block read is below
            // (s0 + strips − 1)·step + bps (asserted above), `len` values each.
            unsafe { slide_row(src_row, blocks.as_ptr(), len, add, sub, dst_row) };
        }
        for tile in 0..used.div_ceil(LANES) {
            let cols = (used - tile * LANES).min(LANES);
            // SAFETY: AVX-512 is present; rows 0..32 of the stage hold columns tile·32 .. +cols
            // (<= len <= stage_len·32), and dst holds rows tile·32 .. +32 (asserted above).
            unsafe {
                transpose_tile(
                    (stage.as_ptr() as *const u16).add(tile * LANES),
                    stage_len * LANES,
                    cols,
                    dst[tile * LANES..].as_mut_ptr(),
                )
            }
        }
    }

    /// Transposes one vector per window (window `w` at `src[w·every]`, `tiles` tiles of 32
    /// windows) into strip-major order in `dst`: strip `t` of tile `q` at `dst[q·32 + t]`.
    fn transpose_back(src: &[Lanes], every: usize, tiles: usize, dst: &mut [Lanes]) {
        assert!(src.len() > (tiles * LANES - 1) * every && dst.len() >= tiles * LANES);
        for tile in 0..tiles {
            // SAFETY: AVX-512 is present (the caller's level); the tile's 32 windows lie in `src`
            // (`every` vectors apart) and its 32 output vectors in `dst` (asserted).
            unsafe {
                transpose_tile(
                    src[tile * LANES * every..].as_ptr() as *const u16,
                    every * LANES,
                    LANES,
                    dst[tile * LANES..].as_mut_ptr(),
                )
            }
        }
    }

    /// Matches strips `s0 .. s0 + strips` (`strips <= 32`) into `out` (`strips × windows`
    /// cells), after [`StripScratch::prepare`].
    #[allow(clippy::too_many_arguments)]
    pub fn match_batch(
        &mut self,
        g: &ProjectionGeometry,
        blocks_a: &[u16],
        blocks_b: &[u16],
        s0: usize,
        strips: usize,
        o: Output,
        out: &mut CellsMut<'_>,
    ) {
        let sl = self.stage_len;
        let a_len = g.a_len;
        // A's strips with the column past the band, when the frame has it: the texture of the
        // last window reads it.
        let a_used = if o.min_texture_sum.is_some() { a_len } else { g.band };
        Self::stage_strips(
            g,
            blocks_a,
            a_len,
            a_used,
            s0,
            strips,
            &mut self.stage_a,
            sl,
            &mut self.at,
        );
        Self::stage_strips(
            g,
            blocks_b,
            g.b_len,
            g.b_len,
            s0,
            strips,
            &mut self.stage_b,
            sl,
            &mut self.bt,
        );
        let geo = g.blocks();
        let (bw, per_window, n_blocks) = (geo.bw, geo.per_window, geo.n_blocks);
        let tiles = window_tiles(g);
        let full = o.full();
        let fields = if full { track::ALL } else { track::ARGMIN };
        assert!(strips <= LANES && out.len() == strips * g.windows);
        assert!(n_blocks * bw <= g.band && g.band <= self.at.len());
        // The farthest column read is (band − 1) + (n − 1) (sample band − 1 forward, sample 0
        // reversed): B's strip must hold it.
        assert!(g.b_len + 1 >= g.band + g.n && g.b_len <= self.bt.len());
        assert!(self.ring.len() >= (per_window + 1) * 16 && self.track.len() >= tiles * LANES * fields);
        assert!(self.just_set.len() >= g.windows && self.by_strip.len() >= 6 * tiles * LANES);
        let mut k0 = 0;
        while k0 < g.n {
            // The full state takes eleven registers: half the candidates per pass, so the
            // accumulators and the state fit in the 32.
            let widest = if full { 8 } else { 16 };
            let chunk = [16, 8, 4, 2, 1]
                .into_iter()
                .find(|&c| c <= widest && c <= g.n - k0)
                .unwrap_or(1);
            // SAFETY: AVX-512 is present; the asserts above bound every read of `at` (samples <
            // n_blocks·bw <= band), `bt` (columns <= band + n − 2 < b_len) and `ring`
            // ((per_window + 1) slots of up to 16 vectors), and the window loop stays below
            // `windows` (`fields` vectors each in `track`).
            unsafe {
                let (at, bt, ring, tr, js) = (&self.at, &self.bt, &mut self.ring, &mut self.track, &mut self.just_set);
                match (chunk, full) {
                    (16, _) => chunk_costs::<16, false>(at, bt, &geo, k0, ring, tr, js),
                    (8, false) => chunk_costs::<8, false>(at, bt, &geo, k0, ring, tr, js),
                    (4, false) => chunk_costs::<4, false>(at, bt, &geo, k0, ring, tr, js),
                    (2, false) => chunk_costs::<2, false>(at, bt, &geo, k0, ring, tr, js),
                    (_, false) => chunk_costs::<1, false>(at, bt, &geo, k0, ring, tr, js),
                    (8, true) => chunk_costs::<8, true>(at, bt, &geo, k0, ring, tr, js),
                    (4, true) => chunk_costs::<4, true>(at, bt, &geo, k0, ring, tr, js),
                    (2, true) => chunk_costs::<2, true>(at, bt, &geo, k0, ring, tr, js),
                    (_, true) => chunk_costs::<1, true>(at, bt, &geo, k0, ring, tr, js),
                }
            }
            k0 += chunk;
        }
        if full {
            for w in 0..g.windows {
                let f = &mut self.track[w * fields..(w + 1) * fields];
                // SAFETY: AVX-512 is present; two vectors of the window's state.
                unsafe { min_into(f, track::BELOW, track::ABOVE) };
            }
        }
        if o.min_texture_sum.is_some() {
            // SAFETY: AVX-512 is present; `at` holds a_used samples, the prefix a_len + 1
            // vectors and the windows (q + window <= band) their texture (prepare).
            unsafe {
                textures(
                    &self.at[..a_used],
                    g.band,
                    g.window,
                    g.window_stride,
                    &mut self.texture_prefix,
                    &mut self.texture[..g.windows],
                )
            }
        }
        // The fields the cells need, transposed back to strips into the slots `to_cells` reads:
        // best and index, with the full state before, after and the second cost (slot = field),
        // and the texture in slot 5.
        let used = if full { track::BELOW + 1 } else { track::ARGMIN };
        for field in 0..used {
            let dst = &mut self.by_strip[field * tiles * LANES..];
            Self::transpose_back(&self.track[field..], fields, tiles, dst);
        }
        if o.min_texture_sum.is_some() {
            Self::transpose_back(&self.texture, 1, tiles, &mut self.by_strip[5 * tiles * LANES..]);
        }
        assert!(
            out.shifts.len() == strips * g.windows
                && out.costs.len() == strips * g.windows
                && out.statuses.len() == strips * g.windows
        );
        for t in 0..strips {
            // SAFETY: AVX-512 is present; strip t's vectors are in `by_strip` and its `windows`
            // cells in `out` (asserted); `CellStatus` is a `u8` (0 valid, 1 low texture, 2
            // ambiguous).
            unsafe {
                to_cells(
                    &self.by_strip,
                    tiles,
                    t,
                    g.windows,
                    o,
                    out.shifts[t * g.windows..].as_mut_ptr(),
                    out.costs[t * g.windows..].as_mut_ptr(),
                    out.statuses[t * g.windows..].as_mut_ptr() as *mut u8,
                )
            }
        }
    }
}

/// Transposes the first `cols` (<= 32) columns of the 32 rows at `src` (`stride` values
/// apart) into `dst[..32]`: `dst[c].0[t] = src[t·stride + c]` (rows `c >= cols` of `dst`
/// get zeros).
///
/// Five butterfly stages: at stage `h` (16, 8, 4, 2, 1) rows `r` and `r + h` (bit `h` of `r`
/// clear) swap the halves whose column has bit `h` set in one and clear in the other, which
/// exchanges bit `h` of the row and column of every element. After the first stage the two
/// halves of the tile are independent: each is finished in 16 registers, without spills.
///
/// # Safety
/// AVX-512F/BW present; `cols` values of each of the 32 rows inside `src`; 32 vectors at `dst`.
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn transpose_tile(src: *const u16, stride: usize, cols: usize, dst: *mut Lanes) {
    let mask = if cols >= LANES { u32::MAX } else { (1u32 << cols) - 1 };
    const EVEN_PAIRS: [i64; 8] = [0, 1, 8, 9, 4, 5, 12, 13];
    const ODD_PAIRS: [i64; 8] = [2, 3, 10, 11, 6, 7, 14, 15];
    // SAFETY: reading 8 values from 8-value arrays.
    let (even, odd) = unsafe {
        (
            _mm512_loadu_si512(EVEN_PAIRS.as_ptr() as *const _),
            _mm512_loadu_si512(ODD_PAIRS.as_ptr() as *const _),
        )
    };
    for half in 0..2 {
        let mut r = [_mm512_setzero_si512(); 16];
        for (t, r) in r.iter_mut().enumerate() {
            // SAFETY: the caller's contract: `cols` values of rows t and t + 16 (masked loads).
            let (x, y) = unsafe {
                (
                    _mm512_maskz_loadu_epi16(mask, src.add(t * stride) as *const i16),
                    _mm512_maskz_loadu_epi16(mask, src.add((t + 16) * stride) as *const i16),
                )
            };
            // Stage 16: the low halves of the columns in the first 16 rows, the high ones in the last.
            *r = if half == 0 {
                _mm512_shuffle_i64x2::<0b01_00_01_00>(x, y)
            } else {
                _mm512_shuffle_i64x2::<0b11_10_11_10>(x, y)
            };
        }
        for t in (0..16).filter(|t| t & 8 == 0) {
            let (x, y) = (r[t], r[t + 8]);
            r[t] = _mm512_permutex2var_epi64(x, even, y);
            r[t + 8] = _mm512_permutex2var_epi64(x, odd, y);
        }
        for t in (0..16).filter(|t| t & 4 == 0) {
            let (x, y) = (r[t], r[t + 4]);
            r[t] = _mm512_unpacklo_epi64(x, y);
            r[t + 4] = _mm512_unpackhi_epi64(x, y);
        }
        for t in (0..16).filter(|t| t & 2 == 0) {
            let (x, y) = (r[t], r[t + 2]);
            r[t] = _mm512_mask_blend_epi32(0xAAAA, x, _mm512_slli_epi64::<32>(y));
            r[t + 2] = _mm512_mask_blend_epi32(0xAAAA, _mm512_srli_epi64::<32>(x), y);
        }
        for t in (0..16).step_by(2) {
            let (x, y) = (r[t], r[t + 1]);
            r[t] = _mm512_mask_blend_epi16(0xAAAA_AAAA, x, _mm512_slli_epi32::<16>(y));
            r[t + 1] = _mm512_mask_blend_epi16(0xAAAA_AAAA, _mm512_srli_epi32::<16>(x), y);
        }
        for (c, r) in r.iter().enumerate() {
            // SAFETY: the caller's contract: 32 aligned vectors at dst.
            unsafe { _mm512_store_si512(dst.add(half * 16 + c) as *mut _, *r) };
        }
    }
}

/// Row `dst` = row `src` (zero when `None`) + the blocks `add` − the blocks `sub`, each block
/// `len` values of `blocks`; wrapping 16-bit arithmetic, exact as every true sum is < 2^15.
///
/// # Safety
/// AVX-512F/BW present; `dst` and `src` hold `len` values rounded up to 32, `blocks` every
/// block named.
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn slide_row(
    src: Option<*const u16>,
    blocks: *const u16,
    len: usize,
    add: std::ops::Range<usize>,
    sub: std::ops::Range<usize>,
    dst: *mut u16,
) {
    if let Some(src) = src
        && add.len() == 1
        && sub.len() == 1
    {
        // Consecutive strips: one block in, one out, in a single pass.
        // SAFETY: the caller's contract; the masked tail reads only the `len` values of a block.
        unsafe {
            let (pa, ps) = (blocks.add(add.start * len), blocks.add(sub.start * len));
            let row = |x: usize, mask: u32| {
                let acc = _mm512_loadu_si512(src.add(x) as *const _);
                let acc = _mm512_add_epi16(acc, _mm512_maskz_loadu_epi16(mask, pa.add(x) as *const i16));
                let acc = _mm512_sub_epi16(acc, _mm512_maskz_loadu_epi16(mask, ps.add(x) as *const i16));
                _mm512_storeu_si512(dst.add(x) as *mut _, acc);
            };
            let full = len / LANES * LANES;
            for x in (0..full).step_by(LANES) {
                row(x, u32::MAX);
            }
            if full < len {
                row(full, (1u32 << (len - full)) - 1);
            }
        }
        return;
    }
    for x in (0..len).step_by(LANES) {
        let mask = if len - x >= LANES {
            u32::MAX
        } else {
            (1u32 << (len - x)) - 1
        };
        // SAFETY: the caller's contract; masked loads read only the `len` values of a block.
        unsafe {
            let mut acc = match src {
                Some(src) => _mm512_loadu_si512(src.add(x) as *const _),
                None => _mm512_setzero_si512(),
            };
            for b in add.clone() {
                acc = _mm512_add_epi16(
                    acc,
                    _mm512_maskz_loadu_epi16(mask, blocks.add(b * len + x) as *const i16),
                );
            }
            for b in sub.clone() {
                acc = _mm512_sub_epi16(
                    acc,
                    _mm512_maskz_loadu_epi16(mask, blocks.add(b * len + x) as *const i16),
                );
            }
            _mm512_storeu_si512(dst.add(x) as *mut _, acc);
        }
    }
}

/// Candidates `k0 .. k0 + C` of every window of the batch: the sums of absolute
/// differences per block of `bw` samples, kept as running (wrapping) prefix sums in `ring`,
/// each window the difference of two, folded into each window's running argmin in `track`
/// (see [`track`]; all its fields when `FULL`, else best and index).
///
/// # Safety
/// AVX-512F/BW present; `at` holds `n_blocks·bw` samples, `bt` every column
/// `base + step·i + k0 + c` read, `ring` `(per_window + 1)·16` vectors, `track` the fields
/// of every window and `just_set` every window.
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn chunk_costs<const C: usize, const FULL: bool>(
    at: &[Lanes],
    bt: &[Lanes],
    g: &WindowBlocks,
    k0: usize,
    ring: &mut [Lanes],
    track: &mut [Lanes],
    just_set: &mut [u32],
) {
    use self::track::*;
    let fields = if FULL { ALL } else { ARGMIN };
    let zero = _mm512_setzero_si512();
    let none = _mm512_set1_epi16(-1);
    let one = _mm512_set1_epi16(1);
    let slots = g.per_window + 1;
    let pa = at.as_ptr() as *const __m512i;
    let pring = ring.as_mut_ptr() as *mut __m512i;
    // SAFETY: base + k0 is a column of bt (the caller's contract, at sample 0).
    let pb0 = unsafe { (bt.as_ptr() as *const __m512i).offset(g.base + k0 as isize) };
    let mut acc = [zero; C];
    for c in 0..C {
        // SAFETY: slot 0 of the ring.
        unsafe { _mm512_store_si512(pring.add(c), zero) };
    }
    for j in 0..g.n_blocks {
        for i in j * g.bw..(j + 1) * g.bw {
            // SAFETY: i < n_blocks·bw samples of at; columns base + step·i + k0 + c of bt.
            unsafe {
                let a = _mm512_load_si512(pa.add(i));
                let pb = pb0.offset(g.step * i as isize);
                for (c, acc) in acc.iter_mut().enumerate() {
                    let d = _mm512_sub_epi16(a, _mm512_load_si512(pb.add(c)));
                    // Strip sums are < 2^15: the difference fits i16 and its absolute value is exact.
                    *acc = _mm512_add_epi16(*acc, _mm512_abs_epi16(d));
                }
            }
        }
        let end = j + 1;
        let slot = end % slots;
        for (c, acc) in acc.iter().enumerate() {
            // SAFETY: slot < per_window + 1 and c < C <= 16.
            unsafe { _mm512_store_si512(pring.add(slot * 16 + c), *acc) };
        }
        if end < g.per_window || !(end - g.per_window).is_multiple_of(g.block_step) {
            continue;
        }
        let w = (end - g.per_window) / g.block_step;
        let lo = (end - g.per_window) % slots;
        let pt = track[w * fields..].as_mut_ptr() as *mut __m512i;
        let field = |f: usize| {
            if k0 == 0 {
                none
            } else {
                // SAFETY: f < fields: one of the window's aligned vectors.
                unsafe { _mm512_load_si512(pt.add(f)) }
            }
        };
        let (mut best, mut index) = (field(BEST), if k0 == 0 { zero } else { field(INDEX) });
        let (mut before, mut after, mut below, mut above) = (none, none, none, none);
        let (mut prefix1, mut prefix2, mut prev) = (none, none, none);
        let mut just: __mmask32 = 0;
        if FULL && k0 > 0 {
            (before, after, below, above) = (field(BEFORE), field(AFTER), field(BELOW), field(ABOVE));
            (prefix1, prefix2, prev) = (field(PREFIX1), field(PREFIX2), field(PREV));
            just = just_set[w];
        }
        let mut k = _mm512_set1_epi16(k0 as i16);
        for (c, acc) in acc.iter().enumerate() {
            // SAFETY: slot lo of the ring, written per_window blocks ago.
            let cost = _mm512_sub_epi16(*acc, unsafe { _mm512_load_si512(pring.add(lo * 16 + c)) });
            // Only a strictly smaller cost wins: the first minimum, as in the specification.
            let better = _mm512_cmplt_epu16_mask(cost, best);
            best = _mm512_min_epu16(best, cost);
            index = _mm512_mask_mov_epi16(index, better, k);
            if FULL {
                // A new best: its left neighbour is the cost seen last, the least cost two
                // or more below it is the prefix minimum before that, and nothing above it
                // is known yet. Its right neighbour is the next cost.
                before = _mm512_mask_mov_epi16(before, better, prev);
                after = _mm512_mask_mov_epi16(after, just, cost);
                below = _mm512_mask_mov_epi16(below, better, prefix2);
                // Two or more above the best: neither the best itself nor the one after it.
                let far = !(better | just);
                above = _mm512_mask_min_epu16(_mm512_mask_mov_epi16(above, better, none), far, above, cost);
                prefix2 = prefix1;
                prefix1 = _mm512_min_epu16(prefix1, cost);
                prev = cost;
                just = better;
            }
            k = _mm512_add_epi16(k, one);
        }
        // SAFETY: the window's `fields` aligned vectors.
        unsafe {
            _mm512_store_si512(pt.add(BEST), best);
            _mm512_store_si512(pt.add(INDEX), index);
            if FULL {
                for (f, v) in [
                    (BEFORE, before),
                    (AFTER, after),
                    (BELOW, below),
                    (ABOVE, above),
                    (PREFIX1, prefix1),
                    (PREFIX2, prefix2),
                    (PREV, prev),
                ] {
                    _mm512_store_si512(pt.add(f), v);
                }
                just_set[w] = just;
            }
        }
    }
}

/// `f[into] = min(f[into], f[other])`.
///
/// # Safety
/// AVX-512F/BW present.
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn min_into(f: &mut [Lanes], into: usize, other: usize) {
    let p = f.as_mut_ptr() as *mut __m512i;
    assert!(into < f.len() && other < f.len());
    // SAFETY: both indices are inside `f` (asserted); `Lanes` are aligned.
    unsafe {
        _mm512_store_si512(
            p.add(into),
            _mm512_min_epu16(_mm512_load_si512(p.add(into)), _mm512_load_si512(p.add(other))),
        )
    };
}

/// Each window's texture: the sum over its samples `i` of `|A[i + 1] − A[i]|`, zero for the
/// last sample of the band when `at` has no column past it (the frame's edge), as in the
/// AVX2 path.
///
/// # Safety
/// AVX-512F/BW present; `prefix` holds `band + 1` vectors, every window ends in the band.
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn textures(
    at: &[Lanes],
    band: usize,
    window: usize,
    window_stride: usize,
    prefix: &mut [Lanes],
    texture: &mut [Lanes],
) {
    assert!(prefix.len() > band && at.len() >= band && (texture.len().max(1) - 1) * window_stride + window <= band);
    let (pa, pp) = (at.as_ptr() as *const __m512i, prefix.as_mut_ptr() as *mut __m512i);
    let mut acc = _mm512_setzero_si512();
    // SAFETY: samples i + 1 < at.len() and prefix entries <= band (asserted).
    unsafe {
        _mm512_store_si512(pp, acc);
        for i in 0..band {
            if i + 1 < at.len() {
                let d = _mm512_sub_epi16(_mm512_load_si512(pa.add(i + 1)), _mm512_load_si512(pa.add(i)));
                acc = _mm512_add_epi16(acc, _mm512_abs_epi16(d));
            }
            _mm512_store_si512(pp.add(i + 1), acc);
        }
        for (w, t) in texture.iter_mut().enumerate() {
            let q = w * window_stride;
            let sum = _mm512_sub_epi16(_mm512_load_si512(pp.add(q + window)), _mm512_load_si512(pp.add(q)));
            _mm512_store_si512(t as *mut Lanes as *mut __m512i, sum);
        }
    }
}

/// Strip `t`'s cells from its transposed fields (see `match_batch`): `Selector::finish`
/// lane by lane, with the same float operations in the same order, so the same bits.
///
/// # Safety
/// AVX-512F/BW present; `by_strip` holds the fields `o` needs for every tile of the
/// `windows`, and `shifts`, `costs`, `statuses` `windows` values each.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[allow(clippy::too_many_arguments)]
unsafe fn to_cells(
    by_strip: &[Lanes],
    tiles: usize,
    t: usize,
    windows: usize,
    o: Output,
    shifts: *mut f32,
    costs: *mut f32,
    statuses: *mut u8,
) {
    let min = _mm512_set1_epi32(o.min_px as i32);
    let pixels = _mm512_set1_ps(o.pixels);
    let zero = _mm512_setzero_si512();
    for w0 in (0..windows).step_by(16) {
        let (tile, half) = (w0 / LANES, w0 % LANES);
        let left = windows - w0;
        let mask = if left >= 16 { 0xFFFF } else { (1u16 << left) - 1 };
        // Field `f` of this strip's windows w0 .. w0 + 16, widened to 32 bits.
        let field = |f: usize| {
            let v = &by_strip[(f * tiles + tile) * LANES + t];
            // SAFETY: 16 values of a 32-value vector.
            _mm512_cvtepu16_epi32(unsafe { _mm256_loadu_si256(v.0.as_ptr().add(half) as *const _) })
        };
        let (c0, best) = (field(0), field(1));
        let c0f = _mm512_cvtepi32_ps(c0);
        let mut shift = _mm512_cvtepi32_ps(_mm512_add_epi32(best, min));
        if o.subpixel {
            // Inside the range: best > 0 and best + 1 < n.
            let inside =
                _mm512_cmpgt_epi32_mask(best, zero) & _mm512_cmplt_epi32_mask(best, _mm512_set1_epi32(o.n as i32 - 1));
            let (cm, cp) = (_mm512_cvtepi32_ps(field(2)), _mm512_cvtepi32_ps(field(3)));
            let denom = _mm512_add_ps(_mm512_sub_ps(cm, _mm512_mul_ps(_mm512_set1_ps(2.0), c0f)), cp);
            let curved = inside & _mm512_cmp_ps_mask::<_CMP_GT_OQ>(denom, _mm512_setzero_ps());
            let offset = _mm512_div_ps(_mm512_mul_ps(_mm512_set1_ps(0.5), _mm512_sub_ps(cm, cp)), denom);
            let offset = _mm512_min_ps(_mm512_max_ps(offset, _mm512_set1_ps(-0.5)), _mm512_set1_ps(0.5));
            shift = _mm512_mask_add_ps(shift, curved, shift, offset);
        }
        let mut low: __mmask16 = 0;
        let mut ambiguous: __mmask16 = 0;
        if let Some(least) = o.min_texture_sum {
            low = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(_mm512_cvtepi32_ps(field(5)), _mm512_set1_ps(least));
        }
        if let Some(ratio) = o.uniqueness {
            let second = field(4);
            let some = _mm512_cmpneq_epi32_mask(second, _mm512_set1_epi32(0xFFFF));
            let close =
                _mm512_cmp_ps_mask::<_CMP_GE_OQ>(c0f, _mm512_mul_ps(_mm512_set1_ps(ratio), _mm512_cvtepi32_ps(second)));
            ambiguous = some & close & !low;
        }
        let status = _mm512_mask_mov_epi32(
            _mm512_maskz_mov_epi32(low, _mm512_set1_epi32(1)),
            ambiguous,
            _mm512_set1_epi32(2),
        );
        // SAFETY: masked stores of the windows left (the caller's contract).
        unsafe {
            _mm512_mask_storeu_ps(shifts.add(w0), mask, shift);
            _mm512_mask_storeu_ps(costs.add(w0), mask, _mm512_div_ps(c0f, pixels));
            _mm_mask_storeu_epi8(statuses.add(w0) as *mut i8, mask, _mm512_cvtepi32_epi8(status));
        }
    }
}

/// See `scalar::disparity_columns`: the generic code, compiled for AVX-512 (32 candidates per
/// vector).
#[target_feature(enable = "avx512f,avx512bw")]
pub(in crate::kernels) unsafe fn disparity_columns(
    g: &DisparityGeometry,
    add: (&[u16], &[u16]),
    sub: Option<(&[u16], &[u16])>,
    cols: &mut [u16],
) {
    scalar::disparity_columns(g, add, sub, cols)
}

/// See `scalar::disparity_boxes`: the generic code, compiled for AVX-512.
#[target_feature(enable = "avx512f,avx512bw")]
pub(in crate::kernels) unsafe fn disparity_boxes(g: &DisparityGeometry, cols: &[u16], costs: &mut [u16]) {
    scalar::disparity_boxes(g, cols, costs)
}

/// `vpermt2w` indices of tap `t`: lanes `t .. t + 16` of the first row's 32 column sums, then
/// the same of the second row's (indices 32 and up pick from the second operand).
const PAIR_TAPS: [[u16; 32]; 15] = {
    let mut idx = [[0u16; 32]; 15];
    let mut t = 0;
    while t < 15 {
        let mut j = 0;
        while j < 16 {
            idx[t][j] = (j + t) as u16;
            idx[t][16 + j] = (32 + j + t) as u16;
            j += 1;
        }
        t += 1;
    }
    idx
};

/// The AVX-512 twin of `pixel::tile_box` on a tile whose 32 columns lie inside both frames
/// (`kernels::tile_box`): each row's 32 residuals in one vector of bytes (`max − min`), widened
/// to 32 × u16 and slid down the rows as column sums; the `2·RX + 1` horizontal taps of two
/// tile rows at once by `vpermt2w` (the 16 sums of one row in the low half, the next row's in
/// the high half), folded into two rows of `best` (one vector) by minimum.
///
/// `a` and `b` start at the first residual's pixel of the first row read (`y0 − ry`), `stride_a`
/// and `stride_b` apart; `n = rows + 2·ry` rows are read.
///
/// # Safety
/// AVX-512 F/BW/VL are present. `a` holds `(n − 1)·stride_a + 32` bytes and `b`
/// `(n − 1)·stride_b + 32` (asserted), `1 <= n <= 22`, `rows <= 8`.
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl")]
#[allow(clippy::too_many_arguments)]
pub(in crate::kernels) unsafe fn tile_box<const RX: usize>(
    a: &[u8],
    stride_a: usize,
    b: &[u8],
    stride_b: usize,
    rows: usize,
    ry: usize,
    best: &mut [[u16; 16]; 8],
) {
    let n = rows + 2 * ry;
    assert!((1..=22).contains(&n) && (1..=8).contains(&rows) && RX <= 7);
    assert!(a.len() >= (n - 1) * stride_a + 32 && b.len() >= (n - 1) * stride_b + 32);
    let taps = 2 * ry + 1;
    // The residual rows in bytes (widened where they are read: a load and a zero extension in
    // one instruction); rows 0 .. n written before any is read.
    let mut diff_mem = [std::mem::MaybeUninit::<__m256i>::uninit(); 22];
    for (k, d) in diff_mem[..n].iter_mut().enumerate() {
        // SAFETY: k < n: the 32 bytes at k·stride lie inside a and b (asserted above).
        let (va, vb) = unsafe {
            (
                _mm256_loadu_si256(a.as_ptr().add(k * stride_a).cast()),
                _mm256_loadu_si256(b.as_ptr().add(k * stride_b).cast()),
            )
        };
        d.write(_mm256_sub_epi8(_mm256_max_epu8(va, vb), _mm256_min_epu8(va, vb)));
    }
    // SAFETY: the first n rows were written just above.
    let diff: &[__m256i] = unsafe { std::slice::from_raw_parts(diff_mem.as_ptr().cast(), n) };
    let wide = |k: usize| _mm512_cvtepu8_epi16(diff[k]);
    // SAFETY: PAIR_TAPS holds 15 rows of 32 indices; RX <= 7, so tap 2·RX <= 14 is one.
    let idx = |t: usize| unsafe { _mm512_loadu_si512(PAIR_TAPS[t].as_ptr().cast()) };
    // The horizontal taps of tile rows r (its 32 column sums `lo`) and r + 1 (`hi`), one vector.
    let taps_of = |lo: __m512i, hi: __m512i| {
        let mut sum = _mm512_permutex2var_epi16(lo, idx(0), hi);
        for t in 1..=2 * RX {
            sum = _mm512_add_epi16(sum, _mm512_permutex2var_epi16(lo, idx(t), hi));
        }
        sum
    };
    let p = best.as_mut_ptr().cast::<u16>();
    // The column sums slide down the rows (wrapping: the true sums fit 16 bits, 15 · 255); each
    // pair of tile rows is folded as soon as its second row's sums are known.
    let mut c = wide(0);
    for k in 1..taps {
        c = _mm512_add_epi16(c, wide(k));
    }
    let mut prev = c;
    for r in 1..rows {
        c = _mm512_sub_epi16(_mm512_add_epi16(c, wide(r - 1 + taps)), wide(r - 1));
        if r % 2 == 1 {
            let sum = taps_of(prev, c);
            // SAFETY: rows r − 1 and r of best, 16 u16 each, are inside it (r < rows <= 8).
            unsafe {
                let out = p.add(16 * (r - 1));
                _mm512_storeu_si512(out.cast(), _mm512_min_epu16(_mm512_loadu_si512(out.cast()), sum));
            }
        } else {
            prev = c;
        }
    }
    if rows % 2 == 1 {
        // The last row of an odd count, alone: the low half.
        let sum = _mm512_castsi512_si256(taps_of(prev, prev));
        // SAFETY: row rows − 1 of best, 16 u16, is inside it (rows <= 8).
        unsafe {
            let out = p.add(16 * (rows - 1));
            _mm256_storeu_si256(out.cast(), _mm256_min_epu16(_mm256_loadu_si256(out.cast()), sum));
        }
    }
}

/// See `scalar::vegetation_bins`: 16 pixels per step, their channels gathered by `pshufb` (the
/// AVX2 code's), sixteen divisions in one vector of f32; the tail by the scalar code.
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl")]
pub(in crate::kernels) unsafe fn vegetation_bins(rgb: &[u8], out: &mut [u16]) {
    let n = out.len().min(rgb.len() / 3);
    let whole = n / 16 * 16;
    let (one, k384) = (_mm512_set1_epi32(1), _mm512_set1_epi32(384));
    for i in (0..whole).step_by(16) {
        // SAFETY: i + 16 <= n: pixels i .. i + 16 (48 bytes) lie inside rgb, and 16 bins inside
        // out; AVX2 is present.
        unsafe {
            let [r, g, b] = super::avx2::rgb_planes(rgb.as_ptr().add(3 * i));
            let (r, g, b) = (
                _mm512_cvtepu8_epi32(r),
                _mm512_cvtepu8_epi32(g),
                _mm512_cvtepu8_epi32(b),
            );
            let s = _mm512_max_epi32(_mm512_add_epi32(_mm512_add_epi32(r, g), b), one);
            let num = _mm512_cvtepi32_ps(_mm512_mullo_epi32(g, k384));
            let q = _mm512_cvttps_epi32(_mm512_div_ps(num, _mm512_cvtepi32_ps(s)));
            _mm256_storeu_si256(out.as_mut_ptr().add(i).cast(), _mm512_cvtepi32_epi16(q));
        }
    }
    scalar::vegetation_bins(&rgb[3 * whole..], &mut out[whole..n]);
}
