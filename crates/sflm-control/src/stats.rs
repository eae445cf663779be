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
        }
    }

    /// Records that from `t_s` and `odometer_m` on the nozzles apply `states` (index 0 for
    /// nozzle 1). Times or odometers that go backwards add nothing; a `states` slice of another
    /// length is read as far as both go.
    pub fn record(&mut self, t_s: f64, odometer_m: f64, states: &[f32]) {
        if let Some((t0, x0)) = self.last {
            let dt = (t_s - t0).max(0.0);
            let dx = (odometer_m - x0).max(0.0);
            self.total_s += dt;
            self.total_m += dx;
            for (n, &s) in self.nozzles.iter_mut().zip(&self.held) {
                n.open_s += s as f64 * dt;
                n.open_m += s as f64 * dx;
            }
        }
        self.last = Some((t_s, odometer_m));
        for (h, &s) in self.held.iter_mut().zip(states) {
            *h = s.clamp(0.0, 1.0);
        }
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
}
