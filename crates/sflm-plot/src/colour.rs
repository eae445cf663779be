//! Colour maps shared by the pictures `sflm` draws: the run's overlays and `sflm pair`'s shift
//! picture use the same scale, so a shift has one colour everywhere.

/// The Turbo colour map at `t` in `0..=1` (dark blue → green → yellow → dark red).
///
/// Turbo (A. Mikhailov, Google, 2019) is perceptually smoother than a rainbow; this is its
/// published degree-5 polynomial approximation (R. Du), good to about 1 % of full scale.
pub fn turbo(t: f32) -> [u8; 3] {
    let x = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let p = [1.0, x, x * x, x * x * x, x * x * x * x, x * x * x * x * x];
    const R: [f32; 6] = [
        0.135_721_38,
        4.615_392_6,
        -42.660_324,
        132.131_08,
        -152.942_4,
        59.286_38,
    ];
    const G: [f32; 6] = [
        0.091_402_61,
        2.194_188_4,
        4.842_966_6,
        -14.185_033,
        4.277_298_6,
        2.829_566,
    ];
    const B: [f32; 6] = [0.106_673_3, 12.641_946, -60.582_05, 110.362_77, -89.903_11, 27.348_25];
    let channel = |k: &[f32; 6]| {
        let v: f32 = k.iter().zip(&p).map(|(k, p)| k * p).sum();
        (v.clamp(0.0, 1.0) * 255.0).round() as u8
    };
    [channel(&R), channel(&G), channel(&B)]
}

/// The part of Turbo used for shifts: its near-black ends are left out, so that no shift looks
/// like a darkened "no measurement" cell and the legend's "blue … red" holds.
pub const TURBO_SPAN: (f32, f32) = (0.08, 0.95);

/// The colour of `t` in `0..=1` on the part of Turbo used for measurements ([`TURBO_SPAN`]):
/// 0 dark blue, 1 dark red, never the near-black ends (those mean "no measurement").
pub fn turbo_measured(t: f32) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    turbo(TURBO_SPAN.0 + t * (TURBO_SPAN.1 - TURBO_SPAN.0))
}
