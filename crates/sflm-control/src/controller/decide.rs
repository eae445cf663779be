//! From a canopy map to a plan: the slice of the band decided
//! ([`ControllerConfig::slice`](crate::ControllerConfig::slice)) and, in proportional mode, the
//! duties of the open intervals.
//!
//! Free functions over what they read, so that the loop's step "decide" stays a few lines.

use std::ops::Range;

use sflm_core::{CanopyThreshold, Direction, GridGeometry, Intrinsics};

use crate::decision::{Decider, Proportional, Transition};
use crate::error::Error;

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

/// The wall position of each cell column of `cols` when frame A's optical axis looks at
/// `position_m`, in the order the wall passes the nozzles (increasing position): `(column,
/// metres)`. A column `u` pixels right of the principal point looks at the wall `(u − cx)·Z/f`
/// metres from the axis at the canopy's distance `Z` (the band's harmonic centre): behind it
/// when the image moves rightward (that wall passed the axis earlier), ahead of it when it
/// moves leftward.
pub(super) fn column_positions(
    g: &GridGeometry,
    cols: Range<usize>,
    band: CanopyThreshold,
    k: &Intrinsics,
    direction: Direction,
    position_m: f64,
) -> impl Iterator<Item = (usize, f64)> + use<> {
    let z = 2.0 / (1.0 / band.near_m + 1.0 / band.far_m);
    let sign = match direction {
        Direction::Rightward => -1.0,
        Direction::Leftward => 1.0,
    };
    let (first, pitch, cx, f) = (f64::from(g.first_x_px), f64::from(g.pitch_x_px), k.cx_px, k.focal_px);
    let at = move |c: usize| (c, position_m + sign * (first + c as f64 * pitch - cx) * z / f);
    let (start, end) = (cols.start, cols.end.max(cols.start));
    (0..end - start).map(move |i| at(if sign > 0.0 { start + i } else { end - 1 - i }))
}

/// The decider's transitions at wall position `position_m` for the zones' `fractions`,
/// appended to `plan`; in proportional mode, their duties (see [`plan_duties`]).
pub(super) fn plan_at(
    decider: &mut Decider,
    proportional: Option<Proportional>,
    fractions: &[f64],
    duty: &mut [f32],
    plan: &mut Vec<Transition>,
    position_m: f64,
) -> Result<(), Error> {
    let from = plan.len();
    decider.update(position_m, fractions, plan)?;
    if let Some(p) = proportional {
        plan_duties(p, decider, fractions, duty, plan, from, position_m);
    }
    Ok(())
}

/// In proportional mode `p`, turns the decider's open transitions in `plan` into duties from
/// each zone's leaf fraction (in 5 % steps, at least 5 %), and plans a duty change at
/// `position_m` for every open nozzle whose fraction moved by a step; `duty` is the duty last
/// planned per nozzle. The decider's transitions of this update are `plan[from..]`.
fn plan_duties(
    p: Proportional,
    decider: &Decider,
    fractions: &[f64],
    duty: &mut [f32],
    plan: &mut Vec<Transition>,
    from: usize,
    position_m: f64,
) {
    let duty_of = |f: f64| ((p.duty(f) * 20.0).round() / 20.0).clamp(0.05, 1.0) as f32;
    let planned = plan.len();
    for t in plan[from..].iter_mut() {
        if t.value > 0.0 {
            t.value = duty_of(fractions[t.nozzle]);
            duty[t.nozzle] = t.value;
        }
    }
    for i in 0..fractions.len() {
        if !decider.is_above_threshold(i) || plan[from..planned].iter().any(|t| t.nozzle == i) {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> GridGeometry {
        GridGeometry {
            cols: 10,
            rows: 1,
            first_x_px: 4.0,
            first_y_px: 4.0,
            pitch_x_px: 8.0,
            pitch_y_px: 8.0,
            footprint_w_px: 16.0,
            footprint_h_px: 16.0,
        }
    }

    #[test]
    fn cell_columns_are_decided_in_the_order_the_wall_reaches_the_nozzles() {
        let band = CanopyThreshold::new(1.0, 1.0 + 1e-9).unwrap();
        let k = Intrinsics {
            focal_px: 400.0,
            cx_px: 44.0,
            cy_px: 40.0,
            width_px: 88,
            height_px: 80,
        };
        for (direction, first, last) in [(Direction::Leftward, 2, 8), (Direction::Rightward, 8, 2)] {
            let got: Vec<(usize, f64)> = column_positions(&grid(), 2..9, band, &k, direction, 10.0).collect();
            assert_eq!(got.len(), 7, "{direction:?}");
            assert_eq!((got[0].0, got[6].0), (first, last), "{direction:?}");
            // Increasing wall positions, one pitch (8 px at 400 px/m: 2 cm) apart.
            for w in got.windows(2) {
                assert!((w[1].1 - w[0].1 - 0.02).abs() < 1e-6, "{direction:?} {got:?}");
            }
            // Column 5's centre (44 px) is on the axis: the frame's own position.
            let axis = got.iter().find(|(c, _)| *c == 5).unwrap().1;
            assert!((axis - 10.0).abs() < 1e-6, "{direction:?} {axis}");
        }
    }
}
