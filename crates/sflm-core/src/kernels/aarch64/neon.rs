//! The NEON kernels (aarch64): the projection costs, 8 candidate shifts per vector, and the
//! block matcher's tile costs, 16 per vector of bytes.
//!
//! The twins of `avx2.rs`'s functions of the same name, with the scalar ones of
//! `kernels/scalar.rs` as the specification; the other kernel families run the scalar code on
//! aarch64. Called only from the dispatch in `kernels/mod.rs`, which checks the level and sizes.

use std::arch::aarch64::*;

use crate::kernels::geometry::{Best, DisparityGeometry, TileGeometry, WindowBlocks, b_index};

const LANE: [u16; 8] = [0, 1, 2, 3, 4, 5, 6, 7];

/// The NEON twin of `avx2::projection_costs`: 8 candidates per vector, up to eight vectors
/// (64 candidates) per pass, `vaba` (absolute difference and accumulate) in the column loop.
#[target_feature(enable = "neon")]
#[allow(clippy::too_many_arguments)]
pub(in crate::kernels) unsafe fn projection_costs(
    a: &[u16],
    b: &[u16],
    g: &WindowBlocks,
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
    g: &WindowBlocks,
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
pub(in crate::kernels) unsafe fn tile_costs(g: &TileGeometry, a_rows: &[u8], b_rows: &[u8], out: &mut [u16]) {
    let (t, a_len, b_stride, band, reversed) = (g.t, g.a_len, g.b_stride, g.band, g.reversed);
    let (tiles_x, lanes) = (g.tiles_x, g.lanes);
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

/// See `scalar::disparity_picks` and the AVX2 twin: 8 candidates per vector, the minimum by
/// `uminv`, its first lane by a bit scan of the compare narrowed to bytes (8 bits per lane).
#[target_feature(enable = "neon")]
pub(in crate::kernels) unsafe fn disparity_picks(
    g: &DisparityGeometry,
    costs: &[u16],
    pad: &[u16],
    want_second: bool,
    best: &mut [u64],
) {
    let (lanes, pixels) = (g.lanes, g.pixels());
    assert!(lanes.is_multiple_of(8) && pad.len() >= lanes && costs.len() >= pixels * lanes && best.len() >= pixels);
    const LANE: [u16; 8] = [0, 1, 2, 3, 4, 5, 6, 7];
    // SAFETY: LANE holds 8 values.
    let lane = unsafe { vld1q_u16(LANE.as_ptr()) };
    let one = vdupq_n_u16(1);
    for (p, out) in best[..pixels].iter_mut().enumerate() {
        // SAFETY: box p's lanes lie inside `costs` and `pad` holds `lanes` values (asserted).
        let load = |j: usize| unsafe {
            vorrq_u16(
                vld1q_u16(costs.as_ptr().add(p * lanes + j)),
                vld1q_u16(pad.as_ptr().add(j)),
            )
        };
        let mut m = vdupq_n_u16(u16::MAX);
        for j in (0..lanes).step_by(8) {
            m = vminq_u16(m, load(j));
        }
        let cost = vminvq_u16(m);
        let vb = vdupq_n_u16(cost);
        let mut index = 0;
        for j in (0..lanes).step_by(8) {
            let mask = vget_lane_u64::<0>(vreinterpret_u64_u8(vshrn_n_u16::<4>(vceqq_u16(load(j), vb))));
            if mask != 0 {
                index = j + mask.trailing_zeros() as usize / 8;
                break;
            }
        }
        let second = want_second.then(|| {
            let vi = vdupq_n_u16(index as u16);
            let mut m = vdupq_n_u16(u16::MAX);
            for j in (0..lanes).step_by(8) {
                let l = vaddq_u16(lane, vdupq_n_u16(j as u16));
                let near = vcleq_u16(vabdq_u16(l, vi), one);
                m = vminq_u16(m, vorrq_u16(load(j), near));
            }
            let second = vminvq_u16(m);
            (second != u16::MAX).then_some(second)
        });
        *out = Best::pack(index, cost, second);
    }
}

/// Window `T` (columns `T .. T + 8` of the 32 in `c`) of four vectors of 16-bit sums.
#[target_feature(enable = "neon")]
#[inline]
fn window<const T: usize>(c: &[uint16x8_t; 4], first: usize) -> uint16x8_t {
    // T and first are constants once the caller's loops are unrolled: one `ext` each.
    let (a, b) = (c[first + T / 8], c[(first + T / 8 + 1).min(3)]);
    match T % 8 {
        0 => a,
        1 => vextq_u16::<1>(a, b),
        2 => vextq_u16::<2>(a, b),
        3 => vextq_u16::<3>(a, b),
        4 => vextq_u16::<4>(a, b),
        5 => vextq_u16::<5>(a, b),
        6 => vextq_u16::<6>(a, b),
        _ => vextq_u16::<7>(a, b),
    }
}

/// The NEON twin of `pixel::tile_box` on a tile whose 32 columns lie inside both frames: the
/// residual rows by `vabd`, their column sums slid down the rows (`vaddw`, `vsubw`), the
/// `2·RX + 1` horizontal taps by `ext` on the sums in registers, folded into `best` by minimum.
///
/// `a` and `b` start at the first residual's pixel of the first row read (`y0 − ry`), `stride_a`
/// and `stride_b` apart; `n = rows + 2·ry` rows are read.
///
/// # Safety
/// `a` holds `(n − 1)·stride_a + 32` bytes and `b` `(n − 1)·stride_b + 32` (asserted),
/// `n <= 22`, `rows <= 8`.
#[target_feature(enable = "neon")]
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
    assert!((1..=22).contains(&n) && rows <= 8 && RX <= 7);
    assert!(a.len() >= (n - 1) * stride_a + 32 && b.len() >= (n - 1) * stride_b + 32);
    let taps = 2 * ry + 1;
    // Rows 0 .. n written before any is read: no zeroing.
    let mut rows_mem = [std::mem::MaybeUninit::<[uint8x16_t; 2]>::uninit(); 22];
    for (k, d) in rows_mem[..n].iter_mut().enumerate() {
        // SAFETY: k < n: the 32 bytes at k·stride lie inside a and b (asserted above).
        unsafe {
            let (pa, pb) = (a.as_ptr().add(k * stride_a), b.as_ptr().add(k * stride_b));
            d.write([
                vabdq_u8(vld1q_u8(pa), vld1q_u8(pb)),
                vabdq_u8(vld1q_u8(pa.add(16)), vld1q_u8(pb.add(16))),
            ]);
        }
    }
    // SAFETY: the first n rows were written just above.
    let diff: &[[uint8x16_t; 2]] = unsafe { std::slice::from_raw_parts(rows_mem.as_ptr().cast(), n) };
    let mut c = [vdupq_n_u16(0); 4];
    let add = |c: &mut [uint16x8_t; 4], d: &[uint8x16_t; 2]| {
        c[0] = vaddw_u8(c[0], vget_low_u8(d[0]));
        c[1] = vaddw_high_u8(c[1], d[0]);
        c[2] = vaddw_u8(c[2], vget_low_u8(d[1]));
        c[3] = vaddw_high_u8(c[3], d[1]);
    };
    for d in &diff[..taps] {
        add(&mut c, d);
    }
    for (r, out) in best[..rows].iter_mut().enumerate() {
        if r > 0 {
            add(&mut c, &diff[r - 1 + taps]);
            let g = &diff[r - 1];
            c[0] = vsubw_u8(c[0], vget_low_u8(g[0]));
            c[1] = vsubw_high_u8(c[1], g[0]);
            c[2] = vsubw_u8(c[2], vget_low_u8(g[1]));
            c[3] = vsubw_high_u8(c[3], g[1]);
        }
        let (mut lo, mut hi) = (c[0], c[1]);
        macro_rules! tap {
            ($($t:literal)*) => {$(
                if $t <= 2 * RX {
                    lo = vaddq_u16(lo, window::<$t>(&c, 0));
                    hi = vaddq_u16(hi, window::<$t>(&c, 1));
                }
            )*};
        }
        tap!(1 2 3 4 5 6 7 8 9 10 11 12 13 14);
        // SAFETY: out holds 16 u16.
        unsafe {
            let p = out.as_mut_ptr();
            vst1q_u16(p, vminq_u16(vld1q_u16(p), lo));
            vst1q_u16(p.add(8), vminq_u16(vld1q_u16(p.add(8)), hi));
        }
    }
}
