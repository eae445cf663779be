//! Precomputed leaf textures: per-pixel shading reads one byte of a small table instead of
//! hashing value noise and walking the five veins (the render-speed target of issue 3).
//!
//! Each of [`VARIANTS`] textures tabulates a blade's light factor `mottle(a, b) · (1 + 0.35 ·
//! vein(a, b))` over its local square `[-1, 1)²` at [`TEXELS`]² (128 texels per outline unit:
//! a vein 0.035 units wide spans 4.5 texels, and the nearest leaves of the presets span under
//! 80 pixels per unit). The mottle is value noise with lattice spacing 1/3 unit, as the leaf
//! shading had it before it was tabulated; each texture has its own noise, and a leaf picks one
//! from its salt.

use crate::leaf::VEINS;
use crate::rng::value_noise;

/// Texels per side over `[-1, 1)`.
pub(crate) const TEXELS: usize = 256;
/// Distinct leaf textures (8 × 64 KiB: they stay in the L2 cache).
pub(crate) const VARIANTS: usize = 8;
/// The light factor's range, mapped to 0..=255.
const LIGHT_MIN: f32 = 0.85;
const LIGHT_MAX: f32 = 1.55;

/// The leaf textures, built once per scene.
#[derive(Debug, Clone)]
pub(crate) struct LeafTexture {
    /// `VARIANTS` tables, each row-major over `(b, a)`.
    light: Vec<u8>,
}

/// Vein strength in `[0, 1]` at local `(a, b)`: five main veins from the petiole junction,
/// tapering towards the lobe tips.
pub(crate) fn vein(a: f32, b: f32) -> f32 {
    let mut vein: f32 = 0.0;
    for v in VEINS {
        let along = a * v[0] + b * v[1];
        if along > 0.0 && along < 1.0 {
            let across = (b * v[0] - a * v[1]).abs();
            let wv = 0.035 * (1.0 - 0.7 * along);
            if across < wv {
                vein = vein.max(1.0 - across / wv);
            }
        }
    }
    vein
}

/// The light factor the textures tabulate, exactly: mottle × veins.
pub(crate) fn light(a: f32, b: f32, variant: usize) -> f32 {
    let mottle = 0.86 + 0.28 * value_noise(a * 3.0 + 17.0, b * 3.0, 0x4C45_4146 + variant as u32);
    mottle * (1.0 + 0.35 * vein(a, b))
}

impl LeafTexture {
    pub(crate) fn new() -> Self {
        let n = TEXELS;
        let mut light_table = vec![0u8; VARIANTS * n * n];
        for (v, table) in light_table.chunks_exact_mut(n * n).enumerate() {
            for j in 0..n {
                for i in 0..n {
                    // Texel centres.
                    let a = (i as f32 + 0.5) * 2.0 / n as f32 - 1.0;
                    let b = (j as f32 + 0.5) * 2.0 / n as f32 - 1.0;
                    let l = (light(a, b, v) - LIGHT_MIN) / (LIGHT_MAX - LIGHT_MIN);
                    table[j * n + i] = (l * 255.0).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        Self { light: light_table }
    }

    /// The light factor of texture `salt % VARIANTS` at local `(a, b)` (nearest texel;
    /// clamped to the square's border outside it).
    #[inline]
    pub(crate) fn light(&self, a: f32, b: f32, salt: u32) -> f32 {
        let half = (TEXELS / 2) as f32;
        let last = TEXELS as i32 - 1;
        // `as i32` truncates towards zero, which is the floor on the square; outside it the
        // clamp takes over.
        let i = (((a + 1.0) * half) as i32).clamp(0, last) as usize;
        let j = (((b + 1.0) * half) as i32).clamp(0, last) as usize;
        let v = salt as usize % VARIANTS;
        let t = self.light[(v * TEXELS + j) * TEXELS + i];
        LIGHT_MIN + t as f32 * ((LIGHT_MAX - LIGHT_MIN) / 255.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn light_table_matches_the_exact_light_at_texel_centres() {
        let t = LeafTexture::new();
        let n = TEXELS;
        let step = (LIGHT_MAX - LIGHT_MIN) / 255.0;
        for v in 0..VARIANTS {
            for j in (0..n).step_by(3) {
                for i in (0..n).step_by(5) {
                    let a = (i as f32 + 0.5) * 2.0 / n as f32 - 1.0;
                    let b = (j as f32 + 0.5) * 2.0 / n as f32 - 1.0;
                    let exact = light(a, b, v);
                    assert!((LIGHT_MIN..=LIGHT_MAX).contains(&exact));
                    assert!(
                        (t.light(a, b, v as u32) - exact).abs() <= step,
                        "({a}, {b}) variant {v}"
                    );
                }
            }
        }
        // The terminal vein runs along +a and is brighter than the blade beside it.
        assert!(light(0.5, 0.0, 0) > light(0.5, 0.2, 0) * 1.2);
        // Variants differ; outside the square the border texel is read.
        assert_ne!(t.light(0.3, 0.3, 1), t.light(0.3, 0.3, 2));
        assert_eq!(t.light(1.5, 0.3, 1), t.light(0.999, 0.3, 1));
    }
}
