//! The AVX2 kernels (x86-64): 16 candidate shifts of 16-bit costs per vector, 32 of bytes.
//!
//! Each function is the twin of the scalar one named in its doc (`kernels/scalar.rs`), with
//! the same result bit for bit; some are that scalar code itself, compiled with AVX2 enabled.
//! The AVX-512 level runs these too, except those `avx512.rs` has its own of (the projection
//! matcher's costs, the per-pixel disparity's sums, the tile residuals, the vegetation bins).
//! Called only from the dispatch in `kernels/mod.rs`, which checks the level and the sizes.

use std::arch::x86_64::*;

use crate::image::LumaView;
use crate::kernels::geometry::{Best, DisparityGeometry, RowBlocks, TileGeometry, WindowBlocks, b_index};
use crate::kernels::scalar;
use crate::select::Selector;
use crate::shiftmap::{Cell, CellsMut};

/// See `kernels::projection_costs_u16`: 16 candidate shifts per vector, up to four vectors
/// (64 candidates) per pass; frame B's strip is laid out so that the 16 candidates of one
/// sample of A are 16 adjacent values.
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
pub(in crate::kernels) unsafe fn projection_costs(
    a: &[u16],
    b: &[u16],
    geo: &WindowBlocks,
    partial: &mut [u16],
    costs: &mut [u16],
    best: &mut [u64],
    keep_costs: bool,
    want_second: bool,
) {
    let lanes = geo.lanes;
    let keep_costs = keep_costs || lanes > 64;
    let groups = lanes / 16;
    let mut g = 0;
    while g < groups {
        let chunk = (groups - g).min(4);
        // SAFETY: same contract as this function's; `g + chunk <= groups`.
        unsafe {
            match chunk {
                4 => chunk_costs::<4>(a, b, geo, g * 16, partial, costs, best, keep_costs, want_second),
                3 => chunk_costs::<3>(a, b, geo, g * 16, partial, costs, best, keep_costs, want_second),
                2 => chunk_costs::<2>(a, b, geo, g * 16, partial, costs, best, keep_costs, want_second),
                _ => chunk_costs::<1>(a, b, geo, g * 16, partial, costs, best, keep_costs, want_second),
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
    g: &WindowBlocks,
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

/// See `kernels::sum_row_blocks`, for rows of 16 to 31 columns (see [`sum_row_blocks32`]
/// for wider ones): 16 columns at a time, a block's rows summed in a register, stored in
/// order or reversed (words reversed within the vector, the vector stored mirrored).
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn sum_row_blocks(view: &LumaView<'_>, g: &RowBlocks, out: &mut [u16]) {
    let (rb, n_blocks, x0, reversed) = (g.rows, g.count, g.x0, g.reversed);
    let len = g.columns();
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

/// See `kernels::sum_row_blocks`, for rows of at least 32 columns: 32 columns at a time,
/// rows taken in pairs. Interleaving the bytes of two rows (`unpack`) and multiplying-adding
/// adjacent bytes by one (`maddubs`) gives the two rows' sum of each column as a 16-bit word,
/// so four rows cost two interleaves, two `maddubs` and an add per 16 columns, against four
/// widening loads (a port-5 shuffle each) and three adds before. `unpack` works within
/// 128-bit halves: `lo` holds columns 0..8 and 16..24, `hi` 8..16 and 24..32, put back in
/// order (or reversed) by the permutes at the store.
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn sum_row_blocks32(view: &LumaView<'_>, g: &RowBlocks, out: &mut [u16]) {
    let (rb, n_blocks, x0, reversed) = (g.rows, g.count, g.x0, g.reversed);
    let len = g.columns();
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
    g: &WindowBlocks,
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

/// See `kernels::slide_blocks`: the generic code, compiled for AVX2.
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn slide_blocks(
    blocks: &[u16],
    len: usize,
    add: std::ops::Range<usize>,
    sub: std::ops::Range<usize>,
    out: &mut [u16],
) {
    scalar::slide_blocks(blocks, len, add, sub, out)
}

/// See `kernels::sum_blocks`: the generic code, compiled for AVX2.
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn sum_blocks(blocks: &[u16], len: usize, first: usize, count: usize, out: &mut [u16]) {
    scalar::sum_blocks(blocks, len, first, count, out)
}

/// See `kernels::tile_costs`: 32 candidate shifts per vector of bytes, widened to 16 bits.
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn tile_costs(g: &TileGeometry, a_rows: &[u8], b_rows: &[u8], out: &mut [u16]) {
    let (t, a_len, b_stride, band, reversed) = (g.t, g.a_len, g.b_stride, g.band, g.reversed);
    let (tiles_x, lanes) = (g.tiles_x, g.lanes);
    let zero = _mm256_setzero_si256();
    for group in 0..lanes / 32 {
        let k0 = group * 32;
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

/// See `kernels::block_costs`: the generic code, compiled for AVX2.
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn block_costs(g: &TileGeometry, tiles: &[u16], tr0: usize, costs: &mut [u32]) {
    scalar::block_costs(g, tiles, tr0, costs)
}

#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn min_u16(costs: &[u16]) -> (u16, __m256i) {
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

/// See `kernels::unpack_best`: eight windows per vector, the last vector overlapping the one
/// before instead of a scalar tail.
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn unpack_best(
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

/// See `kernels::select_strip_u16`.
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn select_strip_u16(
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

/// One cell from its 16-lane-padded costs: the AVX2 twin of `Selector::select_scalar`.
#[target_feature(enable = "avx2")]
#[inline]
pub(in crate::kernels) unsafe fn select_u16(sel: &Selector, costs: &mut [u16], texture_sum: u32) -> Cell {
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

/// See `kernels::select_u32`.
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn select_u32(sel: &Selector, costs: &mut [u32], texture_sum: u32) -> Cell {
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

/// See `kernels::second_u16`: the best and its neighbours masked, the minimum again.
///
/// # Safety
/// AVX2 present; `costs` holds whole 16-lane groups.
pub(in crate::kernels) unsafe fn second_u16(costs: &mut [u16], n: usize, best: usize) -> Option<u16> {
    // SAFETY: the caller's contract.
    second_by_masking(costs, n, best, |c| unsafe { min_u16(c) }.0)
}

/// Second-best search by masking the best and its neighbours with `PAD` and taking the minimum
/// again; shared by the selectors. Returns `None` when no non-adjacent candidate exists.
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

/// See `scalar::disparity_columns`: the generic code, compiled for AVX2.
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn disparity_columns(
    g: &DisparityGeometry,
    add: (&[u16], &[u16]),
    sub: Option<(&[u16], &[u16])>,
    cols: &mut [u16],
) {
    scalar::disparity_columns(g, add, sub, cols)
}

/// See `scalar::disparity_boxes`: the generic code, compiled for AVX2.
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn disparity_boxes(g: &DisparityGeometry, cols: &[u16], costs: &mut [u16]) {
    scalar::disparity_boxes(g, cols, costs)
}

/// See `scalar::disparity_picks`: 16 candidates per vector, padded lanes raised to `u16::MAX`
/// by `pad` (`g.lanes` values: 0 for a real candidate, `u16::MAX` for padding); the minimum by
/// `phminposuw`, its first lane by a bit scan of the compare's byte mask (without a branch on
/// which vector holds it, which would be mispredicted), the best non-adjacent cost by a second
/// minimum with the best and its neighbours masked. Each box's costs are loaded once, into
/// registers: the function is compiled for each count of vectors up to 256 candidates (the
/// scalar code beyond).
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn disparity_picks(
    g: &DisparityGeometry,
    costs: &[u16],
    pad: &[u16],
    want_second: bool,
    best: &mut [u64],
) {
    // SAFETY: every arm needs AVX2 alone, as this function does.
    unsafe {
        match g.lanes / 16 {
            2 => picks::<2>(g, costs, pad, want_second, best),
            4 => picks::<4>(g, costs, pad, want_second, best),
            6 => picks::<6>(g, costs, pad, want_second, best),
            8 => picks::<8>(g, costs, pad, want_second, best),
            10 => picks::<10>(g, costs, pad, want_second, best),
            12 => picks::<12>(g, costs, pad, want_second, best),
            14 => picks::<14>(g, costs, pad, want_second, best),
            16 => picks::<16>(g, costs, pad, want_second, best),
            _ => scalar::disparity_picks(g, costs, want_second, best),
        }
    }
}

/// [`disparity_picks`] for boxes of `V` vectors (`16·V` lanes).
#[target_feature(enable = "avx2")]
unsafe fn picks<const V: usize>(
    g: &DisparityGeometry,
    costs: &[u16],
    pad: &[u16],
    want_second: bool,
    best: &mut [u64],
) {
    let (lanes, pixels) = (g.lanes, g.pixels());
    assert!(lanes == 16 * V && pad.len() >= lanes && costs.len() >= pixels * lanes && best.len() >= pixels);
    let (two, all) = (_mm256_set1_epi16(2), _mm256_set1_epi16(-1));
    let (mut pads, mut lane) = ([all; V], [all; V]);
    for v in 0..V {
        // SAFETY: `16·v + 16 <= lanes <= pad.len()`.
        pads[v] = unsafe { _mm256_loadu_si256(pad.as_ptr().add(16 * v) as *const __m256i) };
        let j = (16 * v) as i16;
        lane[v] = _mm256_setr_epi16(
            j,
            j + 1,
            j + 2,
            j + 3,
            j + 4,
            j + 5,
            j + 6,
            j + 7,
            j + 8,
            j + 9,
            j + 10,
            j + 11,
            j + 12,
            j + 13,
            j + 14,
            j + 15,
        );
    }
    for (row, out) in costs.chunks_exact(lanes).zip(&mut best[..pixels]) {
        let mut c = [all; V];
        for v in 0..V {
            // SAFETY: `16·v + 16 <= lanes`, the length of `row`.
            c[v] = _mm256_or_si256(
                unsafe { _mm256_loadu_si256(row.as_ptr().add(16 * v) as *const __m256i) },
                pads[v],
            );
        }
        let mut m = c[0];
        for &c in &c[1..] {
            m = _mm256_min_epu16(m, c);
        }
        let pos = min_epu16(m);
        let cost = _mm_cvtsi128_si32(pos) as u16;
        let vb = _mm256_broadcastw_epi16(pos);
        let mut index = usize::MAX;
        for (v, &c) in c.iter().enumerate() {
            let eq = _mm256_cmpeq_epi16(c, vb);
            let lane = (_mm256_movemask_epi8(eq) as u32 as u64 | 1 << 32).trailing_zeros() as usize / 2;
            index = index.min(if lane < 16 { 16 * v + lane } else { usize::MAX });
        }
        // Not `bool::then`: a closure is not compiled with the function's target features.
        let second = if want_second {
            let vi = _mm256_set1_epi16(index as i16);
            let mut m = all;
            for (&c, &l) in c.iter().zip(&lane) {
                let near = _mm256_cmpgt_epi16(two, _mm256_abs_epi16(_mm256_sub_epi16(l, vi)));
                m = _mm256_min_epu16(m, _mm256_or_si256(c, near));
            }
            let second = _mm_cvtsi128_si32(min_epu16(m)) as u16;
            Some((second != u16::MAX).then_some(second))
        } else {
            None
        };
        *out = Best::pack(index, cost, second);
    }
}

/// `phminposuw` of the 16 lanes: the least in lane 0, its first lane in lane 1.
#[inline]
#[target_feature(enable = "avx2")]
fn min_epu16(m: __m256i) -> __m128i {
    _mm_minpos_epu16(_mm_min_epu16(_mm256_castsi256_si128(m), _mm256_extracti128_si256(m, 1)))
}

/// Lanes `S .. S + 16` of the 32 column sums `lo` (0 .. 16), `hi` (16 .. 32); `mid` is lanes
/// 8 .. 24 (`vperm2i128` of the two), so that each shift is one `vpalignr`.
#[target_feature(enable = "avx2")]
#[inline]
fn window<const S: usize>(lo: __m256i, mid: __m256i, hi: __m256i) -> __m256i {
    // S is a constant once the caller's loop is unrolled; vpalignr shifts by bytes, within
    // each 128-bit half: (mid:lo) gives lanes S .. S + 16 for S < 8, (hi:mid) for S >= 8.
    macro_rules! shift {
        ($($s:literal)*) => {
            match S {
                0 => lo,
                8 => mid,
                $($s => if $s < 8 {
                    _mm256_alignr_epi8::<{ 2 * ($s % 8) }>(mid, lo)
                } else {
                    _mm256_alignr_epi8::<{ 2 * ($s % 8) }>(hi, mid)
                },)*
                _ => unreachable!("a shift of at most 14 lanes"),
            }
        };
    }
    shift!(1 2 3 4 5 6 7 9 10 11 12 13 14)
}

/// The AVX2 twin of `pixel::tile_box` on a tile whose 32 columns lie inside both frames
/// (`kernels::tile_box`): each row's 32 residuals in one vector of bytes (`max − min`), widened
/// to two vectors of 16 × u16 and slid down the rows as column sums; the `2·RX + 1` horizontal
/// taps by `vpalignr` on the sums in registers, folded into `best` by minimum.
///
/// `a` and `b` start at the first residual's pixel of the first row read (`y0 − ry`), `stride_a`
/// and `stride_b` apart; `n = rows + 2·ry` rows are read.
///
/// # Safety
/// AVX2 is present. `a` holds `(n − 1)·stride_a + 32` bytes and `b` `(n − 1)·stride_b + 32`
/// (asserted), `1 <= n <= 22`, `rows <= 8`.
#[target_feature(enable = "avx2")]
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
    // The residual rows widened to 16 bits (columns 0 .. 16, 16 .. 32); rows 0 .. n written
    // before any is read.
    let mut diff_mem = [std::mem::MaybeUninit::<[__m256i; 2]>::uninit(); 22];
    for (k, d) in diff_mem[..n].iter_mut().enumerate() {
        // SAFETY: k < n: the 32 bytes at k·stride lie inside a and b (asserted above).
        let (va, vb) = unsafe {
            (
                _mm256_loadu_si256(a.as_ptr().add(k * stride_a).cast()),
                _mm256_loadu_si256(b.as_ptr().add(k * stride_b).cast()),
            )
        };
        let ad = _mm256_sub_epi8(_mm256_max_epu8(va, vb), _mm256_min_epu8(va, vb));
        d.write([
            _mm256_cvtepu8_epi16(_mm256_castsi256_si128(ad)),
            _mm256_cvtepu8_epi16(_mm256_extracti128_si256::<1>(ad)),
        ]);
    }
    // SAFETY: the first n rows were written just above.
    let diff: &[[__m256i; 2]] = unsafe { std::slice::from_raw_parts(diff_mem.as_ptr().cast(), n) };
    // The column sums (wrapping: the true sums fit 16 bits, 15 · 255).
    let (mut lo, mut hi) = (_mm256_setzero_si256(), _mm256_setzero_si256());
    for d in &diff[..taps] {
        lo = _mm256_add_epi16(lo, d[0]);
        hi = _mm256_add_epi16(hi, d[1]);
    }
    for (r, out) in best[..rows].iter_mut().enumerate() {
        if r > 0 {
            let (new, gone) = (&diff[r - 1 + taps], &diff[r - 1]);
            lo = _mm256_sub_epi16(_mm256_add_epi16(lo, new[0]), gone[0]);
            hi = _mm256_sub_epi16(_mm256_add_epi16(hi, new[1]), gone[1]);
        }
        let mid = _mm256_permute2x128_si256::<0x21>(lo, hi);
        let mut sum = lo;
        macro_rules! tap {
            ($($t:literal)*) => {$(
                if $t <= 2 * RX {
                    sum = _mm256_add_epi16(sum, window::<$t>(lo, mid, hi));
                }
            )*};
        }
        tap!(1 2 3 4 5 6 7 8 9 10 11 12 13 14);
        // SAFETY: out holds 16 u16.
        unsafe {
            let p = out.as_mut_ptr().cast::<__m256i>();
            _mm256_storeu_si256(p, _mm256_min_epu16(_mm256_loadu_si256(p), sum));
        }
    }
}

/// `pshufb` masks that gather channel `ch` of 16 packed RGB pixels from their three 16-byte
/// vectors: `[ch][v]` takes the bytes of vector `v` (lanes of the others are zeroed, 0x80).
pub(in crate::kernels) const RGB_PLANES: [[[u8; 16]; 3]; 3] = {
    let mut m = [[[0x80u8; 16]; 3]; 3];
    let mut ch = 0;
    while ch < 3 {
        let mut pos = 0;
        while pos < 16 {
            let byte = 3 * pos + ch;
            m[ch][byte / 16][pos] = (byte % 16) as u8;
            pos += 1;
        }
        ch += 1;
    }
    m
};

/// The r, g, b bytes of 16 packed RGB pixels (48 bytes at `p`), one vector each.
///
/// # Safety
/// SSSE3 is present (AVX2 implies it); `p` points to 48 readable bytes.
#[target_feature(enable = "avx2")]
#[inline]
pub(in crate::kernels) unsafe fn rgb_planes(p: *const u8) -> [__m128i; 3] {
    // SAFETY: the caller's contract: 48 bytes at p; the masks are 3 × 3 × 16 bytes.
    unsafe {
        let v = [
            _mm_loadu_si128(p.cast()),
            _mm_loadu_si128(p.add(16).cast()),
            _mm_loadu_si128(p.add(32).cast()),
        ];
        std::array::from_fn(|ch| {
            let m = |k: usize| _mm_loadu_si128(RGB_PLANES[ch][k].as_ptr().cast());
            let x = _mm_or_si128(_mm_shuffle_epi8(v[0], m(0)), _mm_shuffle_epi8(v[1], m(1)));
            _mm_or_si128(x, _mm_shuffle_epi8(v[2], m(2)))
        })
    }
}

/// See `scalar::vegetation_bins`: 16 pixels per step, their channels gathered by `pshufb`, eight
/// divisions per vector of f32; the tail by the scalar code.
#[target_feature(enable = "avx2")]
pub(in crate::kernels) unsafe fn vegetation_bins(rgb: &[u8], out: &mut [u16]) {
    let n = out.len().min(rgb.len() / 3);
    let whole = n / 16 * 16;
    let (one, k384) = (_mm256_set1_epi32(1), _mm256_set1_epi32(384));
    for i in (0..whole).step_by(16) {
        // SAFETY: i + 16 <= n: pixels i .. i + 16 (48 bytes) lie inside rgb, and 16 bins inside out.
        unsafe {
            let [r, g, b] = rgb_planes(rgb.as_ptr().add(3 * i));
            let half = |x: __m128i| [_mm256_cvtepu8_epi32(x), _mm256_cvtepu8_epi32(_mm_srli_si128::<8>(x))];
            let (r, g, b) = (half(r), half(g), half(b));
            let q: [__m256i; 2] = std::array::from_fn(|h| {
                let s = _mm256_max_epi32(_mm256_add_epi32(_mm256_add_epi32(r[h], g[h]), b[h]), one);
                let num = _mm256_cvtepi32_ps(_mm256_mullo_epi32(g[h], k384));
                _mm256_cvttps_epi32(_mm256_div_ps(num, _mm256_cvtepi32_ps(s)))
            });
            // packus interleaves the 128-bit halves: put the quarters back in order.
            let bins = _mm256_permute4x64_epi64::<0xD8>(_mm256_packus_epi32(q[0], q[1]));
            _mm256_storeu_si256(out.as_mut_ptr().add(i).cast(), bins);
        }
    }
    scalar::vegetation_bins(&rgb[3 * whole..], &mut out[whole..n]);
}
