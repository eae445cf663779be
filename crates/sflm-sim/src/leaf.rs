//! The vine-leaf outline: a polar curve `r(θ)` around the petiole junction with five lobes
//! and a petiole sinus, tabulated at two levels of detail.
//!
//! `θ = 0` points to the tip of the middle (terminal) lobe, which lies at `r = 1`; the
//! superior lateral lobes sit at ±56°, the inferior ones at ±108°, and the petiole sinus opens
//! at 180°. The curve is star-shaped around the origin, so a triangle fan from the origin
//! covers the blade exactly.

use std::f64::consts::PI;

/// Lobe tips: angle (rad), radius, half-width (rad).
const LOBES: [(f64, f64, f64); 5] = [
    (0.0, 1.0, 0.62),
    (0.98, 0.88, 0.55),
    (-0.98, 0.88, 0.55),
    (1.88, 0.62, 0.52),
    (-1.88, 0.62, 0.52),
];

/// Main veins, one per lobe: the unit directions of the lobe tips.
pub(crate) const VEINS: [[f32; 2]; 5] = {
    let mut v = [[0.0f32; 2]; 5];
    // cos/sin of the lobe angles above (const fn trig is not available).
    v[0] = [1.0, 0.0];
    v[1] = [0.557023, 0.830497];
    v[2] = [0.557023, -0.830497];
    v[3] = [-0.304300, 0.952576];
    v[4] = [-0.304300, -0.952576];
    v
};

/// Number of outline variants (sinus depth, lobe proportions).
pub(crate) const VARIANTS: usize = 4;

/// Outline vertices of the fine level (leaves larger than [`FINE_ABOVE_PX`] on screen).
const FINE: usize = 40;
/// Leaves whose terminal lobe spans more pixels than this use the fine outline.
pub(crate) const FINE_ABOVE_PX: f32 = 24.0;

/// Tabulated outlines: for each variant, a coarse ring (lobe tips and sinuses only) and a
/// fine one; each ring is closed (first vertex repeated at the end).
#[derive(Debug, Clone)]
pub(crate) struct Outlines {
    coarse: Vec<Vec<[f32; 2]>>,
    fine: Vec<Vec<[f32; 2]>>,
}

impl Outlines {
    pub(crate) fn new() -> Self {
        let mut coarse = Vec::new();
        let mut fine = Vec::new();
        for v in 0..VARIANTS {
            // Variant 0 has shallow sinuses, 3 deep ones (the "deeply lobed" cultivars).
            let depth = 0.35 + 0.15 * v as f64;
            let teeth = 0.035;
            let r = |t: f64, toothed: bool| radius(t, depth, if toothed { teeth } else { 0.0 });
            let mut ring_c: Vec<[f32; 2]> = Vec::new();
            // Tips, the sinuses between them, and the petiole sinus.
            let mut angles: Vec<f64> = LOBES.iter().map(|l| l.0).collect();
            angles.extend([0.49, -0.49, 1.43, -1.43, 2.55, -2.55, PI]);
            angles.sort_by(f64::total_cmp);
            for &t in &angles {
                ring_c.push(polar(t, r(t, false)));
            }
            ring_c.push(ring_c[0]);
            let mut ring_f: Vec<[f32; 2]> = (0..FINE)
                .map(|i| {
                    let t = -PI + 2.0 * PI * i as f64 / FINE as f64;
                    polar(t, r(t, true))
                })
                .collect();
            ring_f.push(ring_f[0]);
            coarse.push(ring_c);
            fine.push(ring_f);
        }
        Self { coarse, fine }
    }

    /// The closed ring of `variant` at the level of detail for `size_px` on screen.
    pub(crate) fn ring(&self, variant: usize, size_px: f32) -> &[[f32; 2]] {
        let v = variant % VARIANTS;
        if size_px > FINE_ABOVE_PX {
            &self.fine[v]
        } else {
            &self.coarse[v]
        }
    }
}

fn polar(t: f64, r: f64) -> [f32; 2] {
    [(r * t.cos()) as f32, (r * t.sin()) as f32]
}

/// `r(θ)`: the largest of five raised-cosine lobes over a floor that closes the petiole
/// sinus, with small teeth on the fine level.
pub(crate) fn radius(t: f64, sinus_depth: f64, teeth: f64) -> f64 {
    let mut r: f64 = 0.0;
    for &(a, radius, half) in &LOBES {
        let u = ((t - a) / half).abs();
        if u < 1.0 {
            // Flat-topped near the tip, pointed at it: cos^p with a small spike.
            let bump = (u * PI / 2.0).cos().powf(0.8 + sinus_depth);
            r = r.max(radius * (1.0 - sinus_depth) + radius * sinus_depth * bump);
        }
    }
    // The blade between the inferior lobes and the petiole sinus.
    let floor = 0.55 * (1.0 - (t.abs() / PI).powi(6)) + 0.06;
    r = r.max(floor);
    let tooth = ((t * 40.0 / PI).rem_euclid(2.0) - 1.0).abs();
    r * (1.0 - teeth * tooth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outline_is_lobed_star_shaped_and_closed() {
        let o = Outlines::new();
        for v in 0..VARIANTS {
            for ring in [o.ring(v, 100.0), o.ring(v, 1.0)] {
                assert_eq!(ring.first(), ring.last());
                assert!(ring.iter().all(|p| (p[0] * p[0] + p[1] * p[1]).sqrt() > 0.05));
            }
            // Terminal lobe reaches 1, the petiole sinus stays near the origin.
            assert!((radius(0.0, 0.35, 0.0) - 1.0).abs() < 1e-9);
            assert!(radius(PI, 0.35, 0.0) < 0.1);
            // A sinus between the terminal and superior lobes.
            assert!(radius(0.49, 0.35 + 0.15 * v as f64, 0.0) < 0.9);
        }
        for (i, &(a, _, _)) in LOBES.iter().enumerate() {
            assert!((VEINS[i][0] as f64 - a.cos()).abs() < 1e-5 && (VEINS[i][1] as f64 - a.sin()).abs() < 1e-5);
        }
    }
}
