//! The one colour-to-grey conversion of the project: Rec. 601 luma in 8-bit fixed point,
//! `(77 R + 150 G + 29 B + 128) >> 8` (weights 0.299, 0.587, 0.114 scaled by 256 and rounded
//! so they sum to 256).
//!
//! The controller, the comparison bench, the panorama and `sflm pair` all convert through these
//! functions, so a colour frame gives the same depth whichever tool reads it. (The `image`
//! crate's `to_luma8` uses Rec. 709 weights, which differ by up to 20 grey levels on saturated
//! greens; it is not used on colour frames.)

/// Rec. 601 luma of one RGB pixel.
///
/// ```
/// assert_eq!(sflm_core::luma601(255, 255, 255), 255);
/// assert_eq!(sflm_core::luma601(0, 255, 0), 149);
/// ```
#[inline]
pub fn luma601(r: u8, g: u8, b: u8) -> u8 {
    ((77 * r as u32 + 150 * g as u32 + 29 * b as u32 + 128) >> 8) as u8
}

/// Converts packed RGB (`rgb.len() == 3 * out.len()`) to Rec. 601 luma into `out`; extra
/// pixels on either side are left alone.
pub fn rgb_to_luma(rgb: &[u8], out: &mut [u8]) {
    for (y, p) in out.iter_mut().zip(rgb.chunks_exact(3)) {
        *y = luma601(p[0], p[1], p[2]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_are_rec601_and_differ_from_rec709_on_green() {
        assert_eq!(luma601(0, 0, 0), 0);
        assert_eq!(luma601(255, 0, 0), 77);
        assert_eq!(luma601(0, 0, 255), 29);
        // Rec. 709 (0.2126, 0.7152, 0.0722) would give 182 for pure green.
        assert_eq!(luma601(0, 255, 0), 149);
        let mut out = [0u8; 2];
        rgb_to_luma(&[10, 200, 30, 128, 128, 128], &mut out);
        assert_eq!(out, [luma601(10, 200, 30), 128]);
    }
}
