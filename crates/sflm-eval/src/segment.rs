//! The paper's ground-truth segmentation (§3.1): leaves in front of a magenta backdrop.
//!
//! The panorama of a pass is blurred with an 11×11 Gaussian "to reduce noise", then every pixel
//! whose hue lies strictly between 260° and 340° with a saturation above 20 % is backdrop; the
//! leaf mask is the complement.
//!
//! * **Blur.** The paper gives only the kernel size. As OpenCV's `GaussianBlur` with `sigma = 0`
//!   does, the sigma is derived from the size: `0.3·((11 − 1)·0.5 − 1) + 0.8 = 2.0` px, in both
//!   directions; the kernel is separable, normalised to sum 1, and the border is mirrored
//!   without repeating the edge pixel (OpenCV's default `BORDER_REFLECT_101`: `dcb|abcd|cba`).
//!   Arithmetic is in `f32`, rounded to nearest; OpenCV's 8-bit fixed-point path can differ by
//!   one grey level.
//! * **HSV.** The standard hexcone definition, which is also OpenCV's for floating-point input:
//!   `V = max(R, G, B)`, `S = (V − min) / V` (0 for black), hue in degrees in `[0, 360)` from the
//!   channel that holds the maximum (red first, then green, on ties). Grey pixels have `S = 0`
//!   and are never backdrop. OpenCV's 8-bit `cvtColor` halves the hue (0..180) and scales `S` to
//!   0..255; the thresholds here are in the paper's units (degrees, fraction), so no such
//!   scaling applies.

use image::{GrayImage, Rgb, RgbImage};
use sflm_core::check_range;

use crate::EvalError;

/// Parameters of the segmentation; [`SegmentParams::default`] is the paper's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentParams {
    /// Side of the Gaussian kernel, odd, pixels; 1 turns the blur off (paper: 11).
    pub blur_ksize: usize,
    /// Standard deviation of the Gaussian, pixels (OpenCV's default for 11: 2.0).
    pub blur_sigma_px: f64,
    /// Backdrop hues lie strictly above this, degrees (paper: 260).
    pub hue_min_deg: f64,
    /// Backdrop hues lie strictly below this, degrees (paper: 340).
    pub hue_max_deg: f64,
    /// Backdrop saturations lie strictly above this, as a fraction 0..1 (paper: 0.20).
    pub saturation_min: f64,
}

impl Default for SegmentParams {
    fn default() -> Self {
        Self {
            blur_ksize: 11,
            blur_sigma_px: opencv_sigma(11),
            hue_min_deg: 260.0,
            hue_max_deg: 340.0,
            saturation_min: 0.20,
        }
    }
}

/// OpenCV's sigma for a Gaussian kernel of side `ksize` given sigma 0:
/// `0.3·((ksize − 1)·0.5 − 1) + 0.8`.
pub fn opencv_sigma(ksize: usize) -> f64 {
    0.3 * ((ksize as f64 - 1.0) * 0.5 - 1.0) + 0.8
}

/// Largest kernel side accepted.
pub const MAX_KSIZE: usize = 255;

impl SegmentParams {
    /// Checks every parameter: odd `blur_ksize` in `1 ..= 255`, `blur_sigma_px` in `0.01 ..= 100`,
    /// `0 <= hue_min_deg < hue_max_deg <= 360`, `0 <= saturation_min <= 1`.
    pub fn validate(&self) -> Result<(), EvalError> {
        if self.blur_ksize.is_multiple_of(2) || !(1..=MAX_KSIZE).contains(&self.blur_ksize) {
            return Err(EvalError::Parameter(sflm_core::OutOfRange {
                name: "blur_ksize (odd)",
                value: self.blur_ksize as f64,
                min: 1.0,
                max: MAX_KSIZE as f64,
            }));
        }
        check_range("blur_sigma_px", self.blur_sigma_px, 0.01, 100.0)?;
        check_range("hue_min_deg", self.hue_min_deg, 0.0, 360.0)?;
        check_range("hue_max_deg", self.hue_max_deg, self.hue_min_deg, 360.0)?;
        Ok(check_range("saturation_min", self.saturation_min, 0.0, 1.0)?)
    }

    /// True when a colour is backdrop: `hue_min < H < hue_max` and `S > saturation_min`.
    pub fn is_backdrop(&self, rgb: [u8; 3]) -> bool {
        let (h, s, _) = rgb_to_hsv(rgb);
        h > self.hue_min_deg && h < self.hue_max_deg && s > self.saturation_min
    }
}

/// Hue in degrees `[0, 360)`, saturation and value as fractions `0..=1` (standard hexcone; see
/// the module docs).
pub fn rgb_to_hsv([r, g, b]: [u8; 3]) -> (f64, f64, f64) {
    let (r, g, b) = (r as f64, g as f64, b as f64);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    let s = if max > 0.0 { delta / max } else { 0.0 };
    let h = if delta == 0.0 {
        0.0
    } else if max == r {
        (60.0 * (g - b) / delta).rem_euclid(360.0)
    } else if max == g {
        120.0 + 60.0 * (b - r) / delta
    } else {
        240.0 + 60.0 * (r - g) / delta
    };
    (h, s, max / 255.0)
}

/// The normalised 1-D Gaussian kernel of side `ksize` (odd) and standard deviation `sigma_px`.
pub fn gaussian_kernel(ksize: usize, sigma_px: f64) -> Vec<f32> {
    let c = (ksize as f64 - 1.0) / 2.0;
    let w: Vec<f64> = (0..ksize)
        .map(|i| (-(i as f64 - c).powi(2) / (2.0 * sigma_px * sigma_px)).exp())
        .collect();
    let sum: f64 = w.iter().sum();
    w.iter().map(|v| (v / sum) as f32).collect()
}

/// Index `i` mirrored into `0..n` without repeating the edge (`BORDER_REFLECT_101`); `n >= 1`.
fn reflect101(mut i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    loop {
        if i < 0 {
            i = -i;
        } else if i >= n {
            i = 2 * n - 2 - i;
        } else {
            return i as usize;
        }
    }
}

/// The image blurred by a separable Gaussian of side `ksize` (odd) and `sigma_px`, border
/// mirrored as OpenCV's default; checks both as [`SegmentParams::validate`] does.
pub fn gaussian_blur(image: &RgbImage, ksize: usize, sigma_px: f64) -> Result<RgbImage, EvalError> {
    SegmentParams {
        blur_ksize: ksize,
        blur_sigma_px: sigma_px,
        ..SegmentParams::default()
    }
    .validate()?;
    let (w, h) = (image.width() as usize, image.height() as usize);
    if ksize == 1 || w == 0 || h == 0 {
        return Ok(image.clone());
    }
    let k = gaussian_kernel(ksize, sigma_px);
    let r = (ksize / 2) as isize;
    let src = image.as_raw();
    // Horizontal pass into f32, then vertical pass with rounding.
    let mut tmp = vec![0f32; w * h * 3];
    for y in 0..h {
        let row = &src[y * w * 3..(y + 1) * w * 3];
        for x in 0..w {
            let mut acc = [0f32; 3];
            for (t, &kt) in k.iter().enumerate() {
                let xs = reflect101(x as isize + t as isize - r, w);
                for c in 0..3 {
                    acc[c] += kt * row[xs * 3 + c] as f32;
                }
            }
            tmp[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&acc);
        }
    }
    let mut out = RgbImage::new(w as u32, h as u32);
    for (y, out_row) in out.rows_mut().enumerate() {
        for (x, px) in out_row.enumerate() {
            let mut acc = [0f32; 3];
            for (t, &kt) in k.iter().enumerate() {
                let ys = reflect101(y as isize + t as isize - r, h);
                for c in 0..3 {
                    acc[c] += kt * tmp[(ys * w + x) * 3 + c];
                }
            }
            *px = Rgb(acc.map(|v| v.round().clamp(0.0, 255.0) as u8));
        }
    }
    Ok(out)
}

/// The leaf mask of an image of the wall in front of the magenta backdrop: 255 leaf, 0 backdrop
/// (the recording's `gt/` convention). Blurs, then thresholds hue and saturation (module docs).
pub fn segment_leaves(image: &RgbImage, params: &SegmentParams) -> Result<GrayImage, EvalError> {
    params.validate()?;
    let blurred = gaussian_blur(image, params.blur_ksize, params.blur_sigma_px)?;
    let mut mask = GrayImage::new(image.width(), image.height());
    for (m, px) in mask.pixels_mut().zip(blurred.pixels()) {
        m.0[0] = if params.is_backdrop(px.0) { 0 } else { 255 };
    }
    Ok(mask)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An 8-bit colour of hue `h` (degrees), saturation `s` and value 1.
    fn hsv(h: f64, s: f64) -> [u8; 3] {
        let c = s;
        let x = c * (1.0 - ((h / 60.0).rem_euclid(2.0) - 1.0).abs());
        let m = 1.0 - c;
        let (r, g, b) = match (h / 60.0) as u32 {
            0 => (c, x, 0.0),
            1 => (x, c, 0.0),
            2 => (0.0, c, x),
            3 => (0.0, x, c),
            4 => (x, 0.0, c),
            _ => (c, 0.0, x),
        };
        [r, g, b].map(|v| ((v + m) * 255.0).round() as u8)
    }

    fn field(w: u32, h: u32, rgb: [u8; 3]) -> RgbImage {
        RgbImage::from_pixel(w, h, Rgb(rgb))
    }

    #[test]
    fn sigma_is_opencvs_default_for_eleven() {
        assert!((opencv_sigma(11) - 2.0).abs() < 1e-12);
        let k = gaussian_kernel(11, 2.0);
        assert!((k.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(k[5] > k[4] && (k[4] - k[6]).abs() < 1e-9);
        // exp(-25/8) relative weight at the kernel's end.
        assert!((k[0] / k[5] - (-25.0f32 / 8.0).exp()).abs() < 1e-6);
    }

    #[test]
    fn hsv_follows_the_standard_definition() {
        assert_eq!(rgb_to_hsv([255, 0, 0]), (0.0, 1.0, 1.0));
        assert_eq!(rgb_to_hsv([0, 255, 0]).0, 120.0);
        assert_eq!(rgb_to_hsv([0, 0, 255]).0, 240.0);
        assert_eq!(rgb_to_hsv([255, 0, 255]).0, 300.0);
        assert_eq!(rgb_to_hsv([0, 0, 0]), (0.0, 0.0, 0.0));
        assert_eq!(rgb_to_hsv([90, 90, 90]).1, 0.0);
    }

    /// Colours just either side of each threshold, classified alone and through the whole
    /// pipeline (a uniform field is unchanged by the blur).
    #[test]
    fn colours_either_side_of_each_threshold() {
        let params = SegmentParams::default();
        // (hue, saturation, expected backdrop)
        let cases = [
            (259.0, 0.9, false),
            (261.0, 0.9, true),
            (339.0, 0.9, true),
            (341.0, 0.9, false),
            (300.0, 0.19, false),
            (300.0, 0.21, true),
            (120.0, 0.9, false),
        ];
        for (h, s, backdrop) in cases {
            let rgb = hsv(h, s);
            let (qh, qs, _) = rgb_to_hsv(rgb);
            // The 8-bit colour stays on the intended side of the threshold.
            assert!(
                (qh - h).abs() < 0.5 && (qs - s).abs() < 0.005,
                "{h} {s} → {rgb:?} = {qh} {qs}"
            );
            assert_eq!(params.is_backdrop(rgb), backdrop, "hue {h}, saturation {s}: {rgb:?}");
            let mask = segment_leaves(&field(24, 16, rgb), &params).unwrap();
            let want = if backdrop { 0 } else { 255 };
            assert!(mask.pixels().all(|p| p.0[0] == want), "hue {h}, saturation {s}");
        }
    }

    #[test]
    fn magenta_field_with_a_green_disc_gives_the_disc() {
        let (w, h, r) = (96u32, 80u32, 20.0f64);
        let (cx, cy) = (50.0, 38.0);
        let d = |x: u32, y: u32| ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
        let img = RgbImage::from_fn(w, h, |x, y| {
            if d(x, y) <= r {
                Rgb([40, 150, 30])
            } else {
                Rgb([230, 20, 220])
            }
        });
        let mask = segment_leaves(&img, &SegmentParams::default()).unwrap();
        let mut leaves = 0usize;
        for (x, y, p) in mask.enumerate_pixels() {
            let leaf = p.0[0] == 255;
            leaves += leaf as usize;
            if d(x, y) < r - 3.0 {
                assert!(leaf, "inside the disc at ({x}, {y})");
            }
            if d(x, y) > r + 3.0 {
                assert!(!leaf, "backdrop at ({x}, {y})");
            }
        }
        let area = std::f64::consts::PI * r * r;
        assert!(
            (leaves as f64 - area).abs() < 0.1 * area,
            "{leaves} px vs disc {area:.0}"
        );
    }

    #[test]
    fn blur_mirrors_the_border_and_keeps_uniform_fields() {
        let img = field(5, 3, [10, 200, 77]);
        assert_eq!(
            gaussian_blur(&img, 11, 2.0).unwrap(),
            img,
            "kernel wider than the image"
        );
        assert_eq!(
            gaussian_blur(&field(1, 1, [9, 9, 9]), 11, 2.0).unwrap(),
            field(1, 1, [9, 9, 9])
        );
        assert_eq!(reflect101(-1, 4), 1);
        assert_eq!(reflect101(4, 4), 2);
        assert_eq!(reflect101(-9, 4), 3);
        // A single bright pixel spreads symmetrically.
        let mut dot = field(21, 21, [0, 0, 0]);
        dot.put_pixel(10, 10, Rgb([255, 255, 255]));
        let b = gaussian_blur(&dot, 11, 2.0).unwrap();
        assert_eq!(b.get_pixel(8, 10), b.get_pixel(12, 10));
        assert_eq!(b.get_pixel(10, 7), b.get_pixel(7, 10));
        assert!(b.get_pixel(10, 10).0[0] > b.get_pixel(11, 10).0[0]);
    }

    #[test]
    fn bad_parameters_are_refused_with_their_name() {
        let bad = SegmentParams {
            blur_ksize: 10,
            ..SegmentParams::default()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("blur_ksize"));
        let bad = SegmentParams {
            hue_max_deg: 200.0,
            ..SegmentParams::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(EvalError::Parameter(sflm_core::OutOfRange {
                name: "hue_max_deg",
                ..
            }))
        ));
        assert!(gaussian_blur(&field(2, 2, [0; 3]), 3, f64::NAN).is_err());
        let no_blur = SegmentParams {
            blur_ksize: 1,
            ..SegmentParams::default()
        };
        assert!(no_blur.validate().is_ok());
    }
}
