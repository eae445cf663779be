//! Scores of a valve schedule against a [`ZoneTruth`], per nozzle: **missed canopy** = leaf area
//! passed with the valve closed / leaf area; **wasted** = distance open over a truth column with
//! no leaf / distance open; **saving** = 1 − distance open / distance (continuous spraying is
//! every nozzle open over the whole stretch). A duty between 0 and 1 counts as that fraction
//! open. Beside it, the [`oracle`]: the same decision rule on the true fractions with perfect
//! timing; [`against_truth`] gives both, what `sflm run` and `sflm eval spray` report.
//!
//! And the **depth oracle**: the same rule, with perfect timing, on what a perfect depth sensor
//! sees in the canopy band ([`ZoneTruth::from_depth`]: leaves, but also the shoots, trunks,
//! cordons, wires and posts at canopy depth), scored against the *leaf* truth like everything
//! else. The controller against it is what its depth map costs; it against the oracle is what
//! telling leaf from wood at canopy depth would save.

use sflm_control::{Decider, DecisionConfig};

use super::error::{TruthError, check};
use super::schedule::{Edge, WallSchedule};
use super::truth::ZoneTruth;

/// What one nozzle did over the scored stretch.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NozzleScore {
    /// Length of the stretch, metres.
    pub length_m: f64,
    /// Distance open (duty-weighted), metres.
    pub open_m: f64,
    /// Distance open over truth columns with no leaf in the zone, metres.
    pub wasted_m: f64,
    /// Leaf area of the zone, m².
    pub leaf_m2: f64,
    /// Leaf area passed with the valve closed, m².
    pub missed_m2: f64,
}

fn ratio(a: f64, b: f64) -> Option<f64> {
    (b > 0.0).then(|| (a / b).clamp(0.0, 1.0))
}

impl NozzleScore {
    /// Missed canopy, `0 ..= 1`: leaf area passed closed / leaf area (`None` without leaves).
    pub fn missed(&self) -> Option<f64> {
        ratio(self.missed_m2, self.leaf_m2)
    }

    /// Wasted spray, `0 ..= 1`: distance open over no leaf / distance open (`None` if never
    /// open).
    pub fn wasted(&self) -> Option<f64> {
        ratio(self.wasted_m, self.open_m)
    }

    /// Saving against continuous spraying, `0 ..= 1`: 1 − distance open / distance (`None` for
    /// an empty stretch).
    pub fn saving(&self) -> Option<f64> {
        ratio(self.open_m, self.length_m).map(|o| 1.0 - o)
    }

    fn add(&mut self, o: &NozzleScore) {
        self.length_m += o.length_m;
        self.open_m += o.open_m;
        self.wasted_m += o.wasted_m;
        self.leaf_m2 += o.leaf_m2;
        self.missed_m2 += o.missed_m2;
    }
}

/// Every nozzle's [`NozzleScore`] over one stretch.
#[derive(Debug, Clone, PartialEq)]
pub struct SprayScore {
    /// Index 0 for nozzle 1 (the lowest).
    pub nozzles: Vec<NozzleScore>,
}

impl SprayScore {
    /// The whole boom: lengths, distances and areas summed over the nozzles (so the overall
    /// saving is open nozzle-metres against every nozzle open, and the missed canopy is by
    /// area).
    pub fn overall(&self) -> NozzleScore {
        let mut all = NozzleScore::default();
        for n in &self.nozzles {
            all.add(n);
        }
        all
    }
}

/// Open length of `edges` (closed before the first) over `a ..< b`, starting the search at
/// `*cursor` (the index of the first edge after `a`; positions `a` must not decrease between
/// calls).
fn open_length(edges: &[Edge], cursor: &mut usize, a: f64, b: f64) -> f64 {
    while *cursor < edges.len() && edges[*cursor].x_m <= a {
        *cursor += 1;
    }
    let mut value = if *cursor == 0 {
        0.0
    } else {
        edges[*cursor - 1].value as f64
    };
    let (mut x, mut open) = (a, 0.0);
    let mut i = *cursor;
    while i < edges.len() && edges[i].x_m < b {
        open += value * (edges[i].x_m - x);
        x = edges[i].x_m;
        value = edges[i].value as f64;
        i += 1;
    }
    open + value * (b - x)
}

/// Scores `schedule` against `truth` over the wall stretch `from_m ..< to_m` (see the
/// [module documentation](crate::pass)); outside the truth's extent the wall counts as leafless.
pub fn score(truth: &ZoneTruth, schedule: &WallSchedule, from_m: f64, to_m: f64) -> Result<SprayScore, TruthError> {
    if schedule.len() != truth.nozzles() {
        return Err(TruthError::Nozzles {
            what: "schedule",
            got: schedule.len(),
            expected: truth.nozzles(),
        });
    }
    check("from_m", from_m, -1e6, 1e6)?;
    check("to_m", to_m, from_m, 1e6)?;
    let c = truth.cell_m;
    let mut nozzles = Vec::with_capacity(truth.nozzles());
    for (n, f) in truth.fractions.iter().enumerate() {
        let (b, t) = truth.bands_m[n];
        let height_m = t - b;
        let edges = schedule.edges(n);
        let mut cursor = 0;
        let mut s = NozzleScore {
            length_m: to_m - from_m,
            ..NozzleScore::default()
        };
        // Column boundaries x0 + k·c cut the stretch into pieces of constant truth.
        let mut a = from_m;
        while a < to_m {
            let k = ((a - truth.x0_m) / c).floor();
            let mut next = truth.x0_m + (k + 1.0) * c;
            if next <= a {
                next = a + c * 1e-6;
            }
            let b_m = next.min(to_m);
            let fraction = if k >= 0.0 && (k as usize) < f.len() {
                f[k as usize]
            } else {
                0.0
            };
            let open = open_length(edges, &mut cursor, a, b_m);
            s.open_m += open;
            if fraction == 0.0 {
                s.wasted_m += open;
            }
            s.leaf_m2 += fraction * (b_m - a) * height_m;
            s.missed_m2 += fraction * ((b_m - a) - open).max(0.0) * height_m;
            a = b_m;
        }
        nozzles.push(s);
    }
    Ok(SprayScore { nozzles })
}

/// The oracle: `decision` applied to the true fractions at every truth column centre from
/// `from_m` to `to_m`, with perfect timing (what it plans is what it sprays).
pub fn oracle(truth: &ZoneTruth, decision: DecisionConfig, from_m: f64, to_m: f64) -> Result<WallSchedule, TruthError> {
    check("from_m", from_m, -1e6, 1e6)?;
    check("to_m", to_m, from_m, 1e6)?;
    let n = truth.nozzles();
    let mut decider = Decider::new(decision, n)?;
    let (mut out, mut fractions) = (Vec::new(), vec![0.0; n]);
    let c = truth.cell_m;
    let first = ((from_m - truth.x0_m) / c).floor().max(0.0) as usize;
    let last = ((to_m - truth.x0_m) / c).ceil().max(0.0) as usize;
    for col in first..last.min(truth.fractions[0].len()) {
        for (f, t) in fractions.iter_mut().zip(&truth.fractions) {
            *f = t[col];
        }
        decider.update(truth.x0_m + (col as f64 + 0.5) * c, &fractions, &mut out)?;
    }
    WallSchedule::from_plan(n, &out)
}

/// The lead-in of a scored stretch, metres: the first frames fill the controller's ring before
/// it decides anything (the default of `sflm-eval`'s `SprayOptions::lead_in_m`).
pub const LEAD_IN_M: f64 = 0.5;

/// The wall stretch a pass is scored over: from `lead_in_m` past the camera's first position
/// `first_m` to where the nozzles, `offset_m` behind the camera, are at its last position
/// `last_m` (an empty stretch at the start if the pass is shorter than that).
pub fn scored_stretch(first_m: f64, last_m: f64, offset_m: f64, lead_in_m: f64) -> (f64, f64) {
    let a = first_m + lead_in_m;
    (a, (last_m - offset_m).max(a))
}

/// A valve schedule scored against the truth, beside the oracle's score on the same stretch
/// and, when there is a depth truth, the depth oracle's.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthScores {
    /// The scored wall stretch, metres.
    pub stretch_m: (f64, f64),
    /// The schedule's score.
    pub applied: SprayScore,
    /// What the oracle sprayed ([`oracle`], warm from the truth's start).
    pub oracle_schedule: WallSchedule,
    /// The oracle's score.
    pub oracle: SprayScore,
    /// What the depth oracle sprayed ([`oracle`] on the depth truth, warm from its start), when
    /// a depth truth was given.
    pub depth_oracle_schedule: Option<WallSchedule>,
    /// The depth oracle's score against the leaf truth.
    pub depth_oracle: Option<SprayScore>,
}

impl TruthScores {
    /// The nozzles (index 0 for nozzle 1) whose zone holds no leaf over the stretch.
    pub fn leafless(&self) -> Vec<usize> {
        (self.oracle.nozzles.iter().enumerate())
            .filter(|(_, n)| n.leaf_m2 == 0.0)
            .map(|(i, _)| i)
            .collect()
    }
}

/// Scores `applied` (what the valves did along the wall) against `truth` over `stretch_m`,
/// beside the oracle: `decision` on the true fractions with perfect timing, its hysteresis
/// started where the truth starts so that it is warm at the stretch; and, given `depth` (the
/// zones of the depth map in the canopy band, [`ZoneTruth::from_depth`]), the depth oracle:
/// the same on `depth`, scored against `truth`. What `sflm eval spray` and `sflm run` report.
pub fn against_truth(
    truth: &ZoneTruth,
    depth: Option<&ZoneTruth>,
    decision: DecisionConfig,
    applied: &WallSchedule,
    stretch_m: (f64, f64),
) -> Result<TruthScores, TruthError> {
    let (oracle_schedule, oracle) = scored_oracle(truth, truth, decision, stretch_m)?;
    let (depth_oracle_schedule, depth_oracle) = match depth {
        Some(d) => {
            let (schedule, score) = scored_oracle(truth, d, decision, stretch_m)?;
            (Some(schedule), Some(score))
        }
        None => (None, None),
    };
    Ok(TruthScores {
        stretch_m,
        applied: score(truth, applied, stretch_m.0, stretch_m.1)?,
        oracle,
        oracle_schedule,
        depth_oracle,
        depth_oracle_schedule,
    })
}

/// The [`oracle`] of `decision` on `decided_on` (the leaf truth, or the depth truth for the
/// depth oracle), its hysteresis started where that truth starts so that it is warm at
/// `stretch_m`, and its score against the leaf `truth` over `stretch_m`.
pub fn scored_oracle(
    truth: &ZoneTruth,
    decided_on: &ZoneTruth,
    decision: DecisionConfig,
    stretch_m: (f64, f64),
) -> Result<(WallSchedule, SprayScore), TruthError> {
    let (a, b) = stretch_m;
    let schedule = oracle(decided_on, decision, decided_on.extent_m().0.min(a), b)?;
    let score = score(truth, &schedule, a, b)?;
    Ok((schedule, score))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::half_leaf_truth as truth;

    #[test]
    fn an_always_open_nozzle_misses_nothing_and_saves_nothing() {
        let s = score(&truth(), &WallSchedule::open(1), 0.0, 3.0).unwrap().overall();
        assert_eq!(s.missed(), Some(0.0));
        assert_eq!(s.saving(), Some(0.0));
        assert!((s.wasted().unwrap() - 2.0 / 3.0).abs() < 1e-9, "{s:?}");
        assert!((s.leaf_m2 - 0.5 * 1.0 * 0.1).abs() < 1e-9);
    }

    #[test]
    fn an_always_closed_nozzle_misses_everything() {
        let s = score(&truth(), &WallSchedule::closed(1), 0.0, 3.0).unwrap().overall();
        assert_eq!(s.missed(), Some(1.0));
        assert_eq!(s.saving(), Some(1.0));
        assert_eq!(s.wasted(), None, "never open");
    }

    #[test]
    fn partial_intervals_and_duties_are_integrated_exactly() {
        let mut s = WallSchedule::closed(1);
        // Open 1.505 ..< 2.5 (half a column at the start), then a half duty from 2.5 on.
        s.push(0, 1.505, 1.0).unwrap();
        s.push(0, 2.5, 0.5).unwrap();
        let r = score(&truth(), &s, 0.0, 3.0).unwrap().nozzles[0];
        assert!((r.open_m - (0.995 + 0.25)).abs() < 1e-9, "{r:?}");
        assert!((r.missed().unwrap() - 0.505).abs() < 1e-9, "{r:?}");
        assert!((r.wasted_m - (0.5 + 0.25)).abs() < 1e-9, "{r:?}");
        // Outside the truth the wall is leafless.
        let r = score(&truth(), &WallSchedule::open(1), 3.0, 4.0).unwrap().nozzles[0];
        assert_eq!((r.leaf_m2, r.wasted_m), (0.0, 1.0));
    }

    #[test]
    fn against_truth_scores_a_schedule_beside_the_oracle() {
        let truth = truth();
        let stretch = scored_stretch(0.0, 3.5, 0.5, LEAD_IN_M);
        assert_eq!(stretch, (0.5, 3.0));
        // Open over the second half of the leaves only.
        let mut applied = WallSchedule::closed(1);
        applied.push(0, 1.5, 1.0).unwrap();
        applied.push(0, 2.0, 0.0).unwrap();
        let s = against_truth(&truth, None, DecisionConfig::default(), &applied, stretch).unwrap();
        assert!((s.applied.overall().missed().unwrap() - 0.5).abs() < 1e-9, "{s:?}");
        assert!((s.applied.overall().saving().unwrap() - (1.0 - 0.5 / 2.5)).abs() < 1e-9);
        let o = s.oracle.overall();
        assert_eq!(o.missed(), Some(0.0));
        // The oracle opens 5 cm before the first leaf column and closes 5 cm after the last.
        assert!((o.saving().unwrap() - (1.0 - 1.1 / 2.5)).abs() < 1e-9, "{o:?}");
        assert!(s.leafless().is_empty());
        assert_eq!(
            (&s.depth_oracle, &s.depth_oracle_schedule),
            (&None, &None),
            "no depth truth given"
        );
        let bare = ZoneTruth::from_fractions(0.0, 0.01, vec![(1.0, 1.1)], vec![vec![0.0; 300]]).unwrap();
        let s = against_truth(&bare, None, DecisionConfig::default(), &applied, stretch).unwrap();
        assert_eq!(s.leafless(), vec![0]);
        assert_eq!(s.applied.overall().missed(), None, "no leaf, nothing to miss");
    }

    #[test]
    fn the_depth_oracle_sprays_the_wood_at_canopy_depth_and_is_scored_on_the_leaves() {
        let truth = truth();
        // What a depth sensor sees: the leaves on 1.00 ..< 2.00 m, and a 10 cm post filling
        // the zone at 2.50 ..< 2.60 m.
        let mut depth: Vec<f64> = (0..300).map(|c| truth.fraction(0, c as f64 * 0.01 + 0.005)).collect();
        depth[250..260].fill(1.0);
        let depth = ZoneTruth::from_fractions(0.0, 0.01, vec![truth.band_m(0)], vec![depth]).unwrap();
        let s = against_truth(
            &truth,
            Some(&depth),
            DecisionConfig::default(),
            &WallSchedule::closed(1),
            (0.5, 3.0),
        )
        .unwrap();
        let (o, d) = (s.oracle.overall(), s.depth_oracle.as_ref().unwrap().overall());
        // The post costs its 10 cm, the margins either side and the minimum opening.
        assert!(
            d.saving().unwrap() < o.saving().unwrap() - 0.1 / 2.5,
            "{d:?} against {o:?}"
        );
        assert!(d.saving().unwrap() >= 0.0);
        // Against the leaves the spray on the post is waste, and no leaf is missed.
        assert_eq!(d.missed(), Some(0.0));
        assert!(d.wasted_m > o.wasted_m + 0.1 - 1e-9, "{d:?}");
        assert_eq!(d.leaf_m2, o.leaf_m2);
    }

    #[test]
    fn bad_inputs_are_refused_with_their_ranges() {
        let mut s = WallSchedule::closed(1);
        s.push(0, 1.0, 1.0).unwrap();
        assert!(matches!(
            s.push(0, 0.5, 0.0),
            Err(TruthError::Parameter(sflm_core::OutOfRange { name: "x_m", .. }))
        ));
        assert!(matches!(
            s.push(1, 2.0, 0.0),
            Err(TruthError::Parameter(sflm_core::OutOfRange { name: "nozzle", .. }))
        ));
        assert!(matches!(
            s.push(0, 2.0, 1.5),
            Err(TruthError::Parameter(sflm_core::OutOfRange { .. }))
        ));
        assert!(matches!(
            score(&truth(), &WallSchedule::open(2), 0.0, 1.0),
            Err(TruthError::Nozzles {
                got: 2,
                expected: 1,
                ..
            })
        ));
        assert!(ZoneTruth::from_fractions(0.0, 0.01, vec![(0.0, 1.0)], vec![vec![1.5]]).is_err());
    }
}
