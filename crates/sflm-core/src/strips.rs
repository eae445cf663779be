//! The projection matcher's argmin-only profiles on AVX-512: 32 strips per vector.
//!
//! The AVX2 kernel (`kernels.rs`) puts 16 candidate shifts of one strip in a vector: each
//! sample of frame A is broadcast, the loads of frame B start at every 2-byte offset (half of
//! them split a cache line) and each window's argmin is a horizontal search. Here the strips
//! are transposed instead. Lane `t` of every vector is strip `s0 + t` of a batch of 32, so:
//!
//! - a sample of A is one aligned load, and so is each row of frame B's strip;
//! - each window's argmin is kept lane by lane as the candidates go by, with a compare into a
//!   mask register and a masked move. There is no horizontal step at all.
//!
//! The strips of a batch are summed in rows from the frame's row blocks, as in the AVX2 path
//! (each from the one before: the blocks that enter added, those that leave subtracted), then
//! transposed 32 × 32 at a time; each window's best cost and index are transposed back the
//! same way and written to the cells strip by strip. The costs are the same integer sums as
//! the scalar specification, and a strictly smaller cost is needed to replace the best, so the
//! first minimum wins ties. The shift maps are bit-identical (`tests/matchers.rs`).
//!
//! Only the profiles that keep nothing but the argmin (no sub-pixel parabola, no confidence
//! test) run here; they are the paper's. The others need every cost of a cell and stay on
//! the AVX2 kernel.

use crate::shiftmap::{CellStatus, CellsMut};

/// Strips per batch: the lanes of a 512-bit vector of `u16`.
pub(crate) const LANES: usize = 32;

/// One vector of 32 `u16`, aligned for 64-byte loads.
#[repr(C, align(64))]
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Lanes(pub [u16; LANES]);

/// Buffers reused from pair to pair.
#[derive(Debug, Clone, Default)]
pub(crate) struct StripScratch {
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
    /// Each window's best cost and its candidate index so far.
    best_cost: Vec<Lanes>,
    best_index: Vec<Lanes>,
    /// The same, transposed to strip-major order: for tile `q` of 32 windows, vector
    /// `q·32 + t` holds strip `t`'s windows `q·32 .. q·32 + 32`.
    cost_by_strip: Vec<Lanes>,
    index_by_strip: Vec<Lanes>,
}

/// Sizes of one strip's matching (see `kernels::Geometry`, of which this is the subset used).
#[derive(Debug, Clone, Copy)]
pub(crate) struct StripGeometry {
    /// Samples of the band.
    pub band: usize,
    /// Columns of B's strip.
    pub b_len: usize,
    /// Candidate shifts.
    pub n: usize,
    pub window: usize,
    pub window_stride: usize,
    pub windows: usize,
    /// B's strip is stored reversed (leftward motion).
    pub reversed: bool,
    /// Strip `s` is the row blocks `s·row_block_step .. s·row_block_step + row_blocks_per_strip`.
    pub row_blocks_per_strip: usize,
    pub row_block_step: usize,
}

/// Where a batch's results go.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Output {
    /// Shift of candidate 0.
    pub min_px: u32,
    /// Pixels per cell, turning cost sums into means.
    pub pixels: f32,
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

impl StripScratch {
    /// Sizes the buffers for `g`, with row blocks of A `a_len` values long (`>= band`).
    pub fn prepare(&mut self, g: &StripGeometry, a_len: usize) {
        assert!(a_len >= g.band);
        self.stage_len = a_len.max(g.b_len).div_ceil(LANES);
        self.stage_a.resize(LANES * self.stage_len, Lanes::default());
        self.stage_b.resize(LANES * self.stage_len, Lanes::default());
        self.at.resize(g.band.div_ceil(LANES) * LANES, Lanes::default());
        self.bt.resize(g.b_len.div_ceil(LANES) * LANES, Lanes::default());
        let bw = gcd(g.window, g.window_stride);
        self.ring.resize((g.window / bw + 1) * 16, Lanes::default());
        // Whole tiles of 32 windows, for the transposition (rows past the last window are never
        // read back).
        let tiled = g.windows.div_ceil(LANES) * LANES;
        for v in [
            &mut self.best_cost,
            &mut self.best_index,
            &mut self.cost_by_strip,
            &mut self.index_by_strip,
        ] {
            v.resize(tiled, Lanes::default());
        }
    }

    /// Sums strips `s0 .. s0 + strips` of one frame from its row blocks (`len` values each)
    /// into the rows of `stage`, and transposes their first `used` columns into `dst`.
    #[allow(clippy::too_many_arguments)]
    fn stage_strips(
        g: &StripGeometry,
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
            unsafe { avx512::slide_row(src_row, blocks.as_ptr(), len, add, sub, dst_row) };
        }
        for tile in 0..used.div_ceil(LANES) {
            let cols = (used - tile * LANES).min(LANES);
            // SAFETY: AVX-512 is present; rows 0..32 of the stage hold columns tile·32 .. +cols
            // (<= len <= stage_len·32), and dst holds rows tile·32 .. +32 (asserted above).
            unsafe {
                avx512::transpose_tile(
                    (stage.as_ptr() as *const u16).add(tile * LANES),
                    stage_len * LANES,
                    cols,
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
        g: &StripGeometry,
        (blocks_a, a_len): (&[u16], usize),
        blocks_b: &[u16],
        s0: usize,
        strips: usize,
        o: Output,
        out: &mut CellsMut<'_>,
    ) {
        let sl = self.stage_len;
        Self::stage_strips(
            g,
            blocks_a,
            a_len,
            g.band,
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
        let bw = gcd(g.window, g.window_stride);
        let per_window = g.window / bw;
        let block_step = g.window_stride / bw;
        let n_blocks = ((g.windows - 1) * g.window_stride + g.window) / bw;
        assert!(strips <= LANES && out.len() == strips * g.windows);
        assert!(n_blocks * bw <= g.band && g.band <= self.at.len());
        // The farthest column read is (band − 1) + (n − 1) (sample band − 1 forward, sample 0
        // reversed): B's strip must hold it.
        assert!(g.b_len + 1 >= g.band + g.n && g.b_len <= self.bt.len());
        assert!(self.ring.len() >= (per_window + 1) * 16 && self.best_cost.len() >= g.windows);
        let geo = avx512::Geo {
            bw,
            n_blocks,
            per_window,
            block_step,
            base: if g.reversed { g.band as isize - 1 } else { 0 },
            step: if g.reversed { -1 } else { 1 },
        };
        let mut k0 = 0;
        while k0 < g.n {
            let chunk = [16, 8, 4, 2, 1].into_iter().find(|&c| c <= g.n - k0).unwrap_or(1);
            // SAFETY: AVX-512 is present; the asserts above bound every read of `at` (samples <
            // n_blocks·bw <= band), `bt` (columns <= band + n − 2 < b_len) and `ring`
            // ((per_window + 1) slots of up to 16 vectors), and the window loop stays below
            // `windows`.
            unsafe {
                let (at, bt, ring, cost, index) = (
                    &self.at,
                    &self.bt,
                    &mut self.ring,
                    &mut self.best_cost,
                    &mut self.best_index,
                );
                match chunk {
                    16 => avx512::chunk::<16>(at, bt, &geo, k0, ring, cost, index),
                    8 => avx512::chunk::<8>(at, bt, &geo, k0, ring, cost, index),
                    4 => avx512::chunk::<4>(at, bt, &geo, k0, ring, cost, index),
                    2 => avx512::chunk::<2>(at, bt, &geo, k0, ring, cost, index),
                    _ => avx512::chunk::<1>(at, bt, &geo, k0, ring, cost, index),
                }
            }
            k0 += chunk;
        }
        for (src, dst) in [
            (&self.best_cost, &mut self.cost_by_strip),
            (&self.best_index, &mut self.index_by_strip),
        ] {
            for tile in 0..g.windows.div_ceil(LANES) {
                // SAFETY: AVX-512 is present; tile q's 32 rows (windows) of 32 values and its 32
                // output vectors lie inside the tiled buffers (prepare).
                unsafe {
                    avx512::transpose_tile(
                        src[tile * LANES..].as_ptr() as *const u16,
                        LANES,
                        LANES,
                        dst[tile * LANES..].as_mut_ptr(),
                    )
                }
            }
        }
        assert!(out.shifts.len() == strips * g.windows && out.costs.len() == strips * g.windows);
        for t in 0..strips {
            // SAFETY: AVX-512 is present; strip t's vectors are in the tiled buffers and its
            // `windows` cells in `out` (asserted).
            unsafe {
                avx512::to_cells(
                    &self.cost_by_strip,
                    &self.index_by_strip,
                    t,
                    g.windows,
                    o,
                    out.shifts[t * g.windows..].as_mut_ptr(),
                    out.costs[t * g.windows..].as_mut_ptr(),
                )
            }
        }
        out.statuses.fill(CellStatus::Valid);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::{LANES, Lanes, Output};

    /// Block structure of the windows (see `kernels::Geometry`).
    #[derive(Debug, Clone, Copy)]
    pub(super) struct Geo {
        pub bw: usize,
        pub n_blocks: usize,
        pub per_window: usize,
        pub block_step: usize,
        /// Column of B's strip that sample 0 meets at candidate 0, and its step per sample.
        pub base: isize,
        pub step: isize,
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
    pub(super) unsafe fn transpose_tile(src: *const u16, stride: usize, cols: usize, dst: *mut Lanes) {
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
    pub(super) unsafe fn slide_row(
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
    /// each window the difference of two, folded into each window's best cost and index.
    ///
    /// # Safety
    /// AVX-512F/BW present; `at` holds `n_blocks·bw` samples, `bt` every column
    /// `base + step·i + k0 + c` read, `ring` `(per_window + 1)·16` vectors and `best_cost` /
    /// `best_index` every window.
    #[target_feature(enable = "avx512f,avx512bw")]
    pub(super) unsafe fn chunk<const C: usize>(
        at: &[Lanes],
        bt: &[Lanes],
        g: &Geo,
        k0: usize,
        ring: &mut [Lanes],
        best_cost: &mut [Lanes],
        best_index: &mut [Lanes],
    ) {
        let zero = _mm512_setzero_si512();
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
            let (pc, pi) = (
                best_cost[w].0.as_mut_ptr() as *mut __m512i,
                best_index[w].0.as_mut_ptr() as *mut __m512i,
            );
            let (mut best, mut index) = if k0 == 0 {
                (_mm512_set1_epi16(-1), zero)
            } else {
                // SAFETY: window w exists (the caller's contract); `Lanes` are aligned.
                unsafe { (_mm512_load_si512(pc), _mm512_load_si512(pi)) }
            };
            let mut k = _mm512_set1_epi16(k0 as i16);
            for (c, acc) in acc.iter().enumerate() {
                // SAFETY: slot lo of the ring, written per_window blocks ago.
                let cost = _mm512_sub_epi16(*acc, unsafe { _mm512_load_si512(pring.add(lo * 16 + c)) });
                // Only a strictly smaller cost wins: the first minimum, as in the specification.
                let better = _mm512_cmplt_epu16_mask(cost, best);
                best = _mm512_min_epu16(best, cost);
                index = _mm512_mask_mov_epi16(index, better, k);
                k = _mm512_add_epi16(k, one);
            }
            // SAFETY: as above.
            unsafe {
                _mm512_store_si512(pc, best);
                _mm512_store_si512(pi, index);
            }
        }
    }

    /// Strip `t`'s cells from its transposed best costs and indices: `min_px + index` and
    /// `cost / pixels`, the same conversions as the scalar selection.
    ///
    /// # Safety
    /// AVX-512F/BW present; the tiled buffers hold vector `q·32 + t` of every tile `q` of the
    /// `windows`, and `shifts`, `costs` `windows` floats.
    #[target_feature(enable = "avx512f,avx512bw")]
    pub(super) unsafe fn to_cells(
        cost: &[Lanes],
        index: &[Lanes],
        t: usize,
        windows: usize,
        o: Output,
        shifts: *mut f32,
        costs: *mut f32,
    ) {
        let min = _mm512_set1_epi32(o.min_px as i32);
        let pixels = _mm512_set1_ps(o.pixels);
        for w0 in (0..windows).step_by(16) {
            let v = (w0 / LANES) * LANES + t;
            let half = w0 % LANES;
            let left = windows - w0;
            let mask = if left >= 16 { 0xFFFF } else { (1u16 << left) - 1 };
            // SAFETY: the caller's contract; 16 values of a 32-value vector; masked stores of
            // the windows left.
            unsafe {
                let c = _mm512_cvtepu16_epi32(_mm256_loadu_si256(cost[v].0.as_ptr().add(half) as *const _));
                let i = _mm512_cvtepu16_epi32(_mm256_loadu_si256(index[v].0.as_ptr().add(half) as *const _));
                _mm512_mask_storeu_ps(shifts.add(w0), mask, _mm512_cvtepi32_ps(_mm512_add_epi32(i, min)));
                _mm512_mask_storeu_ps(costs.add(w0), mask, _mm512_div_ps(_mm512_cvtepi32_ps(c), pixels));
            }
        }
    }
}
