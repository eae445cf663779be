//! Packed RGB ↔ planar Y'CbCr, ITU-R BT.601 with limited ("studio") range: Y' in 16 ..= 235,
//! Cb and Cr in 16 ..= 240 around 128. It is what `ffmpeg -f yuv4mpegpipe` writes by default
//! for an RGB input (and what it assumes of a Y4M stream without colour metadata, which the
//! format cannot carry).
//!
//! Fixed point with 16 fraction bits; the coefficients come from the BT.601 luma weights
//! `Kr = 0.299`, `Kb = 0.114` (`Kg = 1 − Kr − Kb`), the 219 levels of luma and 224 of chroma.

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

#[inline]
fn clamp_u8(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// Pixels per block of a subsampled row: its chroma is spread to one sample per pixel in two
/// arrays on the stack, which the 4:4:4 kernel then reads. A multiple of every horizontal
/// subsampling factor (blocks start on a chroma sample); 256 is 2 × 256 bytes of stack and
/// leaves the blocks' overhead at a few instructions per 256 pixels.
const BLOCK: usize = 256;

/// Converts planes `y` (`width × height`), `cb`, `cr` (the chroma plane size of `chroma`) to
/// packed RGB in `rgb` (`3 × width × height`).
///
/// Row by row, each through a kernel with no index arithmetic and no bounds check inside its
/// pixel loop, which LLVM vectorises (NEON: four pixels per 32-bit lane group, the output
/// interleaved by `st3`; SSE2 on x86-64): about 7 aarch64 instructions per pixel for 4:4:4,
/// against 47 for the per-pixel indexed loop this replaced (`docs/PERFORMANCE.md`). The
/// arithmetic per pixel is unchanged, so is every output byte (`to_rgb_reference` in the tests).
pub(crate) fn to_rgb(y: &[u8], cb: &[u8], cr: &[u8], width: usize, height: usize, chroma: Chroma, rgb: &mut [u8]) {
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

/// One row of grey: `Y'` alone, `R = G = B`.
fn row_mono(luma: &[u8], out: &mut [[u8; 3]]) {
    for (px, &l) in out.iter_mut().zip(luma) {
        let g = clamp_u8((D_Y * (i32::from(l) - 16) + ONE_HALF) >> 16);
        *px = [g, g, g];
    }
}

/// Pixels of one sample each of `luma`, `cb` and `cr` to `out`, as many as the shortest holds:
/// the kernel every chroma format goes through.
#[inline(always)]
fn run_444(luma: &[u8], cb: &[u8], cr: &[u8], out: &mut [[u8; 3]]) {
    for (((px, &l), &u), &v) in out.iter_mut().zip(luma).zip(cb).zip(cr) {
        let l = D_Y * (i32::from(l) - 16) + ONE_HALF;
        let u = i32::from(u) - 128;
        let v = i32::from(v) - 128;
        *px = [
            clamp_u8((l + D_R_CR * v) >> 16),
            clamp_u8((l - D_G_CB * u - D_G_CR * v) >> 16),
            clamp_u8((l + D_B_CB * u) >> 16),
        ];
    }
}

/// One row whose chroma is shared by `2^sx` pixels (`sx ≥ 1`): block by block, the chroma
/// spread to one sample per pixel, then [`run_444`].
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

/// `dst[i] = src[i >> sx]` for every `i` of `dst` (`src` long enough: `dst.len()` rounded up to
/// `2^sx`, divided by it). Halving, every Y4M and V4L2 subsampled format's, has its own loop,
/// which LLVM vectorises.
#[inline(always)]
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

    /// The conversion as it was first written, the specification [`to_rgb`] must match byte
    /// for byte: one pixel at a time, its chroma sample found by index.
    pub(crate) fn to_rgb_reference(
        y: &[u8],
        cb: &[u8],
        cr: &[u8],
        width: usize,
        height: usize,
        chroma: Chroma,
        rgb: &mut [u8],
    ) {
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

    /// Both conversions of the same planes; panics with the first pixel that differs.
    fn assert_same(y: &[u8], cb: &[u8], cr: &[u8], width: usize, height: usize, chroma: Chroma) {
        let mut fast = vec![0u8; 3 * width * height];
        let mut reference = vec![1u8; 3 * width * height];
        to_rgb(y, cb, cr, width, height, chroma, &mut fast);
        to_rgb_reference(y, cb, cr, width, height, chroma, &mut reference);
        if let Some(i) = (0..fast.len()).find(|&i| fast[i] != reference[i]) {
            let px = i / 3;
            panic!(
                "{chroma:?} {width}×{height}: pixel ({}, {}) channel {}: {} against the reference's {}",
                px % width,
                px / width,
                i % 3,
                fast[i],
                reference[i]
            );
        }
    }

    #[test]
    fn every_sample_triple_converts_as_the_reference_does() {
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
    fn a_seeded_640_by_480_frame_converts_as_the_reference_does() {
        let mut state = 0x9e37_79b9_7f4a_7c15;
        for chroma in LAYOUTS {
            let (w, h) = (640, 480);
            let (cw, ch) = chroma.plane(w, h);
            let (y, cb, cr) = (noise(w * h, &mut state), noise(cw * ch, &mut state), noise(cw * ch, &mut state));
            assert_same(&y, &cb, &cr, w, h, chroma);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn random_planes_of_any_size_convert_as_the_reference_does(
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
        let mut rgb = [0u8; 9];
        to_rgb(&y, &u, &v, 3, 1, c, &mut rgb);
        assert_eq!(rgb, [0, 0, 0, 255, 255, 255, 128, 128, 128]);
        // Pure red is Cr = 240, pure blue Cb = 240.
        from_rgb(&[255, 0, 0, 0, 0, 255], 2, 1, c, &mut y, &mut u, &mut v);
        assert_eq!((v[0], u[1]), (240, 240));
    }
}
