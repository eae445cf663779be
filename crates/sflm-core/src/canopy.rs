//! The canopy map: which cells see the leaf wall, by a double threshold on distance (paper §3.5).

use crate::Error;
use crate::shiftmap::{CellStatus, GridGeometry, ShiftMap};
use crate::simd::CpuLevel;

/// The distance band of the leaf wall, metres from the camera, both ends included.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CanopyThreshold {
    /// Nearest distance that is still canopy.
    pub near_m: f64,
    /// Farthest distance that is still canopy.
    pub far_m: f64,
}

impl CanopyThreshold {
    /// A band `near_m ..= far_m`, with `0 < near_m < far_m`.
    pub fn new(near_m: f64, far_m: f64) -> Result<Self, Error> {
        if !(near_m.is_finite() && near_m > 0.0) {
            return Err(Error::Parameter(crate::OutOfRange {
                name: "canopy_near_m",
                value: near_m,
                min: f64::MIN_POSITIVE,
                max: far_m,
            }));
        }
        if !(far_m.is_finite() && far_m > near_m) {
            return Err(Error::Parameter(crate::OutOfRange {
                name: "canopy_far_m",
                value: far_m,
                min: near_m,
                max: f64::MAX,
            }));
        }
        Ok(Self { near_m, far_m })
    }

    /// The band as shifts: `(f·b / far, f·b / near)` pixels, for a baseline `baseline_m`.
    pub fn shift_band_px(&self, focal_px: f64, baseline_m: f64) -> (f64, f64) {
        (focal_px * baseline_m / self.far_m, focal_px * baseline_m / self.near_m)
    }
}

/// What a cell of the canopy map says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum CanopyState {
    /// The cell's distance lies in the canopy band.
    Canopy,
    /// The cell's distance lies outside the band (nearer, or the row behind, or the sky).
    #[default]
    Clear,
    /// The cell holds no measurement and the policy keeps it unknown.
    Unknown,
}

/// What an invalid cell (no measurement: no texture, or an ambiguous match) becomes.
///
/// The default is [`InvalidPolicy::Clear`]: where nothing was measured the map says "no leaf",
/// as the paper's bench does, so a sensor that cannot see is charged with missed leaves rather
/// than credited with guesses. A sprayer that would rather spray when unsure uses
/// [`InvalidPolicy::Canopy`]; a consumer that fills gaps itself uses [`InvalidPolicy::Unknown`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InvalidPolicy {
    /// Invalid cells are clear (no leaf).
    #[default]
    Clear,
    /// Invalid cells are canopy (spray when unsure).
    Canopy,
    /// Invalid cells stay [`CanopyState::Unknown`].
    Unknown,
}

/// A binary (or ternary, see [`InvalidPolicy`]) map of the canopy over a shift map's grid.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CanopyMap {
    geometry: GridGeometry,
    states: Vec<CanopyState>,
    /// How many of `states` are [`CanopyState::Canopy`] (counted wherever they change).
    canopy: usize,
    /// The canopy share `0 ..= 1` of each cell's pitch, when the canopy was decided pixel by
    /// pixel ([`CanopyMap::covers`]); empty otherwise.
    covers: Vec<f32>,
}

/// The smallest `f32` at or above `x` (NaN for NaN): for every `f32` value `s`,
/// `x <= s as f64` exactly when `f32_at_least(x) <= s`.
///
/// `x as f32` is the nearest `f32` (or ±∞ beyond the range); when it lies below `x`, the next
/// `f32` up is at or above `x` (else it would be nearer), and no `f32` lies between the two.
fn f32_at_least(x: f64) -> f32 {
    let r = x as f32;
    if (r as f64) < x { r.next_up() } else { r }
}

/// The largest `f32` at or below `x` (NaN for NaN): for every `f32` value `s`,
/// `s as f64 <= x` exactly when `s <= f32_at_most(x)`.
fn f32_at_most(x: f64) -> f32 {
    let r = x as f32;
    if (r as f64) > x { r.next_down() } else { r }
}

impl CanopyMap {
    /// An empty map; its storage is reused by [`CanopyMap::update`].
    pub fn new() -> Self {
        Self::default()
    }

    /// Classifies every cell of `shifts`: canopy when `near_m <= f·b / shift <= far_m`.
    ///
    /// The test is made on shifts (`f·b / far <= shift <= f·b / near`), so a zero shift (a
    /// point at infinity) is simply clear.
    pub fn update(
        &mut self,
        shifts: &ShiftMap,
        focal_px: f64,
        baseline_m: f64,
        threshold: CanopyThreshold,
        policy: InvalidPolicy,
    ) {
        let (lo, hi) = threshold.shift_band_px(focal_px, baseline_m);
        let invalid = match policy {
            InvalidPolicy::Clear => CanopyState::Clear,
            InvalidPolicy::Canopy => CanopyState::Canopy,
            InvalidPolicy::Unknown => CanopyState::Unknown,
        };
        self.geometry = *shifts.geometry();
        self.classify(shifts.shifts(), shifts.statuses(), lo, hi, invalid, CpuLevel::detect());
    }

    /// The states of [`CanopyMap::update`] for shift band `lo..=hi` (in f64, as computed), and
    /// their count, with the kernels of `cpu` (the result does not depend on it).
    fn classify(
        &mut self,
        shifts: &[f32],
        statuses: &[CellStatus],
        lo: f64,
        hi: f64,
        invalid: CanopyState,
        cpu: CpuLevel,
    ) {
        assert_eq!(shifts.len(), statuses.len());
        // The same test as `lo <= s as f64 && s as f64 <= hi`, made on f32: eight cells per
        // AVX2 comparison.
        let (lo, hi) = (f32_at_least(lo), f32_at_most(hi));
        // Every state is written below: the old ones need no clearing.
        self.states.resize(shifts.len(), CanopyState::Clear);
        self.covers.clear();
        #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
        let (mut done, mut canopy) = (0, 0);
        #[cfg(target_arch = "x86_64")]
        if cpu.clamp_to_supported().has_avx2() {
            // SAFETY: AVX2 is present.
            (done, canopy) = unsafe { avx2::classify(&mut self.states, shifts, statuses, lo, hi, invalid) };
        }
        let _ = cpu; // only read on x86-64
        for ((state, &s), &status) in self.states[done..]
            .iter_mut()
            .zip(&shifts[done..])
            .zip(&statuses[done..])
        {
            *state = if status != CellStatus::Valid {
                invalid
            } else if lo <= s && s <= hi {
                CanopyState::Canopy
            } else {
                CanopyState::Clear
            };
            canopy += usize::from(*state == CanopyState::Canopy);
        }
        self.canopy = canopy;
    }

    /// ANDs the map with a green mask (`green[i]` for cell `i`, see [`crate::GreenMask::cells`]):
    /// canopy cells that are not green become clear; other cells are left as they are.
    ///
    /// # Panics
    /// If `green` does not hold one value per cell.
    pub fn apply_green(&mut self, green: &[bool]) {
        assert_eq!(green.len(), self.states.len(), "one green value per cell");
        let mut canopy = 0;
        for (i, (state, &g)) in self.states.iter_mut().zip(green).enumerate() {
            if *state == CanopyState::Canopy && !g {
                *state = CanopyState::Clear;
                if let Some(c) = self.covers.get_mut(i) {
                    *c = 0.0;
                }
            }
            canopy += usize::from(*state == CanopyState::Canopy);
        }
        self.canopy = canopy;
    }

    /// The canopy share `0 ..= 1` of each cell's pitch, row-major, when the canopy was decided
    /// pixel by pixel (a cell is [`CanopyState::Canopy`] when its share reaches
    /// [`crate::PixelParams::cell_fraction`]); `None` for a map decided per cell. The nozzles'
    /// zones measure their leaf fraction on these when they are there: a cell a quarter covered
    /// by a small leaf counts a quarter, not a whole cell.
    pub fn covers(&self) -> Option<&[f32]> {
        (!self.covers.is_empty()).then_some(&self.covers[..])
    }

    /// Sets each cell from the pixels decided in its pitch: `counts[c]` canopy pixels of
    /// `totals[c]`. A cell with no pixel decided keeps its state (its cover is 1 when that is
    /// canopy, else 0); the others are canopy when at least `fraction` of them are (and at
    /// least one), unknown when they were unknown and none is, clear otherwise; their cover is
    /// `counts / totals`. Recounts the canopy cells. One pass, no closure per cell: this runs
    /// on every frame of the default profile.
    pub(crate) fn set_from_counts(&mut self, counts: &[u16], totals: &[u16], fraction: f32) {
        assert!(counts.len() == self.states.len() && totals.len() == self.states.len());
        self.covers.clear();
        self.covers.resize(self.states.len(), 0.0);
        let mut canopy = 0;
        for (((state, cover), &count), &total) in self.states.iter_mut().zip(&mut self.covers).zip(counts).zip(totals) {
            if total == 0 {
                *cover = f32::from(u8::from(*state == CanopyState::Canopy));
            } else {
                let need = (fraction * f32::from(total)).ceil().max(1.0) as u16;
                *state = if count >= need {
                    CanopyState::Canopy
                } else if *state == CanopyState::Unknown && count == 0 {
                    CanopyState::Unknown
                } else {
                    CanopyState::Clear
                };
                *cover = (f32::from(count) / f32::from(total)).min(1.0);
            }
            canopy += usize::from(*state == CanopyState::Canopy);
        }
        self.canopy = canopy;
    }

    /// The grid, the same as the shift map's.
    pub fn geometry(&self) -> &GridGeometry {
        &self.geometry
    }

    /// The states in row-major order.
    pub fn states(&self) -> &[CanopyState] {
        &self.states
    }

    /// The state of cell `(col, row)`.
    ///
    /// # Panics
    /// If the cell is outside the grid.
    pub fn state(&self, col: usize, row: usize) -> CanopyState {
        assert!(
            col < self.geometry.cols && row < self.geometry.rows,
            "cell ({col}, {row}) outside the grid"
        );
        self.states[row * self.geometry.cols + col]
    }

    /// Fraction of cells that are canopy, `0..=1` (0 for an empty map).
    pub fn canopy_fraction(&self) -> f64 {
        if self.states.is_empty() {
            return 0.0;
        }
        self.canopy as f64 / self.states.len() as f64
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::CanopyState;
    use crate::shiftmap::CellStatus;
    use std::arch::x86_64::*;

    /// [`super::CanopyMap::classify`] on the cells of 32 at a time, with `f32` bounds: returns
    /// how many cells it did (a multiple of 32, the rest is left) and how many are canopy.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn classify(
        states: &mut [CanopyState],
        shifts: &[f32],
        statuses: &[CellStatus],
        lo: f32,
        hi: f32,
        invalid: CanopyState,
    ) -> (usize, usize) {
        assert!(states.len() == shifts.len() && statuses.len() == shifts.len());
        let done = shifts.len() / 32 * 32;
        let (lo, hi) = (_mm256_set1_ps(lo), _mm256_set1_ps(hi));
        let byte = |state: CanopyState| _mm256_set1_epi8(state as u8 as i8);
        let (canopy, clear, invalid) = (byte(CanopyState::Canopy), byte(CanopyState::Clear), byte(invalid));
        let valid = _mm256_set1_epi8(CellStatus::Valid as u8 as i8);
        let mut count = _mm256_setzero_si256();
        for i in (0..done).step_by(32) {
            // SAFETY: i + 32 <= done <= len for the three slices; both enums are `repr(u8)`, and
            // every byte stored is one of their values.
            unsafe {
                // `lo <= s && s <= hi` (ordered: false for NaN), eight i32 lanes of 0 or -1.
                let in_band = |k: usize| {
                    let s = _mm256_loadu_ps(shifts.as_ptr().add(i + 8 * k));
                    let m = _mm256_and_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(lo, s), _mm256_cmp_ps::<_CMP_LE_OQ>(s, hi));
                    _mm256_castps_si256(m)
                };
                // Packing interleaves the 128-bit lanes: dwords (four cells each) come out as
                // m0[0..4], m1[0..4], m2[0..4], m3[0..4], m0[4..8], m1[4..8], …
                let packed = _mm256_packs_epi16(
                    _mm256_packs_epi32(in_band(0), in_band(1)),
                    _mm256_packs_epi32(in_band(2), in_band(3)),
                );
                let in_band = _mm256_permutevar8x32_epi32(packed, _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7));
                let status = _mm256_loadu_si256(statuses.as_ptr().add(i).cast());
                let is_valid = _mm256_cmpeq_epi8(status, valid);
                let state = _mm256_blendv_epi8(invalid, _mm256_blendv_epi8(clear, canopy, in_band), is_valid);
                _mm256_storeu_si256(states.as_mut_ptr().add(i).cast(), state);
                // One per canopy byte, summed by groups of eight into four u64.
                let ones = _mm256_and_si256(_mm256_cmpeq_epi8(state, canopy), _mm256_set1_epi8(1));
                count = _mm256_add_epi64(count, _mm256_sad_epu8(ones, _mm256_setzero_si256()));
            }
        }
        let mut lanes = [0u64; 4];
        // SAFETY: `lanes` holds 32 bytes.
        unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast(), count) };
        (done, lanes.iter().sum::<u64>() as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shiftmap::Cell;

    fn map(cells: &[(f32, CellStatus)]) -> ShiftMap {
        let mut m = ShiftMap::new();
        m.reset(GridGeometry {
            cols: cells.len(),
            rows: 1,
            ..GridGeometry::default()
        });
        let mut out = m.cells_mut(0..cells.len());
        for (i, &(s, st)) in cells.iter().enumerate() {
            out.set(
                i,
                Cell {
                    shift_px: s,
                    cost: 0.0,
                    status: st,
                },
            );
        }
        m
    }

    #[test]
    fn double_threshold_on_distance() {
        // f·b = 100 px·m: canopy 1.0..2.0 m is shifts 50..100 px.
        let t = CanopyThreshold::new(1.0, 2.0).unwrap();
        let shifts = map(&[
            (49.0, CellStatus::Valid),
            (50.0, CellStatus::Valid),
            (75.0, CellStatus::Valid),
            (100.0, CellStatus::Valid),
            (101.0, CellStatus::Valid),
            (0.0, CellStatus::Valid),
        ]);
        let mut c = CanopyMap::new();
        c.update(&shifts, 500.0, 0.2, t, InvalidPolicy::Clear);
        use CanopyState::*;
        assert_eq!(c.states(), &[Clear, Canopy, Canopy, Canopy, Clear, Clear]);
        assert!((c.canopy_fraction() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn invalid_cells_follow_the_policy() {
        let t = CanopyThreshold::new(1.0, 2.0).unwrap();
        let shifts = map(&[(75.0, CellStatus::LowTexture), (75.0, CellStatus::Ambiguous)]);
        let mut c = CanopyMap::new();
        for (policy, want) in [
            (InvalidPolicy::Clear, CanopyState::Clear),
            (InvalidPolicy::Canopy, CanopyState::Canopy),
            (InvalidPolicy::Unknown, CanopyState::Unknown),
        ] {
            c.update(&shifts, 500.0, 0.2, t, policy);
            assert_eq!(c.states(), &[want, want]);
        }
    }

    #[test]
    fn green_mask_clears_canopy_that_is_not_green() {
        let t = CanopyThreshold::new(1.0, 2.0).unwrap();
        let shifts = map(&[
            (75.0, CellStatus::Valid),
            (75.0, CellStatus::Valid),
            (10.0, CellStatus::Valid),
        ]);
        let mut c = CanopyMap::new();
        c.update(&shifts, 500.0, 0.2, t, InvalidPolicy::Clear);
        c.apply_green(&[true, false, true]);
        assert_eq!(
            c.states(),
            &[CanopyState::Canopy, CanopyState::Clear, CanopyState::Clear]
        );
    }

    #[test]
    fn thresholds_are_checked() {
        assert!(CanopyThreshold::new(0.0, 1.0).is_err());
        assert!(CanopyThreshold::new(2.0, 1.0).is_err());
        assert!(CanopyThreshold::new(1.0, f64::NAN).is_err());
    }

    /// The classification before it was made on f32 (the specification): on f64.
    fn reference(shifts: &[f32], statuses: &[CellStatus], lo: f64, hi: f64, invalid: CanopyState) -> Vec<CanopyState> {
        shifts
            .iter()
            .zip(statuses)
            .map(|(&s, &status)| {
                let s = s as f64;
                if status != CellStatus::Valid {
                    invalid
                } else if lo <= s && s <= hi {
                    CanopyState::Canopy
                } else {
                    CanopyState::Clear
                }
            })
            .collect()
    }

    /// Bounds on both sides of every kind of boundary: f32 values, halfway points between two
    /// f32 (where `as f32` rounds to even) and one f64 step either side, the ends of the f32
    /// range and beyond, subnormals, zeros, infinities and NaN.
    fn bounds(next: &mut impl FnMut() -> u64) -> Vec<f64> {
        let mut xs = vec![
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.0,
            -0.0,
            f32::MAX as f64,
            f32::MIN_POSITIVE as f64,
            1e-45,
            1e-50,
            1e300,
            20.0,
            40.0,
            100.0 / 3.0,
        ];
        // Halfway between MAX and the next power of two: above it `as f32` gives +∞.
        xs.push(f32::MAX as f64 + (f32::MAX as f64 - f32::MAX.next_down() as f64) / 2.0);
        for _ in 0..40 {
            let r = f32::from_bits(next() as u32 % 0x7F80_0000);
            let (r, up) = (r as f64, r.next_up() as f64);
            xs.extend([r, (r + up) / 2.0]);
        }
        let mut all = Vec::new();
        for x in xs {
            for x in [x, -x] {
                all.extend([x, x.next_up(), x.next_down()]);
            }
        }
        all
    }

    /// Shifts at and around each bound as an f32, and the special values.
    fn shifts_near(xs: &[f64]) -> Vec<f32> {
        let mut ss = vec![
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            0.0,
            -0.0,
            f32::MAX,
            -f32::MAX,
            1e-45,
            -1e-45,
        ];
        for &x in xs {
            let r = x as f32;
            ss.extend([r.next_down(), r, r.next_up()]);
        }
        ss
    }

    #[test]
    fn f32_bounds_give_the_f64_comparisons() {
        let xs = bounds(&mut crate::test_rng(0x9E37_79B9_7F4A_7C15));
        let ss = shifts_near(&xs);
        for &x in &xs {
            let (at_least, at_most) = (f32_at_least(x), f32_at_most(x));
            for &s in &ss {
                assert_eq!(x <= s as f64, at_least <= s, "{x:e} <= {s:e} (bound {at_least:e})");
                assert_eq!(s as f64 <= x, s <= at_most, "{s:e} <= {x:e} (bound {at_most:e})");
            }
        }
    }

    #[test]
    fn states_and_count_equal_the_f64_classification() {
        let mut next = crate::test_rng(0x2545_F491_4F6C_DD1D);
        let xs = bounds(&mut next);
        let ss = shifts_near(&xs);
        let statuses = [
            CellStatus::Valid,
            CellStatus::Valid,
            CellStatus::LowTexture,
            CellStatus::Ambiguous,
        ];
        let mut c = CanopyMap::new();
        // Lengths around the SIMD width (32 cells), and the paper grid.
        for len in [0, 1, 31, 32, 33, 64, 95, 7379] {
            // NaN, infinite and empty bands, then random ones (a third of them a single value).
            let fixed = [
                (f64::NAN, 40.0),
                (20.0, f64::NAN),
                (f64::NAN, f64::NAN),
                (f64::NEG_INFINITY, f64::INFINITY),
            ];
            let fixed = fixed.into_iter().chain([(40.0, 20.0), (0.0, -0.0), (-1e300, 1e300)]);
            let random = (0..12).map(|round| {
                let lo = xs[next() as usize % xs.len()];
                (
                    lo,
                    if round % 3 == 0 {
                        lo
                    } else {
                        xs[next() as usize % xs.len()]
                    },
                )
            });
            for (lo, hi) in fixed.chain(random.collect::<Vec<_>>()) {
                let shifts: Vec<f32> = (0..len).map(|_| ss[next() as usize % ss.len()]).collect();
                let st: Vec<CellStatus> = (0..len).map(|_| statuses[next() as usize % 4]).collect();
                for invalid in [CanopyState::Clear, CanopyState::Canopy, CanopyState::Unknown] {
                    let want = reference(&shifts, &st, lo, hi, invalid);
                    let fraction = if len == 0 {
                        0.0
                    } else {
                        want.iter().filter(|&&s| s == CanopyState::Canopy).count() as f64 / len as f64
                    };
                    for cpu in CpuLevel::all_supported() {
                        c.classify(&shifts, &st, lo, hi, invalid, cpu);
                        assert_eq!(c.states(), want, "{cpu:?} {len} {lo:e}..={hi:e}");
                        assert_eq!(c.canopy_fraction(), fraction, "{cpu:?} {len}");
                    }
                }
            }
        }
    }

    #[test]
    fn update_equals_the_f64_classification_on_shifts_at_the_band_ends() {
        let mut next = crate::test_rng(0xD1B5_4A32_D192_ED03);
        let mut c = CanopyMap::new();
        for _ in 0..200 {
            let focal_px = 100.0 + (next() % 1000) as f64 * 0.37;
            let baseline_m = (next() % 300) as f64 * 0.001 - 0.01;
            let near = 0.3 + (next() % 100) as f64 * 0.013;
            let t = CanopyThreshold::new(near, near + 0.01 + (next() % 100) as f64 * 0.029).unwrap();
            let (lo, hi) = t.shift_band_px(focal_px, baseline_m);
            let cells: Vec<(f32, CellStatus)> = shifts_near(&[lo, hi])
                .into_iter()
                .chain((0..40).map(|_| (next() % 2000) as f32 * 0.05))
                .map(|s| (s, CellStatus::Valid))
                .collect();
            let shifts = map(&cells);
            c.update(&shifts, focal_px, baseline_m, t, InvalidPolicy::Clear);
            let want = reference(shifts.shifts(), shifts.statuses(), lo, hi, CanopyState::Clear);
            assert_eq!(c.states(), want, "{lo:e}..={hi:e}");
        }
    }

    #[test]
    fn green_mask_keeps_the_fraction_right() {
        let t = CanopyThreshold::new(1.0, 2.0).unwrap();
        let cells: Vec<(f32, CellStatus)> = (0..100)
            .map(|i| {
                (
                    40.0 + i as f32,
                    if i % 7 == 0 {
                        CellStatus::LowTexture
                    } else {
                        CellStatus::Valid
                    },
                )
            })
            .collect();
        let shifts = map(&cells);
        let green: Vec<bool> = (0..100).map(|i| i % 3 != 0).collect();
        let mut c = CanopyMap::new();
        for policy in [InvalidPolicy::Clear, InvalidPolicy::Canopy, InvalidPolicy::Unknown] {
            c.update(&shifts, 500.0, 0.2, t, policy);
            let before = c.canopy_fraction();
            c.apply_green(&green);
            let canopy = c.states().iter().filter(|&&s| s == CanopyState::Canopy).count();
            assert_eq!(c.canopy_fraction(), canopy as f64 / 100.0, "{policy:?}");
            assert!(c.canopy_fraction() < before, "{policy:?}");
        }
    }
}
