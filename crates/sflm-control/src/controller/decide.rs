//! From a canopy map to a plan: the slice of the band decided
//! ([`ControllerConfig::slice`](crate::ControllerConfig::slice)) and, in proportional mode, the
//! duties of the open intervals.
//!
//! Free functions over what they read, so that the loop's step "decide" stays a few lines.

use std::ops::Range;

use sflm_core::{CanopyThreshold, GridGeometry};

use crate::decision::{Decider, Proportional, Transition};

/// The cell columns looking at the wall travelled since the last decision at `decided_m`:
/// centred on the principal point `cx_px`, `Δodometer · f / Z` pixels wide at the canopy's
/// distance `Z` (the band's harmonic centre), at least 3 columns, at most the band.
pub(super) fn slice_columns(
    g: &GridGeometry,
    band: CanopyThreshold,
    cx_px: f64,
    decided_m: Option<f64>,
    odometer_m: f64,
    focal_px: f64,
) -> Range<usize> {
    let z = 2.0 / (1.0 / band.near_m + 1.0 / band.far_m);
    let travel = decided_m.map_or(f64::INFINITY, |d| (odometer_m - d).max(0.0));
    let pitch = g.pitch_x_px as f64;
    let width_cols = (travel * focal_px / z / pitch).ceil().clamp(3.0, g.cols as f64) as usize;
    let centre = (cx_px - g.first_x_px as f64) / pitch;
    let c0 = (centre - width_cols as f64 / 2.0)
        .round()
        .clamp(0.0, (g.cols - width_cols) as f64) as usize;
    c0..c0 + width_cols
}

/// In proportional mode `p`, turns the decider's open transitions in `plan` into duties from
/// each zone's leaf fraction (in 5 % steps, at least 5 %), and plans a duty change at
/// `position_m` for every open nozzle whose fraction moved by a step; `duty` is the duty last
/// planned per nozzle.
pub(super) fn plan_duties(
    p: Proportional,
    decider: &Decider,
    fractions: &[f64],
    duty: &mut [f32],
    plan: &mut Vec<Transition>,
    position_m: f64,
) {
    let duty_of = |f: f64| ((p.duty(f) * 20.0).round() / 20.0).clamp(0.05, 1.0) as f32;
    let planned = plan.len();
    for t in plan.iter_mut() {
        if t.value > 0.0 {
            t.value = duty_of(fractions[t.nozzle]);
            duty[t.nozzle] = t.value;
        }
    }
    for i in 0..fractions.len() {
        if !decider.is_above_threshold(i) || plan[..planned].iter().any(|t| t.nozzle == i) {
            continue;
        }
        let d = duty_of(fractions[i]);
        if d != duty[i] {
            duty[i] = d;
            plan.push(Transition {
                nozzle: i,
                from_m: position_m,
                value: d,
            });
        }
    }
}
