//! Valve states along the wall and the motion that puts them there: [`WallSchedule`] (per
//! nozzle, the state from each wall position on), [`CommandLog`] (what the valves were sent, in
//! time) and [`TrueMotion`] (the odometer at any instant), which together give where each
//! command took effect.

use sflm_control::{DelayConfig, Transition};

use super::error::{TruthError, check};
use crate::motion::MotionProfile;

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
    pub fn push(&mut self, nozzle: usize, x_m: f64, value: f32) -> Result<(), TruthError> {
        let count = self.nozzles.len();
        let edges = self
            .nozzles
            .get_mut(nozzle)
            .ok_or(TruthError::Parameter(sflm_core::OutOfRange {
                name: "nozzle",
                value: nozzle as f64 + 1.0,
                min: 1.0,
                max: count as f64,
            }))?;
        check("nozzle_value", value as f64, 0.0, 1.0)?;
        let last_x = edges.last().map_or(f64::NEG_INFINITY, |e| e.x_m);
        if x_m.is_nan() || x_m < last_x {
            return Err(TruthError::Parameter(sflm_core::OutOfRange {
                name: "x_m",
                value: x_m,
                min: last_x,
                max: f64::INFINITY,
            }));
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
    pub fn from_plan(nozzles: usize, transitions: &[Transition]) -> Result<Self, TruthError> {
        let mut kept: Vec<Vec<Edge>> = vec![Vec::new(); nozzles];
        for t in transitions {
            let edges = kept
                .get_mut(t.nozzle)
                .ok_or(TruthError::Parameter(sflm_core::OutOfRange {
                    name: "nozzle",
                    value: t.nozzle as f64 + 1.0,
                    min: 1.0,
                    max: nozzles as f64,
                }))?;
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
    pub fn from_points(points: &[(f64, f64)]) -> Result<Self, TruthError> {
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
    pub fn applied(&self, delay: &DelayConfig, motion: &TrueMotion) -> Result<WallSchedule, TruthError> {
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
