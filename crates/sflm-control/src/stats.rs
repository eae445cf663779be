//! Spray statistics: how long and how far each nozzle was open, and the product saved against
//! continuous spraying.
//!
//! The states applied at one sample hold until the next (zero-order hold): between samples
//! `i − 1` and `i`, nozzle `n` sprays `state[i − 1][n] × Δt` seconds and `state[i − 1][n] × Δx`
//! metres (a duty `0 ..= 1` in proportional mode counts as that fraction of open). Continuous
//! spraying is every nozzle open over the whole pass, so the saving by time is
//! `1 − open_s / total_s` and by distance `1 − open_m / total_m`. Product per metre of row is
//! what a grower pays for, so the saving by distance is the headline; the two differ when the
//! speed varies (at a stop the time grows and the distance does not).
//!
//! What the nozzles sprayed while an operator's override decided their state (master all-on, a
//! nozzle forced on: [`SprayStats::record_overridden`]) is also counted apart
//! ([`SprayStats::under_override`]), so a report can say how much of the product the plan did
//! not choose.

/// Open time and distance of one nozzle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NozzleStats {
    /// Time open, seconds.
    pub open_s: f64,
    /// Distance travelled while open, metres.
    pub open_m: f64,
}

/// Open time and distance of every nozzle over a pass.
#[derive(Debug, Clone, PartialEq)]
pub struct SprayStats {
    nozzles: Vec<NozzleStats>,
    total_s: f64,
    total_m: f64,
    /// `(t_s, odometer_m)` of the last sample, and the states then in force.
    last: Option<(f64, f64)>,
    held: Vec<f32>,
    /// Open time and distance while an override decided the nozzle's state.
    overridden: Vec<NozzleStats>,
    /// Per nozzle, an override decides the state held since the last sample.
    held_overridden: Vec<bool>,
}

impl SprayStats {
    /// Statistics for `nozzles` nozzles, nothing recorded yet.
    pub fn new(nozzles: usize) -> Self {
        Self {
            nozzles: vec![NozzleStats::default(); nozzles],
            total_s: 0.0,
            total_m: 0.0,
            last: None,
            held: vec![0.0; nozzles],
            overridden: vec![NozzleStats::default(); nozzles],
            held_overridden: vec![false; nozzles],
        }
    }

    /// Records that from `t_s` and `odometer_m` on the nozzles apply `states` (index 0 for
    /// nozzle 1). Times or odometers that go backwards add nothing; a `states` slice of another
    /// length is read as far as both go.
    pub fn record(&mut self, t_s: f64, odometer_m: f64, states: &[f32]) {
        self.record_overridden(t_s, odometer_m, states, &[]);
    }

    /// [`SprayStats::record`], where `overridden[n]` says that an operator's override, not the
    /// plan, decided nozzle `n`'s state (a nozzle beyond the slice: not overridden).
    pub fn record_overridden(&mut self, t_s: f64, odometer_m: f64, states: &[f32], overridden: &[bool]) {
        if let Some((t0, x0)) = self.last {
            let dt = (t_s - t0).max(0.0);
            let dx = (odometer_m - x0).max(0.0);
            self.total_s += dt;
            self.total_m += dx;
            let held = self.held.iter().zip(&self.held_overridden);
            for ((n, o), (&s, &by_override)) in self.nozzles.iter_mut().zip(&mut self.overridden).zip(held) {
                n.open_s += s as f64 * dt;
                n.open_m += s as f64 * dx;
                if by_override {
                    o.open_s += s as f64 * dt;
                    o.open_m += s as f64 * dx;
                }
            }
        }
        self.last = Some((t_s, odometer_m));
        for (h, &s) in self.held.iter_mut().zip(states) {
            *h = s.clamp(0.0, 1.0);
        }
        for (i, h) in self.held_overridden.iter_mut().enumerate() {
            *h = overridden.get(i).copied().unwrap_or(false);
        }
    }

    /// Per nozzle, the open time and distance while an operator's override decided its state
    /// (part of [`SprayStats::nozzles`]).
    pub fn under_override(&self) -> &[NozzleStats] {
        &self.overridden
    }

    /// The whole boom's open time and distance under override, summed over the nozzles.
    pub fn total_under_override(&self) -> NozzleStats {
        self.overridden.iter().fold(NozzleStats::default(), |a, n| NozzleStats {
            open_s: a.open_s + n.open_s,
            open_m: a.open_m + n.open_m,
        })
    }

    /// Per nozzle, index 0 for nozzle 1.
    pub fn nozzles(&self) -> &[NozzleStats] {
        &self.nozzles
    }

    /// Duration of the pass, seconds.
    pub fn total_s(&self) -> f64 {
        self.total_s
    }

    /// Distance of the pass, metres.
    pub fn total_m(&self) -> f64 {
        self.total_m
    }

    /// Saving of nozzle index `nozzle` by time, `0 ..= 1` (0 before any time has passed, and
    /// for a nozzle that does not exist).
    pub fn saving_by_time(&self, nozzle: usize) -> f64 {
        self.nozzles.get(nozzle).map_or(0.0, |n| saving(n.open_s, self.total_s))
    }

    /// Saving of nozzle index `nozzle` by distance, `0 ..= 1` (0 before any travel, and for a
    /// nozzle that does not exist).
    pub fn saving_by_distance(&self, nozzle: usize) -> f64 {
        self.nozzles.get(nozzle).map_or(0.0, |n| saving(n.open_m, self.total_m))
    }

    /// Saving of the whole boom by time: open time summed over the nozzles against every
    /// nozzle open the whole pass.
    pub fn overall_by_time(&self) -> f64 {
        let open: f64 = self.nozzles.iter().map(|n| n.open_s).sum();
        saving(open, self.total_s * self.nozzles.len() as f64)
    }

    /// Saving of the whole boom by distance.
    pub fn overall_by_distance(&self) -> f64 {
        let open: f64 = self.nozzles.iter().map(|n| n.open_m).sum();
        saving(open, self.total_m * self.nozzles.len() as f64)
    }
}

fn saving(open: f64, total: f64) -> f64 {
    if total > 0.0 {
        (1.0 - open / total).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn savings_of_a_known_schedule() {
        let mut s = SprayStats::new(2);
        // 0–1 s at 2 m/s: nozzle 1 open; 1–3 s standing still: both open; 3–4 s at 1 m/s: none.
        s.record(0.0, 0.0, &[1.0, 0.0]);
        s.record(1.0, 2.0, &[1.0, 1.0]);
        s.record(3.0, 2.0, &[0.0, 0.0]);
        s.record(4.0, 3.0, &[0.0, 0.0]);
        assert_eq!((s.total_s(), s.total_m()), (4.0, 3.0));
        assert_eq!(
            s.nozzles()[0],
            NozzleStats {
                open_s: 3.0,
                open_m: 2.0
            }
        );
        assert_eq!(
            s.nozzles()[1],
            NozzleStats {
                open_s: 2.0,
                open_m: 0.0
            }
        );
        assert_eq!(s.saving_by_time(0), 0.25);
        assert!((s.saving_by_distance(0) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.saving_by_time(1), 0.5);
        assert_eq!(s.saving_by_distance(1), 1.0);
        assert_eq!(s.overall_by_time(), 1.0 - 5.0 / 8.0);
        assert_eq!(s.overall_by_distance(), 1.0 - 2.0 / 6.0);
    }

    #[test]
    fn a_duty_counts_as_that_fraction_and_nothing_is_saved_before_travel() {
        let mut s = SprayStats::new(1);
        assert_eq!(s.overall_by_distance(), 0.0);
        s.record(0.0, 0.0, &[0.25]);
        s.record(2.0, 4.0, &[0.0]);
        assert_eq!(s.saving_by_time(0), 0.75);
        assert_eq!(s.saving_by_distance(0), 0.75);
        assert_eq!(s.saving_by_time(7), 0.0);
    }

    #[test]
    fn spray_under_override_is_counted_apart_and_within_the_total() {
        let mut s = SprayStats::new(2);
        // 0–1 s over 2 m: nozzle 1 opened by the plan, nozzle 2 by an override; 1–2 s over
        // 1 m: nozzle 1 opened by an override, nozzle 2 closed by one.
        s.record_overridden(0.0, 0.0, &[1.0, 1.0], &[false, true]);
        s.record_overridden(1.0, 2.0, &[1.0, 0.0], &[true, true]);
        s.record(2.0, 3.0, &[0.0, 0.0]);
        let o = s.under_override();
        assert_eq!((o[0].open_s, o[0].open_m), (1.0, 1.0));
        assert_eq!((o[1].open_s, o[1].open_m), (1.0, 2.0));
        assert_eq!(s.total_under_override().open_m, 3.0);
        assert_eq!(s.nozzles()[0].open_m, 3.0);
        // Back to the plan: nothing more under override.
        s.record(3.0, 4.0, &[1.0, 1.0]);
        assert_eq!(s.total_under_override().open_m, 3.0);
    }
}
