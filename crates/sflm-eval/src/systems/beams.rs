//! The beam sensors mapped into the wall: the IR barrier (§3.2, [`ir_map`]: each reading a
//! point on its receiver's row, scored on the receivers' rows, or its spot swept during its
//! pulse train, scored on the whole band) and the 2-D LIDAR (§3.3, [`lidar_map`]: each sample its cell of the scan grid or its
//! footprint), see [`Protocol`].

use super::votes::Votes;
use super::wall::{band_of, travel_cells, travel_m, x_at};
use super::{Protocol, SystemError, SystemMap};
use crate::recording::{IrMeta, Recording, RecordingError};
use crate::{WallGeometry, WallMap};

/// The IR barrier's map under `protocol` (see the module docs). Up the wall a reading covers
/// its receiver's rows of the map: the row holding its line of sight and every row whose centre
/// lies within half the spot's diameter of it. Along the row, [`Protocol::Paper`] draws it as
/// the paper's point: the one map cell holding the line of sight at the middle of its train
/// (the vehicle's position halfway from its first pulse at `t` to its last at `t + (pulses − 1)
/// · train_s / pulses`, from `trajectory.csv`; several readings in a cell vote), scored on the
/// receivers' rows only; [`Protocol::Footprint`] draws the square of the spot's area swept from
/// the first pulse's position to the last's, scored over the whole band.
pub fn ir_map(rec: &Recording, geometry: WallGeometry, protocol: Protocol) -> Result<SystemMap, SystemError> {
    let Some(ir) = rec.meta().sensors.ir_barrier.clone() else {
        return Err(RecordingError::Absent {
            path: rec.dir().join("meta.json"),
            key: "sensors.ir_barrier",
        }
        .into());
    };
    let last_pulse_s = last_pulse_s(rec, &ir)?;
    let samples = rec.ir_samples()?;
    let (lo, hi) = band_of(&geometry);
    let travel = travel_m(rec);
    let trajectory = rec.trajectory();
    // A square of the spot's area (0.89 cm for the 1 cm spot).
    let side = ir.spot_m * std::f64::consts::PI.sqrt() / 2.0;
    // Up the wall both protocols draw a reading on its receiver's rows of the map, so that a
    // receiver on the boundary of two rows still fills one.
    let rows: Vec<Option<(f64, f64)>> = ir
        .heights_m
        .iter()
        .map(|&h| receiver_rows(geometry, h, ir.spot_m))
        .collect();
    let r = geometry.resolution_m;
    let mut votes = Votes::new(geometry);
    for s in &samples {
        let x_last = s.x_m + (x_at(trajectory, s.t_s + last_pulse_s) - x_at(trajectory, s.t_s));
        let (x0, x1) = match protocol {
            // The map cell holding the line of sight at the train's middle, where the five of
            // ten pulses the reading rests on were sent.
            Protocol::Paper => {
                let col = ((0.5 * (s.x_m + x_last) - geometry.origin_x_m) / r).floor();
                let x0 = geometry.origin_x_m + col * r;
                (x0, x0 + r)
            }
            Protocol::Footprint => (s.x_m.min(x_last) - side / 2.0, s.x_m.max(x_last) + side / 2.0),
        };
        for (row, &blocked) in rows.iter().zip(&s.blocked) {
            if let Some((y0, y1)) = *row {
                votes.add_rect(x0, x1, y0, y1, blocked);
            }
        }
    }
    let scored = (protocol == Protocol::Paper).then(|| {
        let mut scored = WallMap::new(geometry);
        for &(y0, y1) in rows.iter().flatten() {
            scored.fill_rect_m(
                geometry.origin_x_m,
                geometry.origin_x_m + geometry.width_px as f64 * geometry.resolution_m,
                y0,
                y1,
                true,
            );
        }
        scored
    });
    Ok(SystemMap {
        map: votes.to_map(),
        vertical_res: ir.heights_m.iter().filter(|&&h| (lo..=hi).contains(&h)).count() as f64,
        horizontal_res_per_m: if travel > 0.0 {
            samples.len() as f64 / travel
        } else {
            0.0
        },
        scored,
    })
}

/// Time from a reading's first pulse to its last, `(pulses − 1) · train_s / pulses`, seconds;
/// 0 when `meta.json` does not give the train (every pulse at the reading's time).
fn last_pulse_s(rec: &Recording, ir: &IrMeta) -> Result<f64, SystemError> {
    let (Some(train_s), Some(pulses)) = (ir.train_s, ir.pulses) else {
        return Ok(0.0);
    };
    let period_s = 1.0 / ir.rate_hz;
    if !(0.0..=period_s).contains(&train_s) || pulses == 0 {
        return Err(SystemError::Unusable {
            what: format!(
                "{}: sensors.ir_barrier.train_s {train_s} with {pulses} pulses (expected 0 ..= 1 / rate_hz = {period_s} s and at least one pulse)",
                rec.dir().join("meta.json").display()
            ),
        });
    }
    Ok(train_s * (pulses - 1) as f64 / pulses as f64)
}

/// The wall heights `(bottom, top)` of the map's rows a receiver at `height_m` is scored on:
/// the row holding its line of sight and every row whose centre lies within half the spot's
/// diameter (`spot_m`) of it; `None` when the receiver lies outside the map.
pub(super) fn receiver_rows(geometry: WallGeometry, height_m: f64, spot_m: f64) -> Option<(f64, f64)> {
    let (_, own) = geometry.pixel_at_m(geometry.origin_x_m, height_m)?;
    let r = geometry.resolution_m;
    let mut rows = own..=own;
    for row in 0..geometry.height_px {
        let (_, y) = geometry.centre_m(0, row);
        if (y - height_m).abs() < spot_m / 2.0 {
            rows = (*rows.start()).min(row)..=(*rows.end()).max(row);
        }
    }
    // Row 0 is the top of the map.
    let (_, top_centre) = geometry.centre_m(0, *rows.start());
    let (_, bottom_centre) = geometry.centre_m(0, *rows.end());
    Some((bottom_centre - r / 2.0, top_centre + r / 2.0))
}

/// The LIDAR's map under `protocol` (see the module docs).
pub fn lidar_map(rec: &Recording, geometry: WallGeometry, protocol: Protocol) -> Result<SystemMap, SystemError> {
    let Some(lidar) = rec.meta().sensors.lidar.clone() else {
        return Err(RecordingError::Absent {
            path: rec.dir().join("meta.json"),
            key: "sensors.lidar",
        }
        .into());
    };
    let meta = rec.meta();
    let samples = rec.lidar_samples()?;
    let [px, py, pz] = lidar.position_m;
    let cam_z = meta.camera.position_m[2];
    let plane_z = cam_z + meta.scene.wall_distance_m - pz;
    let (near, far) = (
        cam_z + meta.scene.canopy_min_m - pz,
        cam_z + meta.scene.canopy_max_m - pz,
    );
    // Paper §3.3: "a cone with an aperture equal to the scanning resolution".
    let aperture = (360.0 / lidar.samples_per_rev as f64).to_radians();
    let mut votes = Votes::new(geometry);
    match protocol {
        Protocol::Footprint => {
            for s in &samples {
                let (sin, cos) = s.angle_deg.to_radians().sin_cos();
                if cos <= 0.05 {
                    continue;
                }
                let x = s.x_m + px;
                let z = s.range_m * cos;
                let (r, h, leaf) = if s.range_m > 0.0 && (near..=far).contains(&z) {
                    (s.range_m, py + s.range_m * sin, true)
                } else {
                    let r = plane_z / cos;
                    (r, py + r * sin, false)
                };
                let (w, hh) = (r * aperture, r * aperture / cos);
                votes.add_rect(x - w / 2.0, x + w / 2.0, h - hh / 2.0, h + hh / 2.0, leaf);
            }
        }
        Protocol::Paper => {
            let spr = lidar.samples_per_rev;
            // Each sample's beam on the scan's grid, and each beam's samples in time order.
            let mut beams: Vec<Vec<usize>> = vec![Vec::new(); spr];
            for (i, s) in samples.iter().enumerate() {
                let b = (s.angle_deg.rem_euclid(360.0) / 360.0 * spr as f64).round() as usize % spr;
                beams[b].push(i);
            }
            // Where beam `b` crosses the wall mid-plane, if it looks at the wall.
            let crossing = |b: i64| {
                let (sin, cos) = (aperture * b as f64).sin_cos();
                (cos > 0.05).then(|| py + plane_z * sin / cos)
            };
            let travel = travel_m(rec);
            let revolutions = samples.len().div_ceil(spr).max(1);
            for (b, members) in beams.iter().enumerate() {
                let Some(h) = crossing(b as i64) else {
                    continue;
                };
                // The wall height between the midpoints to the neighbour beams' crossings; a
                // neighbour that looks away from the wall mirrors the other one.
                let (below, above) = (crossing(b as i64 - 1), crossing(b as i64 + 1));
                let (y0, y1) = match (below, above) {
                    (Some(d), Some(u)) => (0.5 * (d + h), 0.5 * (h + u)),
                    (Some(d), None) => (0.5 * (d + h), h + 0.5 * (h - d)),
                    (None, Some(u)) => (h - 0.5 * (u - h), 0.5 * (h + u)),
                    (None, None) => continue,
                };
                let cos = (aperture * b as f64).cos();
                let xs: Vec<f64> = members.iter().map(|&i| samples[i].x_m + px).collect();
                let columns = travel_cells(&xs, travel.max(0.0) / revolutions as f64);
                for (&i, &(x0, x1)) in members.iter().zip(&columns) {
                    let s = &samples[i];
                    let leaf = s.range_m > 0.0 && (near..=far).contains(&(s.range_m * cos));
                    votes.add_rect(x0, x1, y0.min(y1), y0.max(y1), leaf);
                }
            }
        }
    }
    let (lo, hi) = band_of(&geometry);
    let vertical = (0..lidar.samples_per_rev)
        .filter(|&i| {
            let (sin, cos) = (360.0 * i as f64 / lidar.samples_per_rev as f64).to_radians().sin_cos();
            cos > 0.05 && (lo..=hi).contains(&(py + plane_z / cos * sin))
        })
        .count();
    let travel = travel_m(rec);
    let duration = match (rec.trajectory().first(), rec.trajectory().last()) {
        (Some(a), Some(b)) => b.t_s - a.t_s,
        _ => 0.0,
    };
    Ok(SystemMap {
        map: votes.to_map(),
        vertical_res: vertical as f64,
        horizontal_res_per_m: if travel > 0.0 {
            lidar.rate_hz * duration / travel
        } else {
            0.0
        },
        scored: None,
    })
}
