//! Where on the wall a pass is evaluated ([`evaluation_geometry`], [`crop`]) and the positions
//! along the row that every sensor's samples are placed by (the cart positions of
//! `trajectory.csv`).

use super::SystemError;
use crate::recording::{Recording, TrajectorySample};
use crate::{WallGeometry, WallMap};

/// The evaluated part of the wall: the pass's travel `x_first ..= x_last` along the row and the
/// canopy band `truth.canopy_bottom_m ..= canopy_top_m` in height, on the ground truth's grid.
pub fn evaluation_geometry(rec: &Recording) -> Result<WallGeometry, SystemError> {
    let truth = rec.meta().truth.as_ref().ok_or_else(|| SystemError::Unusable {
        what: format!(
            "{}: truth is null (no gt_wall.png to compare with)",
            rec.dir().join("meta.json").display()
        ),
    })?;
    let traj = rec.trajectory();
    let (first, last) = match (traj.first(), traj.last()) {
        (Some(a), Some(b)) if b.x_m > a.x_m => (a.x_m, b.x_m),
        _ => {
            return Err(SystemError::Unusable {
                what: format!(
                    "{}: the camera does not move (a pass must travel to be compared)",
                    rec.dir().join("trajectory.csv").display()
                ),
            });
        }
    };
    let c = truth.cell_m;
    let c0 = ((first - truth.x0_m) / c).round().max(0.0);
    let c1 = ((last - truth.x0_m) / c).round().min(truth.width as f64);
    let r0 = ((truth.top_m - truth.canopy_top_m) / c).round().max(0.0);
    let r1 = ((truth.top_m - truth.canopy_bottom_m) / c)
        .round()
        .min(truth.height as f64);
    if c1 <= c0 || r1 <= r0 {
        return Err(SystemError::Unusable {
            what: format!(
                "the pass (x {first}..{last} m) or the canopy band ({}..{} m) lies outside gt_wall.png",
                truth.canopy_bottom_m, truth.canopy_top_m
            ),
        });
    }
    Ok(WallGeometry::new(
        (c1 - c0) as usize,
        (r1 - r0) as usize,
        truth.x0_m + c0 * c,
        truth.top_m - r1 * c,
        c,
    )?)
}

/// `map` resampled into `geometry` (nearest cell centre); cells outside `map` are no leaf.
pub fn crop(map: &WallMap, geometry: WallGeometry) -> WallMap {
    let mut out = WallMap::new(geometry);
    let src = *map.geometry();
    for row in 0..geometry.height_px {
        for col in 0..geometry.width_px {
            let (x, y) = geometry.centre_m(col, row);
            if let Some((c, r)) = src.pixel_at_m(x, y) {
                out.set(col, row, map.get(c, r));
            }
        }
    }
    out
}

pub(super) fn band_of(geometry: &WallGeometry) -> (f64, f64) {
    (
        geometry.origin_y_m,
        geometry.origin_y_m + geometry.height_px as f64 * geometry.resolution_m,
    )
}

pub(super) fn travel_m(rec: &Recording) -> f64 {
    let t = rec.trajectory();
    match (t.first(), t.last()) {
        (Some(a), Some(b)) => b.x_m - a.x_m,
        _ => 0.0,
    }
}

/// The vehicle's position at `t_s` on `trajectory` (linear between its samples, clamped to its
/// ends); 0 on an empty trajectory.
pub(super) fn x_at(trajectory: &[TrajectorySample], t_s: f64) -> f64 {
    let i = trajectory.partition_point(|s| s.t_s <= t_s);
    match (i.checked_sub(1).map(|j| &trajectory[j]), trajectory.get(i)) {
        (Some(a), Some(b)) if b.t_s > a.t_s => a.x_m + (b.x_m - a.x_m) * (t_s - a.t_s) / (b.t_s - a.t_s),
        (Some(a), _) => a.x_m,
        (None, Some(b)) => b.x_m,
        (None, None) => 0.0,
    }
}

/// The cells of positions `xs` along the row under [`Protocol::Paper`]: from the midpoint to
/// the previous position to the midpoint to the next, the first and last mirrored; a lone
/// position gets `lone_m` centred on it.
pub(super) fn travel_cells(xs: &[f64], lone_m: f64) -> Vec<(f64, f64)> {
    let n = xs.len();
    (0..n)
        .map(|k| {
            let x = xs[k];
            let lo = match (k.checked_sub(1), xs.get(k + 1)) {
                (Some(p), _) => 0.5 * (xs[p] + x),
                (None, Some(&next)) => x - 0.5 * (next - x),
                (None, None) => x - 0.5 * lone_m,
            };
            let hi = match (xs.get(k + 1), k.checked_sub(1)) {
                (Some(&next), _) => 0.5 * (x + next),
                (None, Some(p)) => x + 0.5 * (x - xs[p]),
                (None, None) => x + 0.5 * lone_m,
            };
            (lo, hi)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t_s: f64, x_m: f64) -> TrajectorySample {
        TrajectorySample {
            t_s,
            x_m,
            speed_mps: 0.5,
            encoder_ticks: 0,
        }
    }

    #[test]
    fn x_at_interpolates_between_samples_and_clamps_at_the_ends() {
        let t = [at(0.0, 1.0), at(1.0, 1.5), at(2.0, 3.5)];
        assert_eq!(x_at(&t, 0.5), 1.25);
        assert_eq!(x_at(&t, 1.75), 3.0);
        assert_eq!((x_at(&t, -1.0), x_at(&t, 9.0)), (1.0, 3.5));
        assert_eq!(x_at(&[], 1.0), 0.0);
    }

    #[test]
    fn crop_resamples_by_cell_centre() {
        let big = WallGeometry::new(10, 10, 0.0, 0.0, 0.01).unwrap();
        let mut m = WallMap::new(big);
        m.fill_rect_m(0.03, 0.05, 0.0, 0.1, true);
        let small = WallGeometry::new(4, 2, 0.02, 0.04, 0.01).unwrap();
        let c = crop(&m, small);
        assert_eq!(c.leaves(), &[false, true, true, false, false, true, true, false]);
    }
}
