//! Spray accuracy in simulation (the paper's §4.4 future work): what each nozzle actually
//! sprayed, at the nozzle's position, against the true leaf fraction of its zone.
//!
//! [`run_pass`] renders a simulated pass in memory, drives [`sflm_control::Controller`] over it
//! and scores three things along the wall, each a [`WallSchedule`] (per nozzle, the state it
//! applies from each wall position on):
//!
//! * **applied** — what the valves did: every command a [`Step`] gives takes effect one valve
//!   latency later (`DelayConfig::open_latency_s` / `close_latency_s`), and the nozzle's wall
//!   position at that instant is taken on the **true** trajectory (`x(t) − offset_m`). States
//!   are piecewise constant between consecutive steps, so the score follows whatever sequence of
//!   steps the loop gives (frames, or sub-frame ticks between them).
//! * **planned** — where the same controller's decisions put each edge: the controller's own
//!   [`Decider`] rerun on the leaf fractions of its matched steps, with the rule of
//!   [`sflm_control::DelayLine::plan`] (a transition replaces what was planned at or after it).
//!   Applied against planned isolates the delay line ([`align`]).
//! * **oracle** — the same decision rule (threshold, hysteresis, margins, minimum lengths) on the
//!   *true* fractions, sampled at every truth column, with perfect timing ([`oracle`]).
//!
//! The truth ([`ZoneTruth`]) is the simulator's exact wall map (`gt_wall.png`, the one the
//! comparison bench scores against), cut into the nozzle zones' height bands — the
//! [`ZoneLayout`] over the preset's canopy heights that `sflm run` uses.
//!
//! [`against_truth`] scores any pass's applied schedule beside the oracle over a stretch
//! ([`scored_stretch`]); `sflm run` calls it on what its valves were sent when its input has a
//! truth (the simulated pass, a recording with `gt_wall.png`).
//!
//! [`score`] integrates along the wall, per nozzle: **missed canopy** = leaf area passed with
//! the valve closed / leaf area; **wasted** = distance open over a truth column with no leaf /
//! distance open; **saving** = 1 − distance open / distance (continuous spraying is every
//! nozzle open over the whole stretch). A duty between 0 and 1 counts as that fraction open.
//!
//! # Example
//!
//! ```
//! use sflm_eval::spray::{WallSchedule, ZoneTruth, score};
//!
//! // One nozzle, a 10 cm-tall zone, 1 cm columns: leaves (half the zone) on 1.00 ..< 2.00 m.
//! let fractions: Vec<f64> = (0..300).map(|c| if (100..200).contains(&c) { 0.5 } else { 0.0 }).collect();
//! let truth = ZoneTruth::from_fractions(0.0, 0.01, vec![(1.0, 1.1)], vec![fractions])?;
//! // A nozzle open on 0.95 ..< 2.05 m.
//! let mut applied = WallSchedule::closed(1);
//! applied.push(0, 0.95, 1.0)?;
//! applied.push(0, 2.05, 0.0)?;
//! let s = score(&truth, &applied, 0.0, 3.0)?.overall();
//! assert_eq!(s.missed(), Some(0.0));
//! assert!((s.wasted().unwrap() - 0.1 / 1.1).abs() < 1e-9);
//! assert!((s.saving().unwrap() - (1.0 - 1.1 / 3.0)).abs() < 1e-9);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::borrow::Cow;
use std::fmt::Write as _;
use std::path::Path;

use sflm_control::{
    Controller, ControllerConfig, Decider, DecisionConfig, DelayConfig, FrameRef, FrameSource, LoopCounters, LoopError,
    Mount, SourceError, Step, TrajectoryPoint, TrajectorySpeed, Transition, ZoneLayout, Zones,
};
use sflm_core::{CanopyThreshold, GreenMask};
use sflm_sim::{Frame, MotionProfile, Renderer, Scene, SimConfig, SimError, TrajectorySample, image_direction};
use thiserror::Error;

use crate::recording::{Recording, RecordingError};
use crate::{EvalError, WallMap};

/// Why a spray evaluation could not run.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SprayError {
    /// A numeric parameter is outside its valid range.
    #[error("invalid {name} {value} (expected {min} ..= {max})")]
    Parameter {
        /// The parameter's name (`length_m`, `nozzle`, `x_m`…).
        name: &'static str,
        /// The value given.
        value: f64,
        /// Smallest valid value.
        min: f64,
        /// Largest valid value.
        max: f64,
    },
    /// Two inputs disagree (a truth and a schedule of different nozzle counts…).
    #[error("{what} holds {got} nozzles, expected {expected}")]
    Nozzles {
        /// Which input.
        what: &'static str,
        /// Nozzles it holds.
        got: usize,
        /// Nozzles expected.
        expected: usize,
    },
    /// A nozzle zone's height band holds no row of the wall map.
    #[error(
        "nozzle {nozzle}'s zone {bottom_m} ..< {top_m} m holds no row of the truth map ({rows} rows of {cell_m} m from {origin_m} m); use fewer nozzles"
    )]
    EmptyZone {
        /// Nozzle number, 1 the lowest.
        nozzle: usize,
        /// Bottom of the zone, metres above the ground.
        bottom_m: f64,
        /// Top of the zone.
        top_m: f64,
        /// Rows of the map.
        rows: usize,
        /// Height of one row.
        cell_m: f64,
        /// Height of the map's bottom edge.
        origin_m: f64,
    },
    /// The simulator refused the scene or could not write the truth.
    #[error("the simulator refused the pass")]
    Sim(#[from] SimError),
    /// The truth recording could not be read back.
    #[error("reading the simulator's ground truth")]
    Recording(#[from] RecordingError),
    /// A wall map or its geometry was refused.
    #[error("the wall map")]
    Eval(#[from] EvalError),
    /// The controller refused its configuration or an input.
    #[error("the controller")]
    Control(#[from] sflm_control::Error),
    /// The controller's loop stopped.
    #[error("the controller's loop")]
    Loop(#[from] LoopError),
    /// A temporary directory for the truth could not be made.
    #[error("cannot create a temporary directory for the ground truth")]
    Io(#[source] std::io::Error),
}

fn check(name: &'static str, value: f64, min: f64, max: f64) -> Result<(), SprayError> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(SprayError::Parameter { name, value, min, max })
    }
}

/// One change of a nozzle's state along the wall: from `x_m` on it applies `value`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// Wall position, metres along the row.
    pub x_m: f64,
    /// 0 closed, 1 open, a duty in between.
    pub value: f32,
}

/// Per nozzle, the state along the wall as a sequence of [`Edge`]s with increasing positions;
/// closed before the first edge.
#[derive(Debug, Clone, PartialEq)]
pub struct WallSchedule {
    nozzles: Vec<Vec<Edge>>,
}

impl WallSchedule {
    /// `nozzles` nozzles, closed everywhere.
    pub fn closed(nozzles: usize) -> Self {
        Self {
            nozzles: vec![Vec::new(); nozzles],
        }
    }

    /// `nozzles` nozzles, open everywhere (continuous spraying).
    pub fn open(nozzles: usize) -> Self {
        let open = Edge {
            x_m: f64::NEG_INFINITY,
            value: 1.0,
        };
        Self {
            nozzles: vec![vec![open]; nozzles],
        }
    }

    /// Nozzle `nozzle` (index 0 for nozzle 1) applies `value` from `x_m` on. Positions must not
    /// decrease; an edge at the position of the last one replaces it, one that does not change
    /// the state is dropped.
    pub fn push(&mut self, nozzle: usize, x_m: f64, value: f32) -> Result<(), SprayError> {
        let count = self.nozzles.len();
        let edges = self.nozzles.get_mut(nozzle).ok_or(SprayError::Parameter {
            name: "nozzle",
            value: nozzle as f64 + 1.0,
            min: 1.0,
            max: count as f64,
        })?;
        check("nozzle_value", value as f64, 0.0, 1.0)?;
        let last_x = edges.last().map_or(f64::NEG_INFINITY, |e| e.x_m);
        if x_m.is_nan() || x_m < last_x {
            return Err(SprayError::Parameter {
                name: "x_m",
                value: x_m,
                min: last_x,
                max: f64::INFINITY,
            });
        }
        if edges.last().is_some_and(|e| e.x_m == x_m) {
            edges.pop();
        }
        let before = edges.last().map_or(0.0, |e| e.value);
        if before != value {
            edges.push(Edge { x_m, value });
        }
        Ok(())
    }

    /// The plan a sequence of [`Transition`]s makes, by the rule of
    /// [`sflm_control::DelayLine::plan`]: each replaces what was planned for its nozzle at or
    /// after its position.
    pub fn from_plan(nozzles: usize, transitions: &[Transition]) -> Result<Self, SprayError> {
        let mut kept: Vec<Vec<Edge>> = vec![Vec::new(); nozzles];
        for t in transitions {
            let edges = kept.get_mut(t.nozzle).ok_or(SprayError::Parameter {
                name: "nozzle",
                value: t.nozzle as f64 + 1.0,
                min: 1.0,
                max: nozzles as f64,
            })?;
            while edges.last().is_some_and(|e| e.x_m >= t.from_m) {
                edges.pop();
            }
            edges.push(Edge {
                x_m: t.from_m,
                value: t.value,
            });
        }
        let mut out = Self::closed(nozzles);
        for (n, edges) in kept.iter().enumerate() {
            for e in edges {
                out.push(n, e.x_m, e.value)?;
            }
        }
        Ok(out)
    }

    /// Number of nozzles.
    pub fn len(&self) -> usize {
        self.nozzles.len()
    }

    /// True when the schedule has no nozzle.
    pub fn is_empty(&self) -> bool {
        self.nozzles.is_empty()
    }

    /// The edges of nozzle index `nozzle` (empty for a nozzle that does not exist).
    pub fn edges(&self, nozzle: usize) -> &[Edge] {
        self.nozzles.get(nozzle).map_or(&[], Vec::as_slice)
    }

    /// The state of nozzle index `nozzle` at wall position `x_m` (0 for a nozzle that does not
    /// exist).
    pub fn value_at(&self, nozzle: usize, x_m: f64) -> f32 {
        let edges = self.edges(nozzle);
        let i = edges.partition_point(|e| e.x_m <= x_m);
        if i == 0 { 0.0 } else { edges[i - 1].value }
    }
}

/// The true leaf fraction of every nozzle zone along the wall, one value per truth column.
#[derive(Debug, Clone, PartialEq)]
pub struct ZoneTruth {
    x0_m: f64,
    cell_m: f64,
    bands_m: Vec<(f64, f64)>,
    fractions: Vec<Vec<f64>>,
}

impl ZoneTruth {
    /// The zones of `layout` (equal height bands from `bottom_m` to `top_m`, nozzle 1 the
    /// lowest) cut out of a wall map: per column, the fraction of the zone's cells (centre
    /// height in `bottom ..< top`) that are leaf.
    pub fn from_wall(map: &WallMap, layout: &ZoneLayout) -> Result<Self, SprayError> {
        check("nozzles", layout.nozzles as f64, 1.0, sflm_control::MAX_NOZZLES as f64)?;
        check("wall_bottom_m", layout.bottom_m, 0.0, 100.0)?;
        check("wall_top_m", layout.top_m, layout.bottom_m + 1e-6, 100.0)?;
        let g = *map.geometry();
        let r = g.resolution_m;
        let step = (layout.top_m - layout.bottom_m) / layout.nozzles as f64;
        let mut bands_m = Vec::with_capacity(layout.nozzles);
        let mut fractions = Vec::with_capacity(layout.nozzles);
        for n in 0..layout.nozzles {
            let (b, t) = (
                layout.bottom_m + n as f64 * step,
                layout.bottom_m + (n + 1) as f64 * step,
            );
            let rows: Vec<usize> = (0..g.height_px)
                .filter(|&row| {
                    let y = g.origin_y_m + (g.height_px - row) as f64 * r - 0.5 * r;
                    y >= b && y < t
                })
                .collect();
            if rows.is_empty() {
                return Err(SprayError::EmptyZone {
                    nozzle: n + 1,
                    bottom_m: b,
                    top_m: t,
                    rows: g.height_px,
                    cell_m: r,
                    origin_m: g.origin_y_m,
                });
            }
            let f = (0..g.width_px)
                .map(|col| rows.iter().filter(|&&row| map.get(col, row)).count() as f64 / rows.len() as f64)
                .collect();
            bands_m.push((b, t));
            fractions.push(f);
        }
        Ok(Self {
            x0_m: g.origin_x_m,
            cell_m: r,
            bands_m,
            fractions,
        })
    }

    /// A truth given column by column: column `c` of every nozzle covers
    /// `x0_m + c·cell_m ..< x0_m + (c + 1)·cell_m`; `bands_m[n]` is nozzle `n`'s height band
    /// (bottom, top), `fractions[n][c]` its leaf fraction `0 ..= 1`.
    pub fn from_fractions(
        x0_m: f64,
        cell_m: f64,
        bands_m: Vec<(f64, f64)>,
        fractions: Vec<Vec<f64>>,
    ) -> Result<Self, SprayError> {
        check("x0_m", x0_m, -1e6, 1e6)?;
        check("cell_m", cell_m, 1e-4, 1.0)?;
        if bands_m.len() != fractions.len() || fractions.is_empty() {
            return Err(SprayError::Nozzles {
                what: "fractions",
                got: fractions.len(),
                expected: bands_m.len().max(1),
            });
        }
        let columns = fractions[0].len();
        check("columns", columns as f64, 1.0, 1e8)?;
        for (f, &(b, t)) in fractions.iter().zip(&bands_m) {
            check("columns", f.len() as f64, columns as f64, columns as f64)?;
            check("zone_top_m", t - b, 1e-6, 100.0)?;
            for &v in f {
                check("leaf_fraction", v, 0.0, 1.0)?;
            }
        }
        Ok(Self {
            x0_m,
            cell_m,
            bands_m,
            fractions,
        })
    }

    /// Number of nozzles.
    pub fn nozzles(&self) -> usize {
        self.fractions.len()
    }

    /// Nozzle index `n`'s height band (bottom, top), metres.
    ///
    /// # Panics
    /// If `n` is not below [`ZoneTruth::nozzles`].
    pub fn band_m(&self, n: usize) -> (f64, f64) {
        self.bands_m[n]
    }

    /// The wall positions the truth covers, metres.
    pub fn extent_m(&self) -> (f64, f64) {
        let cols = self.fractions[0].len();
        (self.x0_m, self.x0_m + cols as f64 * self.cell_m)
    }

    /// Width of one column, metres.
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// The mean true leaf fraction of nozzle index `n`'s zone over `a_m ..< b_m`, each column
    /// weighted by its overlap (0 outside the truth; the fraction at `a_m` when `b_m <= a_m`).
    pub fn mean_fraction(&self, n: usize, a_m: f64, b_m: f64) -> f64 {
        if b_m <= a_m {
            return self.fraction(n, a_m);
        }
        let c = self.cell_m;
        let first = ((a_m - self.x0_m) / c).floor() as i64;
        let last = ((b_m - self.x0_m) / c).ceil() as i64;
        let mut sum = 0.0;
        for k in first..last {
            let (x0, x1) = (self.x0_m + k as f64 * c, self.x0_m + (k + 1) as f64 * c);
            let overlap = x1.min(b_m) - x0.max(a_m);
            if overlap > 0.0 {
                sum += overlap * self.fraction(n, 0.5 * (x0 + x1));
            }
        }
        sum / (b_m - a_m)
    }

    /// The true leaf fraction of nozzle index `n`'s zone at `x_m` (0 outside the truth, and for
    /// a nozzle that does not exist).
    pub fn fraction(&self, n: usize, x_m: f64) -> f64 {
        let Some(f) = self.fractions.get(n) else {
            return 0.0;
        };
        let c = ((x_m - self.x0_m) / self.cell_m).floor();
        if c >= 0.0 && (c as usize) < f.len() {
            f[c as usize]
        } else {
            0.0
        }
    }
}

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
/// [module documentation](self)); outside the truth's extent the wall counts as leafless.
pub fn score(truth: &ZoneTruth, schedule: &WallSchedule, from_m: f64, to_m: f64) -> Result<SprayScore, SprayError> {
    if schedule.len() != truth.nozzles() {
        return Err(SprayError::Nozzles {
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

/// How far the applied edges fell from the planned ones.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Alignment {
    /// Planned edges in the stretch that found an applied edge of the same kind.
    pub edges: usize,
    /// Planned edges with no applied edge of the same kind within [`MATCH_WINDOW_M`].
    pub unmatched: usize,
    /// Median of |applied − planned|, metres.
    pub median_m: Option<f64>,
    /// Largest |applied − planned|, metres.
    pub max_m: Option<f64>,
    /// Mean of applied − planned (positive: late along the travel), metres.
    pub mean_signed_m: Option<f64>,
}

/// An applied edge farther than this from a planned one is not its realisation, metres.
pub const MATCH_WINDOW_M: f64 = 0.5;

/// For each edge of `planned` in `from_m ..< to_m`, the nearest edge of `applied` of the same
/// kind (opening: to a value above 0; closing: to 0) on the same nozzle.
pub fn align(planned: &WallSchedule, applied: &WallSchedule, from_m: f64, to_m: f64) -> Result<Alignment, SprayError> {
    if planned.len() != applied.len() {
        return Err(SprayError::Nozzles {
            what: "applied schedule",
            got: applied.len(),
            expected: planned.len(),
        });
    }
    let mut errors = Vec::new();
    let mut unmatched = 0;
    for n in 0..planned.len() {
        let (opens, closes): (Vec<f64>, Vec<f64>) = {
            let edges = applied.edges(n);
            (
                edges.iter().filter(|e| e.value > 0.0).map(|e| e.x_m).collect(),
                edges.iter().filter(|e| e.value == 0.0).map(|e| e.x_m).collect(),
            )
        };
        let mut before = 0.0f32;
        for e in planned.edges(n) {
            let opening = e.value > 0.0 && before == 0.0;
            let closing = e.value == 0.0;
            before = e.value;
            if !(opening || closing) || e.x_m < from_m || e.x_m >= to_m {
                continue;
            }
            let xs = if opening { &opens } else { &closes };
            let i = xs.partition_point(|&x| x < e.x_m);
            let nearest = [i.checked_sub(1), Some(i)]
                .into_iter()
                .flatten()
                .filter_map(|j| xs.get(j))
                .map(|&x| x - e.x_m)
                .min_by(|a, b| a.abs().total_cmp(&b.abs()));
            match nearest {
                Some(d) if d.abs() <= MATCH_WINDOW_M => errors.push(d),
                _ => unmatched += 1,
            }
        }
    }
    let mut abs: Vec<f64> = errors.iter().map(|d| d.abs()).collect();
    abs.sort_by(f64::total_cmp);
    let median_m = (!abs.is_empty()).then(|| {
        let m = abs.len() / 2;
        if abs.len() % 2 == 1 {
            abs[m]
        } else {
            0.5 * (abs[m - 1] + abs[m])
        }
    });
    Ok(Alignment {
        edges: errors.len(),
        unmatched,
        median_m,
        max_m: abs.last().copied(),
        mean_signed_m: (!errors.is_empty()).then(|| errors.iter().sum::<f64>() / errors.len() as f64),
    })
}

/// The oracle: `decision` applied to the true fractions at every truth column centre from
/// `from_m` to `to_m`, with perfect timing (what it plans is what it sprays).
pub fn oracle(truth: &ZoneTruth, decision: DecisionConfig, from_m: f64, to_m: f64) -> Result<WallSchedule, SprayError> {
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

/// An oracle that sees what the camera's band sees: at each of `positions_m` (the
/// controller's matched frames) `decision` is applied to the true fraction averaged over
/// `position ± half_width_m`, with perfect timing. Against [`oracle`] it tells how much of the
/// controller's spray comes from the band's footprint and sampling rather than from its
/// canopy detection.
pub fn footprint_oracle(
    truth: &ZoneTruth,
    decision: DecisionConfig,
    positions_m: &[f64],
    half_width_m: f64,
) -> Result<WallSchedule, SprayError> {
    check("half_width_m", half_width_m, 0.0, 100.0)?;
    let n = truth.nozzles();
    let mut decider = Decider::new(decision, n)?;
    let (mut out, mut fractions) = (Vec::new(), vec![0.0; n]);
    for &p in positions_m {
        for (i, f) in fractions.iter_mut().enumerate() {
            *f = truth
                .mean_fraction(i, p - half_width_m, p + half_width_m)
                .clamp(0.0, 1.0);
        }
        decider.update(p, &fractions, &mut out)?;
    }
    WallSchedule::from_plan(n, &out)
}

/// The true motion: odometer at any instant, interpolated linearly between known positions
/// (the profile integrated on a fine grid, or a recording's trajectory).
#[derive(Debug, Clone, PartialEq)]
pub struct TrueMotion {
    t_s: Vec<f64>,
    x_m: Vec<f64>,
}

/// Rate of [`TrueMotion::new`]'s grid: linear interpolation between its samples is within
/// `a·dt²/8` (0.1 µm at 3 m/s²) of the profile.
pub const TRUE_MOTION_HZ: f64 = 2000.0;

impl TrueMotion {
    /// The motion of `profile` over a pass `length_m` long (as [`MotionProfile::trajectory`]).
    pub fn new(profile: &MotionProfile, length_m: f64, seed: u64) -> Self {
        let samples = profile.trajectory(length_m, TRUE_MOTION_HZ, 1.0, seed);
        Self {
            t_s: (0..samples.len()).map(|i| i as f64 / TRUE_MOTION_HZ).collect(),
            x_m: samples.iter().map(|s| s.x_m).collect(),
        }
    }

    /// The motion through `(t_s, x_m)` points in time order (a recording's `trajectory.csv`):
    /// exact at the points, linear between them (within `a·dt²/8` of the true motion for frames
    /// `dt` apart).
    pub fn from_points(points: &[(f64, f64)]) -> Result<Self, SprayError> {
        check("trajectory_points", points.len() as f64, 1.0, f64::MAX)?;
        let mut last_t = f64::NEG_INFINITY;
        for &(t, x) in points {
            check("t_s", t, last_t.max(-1e9), 1e9)?;
            check("x_m", x, -1e6, 1e6)?;
            last_t = t;
        }
        Ok(Self {
            t_s: points.iter().map(|p| p.0).collect(),
            x_m: points.iter().map(|p| p.1).collect(),
        })
    }

    /// Odometer at `t_s`, held at the ends of the pass.
    pub fn odometer_at(&self, t_s: f64) -> f64 {
        let (Some(&first), Some(&last)) = (self.x_m.first(), self.x_m.last()) else {
            return 0.0;
        };
        let i = self.t_s.partition_point(|&t| t <= t_s);
        if t_s.is_nan() || i == 0 {
            return first;
        }
        if i >= self.t_s.len() {
            return last;
        }
        let (t0, t1) = (self.t_s[i - 1], self.t_s[i]);
        let w = if t1 > t0 { (t_s - t0) / (t1 - t0) } else { 1.0 };
        self.x_m[i - 1] + w * (self.x_m[i] - self.x_m[i - 1])
    }

    /// The first and last positions, metres.
    pub fn extent_m(&self) -> (f64, f64) {
        (
            self.x_m.first().copied().unwrap_or(0.0),
            self.x_m.last().copied().unwrap_or(0.0),
        )
    }
}

/// The valve commands of a pass, per nozzle: `(t_s, value)` at each change, from closed.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandLog {
    nozzles: Vec<Vec<(f64, f32)>>,
    last: Vec<f32>,
}

impl CommandLog {
    /// A log of `nozzles` nozzles, all closed.
    pub fn new(nozzles: usize) -> Self {
        Self {
            nozzles: vec![Vec::new(); nozzles],
            last: vec![0.0; nozzles],
        }
    }

    /// From `t_s` on the valves are commanded `states` (index 0 for nozzle 1; read as far as
    /// both go). Calls must come in increasing time.
    pub fn record(&mut self, t_s: f64, states: &[f32]) {
        for ((log, last), &s) in self.nozzles.iter_mut().zip(&mut self.last).zip(states) {
            if s != *last {
                *last = s;
                log.push((t_s, s));
            }
        }
    }

    /// The changes of nozzle index `n`.
    pub fn changes(&self, n: usize) -> &[(f64, f32)] {
        self.nozzles.get(n).map_or(&[], Vec::as_slice)
    }

    /// What the valves did along the wall: each command takes effect a latency later
    /// (`delay.open_latency_s` to open, `close_latency_s` to close; effects in the order they
    /// happen), at the nozzle's wall position `motion.odometer_at(t) − delay.offset_m`.
    pub fn applied(&self, delay: &DelayConfig, motion: &TrueMotion) -> Result<WallSchedule, SprayError> {
        let mut out = WallSchedule::closed(self.nozzles.len());
        let mut effects: Vec<(f64, f32)> = Vec::new();
        for (n, log) in self.nozzles.iter().enumerate() {
            effects.clear();
            effects.extend(log.iter().map(|&(t, v)| {
                let latency_s = if v > 0.0 {
                    delay.open_latency_s
                } else {
                    delay.close_latency_s
                };
                (t + latency_s, v)
            }));
            effects.sort_by(|a, b| a.0.total_cmp(&b.0));
            for &(t, v) in &effects {
                out.push(n, motion.odometer_at(t) - delay.offset_m, v)?;
            }
        }
        Ok(out)
    }
}

/// The lead-in of a scored stretch, metres: the first frames fill the controller's ring before
/// it decides anything ([`SprayOptions::lead_in_m`]'s default).
pub const LEAD_IN_M: f64 = 0.5;

/// The wall stretch a pass is scored over: from `lead_in_m` past the camera's first position
/// `first_m` to where the nozzles, `offset_m` behind the camera, are at its last position
/// `last_m` (an empty stretch at the start if the pass is shorter than that).
pub fn scored_stretch(first_m: f64, last_m: f64, offset_m: f64, lead_in_m: f64) -> (f64, f64) {
    let a = first_m + lead_in_m;
    (a, (last_m - offset_m).max(a))
}

/// A valve schedule scored against the truth, beside the oracle's score on the same stretch.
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
/// started where the truth starts so that it is warm at the stretch. What `sflm eval spray` and
/// `sflm run` report.
pub fn against_truth(
    truth: &ZoneTruth,
    decision: DecisionConfig,
    applied: &WallSchedule,
    stretch_m: (f64, f64),
) -> Result<TruthScores, SprayError> {
    let (a, b) = stretch_m;
    let oracle_schedule = oracle(truth, decision, truth.extent_m().0.min(a), b)?;
    Ok(TruthScores {
        stretch_m,
        applied: score(truth, applied, a, b)?,
        oracle: score(truth, &oracle_schedule, a, b)?,
        oracle_schedule,
    })
}

/// What [`run_pass`] simulates and how the controller runs.
#[derive(Debug, Clone, PartialEq)]
pub struct SprayOptions {
    /// Scene preset (`april`, `may`, `june`, `lab`).
    pub preset: String,
    /// Pass length, metres (`2 ..= 1000`).
    pub length_m: f64,
    /// Frame rate, frames per second (`1 ..= 120`).
    pub fps: f64,
    /// Seed of the scene.
    pub seed: u64,
    /// Speed profile of the pass.
    pub motion: MotionProfile,
    /// Number of nozzles over the canopy height (`1 ..= 64`).
    pub nozzles: usize,
    /// Opening threshold, leaf percentage (`0 ..= 100`); closing 5 points below (as `sflm run`).
    pub threshold_pct: f64,
    /// AND the canopy map with the green mask.
    pub green_mask: bool,
    /// Match with the paper's profile (integer shifts, no texture or uniqueness test) instead
    /// of the controller's default, [`sflm_core::SflmProfile::full`].
    pub paper: bool,
    /// Decide on the slice of the band that looks at the wall travelled since the last frame
    /// ([`sflm_control::ControllerConfig::slice`]).
    pub slice: bool,
    /// The scored stretch starts this far along the wall (the frame ring filling and the first
    /// decision; the camera has seen it from the first frame), metres (`0 ..= length_m / 2`).
    pub lead_in_m: f64,
}

impl Default for SprayOptions {
    /// `june`, 20 m at a constant 2 m/s (the paper's Figs. 17–18 speed), 15 fps, seed 1,
    /// 10 nozzles, 15 % threshold, no green mask, 0.5 m lead-in.
    fn default() -> Self {
        Self {
            preset: "june".into(),
            length_m: 20.0,
            fps: 15.0,
            seed: 1,
            motion: MotionProfile::Constant { speed_mps: 2.0 },
            nozzles: 10,
            threshold_pct: 15.0,
            green_mask: false,
            paper: false,
            slice: false,
            lead_in_m: LEAD_IN_M,
        }
    }
}

/// Everything one pass gave.
#[derive(Debug, Clone, PartialEq)]
pub struct SprayReport {
    /// The scored wall stretch, metres.
    pub stretch_m: (f64, f64),
    /// Frames rendered.
    pub frames: usize,
    /// Steps the loop gave (frames, or frames and ticks).
    pub steps: usize,
    /// Duration of the pass, seconds.
    pub duration_s: f64,
    /// Distance travelled, metres.
    pub travelled_m: f64,
    /// Top speed of the pass, m/s.
    pub max_speed_mps: f64,
    /// The controller's frame counters.
    pub counters: LoopCounters,
    /// The controller's configuration (zones, decision, delay).
    pub config: ControllerConfig,
    /// The zones' height bands, metres, index 0 for nozzle 1.
    pub bands_m: Vec<(f64, f64)>,
    /// What the valves did.
    pub applied: WallSchedule,
    /// What the controller planned.
    pub planned: WallSchedule,
    /// What the oracle sprayed.
    pub oracle: WallSchedule,
    /// The SfLM controller's score (applied).
    pub sflm: SprayScore,
    /// The score of the controller's plan with perfect timing.
    pub sflm_planned: SprayScore,
    /// The oracle's score.
    pub oracle_score: SprayScore,
    /// Width of the camera band on the wall, metres (`band_width_px · wall distance / focal`).
    pub band_width_m: f64,
    /// The score of [`footprint_oracle`] over the band at the controller's matched frames.
    pub footprint_score: SprayScore,
    /// Applied against planned edges: the delay line's error.
    pub alignment: Alignment,
    /// The oracle's own alignment (0 by construction).
    pub oracle_alignment: Alignment,
}

/// The simulated pass as a frame source: each frame rendered in memory when it is asked for,
/// from a scene and trajectory that are owned (`sflm run`) or borrowed (`sflm eval spray`).
pub struct SimFrames<'a> {
    scene: Cow<'a, Scene>,
    renderer: Renderer,
    trajectory: Cow<'a, [TrajectorySample]>,
    frame: Frame,
    next: usize,
    progress: Option<&'a mut (dyn FnMut(usize, usize) + Send)>,
}

impl<'a> SimFrames<'a> {
    /// One frame per trajectory sample, rendered by `renderer`.
    pub fn new(scene: Cow<'a, Scene>, renderer: Renderer, trajectory: impl Into<Cow<'a, [TrajectorySample]>>) -> Self {
        Self {
            scene,
            renderer,
            trajectory: trajectory.into(),
            frame: Frame::default(),
            next: 0,
            progress: None,
        }
    }

    /// Calls `progress(frames done, frames)` after each frame.
    pub fn with_progress(mut self, progress: &'a mut (dyn FnMut(usize, usize) + Send)) -> Self {
        self.progress = Some(progress);
        self
    }
}

impl std::fmt::Debug for SimFrames<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimFrames")
            .field("next", &self.next)
            .field("frames", &self.trajectory.len())
            .finish_non_exhaustive()
    }
}

impl FrameSource for SimFrames<'_> {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        let Some(sample) = self.trajectory.get(self.next) else {
            return Ok(None);
        };
        self.renderer.render(&self.scene, sample.x_m, &mut self.frame);
        self.next += 1;
        if let Some(progress) = self.progress.as_mut() {
            progress(self.next, self.trajectory.len());
        }
        Ok(Some(FrameRef {
            index: (self.next - 1) as u64,
            t_s: sample.t_s,
            rgb: &self.frame.rgb,
            width_px: self.frame.width,
            height_px: self.frame.height,
        }))
    }
}

/// The simulator's trajectory as the controller's speed source reads it.
pub fn trajectory_points(samples: &[TrajectorySample]) -> Vec<TrajectoryPoint> {
    samples
        .iter()
        .map(|s| TrajectoryPoint {
            t_s: s.t_s,
            x_m: s.x_m,
            speed_mps: s.speed_mps,
        })
        .collect()
}

/// The simulator's exact wall map of the pass `config` describes: written by
/// [`sflm_sim::write_recording`] into `dir` for a copy of `config` that renders only three
/// frames and no sensor (the scene depends on the camera, the scene and the seed only; the map
/// covers the travel and the camera's view beyond both ends), and read back.
pub fn truth_wall(config: &SimConfig, dir: &Path) -> Result<WallMap, SprayError> {
    let mut c = config.clone();
    // Frames at 0, L/n, …, L: the last frame at the pass's end, so the map covers it.
    let steps = (c.length_m / 40.0).ceil().max(2.0);
    c.camera.fps = 1.0;
    c.camera.exposure_s = c.camera.exposure_s.min(1.0);
    c.camera.readout_s = c.camera.readout_s.min(1.0);
    c.motion = MotionProfile::Constant {
        speed_mps: c.length_m / steps,
    };
    c.sensors.ir.enabled = false;
    c.sensors.lidar.enabled = false;
    c.sensors.rgbd.enabled = false;
    c.truth.enabled = true;
    sflm_sim::write_recording(&c, dir, &mut |_, _| {})?;
    Ok(Recording::open(dir)?.gt_wall()?)
}

/// The true leaf fraction of `layout`'s zones along the simulated pass `config` describes:
/// [`truth_wall`] (in a temporary directory) cut by [`ZoneTruth::from_wall`].
pub fn sim_truth(config: &SimConfig, layout: &ZoneLayout) -> Result<ZoneTruth, SprayError> {
    let tmp = tempfile::tempdir().map_err(SprayError::Io)?;
    let wall = truth_wall(config, tmp.path())?;
    ZoneTruth::from_wall(&wall, layout)
}

/// Renders the pass `options` describes, runs the controller over it and scores it;
/// `progress(done, total)` after every frame.
pub fn run_pass(
    options: &SprayOptions,
    progress: &mut (dyn FnMut(usize, usize) + Send),
) -> Result<SprayReport, SprayError> {
    check("length_m", options.length_m, 2.0, 1000.0)?;
    check("fps", options.fps, 1.0, 120.0)?;
    check("nozzles", options.nozzles as f64, 1.0, sflm_control::MAX_NOZZLES as f64)?;
    check("threshold_pct", options.threshold_pct, 0.0, 100.0)?;
    check("lead_in_m", options.lead_in_m, 0.0, options.length_m / 2.0)?;
    let mut config = SimConfig::preset(&options.preset)?;
    config.seed = options.seed;
    config.length_m = options.length_m;
    config.camera.fps = options.fps;
    config.camera.exposure_s = config.camera.exposure_s.min(1.0 / options.fps);
    config.motion = options.motion.clone();
    config.validate()?;
    let intrinsics = config.camera.intrinsics()?;
    let scene = Scene::generate(&config)?;
    let trajectory = config.motion.trajectory(
        config.length_m,
        config.camera.fps,
        config.encoder.ticks_per_m,
        config.seed,
    );
    let mut speed = TrajectorySpeed::new(trajectory_points(&trajectory))?;
    let canopy_m = scene
        .canopy_band_m()
        .unwrap_or((config.scene.wall_distance_m * 0.8, config.scene.wall_distance_m * 1.2));
    let canopy = CanopyThreshold::new(canopy_m.0, canopy_m.1).map_err(|_| SprayError::Parameter {
        name: "canopy_min_m",
        value: canopy_m.0,
        min: 0.0,
        max: canopy_m.1,
    })?;
    let (bottom_m, top_m) = config.canopy_heights_m();
    let layout = ZoneLayout {
        nozzles: options.nozzles,
        bottom_m,
        top_m,
    };
    let mount = Mount {
        camera_height_m: config.camera.height_m,
        wall_distance_m: config.scene.wall_distance_m,
    };
    let zones = Zones::from_geometry(&intrinsics, &mount, &layout)?;
    let mut cc = ControllerConfig::new(intrinsics, image_direction(&intrinsics), canopy, zones);
    cc.decision.on_pct = options.threshold_pct;
    cc.decision.off_pct = (options.threshold_pct - 5.0).max(0.0);
    if options.paper {
        cc.sflm = sflm_core::SflmProfile::paper();
    }
    cc.sflm.green = options.green_mask.then(GreenMask::default);
    cc.slice = options.slice;
    let mut controller = Controller::new(cc.clone())?;

    let nozzles = options.nozzles;
    let mut log = CommandLog::new(nozzles);
    let mut decider = Decider::new(cc.decision, nozzles)?;
    let mut plan: Vec<Transition> = Vec::new();
    let mut steps = 0usize;
    let mut matched_m: Vec<f64> = Vec::new();
    let mut replay: Option<sflm_control::Error> = None;
    let mut frames = SimFrames::new(
        Cow::Borrowed(&scene),
        Renderer::new(intrinsics, config.camera.height_m),
        &trajectory[..],
    )
    .with_progress(progress);
    let mut on_step = |step: &Step<'_>| -> Result<(), SourceError> {
        steps += 1;
        log.record(step.t_s, step.states);
        // The controller's decider ran on this step's fractions iff it matched a pair.
        // Where the decision was made: the decided frame's odometer (with the default profile
        // a gap before this step's).
        let decided_m = step.decided_m.unwrap_or(step.odometer_m);
        if step.gap_frames.is_some() {
            matched_m.push(decided_m);
        }
        if step.gap_frames.is_some()
            && replay.is_none()
            && let Err(e) = decider.update(decided_m, step.leaf_fractions, &mut plan)
        {
            replay = Some(e);
        }
        Ok(())
    };
    controller.run(&mut frames, &mut speed, &mut on_step)?;
    if let Some(e) = replay {
        return Err(e.into());
    }

    let motion = TrueMotion::new(&config.motion, config.length_m, config.seed);
    let last = trajectory.last().copied();
    let travelled_m = last.map_or(0.0, |s| s.x_m);
    let stretch_m = scored_stretch(0.0, travelled_m, cc.delay.offset_m, options.lead_in_m);
    let truth = sim_truth(&config, &layout)?;

    let applied = log.applied(&cc.delay, &motion)?;
    let planned = WallSchedule::from_plan(nozzles, &plan)?;
    let scores = against_truth(&truth, cc.decision, &applied, stretch_m)?;
    let band_width_m = cc.sflm.band_width_px as f64 * config.scene.wall_distance_m / intrinsics.focal_px;
    let footprint = footprint_oracle(&truth, cc.decision, &matched_m, 0.5 * band_width_m)?;
    let (a, b) = stretch_m;
    Ok(SprayReport {
        band_width_m,
        footprint_score: score(&truth, &footprint, a, b)?,
        stretch_m,
        frames: trajectory.len(),
        steps,
        duration_s: last.map_or(0.0, |s| s.t_s),
        travelled_m,
        max_speed_mps: trajectory.iter().map(|s| s.speed_mps).fold(0.0, f64::max),
        counters: controller.counters(),
        bands_m: (0..nozzles).map(|n| truth.band_m(n)).collect(),
        sflm: scores.applied,
        sflm_planned: score(&truth, &planned, a, b)?,
        oracle_score: scores.oracle,
        alignment: align(&planned, &applied, a, b)?,
        oracle_alignment: align(&scores.oracle_schedule, &scores.oracle_schedule, a, b)?,
        applied,
        planned,
        oracle: scores.oracle_schedule,
        config: cc,
    })
}

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{:.1}", 100.0 * v))
}

fn cm(v: Option<f64>) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{:.2}", 100.0 * v))
}

/// Header of [`csv_string`].
pub const CSV_HEADER: &str =
    "controller,nozzle,bottom_m,top_m,length_m,open_m,wasted_m,leaf_m2,missed_m2,missed_pct,wasted_pct,saving_pct";

/// The scores as CSV ([`CSV_HEADER`]): one row per controller (`sflm`, `sflm_planned`,
/// `oracle`, `footprint_oracle`) and nozzle (1 the lowest), then `all` for the boom; an undefined percentage is
/// empty.
pub fn csv_string(report: &SprayReport) -> String {
    let mut out = String::from(CSV_HEADER);
    out.push('\n');
    let p = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{:.3}", 100.0 * v));
    for (name, s) in [
        ("sflm", &report.sflm),
        ("sflm_planned", &report.sflm_planned),
        ("oracle", &report.oracle_score),
        ("footprint_oracle", &report.footprint_score),
    ] {
        let all = s.overall();
        let (lo, hi) = (
            report.bands_m.first().map_or(0.0, |b| b.0),
            report.bands_m.last().map_or(0.0, |b| b.1),
        );
        let rows = s
            .nozzles
            .iter()
            .enumerate()
            .map(|(i, n)| {
                (
                    (i + 1).to_string(),
                    report.bands_m.get(i).copied().unwrap_or_default(),
                    n,
                )
            })
            .chain(std::iter::once(("all".to_string(), (lo, hi), &all)));
        for (nozzle, (b, t), n) in rows {
            let _ = writeln!(
                out,
                "{name},{nozzle},{b:.4},{t:.4},{:.4},{:.4},{:.4},{:.6},{:.6},{},{},{}",
                n.length_m,
                n.open_m,
                n.wasted_m,
                n.leaf_m2,
                n.missed_m2,
                p(n.missed()),
                p(n.wasted()),
                p(n.saving())
            );
        }
    }
    out
}

fn alignment_json(a: &Alignment) -> serde_json::Value {
    serde_json::json!({
        "edges": a.edges,
        "unmatched": a.unmatched,
        "median_m": a.median_m,
        "max_m": a.max_m,
        "mean_signed_m": a.mean_signed_m,
    })
}

fn score_json(s: &SprayScore) -> serde_json::Value {
    let one = |n: &NozzleScore| {
        serde_json::json!({
            "length_m": n.length_m,
            "open_m": n.open_m,
            "wasted_m": n.wasted_m,
            "leaf_m2": n.leaf_m2,
            "missed_m2": n.missed_m2,
            "missed": n.missed(),
            "wasted": n.wasted(),
            "saving": n.saving(),
        })
    };
    serde_json::json!({
        "overall": one(&s.overall()),
        "nozzles": s.nozzles.iter().map(one).collect::<Vec<_>>(),
    })
}

fn schedule_json(s: &WallSchedule) -> serde_json::Value {
    (0..s.len())
        .map(|n| s.edges(n).iter().map(|e| [e.x_m, e.value as f64]).collect::<Vec<_>>())
        .collect::<Vec<_>>()
        .into()
}

/// The report as JSON: the pass, the scores (fractions `0 ..= 1`, `null` when undefined), the
/// alignments (metres) and the three schedules (per nozzle, `[x_m, value]` edges).
pub fn to_json(report: &SprayReport) -> serde_json::Value {
    let c = &report.config;
    serde_json::json!({
        "schedules": {
            "applied": schedule_json(&report.applied),
            "planned": schedule_json(&report.planned),
            "oracle": schedule_json(&report.oracle),
        },
        "stretch_m": [report.stretch_m.0, report.stretch_m.1],
        "frames": report.frames,
        "steps": report.steps,
        "duration_s": report.duration_s,
        "travelled_m": report.travelled_m,
        "max_speed_mps": report.max_speed_mps,
        "counters": {
            "frames": report.counters.frames,
            "matched": report.counters.matched,
            "below_min_speed": report.counters.below_min_speed,
            "no_pair": report.counters.no_pair,
            "no_overlap": report.counters.no_overlap,
        },
        "zones_m": report.bands_m.iter().map(|b| [b.0, b.1]).collect::<Vec<_>>(),
        "decision": {
            "on_pct": c.decision.on_pct,
            "off_pct": c.decision.off_pct,
            "min_on_m": c.decision.min_on_m,
            "min_off_m": c.decision.min_off_m,
            "margin_before_m": c.decision.margin_before_m,
            "margin_after_m": c.decision.margin_after_m,
        },
        "delay": {
            "offset_m": c.delay.offset_m,
            "open_latency_s": c.delay.open_latency_s,
            "close_latency_s": c.delay.close_latency_s,
        },
        "sflm": score_json(&report.sflm),
        "sflm_planned": score_json(&report.sflm_planned),
        "oracle": score_json(&report.oracle_score),
        "band_width_m": report.band_width_m,
        "footprint_oracle": score_json(&report.footprint_score),
        "alignment": alignment_json(&report.alignment),
        "oracle_alignment": alignment_json(&report.oracle_alignment),
    })
}

/// The report as a text table: per nozzle (the highest first, as on the boom) missed, wasted
/// and saving for SfLM and the oracle, the boom, and the alignment of the valves' edges.
pub fn table(report: &SprayReport) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "nozzle  zone (m)      | SfLM missed %  wasted %  saving % | oracle missed %  wasted %  saving %"
    );
    let rows = report
        .sflm
        .nozzles
        .iter()
        .zip(&report.oracle_score.nozzles)
        .enumerate()
        .rev();
    for (i, (s, o)) in rows {
        let (b, t) = report.bands_m.get(i).copied().unwrap_or_default();
        let _ = writeln!(
            out,
            "{:>6}  {b:.2}..{t:.2}    | {:>13} {:>9} {:>9} | {:>15} {:>9} {:>9}",
            i + 1,
            pct(s.missed()),
            pct(s.wasted()),
            pct(s.saving()),
            pct(o.missed()),
            pct(o.wasted()),
            pct(o.saving())
        );
    }
    let (s, o) = (report.sflm.overall(), report.oracle_score.overall());
    let _ = writeln!(
        out,
        "   all                | {:>13} {:>9} {:>9} | {:>15} {:>9} {:>9}",
        pct(s.missed()),
        pct(s.wasted()),
        pct(s.saving()),
        pct(o.missed()),
        pct(o.wasted()),
        pct(o.saving())
    );
    let f = report.footprint_score.overall();
    let _ = writeln!(
        out,
        "oracle over the camera band ({:.2} m of wall) at the matched frames: missed {} %, wasted {} %, saving {} %",
        report.band_width_m,
        pct(f.missed()),
        pct(f.wasted()),
        pct(f.saving())
    );
    let a = &report.alignment;
    let _ = writeln!(
        out,
        "valve edges against the controller's plan: {} edges ({} unmatched), |error| median {} cm, max {} cm, mean signed {} cm",
        a.edges,
        a.unmatched,
        cm(a.median_m),
        cm(a.max_m),
        cm(a.mean_signed_m)
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One nozzle, 10 cm tall, 1 cm columns over 0 ..< 3 m: half-leaf on 1.00 ..< 2.00 m.
    fn truth() -> ZoneTruth {
        let f = (0..300)
            .map(|c| if (100..200).contains(&c) { 0.5 } else { 0.0 })
            .collect();
        ZoneTruth::from_fractions(0.0, 0.01, vec![(1.0, 1.1)], vec![f]).unwrap()
    }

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
    fn the_oracle_opens_at_the_canopy_with_its_margins_and_aligns_with_itself_exactly() {
        let decision = DecisionConfig::default();
        let o = oracle(&truth(), decision, 0.0, 3.0).unwrap();
        let e = o.edges(0);
        assert_eq!(e.len(), 2, "{e:?}");
        // The first column above 15 % is centred at 1.005 m, the first below 10 % at 2.005 m.
        assert!((e[0].x_m - (1.005 - 0.05)).abs() < 1e-9 && e[0].value == 1.0, "{e:?}");
        assert!((e[1].x_m - (2.005 + 0.05)).abs() < 1e-9 && e[1].value == 0.0, "{e:?}");
        let s = score(&truth(), &o, 0.0, 3.0).unwrap().overall();
        assert_eq!(s.missed(), Some(0.0));
        let a = align(&o, &o, 0.0, 3.0).unwrap();
        assert_eq!(
            (a.edges, a.unmatched, a.median_m, a.max_m),
            (2, 0, Some(0.0), Some(0.0))
        );
    }

    #[test]
    fn alignment_measures_how_far_each_planned_edge_was_applied() {
        let mut plan = WallSchedule::closed(1);
        let mut applied = WallSchedule::closed(1);
        for (x, v, late) in [(1.0, 1.0, 0.03), (2.0, 0.0, 0.01), (2.5, 1.0, -0.02), (2.8, 0.0, 0.0)] {
            plan.push(0, x, v).unwrap();
            applied.push(0, x + late, v).unwrap();
        }
        // An extra close-open pair (a stop) in the applied schedule is no planned edge.
        let mut with_stop = WallSchedule::closed(1);
        for e in applied.edges(0) {
            with_stop.push(0, e.x_m, e.value).unwrap();
            if e.x_m == 1.03 {
                with_stop.push(0, 1.5, 0.0).unwrap();
                with_stop.push(0, 1.51, 1.0).unwrap();
            }
        }
        for a in [&applied, &with_stop] {
            let r = align(&plan, a, 0.0, 3.0).unwrap();
            assert_eq!((r.edges, r.unmatched), (4, 0));
            assert!((r.median_m.unwrap() - 0.015).abs() < 1e-9, "{r:?}");
            assert!((r.max_m.unwrap() - 0.03).abs() < 1e-9, "{r:?}");
            assert!((r.mean_signed_m.unwrap() - 0.005).abs() < 1e-9, "{r:?}");
        }
        // Edges outside the stretch are not counted; one never applied is unmatched.
        let r = align(&plan, &WallSchedule::closed(1), 0.0, 2.2).unwrap();
        assert_eq!((r.edges, r.unmatched), (0, 2));
    }

    #[test]
    fn a_later_transition_replaces_the_plan_after_it() {
        let t = |from_m, value| Transition {
            nozzle: 0,
            from_m,
            value,
        };
        let p = WallSchedule::from_plan(1, &[t(1.0, 1.0), t(2.0, 0.0), t(1.8, 1.0), t(3.0, 0.0)]).unwrap();
        assert_eq!(
            p.edges(0),
            &[Edge { x_m: 1.0, value: 1.0 }, Edge { x_m: 3.0, value: 0.0 }]
        );
        assert_eq!(
            (p.value_at(0, 0.5), p.value_at(0, 2.5), p.value_at(0, 3.0)),
            (0.0, 1.0, 0.0)
        );
        assert!(
            WallSchedule::from_plan(
                1,
                &[Transition {
                    nozzle: 1,
                    ..t(0.0, 1.0)
                }]
            )
            .is_err()
        );
    }

    #[test]
    fn commands_take_effect_a_latency_later_on_the_true_motion() {
        let motion = TrueMotion::new(&MotionProfile::Constant { speed_mps: 2.0 }, 10.0, 0);
        assert!((motion.odometer_at(1.2345) - 2.469).abs() < 1e-9);
        let delay = DelayConfig {
            offset_m: 0.5,
            open_latency_s: 0.06,
            close_latency_s: 0.03,
        };
        let mut log = CommandLog::new(2);
        log.record(0.0, &[0.0, 0.0]);
        log.record(1.0, &[1.0, 0.0]);
        log.record(1.5, &[1.0, 0.0]);
        log.record(2.0, &[0.0, 1.0]);
        assert_eq!(log.changes(0), &[(1.0, 1.0), (2.0, 0.0)]);
        let a = log.applied(&delay, &motion).unwrap();
        let x: Vec<f64> = a.edges(0).iter().map(|e| e.x_m).collect();
        assert!(
            (x[0] - (2.0 * 1.06 - 0.5)).abs() < 1e-9 && (x[1] - (2.0 * 2.03 - 0.5)).abs() < 1e-9,
            "{x:?}"
        );
        assert_eq!(a.edges(1).len(), 1);
    }

    #[test]
    fn a_recorded_trajectory_is_interpolated_between_its_frames() {
        let m = TrueMotion::from_points(&[(0.0, 0.0), (0.1, 0.2), (0.2, 0.5)]).unwrap();
        assert_eq!(m.odometer_at(-1.0), 0.0);
        assert!((m.odometer_at(0.05) - 0.1).abs() < 1e-12);
        assert!((m.odometer_at(0.15) - 0.35).abs() < 1e-12);
        assert_eq!(m.odometer_at(0.2), 0.5);
        assert_eq!(m.odometer_at(5.0), 0.5);
        assert_eq!(m.extent_m(), (0.0, 0.5));
        assert!(TrueMotion::from_points(&[]).is_err());
        assert!(
            TrueMotion::from_points(&[(0.1, 0.0), (0.0, 0.1)]).is_err(),
            "time goes forward"
        );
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
        let s = against_truth(&truth, DecisionConfig::default(), &applied, stretch).unwrap();
        assert!((s.applied.overall().missed().unwrap() - 0.5).abs() < 1e-9, "{s:?}");
        assert!((s.applied.overall().saving().unwrap() - (1.0 - 0.5 / 2.5)).abs() < 1e-9);
        let o = s.oracle.overall();
        assert_eq!(o.missed(), Some(0.0));
        // The oracle opens 5 cm before the first leaf column and closes 5 cm after the last.
        assert!((o.saving().unwrap() - (1.0 - 1.1 / 2.5)).abs() < 1e-9, "{o:?}");
        assert!(s.leafless().is_empty());
        let bare = ZoneTruth::from_fractions(0.0, 0.01, vec![(1.0, 1.1)], vec![vec![0.0; 300]]).unwrap();
        let s = against_truth(&bare, DecisionConfig::default(), &applied, stretch).unwrap();
        assert_eq!(s.leafless(), vec![0]);
        assert_eq!(s.applied.overall().missed(), None, "no leaf, nothing to miss");
    }

    #[test]
    fn bad_inputs_are_refused_with_their_ranges() {
        let mut s = WallSchedule::closed(1);
        s.push(0, 1.0, 1.0).unwrap();
        assert!(matches!(
            s.push(0, 0.5, 0.0),
            Err(SprayError::Parameter { name: "x_m", .. })
        ));
        assert!(matches!(
            s.push(1, 2.0, 0.0),
            Err(SprayError::Parameter { name: "nozzle", .. })
        ));
        assert!(matches!(s.push(0, 2.0, 1.5), Err(SprayError::Parameter { .. })));
        assert!(matches!(
            score(&truth(), &WallSchedule::open(2), 0.0, 1.0),
            Err(SprayError::Nozzles {
                got: 2,
                expected: 1,
                ..
            })
        ));
        assert!(ZoneTruth::from_fractions(0.0, 0.01, vec![(0.0, 1.0)], vec![vec![1.5]]).is_err());
        let e = run_pass(
            &SprayOptions {
                length_m: 1.0,
                ..SprayOptions::default()
            },
            &mut |_, _| {},
        )
        .unwrap_err();
        assert_eq!(e.to_string(), "invalid length_m 1 (expected 2 ..= 1000)");
    }

    #[test]
    fn zone_truth_cuts_the_wall_map_into_height_bands() {
        use crate::WallGeometry;
        // 3 columns × 4 rows of 0.25 m from the ground: leaf in the top row, and row 2 of col 1.
        let g = WallGeometry::new(3, 4, 0.0, 0.0, 0.25).unwrap();
        #[rustfmt::skip]
        let leaves = vec![
            true, true, true,
            false, false, false,
            false, true, false,
            false, false, false,
        ];
        let map = WallMap::from_leaves(g, leaves).unwrap();
        let layout = ZoneLayout {
            nozzles: 2,
            bottom_m: 0.0,
            top_m: 1.0,
        };
        let t = ZoneTruth::from_wall(&map, &layout).unwrap();
        assert_eq!(
            (t.fraction(0, 0.1), t.fraction(0, 0.3), t.fraction(1, 0.6)),
            (0.0, 0.5, 0.5)
        );
        assert_eq!(t.extent_m(), (0.0, 0.75));
        let fine = ZoneLayout { nozzles: 8, ..layout };
        assert!(matches!(
            ZoneTruth::from_wall(&map, &fine),
            Err(SprayError::EmptyZone { .. })
        ));
    }
}
