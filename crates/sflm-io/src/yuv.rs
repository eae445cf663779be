//! Packed RGB ↔ planar Y'CbCr, ITU-R BT.601 with limited ("studio") range: Y' in 16 ..= 235,
//! Cb and Cr in 16 ..= 240 around 128. It is what `ffmpeg -f yuv4mpegpipe` writes by default
//! for an RGB input (and what it assumes of a Y4M stream without colour metadata, which the
//! format cannot carry).
//!
//! Fixed point with 16 fraction bits; the coefficients come from the BT.601 luma weights
//! `Kr = 0.299`, `Kb = 0.114` (`Kg = 1 − Kr − Kb`), the 219 levels of luma and 224 of chroma.

use sflm_core::CpuLevel;

/// BT.601 red weight.
const KR: f64 = 0.299;
/// BT.601 blue weight.
const KB: f64 = 0.114;
/// BT.601 green weight.
const KG: f64 = 1.0 - KR - KB;

/// `x` in 16.16 fixed point, rounded to nearest.
const fn fx(x: f64) -> i32 {
    let s = x * 65536.0;
    if s >= 0.0 { (s + 0.5) as i32 } else { (s - 0.5) as i32 }
}

const ONE_HALF: i32 = 1 << 15;

// RGB → Y'CbCr. The green weights are what is left of the total so that grey maps exactly to
// Cb = Cr = 128 and white to Y' = 235.
const Y_R: i32 = fx(219.0 / 255.0 * KR);
const Y_B: i32 = fx(219.0 / 255.0 * KB);
const Y_G: i32 = fx(219.0 / 255.0) - Y_R - Y_B;
const CB_R: i32 = fx(-112.0 / 255.0 * KR / (1.0 - KB));
const CB_B: i32 = fx(112.0 / 255.0);
const CB_G: i32 = -CB_R - CB_B;
const CR_B: i32 = fx(-112.0 / 255.0 * KB / (1.0 - KR));
const CR_R: i32 = fx(112.0 / 255.0);
const CR_G: i32 = -CR_R - CR_B;

// Y'CbCr → RGB.
const D_Y: i32 = fx(255.0 / 219.0);
const D_R_CR: i32 = fx(255.0 / 112.0 * (1.0 - KR));
const D_G_CB: i32 = fx(255.0 / 112.0 * (1.0 - KB) * KB / KG);
const D_G_CR: i32 = fx(255.0 / 112.0 * (1.0 - KR) * KR / KG);
const D_B_CB: i32 = fx(255.0 / 112.0 * (1.0 - KB));

/// How the chroma planes are subsampled: `log2` of the horizontal and vertical factors, or no
/// chroma at all (grey).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Chroma {
    /// Luma only.
    None,
    /// `2^sx × 2^sy` pixels share one chroma sample.
    Sub { sx: u32, sy: u32 },
}

impl Chroma {
    /// Width and height of a chroma plane, 0 × 0 when there is none.
    pub(crate) fn plane(self, width: usize, height: usize) -> (usize, usize) {
        match self {
            Chroma::None => (0, 0),
            Chroma::Sub { sx, sy } => (width.div_ceil(1 << sx), height.div_ceil(1 << sy)),
        }
    }
}

/// One frame's planes, as a Y4M frame holds them: `y` of `width × height` samples, `cb` and
/// `cr` of the chroma plane size of `chroma` (empty without chroma).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Planes<'a> {
    pub(crate) y: &'a [u8],
    pub(crate) cb: &'a [u8],
    pub(crate) cr: &'a [u8],
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) chroma: Chroma,
}

/// `v` clamped to `0 ..= 255`: the specification's rounding to a sample.
#[inline]
fn clamp_u8(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// `clamp_u8(v >> 16)`, through 16 bits: `v >> 16` always fits (see the bounds below), and a
/// 16-bit clamp to a byte is one saturating narrowing instruction on NEON (`sqxtun`) and x86
/// (`packuswb`), where a 32-bit clamp takes a minimum, a maximum and two narrowings.
#[inline(always)]
fn narrow(v: i32) -> u8 {
    ((v >> 16) as i16).clamp(0, 255) as u8
}

// The sums `narrow` is given stay within `i32` and their `>> 16` within `i16` for every sample
// triple: the extremes of each channel are at Y' = 0 or 255 with its chroma at 0 or 255.
const _: () = {
    let (y_max, y_min) = (D_Y * (255 - 16) + ONE_HALF, D_Y * -16 + ONE_HALF);
    let extremes = [
        y_max + D_R_CR * 127,
        y_min - D_R_CR * 128,
        y_max + (D_G_CB + D_G_CR) * 128,
        y_min - (D_G_CB + D_G_CR) * 127,
        y_max + D_B_CB * 127,
        y_min - D_B_CB * 128,
    ];
    let mut i = 0;
    while i < extremes.len() {
        assert!(extremes[i] >> 16 <= i16::MAX as i32 && extremes[i] >> 16 >= i16::MIN as i32);
        i += 1;
    }
};

/// One pixel, in the kernels: the specification's arithmetic, rounded by [`narrow`], into `px`.
///
/// Written through `px` rather than returned: a returned `[u8; 3]` is packed into an integer
/// before the loop vectoriser sees it, which then stores it a byte at a time (10.9 aarch64
/// instructions per pixel instead of 4.8).
#[inline(always)]
fn pixel(l: u8, u: u8, v: u8, px: &mut [u8; 3]) {
    let l = D_Y * (i32::from(l) - 16) + ONE_HALF;
    let u = i32::from(u) - 128;
    let v = i32::from(v) - 128;
    px[0] = narrow(l + D_R_CR * v);
    px[1] = narrow(l - D_G_CB * u - D_G_CR * v);
    px[2] = narrow(l + D_B_CB * u);
}

/// Pixels per block of a subsampled or YUYV row: its chroma is spread to one sample per pixel
/// in arrays on the stack, which the 4:4:4 kernel then reads. A multiple of every horizontal
/// subsampling factor (blocks start on a chroma sample); 256 is 3 × 256 bytes of stack and
/// leaves the blocks' overhead at a few instructions per 256 pixels.
const BLOCK: usize = 256;

/// Converts `planes` to packed RGB in `rgb` (`3 × width × height`), with the kernels of `cpu`.
///
/// [`CpuLevel::Scalar`] runs the specification, [`to_rgb_scalar`]: one pixel at a time, its
/// chroma sample found by index. Every other level runs the row kernels (`kernels!`), which
/// give the same bytes (the same arithmetic per pixel, and [`narrow`] rounds as [`clamp_u8`]
/// does; tested over every sample triple) and which LLVM vectorises: baseline NEON on aarch64 (16
/// pixels a step in 76 instructions, the output interleaved by `st3`, where the specification
/// takes 47 a pixel), AVX2 or AVX-512 (`F`, `BW`, `VL`) on x86-64, as the level says
/// (`docs/PERFORMANCE.md`, "Frame reader").
pub(crate) fn to_rgb(planes: Planes<'_>, cpu: CpuLevel, rgb: &mut [u8]) {
    match cpu.clamp_to_supported() {
        CpuLevel::Scalar => to_rgb_scalar(planes, rgb),
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 => {
            // SAFETY: `clamp_to_supported` checked that this CPU has AVX2.
            unsafe { avx2::planes(planes, rgb) }
        }
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx512 => {
            // SAFETY: `clamp_to_supported` checked that this CPU has AVX2, AVX-512 F, BW and VL.
            unsafe { avx512::planes(planes, rgb) }
        }
        _ => portable::planes(planes, rgb),
    }
}

/// Converts one packed YUYV (`Y0 Cb Y1 Cr`, 4:2:2) frame, rows `stride` bytes apart, each
/// holding at least `2 × width` bytes, to packed RGB in `rgb` (`3 × width × height`), with the
/// kernels of `cpu` as [`to_rgb`]; `width` is even.
pub(crate) fn yuyv_to_rgb(yuyv: &[u8], width: usize, height: usize, stride: usize, cpu: CpuLevel, rgb: &mut [u8]) {
    match cpu.clamp_to_supported() {
        CpuLevel::Scalar => yuyv_to_rgb_scalar(yuyv, width, height, stride, rgb),
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx2 => {
            // SAFETY: `clamp_to_supported` checked that this CPU has AVX2.
            unsafe { avx2::yuyv(yuyv, width, height, stride, rgb) }
        }
        #[cfg(target_arch = "x86_64")]
        CpuLevel::Avx512 => {
            // SAFETY: `clamp_to_supported` checked that this CPU has AVX2, AVX-512 F, BW and VL.
            unsafe { avx512::yuyv(yuyv, width, height, stride, rgb) }
        }
        _ => portable::yuyv(yuyv, width, height, stride, rgb),
    }
}

/// The specification of [`to_rgb`], as the conversion was first written: one pixel at a time,
/// its chroma sample found by index, 16.16 fixed point rounded by [`clamp_u8`].
pub(crate) fn to_rgb_scalar(planes: Planes<'_>, rgb: &mut [u8]) {
    let Planes {
        y,
        cb,
        cr,
        width,
        height,
        chroma,
    } = planes;
    if width == 0 {
        return;
    }
    let rows = rgb.chunks_exact_mut(3 * width).zip(y.chunks_exact(width)).take(height);
    match chroma {
        Chroma::None => {
            for (out, luma) in rows {
                for (px, &l) in out.chunks_exact_mut(3).zip(luma) {
                    let g = clamp_u8((D_Y * (i32::from(l) - 16) + ONE_HALF) >> 16);
                    px.copy_from_slice(&[g, g, g]);
                }
            }
        }
        Chroma::Sub { sx, sy } => {
            let (cw, _) = chroma.plane(width, height);
            for (row, (out, luma)) in rows.enumerate() {
                let c0 = (row >> sy) * cw;
                let (cb_row, cr_row) = (&cb[c0..c0 + cw], &cr[c0..c0 + cw]);
                for (x, (px, &l)) in out.chunks_exact_mut(3).zip(luma).enumerate() {
                    let l = D_Y * (i32::from(l) - 16) + ONE_HALF;
                    let u = i32::from(cb_row[x >> sx]) - 128;
                    let v = i32::from(cr_row[x >> sx]) - 128;
                    px[0] = clamp_u8((l + D_R_CR * v) >> 16);
                    px[1] = clamp_u8((l - D_G_CB * u - D_G_CR * v) >> 16);
                    px[2] = clamp_u8((l + D_B_CB * u) >> 16);
                }
            }
        }
    }
}

/// The specification of [`yuyv_to_rgb`]: each pixel's samples found by index in its row (`Y'`
/// at byte `2x`, `Cb` and `Cr` at bytes 1 and 3 of its pair's quadruple), then
/// [`to_rgb_scalar`]'s arithmetic.
pub(crate) fn yuyv_to_rgb_scalar(yuyv: &[u8], width: usize, height: usize, stride: usize, rgb: &mut [u8]) {
    if width == 0 {
        return;
    }
    for (row, out) in rgb.chunks_exact_mut(3 * width).take(height).enumerate() {
        let line = &yuyv[row * stride..];
        for (x, px) in out.chunks_exact_mut(3).enumerate() {
            let l = D_Y * (i32::from(line[2 * x]) - 16) + ONE_HALF;
            let u = i32::from(line[4 * (x / 2) + 1]) - 128;
            let v = i32::from(line[4 * (x / 2) + 3]) - 128;
            px[0] = clamp_u8((l + D_R_CR * v) >> 16);
            px[1] = clamp_u8((l - D_G_CB * u - D_G_CR * v) >> 16);
            px[2] = clamp_u8((l + D_B_CB * u) >> 16);
        }
    }
}

/// The row kernels, once per instruction set: the same source compiled with the target
/// features given (none: the architecture's baseline, which on aarch64 includes NEON).
///
/// Row by row, each through a loop with no index arithmetic and no bounds check inside it, so
/// that LLVM vectorises it. Subsampled and YUYV rows are converted in blocks of [`BLOCK`]
/// pixels whose chroma is first spread to one sample per pixel: every pixel then goes through
/// the one 4:4:4 loop, whose output interleaving LLVM vectorises where a pair of pixels per
/// chroma sample (six output bytes per step) it does not.
macro_rules! kernels {
    ($(#[$feature:meta])*) => {
        use super::{BLOCK, Chroma, D_Y, ONE_HALF, Planes, narrow, pixel};

        /// [`super::to_rgb`]'s row kernels.
        $(#[$feature])*
        pub(super) fn planes(planes: Planes<'_>, rgb: &mut [u8]) {
            let Planes {
                y,
                cb,
                cr,
                width,
                height,
                chroma,
            } = planes;
            if width == 0 {
                return;
            }
            let rows = rgb.chunks_exact_mut(3 * width).zip(y.chunks_exact(width)).take(height);
            match chroma {
                Chroma::None => {
                    for (out, luma) in rows {
                        row_mono(luma, out.as_chunks_mut::<3>().0);
                    }
                }
                Chroma::Sub { sx, sy } => {
                    let (cw, _) = chroma.plane(width, height);
                    for (row, (out, luma)) in rows.enumerate() {
                        let c0 = (row >> sy) * cw;
                        let (cb_row, cr_row) = (&cb[c0..c0 + cw], &cr[c0..c0 + cw]);
                        let out = out.as_chunks_mut::<3>().0;
                        if sx == 0 {
                            run_444(luma, cb_row, cr_row, out);
                        } else {
                            row_subsampled(luma, cb_row, cr_row, sx, out);
                        }
                    }
                }
            }
        }

        /// [`super::yuyv_to_rgb`]'s row kernel: block by block, each `Y0 Cb Y1 Cr` quadruple
        /// to two luma samples and its chroma twice, then [`run_444`].
        $(#[$feature])*
        pub(super) fn yuyv(yuyv: &[u8], width: usize, height: usize, stride: usize, rgb: &mut [u8]) {
            if width == 0 {
                return;
            }
            let (mut y, mut u, mut v) = ([0u8; BLOCK], [0u8; BLOCK], [0u8; BLOCK]);
            for (line, out) in yuyv.chunks(stride).zip(rgb.chunks_exact_mut(3 * width).take(height)) {
                let quads = line[..2 * width].as_chunks::<4>().0;
                for (quads, out) in quads.chunks(BLOCK / 2).zip(out.as_chunks_mut::<3>().0.chunks_mut(BLOCK)) {
                    let n = out.len();
                    let pairs = y.as_chunks_mut::<2>().0.iter_mut().zip(u.as_chunks_mut::<2>().0).zip(v.as_chunks_mut::<2>().0);
                    for (((y, u), v), &[y0, cb, y1, cr]) in pairs.zip(quads) {
                        (*y, *u, *v) = ([y0, y1], [cb, cb], [cr, cr]);
                    }
                    run_444(&y[..n], &u[..n], &v[..n], out);
                }
            }
        }

        /// One row of grey: `Y'` alone, `R = G = B`.
        $(#[$feature])*
        #[inline]
        fn row_mono(luma: &[u8], out: &mut [[u8; 3]]) {
            for (px, &l) in out.iter_mut().zip(luma) {
                let g = narrow(D_Y * (i32::from(l) - 16) + ONE_HALF);
                *px = [g, g, g];
            }
        }

        /// Pixels of one sample each of `luma`, `cb` and `cr` to `out`, as many as the shortest
        /// holds: the loop every chroma format goes through.
        $(#[$feature])*
        #[inline]
        fn run_444(luma: &[u8], cb: &[u8], cr: &[u8], out: &mut [[u8; 3]]) {
            for (((px, &l), &u), &v) in out.iter_mut().zip(luma).zip(cb).zip(cr) {
                pixel(l, u, v, px);
            }
        }

        /// One row whose chroma is shared by `2^sx` pixels (`sx ≥ 1`): block by block, the
        /// chroma spread to one sample per pixel, then [`run_444`].
        $(#[$feature])*
        #[inline]
        fn row_subsampled(luma: &[u8], cb: &[u8], cr: &[u8], sx: u32, out: &mut [[u8; 3]]) {
            let (mut u, mut v) = ([0u8; BLOCK], [0u8; BLOCK]);
            let per_block = BLOCK >> sx;
            let blocks = luma.chunks(BLOCK).zip(out.chunks_mut(BLOCK));
            for ((l, o), (cb, cr)) in blocks.zip(cb.chunks(per_block).zip(cr.chunks(per_block))) {
                let (u, v) = (&mut u[..l.len()], &mut v[..l.len()]);
                spread(cb, sx, u);
                spread(cr, sx, v);
                run_444(l, u, v, o);
            }
        }

        /// `dst[i] = src[i >> sx]` for every `i` of `dst` (`src` long enough: `dst.len()`
        /// rounded up to `2^sx`, divided by it). Halving, every Y4M and V4L2 subsampled
        /// format's, has its own loop, which LLVM vectorises.
        $(#[$feature])*
        #[inline]
        fn spread(src: &[u8], sx: u32, dst: &mut [u8]) {
            if sx == 1 {
                let (pairs, tail) = dst.as_chunks_mut::<2>();
                for (d, &s) in pairs.iter_mut().zip(src) {
                    *d = [s, s];
                }
                if let (Some(t), Some(&s)) = (tail.first_mut(), src.get(pairs.len())) {
                    *t = s;
                }
            } else {
                for (d, &s) in dst.chunks_mut(1 << sx).zip(src) {
                    d.fill(s);
                }
            }
        }
    };
}

/// The kernels for the architecture's baseline (NEON on aarch64, SSE2 on x86-64).
mod portable {
    kernels!();
}

/// The kernels compiled for AVX2.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    kernels!(#[target_feature(enable = "avx2")]);
}

/// The kernels compiled for AVX-512 (F, BW, VL): 64-byte vectors and their narrowing.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    kernels!(#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl")]);
}

/// Converts packed RGB (`3 × width × height`) to planes: `y` gets `width × height` samples,
/// `cb` and `cr` the chroma plane size of `chroma`, each sample the mean over the pixels it
/// covers (fewer at odd right and bottom edges). The vectors are resized, not reallocated once
/// large enough.
pub(crate) fn from_rgb(
    rgb: &[u8],
    width: usize,
    height: usize,
    chroma: Chroma,
    y: &mut Vec<u8>,
    cb: &mut Vec<u8>,
    cr: &mut Vec<u8>,
) {
    y.resize(width * height, 0);
    for (luma, px) in y.iter_mut().zip(rgb.chunks_exact(3)) {
        let (r, g, b) = (i32::from(px[0]), i32::from(px[1]), i32::from(px[2]));
        *luma = clamp_u8(16 + ((Y_R * r + Y_G * g + Y_B * b + ONE_HALF) >> 16));
    }
    let (cw, ch) = chroma.plane(width, height);
    cb.resize(cw * ch, 0);
    cr.resize(cw * ch, 0);
    let Chroma::Sub { sx, sy } = chroma else {
        return;
    };
    for cy in 0..ch {
        let rows = (cy << sy)..((cy + 1) << sy).min(height);
        for cx in 0..cw {
            let cols = (cx << sx)..((cx + 1) << sx).min(width);
            let (mut su, mut sv, mut n) = (0i32, 0i32, 0i32);
            for row in rows.clone() {
                for col in cols.clone() {
                    let px = &rgb[3 * (row * width + col)..][..3];
                    let (r, g, b) = (i32::from(px[0]), i32::from(px[1]), i32::from(px[2]));
                    su += CB_R * r + CB_G * g + CB_B * b;
                    sv += CR_R * r + CR_G * g + CR_B * b;
                    n += 1;
                }
            }
            // Rounded mean: floor(s / (n · 2^16) + 1/2).
            let d = n << 16;
            cb[cy * cw + cx] = clamp_u8(128 + (su + d / 2).div_euclid(d));
            cr[cy * cw + cx] = clamp_u8(128 + (sv + d / 2).div_euclid(d));
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use proptest::prelude::*;

    use super::*;

    /// Every chroma layout the readers use (mono, 4:4:4, 4:2:2, 4:2:0), and 4:1:1, which none
    /// does, for the general spreading.
    const LAYOUTS: [Chroma; 5] = [
        Chroma::None,
        Chroma::Sub { sx: 0, sy: 0 },
        Chroma::Sub { sx: 1, sy: 0 },
        Chroma::Sub { sx: 1, sy: 1 },
        Chroma::Sub { sx: 2, sy: 0 },
    ];

    /// `n` bytes of the xorshift64 sequence from `state` (not 0): any fixed sequence over the
    /// whole byte range does.
    pub(crate) fn noise(n: usize, state: &mut u64) -> Vec<u8> {
        (0..n)
            .map(|_| {
                *state ^= *state << 13;
                *state ^= *state >> 7;
                *state ^= *state << 17;
                (*state >> 24) as u8
            })
            .collect()
    }

    /// Every kernel to check against the specification: the baseline build (what aarch64 runs
    /// at [`CpuLevel::Neon`]; on x86-64 no level runs it, but it is checked all the same), then
    /// [`to_rgb`] at every SIMD level this CPU has.
    fn kernels() -> Vec<(String, Option<CpuLevel>)> {
        let levels = CpuLevel::all_supported().into_iter().filter(|&l| l != CpuLevel::Scalar);
        std::iter::once(("baseline".to_owned(), None))
            .chain(levels.map(|l| (l.as_str().to_owned(), Some(l))))
            .collect()
    }

    /// The first byte of `fast` that differs from `spec`, as `(x, y, channel)` of a frame
    /// `width` pixels wide, and the two values.
    fn first_difference(fast: &[u8], spec: &[u8], width: usize) -> Option<String> {
        let i = (0..fast.len()).find(|&i| fast[i] != spec[i])?;
        let px = i / 3;
        Some(format!(
            "pixel ({}, {}) channel {}: {} against the specification's {}",
            px % width,
            px / width,
            i % 3,
            fast[i],
            spec[i]
        ))
    }

    /// Every kernel's conversion of the same planes against the specification's; panics with
    /// the first pixel that differs.
    fn assert_same(y: &[u8], cb: &[u8], cr: &[u8], width: usize, height: usize, chroma: Chroma) {
        let planes = Planes {
            y,
            cb,
            cr,
            width,
            height,
            chroma,
        };
        let mut spec = vec![1u8; 3 * width * height];
        to_rgb_scalar(planes, &mut spec);
        for (name, level) in kernels() {
            let mut fast = vec![0u8; 3 * width * height];
            match level {
                None => portable::planes(planes, &mut fast),
                Some(level) => to_rgb(planes, level, &mut fast),
            }
            if let Some(d) = first_difference(&fast, &spec, width) {
                panic!("{name}, {chroma:?} {width}×{height}: {d}");
            }
        }
    }

    /// The same for a YUYV frame.
    fn assert_same_yuyv(yuyv: &[u8], width: usize, height: usize, stride: usize) {
        let mut spec = vec![1u8; 3 * width * height];
        yuyv_to_rgb_scalar(yuyv, width, height, stride, &mut spec);
        for (name, level) in kernels() {
            let mut fast = vec![0u8; 3 * width * height];
            match level {
                None => portable::yuyv(yuyv, width, height, stride, &mut fast),
                Some(level) => yuyv_to_rgb(yuyv, width, height, stride, level, &mut fast),
            }
            if let Some(d) = first_difference(&fast, &spec, width) {
                panic!("{name}, YUYV {width}×{height} stride {stride}: {d}");
            }
        }
    }

    #[test]
    fn every_sample_triple_converts_as_the_specification_does() {
        // 4:4:4 frames of 256 × 256 pixels, Y' along x and Cr along y, one per Cb: all 2^24
        // triples, so every clamp and rounding boundary is crossed.
        let luma: Vec<u8> = (0..256 * 256).map(|i| i as u8).collect();
        let cr: Vec<u8> = (0..256 * 256).map(|i| (i / 256) as u8).collect();
        for u in 0..=255u8 {
            let cb = vec![u; 256 * 256];
            assert_same(&luma, &cb, &cr, 256, 256, Chroma::Sub { sx: 0, sy: 0 });
        }
        assert_same(&luma, &[], &[], 256, 256, Chroma::None);
    }

    #[test]
    fn every_yuyv_sample_triple_converts_as_the_specification_does() {
        // Rows of 256 quadruples (512 pixels): Y0 = Y1 along the row with Cr, one row per Cb,
        // 256 rows per frame; each quadruple's two pixels are the same triple, all 2^24 of them.
        let (width, height) = (512, 256);
        let mut yuyv = vec![0u8; 2 * width * height];
        for cr in 0..=255u8 {
            for (cb, row) in yuyv.chunks_exact_mut(2 * width).enumerate() {
                for (l, q) in row.chunks_exact_mut(4).enumerate() {
                    q.copy_from_slice(&[l as u8, cb as u8, l as u8, cr]);
                }
            }
            assert_same_yuyv(&yuyv, width, height, 2 * width);
        }
    }

    #[test]
    fn a_seeded_640_by_480_frame_converts_as_the_specification_does() {
        let mut state = 0x9e37_79b9_7f4a_7c15;
        let (w, h) = (640, 480);
        for chroma in LAYOUTS {
            let (cw, ch) = chroma.plane(w, h);
            let (y, cb, cr) = (
                noise(w * h, &mut state),
                noise(cw * ch, &mut state),
                noise(cw * ch, &mut state),
            );
            assert_same(&y, &cb, &cr, w, h, chroma);
        }
        assert_same_yuyv(&noise(2 * w * h, &mut state), w, h, 2 * w);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn random_planes_of_any_size_convert_as_the_specification_does(
            layout in 0..LAYOUTS.len(),
            // Up to three blocks, so that odd tails within a block and blocks after the first
            // are both met.
            width in 1usize..=3 * BLOCK + 3,
            height in 1usize..=5,
            seed in any::<u64>(),
        ) {
            let chroma = LAYOUTS[layout];
            let (cw, ch) = chroma.plane(width, height);
            let mut state = seed | 1;
            let (y, cb, cr) = (noise(width * height, &mut state), noise(cw * ch, &mut state), noise(cw * ch, &mut state));
            assert_same(&y, &cb, &cr, width, height, chroma);
        }

        #[test]
        fn random_yuyv_frames_of_any_size_and_stride_convert_as_the_specification_does(
            pairs in 1usize..=3 * BLOCK / 2 + 3,
            height in 1usize..=5,
            // Driver padding: up to 13 bytes after each row, the last row's included or not.
            padding in 0usize..=13,
            last_padded in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let width = 2 * pairs;
            let stride = 2 * width + padding;
            let len = stride * height - if last_padded { 0 } else { padding };
            let mut state = seed | 1;
            assert_same_yuyv(&noise(len, &mut state), width, height, stride);
        }
    }

    #[test]
    fn coefficients_are_the_bt601_limited_range_ones() {
        // The usual published values, to 3 decimals.
        let f = |c: i32| c as f64 / 65536.0;
        assert!((f(D_Y) - 1.164).abs() < 5e-4);
        assert!((f(D_R_CR) - 1.596).abs() < 5e-4);
        assert!((f(D_G_CB) - 0.392).abs() < 5e-4);
        assert!((f(D_G_CR) - 0.813).abs() < 5e-4);
        assert!((f(D_B_CB) - 2.017).abs() < 5e-4);
        assert!((f(Y_R) * 255.0 - 65.481).abs() < 5e-3);
        assert!((f(Y_G) * 255.0 - 128.553).abs() < 5e-3);
        assert!((f(Y_B) * 255.0 - 24.966).abs() < 5e-3);
        assert!((f(CB_R) * 255.0 + 37.797).abs() < 5e-3);
        assert!((f(CR_G) * 255.0 + 93.786).abs() < 5e-3);
    }

    #[test]
    fn black_white_and_grey_map_to_the_range_ends() {
        let c = Chroma::Sub { sx: 0, sy: 0 };
        let (mut y, mut u, mut v) = (Vec::new(), Vec::new(), Vec::new());
        from_rgb(
            &[0, 0, 0, 255, 255, 255, 128, 128, 128],
            3,
            1,
            c,
            &mut y,
            &mut u,
            &mut v,
        );
        assert_eq!(y, [16, 235, 126]);
        assert_eq!(u, [128; 3]);
        assert_eq!(v, [128; 3]);
        for level in CpuLevel::all_supported() {
            let mut rgb = [0u8; 9];
            let planes = Planes {
                y: &y,
                cb: &u,
                cr: &v,
                width: 3,
                height: 1,
                chroma: c,
            };
            to_rgb(planes, level, &mut rgb);
            assert_eq!(rgb, [0, 0, 0, 255, 255, 255, 128, 128, 128], "{level:?}");
        }
        // Pure red is Cr = 240, pure blue Cb = 240.
        from_rgb(&[255, 0, 0, 0, 0, 255], 2, 1, c, &mut y, &mut u, &mut v);
        assert_eq!((v[0], u[1]), (240, 240));
    }
}
