//! Leaf maps in wall coordinates and their comparison with a ground truth (paper §3.1, eqs. 1–3).
//!
//! A [`WallMap`] (defined in `sflm-sim`, which draws the truth and reads it from recordings) is
//! a binary image of the leaf wall: x along the row in the direction of travel, height above the
//! ground, 1 cm per pixel by default (the paper's maps, §4: "about 1 cm per pixel"). Every system under test and the ground truth are drawn into maps of the same
//! [`WallGeometry`] and compared pixel by pixel into a [`Confusion`].

use std::ops::{Add, AddAssign};

use crate::EvalError;

pub use sflm_sim::{DEFAULT_RESOLUTION_M, MAX_WALL_PX, WallGeometry, WallMap};

/// Confusion counts of an estimate against a ground truth, in pixels.
///
/// Positive means "leaf". A rate whose denominator is zero (no leaf in the truth for the TPR, no
/// bare wall for the FPR, an empty comparison for the accuracy) is undefined and returned as
/// `None`, never as NaN; tables print it as an empty field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Confusion {
    /// Leaf in the estimate and in the truth.
    pub tp: u64,
    /// Leaf in the estimate, none in the truth (over-estimation).
    pub fp: u64,
    /// No leaf in either.
    pub tn: u64,
    /// No leaf in the estimate, leaf in the truth (under-estimation, or nothing measured).
    pub fn_: u64,
}

impl Confusion {
    /// Counts of `estimate` against `truth`; both must have the same [`WallGeometry`].
    pub fn compare(estimate: &WallMap, truth: &WallMap) -> Result<Self, EvalError> {
        Self::check(estimate, truth)?;
        Ok(Self::tally(estimate.leaves().iter().zip(truth.leaves())))
    }

    /// Counts of `estimate` against `truth` over the cells `scored` marks (leaf = counted); all
    /// three must have the same [`WallGeometry`]. A system that describes only part of the wall
    /// (the IR barrier's receiver rows) is scored where it describes it.
    pub fn compare_within(estimate: &WallMap, truth: &WallMap, scored: &WallMap) -> Result<Self, EvalError> {
        Self::check(estimate, truth)?;
        Self::check(scored, truth)?;
        Ok(Self::tally(
            estimate
                .leaves()
                .iter()
                .zip(truth.leaves())
                .zip(scored.leaves())
                .filter_map(|(pair, &s)| s.then_some(pair)),
        ))
    }

    fn check(estimate: &WallMap, truth: &WallMap) -> Result<(), EvalError> {
        if estimate.geometry().same_as(truth.geometry()) {
            return Ok(());
        }
        Err(EvalError::GeometryMismatch {
            estimate: estimate.geometry().to_string(),
            truth: truth.geometry().to_string(),
        })
    }

    /// Tallies `(estimate, truth)` pairs through [`Confusion::count`].
    fn tally<'a>(pairs: impl Iterator<Item = (&'a bool, &'a bool)>) -> Self {
        let mut c = Confusion::default();
        for (&e, &t) in pairs {
            c.count(e, t);
        }
        c
    }

    /// Counts one pixel: leaf in the estimate, leaf in the truth.
    pub fn count(&mut self, estimate: bool, truth: bool) {
        match (estimate, truth) {
            (true, true) => self.tp += 1,
            (true, false) => self.fp += 1,
            (false, false) => self.tn += 1,
            (false, true) => self.fn_ += 1,
        }
    }

    /// Leaf pixels in the truth, `P = TP + FN`.
    pub fn positives(&self) -> u64 {
        self.tp + self.fn_
    }

    /// Bare pixels in the truth, `N = FP + TN`.
    pub fn negatives(&self) -> u64 {
        self.fp + self.tn
    }

    /// Pixels compared, `P + N`.
    pub fn total(&self) -> u64 {
        self.positives() + self.negatives()
    }

    /// True-positive rate `TP / (TP + FN)` (eq. 1); `None` when the truth has no leaf.
    pub fn tpr(&self) -> Option<f64> {
        ratio(self.tp, self.positives())
    }

    /// False-positive rate `FP / (FP + TN)` (eq. 2); `None` when the truth has no bare pixel.
    pub fn fpr(&self) -> Option<f64> {
        ratio(self.fp, self.negatives())
    }

    /// Accuracy `(TP + TN) / (P + N)` (eq. 3); `None` when nothing was compared.
    pub fn accuracy(&self) -> Option<f64> {
        ratio(self.tp + self.tn, self.total())
    }
}

fn ratio(num: u64, den: u64) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}

impl Add for Confusion {
    type Output = Confusion;
    fn add(self, o: Confusion) -> Confusion {
        Confusion {
            tp: self.tp + o.tp,
            fp: self.fp + o.fp,
            tn: self.tn + o.tn,
            fn_: self.fn_ + o.fn_,
        }
    }
}

impl AddAssign for Confusion {
    fn add_assign(&mut self, o: Confusion) {
        *self = *self + o;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sflm_sim::testing::{geometry as geom, wall_map as map};

    #[test]
    fn hand_made_maps_give_known_counts() {
        let truth = map(4, 3, &["##..", "##..", "...."]);
        let est = map(4, 3, &["#.#.", "##..", "..#."]);
        let c = Confusion::compare(&est, &truth).unwrap();
        assert_eq!(
            c,
            Confusion {
                tp: 3,
                fp: 2,
                tn: 6,
                fn_: 1
            }
        );
        assert_eq!(c.positives(), 4);
        assert_eq!(c.negatives(), 8);
        assert_eq!(c.tpr(), Some(0.75));
        assert_eq!(c.fpr(), Some(0.25));
        assert_eq!(c.accuracy(), Some(0.75));
    }

    #[test]
    fn perfect_estimate_scores_one_and_zero() {
        let truth = map(3, 2, &["#.#", ".#."]);
        let c = Confusion::compare(&truth, &truth).unwrap();
        assert_eq!((c.tpr(), c.fpr(), c.accuracy()), (Some(1.0), Some(0.0), Some(1.0)));
    }

    #[test]
    fn a_sensor_that_samples_nothing_scores_tpr_zero() {
        let truth = map(4, 2, &["##.#", ".##."]);
        let nothing = WallMap::new(*truth.geometry());
        let c = Confusion::compare(&nothing, &truth).unwrap();
        assert_eq!(c.tpr(), Some(0.0));
        assert_eq!(c.fpr(), Some(0.0));
        assert_eq!(c.fn_, 5);
        assert_eq!(c.accuracy(), Some(3.0 / 8.0));
    }

    #[test]
    fn empty_denominators_are_none_not_nan() {
        let bare = map(2, 1, &[".."]);
        let full = map(2, 1, &["##"]);
        let c = Confusion::compare(&full, &bare).unwrap();
        assert_eq!(c.tpr(), None, "no leaf in the truth");
        assert_eq!(c.fpr(), Some(1.0));
        let c = Confusion::compare(&bare, &full).unwrap();
        assert_eq!(c.fpr(), None, "no bare wall in the truth");
        assert_eq!(Confusion::default().accuracy(), None);
    }

    #[test]
    fn counts_add_up_over_passes() {
        let a = Confusion {
            tp: 1,
            fp: 2,
            tn: 3,
            fn_: 4,
        };
        let mut s = a;
        s += a;
        assert_eq!(s, a + a);
        assert_eq!(s.total(), 20);
    }

    #[test]
    fn geometries_must_match() {
        let a = WallMap::new(geom(4, 3));
        let b = WallMap::new(geom(3, 4));
        assert!(matches!(
            Confusion::compare(&a, &b),
            Err(EvalError::GeometryMismatch { .. })
        ));
        let shifted = WallMap::new(WallGeometry::new(4, 3, 0.05, 0.0, 0.01).unwrap());
        assert!(matches!(
            Confusion::compare(&a, &shifted),
            Err(EvalError::GeometryMismatch { .. })
        ));
        assert!(WallMap::from_leaves(geom(2, 2), vec![false; 3]).is_err());
    }
}
