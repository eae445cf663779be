//! The delay line, indexed by distance travelled: each planned transition reaches the valve
//! when the nozzle reaches the wall position the camera saw.
//!
//! **Positions.** One odometer (metres, non-decreasing) serves the camera and the nozzles. A
//! *wall position* is the odometer reading at which the camera's line of sight met that part of
//! the wall; the nozzles sit `offset_m` behind the camera along the row, so at odometer `o` they
//! face wall position `o − offset_m`. Because the line is indexed by distance and not by time,
//! starts, stops and accelerations between the camera and the nozzle do not misalign it (the
//! failure of time-based delays in the paper's field trials, §4.3), and a stop holds every
//! state.
//!
//! **Latency.** A valve opens `open_latency_s` and closes `close_latency_s` after its command.
//! A transition to a value is commanded `latency × current speed` metres before the nozzle
//! reaches it (the opening latency for any nonzero value, the closing one for 0). The residual
//! error is the change of speed during the latency: `½·a·L²`, 3.6 mm at 2 m/s² and 60 ms.
//!
//! **Late transitions.** A transition planned for a wall position the command point has already
//! passed (camera too close to the nozzle for the margins and latency) is commanded at the next
//! [`DelayLine::advance`] and counted in [`DelayLine::late_transitions`].
//!
//! **Reversing is refused.** A decreasing odometer returns [`Error::Reversing`] and changes
//! nothing: the plan ahead of the nozzles describes forward travel only. A backing tractor
//! should close its nozzles (the loop's minimum-speed rule) and resume the row forwards.

use std::collections::VecDeque;

use sflm_core::check_range;

use crate::decision::Transition;
use crate::error::Error;

/// Where the nozzles are and how slowly their valves respond.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayConfig {
    /// Distance along the row from the camera's line of sight back to the nozzles, metres
    /// (positive: the nozzles follow the camera).
    pub offset_m: f64,
    /// Time from an open command to the valve being open, seconds.
    pub open_latency_s: f64,
    /// Time from a close command to the valve being closed, seconds.
    pub close_latency_s: f64,
}

impl DelayConfig {
    /// Checks every parameter against its range.
    pub fn validate(&self) -> Result<(), Error> {
        check_range("nozzle_offset_m", self.offset_m, 0.0, 100.0)?;
        check_range("open_latency_s", self.open_latency_s, 0.0, 10.0)?;
        check_range("close_latency_s", self.close_latency_s, 0.0, 10.0)?;
        Ok(())
    }

    fn latency_s(&self, value: f32) -> f64 {
        if value > 0.0 {
            self.open_latency_s
        } else {
            self.close_latency_s
        }
    }
}

/// Highest speed accepted, m/s.
const MAX_SPEED_MPS: f64 = 100.0;

/// One planned change: `(wall position, value)`.
type Entry = (f64, f32);

/// Per nozzle, the plan between the camera and the nozzle, and the commanded value.
#[derive(Debug, Clone, PartialEq)]
pub struct DelayLine {
    config: DelayConfig,
    queues: Vec<VecDeque<Entry>>,
    commanded: Vec<f32>,
    odometer_m: Option<f64>,
    speed_mps: f64,
    late: u64,
}

impl DelayLine {
    /// A line for `nozzles` nozzles, every valve commanded closed.
    pub fn new(config: DelayConfig, nozzles: usize) -> Result<Self, Error> {
        config.validate()?;
        check_range("nozzles", nozzles as f64, 1.0, crate::MAX_NOZZLES as f64)?;
        Ok(Self {
            config,
            // A few transitions per metre between camera and nozzle; grows once if needed.
            queues: vec![VecDeque::with_capacity(64); nozzles],
            commanded: vec![0.0; nozzles],
            odometer_m: None,
            speed_mps: 0.0,
            late: 0,
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &DelayConfig {
        &self.config
    }

    /// Wall position at which a transition to `value` is commanded, at the last odometer and
    /// speed given.
    fn command_point_m(&self, odometer_m: f64, value: f32) -> f64 {
        odometer_m - self.config.offset_m + self.config.latency_s(value) * self.speed_mps
    }

    /// Adds a change of plan: from wall position `t.from_m` on, nozzle `t.nozzle` is `t.value`.
    /// What was planned for that nozzle at or after `t.from_m` is dropped.
    pub fn plan(&mut self, t: Transition) -> Result<(), Error> {
        let count = self.queues.len();
        let Some(queue) = self.queues.get_mut(t.nozzle) else {
            return Err(Error::Nozzle {
                nozzle: t.nozzle + 1,
                count,
            });
        };
        check_range("from_m", t.from_m, f64::MIN, f64::MAX)?;
        check_range("nozzle_value", t.value as f64, 0.0, 1.0)?;
        while queue.back().is_some_and(|&(x, _)| x >= t.from_m) {
            queue.pop_back();
        }
        let before = queue.back().map_or(self.commanded[t.nozzle], |&(_, v)| v);
        if before == t.value {
            return Ok(());
        }
        queue.push_back((t.from_m, t.value));
        if let Some(o) = self.odometer_m
            && t.from_m < self.command_point_m(o, t.value)
        {
            self.late += 1;
        }
        Ok(())
    }

    /// Moves to odometer `odometer_m` at `speed_mps` and returns the value each valve is to be
    /// commanded to now, index 0 for nozzle 1.
    pub fn advance(&mut self, odometer_m: f64, speed_mps: f64) -> Result<&[f32], Error> {
        check_range("odometer_m", odometer_m, f64::MIN, f64::MAX)?;
        check_range("speed_mps", speed_mps, 0.0, MAX_SPEED_MPS)?;
        if let Some(last) = self.odometer_m
            && odometer_m < last
        {
            return Err(Error::Reversing {
                what: "odometer_m",
                from_m: last,
                to_m: odometer_m,
            });
        }
        self.odometer_m = Some(odometer_m);
        self.speed_mps = speed_mps;
        let (open_point, close_point) = (
            self.command_point_m(odometer_m, 1.0),
            self.command_point_m(odometer_m, 0.0),
        );
        let due = |&(x, v): &Entry| x <= if v > 0.0 { open_point } else { close_point };
        for (queue, commanded) in self.queues.iter_mut().zip(&mut self.commanded) {
            loop {
                match (queue.front(), queue.get(1)) {
                    (Some(&front), _) if due(&front) => {
                        *commanded = front.1;
                        queue.pop_front();
                    }
                    // A close not yet due before an opening already due (the opening latency
                    // is the longer): the gap is shorter than the latencies' difference; stay
                    // open through it rather than miss the start of the next interval.
                    (Some(&(_, 0.0)), Some(&next)) if next.1 > 0.0 && due(&next) => {
                        queue.pop_front();
                    }
                    _ => break,
                }
            }
        }
        Ok(&self.commanded)
    }

    /// The values commanded at the last [`DelayLine::advance`], index 0 for nozzle 1.
    pub fn commanded(&self) -> &[f32] {
        &self.commanded
    }

    /// Transitions planned too late to be commanded on time, since the start.
    pub fn late_transitions(&self) -> u64 {
        self.late
    }

    /// Transitions waiting for nozzle index `nozzle` (0 for a nozzle that does not exist).
    pub fn pending(&self, nozzle: usize) -> usize {
        self.queues.get(nozzle).map_or(0, VecDeque::len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A speed profile: segments of constant acceleration `(duration_s, accel_mps2)` from rest.
    struct Profile(Vec<(f64, f64)>);

    impl Profile {
        /// `(odometer_m, speed_mps)` at `t_s`.
        fn at(&self, t_s: f64) -> (f64, f64) {
            let (mut t0, mut x, mut v) = (0.0, 0.0, 0.0);
            for &(d, a) in &self.0 {
                let dt = (t_s - t0).min(d);
                if dt <= 0.0 {
                    break;
                }
                x += v * dt + 0.5 * a * dt * dt;
                v = (v + a * dt).max(0.0);
                t0 += d;
            }
            (x, v)
        }

        fn duration_s(&self) -> f64 {
            self.0.iter().map(|s| s.0).sum()
        }
    }

    /// The leaves each nozzle's zone sees along the wall: toggles every 0.13..0.5 m from 1 m on.
    fn wall(nozzle: usize, x_m: f64) -> f32 {
        let (mut edge, mut open, mut n) = (1.0 + 0.17 * nozzle as f64, false, 0u32);
        while edge <= x_m {
            open = !open;
            n += 1;
            edge += 0.13 + 0.37 * ((n as f64 * 0.618_034 + nozzle as f64 * 0.3) % 1.0);
        }
        if open { 1.0 } else { 0.0 }
    }

    const NOZZLES: usize = 2;
    const CONFIG: DelayConfig = DelayConfig {
        offset_m: 1.5,
        open_latency_s: 0.060,
        close_latency_s: 0.030,
    };

    /// Runs camera (15 fps), delay line and valves (1 ms ticks) over `profile`; checks that
    /// every transition the camera saw is applied, in order, within 1 cm of its wall position.
    /// Returns the worst error in metres.
    fn check_alignment(profile: &Profile) -> f64 {
        let mut line = DelayLine::new(CONFIG, NOZZLES).unwrap();
        let mut seen = [0.0f32; NOZZLES];
        let mut planned: Vec<Vec<(f64, f32)>> = vec![Vec::new(); NOZZLES];
        let mut applied: Vec<Vec<(f64, f32)>> = vec![Vec::new(); NOZZLES];
        let mut in_flight: Vec<(f64, usize, f32)> = Vec::new();
        let mut last_command = [0.0f32; NOZZLES];
        let (tick_s, frame_s) = (0.001, 1.0 / 15.0);
        let ticks = (profile.duration_s() / tick_s) as usize;
        let mut next_frame = 0usize;
        for k in 0..=ticks {
            let t = k as f64 * tick_s;
            let (o, v) = profile.at(t);
            if t + 1e-12 >= next_frame as f64 * frame_s {
                next_frame += 1;
                for (n, seen) in seen.iter_mut().enumerate() {
                    let value = wall(n, o);
                    if value != *seen {
                        *seen = value;
                        planned[n].push((o, value));
                        line.plan(Transition {
                            nozzle: n,
                            from_m: o,
                            value,
                        })
                        .unwrap();
                    }
                }
            }
            let commands = line.advance(o, v).unwrap();
            for n in 0..NOZZLES {
                if commands[n] != last_command[n] {
                    last_command[n] = commands[n];
                    in_flight.push((t + CONFIG.latency_s(commands[n]), n, commands[n]));
                }
            }
            // The valve model: the state changes a latency after the command.
            in_flight.retain(|&(t_done, n, value)| {
                if t_done <= t + tick_s {
                    applied[n].push((profile.at(t_done).0 - CONFIG.offset_m, value));
                    false
                } else {
                    true
                }
            });
        }
        assert_eq!(line.late_transitions(), 0);
        let end_m = profile.at(profile.duration_s()).0 - CONFIG.offset_m - 0.05;
        let mut worst: f64 = 0.0;
        for n in 0..NOZZLES {
            let want: Vec<_> = planned[n].iter().filter(|p| p.0 < end_m).collect();
            assert!(want.len() > 20, "too few transitions to test: {}", want.len());
            assert!(
                applied[n].len() >= want.len(),
                "nozzle {n}: {:?} vs {:?}",
                applied[n],
                want
            );
            for (a, p) in applied[n].iter().zip(&want) {
                assert_eq!(a.1, p.1, "nozzle {n} at {} m", p.0);
                worst = worst.max((a.0 - p.0).abs());
                assert!(
                    (a.0 - p.0).abs() <= 0.01,
                    "nozzle {n}: applied at {} m, seen at {} m",
                    a.0,
                    p.0
                );
            }
        }
        worst
    }

    #[test]
    fn aligned_within_1cm_through_acceleration() {
        // 0 → 3 m/s in 2 s, cruise, then braking to 1 m/s and accelerating again.
        let profile = Profile(vec![(2.0, 1.5), (3.0, 0.0), (1.0, -2.0), (1.0, 2.0), (4.0, 0.0)]);
        let worst = check_alignment(&profile);
        assert!(worst <= 0.01, "{worst}");
    }

    #[test]
    fn aligned_within_1cm_through_stop_and_go() {
        #[rustfmt::skip]
        let profile = Profile(vec![
            (1.0, 2.0), (3.0, 0.0), (1.0, -2.0), // 2 m/s, then a stop
            (2.0, 0.0),                          // standing 2 s
            (1.5, 2.0), (2.0, 0.0), (0.5, -6.0), // 3 m/s, then a hard stop
            (1.0, 0.0),
            (0.2, 1.0), (0.5, 0.0), (0.2, -1.0), // creeping at 0.2 m/s
            (0.5, 0.0),
            (2.0, 1.0), (3.0, 0.0),
        ]);
        check_alignment(&profile);
    }

    #[test]
    fn a_stop_holds_the_state() {
        let mut line = DelayLine::new(CONFIG, 1).unwrap();
        line.advance(0.0, 0.0).unwrap();
        for (from_m, value) in [(0.5, 1.0), (0.9, 0.0)] {
            line.plan(Transition {
                nozzle: 0,
                from_m,
                value,
            })
            .unwrap();
        }
        // Nozzle at 0.7 m (odometer 2.2 m), standing: open, however long it stands.
        line.advance(2.2, 0.0).unwrap();
        for _ in 0..10_000 {
            assert_eq!(line.advance(2.2, 0.0).unwrap(), &[1.0]);
        }
        assert_eq!(line.pending(0), 1);
        // At 1 m/s the close (30 ms latency) is commanded 3 cm early: at nozzle position 0.87 m.
        assert_eq!(line.advance(2.369, 1.0).unwrap(), &[1.0]);
        assert_eq!(line.advance(2.371, 1.0).unwrap(), &[0.0]);
    }

    #[test]
    fn reversing_is_refused_and_changes_nothing() {
        let mut line = DelayLine::new(CONFIG, 1).unwrap();
        line.plan(Transition {
            nozzle: 0,
            from_m: 0.1,
            value: 1.0,
        })
        .unwrap();
        line.advance(1.0, 1.0).unwrap();
        assert_eq!(
            line.advance(0.99, 1.0),
            Err(Error::Reversing {
                what: "odometer_m",
                from_m: 1.0,
                to_m: 0.99
            })
        );
        assert_eq!(line.commanded(), &[0.0]);
        assert_eq!(line.advance(1.6, 0.0).unwrap(), &[1.0]);
    }

    #[test]
    fn a_new_plan_replaces_what_follows_and_late_plans_are_counted() {
        let mut line = DelayLine::new(CONFIG, 1).unwrap();
        let t = |from_m, value| Transition {
            nozzle: 0,
            from_m,
            value,
        };
        line.advance(0.0, 0.0).unwrap();
        line.plan(t(1.0, 1.0)).unwrap();
        line.plan(t(2.0, 0.0)).unwrap();
        // An opening at 1.8 m (a merged gap) drops the close at 2.0 m; it is already open.
        line.plan(t(1.8, 1.0)).unwrap();
        assert_eq!(line.pending(0), 1);
        assert_eq!(line.late_transitions(), 0);
        // Nozzle at 1.5 m: open. A close planned for 1.2 m is late, and applied at once.
        assert_eq!(line.advance(3.0, 0.0).unwrap(), &[1.0]);
        line.plan(t(1.2, 0.0)).unwrap();
        assert_eq!(line.late_transitions(), 1);
        assert_eq!(line.advance(3.0, 0.0).unwrap(), &[0.0]);
    }

    #[test]
    fn a_short_gap_under_the_latency_difference_stays_open() {
        let mut line = DelayLine::new(CONFIG, 1).unwrap();
        line.advance(0.0, 2.0).unwrap();
        for (from_m, value) in [(1.0, 1.0), (2.0, 0.0), (2.05, 1.0)] {
            line.plan(Transition {
                nozzle: 0,
                from_m,
                value,
            })
            .unwrap();
        }
        // At 2 m/s the opening is commanded 12 cm early, the close 6 cm: the 5 cm gap is skipped.
        let mut values = Vec::new();
        for i in 0..200 {
            let v = line.advance(2.5 + i as f64 * 0.01, 2.0).unwrap()[0];
            if values.last() != Some(&v) {
                values.push(v);
            }
        }
        assert_eq!(values, [1.0]);
        assert_eq!(line.pending(0), 0);
    }

    #[test]
    fn inputs_and_parameters_are_checked() {
        let mut line = DelayLine::new(CONFIG, 2).unwrap();
        assert_eq!(
            line.plan(Transition {
                nozzle: 2,
                from_m: 0.0,
                value: 1.0
            }),
            Err(Error::Nozzle { nozzle: 3, count: 2 })
        );
        assert!(
            line.plan(Transition {
                nozzle: 0,
                from_m: 0.0,
                value: 1.5
            })
            .is_err()
        );
        assert!(line.advance(0.0, -1.0).is_err());
        assert!(line.advance(f64::NAN, 1.0).is_err());
        let bad = DelayConfig {
            open_latency_s: -0.1,
            ..CONFIG
        };
        assert!(matches!(
            DelayLine::new(bad, 1),
            Err(Error::Parameter(sflm_core::OutOfRange {
                name: "open_latency_s",
                ..
            }))
        ));
        assert!(DelayLine::new(CONFIG, 0).is_err());
    }
}
